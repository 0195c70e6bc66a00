"""Material without evidence: parts of a fitted solid that no training mask needs.

The rule. The fitted solid (the mesh's level set, cavities filled) is split into
connected parts. A part is removed when taking it out leaves the training frames'
predicted masks as good as they were: the squared mask error over the training pixels
(of up to :data:`FRAMES_PER_LIGHT` frames per light, at the working resolution) rises by
less than ``evidence.min_pixels_per_frame`` pixels' worth per frame. A floater that casts
no observed shadow, or whose shadow falls where the object's own shadow already is, needs
no observation, so it goes; a real part, however small,
shadows floor that cameras see lit otherwise, or blocks a ray that an outline says is
blocked, so it stays.

Parts are tested one at a time from the smallest up, each against the grid as already
pruned, so two floaters that hide each other's shadow cannot keep each other.

Layers on a receiver. A layer lying on the floor is joined to the object it surrounds, so
it is no part of its own; seen from any camera its top is lit or shadowed as the floor
under it would be, so the masks need it as little as a floater. After the parts, the
solid's layers on each receiver (:func:`receiver_layers`: the solid within a few voxels
of the plane, except under what stands higher) are split into connected pieces and
tested by the same rule.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import drjit as dr
import numpy as np
from scipy import ndimage

from ..elements import Receiver
from ..model.grid import DensityGrid
from ..model.jit import float_array, point_array, vector_array
from ..model.shadow import ShadowModel
from .fit_occupancy import EMPTY_RAW, sparse_occupancy
from .frames import FrameSet

#: Most parts tested one by one; the smaller rest are first tested together.
MAX_TESTS = 12
#: Training frames per light the error is measured on (evenly spread): a part that
#: matters changes its shadow and outline in most views, so a sample of them shows it.
FRAMES_PER_LIGHT = 24
#: Frames in all: with more than four lights each light gets its share of these, so a
#: test costs the same whatever the number of lights.
MAX_FRAMES = 96
#: z-planes of the grid the layer test measures at a time (its float64 temporaries are
#: a few of these planes' worth, not the whole grid's).
LAYER_PLANES = 32


@dataclass
class PruneReport:
    """What :func:`prune_unsupported` did."""

    parts: int
    """Connected parts of the solid before pruning."""
    removed: int
    """Parts removed."""
    removed_fraction: float
    """Volume removed, as a fraction of the solid's volume before pruning."""
    error_change: list
    """Per tested part (smallest first): the rise of the training error, in pixels, when
    it is taken out."""
    layers: dict | None = None
    """The same for the layers on receivers, when they were tested: ``pieces``,
    ``removed``, ``removed_fraction``, ``error_change_px``."""

    @property
    def changed(self) -> bool:
        """Whether anything was removed."""
        return bool(self.removed or (self.layers or {}).get("removed"))

    def to_json(self) -> dict:
        out = {"parts": self.parts, "removed": self.removed,
               "removed_fraction": self.removed_fraction,
               "error_change_px": rounded_px(self.error_change)}
        if self.layers is not None:
            out["layers"] = self.layers
        return out


def rounded_px(changes) -> list[float]:
    """Error changes in pixels, rounded to hundredths for a run's record."""
    return [round(float(x), 2) for x in changes]


def solid_parts(sigma: np.ndarray, level: float) -> tuple[np.ndarray, int]:
    """Connected parts (26-connected) of ``sigma >= level`` with cavities filled.

    Returns the label grid (int, same shape as ``sigma``, 0 outside) and the count.
    """
    solid = ndimage.binary_fill_holes(sigma >= level)
    return ndimage.label(solid, structure=np.ones((3, 3, 3), bool))


class TrainingError:
    """Squared mask error of a grid over the pixels of up to :data:`FRAMES_PER_LIGHT`
    training frames per light and :data:`MAX_FRAMES` in all (working resolution);
    ``frames`` is how many. ``sparse`` is the fit's ``model.sparse``: a large grid is
    predicted on the sparse path, as it was fitted."""

    def __init__(self, model: ShadowModel, frames: FrameSet, supersample: int,
                 sparse: str = "never"):
        self.model, self.supersample, self.sparse = model, supersample, sparse
        self._cover = None
        origins, directions = frames.rays()
        self.batches, self.frames = [], 0
        lights = np.unique(frames.frame_light[frames.train])
        per_light = max(1, min(FRAMES_PER_LIGHT, MAX_FRAMES // len(lights)))
        for light in lights:
            sel = np.flatnonzero(frames.train & (frames.frame_light == light))
            if len(sel) > per_light:
                sel = sel[np.linspace(0, len(sel) - 1, per_light).round().astype(int)]
            self.frames += len(sel)
            pix = (frames.frame_camera[sel, None] * frames.n_pixels
                   + np.arange(frames.n_pixels)).ravel()
            self.batches.append((int(light), point_array(origins[pix]),
                                 vector_array(directions[pix]),
                                 float_array(frames.masks[sel].ravel())))

    def shadow_recall(self, grid: DensityGrid) -> float:
        """Share of the observed shadow pixels (coverage > 1/2) that ``grid`` explains:
        predicts in shadow, or blocks the camera ray of. A hull that contains the object
        does one or the other for every such pixel (the ray meets the object's dark side,
        hence the hull; or it reaches floor in the object's shadow, hence in the hull's,
        unless the hull blocks it first), so a conservative hull's recall is near 1."""
        hit = total = 0.0
        view, occupancy = self.view(grid)
        with dr.suspend_grad():
            sigma = view.sigma()
            for light, o, d, target in self.batches:
                pred = self.model.predict(view, sigma, light, o, d, 0.5, occupancy)
                dark = target > 0.5
                total += float(dr.count(dark)[0])
                explained = (pred.shadow > 0.5) | (pred.opacity > 0.5)
                hit += float(dr.count(dark & explained)[0])
        return hit / total if total else 1.0

    @contextmanager
    def covering(self, grid: DensityGrid):
        """Within the block, march every grid with ``grid``'s occupancy instead of its own.
        The grids a series of edits tests hold density only where ``grid`` does (``grid``
        holds at least what each of them holds at every node), so one occupancy serves them
        all, and every test allocates the same sizes: Dr.Jit reuses the freed blocks rather
        than keeping a set of them per tested grid's sizes."""
        self._cover = (self._occupancy(grid),)
        try:
            yield
        finally:
            self._cover = None

    def _occupancy(self, grid: DensityGrid):
        return sparse_occupancy(grid, self.sparse, self.supersample, solid=False)[0]

    def view(self, grid: DensityGrid):
        """The marched grid and, where ``sparse`` marches it so, its occupancy (without the
        opaque solid cell: each tested grid is predicted once, and its optical distance
        would cost more than the cell saves); the covering grid's occupancy when one is set
        (:meth:`covering`)."""
        occupancy = self._cover[0] if self._cover is not None else self._occupancy(grid)
        return grid.marched(self.supersample), occupancy

    def __call__(self, grid: DensityGrid) -> float:
        view, occupancy = self.view(grid)
        total = 0.0
        with dr.suspend_grad():
            sigma = view.sigma()
            for light, o, d, target in self.batches:
                pred = self.model.predict(view, sigma, light, o, d, 0.5, occupancy)
                total += float(dr.sum(dr.square(pred.shadow - target))[0])
        return total


def prune_unsupported(grid: DensityGrid, level: float, error: TrainingError,
                      min_pixels: float, receivers: tuple[Receiver, ...] = (),
                      layer_voxels: float = 0.0) -> tuple[DensityGrid, PruneReport]:
    """``grid`` without the parts of its solid, and the layers on its receivers, that no
    training mask needs.

    Parameters
    ----------
    grid
        The fitted grid.
    level
        Extinction of the solid's surface (the mesh's level, on ``grid``'s nodes).
    error
        The training error of a grid.
    min_pixels
        A piece stays when taking it out raises the error by at least this many pixels.
    receivers, layer_voxels
        With ``layer_voxels > 0``, after the parts the layers of the solid on each
        receiver (:func:`receiver_layers`) are tested the same way.
    """
    sigma = grid.sigma_numpy()
    labels, n = solid_parts(sigma, level)
    layered = layer_voxels > 0 and len(receivers) > 0
    if n <= 1 and not layered:
        return grid, PruneReport(n, 0, 0.0, [])
    raw = np.asarray(grid.raw, np.float32).reshape((grid.res,) * 3).copy()
    below = sigma < level
    base = error(grid)
    solid_nodes = max(float(np.count_nonzero(labels)), 1.0)
    raw, base, (removed, volume, changes) = _remove_unneeded(
        grid, raw, below, labels, n if n > 1 else 0, error, base, min_pixels)
    report = PruneReport(n, removed, volume / solid_nodes, changes)
    if layered:
        solid = solid_parts(with_raw(grid, raw).sigma_numpy(), level)[0] > 0
        pieces, m = receiver_layers(solid, grid, receivers, layer_voxels)
        raw, base, (removed, volume, changes) = _remove_unneeded(
            grid, raw, below, pieces, m, error, base, min_pixels)
        report.layers = {"pieces": m, "removed": removed,
                         "removed_fraction": volume / solid_nodes,
                         "error_change_px": rounded_px(changes)}
    return (with_raw(grid, raw) if report.changed else grid), report


def with_raw(grid: DensityGrid, raw: np.ndarray) -> DensityGrid:
    """``grid`` with other raw values, float32 (R, R, R)."""
    return DensityGrid(grid.bounds, grid.res, raw, grid.activation)


def _remove_unneeded(grid, raw, below, labels, n, error, base, min_pixels):
    """Take out of ``raw`` each of the ``n`` labelled pieces whose removal raises
    ``error`` by less than ``min_pixels``, smallest first, each against the grid as
    already pruned. Returns (raw, error, (pieces removed, nodes removed, error changes))."""
    def remove(trial, inside):
        # The pieces' nodes and the sub-level rim around them, so the marched
        # (interpolated) field holds nothing of them either.
        trial[inside | (ndimage.binary_dilation(inside, np.ones((3, 3, 3), bool)) & below)] = \
            EMPTY_RAW
    return silent_edits(grid, raw, labels, n, remove, error, base, min_pixels)


def silent_edits(grid: DensityGrid, raw: np.ndarray, labels: np.ndarray, n: int, edit,
                 error: TrainingError, base: float, min_pixels: float):
    """Apply to ``raw`` the edit of each of the ``n`` labelled pieces that raises
    ``error`` by less than ``min_pixels``, smallest piece first, each against the grid
    as already edited.

    Parameters
    ----------
    raw : numpy.ndarray
        float32 (R, R, R), ``grid``'s raw values; not modified.
    labels : numpy.ndarray
        int (R, R, R), pieces ``1..n``, 0 elsewhere.
    edit : callable
        ``edit(trial, inside)`` changes the copy ``trial`` of the raw values in place for
        the pieces marked by the bool grid ``inside``.
    base : float
        ``error`` of ``raw``.

    Pieces beyond the :data:`MAX_TESTS` largest are first tested together. A group that is
    refused is split in two halves, each tested the same way, down to single pieces, so
    that a few refused pieces among many silent ones cost a few tests each, not one test
    per piece; a group whose rise is at least half its members' tolerance together is
    tested piece by piece at once, since then many of them may be refused.

    Returns
    -------
    (raw, error, (pieces edited, their nodes, the error change of each test))
    """
    if n == 0:
        return raw, base, (0, 0.0, [])
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    order = list(np.argsort(sizes, kind="stable") + 1)
    queue = [[p] for p in order] if len(order) <= MAX_TESTS else \
        [order[:-MAX_TESTS]] + [[p] for p in order[-MAX_TESTS:]]
    changes, edited, edited_volume = [], 0, 0.0
    every = raw.copy()
    edit(every, labels > 0)
    with error.covering(with_raw(grid, np.maximum(raw, every))):  # no test holds more
        while queue:
            members = queue.pop(0)
            trial = raw.copy()
            chosen = np.zeros(n + 1, bool)
            chosen[members] = True
            edit(trial, chosen[labels])  # a table lookup: np.isin sorts a copy of the grid
            after = error(with_raw(grid, trial))
            changes.append(after - base)
            if after - base < min_pixels:
                raw, base = trial, after
                edited += len(members)
                edited_volume += float(sizes[np.asarray(members) - 1].sum())
            elif len(members) > 1 and after - base >= 0.5 * min_pixels * len(members):
                # So large a rise may well come from many of them: one test each.
                queue = [[p] for p in members] + queue
            elif len(members) > 1:
                half = len(members) // 2
                queue = [members[:half], members[half:]] + queue
    return raw, base, (edited, edited_volume, changes)


def receiver_layers(solid: np.ndarray, grid: DensityGrid, receivers, voxels: float,
                    slab: int = LAYER_PLANES) -> tuple[np.ndarray, int]:
    """The layers of ``solid`` lying on the receivers, as connected pieces (26-connected).

    A node belongs to a layer when it lies within ``voxels`` node spacings above a
    receiver's plane (on the side of the box's centre), within the receiver's extent, and
    not under what stands higher: its foot on the plane is not within one node spacing of
    the foot of a solid node between ``voxels`` and ``voxels + 2`` spacings up. Legs and
    walls standing on the floor keep their feet; a skirt or a mound around them does not.

    Parameters
    ----------
    solid : numpy.ndarray
        bool (res, res, res), [z, y, x], over ``grid``'s bounds and nodes.
    grid : DensityGrid
        Where the nodes are.
    receivers : sequence of Receiver
    voxels : float
        The layers' thickness, in node spacings along each receiver's normal.
    slab : int
        z-planes measured at a time (the same layers for any value; a whole 256³ grid's
        heights and feet at once took 0.7 GB of float64 temporaries).

    Returns
    -------
    labels : numpy.ndarray
        int (res, res, res), 0 outside the layers.
    n : int
    """
    layer = np.zeros(solid.shape, bool)
    slabs = [slice(z, min(z + slab, grid.res)) for z in range(0, grid.res, slab)]
    for rec in receivers:
        plane = _ReceiverPlane(grid, rec)
        # Feet on the plane, in cells one node spacing wide: counted from the lowest
        # node so that a grid aligned with the plane puts each column in one cell.
        feet = np.zeros(plane.cell_counts(), bool)
        for planes in slabs:
            height, _, cells = plane.measures(planes)
            standing = solid[planes] & (height >= voxels) & (height < voxels + 2.0)
            feet[cells[0][standing], cells[1][standing]] = True
        feet = ndimage.binary_dilation(feet, np.ones((3, 3), bool))
        for planes in slabs:
            height, within, cells = plane.measures(planes)
            low = solid[planes] & within & (height >= -1.0) & (height < voxels)
            layer[planes] |= low & ~feet[cells[0], cells[1]]
    return ndimage.label(layer, structure=np.ones((3, 3, 3), bool))


class _ReceiverPlane:
    """A receiver's plane as :func:`receiver_layers` measures the grid's nodes against
    it: height in node spacings along its normal (toward the box's centre), whether a
    node lies over its extent, and the cell of the node's foot on it."""

    def __init__(self, grid: DensityGrid, rec):
        spacing = grid.extent / grid.res  # (x, y, z)
        centre = 0.5 * (np.asarray(grid.bounds.lo) + np.asarray(grid.bounds.hi))
        self.grid, self.origin = grid, rec.center
        self.normal = rec.normal if np.dot(centre - rec.center, rec.normal) >= 0 \
            else -rec.normal
        self.step = float(np.abs(self.normal) @ spacing)
        self.axes = [np.asarray(a) / np.linalg.norm(a) for a in (rec.axis_u, rec.axis_v)]
        self.half = [float(np.linalg.norm(a)) for a in (rec.axis_u, rec.axis_v)]
        self.steps = [float(np.abs(a) @ spacing) for a in self.axes]
        # The whole grid's lowest and highest coordinates, as _along would give them.
        self.low = [_along_extreme(grid, rec.center, a, np.min) for a in self.axes]
        self.high = [_along_extreme(grid, rec.center, a, np.max) for a in self.axes]

    def cell_counts(self) -> tuple[int, int]:
        return tuple(int(np.floor((h - lo) / st + 0.5)) + 1
                     for h, lo, st in zip(self.high, self.low, self.steps))

    def measures(self, planes: slice):
        """Height (float64), over-the-extent (bool) and foot cells (two int arrays) of
        the nodes of z-planes ``planes``, each (planes, R, R)."""
        height = _along(self.grid, self.origin, self.normal, planes) / self.step
        coords = [_along(self.grid, self.origin, a, planes) for a in self.axes]
        within = (np.abs(coords[0]) <= self.half[0] + self.steps[0]) & \
            (np.abs(coords[1]) <= self.half[1] + self.steps[1])
        cells = [np.floor((c - lo) / st + 0.5).astype(int)
                 for c, lo, st in zip(coords, self.low, self.steps)]
        return height, within, cells


def _axis_terms(grid: DensityGrid, origin, direction) -> list[np.ndarray]:
    """``(p - origin) . direction``'s term of each axis, x, y, z: float64 (R,) each."""
    lo, res = np.asarray(grid.bounds.lo), grid.res
    axis = [lo[a] + (np.arange(res) + 0.5) * (grid.extent[a] / res) - origin[a] for a in range(3)]
    return [direction[a] * axis[a] for a in range(3)]


def _along(grid: DensityGrid, origin, direction, planes: slice = slice(None)) -> np.ndarray:
    """``(p - origin) . direction`` at the nodes ``p`` of ``grid``'s z-planes ``planes``
    (all by default), float64 (planes, R, R) [z, y, x]: summed from one axis at a time, so
    that no (R, R, R, 3) array of positions is made (a 256³ grid's would take 400 MB, and
    its differences as much again)."""
    x, y, z = _axis_terms(grid, origin, direction)
    return z[planes, None, None] + y[None, :, None] + x[None, None, :]


def _along_extreme(grid: DensityGrid, origin, direction, extreme) -> float:
    """``extreme`` (np.min or np.max) of :func:`_along` over the whole grid, from the
    axes' own extremes: rounding is monotonic, so the sum of the extremes, added in
    :func:`_along`'s order, is the extreme of the sums exactly."""
    x, y, z = (extreme(t) for t in _axis_terms(grid, origin, direction))
    return float((z + y) + x)


def undetermined(hull: np.ndarray, solid: np.ndarray, picture=None) -> dict:
    """How much of the space the masks leave open the result chose to leave empty.

    Carving proves empty everything outside ``hull``; inside it the masks may still
    decide (the fit uses every pixel), but they need not: with one light, a shape grown
    toward the light casts the same shadows. The number is the fraction of the hull's
    volume that is empty in the result: near 0, the masks pinned the shape down to the
    hull; large, the result is one of many shapes the masks allow.

    Parameters
    ----------
    hull : numpy.ndarray
        The carved hull, bool [z, y, x].
    solid : numpy.ndarray
        The result's solid (its field at or above the mesh's level), bool [z, y, x] over
        the same bounds, any resolution.
    picture : path, optional
        Where to draw the three middle slices of both (a PNG).
    """
    res = solid.shape[0]
    hull_r = ndimage.zoom(hull.astype(np.float32), res / hull.shape[0], order=0) > 0.5
    solid = ndimage.binary_fill_holes(solid)
    hull_v = float(hull_r.sum())
    out = {"hull_fraction_empty": float((hull_r & ~solid).sum() / hull_v) if hull_v else 0.0,
           "outside_hull_fraction": float((solid & ~hull_r).sum() / max(solid.sum(), 1))}
    out["fraction"] = out["hull_fraction_empty"]
    if picture is not None:
        _slices(hull_r, solid, picture)
    return out


def _slices(hull: np.ndarray, solid: np.ndarray, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(9, 3.2))
    n = hull.shape[0] // 2
    views = [("x = middle", np.s_[:, :, n]), ("y = middle", np.s_[:, n, :]),
             ("z = middle", np.s_[n, :, :])]
    for ax, (title, cut) in zip(axes, views):
        img = np.zeros(hull[cut].shape + (3,))
        img[hull[cut]] = (0.85, 0.75, 0.35)  # open: masks do not prove it empty
        img[solid[cut]] = (0.2, 0.4, 0.8)    # the result
        ax.imshow(img, origin="lower")
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("blue: result; yellow: not proved empty by the masks, left empty", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
