"""Attached shadows: a surface that faces away from the light is dark whatever lies beyond.

The masks call a pixel shadowed when its surface is occluded *or* lit from the other
side (``synth``, ``fitting/mesh_masks.py``). A density field shows the second only
through occlusion: the light path from a sample on a face turned away from the light
crosses the object's own body. The transmittance test skips the first
``shadow_bias_voxels`` of that path (without the skip a lit surface shadows itself), so
a part thinner than the skip along the light (a leg, a wire, a plate's rim) can never
be dark on its far side, and the fit explains those dark pixels by material elsewhere.

This term reads the orientation directly. At each grid node the outward normal is
``n = -grad(sigma) / |grad(sigma)|`` (central differences in world units) and the node's
visibility is multiplied by

    1 - s (1 - f),   f = 1/2 + 1/2 tanh(SHARPNESS n.l),   s = q^2 / (q^2 + MIN_STEP^2)

with ``l`` the unit direction toward the light and ``q = |grad(sigma)| h^2`` the change of
optical depth per voxel across one voxel: ``f`` is near 1 on faces turned to the light
and near 0 on faces turned away, and ``s`` is near 1 on a surface and near 0 where the
density hardly changes (inside a solid, in empty space: nothing to orient). Both are
smooth, so the factor is differentiable in the density (and finite-difference checked):
a dark pixel on a lit face can turn the face as well as move it.
"""

from __future__ import annotations

import drjit as dr
import numpy as np

from ..elements import Light
from .grid import DensityGrid
from .jit import opaque_float, point3, vector3

SHARPNESS = 4.0
"""Slope of the facing factor in n.l: 0.12 at n.l = -1/4, 0.88 at 1/4."""

MIN_STEP = 0.1
"""Change of optical depth per voxel across one voxel at which a node counts half as a
surface (an opaque face changes it by about 2)."""


def facing(grid: DensityGrid, sigma, light: Light):
    """Attached-shadow factor at every node of ``grid`` for ``light`` (mi.Float, res**3).

    Parameters
    ----------
    grid : DensityGrid
        The marched grid (its geometry).
    sigma : mi.Float
        Extinction at its nodes; the factor is differentiable in it.
    light : Light
    """
    import mitsuba as mi

    res = grid.res
    idx = dr.arange(mi.UInt32, res**3)
    coord = (idx % res, (idx // res) % res, idx // (res * res))
    spacing = grid.extent / res
    grad = []
    for axis, stride in enumerate((1, res, res * res)):
        c = coord[axis]
        up = dr.select(c + 1 < res, idx + stride, idx)
        down = dr.select(c > 0, idx - stride, idx)
        span = mi.Float(dr.select(c + 1 < res, 1, 0) + dr.select(c > 0, 1, 0))
        delta = dr.gather(mi.Float, sigma, up) - dr.gather(mi.Float, sigma, down)
        grad.append(delta / (dr.maximum(span, 1.0) * float(spacing[axis])))
    g = mi.Vector3f(*grad)
    p = grid.node_positions()
    if light.type == "directional":
        to_light = -vector3(light.direction)
    else:
        to_light = dr.normalize(point3(light.position) - p)
    h2 = grid.voxel_size ** 2
    q2 = dr.squared_norm(g) * (h2 * h2)
    cos = -dr.dot(g, to_light) * dr.rsqrt(dr.maximum(dr.squared_norm(g), 1e-30))
    f = 0.5 + 0.5 * dr.tanh(SHARPNESS * cos)
    surface = q2 / (q2 + opaque_float(MIN_STEP**2))
    return 1.0 - surface * (1.0 - f)


def facing_numpy(sigma: np.ndarray, extent, light: Light, bounds_lo) -> np.ndarray:
    """NumPy twin of :func:`facing` for a (res, res, res) [z, y, x] extinction grid."""
    res = sigma.shape[0]
    spacing = np.asarray(extent, float) / res
    gz, gy, gx = np.gradient(sigma.astype(np.float64), spacing[2], spacing[1], spacing[0])
    g = np.stack([gx, gy, gz], -1)
    h = float(np.min(extent)) / res
    norm = np.linalg.norm(g, axis=-1)
    ax = (np.arange(res) + 0.5) / res
    zz, yy, xx = np.meshgrid(ax, ax, ax, indexing="ij")
    p = np.asarray(bounds_lo) + np.stack([xx, yy, zz], -1) * np.asarray(extent)
    if light.type == "directional":
        to_light = np.broadcast_to(-np.asarray(light.direction), p.shape)
    else:
        to_light = np.asarray(light.position) - p
        to_light = to_light / np.linalg.norm(to_light, axis=-1, keepdims=True)
    cos = -(g * to_light).sum(-1) / np.maximum(norm, 1e-15)
    f = 0.5 + 0.5 * np.tanh(SHARPNESS * cos)
    q2 = (norm * h * h) ** 2
    surface = q2 / (q2 + MIN_STEP**2)
    return 1.0 - surface * (1.0 - f)
