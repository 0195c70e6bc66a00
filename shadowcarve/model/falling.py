"""The ``falling`` shadow bias: skip a lit face's own density ramp, however oblique.

A camera sample on a lit face sits inside that face's density ramp, and the ramp's own
density toward the light would shadow it. Toward the light, a lit face's density falls;
toward a face turned away (or into a solid's inside) it rises or stays. So the bias at a
node is the length of the light path from it along which the density keeps falling, and
the optical depth counts from there on: a lit face's ramp is skipped at any angle (the
oblique rule's ``1 / cos`` grows without bound at grazing light and is capped), while a
face turned away, the inside of a solid and a separate occluder beyond the first
minimum all still shadow.
"""

from __future__ import annotations

import drjit as dr
import numpy as np

from .grid import DensityGrid
from .jit import opaque_float, opaque_uint, point3, vector3

#: Along the walk, a sample must be below the last one by this fraction of it to count
#: as falling: flat density (a solid's inside, empty space) ends the walk.
FALL_TOLERANCE = 1e-3
#: Samples per voxel along the walk.
STEPS_PER_VOXEL = 2


def falling_length(sigma, grid: DensityGrid, idx, x, to_light,
                   max_voxels: float | None = None):
    """Length of the light path along which the density falls, at nodes ``idx``.

    Parameters
    ----------
    sigma : mi.Float, shape (res**3,)
        Node densities ([z, y, x], x fastest); read detached.
    grid : DensityGrid
        Their geometry.
    idx : mi.UInt32
        The nodes to walk from, at world positions ``x`` (mi.Point3f).
    to_light : mi.Vector3f
        Direction from each node toward the light (any length).
    max_voxels : float, optional
        The walk's longest length, in voxels of ``grid``; by default the box's diagonal
        (the walk ends where the density stops falling, in empty space at the latest).

    Returns
    -------
    mi.Float
        The walked length (world units; a multiple of the step, ``voxel / 2``): 0 where
        the density does not fall toward the light from the node.
    """
    import mitsuba as mi

    res = grid.res
    step = grid.voxel_size / STEPS_PER_VOXEL
    if max_voxels is None:
        max_voxels = float(np.linalg.norm(grid.extent)) / grid.voxel_size
    count = max(int(np.ceil(max_voxels * STEPS_PER_VOXEL)), 0)
    with dr.suspend_grad():
        values = dr.detach(sigma)
        texture = mi.Texture3f(mi.TensorXf(values, shape=(res, res, res, 1)),
                               filter_mode=dr.FilterMode.Linear,
                               wrap_mode=dr.WrapMode.Clamp)
        lo, inv_extent = point3(grid.bounds.lo), vector3(1.0 / grid.extent)
        direction = dr.normalize(dr.detach(to_light)) * opaque_float(step)
        keep, step_length = opaque_float(1.0 - FALL_TOLERANCE), opaque_float(step)
        last_step = opaque_uint(count)
        start = dr.gather(mi.Float, values, idx)

        def cond(k, last, length, falling):
            return falling & (k <= last_step)

        def body(k, last, length, falling):
            u = (dr.fma(direction, mi.Float(k), x) - lo) * inv_extent
            inside = dr.all((u >= 0.0) & (u <= 1.0))
            value = dr.select(inside, texture.eval(mi.Point3f(u))[0], 0.0)
            falling = value < last * keep
            last = dr.select(falling, value, last)
            length = dr.select(falling, mi.Float(k) * step_length, length)
            return k + 1, last, length, falling

        state = (mi.UInt32(1), start, dr.zeros(mi.Float, dr.width(idx)), start > 0.0)
        _, _, length, _ = dr.while_loop(state, cond, body, label="falling_bias")
        dr.eval(length)
    return length
