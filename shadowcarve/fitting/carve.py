"""Conservative shadow carving: remove only the space that lit evidence proves empty.

In the spirit of Savarese et al. (2007). The hull ``H`` always contains the
object, so "empty in H" implies "truly empty". It starts as the full box, or (for
the rough hull that finds bounds, given at least :data:`MIN_CAMERAS_FOR_SHADOW_VOLUME`
cameras) as the intersection, over lights, of the light's *shadow volume*: every
object point's light ray goes on to the floor inside the object's cast shadow, so a
voxel whose light ray reaches a floor point that some camera sees and no camera sees
dark is taken to be empty. That start rests on a premise, that a shadowed floor
point is seen dark or not at all, which an object lit on top breaks: the floor it
covers is seen lit, through it. Then each round:

1. **Lit floor.** A pixel that is lit (mask 0) and whose camera ray reaches a
   receiver through space H already proved empty (passing ``sight_clearance``
   voxels clear of H, where that is asked), sees that receiver point, lit:
   the light path from it to the light is empty. Carve it.
2. **Dark pixels.** A pixel in shadow sees a surface that is not lit. If the
   first voxel of H along its ray has a light path that is free in H (hence truly
   free), that voxel cannot be the surface it sees: carve it, and go on along the
   ray until a voxel whose light path H blocks.

Only pixels whose 3 x 3 neighbourhood agrees are used (no boundary pixels), and
only training frames. Carving is on voxels, so at the object's boundary it can
err by up to a voxel; the fit's allowed region is the hull dilated by one voxel.
"""

from __future__ import annotations

import drjit as dr
import numpy as np
from scipy import ndimage

from ..elements import Bounds, Light, Receiver
from ..model.grid import DensityGrid
from ..model.jit import bool_array, float_array, point_array, vector_array
from ..model.lightmap import DeepShadowMap
from ..model.rays import box_interval, receiver_hit
from .frames import FrameSet

#: Optical depth per voxel that stands for "occupied" when testing light paths.
OPAQUE_PER_VOXEL = 30.0
#: The shadow-volume start needs cameras on every side of the object (a shadowed floor
#: point that one camera sees through a lit part of the object, another sees dark); with
#: fewer training cameras carving starts from the full box.
MIN_CAMERAS_FOR_SHADOW_VOLUME = 8


def _voxel(p_unit, res: int):
    import mitsuba as mi

    g = dr.clip(p_unit * res, 0.0, res - 1.0)
    return (mi.UInt32(g.z) * res + mi.UInt32(g.y)) * res + mi.UInt32(g.x)


def _light_paths(carved, origin, light: Light, bounds: Bounds, res: int, step: float, active):
    """Mark every voxel on the segment from ``origin`` (world) to the light."""
    import mitsuba as mi

    from ..model.jit import point3, vector3

    if light.type == "directional":
        direction = dr.zeros(mi.Vector3f, dr.width(origin)) - vector3(light.direction)
        length = mi.Float(dr.inf)
    else:
        diff = point3(light.position) - origin
        length = dr.norm(diff)
        direction = diff / dr.maximum(length, 1e-9)
    t_in, t_out = box_interval(origin, direction, bounds)
    t_in = dr.maximum(t_in, step)  # leave the receiver point's own voxel alone
    t_out = dr.minimum(t_out, length)
    lo, ext = point3(bounds.lo), vector3(np.asarray(bounds.hi) - np.asarray(bounds.lo))
    n = mi.UInt32(dr.ceil(dr.maximum(t_out - t_in, 0.0) / step))

    def body(k, t):
        idx = _voxel((dr.fma(direction, t, origin) - lo) / ext, res)
        dr.scatter(carved, 1.0, idx)
        return k + 1, t + step

    # Each lane stops at its own end (inactive lanes at once): no wasted steps.
    dr.while_loop((mi.UInt32(0), t_in + 0.5 * step), lambda k, t: active & (k < n), body)


def _camera_pass(occ, free, carved, origin, direction, dark, t_stop, bounds, res, step,
                 near=None):
    """March camera rays through the hull; carve dark pixels' free leading voxels.

    Returns whether each ray meets ``near`` (the hull itself when None) before ``t_stop``.
    """
    import mitsuba as mi

    from ..model.jit import point3, vector3

    t_in, t_out = box_interval(origin, direction, bounds)
    t_out = dr.minimum(t_out, t_stop)
    lo, ext = point3(bounds.lo), vector3(np.asarray(bounds.hi) - np.asarray(bounds.lo))
    n = mi.UInt32(dr.ceil(dr.maximum(t_out - t_in, 0.0) / step))

    def body(k, t, met, carving):
        idx = _voxel((dr.fma(direction, t, origin) - lo) / ext, res)
        occupied = dr.gather(mi.Float, occ, idx) > 0.5
        lit_ok = dr.gather(mi.Float, free, idx) > 0.5
        carve = carving & occupied & lit_ok
        dr.scatter(carved, 1.0, idx, carve)
        carving &= ~(occupied & ~lit_ok)
        reached = occupied if near is None else dr.gather(mi.Float, near, idx) > 0.5
        return k + 1, t + step, met | reached, carving

    # A lane is done at its segment's end, or once it has met the hull and stopped
    # carving: nothing after that can change its outputs, so it leaves the loop.
    state = (mi.UInt32(0), t_in + 0.5 * step, dr.zeros(mi.Bool, dr.width(origin)), mi.Bool(dark))
    _, _, met, _ = dr.while_loop(state, lambda k, t, met, carving: (k < n) & (carving | ~met),
                                 body)
    return met


def _agreed(seen, floor_points, t_receiver, grid: DensityGrid, share: float):
    """``seen`` where at least ``share`` of the rays reaching the same floor cell (a voxel's
    footprint) are seen: floor under an object is reached clear only by the few rays that
    graze it through carving's own errors, open floor by most."""
    points = np.stack([np.asarray(floor_points.x), np.asarray(floor_points.y),
                       np.asarray(floor_points.z)], axis=1)
    on_floor = np.isfinite(np.asarray(t_receiver))
    # Cells over three times the bounds' extent per axis; rays beyond share the edge cells.
    cell = np.clip(np.floor((points - grid.bounds.lo) / (grid.extent / grid.res)), -grid.res,
                   2 * grid.res - 1).astype(np.int64) + grid.res
    side = 3 * grid.res
    index = (cell[:, 2] * side + cell[:, 1]) * side + cell[:, 0]
    reaching = np.bincount(index, weights=on_floor.astype(np.float64), minlength=side**3)
    clear = np.asarray(seen)
    agreeing = np.bincount(index, weights=clear.astype(np.float64), minlength=side**3)
    return bool_array(clear & (agreeing[index] >= share * np.maximum(reaching[index], 1.0)))


def hull_met(occ, origin, direction, t_stop, bounds: Bounds, res: int):
    """Whether each camera ray meets an occupied voxel of ``occ`` before ``t_stop`` (mi.Bool)."""
    import mitsuba as mi

    n = dr.width(origin)
    none = dr.zeros(mi.Float, res**3)
    return _camera_pass(occ, none, dr.zeros(mi.Float, res**3), origin, direction,
                        dr.zeros(mi.Bool, n), t_stop, bounds, res,
                        DensityGrid(bounds, res).voxel_size / 2)


def pixel_factor(frames: FrameSet, bounds: Bounds, voxel_size: float) -> int:
    """How many times wider than the working pixels carving's evidence pixels must be.

    A pixel whose 3 x 3 neighbourhood is uniform is trusted only as far as the
    neighbourhood covers at least a carving voxel: with smaller pixels, lit floor points
    right at a cast shadow's edge send light paths that graze the object and carve the
    voxels they pass through, and each such hole in the hull lets later rounds see
    through the object (measured: bunny_lights8 at 128 px, 48^3, carved 17 283 of the
    17 447 voxel centres inside the bunny; at 64 px, 1). The pixel's width is taken at the
    nearest point of the bounds from the nearest camera (the smallest footprint).
    """
    centres = frames.cameras[:, :3, 3]
    nearest = np.clip(centres, bounds.lo, bounds.hi)
    distance = float(np.linalg.norm(centres - nearest, axis=1).min())
    intr = frames.intrinsics
    footprint = distance / max(intr.fl_x, intr.fl_y)
    if footprint <= 0:  # a camera inside the bounds: no footprint bound, keep the pixels
        return 1
    return max(1, int(np.ceil(voxel_size / footprint - 1e-6)))


def certain_pixels(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lit, dark) pixels whose 3 x 3 neighbourhood is uniformly lit or dark, bool (F, h, w)."""
    dark = masks > 0.5
    lo = ndimage.minimum_filter(dark, size=(1, 3, 3))
    hi = ndimage.maximum_filter(dark, size=(1, 3, 3))
    uniform_cover = ndimage.minimum_filter(np.abs(masks - 0.5), size=(1, 3, 3)) > 0.45
    return (~hi) & uniform_cover, lo & uniform_cover


def shadow_volume(frames: FrameSet, light_index: int, light: Light, receivers: list[Receiver],
                  points, coverage, dark_fraction: float = 0.0) -> object:
    """Which voxel centres lie in the light's shadow volume (mi.Bool per point).

    A voxel is in it when its light ray goes on to a floor point that no camera
    sees, or that more than ``dark_fraction`` of the cameras that see it see dark
    (0: any one camera, the conservative choice).

    Parameters
    ----------
    points : mi.Point3f
        Voxel centres.
    coverage : mi.Float
        Working-resolution mask coverage of all frames, flattened (F * h * w).
    """
    import mitsuba as mi

    from ..model.jit import point3, vector3

    n = dr.width(points)
    if light.type == "directional":
        direction = dr.zeros(mi.Vector3f, n) + vector3(light.direction)
    else:
        direction = dr.normalize(points - point3(light.position))
    t_floor, _ = receiver_hit(points, direction, receivers)  # onward from the voxel
    on_floor = dr.isfinite(t_floor)
    f = dr.fma(direction, dr.select(on_floor, t_floor, 0.0), points)
    seen = dr.zeros(mi.Float, n)
    dark = dr.zeros(mi.Float, n)
    dr.eval(f, on_floor)
    intr = frames.intrinsics
    for frame in np.flatnonzero(frames.train & (frames.frame_light == light_index)):
        # One small kernel per frame, the same for every frame: the camera and the frame's
        # offset are opaque. (Left lazy with literal cameras, all frames became one kernel
        # of ~37k operations that took LLVM 26 s to compile with 8 lights.)
        w2c = mi.Matrix4f(np.linalg.inv(frames.cameras[frames.frame_camera[frame]])
                          .astype(np.float32))
        dr.make_opaque(w2c)
        offset = dr.opaque(mi.UInt32, int(frame) * frames.n_pixels)
        q = w2c @ mi.Point4f(f.x, f.y, f.z, 1.0)
        depth = -q.z
        u = intr.cx + intr.fl_x * q.x / dr.maximum(depth, 1e-9)
        v = intr.cy - intr.fl_y * q.y / dr.maximum(depth, 1e-9)
        inside = on_floor & (depth > 0) & (u >= 0) & (u < intr.w) & (v >= 0) & (v < intr.h)
        pix = mi.UInt32(dr.clip(v, 0, intr.h - 1)) * intr.w + mi.UInt32(dr.clip(u, 0, intr.w - 1))
        cov = dr.gather(mi.Float, coverage, offset + pix, inside)
        seen += dr.select(inside, 1.0, 0.0)
        dark += dr.select(inside & (cov > 0.01), 1.0, 0.0)
        dr.eval(seen, dark)
    return (seen == 0) | (dark > dark_fraction * seen)


def _evidence_rays(frames: FrameSet, sel: np.ndarray, receivers, lit_px, dark_px) -> tuple:
    """The camera rays of frames ``sel`` with what carving needs of them, made once.

    Returns ``(origin, direction, t_receiver, dark, floor_point, lit_floor)`` as JIT
    arrays: every round marches the same rays, so they are not rebuilt per round.
    """

    origins, directions = frames.rays()
    pix = (frames.frame_camera[sel, None] * frames.n_pixels + np.arange(frames.n_pixels)).ravel()
    o, d = point_array(origins[pix]), vector_array(directions[pix])
    t_recv, _ = receiver_hit(o, d, receivers)
    floor_points = dr.fma(d, dr.select(dr.isfinite(t_recv), t_recv, 0.0), o)
    lit_floor = bool_array(lit_px[sel]) & dr.isfinite(t_recv)
    rays = (o, d, t_recv, bool_array(dark_px[sel]), floor_points, lit_floor)
    dr.eval(rays)
    return rays


def carve(frames: FrameSet, lights: list[Light], receivers: list[Receiver], bounds: Bounds,
          res: int, iterations: int, progress=None, dark_fraction: float = 0.0,
          shadow_volume_start: bool = True, sight_clearance: int = 0,
          floor_consensus: float = 0.0) -> np.ndarray:
    """The carved hull: occupancy of ``res^3`` voxels over ``bounds``, bool [z, y, x].

    ``dark_fraction`` > 0 trades conservativeness for tightness in the initial
    shadow volume (see :func:`shadow_volume`); it is used only to find bounds. Without
    ``shadow_volume_start`` the rounds start from the full box: slower to tighten, but
    free of the shadow volume's premise (an object's shadowed floor is seen dark or not
    at all), which an object lit on top whose shadow falls under itself breaks.
    ``sight_clearance`` > 0 takes a lit pixel to see the receiver only when its ray
    passes that many voxels clear of the hull: a light path that grazes the object
    carves a voxel of it, and a ray let through that hole carves the next light path
    deeper, round after round. ``floor_consensus`` > 0 slows the same chain another way: a
    lit floor point's light path is carved only where at least that share of the rays
    that reach its floor cell (a carving voxel's footprint) reach it clear of the hull.
    """
    import mitsuba as mi

    grid = DensityGrid(bounds, res)
    frames = frames.coarsened(pixel_factor(frames, bounds, grid.voxel_size))
    coverage = float_array(frames.masks)
    inside = dr.full(mi.Bool, True, res**3)
    n_cameras = len(np.unique(frames.frame_camera[frames.train]))
    lights_for_volume = np.unique(frames.frame_light[frames.train]) \
        if shadow_volume_start and n_cameras >= MIN_CAMERAS_FOR_SHADOW_VOLUME else []
    for light_index in lights_for_volume:
        inside &= shadow_volume(frames, int(light_index), lights[light_index], receivers,
                                grid.node_positions(), coverage, dark_fraction)
    occ = dr.select(inside, 1.0, 0.0)
    step = grid.voxel_size / 2
    lit_px, dark_px = certain_pixels(frames.masks)
    maps, rays = {}, {}
    for l in np.unique(frames.frame_light):
        sel = np.flatnonzero(frames.train & (frames.frame_light == l))
        if len(sel) == 0:
            continue
        maps[l] = DeepShadowMap(lights[l], bounds, 2 * res, step, receivers)
        rays[l] = _evidence_rays(frames, sel, receivers, lit_px, dark_px)
    nodes = grid.node_positions()
    for _ in range(iterations):
        before = float(dr.sum(occ)[0])
        carved = dr.zeros(mi.Float, res**3)
        sigma = occ * (OPAQUE_PER_VOXEL / grid.voxel_size)
        near = None if sight_clearance == 0 else float_array(ndimage.maximum_filter(
            np.asarray(occ).reshape((res,) * 3), size=2 * sight_clearance + 1).ravel())
        for light_index, smap in maps.items():
            marched = smap.build(sigma, res)
            free = dr.select(marched.visibility(nodes, 1.5 * grid.voxel_size) > 0.5, 1.0, 0.0)
            o, d, t_recv, dark, floor_points, lit_floor = rays[light_index]
            met = _camera_pass(occ, free, carved, o, d, dark, t_recv, bounds, res, step, near)
            seen = lit_floor & ~met
            if floor_consensus > 0:
                seen = _agreed(seen, floor_points, t_recv, grid, floor_consensus)
            _light_paths(carved, floor_points, lights[light_index], bounds, res, step, seen)
        occ = dr.select(carved > 0, 0.0, occ)
        dr.eval(occ)
        after = float(dr.sum(occ)[0])
        if progress is not None:
            progress(after / res**3)
        if after == before:
            break
    return np.asarray(occ).reshape((res,) * 3) > 0.5
