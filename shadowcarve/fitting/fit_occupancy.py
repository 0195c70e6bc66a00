"""Which cells of the fit's marched grid can hold density (the sparse path's occupancy,
``model.occupancy.Occupancy``), built from the fitted grid: the nodes above the
negligible density, grown by a band, and the solid inside, marched as one opaque cell."""

from __future__ import annotations

import drjit as dr
import numpy as np
from scipy import ndimage

from ..model.grid import DensityGrid
from ..model.jit import float_array
from ..model.occupancy import Occupancy

#: Raw value of space proved or made empty: outside the allowed region, and where a part is
#: removed (density ~1e-13 per voxel).
EMPTY_RAW = -30.0
#: Optical depth of one reference voxel below which density counts as empty space for
#: the total variation (``regularizers.total_variation``'s floor).
NEGLIGIBLE_DEPTH = 1e-4
#: The sparse path's occupancy follows the density: it is rebuilt every this many steps
#: from the nodes above the negligible density, grown by OCCUPANCY_BAND voxels so that
#: density can spread into the space next to it before the next rebuild.
OCCUPANCY_EVERY = 32
OCCUPANCY_BAND = 2
#: Inside a solid the sparse path marches one opaque cell instead of the fitted ones:
#: where every way in from empty space crosses an optical depth of at least SOLID_DEPTH, a
#: ray arrives with exp(-12) ~ 6e-6 of itself, which no mask can tell from nothing.
SOLID_DEPTH = 12.0
#: Optical depth per marched voxel of that opaque cell.
SOLID_CELL_DEPTH = 30.0
#: ``model.sparse = "auto"`` marches sparsely from this many marched nodes per axis and
#: at most this share of occupied cells: below, the indirection costs about what it
#: saves (docs/performance.md, "The sparse path").
SPARSE_MIN_RES = 192
SPARSE_MAX_SHARE = 0.6


def sparse_pays(mode: str, res: int, share: float) -> bool:
    """Whether a step on ``res`` marched nodes per axis with ``share`` of its cells
    occupied takes the sparse path (``model.sparse``)."""
    if mode == "auto":
        return res >= SPARSE_MIN_RES and share <= SPARSE_MAX_SHARE
    return mode == "always"


def resample_mask(occupancy: np.ndarray, res: int) -> np.ndarray:
    """A boolean voxel grid ([z, y, x]) linearly resampled to ``res`` per axis, float."""
    return ndimage.zoom(occupancy.astype(np.float32), res / occupancy.shape[0], order=1,
                        grid_mode=True, mode="nearest")


def marched_nonempty(raw: np.ndarray, floor: float, allowed: np.ndarray | None,
                     factor: int) -> np.ndarray:
    """The marched nodes whose density may be more than negligible before the next
    rebuild of the occupancy.

    Raw nodes count when they are allowed and within ``OCCUPANCY_BAND`` voxels of a node
    above ``floor`` (all of them while none is). A marched node is the linear upsampling
    of the raw nodes around it (``DensityGrid.marched``), so it counts where the same
    upsampling of the counted raw nodes is non-zero.

    Parameters
    ----------
    raw : numpy.ndarray, shape (R, R, R)
        The fit's raw values, [z, y, x].
    allowed : numpy.ndarray, shape (R, R, R), optional
        The allowed region (non-zero inside).

    Returns
    -------
    numpy.ndarray of bool, shape (R * factor,) * 3
    """
    dense = raw > floor
    nonempty = ndimage.binary_dilation(dense, iterations=OCCUPANCY_BAND) if dense.any() \
        else np.ones_like(dense)
    if allowed is not None:
        nonempty &= allowed > 0
    if factor == 1:
        return nonempty
    return _upsampled(nonempty, factor) > 0


def _upsampled(mask: np.ndarray, factor: int) -> np.ndarray:
    """A node mask's linear upsampling ``factor`` times finer (``DensityGrid.marched``)."""
    import mitsuba as mi

    res = mask.shape[0]
    fine = dr.resample(mi.TensorXf(float_array(mask.astype(np.float32)), shape=(res,) * 3),
                       (res * factor,) * 3, filter="linear")
    return np.asarray(fine.array).reshape((res * factor,) * 3)


#: Planes (along the first axis) that :func:`optical_distance` relaxes at a time: its
#: working arrays are a slab's, not the grid's.
SLAB_PLANES = 32


def optical_distance(tau: np.ndarray, cap: float, slab: int = SLAB_PLANES) -> np.ndarray:
    """A lower bound on the optical depth any path from empty space (or from outside the
    grid) crosses to reach each node, capped at ``cap``.

    A path moves one node at a time to any of the 26 neighbours and pays, per move, the
    least optical depth of the 27 nodes around where it arrives: no less than the field
    along any straight segment between them (density between nodes is interpolated from
    theirs, through a monotone activation), and a move of up to sqrt(3) voxels is paid as
    one. Relaxed in place, ``slab`` planes at a time, over the box of the nodes that can
    still change (those next to one that changed), until nothing changes: the shortest
    paths, in any order of relaxation.

    Parameters
    ----------
    tau : numpy.ndarray, shape (R, R, R)
        Optical depth across one voxel at each node, [z, y, x].

    Returns
    -------
    numpy.ndarray of float32, shape (R, R, R)
    """
    shape = tau.shape
    box = tuple((0, n) for n in shape)
    cost = np.empty(shape, np.float32)
    for part in _slabs(box, slab):
        cost[_slices(part)] = _eroded(tau, part)
    dist = np.full(shape, cap, np.float32)
    dist[cost <= 0.0] = 0.0
    while box is not None:
        changed = None
        for part in _slabs(box, slab):
            step = _eroded(dist, part)
            here = _slices(part)
            step += cost[here]
            lower = step < dist[here]
            if lower.any():
                np.minimum(dist[here], step, out=dist[here])
                changed = _union(changed, _bounding_box(lower, part))
        box = None if changed is None else \
            tuple((max(a - 1, 0), min(b + 1, n)) for (a, b), n in zip(changed, shape))
    return dist


def _slabs(box, slab: int):
    """``box`` (``((lo, hi),) * 3``) cut along the first axis into boxes ``slab`` deep."""
    (z0, z1), rest = box[0], box[1:]
    for z in range(z0, z1, slab):
        yield ((z, min(z + slab, z1)),) + rest


def _slices(box) -> tuple:
    """``box`` as index slices."""
    return tuple(slice(a, b) for a, b in box)


def _eroded(values: np.ndarray, box) -> np.ndarray:
    """The least value of the 27 nodes around each node of ``box`` (``((lo, hi),) * 3``),
    nodes outside the grid counting as 0, float32."""
    lo = [max(a - 1, 0) for a, _ in box]
    hi = [min(b + 1, n) for (_, b), n in zip(box, values.shape)]
    window = values[_slices(zip(lo, hi))].astype(np.float32, copy=False)
    eroded = ndimage.grey_erosion(window, size=(3, 3, 3), mode="constant", cval=0.0)
    return eroded[_slices((a - w, b - w) for (a, b), w in zip(box, lo))]


def _bounding_box(flags: np.ndarray, box):
    """The box (``((lo, hi),) * 3``, grid indices) of the true ``flags`` of ``box``."""
    out = []
    for axis, (a, _) in enumerate(box):
        hit = np.flatnonzero(flags.any(axis=tuple(i for i in range(3) if i != axis)))
        out.append((a + int(hit[0]), a + int(hit[-1]) + 1))
    return tuple(out)


def _union(box, other):
    """The box around both (either may be None)."""
    if box is None or other is None:
        return other if box is None else box
    return tuple((min(a, c), max(b, d)) for (a, b), (c, d) in zip(box, other))


def marched_solid(sigma: np.ndarray, voxel: float, factor: int) -> np.ndarray:
    """The marched nodes no ray reaches with a share of itself that matters: every fit node
    their value is interpolated from lies at an optical distance of SOLID_DEPTH or more
    (:func:`optical_distance`).

    Parameters
    ----------
    sigma : numpy.ndarray, shape (R, R, R)
        Extinction at the fit's nodes, [z, y, x].
    voxel : float
        The fit grid's smallest node spacing, world units.
    factor : int
        Marched nodes per fit node along an axis.

    Returns
    -------
    numpy.ndarray of bool, shape (R * factor,) * 3
    """
    deep = optical_distance(sigma * voxel, SOLID_DEPTH) >= SOLID_DEPTH
    if factor == 1:
        return deep
    # The activation is monotone, so a marched node interpolated from deep nodes only is
    # at least as dense as the least of them.
    return _upsampled(deep, factor) >= 1.0 - 1e-6


def negligible_raw(activation) -> float:
    """The raw value of negligible density: one reference voxel's optical depth
    ``NEGLIGIBLE_DEPTH`` (the total variation's floor, and empty space for the sparse path)."""
    return float(activation.raw_for(np.array(NEGLIGIBLE_DEPTH / activation.h_ref)))


def grid_occupancy(grid: DensityGrid, factor: int, allowed: np.ndarray | None = None,
                   solid: bool = True):
    """The occupancy of a grid marched ``factor`` times finer: the cells that can hold
    density (:func:`marched_nonempty`), the solid inside mapped to the opaque cell
    (:func:`marched_solid`); None for a grid of fewer than two marched nodes per axis.

    Parameters
    ----------
    allowed : numpy.ndarray, shape (R, R, R), optional
        The region the fit may fill (non-zero inside).
    solid : bool
        Whether to map the solid inside to the opaque cell. Without, its cells are marched
        as they are: the same prediction (to within what the opaque cell leaves out),
        without the optical distance's cost, for a grid predicted only once.
    """
    res = grid.res
    nonempty = marched_nonempty(np.asarray(grid.raw).reshape((res,) * 3),
                                negligible_raw(grid.activation), allowed, factor)
    if nonempty.shape[0] < 2:
        return None
    if not solid:
        return Occupancy.from_nodes(nonempty)
    inside = marched_solid(grid.sigma_numpy(), grid.voxel_size, factor) & nonempty
    return Occupancy.from_nodes(nonempty, inside, SOLID_CELL_DEPTH * factor / grid.voxel_size)


def sparse_occupancy(grid: DensityGrid, mode: str, factor: int,
                     allowed: np.ndarray | None = None, solid: bool = True):
    """``(occupancy, share)``: the occupancy a step or a prediction marches with under
    ``model.sparse = mode``, None where it marches every cell (:func:`sparse_pays`), and
    the share of occupied cells (1.0 where none was built); ``solid`` as for
    :func:`grid_occupancy`."""
    if mode == "never" or (mode == "auto" and grid.res * factor < SPARSE_MIN_RES):
        return None, 1.0  # not worth building: every cell is marched
    occupancy = grid_occupancy(grid, factor, allowed, solid)
    if occupancy is None:
        return None, 1.0
    return (occupancy if sparse_pays(mode, occupancy.res, occupancy.share) else None,
            occupancy.share)
