"""Trilinear interpolation on a node grid through corner-packed cells.

A grid of ``R`` nodes per axis (texel centres at ``(j + 0.5) / R`` of the unit
cube, clamped at the border, exactly like ``mi.Texture3f`` and Mitsuba's
``gridvolume``) has ``C = max(R - 1, 1)`` cells per axis. The kernels read a
*packed* copy with the 8 corner values of each cell stored contiguously, so a
lookup is one packet gather and a gradient one packet scatter-add. Both are far
cheaper in Dr.Jit's LLVM backend than 8 separate gathers or atomics (measured:
scatter-add 4.6 vs 20 ns per sample for random cells).

Index conventions: node ``(z, y, x)`` is element ``(z * R + y) * R + x``; cell
``(k, j, i)`` is ``(k * C + j) * C + i``; corner ``c = 4 dz + 2 dy + dx``.
"""

from __future__ import annotations

import drjit as dr

from .jit import opaque_float, opaque_uint

#: Corner offsets (dz, dy, dx) in packing order.
CORNERS = tuple((dz, dy, dx) for dz in (0, 1) for dy in (0, 1) for dx in (0, 1))
#: A sparse copy's slots (:mod:`shadowcarve.model.occupancy`): every empty cell reads slot
#: 0, every solid cell slot 1; occupied cells start at FIRST_SLOT.
EMPTY_SLOT, SOLID_SLOT, FIRST_SLOT = 0, 1, 2


def cells_per_axis(res: int) -> int:
    """Number of interpolation cells along an axis of ``res`` nodes."""
    return max(res - 1, 1)


def locate(p, res: int):
    """Cell index and fractional position of unit-cube points.

    Parameters
    ----------
    p : mi.Point3f
        Points in unit-cube coordinates, (x, y, z).
    res : int
        Nodes per axis.

    Returns
    -------
    cell : mi.UInt32
        Packed cell index.
    frac : mi.Vector3f
        Position inside the cell, each component in [0, 1].
    """
    import mitsuba as mi

    cells = cells_per_axis(res)
    g = dr.clip(p * res - 0.5, 0.0, float(res - 1))
    i = dr.minimum(dr.floor(g), float(cells - 1))
    frac = g - i
    ix, iy, iz = mi.UInt32(i.x), mi.UInt32(i.y), mi.UInt32(i.z)
    return (iz * cells + iy) * cells + ix, frac


def corner_weights(frac) -> list:
    """The 8 trilinear weights, in :data:`CORNERS` order."""
    fx, fy, fz = frac.x, frac.y, frac.z
    gx, gy, gz = 1.0 - fx, 1.0 - fy, 1.0 - fz
    return [gx * gy * gz, fx * gy * gz, gx * fy * gz, fx * fy * gz,
            gx * gy * fz, fx * gy * fz, gx * fy * fz, fx * fy * fz]


def interpolate(corners, frac):
    """Trilinear interpolation of 8 corner values (a sequence in CORNERS order)."""
    c00 = dr.lerp(corners[0], corners[1], frac.x)
    c01 = dr.lerp(corners[2], corners[3], frac.x)
    c10 = dr.lerp(corners[4], corners[5], frac.x)
    c11 = dr.lerp(corners[6], corners[7], frac.x)
    return dr.lerp(dr.lerp(c00, c01, frac.y), dr.lerp(c10, c11, frac.y), frac.z)


def packed_slots(res: int, occupancy=None) -> int:
    """Slots of a packed copy: every cell, or the occupancy's capacity (its occupied
    cells, the empty and solid slots and the padding)."""
    return cells_per_axis(res) ** 3 if occupancy is None else occupancy.capacity


def _corner_nodes(res: int, occupancy=None):
    """Per packed slot: the 8 nodes its corners copy (CORNERS order) and whether it is a
    real cell (False for a sparse copy's empty and solid slots and its padding)."""
    import mitsuba as mi

    cells = cells_per_axis(res)
    slots = packed_slots(res, occupancy)
    slot = dr.arange(mi.UInt32, slots)
    if occupancy is not None:  # slot s holds occupied cell cells[s - FIRST_SLOT]
        real = (slot >= FIRST_SLOT) & (slot < opaque_uint(occupancy.slots))
        cell = dr.gather(mi.UInt32, occupancy.cells, slot - FIRST_SLOT, real)
    else:
        cell, real = slot, mi.Bool(True)
    i, j, k = cell % cells, (cell // cells) % cells, cell // (cells * cells)
    top = res - 1
    x = [i, dr.minimum(i + 1, top)]
    y = [j * res, dr.minimum(j + 1, top) * res]
    z = [k * (res * res), dr.minimum(k + 1, top) * (res * res)]
    return [z[dz] + y[dy] + x[dx] for dz, dy, dx in CORNERS], slot, real


def pack(nodes: list, res: int, occupancy=None):
    """Corner-packed copy of one or more node grids (no AD).

    Parameters
    ----------
    nodes : list of mi.Float
        Each of size ``res**3``; with several, their values are interleaved
        per corner (``channels`` floats per corner).
    occupancy : Occupancy, optional
        Pack only its occupied cells, after an all-zero slot 0 and the solid slot 1, whose
        first field is ``occupancy.solid_sigma`` and the others zero, and before all-zero
        padding up to ``occupancy.capacity`` slots (see
        :mod:`shadowcarve.model.occupancy`); every cell by default.

    Returns
    -------
    mi.Float
        Size ``slots * 8 * len(nodes)``, with ``slots`` the cells (``cells**3``) or the
        occupancy's capacity.
    """
    import mitsuba as mi

    # One lane per cell, its 8 * channels values written as one packet: the node indices
    # are worked out once per cell, not once per packed float.
    corner_nodes, slot, real = _corner_nodes(res, occupancy)
    values = [dr.gather(mi.Float, grid, node, real) for node in corner_nodes for grid in nodes]
    if occupancy is not None and occupancy.n_solid:
        solid = slot == SOLID_SLOT
        for corner in range(8):
            values[corner * len(nodes)] = dr.select(
                solid, opaque_float(occupancy.solid_sigma), values[corner * len(nodes)])
    out = dr.empty(mi.Float, dr.width(slot) * 8 * len(nodes))
    dr.scatter(out, mi.ArrayXf(values), slot)
    return out


def unpack_gradient(packed_grad, res: int, channels: int, occupancy=None) -> list:
    """Sum a corner-packed gradient back onto the node grid(s): the adjoint of :func:`pack`.

    Each node gathers from the (at most 8) cell corners that refer to it, so the
    reduction is a coherent gather rather than a scatter with atomics. With an
    ``occupancy`` only occupied cells refer to nodes (the empty slot's gradient is
    dropped, as :func:`pack` gives it no node).

    Returns
    -------
    list of mi.Float
        One node gradient of size ``res**3`` per channel.
    """
    import mitsuba as mi

    cells = cells_per_axis(res)
    if occupancy is not None:
        return _unpack_sparse(packed_grad, res, channels, occupancy)
    if res == 1:  # one cell whose 8 corners are all node 0
        total = [dr.zeros(mi.Float, 1) for _ in range(channels)]
        for corner in range(8):
            for c in range(channels):
                total[c] += dr.gather(mi.Float, packed_grad, mi.UInt32(corner * channels + c))
        return total
    idx = dr.arange(mi.UInt32, res**3)
    x, y, z = mi.Int32(idx % res), mi.Int32((idx // res) % res), mi.Int32(idx // (res * res))
    out = [dr.zeros(mi.Float, res**3) for _ in range(channels)]
    for corner, (dz, dy, dx) in enumerate(CORNERS):
        ci, cj, ck = x - dx, y - dy, z - dz
        valid = (ci >= 0) & (cj >= 0) & (ck >= 0) & (ci < cells) & (cj < cells) & (ck < cells)
        cell = mi.UInt32((ck * cells + cj) * cells + ci)
        base = (cell * 8 + corner) * channels
        for c in range(channels):
            out[c] += dr.gather(mi.Float, packed_grad, base + c, valid)
    return out


def _unpack_sparse(packed_grad, res: int, channels: int, occupancy) -> list:
    """:func:`unpack_gradient` of a sparse copy: only the occupancy's nodes can receive
    gradient, so only they gather theirs (from the occupied cells around them)."""
    import mitsuba as mi

    cells = cells_per_axis(res)
    idx = occupancy.nodes
    x, y, z = mi.Int32(idx % res), mi.Int32((idx // res) % res), mi.Int32(idx // (res * res))
    found = [dr.zeros(mi.Float, dr.width(idx)) for _ in range(channels)]
    for corner, (dz, dy, dx) in enumerate(CORNERS):
        ci, cj, ck = x - dx, y - dy, z - dz
        valid = (ci >= 0) & (cj >= 0) & (ck >= 0) & (ci < cells) & (cj < cells) & (ck < cells)
        slot = dr.gather(mi.UInt32, occupancy.slot, mi.UInt32((ck * cells + cj) * cells + ci),
                         valid)
        valid &= slot >= FIRST_SLOT
        base = (slot * 8 + corner) * channels
        for c in range(channels):
            found[c] += dr.gather(mi.Float, packed_grad, base + c, valid)
    out = [dr.zeros(mi.Float, res**3) for _ in range(channels)]
    for c in range(channels):
        dr.scatter(out[c], found[c], idx)
    return out
