"""Pixels that certainly see the object: the outline the masks show against the floor.

A pixel whose ray reaches the floor through space that carving proved empty sees
the floor point itself, so its mask value *is* that floor point's shadow state.
Collect those direct observations on a grid over the floor (per light); a floor
point whose path to the light avoids the carved hull is lit as well, observed or not. Another
camera's pixel whose ray ends at a floor cell of known state, and whose mask
disagrees with it — a lit pixel in front of shadowed floor, a dark pixel in front
of lit floor — cannot be seeing the floor: its ray meets the object first. Those
pixels are the object's partial silhouettes; the fit's ``silhouette`` term asks
their rays to be blocked (transmittance 0 before the floor), which a thin sheet
facing the light cannot satisfy from every side.

Only the 3 x 3-uniform pixels of :func:`~shadowcarve.fitting.carve.certain_pixels`
are used, and a floor cell counts as known only when all its observations (and its
neighbours') agree, so cells on a shadow's edge stay unknown.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ..elements import Bounds, Receiver
from ..model.jit import float_array, point_array, vector_array
from ..model.rays import receiver_hit
from .carve import certain_pixels, hull_met
from .frames import FrameSet

#: Floor cells per bounds diagonal, and how far (in diagonals) the floor grid reaches
#: beyond the bounds' footprint.
CELLS_PER_DIAGONAL = 48
FLOOR_REACH = 2.0


class FloorGrid:
    """A square grid of cells over a receiver, around the footprint of ``bounds``."""

    def __init__(self, receiver: Receiver, bounds: Bounds):
        self.centre = np.asarray(receiver.center)
        self.u = np.asarray(receiver.axis_u) / np.linalg.norm(receiver.axis_u)
        self.v = np.asarray(receiver.axis_v) / np.linalg.norm(receiver.axis_v)
        corners = np.array([[x, y, z] for x in (bounds.lo[0], bounds.hi[0])
                            for y in (bounds.lo[1], bounds.hi[1])
                            for z in (bounds.lo[2], bounds.hi[2])])
        diagonal = float(np.linalg.norm(np.subtract(bounds.hi, bounds.lo)))
        ab = self.local(corners)
        self.lo = ab.min(axis=0) - FLOOR_REACH * diagonal
        self.cell = diagonal / CELLS_PER_DIAGONAL
        self.shape = tuple(np.ceil((ab.max(axis=0) + FLOOR_REACH * diagonal - self.lo)
                                   / self.cell).astype(int))

    def local(self, points: np.ndarray) -> np.ndarray:
        """In-plane coordinates of points, shape (N, 2)."""
        p = points - self.centre
        return np.stack([p @ self.u, p @ self.v], axis=1)

    def centres(self) -> np.ndarray:
        """World positions of the cell centres, shape (cells, 3), in flat-index order."""
        i, j = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        ab = self.lo + (np.stack([i.ravel(), j.ravel()], axis=1) + 0.5) * self.cell
        return self.centre + ab[:, :1] * self.u + ab[:, 1:] * self.v

    def cells(self, points: np.ndarray):
        """Flat cell index of each point and whether it is on the grid, (N,) each."""
        ij = np.floor((self.local(points) - self.lo) / self.cell).astype(np.int64)
        inside = np.all((ij >= 0) & (ij < np.array(self.shape)), axis=1)
        ij = np.clip(ij, 0, np.array(self.shape) - 1)
        return ij[:, 0] * self.shape[1] + ij[:, 1], inside


def _floor_rays(frames: FrameSet, sel: np.ndarray, receivers, occupied, bounds, res: int):
    """Floor points of the frames' pixels, whether they reach it, and whether through empty hull."""

    origins, directions = frames.rays()
    npx = frames.n_pixels
    pix = (frames.frame_camera[sel, None] * npx + np.arange(npx)).ravel()
    o, d = point_array(origins[pix]), vector_array(directions[pix])
    t_recv, _ = receiver_hit(o, d, receivers)
    met = hull_met(occupied, o, d, t_recv, bounds, res)
    t = np.asarray(t_recv)
    hit = np.isfinite(t)
    points = origins[pix] + np.where(hit, t, 0.0)[:, None] * directions[pix]
    return points, hit, np.asarray(met)


def lit_by_empty_space(grid: FloorGrid, light, occupied, bounds: Bounds, res: int) -> np.ndarray:
    """Floor cells whose path to the light avoids the carved hull: certainly lit, bool grid.

    ``occupied`` is the hull (``res^3`` voxels) as an mi.Float of 0/1.
    """

    centres = grid.centres()
    to_light, length = light.toward(centres)
    met = hull_met(occupied, point_array(centres), vector_array(to_light), float_array(length),
                   bounds, res)
    return ~np.asarray(met).reshape(grid.shape)


def object_pixels(frames: FrameSet, lights, receivers: list[Receiver], bounds: Bounds,
                  hull: np.ndarray) -> np.ndarray:
    """Working pixels that certainly see the object, bool (F, h, w).

    Parameters
    ----------
    frames, lights, receivers, bounds
        The data (one receiver: the floor; with none or several, nothing is marked).
    hull : numpy.ndarray
        The carved hull over ``bounds``, bool [z, y, x].
    """
    out = np.zeros(frames.masks.shape, bool)
    if len(receivers) != 1:
        return out

    lit_px, dark_px = certain_pixels(frames.masks)
    grid = FloorGrid(receivers[0], bounds)
    occupied, res = float_array(hull), hull.shape[0]
    box = np.ones((3, 3))
    for light in np.unique(frames.frame_light[frames.train]):
        sel = np.flatnonzero(frames.train & (frames.frame_light == light))
        points, hit, met = _floor_rays(frames, sel, receivers, occupied, bounds, res)
        lit, dark = lit_px[sel].ravel(), dark_px[sel].ravel()
        cell, on_grid = grid.cells(points)
        direct = hit & on_grid & ~met
        counts = [np.bincount(cell[direct & state], minlength=int(np.prod(grid.shape)))
                  .reshape(grid.shape) for state in (lit, dark)]
        # A cell is known when it and its neighbours saw only one state.
        lit_n, dark_n = (ndimage.convolve(c.astype(float), box, mode="constant") for c in counts)
        # Lit is also known where the light path avoids the hull (carved-empty space).
        free = lit_by_empty_space(grid, lights[light], occupied, bounds, res)
        known_lit = ((lit_n > 0) | free) & (dark_n == 0)
        known_dark = (dark_n > 0) & (lit_n == 0) & ~free
        flat_lit, flat_dark = known_lit.ravel()[cell], known_dark.ravel()[cell]
        seen = hit & on_grid & met
        disagree = seen & ((lit & flat_dark) | (dark & flat_lit))
        out[sel] = disagree.reshape(len(sel), *frames.masks.shape[1:])
    return out
