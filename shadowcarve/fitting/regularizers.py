"""Regularisers of the density grid (all differentiable Dr.Jit expressions).

- ``total_variation``: of the raw grid, the mean squared difference between
  neighbouring nodes (``reg.tv``). Smooths the field, suppresses floaters.
- ``surface_area``: the surface area of the opacity field, ``res * mean |grad alpha|``
  with the gradient as differences between neighbouring nodes summed over the three axes
  (an anisotropic total variation, in units of one face of the box). Among the shapes
  that cast the same shadows it prefers the one with the least surface: material added
  toward the light, or a hollow behind a shell, adds surface.
- ``surface_area_step``: a plain-gradient step down that area, taken outside Adam
  (``reg.area_step``).

Both weight each axis's differences by the world area of the voxel face they cross
(:func:`face_weights`): in a box that is not a cube the voxels are not cubes, and counted
per node pair a face across the short axis would cost as much as one several times its
area across a long axis (a flat object's rim against its top), which thinned flat
objects into sheets.
"""

from __future__ import annotations

import drjit as dr

from ..model.jit import opaque_float


def _neighbour_differences(values, res: int) -> list:
    """``values(next node) - values`` along x, y and z for a res^3 [z, y, x] grid (0 at
    the last node of each axis); empty for ``res < 2``."""
    import mitsuba as mi

    if res < 2:
        return []
    idx = dr.arange(mi.UInt32, res**3)
    x, y, z = idx % res, (idx // res) % res, idx // (res * res)
    return [dr.gather(mi.Float, values, dr.select(coord + 1 < res, idx + stride, idx)) - values
            for coord, stride in ((x, 1), (y, res), (z, res * res))]


def face_weights(extent) -> tuple[float, float, float]:
    """Per axis (x, y, z), the area of the voxel face a difference along it crosses, over
    the face of a cubic voxel of the same volume: all 1 in a cube.

    ``extent`` is the box's size (x, y, z); the grid has the same node count per axis, so
    node spacings are proportional to it.
    """
    hx, hy, hz = (float(e) for e in extent)
    cube_face = (hx * hy * hz) ** (2.0 / 3.0)
    return hy * hz / cube_face, hx * hz / cube_face, hx * hy / cube_face


def total_variation(raw, res: int, floor=None, weights=None):
    """Mean squared difference of ``raw`` (size res^3, [z, y, x]) between neighbours.

    With ``weights`` (:func:`face_weights`), each axis's squared differences count by the
    world area of the faces they cross.

    With ``floor``, raw values below it count as ``floor``: all empty space is alike, so
    the step from fitted density down to the frozen value outside the allowed region
    (``fit_occupancy.EMPTY_RAW``) is not smoothed away. Counted in full, that step outweighs the
    masks and erodes the hull from its boundary inward, most of all in flat and thin
    objects, which are mostly boundary.
    """
    import mitsuba as mi

    if floor is not None:
        raw = dr.maximum(raw, floor)
    total = mi.Float(0.0)
    for w, diff in zip(weights or (1.0, 1.0, 1.0), _neighbour_differences(raw, res)):
        total += dr.mean(dr.square(diff)) * (1.0 if weights is None else opaque_float(w))
    return total / 3.0


def surface_area(sigma, res: int, voxel_size: float, eps: float = 1e-3, weights=None):
    """``res * sum over axes of mean (sqrt(d^2 + eps^2) - eps)``, ``d`` the difference of
    neighbouring opacities: the surface area in box faces as ``eps`` goes to 0 (with
    ``weights``, :func:`face_weights`, each axis's term counts by its faces' world area).

    Near-L1 on purpose: at ``eps = 0.2`` the bunny's gain from the term was gone (IoU
    0.706 against 0.742). The price is reproducibility: where neighbours are nearly
    equal (inside the object) the gradient's sign follows rounding noise, Adam turns
    those tiny gradients into full steps, and two runs with the same seed end up to
    0.17 apart in raw values (5e-4 without the term), with the same masks and meshes.
    :func:`surface_area_step` descends it outside Adam instead (the default).
    """
    import mitsuba as mi

    alpha = 1.0 - dr.exp(-sigma * voxel_size)
    total = mi.Float(0.0)
    for w, diff in zip(weights or (1.0, 1.0, 1.0), _neighbour_differences(alpha, res)):
        term = dr.mean(dr.sqrt(dr.square(diff) + eps * eps) - eps)
        total += term * (1.0 if weights is None else opaque_float(w))
    return total * res


#: ``eps`` of the surface area that :func:`surface_area_step` descends. At 1e-3 the plain
#: step is unstable where neighbouring opacities are nearly equal (the curvature there is
#: 1/eps): a resumed run ended 0.022 away from an uninterrupted one in raw values; at
#: 0.01 they agree to 2e-4, with the same bunny numbers. At 0.05 the bunny lost IoU
#: (0.722 -> 0.695).
AREA_STEP_EPS = 0.01


def surface_area_step(raw, activation, res: int, voxel_size: float, allowed, size: float,
                      weights=None):
    """A plain-gradient step down :func:`surface_area`, to subtract from ``raw``.

    Why not a loss term for Adam: Adam divides each node's gradient by its own RMS,
    so wherever the masks give a node no gradient, the area's tiny gradient there
    moves it by a full step. Through Adam the prior thinned the torus's tube (IoU
    0.697 -> 0.640) and made same-seed runs differ; as a plain step each node moves in
    proportion to how much it changes the area (the torus went to 0.755).

    Parameters
    ----------
    raw : mi.Float
        Raw grid values, size res^3 ([z, y, x]); not modified.
    activation
        Raw to extinction (``DensityGrid.activation``).
    res, voxel_size
        The grid's nodes per axis and voxel size (world units).
    allowed : mi.Bool or None
        True where the fit may change the grid (no step elsewhere).
    size : float
        The step at nodes where the gradient equals its RMS over the grid (raw units).
    weights : tuple of 3 floats, optional
        :func:`face_weights` of the box (none: every axis alike).

    Returns
    -------
    mi.Float
        The step, size res^3.
    """
    import mitsuba as mi

    raw = mi.Float(dr.detach(raw))
    dr.enable_grad(raw)
    dr.backward(surface_area(activation(raw), res, voxel_size, AREA_STEP_EPS, weights))
    grad = dr.grad(raw)
    if allowed is not None:
        grad = dr.select(allowed, grad, 0.0)
    # Normalised by one global RMS, not per node: the step's size does not depend on
    # the grid's resolution or the area's scale, and relative sizes stay as they are.
    rms = dr.sqrt(dr.mean(dr.square(grad)))
    return dr.opaque(mi.Float, size) * grad / (rms + 1e-20)
