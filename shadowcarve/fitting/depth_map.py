"""The fit for one camera: its depth map, coarse to fine (``method = "depth_map"``).

A single camera sees one surface point per pixel, and the shadows its masks show are
cast by that surface and its continuation beyond the frame; what lies below the seen
surface casts no shadow the camera can tell apart. So the fit's unknown is the camera's
depth map over the image and a margin (``model/depthmap.py``), started flat on the floor
(or the box's bottom) and raised where the masks show shadow: space seen lit and never
shadowed stays empty, as the density fit's start from empty space does.

Each stage fits the nodes at one spacing in view pixels, with the horizon test's
softness and the targets' smoothing tied to it, like the density fit's sigma schedule;
between stages the nodes are resampled linearly. The step size is a height change per
node spacing, so a step changes the surface's slope by the same amount at every stage.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import drjit as dr
import numpy as np
from skimage.transform import resize

from ..cameras import project
from ..elements import Bounds
from ..model.depthmap import DepthGrid, DepthMapShadows
from ..model.grid import DensityGrid
from ..model.jit import float_array
from .config import DepthMapConfig
from .frames import FrameSet, working_width
from .metrics import mask_metrics
from .optim import Adam
from .trainer import History


@dataclass
class DepthMapResult:
    """A fitted depth map and what the rest of the pipeline reads from it."""

    grid: DepthGrid
    theta: np.ndarray
    """Node values, float (nv, nu): height above the far plane over the depth range."""
    frames: FrameSet
    """What it was fitted to (the masks' own resolution)."""
    lights: np.ndarray
    """Point light positions, (L, 3)."""
    history: History = field(default_factory=History)
    heldout: dict = field(default_factory=dict)
    """Held-out ``mask_iou`` and ``pixel_error`` of the model's own shadows."""
    heldout_masks: np.ndarray | None = None
    """Those shadows, binary, bool (n, h, w) in the order of ``frames.heldout``."""
    stages: tuple = ()
    """The stages that ran (``used_stages``)."""

    def z_depth(self) -> np.ndarray:
        """The camera's z-depth at every view pixel (h, w)."""
        return self.grid.pixel_depth(self.theta)


def view_grid(frames: FrameSet, bounds: Bounds) -> DepthGrid:
    """Nodes one view pixel apart over the bounds as the camera sees them (never less
    than the image), between the depths of the bounds' nearest and farthest corners."""
    intr, c2w = frames.intrinsics, frames.cameras[0]
    lo, hi = np.array(bounds.lo), np.array(bounds.hi)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    depths = (corners - c2w[:3, 3]) @ (-c2w[:3, 2])
    uv = project(intr, c2w, corners)
    u_range = (min(float(uv[:, 0].min()), 0.0), max(float(uv[:, 0].max()), float(intr.w)))
    v_range = (min(float(uv[:, 1].min()), 0.0), max(float(uv[:, 1].max()), float(intr.h)))
    shape = (round(v_range[1] - v_range[0]), round(u_range[1] - u_range[0]))
    return DepthGrid(intr, c2w, u_range, v_range, shape, float(depths.min()),
                     float(depths.max()))


def hull_heights(hull: np.ndarray, bounds: Bounds, grid: DepthGrid,
                 samples: int = 256) -> np.ndarray:
    """The carved hull's top as the camera sees it: each node's height (theta) where its
    camera ray first enters the hull, 0 where it misses; float (nv, nu).

    The hull contains the object, so its top is at or above the surface, and starting
    there the masks only lower it: carving from the outside in."""
    u, v = grid.node_uv()
    res = np.array(hull.shape[::-1])
    lo, hi = np.array(bounds.lo), np.array(bounds.hi)
    theta = np.zeros(grid.shape)
    found = np.zeros(grid.shape, bool)
    for t in np.linspace(1.0, 0.0, samples):  # from the near plane down
        points = grid.points(u, v, grid.depth(np.full(grid.shape, t)))
        cell = np.floor((points - lo) / (hi - lo) * res).astype(int)
        inside = np.all((cell >= 0) & (cell < res), axis=-1)
        cell = np.clip(cell, 0, res - 1)
        hit = inside & hull[cell[..., 2], cell[..., 1], cell[..., 0]] & ~found
        theta[hit], found = t, found | hit
    return theta.astype(np.float32)


def depth_heights(z: np.ndarray, grid: DepthGrid) -> np.ndarray:
    """Each node's height (theta) of a z-depth map (h, w) at the node's pixel position,
    the nearest pixel's outside the image; float (nv, nu) in [0, 1]."""
    from scipy.ndimage import map_coordinates

    u, v = grid.node_uv()
    z_nodes = map_coordinates(np.asarray(z, np.float64), [v - 0.5, u - 0.5], order=1,
                              mode="nearest")
    return np.clip((grid.far - z_nodes) / (grid.far - grid.near), 0.0, 1.0).astype(np.float32)


def _stage_grid(base: DepthGrid, node_px: float) -> DepthGrid:
    return base.resized((max(4, round(base.shape[0] / node_px)),
                         max(4, round(base.shape[1] / node_px))))


def fit_depth_map(frames: FrameSet, lights: np.ndarray, bounds: Bounds, cfg: DepthMapConfig,
                  seed: int = 0, on_stage=None, on_step=None,
                  max_thin: float = 0.25, hull: np.ndarray | None = None,
                  start_depth: np.ndarray | None = None) -> DepthMapResult:
    """Fit the depth map of ``frames``' one camera to its training masks.

    Parameters
    ----------
    frames
        At the data's own resolution, one camera.
    lights : numpy.ndarray, shape (L, 3)
        Point light positions.
    bounds
        The box the surface lies in.
    cfg
        The schedule and step sizes.
    on_stage, on_step
        Progress: ``on_stage(k, stage)``, ``on_step(k, i, record)``.
    max_thin
        ``data.max_thin_fraction``, for :func:`used_stages`.
    hull : numpy.ndarray, optional
        A carved hull (bool [z, y, x] over ``bounds``) to start from
        (:func:`hull_heights`); without one the start is flat on the far plane.
    start_depth : numpy.ndarray, optional
        A z-depth per view pixel (h, w) to refine instead (:func:`depth_heights`): only
        the finest stage runs.
    """
    rng = np.random.default_rng(seed)
    base = view_grid(frames, bounds)
    stages = used_stages(frames, cfg, max_thin)
    if start_depth is not None:
        stages = stages[-1:]
    train = np.flatnonzero(frames.train)
    n_px = frames.n_pixels
    per_step = min(cfg.lights_per_step, len(train))
    theta, history, t0 = None, History(), time.perf_counter()
    for k, stage in enumerate(stages):
        if on_stage is not None:
            on_stage(k, stage)
        start = time.perf_counter()
        grid = _stage_grid(base, stage.node_px)
        if theta is None:
            theta = depth_heights(start_depth, grid) if start_depth is not None else \
                np.zeros(grid.shape, np.float32) if hull is None else \
                hull_heights(hull, bounds, grid)
        else:
            theta = np.clip(resize(theta, grid.shape, order=1, mode="edge"), 0.0, 1.0)
        model = DepthMapShadows(grid, lights, stage.samples)
        targets = frames.targets(stage.sigma_px)
        param, adam = float_array(theta), Adam(grid.size, cfg.beta1, cfg.beta2)
        lr0 = cfg.lr * stage.node_px / stages[0].node_px
        for i in range(stage.iterations):
            chosen = rng.choice(train, per_step, replace=False)
            pixels = np.tile(np.arange(n_px), per_step)
            light_of = np.repeat(frames.frame_light[chosen], n_px)
            target = float_array(targets[chosen])
            dr.enable_grad(param)
            shadow = model.shadow(param, pixels, light_of, stage.tau, rng.random(len(pixels)))
            loss = dr.mean(dr.square(shadow - target))
            if cfg.slope_change > 0:
                dr.backward(loss + cfg.slope_change * model.slope_change(param))
            else:
                dr.backward(loss)
            lr = lr0 * (1.0 - (1.0 - cfg.lr_decay) * i / max(1, stage.iterations))
            param = adam.step(param, dr.grad(param), lr)
            if cfg.area_step > 0:  # outside Adam, as regularizers.surface_area_step says why
                param = param - area_step(model, param, lr * cfg.area_step)
            param = dr.clip(param, 0.0, 1.0)
            dr.eval(param)
            record = {"stage": k, "step": i + 1, "loss": float(loss[0]),
                      "mask_loss": float(loss[0]), "time": time.perf_counter() - t0}
            history.steps.append(record)
            if on_step is not None:
                on_step(k, i, record)
        theta = np.asarray(param, np.float32).reshape(grid.shape)
        history.stage_times.append(time.perf_counter() - start)
    result = DepthMapResult(grid, theta, frames, lights, history, stages=stages)
    which = np.flatnonzero(frames.heldout)
    result.heldout_masks = predicted_masks(result, frames, lights, which, stages[-1])
    if len(which):
        result.heldout = mask_metrics(result.heldout_masks, frames.full_masks[which])
    return result


def area_step(model: DepthMapShadows, theta, size: float):
    """A plain-gradient step down the surface's area (``model.surface_area``), to
    subtract from ``theta``: ``size`` where the gradient is at its RMS over the nodes."""
    import mitsuba as mi

    theta = mi.Float(dr.detach(theta))
    dr.enable_grad(theta)
    dr.backward(model.surface_area(theta))
    grad = dr.grad(theta)
    rms = dr.sqrt(dr.mean(dr.square(grad)))
    step = grad * (size / dr.maximum(rms, 1e-30))
    dr.eval(step)
    return dr.detach(step)


def used_stages(frames: FrameSet, cfg: DepthMapConfig, max_thin: float) -> tuple:
    """``cfg.stages`` without those whose nodes are closer than the masks' working pixel
    (with ``cfg.finest_from_masks``; the first stage always stays)."""
    if not cfg.finest_from_masks:
        return tuple(cfg.stages)
    masks = frames.full_masks[::max(1, len(frames.full_masks) // 24)]
    finest = frames.intrinsics.w / working_width(masks, 32, max_thin)
    kept = tuple(s for s in cfg.stages if s.node_px >= finest * (1 - 1e-6))
    return kept or tuple(cfg.stages[:1])


def predicted_masks(result: DepthMapResult, frames: FrameSet, lights: np.ndarray,
                    which: np.ndarray, stage) -> np.ndarray:
    """Binary shadow masks the depth map predicts for frames ``which``, bool (n, h, w)."""
    model = DepthMapShadows(result.grid, lights, stage.samples)
    param = float_array(result.theta)
    n_px = frames.n_pixels
    out = []
    for i in which:
        s = model.shadow(param, np.arange(n_px), np.full(n_px, frames.frame_light[i]),
                         stage.tau)
        out.append(np.asarray(s).reshape(frames.intrinsics.h, frames.intrinsics.w) > 0.5)
    return np.stack(out) if out else np.zeros((0, frames.intrinsics.h, frames.intrinsics.w), bool)


def signed_depth(result: DepthMapResult, bounds: Bounds, res: int) -> np.ndarray:
    """How far below the surface each lattice node of ``bounds`` lies along the camera's
    axis, as a share of the depth range (positive: inside), float [z, y, x] at ``res``.

    Nodes under the floor part of the map (height below half a percent of the range)
    count as outside, so the solid is the object without the floor it stands on."""
    g = result.grid
    axes = [lo + (np.arange(res) + 0.5) / res * (hi - lo) for lo, hi in zip(bounds.lo, bounds.hi)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    points = np.stack([x, y, z], -1).reshape(-1, 3)
    c2w = g.c2w
    depth = (points - c2w[:3, 3]) @ (-c2w[:3, 2])
    uv = project(g.intr, c2w, points)
    theta = g.theta_at(result.theta, uv[:, 0], uv[:, 1])
    surface = g.depth(theta)
    inside = (depth - surface) / (g.far - g.near)
    inside = np.where(theta > FLOOR_SHARE, inside, -1.0)
    return inside.reshape(res, res, res).astype(np.float32)


#: Heights below this share of the depth range are the floor, not the object.
FLOOR_SHARE = 0.005


def as_density(result: DepthMapResult, bounds: Bounds, res: int) -> DensityGrid:
    """An opaque density grid of the solid under the surface (``density.vol``, the
    undetermined share), at ``res`` per axis."""
    from .carve import OPAQUE_PER_VOXEL

    grid = DensityGrid(bounds, res)
    inside = signed_depth(result, bounds, res) > 0
    sigma = np.where(inside, OPAQUE_PER_VOXEL / grid.voxel_size, 0.0)
    return DensityGrid(bounds, res, grid.activation.raw_for(sigma).astype(np.float32),
                       grid.activation)


def mesh_of(result: DepthMapResult, bounds: Bounds, res: int, smooth_pairs: int = 0):
    """The solid under the surface as a closed mesh: marching cubes of
    :func:`signed_depth` at 0 on a ``res`` lattice (sub-voxel: the field is linear in
    depth between nodes)."""
    from .mesh import extract

    return extract(signed_depth(result, bounds, res), bounds, 0.0, smooth_pairs=smooth_pairs)


def nearest_resampled(mask: np.ndarray, res: int) -> np.ndarray:
    """A boolean [z, y, x] grid at ``res`` per axis, nearest neighbour (the carved hull
    at the solid's lattice, for the undetermined share)."""
    idx = (np.arange(res) + 0.5) * mask.shape[0] / res
    idx = np.minimum(idx.astype(int), mask.shape[0] - 1)
    return mask[np.ix_(idx, idx, idx)]
