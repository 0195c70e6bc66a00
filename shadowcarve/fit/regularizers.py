"""Regularisers of the density grid (all differentiable Dr.Jit expressions).

- ``tv``: total variation of the raw grid, mean squared difference between
  neighbouring nodes. Smooths the field, suppresses floaters.
- ``sparsity``: ``mean(alpha)``: prefers less occupied space. Space that no
  observation needs (the region under an object that no light reaches and
  every camera sees against the object's own shadow) empties; enclosed
  cavities that it hollows out are filled again when the mesh is extracted.
- ``binary``: ``mean(alpha (1 - alpha))`` with ``alpha = 1 - exp(-sigma h)`` the
  opacity of one voxel: zero for empty or opaque voxels, largest for
  half-transparent ones, so it pushes the field toward a solid/empty partition
  that marching cubes can cut cleanly.
"""

from __future__ import annotations

import drjit as dr


def total_variation(raw, res: int):
    """Mean squared difference of ``raw`` (size res^3, [z, y, x]) between neighbours."""
    import mitsuba as mi

    if res < 2:
        return mi.Float(0.0)
    idx = dr.arange(mi.UInt32, res**3)
    x, y, z = idx % res, (idx // res) % res, idx // (res * res)
    total = mi.Float(0.0)
    for coord, stride in ((x, 1), (y, res), (z, res * res)):
        nxt = dr.select(coord + 1 < res, idx + stride, idx)
        total += dr.mean(dr.square(dr.gather(mi.Float, raw, nxt) - raw))
    return total / 3.0


def binary(sigma, voxel_size: float):
    """``mean(alpha (1 - alpha))`` of the voxels' opacities."""
    alpha = 1.0 - dr.exp(-sigma * voxel_size)
    return dr.mean(alpha * (1.0 - alpha))


def sparsity(sigma, voxel_size: float):
    """``mean(alpha)`` of the voxels' opacities."""
    return dr.mean(1.0 - dr.exp(-sigma * voxel_size))
