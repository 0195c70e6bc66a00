"""A whole fit in three layers: :func:`fit` (dataset and configuration to a
:class:`FitState`), :func:`evaluate` (the state's numbers) and
``outputs.write_run`` (the run folder); :func:`run_fit` chains them for the CLI and the API.

:func:`fit` reads and checks the dataset's frames, finds the bounds, carves (the baseline
and the fit's start), fits stage by stage (with a checkpoint after each when given a run
folder), removes the parts of the solid no mask needs and cuts the mesh; for one camera
looking straight down it also fits the camera's depth map and keeps whichever result
predicts the held-out masks better (``fitting/methods.py``).
"""

from __future__ import annotations

import resource
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ..data.cache import resolve_dataset
from ..data.dataset import Dataset, load_dataset
from ..elements import Bounds
from ..model.grid import DensityGrid
from ..model.jit import release_cached_memory
from .config import FitConfig, marched_factor, schedule_for
from .configfile import save_toml
from .depth_map import DepthMapResult, as_density, fit_depth_map, mesh_of, nearest_resampled
from .enclosed import fill_enclosed
from .evaluate import Evaluator, Metrics, RunMetrics
from .evidence import TrainingError, prune_unsupported, undetermined
from .frames import FrameSet, load_frames
from .mesh import extract
from .methods import Candidate, candidate_methods, choice_record, kept, view_sources
from .runs import CHECKPOINT, check_resume, run_stamp
from .start import checked_hull, choose_bounds, hull_grid, marched_as_grid_keeps
from .trainer import Trainer, carving_bounded
from .view_metrics import has_view_truth, mesh_z_depth, view_metrics


@dataclass
class FitState:
    """Everything a fit made, in memory."""

    cfg: FitConfig
    dataset: Dataset
    frames: FrameSet
    bounds: Bounds
    bounds_from: str
    """``config``, ``dataset`` or ``carve``: where the bounds came from."""
    hull: np.ndarray
    """The carved hull, bool [z, y, x] at ``cfg.carve.resolution``."""
    carve_grid: DensityGrid
    """The hull as an opaque density grid (the carving baseline)."""
    carve_mesh: trimesh.Trimesh
    evaluator: Evaluator
    gt: trimesh.Trimesh | None = None
    trainer: Trainer | None = None
    """None for ``method = "carve"``."""
    grid: DensityGrid | None = None
    """The result's grid (the hull's for carving alone)."""
    mesh: trimesh.Trimesh | None = None
    prune: dict = field(default_factory=dict)
    """What evidence pruning removed (``fitting/evidence.py``)."""
    hull_check: dict = field(default_factory=dict)
    """``shadow_recall`` of the carved hull, whether the fit ``trusted`` it and where
    ``optim.start`` made it ``start`` (``hull`` or ``empty``)."""
    times: dict = field(default_factory=dict)
    """``carve_s`` and ``stages_s``."""
    method: str = "fit"
    """What ran: ``fit``, ``depth_map`` or ``carve`` (``auto`` resolved)."""
    depth: DepthMapResult | None = None
    """The fitted depth map (``method = "depth_map"``)."""
    choice: dict | None = None
    """Where ``auto`` fitted two methods: each one's held-out score and which was kept
    (``methods.choice_record``)."""
    others: list = field(default_factory=list)
    """The results not kept (``methods.Candidate``)."""

    @property
    def fitted(self) -> bool:
        """Whether the result was optimised (not carving alone)."""
        return self.method != "carve"

    @property
    def open_space(self) -> np.ndarray:
        """Where the masks do not prove space empty: the hull, or the whole box when the
        hull was not trusted (bool [z, y, x])."""
        return self.hull if self.hull_check.get("trusted", True) else np.ones_like(self.hull)


def fit(dataset: Dataset, cfg: FitConfig, out=None, resume: bool = False,
        on_stage=None, on_step=None) -> FitState:
    """Carve, fit and cut the mesh of ``dataset`` under ``cfg``.

    Parameters
    ----------
    dataset
        A loaded dataset.
    cfg
        The full configuration (``config.resolve``); the returned state's has the schedule
        that ran as its ``stages`` (``config.schedule_for``, from the masks).
    out : path, optional
        Run folder for a checkpoint after every stage (nothing else is written here).
    resume
        Continue from ``out``'s checkpoint (refused unless it was made with ``cfg`` and
        this dataset).
    on_stage, on_step
        Progress: ``on_stage(k, stage)``, ``on_step(k, i, record)``.
    """
    frames = load_frames(dataset, cfg.data.image_size, cfg.data.holdout_every, cfg.data.views,
                         cfg.data.min_image_size, cfg.data.max_thin_fraction)
    bounds, bounds_from = choose_bounds(dataset, frames, cfg)
    cfg = schedule_for(cfg, marched_as_grid_keeps(frames, bounds, cfg))
    gt = trimesh.load(Path(dataset.root) / dataset.gt_mesh_path, force="mesh") \
        if dataset.gt_mesh_path else None
    evaluator = Evaluator(dataset, frames, bounds, cfg, gt)
    t0 = time.perf_counter()
    hull, check = checked_hull(dataset, frames, bounds, cfg, evaluator)
    carve_mesh = extract(hull.astype(np.float32), bounds, 0.5, smooth_pairs=cfg.mesh.smooth_pairs)
    state = FitState(cfg, dataset, frames, bounds, bounds_from, hull, hull_grid(hull, bounds),
                     carve_mesh, evaluator, gt, times={"carve_s": time.perf_counter() - t0,
                                                       "stages_s": []})
    state.hull_check = check
    methods = candidate_methods(cfg.method, frames.cameras, dataset.receivers)
    if methods == ("carve",):
        state.method, state.grid, state.mesh = "carve", state.carve_grid, carve_mesh
        return state
    candidates, done = [], 0
    for method in methods:
        stage_cb, step_cb = _shifted(on_stage, done), _shifted(on_step, done)
        if method == "depth_map":
            start = _density_depth(state, candidates) if cfg.depth_map.refine_density_fit \
                else None
            fit_view_depth(state, stage_cb, step_cb, start)
        else:
            fit_density(state, out, resume, stage_cb, step_cb)
        done += len(state.times["stages_s"])
        candidates.append(_candidate(state))
    if len(candidates) > 1:
        best = kept(candidates)
        _restore(state, best)
        state.choice = choice_record(candidates, best)
        state.others = [c for c in candidates if c is not best]
    return state


def _shifted(callback, offset: int):
    """A progress callback whose stage index continues after ``offset`` earlier stages."""
    if callback is None or offset == 0:
        return callback
    return lambda k, *rest: callback(k + offset, *rest)


def _candidate(state: FitState) -> Candidate:
    """The state's current result as a :class:`Candidate`, with its own held-out score."""
    if state.depth is not None:
        heldout = dict(state.depth.heldout)
    else:
        heldout = state.evaluator.heldout_of(state.grid)
    return Candidate(state.method, state.grid, state.mesh, state.trainer, state.depth,
                     dict(state.prune), list(state.times["stages_s"]), heldout)


def _restore(state: FitState, c: Candidate) -> None:
    """Make ``c`` the state's result."""
    state.method, state.grid, state.mesh = c.method, c.grid, c.mesh
    state.trainer, state.depth, state.prune = c.trainer, c.depth, c.prune
    state.times["stages_s"] = c.stages_s


def fit_density(state: FitState, out=None, resume: bool = False, on_stage=None,
                on_step=None) -> FitState:
    """The density-grid fit: stage by stage from the carved hull (or empty space), with a
    checkpoint after each stage when given a run folder, then evidence pruning and the mesh."""
    cfg, frames, dataset = state.cfg, state.frames, state.dataset
    state.method, state.depth = "fit", None
    trainer = Trainer(frames, dataset.lights, dataset.receivers, state.bounds, cfg,
                      state.hull if state.hull_check["trusted"] else np.ones_like(state.hull),
                      evaluate=state.evaluator)
    trainer.hull_trusted = state.hull_check["trusted"]
    state.hull_check["start"] = "hull" if trainer.starts_from_hull() else "empty"
    stamp = run_stamp(cfg, dataset) if out is not None else ""
    if resume and out is not None and (Path(out) / CHECKPOINT).is_file():
        trainer.load(Path(out) / CHECKPOINT, stamp)
    for k in range(trainer.stages_done, len(cfg.stages)):
        if on_stage is not None:
            on_stage(k, cfg.stages[k])
        trainer.run_stage(k, on_step)
        if out is not None:
            trainer.save(Path(out) / CHECKPOINT, stamp)
    state.trainer, state.times["stages_s"] = trainer, trainer.history.stage_times
    release_cached_memory()  # the edits allocate other sizes than the steps
    state.prune = prune(state.evaluator, trainer, frames, cfg) \
        if cfg.evidence.prune or cfg.evidence.fill else {}
    if cfg.evidence.refine_steps > 0:
        state.prune = refine_and_prune(state.evaluator, trainer, frames, cfg, state.prune)
    state.grid = trainer.grid
    state.mesh = state.evaluator.mesh(state.grid)
    return state


def _density_depth(state: FitState, candidates: list) -> np.ndarray | None:
    """The z-depth, from the one camera, of a density fit already made that predicts some
    of the held-out shadows (None otherwise: an empty result gives nothing to refine)."""
    done = [c for c in candidates if c.method == "fit" and len(c.mesh.faces)
            and c.heldout.get("mask_iou")]
    return mesh_z_depth(done[0].mesh, state.dataset, 0) if done else None


def fit_view_depth(state: FitState, on_stage=None, on_step=None,
                   start_depth: np.ndarray | None = None) -> FitState:
    """The depth-map fit of a one-camera dataset, at the masks' own resolution (refining
    ``start_depth``, a z-depth per pixel, when given)."""
    cfg, ds = state.cfg, state.dataset
    state.method, state.trainer, state.prune = "depth_map", None, {}
    frames = load_frames(ds, ds.frames[0].intrinsics.w, cfg.data.holdout_every,
                         cfg.data.views)
    lights = light_positions(ds.lights, state.bounds)
    bounded = state.hull_check["trusted"] and carving_bounded(state.hull, frames)
    start = cfg.optim.start if cfg.optim.start != "auto" else "hull" if bounded else "empty"
    if start_depth is None:  # else the density fit's start stands
        state.hull_check["start"] = start
    state.depth = fit_depth_map(frames, lights, state.bounds, cfg.depth_map, cfg.seed,
                                on_stage, on_step, cfg.data.max_thin_fraction,
                                state.hull if start == "hull" else None, start_depth)
    state.times["stages_s"] = state.depth.history.stage_times
    res = cfg.depth_map.mesh_resolution
    state.grid = as_density(state.depth, state.bounds, res)
    state.mesh = mesh_of(state.depth, state.bounds, res, cfg.mesh.smooth_pairs)
    return state


def light_positions(lights, bounds: Bounds) -> np.ndarray:
    """Point positions of the lights, (L, 3); a directional light stands in as a point
    10^4 box diagonals away against its direction."""
    lo, hi = np.array(bounds.lo), np.array(bounds.hi)
    far = 1e4 * np.linalg.norm(hi - lo)
    return np.array([light.position if light.position is not None else
                     0.5 * (lo + hi) - far * np.asarray(light.direction) for light in lights],
                    np.float64)


def prune(evaluator: Evaluator, trainer: Trainer, frames: FrameSet, cfg: FitConfig,
          changed: bool = False) -> dict:
    """Replace the trainer's grid by one without its unsupported parts and layers on the
    receivers (``fitting/evidence.py``), then with the space its outlines enclose filled
    where the masks allow (``fitting/enclosed.py``), and return a record of what changed
    (``changed``: the grid already differs from the schedule's end); with a ground truth
    the record also has the schedule's end numbers, so every run shows what the edits
    changed."""
    grid = trainer.grid
    error = TrainingError(evaluator.model(), frames, marched_factor(cfg), cfg.model.sparse)
    min_pixels = cfg.evidence.min_pixels_per_frame * error.frames
    level = evaluator.level(grid)
    edited, record = grid, {}
    if cfg.evidence.prune:
        edited, report = prune_unsupported(grid, level, error, min_pixels,
                                           tuple(evaluator.dataset.receivers),
                                           cfg.evidence.layer_voxels)
        record, changed = report.to_json(), changed or report.changed
    if cfg.evidence.fill:
        allowed = trainer.allowed(grid.res)
        allowed = np.ones((grid.res,) * 3, bool) if allowed is None else allowed
        edited, filled = fill_enclosed(edited, level, error, frames, allowed, min_pixels)
        record["fill"], changed = filled.to_json(), changed or filled.filled > 0
    before = schedule_end_numbers(trainer)
    if changed and before:
        record["before"] = before
    record["changed"] = changed
    trainer.grid = edited
    return record


def refine_and_prune(evaluator: Evaluator, trainer: Trainer, frames: FrameSet,
                     cfg: FitConfig, first: dict) -> dict:
    """``evidence.refine_steps`` more steps from the grid :func:`prune` edited (``first``
    is its record), then :func:`prune` again; the record of both, with the first edits'
    numbers when there is a ground truth."""
    first = {k: v for k, v in first.items() if k != "before"}
    if evaluator.gt is not None:
        first["numbers"] = evaluator.numbers(trainer.grid, evaluator.mesh(trainer.grid)).to_json()
    trainer.refine(cfg.evidence.refine_steps)
    # The refinement changed the grid, whatever the second edits do (it does not evaluate,
    # so the trainer's last evaluation is still the schedule's end).
    record = prune(evaluator, trainer, frames, cfg, changed=True)
    record["refined"] = {"steps": cfg.evidence.refine_steps, "first": first}
    return record


def schedule_end_numbers(trainer: Trainer) -> dict:
    """The geometry numbers of the trainer's last evaluation, at the end of its schedule
    (empty without a ground truth)."""
    last = final_evaluation(trainer)
    if last is None or "volumetric_iou" not in last:
        return {}
    return {k: last[k] for k in ("volumetric_iou", "chamfer", "fscore")}


def unedited_evaluation(trainer: Trainer, record: dict) -> dict | None:
    """The trainer's last evaluation where the edits of :func:`prune` (``record``) changed
    nothing, so it still describes the grid; else None (the edited grid is evaluated anew:
    removing no part but a layer, or filling a piece, changes it too)."""
    return None if record.get("changed") else final_evaluation(trainer)


def final_evaluation(trainer: Trainer) -> dict | None:
    """The numbers the trainer's last (full) evaluation gave its final grid, if it made one."""
    last = trainer.history.evals[-1] if trainer.history.evals else None
    if last is None or last["stage"] != len(trainer.cfg.stages) - 1 or \
            last["step"] != trainer.cfg.stages[-1].iterations or "mask_iou" not in last:
        return None
    return {k: v for k, v in last.items() if k not in ("stage", "step", "time")}


def evaluate(state: FitState) -> RunMetrics:
    """The numbers of a fit: the result's and the carving baseline's held-out mask and
    geometry metrics, what was pruned and how much the masks left open (``metrics.json``)."""
    ev, cfg = state.evaluator, state.cfg
    out = RunMetrics(dataset=str(Path(state.dataset.root).resolve()), method=state.method,
                     bounds=state.bounds.to_json(), bounds_from=state.bounds_from,
                     image_width=state.frames.intrinsics.w, smooth_pairs=cfg.mesh.smooth_pairs,
                     carve=ev.numbers(state.carve_grid, state.carve_mesh, fitted=False),
                     density_level=0.5)
    if state.depth is not None:
        return evaluate_depth_map(state, out)
    if state.trainer is None:
        return out
    reuse = unedited_evaluation(state.trainer, state.prune)
    out.fit = Metrics.from_json(reuse) if reuse is not None else \
        ev.numbers(state.grid, state.mesh)
    out.density_level = ev.level(state.grid)
    out.surface_optical_depth = cfg.mesh.surface_optical_depth
    out.prune = state.prune or None
    out.hull = state.hull_check
    _view_and_choice(state, out)
    out.undetermined = undetermined(state.open_space,
                                    ev.view(state.grid).sigma_numpy() >= out.density_level)
    return out


def evaluate_depth_map(state: FitState, out: RunMetrics) -> RunMetrics:
    """:func:`evaluate` for a depth-map fit: held-out masks of its own shadows and of its
    mesh's, the view errors of its depth map itself, and the solid's undetermined share."""
    ev = state.evaluator
    out.image_width = state.depth.frames.intrinsics.w
    out.depth_map = {"node_px": [s.node_px for s in state.depth.stages]}
    out.fit = ev.numbers(state.grid, state.mesh, fitted=False)
    out.fit.mask_iou = state.depth.heldout.get("mask_iou")
    out.fit.pixel_error = state.depth.heldout.get("pixel_error")
    out.hull = state.hull_check
    _view_and_choice(state, out)
    out.undetermined = undetermined(nearest_resampled(state.open_space, state.grid.res),
                                    state.grid.sigma_numpy() > 0)
    return out


def _view_and_choice(state: FitState, out: RunMetrics) -> None:
    """The view metrics (when the dataset has a view truth) and ``auto``'s choice."""
    out.method_choice = state.choice
    if has_view_truth(state.dataset, state.gt, len(state.frames.cameras)):
        out.view = view_metrics(state.dataset, view_sources(state), gt_mesh=state.gt)


def run_fit(source, out, cfg: FitConfig, resume: bool = False, data_root=Path("data"),
            on_stage=None, on_step=None, renders: bool = True) -> dict:
    """Fit ``source`` (a scene or a dataset folder) into the run folder ``out`` and return
    its metrics (also written to ``out/metrics.json``)."""
    from .outputs import write_run

    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        check_resume(out, cfg)
    else:
        save_toml(cfg, out / "config.toml")
    root = resolve_dataset(Path(source), Path(data_root))
    state = fit(load_dataset(root), cfg, out, resume, on_stage, on_step)
    metrics = evaluate(state)
    metrics.input = str(source)
    metrics.time = {"total_s": time.perf_counter() - start, **state.times}
    metrics.peak_memory_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    write_run(state, metrics, out, renders=renders)
    return metrics.to_json()
