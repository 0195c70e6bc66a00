"""Where a fit starts: its bounds, whether its schedule may march the grid as it is, and
the carved hull it starts in, checked against the observed shadows (docs/fit.md steps 2, 3
and 5)."""

from __future__ import annotations

import numpy as np

from ..data.dataset import Dataset
from ..elements import Bounds
from ..errors import DatasetError
from ..model.grid import DensityGrid
from .carve import OPAQUE_PER_VOXEL, carve
from .config import FitConfig
from .evaluate import Evaluator
from .evidence import TrainingError
from .frames import FrameSet, compact_masks, mask_sample, voxel_footprint
from .region import hull_bounds, start_region

#: A carved hull must cast this share of the observed shadows for the fit to stay in it.
HULL_MIN_RECALL = 0.9


def choose_bounds(ds: Dataset, frames: FrameSet, cfg: FitConfig) -> tuple[Bounds, str]:
    """Explicit bounds, the dataset's, or the box of a carved hull (see ``FitConfig.bounds_from``).

    Given bounds are cut at axis-aligned receivers: no camera sees behind the floor.
    """
    if cfg.bounds is not None:
        return clip_to_receivers(Bounds.from_json(cfg.bounds), ds, frames), "config"
    if cfg.bounds_from == "dataset" or (cfg.bounds_from == "auto" and ds.bounds is not None):
        if ds.bounds is None:
            raise DatasetError(f"{ds.root}: bounds_from = 'dataset' but the dataset has no bounds")
        return clip_to_receivers(ds.bounds, ds, frames), "dataset"
    region = start_region(frames, ds.receivers)
    rough = carve(frames, ds.lights, ds.receivers, region, cfg.carve.resolution,
                  cfg.carve.iterations)
    return hull_bounds(rough, region, cfg.carve.start_margin), "carve"


def marched_as_grid_keeps(frames: FrameSet, bounds: Bounds, cfg: FitConfig) -> bool:
    """Whether the masks are compact at the compact schedule's finest grid: at most
    ``data.max_thin_fraction`` of their shadow pixels lie in parts narrower than two of its
    node spacings as the cameras see them (``frames.voxel_footprint``), which marching that
    grid as it is would lose. False without a compact schedule or a camera facing the box."""
    if not cfg.compact_stages:
        return False
    footprint = voxel_footprint(frames, bounds.lo, bounds.hi,
                                max(s.resolution for s in cfg.compact_stages))
    if footprint <= 0:
        return False
    return compact_masks(mask_sample(frames.full_masks), frames.full_size[0] / footprint,
                         cfg.data.max_thin_fraction)


def clip_to_receivers(bounds: Bounds, ds: Dataset, frames: FrameSet) -> Bounds:
    """``bounds`` without the part behind axis-aligned receivers (seen from the cameras)."""
    lo, hi = np.array(bounds.lo), np.array(bounds.hi)
    cameras = frames.cameras[:, :3, 3]
    for rec in ds.receivers:
        axis = int(np.argmax(np.abs(rec.normal)))
        if abs(rec.normal[axis]) > 0.999:
            level = rec.center[axis]
            if np.median(cameras[:, axis]) > level and lo[axis] < level < hi[axis]:
                lo[axis] = level
            elif np.median(cameras[:, axis]) < level and lo[axis] < level < hi[axis]:
                hi[axis] = level
    return Bounds(tuple(lo), tuple(hi))


def hull_grid(hull: np.ndarray, bounds: Bounds) -> DensityGrid:
    """A density grid that is opaque inside a carved hull (to predict its masks)."""
    grid = DensityGrid(bounds, hull.shape[0])
    sigma = np.where(hull, OPAQUE_PER_VOXEL / grid.voxel_size, 0.0)
    return DensityGrid(bounds, hull.shape[0], grid.activation.raw_for(sigma).astype(np.float32),
                       grid.activation)


#: How a hull is carved, in order, until one casts the observed shadows: from the full
#: box, then on a grid twice as fine pooled back (a voxel occupied if any of its eight
#: is), since carving errs by up to a voxel at the surface, which a plate one voxel thick
#: does not survive.
CARVINGS = (("full box", 1), ("full box, twice as fine", 2))


def checked_hull(dataset: Dataset, frames: FrameSet, bounds: Bounds, cfg: FitConfig,
                 evaluator: Evaluator) -> tuple[np.ndarray, dict]:
    """The carved hull (bool [z, y, x] at ``cfg.carve.resolution``) and its check:
    ``shadow_recall`` (the share of the observed shadows it casts), whether it is
    ``trusted`` and which of :data:`CARVINGS` made it.

    Carving starts from the full box: the shadow-volume start assumes an object's
    shadowed floor is seen dark or not at all, which every object lit on top breaks (its
    covered floor is seen lit, through it), and the parts it then carves away need not
    be missed by the shadows (a disc's middle, a cone lit all over). A hull that misses
    observed shadows did not contain the object: it is carved again finer, and if that
    one misses them too, the fit acts in the whole box.
    """
    res = cfg.carve.resolution
    check = TrainingError(evaluator.model(False), frames, 1)
    for name, factor in CARVINGS:
        hull = carve(frames, dataset.lights, dataset.receivers, bounds, factor * res,
                     cfg.carve.iterations, shadow_volume_start=False,
                     sight_clearance=cfg.carve.sight_clearance,
                     floor_consensus=cfg.carve.floor_consensus)
        if factor > 1:
            hull = hull.reshape(res, factor, res, factor, res, factor).any(axis=(1, 3, 5))
        recall = check.shadow_recall(hull_grid(hull, bounds))
        record = {"shadow_recall": recall, "carving": name, "box_share": float(hull.mean())}
        if recall >= HULL_MIN_RECALL:
            return hull, {**record, "trusted": True}
    return hull, {**record, "trusted": False}
