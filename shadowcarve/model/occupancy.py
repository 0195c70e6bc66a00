"""Which cells of a marched grid can hold density: the sparse path's index.

A fit freezes space that carving proved empty at a negligible density, so the cells
all of whose corners lie there contribute nothing to any ray. Inside an opaque solid,
behind a few voxels of opaque density, no camera or light ray arrives with more than a
negligible share of itself, so those cells cannot change a prediction either. An
:class:`Occupancy` lists the other cells; the marchers then read and write a
corner-packed copy of those cells only (:func:`shadowcarve.model.cells.pack` with an
occupancy), plus one all-zero cell that every empty cell maps to and one opaque cell
(``solid_sigma``, no visibility) that every solid cell maps to. So the packed grids, their
per-thread gradient copies and their reductions — most of a large step's time — cost in
proportion to the occupied cells near the surface, not to the box or the volume.

Index conventions are those of :mod:`shadowcarve.model.cells`.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np
from scipy import ndimage

from .cells import CORNERS, EMPTY_SLOT, FIRST_SLOT, SOLID_SLOT, cells_per_axis
from .jit import aligned_empty, float_array, padded_size, uint_array

#: Cells per side of a brick, the unit in which rays find where occupied space begins
#: and ends along them (:func:`occupied_samples`).
BRICK = 4


@dataclass
class Occupancy:
    """The occupied cells of a grid of ``res`` nodes per axis.

    Build with :meth:`from_nodes`. Slot 0 of a packed copy is the empty cell, slot 1 the
    solid one; occupied cell ``cells[s - FIRST_SLOT]`` is slot ``s``.
    """

    res: int
    """Nodes per axis of the grid it indexes."""
    slot: object
    """mi.UInt32, size ``cells_per_axis(res)**3``: each cell's packed slot (0: empty,
    1: solid)."""
    cells: object
    """mi.UInt32, size ``n_cells``: the occupied cells' indices, by slot."""
    nodes: object
    """mi.UInt32: every node that is a corner of an occupied cell, ascending."""
    n_cells: int
    """Number of occupied cells."""
    n_solid: int
    """Number of solid cells (in no ray's reach behind opaque density)."""
    solid_sigma: float
    """Extinction a packed copy holds at the solid cell's corners (0 without solid cells)."""
    bricks: object
    """mi.Float, size ``brick_res**3`` ([z, y, x]): 1 for a brick of :data:`BRICK`³ cells
    that holds or touches an occupied cell (grown by one brick), 2 for one deep inside the
    solid (it and the 26 bricks around it all solid cells), else 0."""
    brick_res: int
    """Bricks per axis."""

    @property
    def slots(self) -> int:
        """Cells in a packed copy: the occupied ones, the empty one and the solid one."""
        return self.n_cells + FIRST_SLOT

    @property
    def capacity(self) -> int:
        """Slots a packed copy allocates: :attr:`slots` rounded up by
        :func:`~shadowcarve.model.jit.padded_size` (the last ones all zero and read by no
        cell), so that the kernels that scatter into it compile again only when a rebuilt
        occupancy's size crosses to another of those few values."""
        return padded_size(self.slots)

    @property
    def share(self) -> float:
        """Fraction of the grid's cells that are occupied."""
        return self.n_cells / cells_per_axis(self.res) ** 3

    @classmethod
    def from_nodes(cls, nonempty: np.ndarray, solid: np.ndarray | None = None,
                   solid_sigma: float = 0.0) -> "Occupancy":
        """The cells with at least one corner where density may be non-negligible and not
        all corners solid.

        Parameters
        ----------
        nonempty : numpy.ndarray of bool, shape (R, R, R)
            [z, y, x]: nodes whose density may be more than negligible.
        solid : numpy.ndarray of bool, shape (R, R, R), optional
            Nodes behind enough opaque density that no ray reaches them with a share of
            itself that matters; a cell whose 8 corners all are reads ``solid_sigma``.
        solid_sigma : float
            Extinction of the solid cell, world units^-1 (opaque within a sample).
        """
        nonempty = np.asarray(nonempty, bool)
        res = nonempty.shape[0]
        if nonempty.shape != (res,) * 3 or res < 2:
            raise ValueError(f"need a cubic node mask of at least 2 per axis, got {nonempty.shape}")
        cells = cells_per_axis(res)
        reached = np.zeros((cells,) * 3, bool)
        for dz, dy, dx in CORNERS:
            reached |= nonempty[dz:dz + cells, dy:dy + cells, dx:dx + cells]
        inside = np.zeros((cells,) * 3, bool)
        if solid is not None and np.any(solid):
            solid = np.asarray(solid, bool)
            inside[...] = True
            for dz, dy, dx in CORNERS:
                inside &= solid[dz:dz + cells, dy:dy + cells, dx:dx + cells]
        # Built in place and handed to Dr.Jit as soon as each is done: at 256^3 the cell
        # tables are tens of MB each, made while the fit's arrays stand.
        occupied = reached
        occupied &= ~inside
        flat = np.flatnonzero(occupied).astype(np.uint32)
        slot = aligned_empty(inside.size, np.uint32)
        slot[...] = EMPTY_SLOT
        slot[inside.ravel()] = SOLID_SLOT
        slot[flat] = np.arange(FIRST_SLOT, flat.size + FIRST_SLOT, dtype=np.uint32)
        slot = uint_array(slot, copy=False)
        # A node is a corner of an occupied cell when one of the 8 cells around it is.
        touched = np.zeros((res,) * 3, bool)
        for dz, dy, dx in CORNERS:
            touched[dz:dz + cells, dy:dy + cells, dx:dx + cells] |= occupied
        nodes = uint_array(np.flatnonzero(touched).astype(np.uint32))
        del touched
        n_bricks = -(-cells // BRICK)
        padded = np.zeros((n_bricks * BRICK,) * 3, bool)
        # Rays march through solid cells too: that is where they end.
        padded[:cells, :cells, :cells] = occupied | inside
        bricks = padded.reshape(n_bricks, BRICK, n_bricks, BRICK, n_bricks, BRICK).any((1, 3, 5))
        bricks = ndimage.binary_dilation(bricks, np.ones((3, 3, 3), bool)).astype(np.float32)
        padded[:cells, :cells, :cells] = inside
        whole = padded.reshape(n_bricks, BRICK, n_bricks, BRICK, n_bricks, BRICK).all((1, 3, 5))
        bricks[ndimage.binary_erosion(whole, np.ones((3, 3, 3), bool), border_value=0)] = 2.0
        n_solid = int(np.count_nonzero(inside))
        return cls(res=res, slot=slot, cells=uint_array(flat),
                   nodes=nodes, n_cells=int(flat.size),
                   n_solid=n_solid, solid_sigma=float(solid_sigma) if n_solid else 0.0,
                   bricks=float_array(bricks), brick_res=n_bricks)

    def lookup(self, cell):
        """Packed slots of dense cell indices (mi.UInt32 -> mi.UInt32)."""
        import mitsuba as mi

        return dr.gather(mi.UInt32, self.slot, cell)


def slot_of(cell, occupancy: Occupancy | None):
    """The packed index of ``cell``: itself on a dense grid, its slot on a sparse one."""
    return cell if occupancy is None else occupancy.lookup(cell)


def occupied_samples(origin, direction, t_first, step, count, res: int, occupancy: Occupancy,
                     end_deep_inside: bool = False):
    """Per ray, the samples ``[first, stop)`` that can meet occupied cells.

    Sample ``j`` of a ray lies at ``t_first + j * step`` (give or take a jitter of less than
    a step). A coarse march over the occupancy's bricks takes every ``stride``-th sample,
    with ``stride`` chosen so that each coarse step moves at most half a brick along every
    axis; the range is widened by one stride each way. Since the brick flags are grown by
    one brick, no occupied cell along the ray is missed.

    Parameters
    ----------
    origin, direction : mi.Point3f, mi.Vector3f
        Rays in the grid's unit-cube frame, ``direction`` per world unit of t.
    t_first, step : mi.Float
        Where the first sample lies and the spacing (world units), per ray or shared.
    count : mi.UInt32
        Samples per ray, per ray or shared.
    res : int
        Nodes per axis of the occupancy's grid.
    end_deep_inside : bool
        Also stop at the first coarse sample in a brick deep inside the solid (a caller
        whose rays are opaque once they have crossed a brick of solid cells).

    Returns
    -------
    first, stop : mi.UInt32
        Per ray; ``first = stop = 0`` where the ray meets no occupied brick.
    """
    import mitsuba as mi

    cells = cells_per_axis(res)
    d = direction
    per_sample = step * res * dr.maximum(dr.maximum(dr.abs(d.x), dr.abs(d.y)), dr.abs(d.z))
    stride = mi.UInt32(dr.maximum(dr.floor(0.5 * BRICK / per_sample), 1.0))
    n = dr.width(origin)
    none = dr.full(mi.UInt32, 0xFFFFFFFF, n)
    side = dr.opaque(mi.UInt32, occupancy.brick_res)

    def body(j, first, last, deep):
        # Outside the box a sample is clamped onto it, which only brings it nearer to
        # every point of the box: the half-brick bound still holds.
        x = dr.fma(d, dr.fma(mi.Float(j), step, t_first), origin)
        g = dr.clip(x * res - 0.5, 0.0, float(res - 1))
        b = mi.Vector3u(dr.minimum(dr.floor(g), float(cells - 1))) // BRICK
        value = dr.gather(mi.Float, occupancy.bricks, (b.z * side + b.y) * side + b.x)
        flag = value > 0
        first = dr.select(flag & (first == none), j, first)
        last = dr.select(flag, j, last)
        if end_deep_inside:
            deep = dr.select((value > 1.5) & (deep == none), j, deep)
        return j + stride, first, last, deep

    _, first, last, deep = dr.while_loop((mi.UInt32(0), none, mi.UInt32(0), none),
                                         lambda j, *rest: j < count, body,
                                         label="shadowcarve.occupancy.samples")
    met = first != none
    start = dr.select(met & (first > stride), first - stride, 0)
    stop = dr.select(met, dr.minimum(last + stride + 1, count), 0)
    if end_deep_inside:
        stop = dr.select(deep != none, dr.minimum(stop, deep + 1), stop)
    return start, stop
