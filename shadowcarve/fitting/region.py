"""Where to reconstruct, derived from the data: the start region of carving, and bounds.

The seed tuned its volume bounds per object by hand. Here the start region is
the part of space in front of the receivers that most training cameras see,
around the point the cameras look at; carving then shrinks it to a hull whose
box (plus a margin) becomes the reconstruction bounds.
"""

from __future__ import annotations

import numpy as np

from ..cameras import project
from ..elements import Bounds, Receiver
from ..model.rays import receiver_distance
from .frames import FrameSet

#: A point must be inside the image of this fraction of training cameras.
SEEN_FRACTION = 0.5


def look_at_point(cameras: np.ndarray, receivers: list[Receiver]) -> np.ndarray:
    """Least-squares meeting point of the cameras' optical axes, shape (3,).

    With one camera (or parallel axes): where its axis meets the first receiver,
    or 3 units in front of it.
    """
    origins, axes = cameras[:, :3, 3], -cameras[:, :3, 2]
    if len(cameras) >= 2:
        a = np.zeros((3, 3))
        b = np.zeros(3)
        for o, d in zip(origins, axes):
            proj = np.eye(3) - np.outer(d, d)
            a += proj
            b += proj @ o
        if np.linalg.cond(a) < 1e6:
            return np.linalg.solve(a, b)
    o, d = origins[0], axes[0]
    t = float(receiver_distance(o, d, receivers, bounded=False)[0])
    return o + (t if np.isfinite(t) else 3.0) * d


def start_region(frames: FrameSet, receivers: list[Receiver], samples: int = 24) -> Bounds:
    """The box carving starts from.

    A cube around :func:`look_at_point` with half-size the median camera distance,
    cut at axis-aligned receivers (nothing is reconstructed behind the floor), then
    shrunk to the box of lattice points that at least half the training cameras see.
    """
    train_cams = frames.cameras[np.unique(frames.frame_camera[frames.train])]
    centre = look_at_point(train_cams, receivers)
    radius = float(np.median(np.linalg.norm(train_cams[:, :3, 3] - centre, axis=1)))
    lo, hi = centre - radius, centre + radius
    for rec in receivers:
        axis = int(np.argmax(np.abs(rec.normal)))
        if abs(rec.normal[axis]) > 0.999:  # axis-aligned: keep the side the cameras are on
            level = rec.center[axis]
            if np.median(train_cams[:, axis, 3]) > level:
                lo[axis] = max(lo[axis], level)
            else:
                hi[axis] = min(hi[axis], level)
    grid = np.stack(np.meshgrid(*[np.linspace(lo[i], hi[i], samples) for i in range(3)],
                                indexing="ij"), -1).reshape(-1, 3)
    seen = np.zeros(len(grid))
    intr = frames.intrinsics
    for c2w in train_cams:
        uv = project(intr, c2w, grid)
        seen += (uv[:, 0] >= 0) & (uv[:, 0] <= intr.w) & (uv[:, 1] >= 0) & (uv[:, 1] <= intr.h)
    keep = grid[seen >= SEEN_FRACTION * len(train_cams)]
    if len(keep) == 0:
        return Bounds(tuple(lo), tuple(hi))
    step = (hi - lo) / (samples - 1)
    return Bounds(tuple(np.maximum(keep.min(0) - step, lo)), tuple(np.minimum(keep.max(0) + step, hi)))


def hull_bounds(occupancy: np.ndarray, bounds: Bounds, margin: float) -> Bounds:
    """Box of the occupied voxels of a hull grid ([z, y, x]) grown by ``margin`` of its extent."""
    res = occupancy.shape[0]
    idx = np.argwhere(occupancy)
    if len(idx) == 0:
        return bounds
    lo_b, ext = np.asarray(bounds.lo), np.asarray(bounds.hi) - np.asarray(bounds.lo)
    lo = lo_b + idx.min(0)[::-1] / res * ext
    hi = lo_b + (idx.max(0)[::-1] + 1) / res * ext
    pad = margin * (hi - lo).max() + ext / res
    return Bounds(tuple(np.maximum(lo - pad, lo_b)), tuple(np.minimum(hi + pad, lo_b + ext)))
