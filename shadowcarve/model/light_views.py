"""The views a light's deep shadow map is tabulated on, and their rays.

A point or spot light uses up to six cube-map faces (90 degree pinhole views
along +-X, +-Y, +-Z), each cropped to the part of the box it sees, so a light
inside or on the box is covered as well as a distant one. A directional light
uses one orthographic view. Each view is a grid of ``res x res`` light rays with
``slices + 1`` stored optical depths at distances ``r0 + j (r1 - r0) / slices``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..elements import Bounds, Light
from .jit import float_array, point_array, vector_array
from .rays import receiver_distance

# Right and up vectors of the six cube faces, indexed by forward axis and sign.
_FACES = [
    ((1, 0, 0), (0, 0, -1), (0, 1, 0)), ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    ((0, 1, 0), (1, 0, 0), (0, 0, -1)), ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    ((0, 0, 1), (1, 0, 0), (0, 1, 0)), ((0, 0, -1), (-1, 0, 0), (0, 1, 0)),
]


@dataclass(frozen=True)
class LightView:
    """One view of a deep shadow map."""

    perspective: bool
    """Pinhole at ``origin`` (point, spot) or orthographic (directional)."""
    origin: tuple
    """Light position, or a point on the orthographic view's image plane."""
    forward: tuple
    right: tuple
    up: tuple
    window: tuple
    """(u0, u1, v0, v1): the image-plane rectangle covered (tangent units for pinholes)."""
    r_range: tuple
    """(r0, r1): distances from the light (or the plane) covered by the slices."""
    res: int
    """Light rays per side."""
    slices: int
    """Intervals along each ray; ``slices + 1`` optical depths are stored."""


def _box_corners(bounds: Bounds) -> np.ndarray:
    lo, hi = np.asarray(bounds.lo), np.asarray(bounds.hi)
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                     for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def _pad(window, margin):
    u0, u1, v0, v1 = window
    du, dv = (u1 - u0) * margin, (v1 - v0) * margin
    return (u0 - du, u1 + du, v0 - dv, v1 + dv)


def light_views(light: Light, bounds: Bounds, res: int, step: float) -> list[LightView]:
    """The views that cover ``bounds`` for one light.

    Parameters
    ----------
    light
        Point, spot or directional light.
    bounds
        The reconstruction box.
    res
        Light rays per side of each view.
    step
        Target distance between slices (world units).
    """
    corners = _box_corners(bounds)
    margin = 1.5 / res  # one and a half light pixels each side: lookups stay interior
    if light.type == "directional":
        fwd = np.asarray(light.direction, float)
        right = np.cross(fwd, [0.0, 1.0, 0.0] if abs(fwd[1]) < 0.9 else [1.0, 0.0, 0.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        centre = corners.mean(0)
        radius = float(np.linalg.norm(corners[0] - centre))
        origin = centre - fwd * radius * 1.01
        q = corners - origin
        window = _pad((float((q @ right).min()), float((q @ right).max()),
                       float((q @ up).min()), float((q @ up).max())), margin)
        r1 = float((q @ fwd).max())
        slices = max(1, int(np.ceil(r1 / step)))
        return [LightView(False, tuple(origin), tuple(fwd), tuple(right), tuple(up), window,
                          (0.0, r1), res, slices)]
    pos = np.asarray(light.position, float)
    q_corners = corners - pos
    lo, hi = np.asarray(bounds.lo), np.asarray(bounds.hi)
    r0 = float(np.linalg.norm(np.maximum(lo - pos, 0) + np.maximum(pos - hi, 0)))
    r1 = float(np.linalg.norm(q_corners, axis=1).max())
    slices = max(1, int(np.ceil((r1 - r0) / step)))
    views = []
    for fwd, right, up in _FACES:
        fwd, right, up = (np.asarray(a, float) for a in (fwd, right, up))
        z = q_corners @ fwd
        if np.all(z <= 0):
            continue  # the box is entirely behind this face
        if np.any(z <= 1e-9):
            window = (-1.0, 1.0, -1.0, 1.0)  # the box straddles the face's plane
        else:
            u, v = (q_corners @ right) / z, (q_corners @ up) / z
            window = (max(-1.0, u.min()), min(1.0, u.max()), max(-1.0, v.min()), min(1.0, v.max()))
            if window[0] >= window[1] or window[2] >= window[3]:
                continue
        views.append(LightView(True, tuple(pos), tuple(fwd), tuple(right), tuple(up),
                               _pad(window, margin), (r0, r1), res, slices))
    return views


def rays_for_spacing(light: Light, bounds: Bounds, spacing: float) -> int:
    """Light rays per side of each of a light's views enough to space them at most
    ``spacing`` world units apart wherever they cross ``bounds``: in the widest view, at
    the box's far end (a pinhole's rays spread with distance)."""
    # The windows without their margin; a margin of 1.5 rays each side widens a view of
    # n rays by 3 / n, which 3 more rays than the bare width needs always make up for.
    views = light_views(light, bounds, 1 << 30, float(np.linalg.norm(
        np.asarray(bounds.hi, float) - np.asarray(bounds.lo, float))))
    widest = max(max(v.window[1] - v.window[0], v.window[3] - v.window[2])
                 * (v.r_range[1] if v.perspective else 1.0) for v in views)
    return int(np.ceil(widest / spacing)) + 3


@dataclass
class ViewRays:
    """The light rays of one view in the grid's unit-cube frame (see :class:`Segments`)."""

    origin: object
    direction: object
    t_in: object
    """Box entry distance per ray."""
    t_out: object
    """Box exit distance per ray (< t_in for rays that miss)."""
    t_receiver: object
    """Distance to the first receiver along the ray (inf for none)."""


def view_rays(view: LightView, bounds: Bounds, receivers=()) -> ViewRays:
    """World rays of every pixel of ``view`` (row-major, v then u), in unit-cube form."""
    u0, u1, v0, v1 = view.window
    centres = (np.arange(view.res) + 0.5) / view.res
    uu, vv = np.meshgrid(u0 + centres * (u1 - u0), v0 + centres * (v1 - v0))
    fwd, right, up = (np.asarray(a, float) for a in (view.forward, view.right, view.up))
    offsets = uu.reshape(-1, 1) * right + vv.reshape(-1, 1) * up
    if view.perspective:
        dirs = fwd + offsets
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        origins = np.broadcast_to(np.asarray(view.origin, float), dirs.shape)
    else:
        dirs = np.broadcast_to(fwd, offsets.shape)
        origins = np.asarray(view.origin, float) + offsets
    lo, extent = np.asarray(bounds.lo), np.asarray(bounds.hi) - np.asarray(bounds.lo)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_a = (lo - origins) / dirs
        t_b = (lo + extent - origins) / dirs
    # 0 * inf is NaN for a ray lying in a slab's plane: such a ray is inside that slab.
    t_a = np.nan_to_num(t_a, nan=-np.inf, posinf=np.inf, neginf=-np.inf)
    t_b = np.nan_to_num(t_b, nan=np.inf, posinf=np.inf, neginf=-np.inf)
    t_in = np.maximum(np.minimum(t_a, t_b).max(1), 0.0)
    t_out = np.maximum(t_a, t_b).min(1)
    o_unit, d_unit = (origins - lo) / extent, dirs / extent
    return ViewRays(origin=point_array(o_unit), direction=vector_array(d_unit),
                     t_in=float_array(t_in), t_out=float_array(t_out),
                     t_receiver=float_array(receiver_distance(origins, dirs, receivers)))
