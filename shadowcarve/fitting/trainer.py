"""The coarse-to-fine optimisation of the density grid.

Each stage fits the grid at one resolution to the target masks smoothed with
that stage's sigma, then the grid (and Adam's moments) are upsampled for the next.
The schedule ties sigma to the resolution, falling as the grid refines, and the
density is carried over, not relearned, so lowering sigma refines the shape instead
of unlearning it (the failure of the seed's Fig. A.5, where sigma fell from 50 to 20
pixels at one resolution).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import drjit as dr
import numpy as np
from scipy import ndimage

from ..elements import Bounds, Light, Receiver
from ..files import atomically
from ..model.grid import DensityGrid
from ..model.jit import (
    bool_array,
    float_array,
    point_array,
    release_cached_memory,
    uint_array,
    vector_array,
)
from ..model.occupancy import Occupancy
from ..model.shadow import ShadowModel
from . import regularizers
from .config import FitConfig, Stage, marched_factor, shadow_config
from .fit_occupancy import (
    EMPTY_RAW,
    OCCUPANCY_EVERY,
    negligible_raw,
    resample_mask,
    sparse_occupancy,
)
from .frames import FrameSet, pixel_length
from .optim import Adam
from .tiles import TileSampler

TILE = 8
#: With few cameras the fit starts from the hull only when carving proved at least this
#: much of the box empty (a hull that is most of the box bounds nothing).
MAX_HULL_SHARE = 0.75
#: With an orbit of cameras a hull in a tight box can be most of it (one light's shadow
#: volume), but one of nearly all of it means carving found no lit floor beside the box to
#: start from (a box over all the floor the cameras see) and bounded nothing.
MAX_ORBIT_HULL_SHARE = 0.9
#: ``optim.mask_loss = "cross_entropy"`` squeezes the predicted shadow into [eps, 1 - eps].
CROSS_ENTROPY_EPS = 1e-3


def carving_bounded(hull: np.ndarray | None, frames: FrameSet) -> bool:
    """Whether a carved hull (bool [z, y, x]) bounds the object well enough to start the
    fit opaque in it: at most ``MAX_HULL_SHARE`` of the box with fewer than
    ``carve.MIN_CAMERAS_FOR_SHADOW_VOLUME`` training cameras in ``frames``, at most
    ``MAX_ORBIT_HULL_SHARE`` with more."""
    from .carve import MIN_CAMERAS_FOR_SHADOW_VOLUME

    if hull is None:
        return False
    cameras = len(np.unique(frames.frame_camera[frames.train]))
    limit = MAX_ORBIT_HULL_SHARE if cameras >= MIN_CAMERAS_FOR_SHADOW_VOLUME else MAX_HULL_SHARE
    return float(hull.mean()) <= limit


def mask_error(shadow, target, kind: str):
    """Per-ray mask error of predicted shadows ``shadow`` against ``target`` (both
    mi.Float, one per ray): ``optim.mask_loss``."""
    if kind == "squared":
        return dr.square(shadow - target)
    if kind == "absolute":
        return dr.abs(shadow - target)
    if kind != "cross_entropy":
        raise ValueError(f"unknown mask error {kind!r}")
    # Squeezed, not clipped: a clip would cut the gradient where the error is largest.
    s = dr.fma(shadow, 1.0 - 2.0 * CROSS_ENTROPY_EPS, CROSS_ENTROPY_EPS)
    return -(target * dr.log(s) + (1.0 - target) * dr.log(1.0 - s))


@dataclass
class History:
    """What happened, for metrics.jsonl and the plots."""

    steps: list = field(default_factory=list)
    """Dicts: stage, step, loss, mask_loss, time (training seconds since start)."""
    evals: list = field(default_factory=list)
    """Dicts: stage, step, time and evaluation numbers (held-out IoU, ...)."""
    eval_s: float = 0.0
    """Seconds spent evaluating, which ``time`` leaves out."""
    stage_times: list = field(default_factory=list)
    """Wall time of each finished stage, seconds."""


class Trainer:
    """Fits a :class:`DensityGrid` to a :class:`FrameSet`.

    Parameters
    ----------
    frames, lights, receivers, bounds
        The data and the reconstruction box.
    cfg
        The fit configuration.
    hull : numpy.ndarray, optional
        Carved hull (bool [z, y, x]) over ``bounds``: the start density and, with
        ``cfg.reg.hull``, the region the fit may fill.
    evaluate : callable, optional
        ``evaluate(grid, full) -> dict`` called at the end of every stage and every
        ``cfg.eval_every`` steps; ``full`` asks for the (slower) ground-truth geometry
        too: always at the end of the fit, everywhere when ``eval_every`` is set.
    """

    def __init__(self, frames: FrameSet, lights: list[Light], receivers: list[Receiver],
                 bounds: Bounds, cfg: FitConfig, hull: np.ndarray | None = None,
                 evaluate=None):
        self.frames, self.lights, self.receivers, self.bounds = frames, lights, receivers, bounds
        self.pixel = pixel_length(frames, bounds.lo, bounds.hi)
        self.cfg, self.hull, self.evaluate = cfg, hull, evaluate
        origins, directions = frames.rays()
        self.origins, self.directions = point_array(origins), vector_array(directions)
        self.train_lights = [int(i) for i in np.unique(frames.frame_light[frames.train])]
        self.objects = None
        if cfg.reg.silhouette > 0 and hull is not None:
            from .silhouette import object_pixels

            self.objects = bool_array(object_pixels(frames, lights, receivers, bounds, hull))
        self.history = History()
        self._tv_floor = None  # tv_floor()
        self._tiles: TileSampler | None = None  # batch()
        self.hull_trusted = True
        """False when the carved hull missed observed shadows (``optim.start = "auto"``
        then starts from empty space)."""
        self.grid: DensityGrid | None = None
        self.factor = marched_factor(cfg, cfg.stages[0] if cfg.stages else None)
        """How much finer than the grid the current stage marches it."""
        self.occupied_share = 1.0
        """Share of the marched cells that can hold density, at the last rebuild of the
        occupancy (1.0 where none was built)."""
        self.adam: Adam | None = None
        self.stages_done = 0
        # Smoothed target masks by sigma_px, made for all stages at once (targets_for).
        self._targets: dict = {}
        self._start = time.perf_counter()

    # -- set-up -----------------------------------------------------------------------

    def allowed(self, res: int) -> np.ndarray | None:
        """The hull (dilated by one voxel) resampled to ``res``, bool [z, y, x], or None."""
        if self.hull is None or not self.cfg.reg.hull:
            return None
        dilated = ndimage.binary_dilation(self.hull, iterations=1)
        return resample_mask(dilated, res) > 0.01

    def occupancy(self, allowed: np.ndarray | None) -> Occupancy | None:
        """The cells of the marched grid that can hold density (:func:`marched_nonempty`),
        or None where the step marches them all (``model.sparse``,
        :func:`.fit_occupancy.sparse_pays`)."""
        if self.grid is None:
            self.occupied_share = 1.0
            return None
        occupancy, self.occupied_share = sparse_occupancy(
            self.grid, self.cfg.model.sparse, self.factor, allowed)
        return occupancy

    def starts_from_hull(self) -> bool:
        """Whether the fit starts opaque inside the hull (``optim.start``)."""
        start = self.cfg.optim.start
        if start == "auto":
            start = "hull" if carving_bounded(self.hull, self.frames) and self.hull_trusted \
                else "empty"
        return start == "hull"

    def initial_grid(self, stage: Stage) -> DensityGrid:
        grid = DensityGrid(self.bounds, stage.resolution)
        opacity = self.cfg.optim.init_opacity if self.starts_from_hull() else 0.0
        if self.hull is not None and opacity > 0:
            inside = self.allowed(stage.resolution) if self.cfg.reg.hull else \
                (resample_mask(self.hull, stage.resolution) > 0.5)
            sigma = -np.log1p(-opacity) / grid.voxel_size
            raw = np.where(inside, grid.activation.raw_for(np.array(sigma)), EMPTY_RAW)
            grid = DensityGrid(self.bounds, stage.resolution, raw.astype(np.float32),
                               grid.activation)
        return grid

    # -- one step -------------------------------------------------------------------

    def batch(self, rng: np.random.Generator, light: int, n_rays: int):
        """Ray and target indices of ``n_rays`` rays in 8 x 8 tiles of training frames lit
        by ``light``, and each ray's loss weight (None: all 1; see ``optim.shadow_tiles``)."""
        fr = self.frames
        w, h = fr.intrinsics.w, fr.intrinsics.h
        tw, th = min(TILE, w), min(TILE, h)
        choices = np.flatnonzero(fr.train & (fr.frame_light == light))
        n_tiles = max(1, n_rays // (tw * th))
        frame = rng.choice(choices, n_tiles)
        if self._tiles is None:
            self._tiles = TileSampler(fr.masks, (tw, th), self.cfg.optim.shadow_tiles)
        x0, y0, weight = self._tiles.draw(rng, frame)
        weight = np.repeat(weight, tw * th) if self._tiles.share > 0 else None
        dy, dx = np.meshgrid(np.arange(th), np.arange(tw), indexing="ij")
        pixel = ((y0[:, None] + dy.ravel()) * w + x0[:, None] + dx.ravel()).ravel()
        frame = np.repeat(frame, tw * th)
        return fr.frame_camera[frame] * fr.n_pixels + pixel, frame * fr.n_pixels + pixel, weight

    def tv_floor(self, grid: DensityGrid):
        """The raw value of negligible density (``NEGLIGIBLE_DEPTH``), made once per fit:
        the activation, hence the floor, is the same at every stage."""
        import mitsuba as mi

        if self._tv_floor is None:
            self._tv_floor = dr.opaque(mi.Float, negligible_raw(grid.activation))
        return self._tv_floor

    def step(self, model: ShadowModel, targets, allowed, rng, light: int, lr: float,
             occupancy: Occupancy | None = None) -> dict:
        import mitsuba as mi

        ray_idx, tgt_idx, weight = self.batch(rng, light, self.cfg.optim.rays_per_batch)
        ray_idx, tgt_idx = uint_array(ray_idx), uint_array(tgt_idx)
        origin = dr.gather(mi.Point3f, self.origins, ray_idx)
        direction = dr.gather(mi.Vector3f, self.directions, ray_idx)
        target = dr.gather(mi.Float, targets, tgt_idx)
        jitter = float_array(rng.random(dr.width(ray_idx)))
        grid = self.grid
        dr.enable_grad(grid.raw)
        view = grid.marched(self.factor)
        pred = model.predict(view, view.sigma(), light, origin, direction, jitter, occupancy)
        # Each ray's weight keeps every per-ray term's expectation the uniform one.
        weight = None if weight is None else float_array(weight)

        def ray_mean(x):
            return dr.mean(x if weight is None else weight * x)

        mask_loss = ray_mean(mask_error(pred.shadow, target, self.cfg.optim.mask_loss))
        # Not `loss += ...`: that would change mask_loss too (the same Dr.Jit array).
        loss = mask_loss
        reg = self.cfg.reg
        if reg.tv > 0:
            loss = loss + reg.tv * regularizers.total_variation(
                grid.raw, grid.res, self.tv_floor(grid), regularizers.face_weights(grid.extent))
        if self.objects is not None:
            seen = dr.gather(mi.Bool, self.objects, tgt_idx)
            loss = loss + reg.silhouette * ray_mean(
                dr.select(seen, dr.square(1.0 - pred.opacity), 0.0))
        dr.backward(loss)
        grad = dr.grad(grid.raw)
        if allowed is not None:
            grad = dr.select(allowed, grad, 0.0)
        new_raw = self.adam.step(grid.raw, grad, lr)
        if reg.area_step > 0:  # outside Adam on purpose: see regularizers.surface_area_step
            new_raw = new_raw - regularizers.surface_area_step(
                grid.raw, grid.activation, grid.res, grid.voxel_size, allowed,
                lr * reg.area_step, regularizers.face_weights(grid.extent))
        # Evaluated here: left lazy, each step's raw values would be an expression of the
        # last step's, and the chain would grow (and be traced again) step after step.
        dr.eval(new_raw)
        grid.raw = new_raw
        return {"loss": float(loss[0]), "mask_loss": float(mask_loss[0])}

    # -- stages -----------------------------------------------------------------------

    def start_stage(self, k: int) -> None:
        stage = self.cfg.stages[k]
        if self.grid is None:
            self.grid = self.initial_grid(stage)
            self.adam = Adam(stage.resolution**3, self.cfg.optim.beta1, self.cfg.optim.beta2)
        elif self.grid.res != stage.resolution:
            self.adam = self.adam.resampled(self.grid.res, stage.resolution)
            self.grid = self.grid.upsampled(stage.resolution)
            release_cached_memory()

    def refine(self, iterations: int, on_step=None) -> None:
        """``iterations`` more steps of the last stage at its final learning rate, from the
        grid as it is (after edits to it); not a stage of the schedule."""
        last = self.cfg.stages[-1]
        lr = last.lr * self.cfg.optim.lr_decay
        stage = replace(last, iterations=iterations, lr=lr)
        self.run_stage(len(self.cfg.stages), on_step, stage)

    def run_stage(self, k: int, on_step=None, stage: Stage | None = None) -> None:
        """Stage ``k`` of the schedule (or ``stage``, run after the schedule as ``k``)."""
        scheduled = stage is None
        stage = self.cfg.stages[k] if scheduled else stage
        if scheduled:
            self.start_stage(k)
        stage_start = time.perf_counter()
        eval_at_start = self.history.eval_s
        # The steps' model, targets, allowed region and occupancy are _steps' own, so none
        # of them stands beside the evaluation below.
        self._steps(k, stage, on_step)
        evaluating = self.history.eval_s - eval_at_start
        self.history.stage_times.append(time.perf_counter() - stage_start - evaluating)
        if scheduled:
            self.stages_done = k + 1
            # The steps' cached blocks fit neither the evaluation's sizes nor a finer
            # stage's: given back, they do not stand beside the evaluation's own.
            release_cached_memory()
            self.evaluate_now(k, stage.iterations)

    def stage_targets(self, k: int, stage: Stage):
        """The smoothed target masks of ``stage`` (mi.Float, frames x pixels), made with
        those of all later stages at once; a finished stage's are dropped (a frame set's
        worth each), and each is kept once, as the Dr.Jit array the steps read."""
        needed = {s.sigma_px for s in self.cfg.stages[k:]} | {stage.sigma_px}
        if stage.sigma_px not in self._targets:
            made = self.frames.targets_for(sorted(needed))
            self._targets = {}
            for sigma in sorted(made):
                self._targets[sigma] = float_array(made.pop(sigma))
        self._targets = {s: t for s, t in self._targets.items() if s in needed}
        return self._targets[stage.sigma_px]

    def _steps(self, k: int, stage: Stage, on_step=None) -> None:
        """The steps of stage ``k`` (``stage``) on the current grid."""
        rng = np.random.default_rng([self.cfg.seed, k])
        self.factor = marched_factor(self.cfg, stage)
        model = ShadowModel(self.lights, self.receivers, self.bounds,
                            shadow_config(self.cfg, stage, self.pixel))
        targets = self.stage_targets(k, stage)
        allowed_nodes = self.allowed(stage.resolution)
        occupancy = self.occupancy(allowed_nodes)
        allowed = None if allowed_nodes is None else bool_array(allowed_nodes)
        if allowed is not None:  # space proved empty stays empty
            self.grid.raw = dr.select(allowed, self.grid.raw, EMPTY_RAW)
        for i in range(stage.iterations):
            if i % OCCUPANCY_EVERY == 0 and i > 0:
                if occupancy is not None:
                    # The rebuild's NumPy work on the whole grid would stand beside the
                    # steps' cached blocks and the old occupancy; the next step allocates
                    # its own again.
                    occupancy = None
                    model.drop_layouts()
                    release_cached_memory()
                occupancy = self.occupancy(allowed_nodes)
            lr = stage.lr * self.cfg.optim.lr_decay ** (i / max(stage.iterations, 1))
            light = self.train_lights[i % len(self.train_lights)]
            record = self.step(model, targets, allowed, rng, light, lr, occupancy)
            record["occupied"] = self.occupied_share
            record.update(stage=k, step=i, time=self.elapsed())
            self.history.steps.append(record)
            if on_step is not None:
                on_step(k, i, record)
            every = self.cfg.eval_every
            if every > 0 and (i + 1) % every == 0 and i + 1 < stage.iterations:
                self.evaluate_now(k, i + 1)

    def elapsed(self) -> float:
        """Training seconds since the start, evaluation left out."""
        return time.perf_counter() - self._start - self.history.eval_s

    def evaluate_now(self, k: int, step: int) -> None:
        """Record the evaluation numbers of the current grid (if there is an evaluator)."""
        if self.evaluate is None:
            return
        t0, now = time.perf_counter(), self.elapsed()
        full = self.cfg.eval_every > 0 or (k == len(self.cfg.stages) - 1
                                           and step == self.cfg.stages[k].iterations)
        numbers = self.evaluate(self.grid, full)
        self.history.evals.append({"stage": k, "step": step, "time": now, **numbers})
        self.history.eval_s += time.perf_counter() - t0

    # -- checkpoints ------------------------------------------------------------------

    def save(self, path: Path, stamp: str = "") -> None:
        """Write a checkpoint atomically (a reader never sees half of one). ``stamp``
        identifies the configuration and data it belongs to (see :meth:`load`)."""
        adam = self.adam.state()
        atomically(path, lambda tmp: np.savez(
            tmp, raw=np.asarray(self.grid.raw), res=self.grid.res, m=adam["m"], v=adam["v"],
            t=adam["t"], stages_done=self.stages_done,
            history=json.dumps(self.history.__dict__), stamp=stamp))

    def load(self, path: Path, stamp: str = "") -> None:
        """Continue from a checkpoint; refused when it was made under another ``stamp``."""
        from ..errors import ShadowcarveError

        data = np.load(path)
        saved = str(data["stamp"]) if "stamp" in data.files else ""
        if saved != stamp:
            raise ShadowcarveError(f"{path} was written for another configuration or dataset "
                                   "than this run's; start a new run instead of --resume")
        res = int(data["res"])
        self.grid = DensityGrid(self.bounds, res, np.asarray(data["raw"]).reshape((res,) * 3))
        self.adam = Adam.from_state({"m": data["m"], "v": data["v"], "t": data["t"]},
                                    self.cfg.optim.beta1, self.cfg.optim.beta2)
        self.stages_done = int(data["stages_done"])
        self.history = History(**json.loads(str(data["history"])))
        self._start = time.perf_counter() - self.history.eval_s - (
            self.history.steps[-1]["time"] if self.history.steps else 0.0)
