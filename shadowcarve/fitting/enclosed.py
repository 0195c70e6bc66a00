"""Solids, not shells: the space the result's own outlines enclose, filled where the masks
allow it.

With one light a sheet facing the light casts the shadows of the solid behind it, and a
fit whose priors charge for surface keeps the sheet, or a solid thinner than the object.
Each training camera sees the fitted object within its outline. A point inside that
outline from every training camera (the fit's visual hull) and inside the carved hull is
where the object could be solid without any camera seeing it outside the outline the fit
already has. The rule: each connected piece of that space outside the fitted solid is
filled, as opaque as the solid's inside, when it raises the training masks' error by less
than the pruning tolerance (:func:`~shadowcarve.fitting.evidence.silent_edits`, the same
test as for removing a part). Space the masks need empty, such as a cup's inside seen
lit or in its rim's shadow, raises the error and stays empty; where the masks cannot tell,
the result is the closed solid its outlines enclose, not a shell.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np
from scipy import ndimage

from ..cameras import in_image, project
from ..model.grid import DensityGrid
from ..model.jit import point_array, vector_array
from .evidence import TrainingError, rounded_px, silent_edits, with_raw
from .frames import FrameSet

#: A camera ray is inside the outline when the density absorbs more than this share of it.
OUTLINE_OPACITY = 0.5
#: Training cameras marched together when drawing the outlines.
CAMERAS_PER_BATCH = 16
#: Nodes projected into a camera at a time: each takes its float64 and int64 pixel
#: coordinates for a moment, a few hundred MB for the millions of a 256³ grid at once.
NODES_PER_PROJECTION = 1 << 20


@dataclass
class FillReport:
    """What :func:`fill_enclosed` did."""

    pieces: int
    """Connected pieces of the enclosed space outside the solid."""
    filled: int
    """Pieces filled."""
    filled_fraction: float
    """Volume filled, as a fraction of the solid's volume before."""
    error_change: list
    """Per test (smallest piece first): the rise of the training error, in pixels."""

    def to_json(self) -> dict:
        return {"pieces": self.pieces, "filled": self.filled,
                "filled_fraction": self.filled_fraction,
                "error_change_px": rounded_px(self.error_change)}


def outline_hull(grid: DensityGrid, error: TrainingError, frames: FrameSet,
                 among: np.ndarray | None = None) -> np.ndarray:
    """The nodes of ``grid`` inside its outline in every training camera that sees them.

    The outline is where a camera ray's opacity through the marched grid (as the error
    marches it) exceeds :data:`OUTLINE_OPACITY`, at the working resolution; a node is
    tested at the pixel it projects into.

    Parameters
    ----------
    among : numpy.ndarray, optional
        bool (R, R, R): test only these nodes (the others come back False).

    Returns
    -------
    numpy.ndarray
        bool (R, R, R), [z, y, x].
    """
    view, occupancy = error.view(grid)
    intr = frames.intrinsics
    cameras = np.unique(frames.frame_camera[frames.train])
    origins, directions = frames.rays()
    tested = np.arange(grid.res**3) if among is None else np.flatnonzero(among.ravel())
    nodes = grid.node_points(tested)  # only these: every node's position is 0.4 GB at 256³
    inside = np.ones(len(nodes), bool)
    with dr.suspend_grad():
        sigma = view.sigma()
        for start in range(0, len(cameras), CAMERAS_PER_BATCH):
            batch = cameras[start:start + CAMERAS_PER_BATCH]
            pix = (batch[:, None] * frames.n_pixels + np.arange(frames.n_pixels)).ravel()
            opacity = error.model.opacity(view, sigma, point_array(origins[pix]),
                                          vector_array(directions[pix]), occupancy)
            outlines = (np.asarray(opacity) > OUTLINE_OPACITY).reshape(len(batch), intr.h,
                                                                       intr.w)
            for camera, outline in zip(batch, outlines):
                for first in range(0, len(nodes), NODES_PER_PROJECTION):
                    part = slice(first, first + NODES_PER_PROJECTION)
                    uv = project(intr, frames.cameras[camera], nodes[part])
                    px = np.floor(np.nan_to_num(uv, nan=-1.0)).astype(int)
                    seen = in_image(intr, uv)
                    inside[part][seen] &= outline[px[seen, 1], px[seen, 0]]
    out = np.zeros(grid.res**3, bool)
    out[tested] = inside
    return out.reshape((grid.res,) * 3)


def fill_enclosed(grid: DensityGrid, level: float, error: TrainingError, frames: FrameSet,
                  allowed: np.ndarray, min_pixels: float) -> tuple[DensityGrid, FillReport]:
    """``grid`` with the pieces of its outline hull (:func:`outline_hull`) inside
    ``allowed`` and outside its solid filled, each where the training error allows.

    Parameters
    ----------
    grid
        The fitted (and pruned) grid.
    level
        Extinction of the solid's surface (the mesh's level, on ``grid``'s nodes).
    error
        The training error of a grid.
    frames
        The frames the error is measured on (their training cameras draw the outlines).
    allowed
        bool (R, R, R): where the masks do not prove space empty (the carved hull).
    min_pixels
        A piece is filled when that raises the error by less than this many pixels.
    """
    raw = np.asarray(grid.raw, np.float32).reshape((grid.res,) * 3).copy()
    solid = ndimage.binary_fill_holes(grid.sigma_numpy() >= level)
    core = ndimage.binary_erosion(solid)
    if not core.any():
        return grid, FillReport(0, 0, 0.0, [])
    candidates = outline_hull(grid, error, frames, among=allowed & ~solid)
    labels, n = ndimage.label(candidates, structure=np.ones((3, 3, 3), bool))
    # As opaque as the solid's inside is, so the filled mesh's surface is where a fitted
    # one would be.
    solid_raw = float(np.median(raw[core]))

    def fill(trial, inside):
        trial[inside] = np.maximum(trial[inside], solid_raw)

    raw, _, (filled, volume, changes) = silent_edits(grid, raw, labels, n, fill, error,
                                                    error(grid), min_pixels)
    report = FillReport(n, filled, volume / float(np.count_nonzero(solid)), changes)
    return (with_raw(grid, raw) if filled else grid), report
