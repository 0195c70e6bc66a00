"""A whole fit, from a scene or a dataset folder to a run folder.

Steps: resolve the input (a scene is synthesised once into ``data/NAME`` and
reused while the scene files are unchanged), read and check the dataset, find
the bounds, carve (the baseline and the fit's start), fit stage by stage with a
checkpoint after each, then write the mesh, the grid, the metrics, the plots and
``report.md``.
"""

from __future__ import annotations

import hashlib
import json
import resource
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..data.dataset import Dataset, load_dataset
from ..elements import Bounds
from ..errors import DatasetError, ShadowcarveError
from ..model.grid import DensityGrid
from ..model.shadow import ShadowConfig, ShadowModel
from ..scene.meshes import write_mesh_atomic
from . import report
from .carve import OPAQUE_PER_VOXEL, carve
from .config import (FitConfig, difference, load_toml, merge, save_toml,
                     shadow_config, to_dict)
from .evaluate import heldout_metrics, predict_frame
from .evidence import TrainingError, prune_unsupported, undetermined
from .frames import FrameSet, load_frames
from .level import LevelChoice, choose_level
from .mesh import density_level, extract
from .mesh_masks import mask_iou
from .metrics import GroundTruth, geometry
from .region import hull_bounds, start_region
from .trainer import Trainer

CHECKPOINT = "checkpoint.npz"


def scene_hash(scene: Path) -> str:
    """Hash of a scene file and its sidecar (what synthesis depends on)."""
    h = hashlib.sha256(scene.read_bytes())
    sidecar = scene.with_suffix(".toml")
    if sidecar.is_file():
        h.update(sidecar.read_bytes())
    return h.hexdigest()[:16]


def resolve_dataset(source: Path, data_root: Path = Path("data"), progress=None) -> Path:
    """The dataset folder for ``source``: itself, or a cached synthesis of a scene file."""
    if source.is_dir():
        return source
    if source.suffix.lower() != ".xml":
        raise ShadowcarveError(f"{source} is neither a dataset folder nor a scene (.xml) file")
    if not source.is_file():
        raise ShadowcarveError(f"scene file {source} does not exist")
    out = data_root / source.stem
    stamp = out / ".scene_hash"
    digest = scene_hash(source)
    if stamp.is_file() and stamp.read_text() == digest and (out / "transforms.json").is_file():
        return out
    from ..scene.loader import load_scene
    from ..synthesis.synthesize import synthesize

    scene = load_scene(source)
    synthesize(scene, out, progress=progress)
    stamp.write_text(digest)
    return out


@dataclass
class RunContext:
    """What the stages of a run share."""

    out: Path
    dataset: Dataset
    frames: FrameSet
    cfg: FitConfig
    bounds: Bounds
    bounds_from: str
    gt: trimesh.Trimesh | None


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
    rough = carve(frames, ds.lights, ds.receivers, region, 32, 20)
    return hull_bounds(rough, region, cfg.carve.start_margin), "carve"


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


def mesh_field(cfg: FitConfig, grid: DensityGrid, view: DensityGrid | None = None) -> DensityGrid:
    """The grid whose nodes a fit's mesh is cut from (``mesh.source``): ``grid`` itself, or
    the field the forward model marches (``view``, made from ``grid`` if not given)."""
    if cfg.mesh.source == "nodes":
        return grid
    return view if view is not None else grid.marched(cfg.model.supersample)


class Evaluator:
    """Held-out mask metrics and, with a ground truth, geometry metrics of a grid."""

    def __init__(self, ctx: RunContext):
        self.ctx = ctx
        self.heldout = [int(i) for i in np.flatnonzero(ctx.frames.heldout)]
        self.gt = GroundTruth(ctx.gt) if ctx.gt is not None else None
        ds, cfg = ctx.dataset, ctx.cfg
        # Built once: each model caches its light maps' geometry.
        self._models = {fitted: ShadowModel(ds.lights, ds.receivers, ctx.bounds, config)
                        for fitted, config in ((True, shadow_config(cfg)),
                                               (False, ShadowConfig(test=cfg.shadow_test)))}
        self._last_mesh: tuple | None = None

    def model(self, fitted: bool = True) -> ShadowModel:
        """The forward model for a fitted grid's marched view, or (``fitted=False``) for a
        grid marched as it is (the carving baseline's)."""
        return self._models[fitted]

    def view(self, grid: DensityGrid) -> DensityGrid:
        """What the forward model marches for a fitted grid."""
        return grid.marched(self.ctx.cfg.model.supersample)

    def numbers(self, grid: DensityGrid, mesh: trimesh.Trimesh | None,
                fitted: bool = True) -> dict:
        """Held-out mask metrics of the density and, for ``mesh`` (unless None), of the
        mesh's exact shadow masks (``mesh_mask_iou``) and the geometry metrics."""
        view = self.view(grid) if fitted else grid
        ctx = self.ctx
        out = heldout_metrics(self.model(fitted), view, ctx.dataset, self.heldout)
        if mesh is not None and self.heldout:
            out["mesh_mask_iou"] = mask_iou([mesh], ctx.frames, self.heldout,
                                            ctx.dataset.lights, ctx.dataset.receivers)[0]
        if self.gt is not None and mesh is not None:
            out.update(geometry(mesh, self.gt).to_json())
        return out

    def __call__(self, grid: DensityGrid, full: bool = True) -> dict:
        """Anytime evaluation during a fit; ``full`` adds the ground-truth geometry."""
        if not full:
            return self.numbers(grid, None)
        mesh, choice = self.mesh(grid)
        return {**self.numbers(grid, mesh), "surface_optical_depth": choice.optical_depth}

    def mesh(self, grid: DensityGrid) -> tuple[trimesh.Trimesh, LevelChoice]:
        """The fit's mesh: the level set of ``mesh_field`` at the rule's optical depth
        (an extinction of ``optical_depth / h``, ``h`` the fit's voxel size).

        The last result is kept with the raw values it was cut from (the trainer
        replaces ``grid.raw`` every step), so the fit's final mesh does not rerun the
        rule that its last evaluation just ran.
        """
        if self._last_mesh is not None and self._last_mesh[0] is grid.raw:
            return self._last_mesh[1:]
        m = self.ctx.cfg.mesh
        view = self.view(grid)
        surface = mesh_field(self.ctx.cfg, grid, view)
        choice = choose_level(m.rule, m.surface_optical_depth, m.fractions, self.model(), view,
                              surface, grid.voxel_size, self.ctx.frames)
        level = density_level(grid.voxel_size, choice.optical_depth)
        mesh = extract(surface.sigma_numpy(), grid.bounds, level, smooth_pairs=m.smooth_pairs)
        self._last_mesh = (grid.raw, mesh, choice)
        return mesh, choice


def write_jsonl(path: Path, trainer: Trainer) -> None:
    with open(path, "w") as fh:
        for rec in trainer.history.steps:
            fh.write(json.dumps({"kind": "step", **rec}) + "\n")
        for rec in trainer.history.evals:
            fh.write(json.dumps({"kind": "eval", **rec}) + "\n")


def run_config(out: Path) -> FitConfig:
    """The configuration a run folder was made with (its ``config.toml``)."""
    path = Path(out) / "config.toml"
    if not path.is_file():
        raise ShadowcarveError(f"--resume: {out} has no run to resume (no config.toml)")
    return merge(FitConfig(), load_toml(path), str(path))


def check_resume(out: Path, cfg: FitConfig) -> None:
    """Refuse to resume ``out`` with a configuration other than its own, naming the
    first differences."""
    changes = difference(cfg, run_config(out))
    if changes:
        shown = ", ".join(f"{k} = {v!r}" for k, v in list(changes.items())[:3])
        more = f" and {len(changes) - 3} more" if len(changes) > 3 else ""
        raise ShadowcarveError(f"--resume: {out} was made with another configuration "
                               f"(this one has {shown}{more}); resume without --preset, "
                               "--config or flags, or start a new --out")


def run_stamp(cfg: FitConfig, ds: Dataset) -> str:
    """Hash of a configuration and of a dataset's description and masks: what a
    checkpoint must match to be resumed."""
    h = hashlib.sha256(json.dumps(to_dict(cfg), sort_keys=True).encode())
    h.update((Path(ds.root) / "transforms.json").read_bytes())
    for frame in ds.frames:
        h.update((Path(ds.root) / frame.shadow_mask_path).read_bytes())
    return h.hexdigest()[:16]


def run_fit(source, out, cfg: FitConfig, resume: bool = False, data_root=Path("data"),
            on_stage=None, on_step=None) -> dict:
    """Run a whole fit and return its metrics (also written to ``out/metrics.json``).

    ``on_stage(k, stage)`` and ``on_step(k, i, record)`` report progress.
    """
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        check_resume(out, cfg)
    else:
        save_toml(cfg, out / "config.toml")
    root = resolve_dataset(Path(source), Path(data_root))
    ds = load_dataset(root)
    stamp = run_stamp(cfg, ds)
    frames = load_frames(ds, cfg.data.image_size, cfg.data.holdout_every, cfg.data.views,
                         cfg.data.min_image_size, cfg.data.max_thin_fraction)
    bounds, bounds_from = choose_bounds(ds, frames, cfg)
    gt = trimesh.load(root / ds.gt_mesh_path, force="mesh") if ds.gt_mesh_path else None
    ctx = RunContext(out, ds, frames, cfg, bounds, bounds_from, gt)
    evaluator = Evaluator(ctx)

    t_carve = time.perf_counter()
    hull = carve(frames, ds.lights, ds.receivers, bounds, cfg.carve.resolution,
                 cfg.carve.iterations)
    carve_s = time.perf_counter() - t_carve
    carve_mesh = extract(hull.astype(np.float32), bounds, 0.5, smooth_pairs=cfg.mesh.smooth_pairs)
    write_mesh_atomic(carve_mesh, out / "carve_mesh.ply")
    carve_grid = hull_grid(hull, bounds)
    metrics = {"input": str(source), "dataset": str(root), "method": cfg.method,
               "bounds": bounds.to_json(), "bounds_from": bounds_from,
               "image_width": frames.intrinsics.w,
               "smooth_pairs": cfg.mesh.smooth_pairs,  # both meshes, either method
               "carve": evaluator.numbers(carve_grid, carve_mesh, fitted=False)}

    if cfg.method == "carve":
        grid, mesh, trainer = carve_grid, carve_mesh, None
        metrics["density_level"] = 0.5
    else:
        trainer = Trainer(frames, ds.lights, ds.receivers, bounds, cfg, hull, evaluate=evaluator)
        if resume and (out / CHECKPOINT).is_file():
            trainer.load(out / CHECKPOINT, stamp)
        for k in range(trainer.stages_done, len(cfg.stages)):
            if on_stage is not None:
                on_stage(k, cfg.stages[k])
            trainer.run_stage(k, on_step)
            trainer.save(out / CHECKPOINT, stamp)
            write_jsonl(out / "metrics.jsonl", trainer)
        grid = trainer.grid
        if cfg.evidence.prune:
            grid, metrics["prune"] = prune(evaluator, trainer, frames, cfg)
        mesh, choice = evaluator.mesh(grid)
        pruned = metrics.get("prune", {}).get("removed", 0) > 0
        metrics["fit"] = evaluator.numbers(grid, mesh) if pruned else \
            final_numbers(evaluator, trainer, grid, mesh, choice)
        metrics["density_level"] = density_level(grid.voxel_size, choice.optical_depth)
        metrics["surface_optical_depth"] = choice.optical_depth
        metrics["level"] = {"rule": cfg.mesh.rule, "source": cfg.mesh.source,
                            "silhouette_iou": choice.agreement}
        surface = mesh_field(cfg, grid)
        metrics["undetermined"] = undetermined(hull, surface.sigma_numpy() >= metrics["density_level"],
                                               out / "undetermined.png")
    finish_outputs(ctx, evaluator, grid, mesh, carve_grid, carve_mesh, trainer,
                   metrics["density_level"])
    stages_s = trainer.history.stage_times if trainer else []
    metrics["time"] = {"total_s": time.perf_counter() - start, "carve_s": carve_s,
                       "stages_s": stages_s}
    metrics["peak_memory_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    images = [name for name in ("loss.png", "masks.png", "meshes.png", "undetermined.png")
              if (out / name).is_file()]
    report.write_report(out / "report.md", metrics, (out / "config.toml").read_text(), images)
    return metrics


def prune(evaluator: Evaluator, trainer: Trainer, frames: FrameSet,
          cfg: FitConfig) -> tuple[DensityGrid, dict]:
    """The fitted grid without its unsupported parts (``fitting/evidence.py``), and a record of
    what was removed; with a ground truth the record also has the unpruned mesh's
    geometry numbers, so every run shows what pruning changed."""
    grid = trainer.grid
    error = TrainingError(evaluator.model(), frames, cfg.model.supersample)
    level = density_level(grid.voxel_size, cfg.mesh.surface_optical_depth)
    min_pixels = cfg.evidence.min_pixels_per_frame * int(frames.train.sum())
    pruned, report = prune_unsupported(grid, level, error, min_pixels)
    record = report.to_json()
    if report.removed and evaluator.gt is not None:
        record["before"] = geometry(evaluator.mesh(grid)[0], evaluator.gt).to_json()
    trainer.grid = pruned
    return pruned, record


def final_numbers(evaluator: Evaluator, trainer: Trainer, grid: DensityGrid,
                  mesh: trimesh.Trimesh, choice: LevelChoice) -> dict:
    """The fitted grid's evaluation numbers, reusing the last stage's when they are of
    this very grid and mesh."""
    last = trainer.history.evals[-1] if trainer.history.evals else None
    if last is not None and last["stage"] == len(trainer.cfg.stages) - 1 and \
            last.get("surface_optical_depth") == choice.optical_depth:
        return {k: v for k, v in last.items()
                if k not in ("stage", "step", "time", "surface_optical_depth")}
    return evaluator.numbers(grid, mesh)


def load_run(run: Path, check_files: bool = True) -> tuple[Dataset, DensityGrid, FitConfig]:
    """A finished run's dataset, fitted grid and configuration, read back from what
    :func:`finish_outputs` and ``config.toml`` left in ``run`` (for studies of a fit)."""
    run = Path(run)
    ds = load_dataset(json.loads((run / "metrics.json").read_text())["dataset"],
                      check_files=check_files)
    with np.load(run / "density.npz") as data:
        res = int(data["resolution"])
        grid = DensityGrid(Bounds.from_json(data["bounds"].tolist()), res,
                           np.asarray(data["raw"], np.float32).reshape((res,) * 3))
    return ds, grid, run_config(run)


def finish_outputs(ctx: RunContext, evaluator: Evaluator, grid, mesh, carve_grid, carve_mesh,
                   trainer, mesh_level: float) -> None:
    """mesh.ply, density.npz (with the density level ``mesh`` was cut at), density.vol
    (the field the forward model marches), plots and renders."""
    out = ctx.out
    fitted = trainer is not None
    write_mesh_atomic(mesh, out / "mesh.ply")
    np.savez(out / "density.npz", sigma=grid.sigma_numpy(), raw=np.asarray(grid.raw),
             bounds=np.asarray(ctx.bounds.to_json()), resolution=grid.res,
             density_level=mesh_level,
             supersample=ctx.cfg.model.supersample if fitted else 1)
    view = evaluator.view(grid) if fitted else grid
    view.write_vol(out / "density.vol")
    if fitted:
        report.plot_history(trainer.history, out / "loss.png")
    rows = []
    for i in [int(i) for i in np.flatnonzero(ctx.frames.heldout)][:4]:
        rows.append((f"frame {i}", [ctx.dataset.mask(i).astype(float),
                                    predict_frame(evaluator.model(fitted), view, ctx.dataset, i),
                                    predict_frame(evaluator.model(False), carve_grid,
                                                  ctx.dataset, i)]))
    if rows:
        report.mask_panel(rows, ["target", "fit" if trainer else "carve", "carving"],
                          out / "masks.png")
    meshes = [("ground truth", ctx.gt)] if ctx.gt is not None else []
    meshes += [("fit", mesh)] if trainer else []
    meshes += [("carving", carve_mesh)]
    report.render_meshes(meshes, out / "meshes.png")
