"""Predicting masks of whole frames, and the evaluation numbers of a grid (:class:`Evaluator`)."""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np
import trimesh

from ..cameras import pixel_rays
from ..data.dataset import Dataset
from ..elements import Bounds
from ..model.grid import DensityGrid
from ..model.jit import point_array, vector_array
from ..model.shadow import ShadowConfig, ShadowModel
from .config import FitConfig, marched_factor, shadow_config
from .fit_occupancy import sparse_occupancy
from .frames import FrameSet, pixel_length
from .mesh import density_level, extract
from .mesh_masks import mask_iou
from .metrics import GroundTruth, geometry, mask_metrics

#: Most camera rays predicted in one call (four 256 x 256 frames): frames lit by the
#: same light share one call, so its light map and node visibility are made once.
MAX_RAYS_PER_CALL = 1 << 18


def _batches(ds: Dataset, indices: list[int]):
    """``indices`` split into runs of frames with one light and at most
    :data:`MAX_RAYS_PER_CALL` pixels together (a larger frame is a run of its own)."""
    by_light: dict[int, list[int]] = {}
    for i in indices:
        by_light.setdefault(ds.frames[i].light_index, []).append(i)
    for light, group in by_light.items():
        batch, n = [], 0
        for i in group:
            size = ds.frames[i].intrinsics.w * ds.frames[i].intrinsics.h
            if batch and n + size > MAX_RAYS_PER_CALL:
                yield light, batch
                batch, n = [], 0
            batch.append(i)
            n += size
        yield light, batch


def predict_frames(model: ShadowModel, grid: DensityGrid, ds: Dataset,
                   indices: list[int], occupancy=None) -> list[np.ndarray]:
    """Predicted shadow probability of dataset frames, each (h, w) at its own resolution.

    Frames lit by the same light are predicted together (every ray is independent
    given the light, so the values are those of predicting each frame alone). With an
    ``occupancy`` the prediction takes the sparse path (the same values, to within
    what the solid cell leaves out).
    """

    out: dict[int, np.ndarray] = {}
    with dr.suspend_grad():
        sigma = grid.sigma()
        for light, batch in _batches(ds, indices):
            rays = [pixel_rays(ds.frames[i].intrinsics, ds.frames[i].c2w) for i in batch]
            o, d = (np.concatenate(a).astype(np.float32) for a in zip(*rays))
            pred = model.predict(grid, sigma, light, point_array(o), vector_array(d), 0.5,
                                 occupancy)
            flat, start = np.asarray(pred.shadow), 0
            for i in batch:
                intr = ds.frames[i].intrinsics
                out[i] = flat[start:start + intr.w * intr.h].reshape(intr.h, intr.w)
                start += intr.w * intr.h
    return [out[i] for i in indices]


def predict_frame(model: ShadowModel, grid: DensityGrid, ds: Dataset, i: int) -> np.ndarray:
    """Predicted shadow probability of dataset frame ``i`` at its own resolution, (h, w)."""
    return predict_frames(model, grid, ds, [i])[0]


def heldout_metrics(model: ShadowModel, grid: DensityGrid, ds: Dataset,
                    frames: list[int], occupancy=None) -> dict:
    """Mask IoU and pixel error over the held-out frames, at full resolution."""
    if not frames:
        return {}
    preds = np.stack(predict_frames(model, grid, ds, frames, occupancy))
    targets = np.stack([ds.mask(i) for i in frames])
    return mask_metrics(preds, targets)


@dataclass
class Metrics:
    """The evaluation numbers of one grid (and its mesh), as in ``metrics.json``."""

    mask_iou: float | None = None
    """Held-out mask IoU of the density's predicted masks."""
    pixel_error: float | None = None
    """Held-out fraction of wrong pixels."""
    mesh_mask_iou: float | None = None
    """Held-out mask IoU of the mesh's exact (ray-traced) shadows."""
    volumetric_iou: float | None = None
    """Against the ground-truth mesh, when there is one."""
    chamfer: float | None = None
    """Symmetric Chamfer distance over the ground truth's bounding-box diagonal."""
    fscore: float | None = None
    """F-score at 1 % of the diagonal."""

    def to_json(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if v is not None}

    @classmethod
    def from_json(cls, data: dict) -> "Metrics":
        return cls(**{k: data[k] for k in cls.__dataclass_fields__ if k in data})


@dataclass
class RunMetrics:
    """What ``metrics.json`` records about a run (:func:`~shadowcarve.fitting.pipeline.evaluate`)."""

    dataset: str
    """The dataset folder (absolute)."""
    method: str
    """What the result is: ``fit``, ``depth_map`` or ``carve``."""
    bounds: list
    """The reconstruction box, ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``."""
    bounds_from: str
    """Where the box came from: ``config``, ``dataset`` or ``carve``."""
    image_width: int
    """Working image width, pixels."""
    smooth_pairs: int
    """Taubin smoothing pairs applied to both meshes."""
    carve: Metrics
    """The carving baseline's numbers."""
    density_level: float
    """Extinction at which the mesh is cut (0.5 of the hull's occupancy for carving)."""
    fit: Metrics | None = None
    """The result's numbers (None for ``method = "carve"``)."""
    surface_optical_depth: float | None = None
    """``mesh.surface_optical_depth`` the level was derived from."""
    prune: dict | None = None
    """What evidence pruning removed (``evidence.PruneReport``), with ``before`` numbers."""
    hull: dict | None = None
    """``shadow_recall`` of the carved hull, whether the fit ``trusted`` it and where the
    fit started (``start``: ``hull`` or ``empty``, what ``optim.start = "auto"`` chose)."""
    view: dict | None = None
    """Depth and normal errors from a ground-truth view (``view_metrics``), per mesh."""
    depth_map: dict | None = None
    """A depth-map fit's ``node_px`` per stage that ran (``depth_map.used_stages``)."""
    method_choice: dict | None = None
    """Where ``method = "auto"`` fitted both methods: each one's held-out mask IoU, its
    stage times and which was kept (``methods.choice_record``)."""
    undetermined: dict | None = None
    """How much of the open space the result leaves empty (``evidence.undetermined``)."""
    input: str | None = None
    """The scene file or dataset folder the run was started from."""
    time: dict | None = None
    """``total_s``, ``carve_s`` and ``stages_s``."""
    peak_memory_mb: float | None = None
    """Peak resident memory of the process."""

    def to_json(self) -> dict:
        out = {}
        for key in ("input", *self.__dataclass_fields__):
            value = getattr(self, key)
            if isinstance(value, Metrics):
                value = value.to_json()
            if value is not None:
                out[key] = value
        return out


def evaluation_samples(cfg: FitConfig) -> float:
    """Samples per voxel the evaluation marches with: the last stage's (what the fit
    ended on), or a stage's default for carving alone."""
    return shadow_config(cfg).samples_per_voxel * marched_factor(cfg)


def fitted_model(dataset: Dataset, frames: FrameSet, bounds: Bounds,
                 cfg: FitConfig) -> ShadowModel:
    """The forward model a fit's result is predicted with: the last stage's settings, with
    the light maps bounded by ``frames``' working pixel at ``bounds`` (what the evaluation
    and the studies that rebuild a fit's predictions use)."""
    return ShadowModel(dataset.lights, dataset.receivers, bounds,
                       shadow_config(cfg, pixel=pixel_length(frames, bounds.lo, bounds.hi)))


class Evaluator:
    """Held-out mask metrics and, with a ground truth, geometry metrics of a grid.

    Parameters
    ----------
    dataset, frames, bounds, cfg
        What the fit ran on and with.
    gt : trimesh.Trimesh, optional
        The ground-truth mesh.
    """

    def __init__(self, dataset: Dataset, frames: FrameSet, bounds: Bounds, cfg: FitConfig,
                 gt: trimesh.Trimesh | None = None):
        self.dataset, self.frames, self.bounds, self.cfg = dataset, frames, bounds, cfg
        self.heldout = [int(i) for i in np.flatnonzero(frames.heldout)]
        self.gt = GroundTruth(gt, samples=cfg.score.surface_samples,
                              lattice_n=cfg.score.iou_lattice) if gt is not None else None
        spv = evaluation_samples(cfg)
        fit_res = cfg.stages[-1].resolution if cfg.stages else cfg.carve.resolution
        # The same shadow bias in world length for the carved hull's coarser grid.
        carve_bias = cfg.model.shadow_bias_voxels * cfg.carve.resolution / fit_res
        # Built once: each model caches its light maps' geometry.
        self._models = {
            True: fitted_model(dataset, frames, bounds, cfg),
            False: ShadowModel(dataset.lights, dataset.receivers, bounds,
                               ShadowConfig(test=cfg.shadow_test, samples_per_voxel=spv,
                                            shadow_bias_voxels=carve_bias))}
        self._last_mesh: tuple | None = None
        self._last_occupancy: tuple | None = None
        self._last_heldout: tuple | None = None

    def model(self, fitted: bool = True) -> ShadowModel:
        """The forward model for a fitted grid's marched view, or (``fitted=False``) for a
        grid marched as it is (the carving baseline's)."""
        return self._models[fitted]

    def view(self, grid: DensityGrid) -> DensityGrid:
        """What the forward model marches for a fitted grid (and what the mesh is cut from)."""
        return grid.marched(marched_factor(self.cfg))

    def numbers(self, grid: DensityGrid, mesh: trimesh.Trimesh | None,
                fitted: bool = True) -> Metrics:
        """Held-out mask metrics of the density and, for ``mesh`` (unless None), of the
        mesh's exact shadow masks and the geometry metrics."""
        out = Metrics(**(self.heldout_of(grid) if fitted else heldout_metrics(
            self.model(False), grid, self.dataset, self.heldout)))
        if mesh is not None and self.heldout:
            out.mesh_mask_iou = mask_iou([mesh], self.frames, self.heldout,
                                         self.dataset.lights, self.dataset.receivers)[0]
        if self.gt is not None and mesh is not None:
            g = geometry(mesh, self.gt)
            out.volumetric_iou, out.chamfer, out.fscore = g.iou, g.chamfer, g.fscore
        return out

    def __call__(self, grid: DensityGrid, full: bool = True) -> dict:
        """Anytime evaluation during a fit; ``full`` adds the mesh and its geometry."""
        return self.numbers(grid, self.mesh(grid) if full else None).to_json()

    def heldout_of(self, grid: DensityGrid) -> dict:
        """Held-out mask metrics of a fitted grid's marched view (:func:`heldout_metrics`).
        The last result is kept with the raw values it was made from, as the mesh is: the
        kept result is scored once, not again for the method choice and the record."""
        if self._last_heldout is None or self._last_heldout[0] is not grid.raw:
            self._last_heldout = (grid.raw, heldout_metrics(
                self.model(), self.view(grid), self.dataset, self.heldout, self.occupancy(grid)))
        return dict(self._last_heldout[1])

    def occupancy(self, grid: DensityGrid):
        """The sparse path's occupancy for predicting a fitted grid where the fit's
        ``model.sparse`` rule marches it sparsely (large grids), else None. The last one
        is kept with the raw values it was made from, as the mesh is."""
        if self._last_occupancy is None or self._last_occupancy[0] is not grid.raw:
            self._last_occupancy = (grid.raw, sparse_occupancy(
                grid, self.cfg.model.sparse, marched_factor(self.cfg))[0])
        return self._last_occupancy[1]

    def level(self, grid: DensityGrid) -> float:
        """The mesh's extinction level for a grid of this voxel size."""
        return density_level(grid.voxel_size, self.cfg.mesh.surface_optical_depth)

    def mesh(self, grid: DensityGrid) -> trimesh.Trimesh:
        """The fit's mesh: the marched field's level set at ``level``, smoothed.

        The last result is kept with the raw values it was cut from (the trainer
        replaces ``grid.raw`` every step), so the final mesh is not cut twice.
        """
        if self._last_mesh is not None and self._last_mesh[0] is grid.raw:
            return self._last_mesh[1]
        mesh = extract(self.view(grid).sigma_numpy(), grid.bounds, self.level(grid),
                       smooth_pairs=self.cfg.mesh.smooth_pairs)
        self._last_mesh = (grid.raw, mesh)
        return mesh
