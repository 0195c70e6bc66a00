"""Configuration of a fit: one small dataclass per stage of the pipeline, and presets.

Precedence: command-line flags override a ``--config`` TOML file, which overrides
the preset. The exact configuration used is written to ``RUN/config.toml``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import tomli_w

from ..errors import ShadowcarveError
from ..tomlfile import read_toml
from .mesh import SURFACE_OPTICAL_DEPTH


@dataclass(frozen=True)
class DataConfig:
    """Which pixels the fit sees."""

    image_size: int = 0
    """Working image width in pixels (masks are box-filtered down to it; height keeps the
    aspect); 0 chooses it from the masks: the smallest width, from ``min_image_size`` up,
    at which at most ``max_thin_fraction`` of the shadow pixels lie in parts narrower
    than two working pixels (``frames.working_width``), so thin legs and rods are not
    erased while compact objects are fitted at a small, fast size."""
    min_image_size: int = 64
    """Smallest width the automatic choice takes."""
    max_thin_fraction: float = 0.25
    """Largest share of shadow pixels the automatic choice lets lie in sub-two-pixel
    parts."""
    holdout_every: int = 10
    """Every n-th camera (all its frames) is held out for evaluation; 0 holds out none."""
    views: int = 0
    """Train on this many of the training cameras, evenly spread (0: all of them)."""


@dataclass(frozen=True)
class CarveConfig:
    """Conservative shadow carving (baseline, bounds and the fit's allowed region)."""

    resolution: int = 64
    """Voxels per axis of the carving grid."""
    iterations: int = 20
    """Most rounds of carving (each can expose more lit floor to the next); stops when
    a round carves nothing."""
    start_margin: float = 0.05
    """Margin of the derived bounds around the carved hull, as a fraction of its extent."""


@dataclass(frozen=True)
class Stage:
    """One stage of the coarse-to-fine schedule."""

    resolution: int
    """Grid nodes per axis."""
    sigma_px: float
    """Width of the signed-distance smoothing of the target masks, in working-image pixels."""
    iterations: int
    """Optimiser steps."""
    lr: float
    """Adam learning rate (raw units), decayed by ``lr_decay`` over the stage."""
    samples_per_voxel: float = 2.0
    """Camera and light samples per voxel length along a ray."""


@dataclass(frozen=True)
class OptimConfig:
    """Optimiser and batches."""

    rays_per_batch: int = 8192
    """Camera rays per step (in 8 x 8 pixel tiles from random training frames)."""
    lr_decay: float = 0.5
    """Learning-rate factor reached at the end of each stage (exponential decay)."""
    beta1: float = 0.9
    beta2: float = 0.99
    init_opacity: float = 0.9
    """Opacity per voxel of the initial density inside the carved hull (0 starts empty)."""


@dataclass(frozen=True)
class RegConfig:
    """Regularisers, each weighted against the mean squared mask error."""

    tv: float = 1e-3
    """Total variation of the raw grid (smoothness)."""
    binary: float = 0.0
    """Pushes every voxel's opacity toward 0 or 1: ``mean(alpha (1 - alpha))``. Off by
    default: with the shadow bias at 4 voxels it cost IoU on the bundled scenes (at
    0.05, bunny_lights8 fell from 0.86 to 0.66; docs/fit.md, regularisers)."""
    sparsity: float = 0.0
    """Prefers empty space: ``mean(alpha)`` (cavities are filled at mesh extraction)."""
    area: float = 0.0
    """Prefers less surface: the opacity field's total variation, in box faces
    (``regularizers.surface_area``). At 1e-3: volumetric IoU up on 8 of the 10 bundled
    scenes (bunny 0.707 -> 0.742), down on the torus (0.697 -> 0.640, its tube thins)
    and the sun bunny; Chamfer worse on 5 (measured with ``area_step = 0``). Off: it also
    makes runs with the same seed differ, and ``area_step`` (the same area, outside Adam)
    replaced it (docs/results.md, the surface-area prior and step)."""
    area_step: float = 0.1
    """Size of a plain-gradient step down the opacity field's surface area after each
    Adam step, as a fraction of the learning rate where the area's gradient is at its
    RMS (``regularizers.surface_area_step``): the surface moves, space where the area
    does not change barely does. Against 0: volumetric IoU up on the bunny (0.707 ->
    0.722), the 8-light bunny and the torus (0.697 -> 0.755), at some cost in held-out mask
    IoU (docs/fit.md, regularisers). Off in every preset with several lights
    (``SEVERAL_LIGHTS``)."""
    hull: bool = True
    """Keep space that carving proved empty empty (the fit only acts inside the hull)."""
    silhouette: float = 3.0
    """Weight of the outline term: rays of pixels that certainly see the object (their
    mask disagrees with the floor point behind them, see ``fitting/silhouette.py``) should
    be blocked before the floor: ``mean(object * T^2)``."""


@dataclass(frozen=True)
class ModelConfig:
    """How the forward model sees the grid (``model/shadow.py``, ``DensityGrid.marched``)."""

    supersample: int = 2
    """Rays march a grid this many times finer per axis whose nodes are the activation
    of the linearly upsampled raw values (post-activation): sharper surfaces for the
    same parameters. Samples per coarse voxel, the shadow bias and the light map's
    resolution stay as they are at 1."""
    shadow_bias_voxels: float = 4.0
    """Transmittance test: light path skipped next to a camera sample, in voxels of the
    fit's grid (``ShadowConfig.shadow_bias_voxels``). A short bias lets a lit face
    shadow itself through its own density ramp, which erodes lit faces as the fit goes
    on; 4 was best of 2, 3, 4 and 6 on the bundled scenes (docs/fit.md)."""


@dataclass(frozen=True)
class MeshConfig:
    """Where the mesh is cut from the fitted density."""

    source: str = "marched"
    """Which field is cut: ``marched``, the field the forward model marches
    (``model.supersample`` times finer, post-activation; what ``density.vol`` holds), or
    ``nodes``, the fit's own grid (until the tenth session). The level is the same
    extinction either way (``sigma * h`` with ``h`` the fit's voxel size). Over nine
    bundled scenes and the test sphere, the best mean volumetric IoU of the marched cuts
    (0.728, at 0.07) beat the nodes' best (0.722, also at 0.07; docs/fit.md, step 5)."""
    rule: str = "fixed"
    """``fixed``: the level set ``sigma * h = surface_optical_depth``. ``silhouette``:
    of the levels ``ln 2 * f`` for ``f`` in ``fractions``, the one whose mesh
    silhouettes agree best with the fitted density's own opacity silhouettes from 12
    training cameras (``fitting/level.py``). Neither looks at a ground truth."""
    surface_optical_depth: float = SURFACE_OPTICAL_DEPTH
    """The ``fixed`` rule's optical depth of one voxel length at the surface (default
    0.1: one voxel absorbs 10 % of the light)."""
    fractions: tuple = (1.0, 0.5, 0.25, 0.1)
    """The ``silhouette`` rule's candidates, as fractions of ln 2 (one voxel absorbs
    half the light)."""
    smooth_pairs: int = 10
    """Taubin smoothing of the cut mesh, in shrink-and-inflate pairs (``fit.mesh.
    taubin_smooth``), for the fit's mesh and the carving baseline's alike; 0: none. It
    takes out the terracing of a cut through voxels (a voxelised sphere's area +7.9 %
    -> +1.0 % at 32³, volume within 0.2 %). On the ten bundled scenes' fits (twelfth
    session, docs/results.md) it moves the one-light scenes by under 0.001 IoU and
    the several-light ones by +0.003-0.004 (docs/fit.md, step 5, has the sweep)."""


@dataclass(frozen=True)
class EvidenceConfig:
    """What to do with material that no observation needs (``fitting/evidence.py``)."""

    prune: bool = True
    """Remove the parts of the fitted solid whose removal leaves the training masks'
    error unchanged (floaters, pieces hidden in the object's own shadow)."""
    min_pixels_per_frame: float = 0.25
    """A part stays when taking it out raises the squared training-mask error by at
    least this many pixels per training frame (a quarter of a pixel in every frame: far
    below what a real part's shadow and outline change, far above the soft remainder
    of a floater)."""


@dataclass(frozen=True)
class FitConfig:
    """Everything a fit needs."""

    method: str = "fit"
    """``fit`` (optimise) or ``carve`` (conservative carving only)."""
    shadow_test: str = "transmittance"
    """``transmittance`` or ``depth`` (the seed's test)."""
    seed: int = 0
    """Random seed of the batches and jitter."""
    bounds: list | None = None
    """Explicit bounds ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` (overrides ``bounds_from``)."""
    bounds_from: str = "auto"
    """``carve``: the box of a carved hull grown from the region the cameras see;
    ``dataset``: the dataset's ``bounds``; ``auto``: the dataset's if it has them, else carve."""
    data: DataConfig = field(default_factory=DataConfig)
    carve: CarveConfig = field(default_factory=CarveConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    reg: RegConfig = field(default_factory=RegConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    mesh: MeshConfig = field(default_factory=MeshConfig)
    evidence: EvidenceConfig = field(default_factory=EvidenceConfig)
    stages: tuple[Stage, ...] = ()
    """The coarse-to-fine schedule."""
    eval_every: int = 0
    """Also evaluate every n steps within a stage (anytime curves); 0: only at the end of
    each stage. Evaluation time is not counted in the recorded training time."""


# Set from the measurements in docs/accuracy_vs_time.md and docs/fit.md (presets):
# quick is 16^3 then 60 steps at 32^3 (48 px images, 32^3 carving).
# default ends with a long 48^3 stage: upsampling a converged 32^3 fit first costs
# mask agreement (bunny_lights8: held-out mask IoU 0.798 -> 0.766 before any step), so
# a short finer stage (150 steps) ended below the 32^3 fit, and only ~300+ steps at
# 48^3 win it back and go past it. Since the twelfth session it goes from 16^3 straight
# to 48^3 (600 steps there instead of 200 at 32^3 and 400 at 48^3): Chamfer distance the
# same or lower on 9 of the 10 bundled scenes, the bunny 0.767 / 0.0153 / 0.501 ->
# 0.771 / 0.0145 / 0.509 (better on each of three seeds), ten-scene IoU 0.7134 ->
# 0.7138, for about 25 % more time (docs/results.md). best is default with twice the
# rays per step. Both carve at 32^3 (48^3 until the ninth session): the looser hull the
# fit starts from and stays in let the one-light bunny stay solid (docs/results.md).
_DEFAULT_STAGES = (Stage(16, 3.0, 150, 0.3), Stage(48, 1.0, 600, 0.2))
PRESETS: dict[str, FitConfig] = {
    "quick": FitConfig(data=DataConfig(min_image_size=48), carve=CarveConfig(resolution=32),
                       stages=(Stage(16, 3.0, 150, 0.3), Stage(32, 1.5, 60, 0.2))),
    "default": FitConfig(carve=CarveConfig(resolution=32), stages=_DEFAULT_STAGES),
    "best": FitConfig(carve=CarveConfig(resolution=32), optim=OptimConfig(rays_per_batch=16384),
                      stages=_DEFAULT_STAGES),
}

#: What every preset changes when the dataset has several lights (applied before
#: the ``--config`` file and the flags, so both still override it). With several lights
#: the shadows pin the shape down, so finer targets give a finer shape and the surface-area
#: step only biases it; with one light finer targets push the fit further along the
#: one-light ambiguity (volumetric IoU fell on 5 of 8 one-light scenes at 96 px) and the
#: step is what keeps it solid (docs/accuracy_vs_time.md, section 7). With the mesh cut
#: as today (docs/results.md): bunny_lights8 0.869 / 0.0079 / 0.730 -> 0.892 / 0.0066 /
#: 0.815, bunny_onecam 0.820 / 0.0107 / 0.607 -> 0.836 / 0.0117 / 0.689. Since the
#: eleventh session such fits also march the grid as it is (``supersample = 1``): the
#: same or better shapes in about 60 % of the time (bunny_lights8 0.899 / 0.0062 / 0.838,
#: bunny_onecam 0.838 / 0.0110 / 0.676, the test's 8-light sphere 0.943 against 0.944),
#: where the one-light bunny loses with it (0.767 -> 0.743; accuracy_vs_time.md, section 1).
#: ``quick`` joined in the twelfth session: its 48 px images become 96 px, and it is better
#: on all three numbers and no slower (bunny_lights8 0.789 / 0.0137 / 0.479 in 20 s ->
#: 0.851 / 0.0092 / 0.670 in 18 s, bunny_onecam 0.651 / 0.0324 / 0.355 -> 0.769 / 0.0170 /
#: 0.494; docs/fit.md, presets).
SEVERAL_LIGHTS = {"data": {"min_image_size": 96}, "reg": {"area_step": 0.0},
                  "model": {"supersample": 1}}


def shadow_config(cfg: FitConfig, samples_per_voxel: float = 2.0):
    """The forward model's settings for the marched grid of a fit.

    ``samples_per_voxel`` is per voxel of the fit's grid; the marched grid is
    ``cfg.model.supersample`` times finer, so its per-voxel settings are scaled to keep
    the samples per world length, the shadow bias's world length and the light map's
    rays the same.
    """
    from ..model.shadow import ShadowConfig

    f = cfg.model.supersample
    base = ShadowConfig()
    return ShadowConfig(test=cfg.shadow_test, samples_per_voxel=samples_per_voxel / f,
                        shadow_bias_voxels=cfg.model.shadow_bias_voxels * f,
                        light_res_factor=base.light_res_factor / f)


def difference(cfg: FitConfig, base: FitConfig) -> dict:
    """The settings where ``cfg`` differs from ``base``, as ``{"table.key": value}``."""
    def flat(d, prefix=""):
        out = {}
        for key, value in d.items():
            if isinstance(value, dict):
                out.update(flat(value, f"{prefix}{key}."))
            else:
                out[f"{prefix}{key}"] = value
        return out

    a, b = flat(to_dict(cfg)), flat(to_dict(base))
    return {k: v for k, v in a.items() if b.get(k) != v}


def _from_dict(cls, data: dict, where: str):
    """Build a dataclass from a dict, rejecting unknown keys with a one-line error."""
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(names)
    if unknown:
        raise ShadowcarveError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(names)}")
    values = {}
    for key, value in data.items():
        sub = {"data": DataConfig, "carve": CarveConfig, "optim": OptimConfig,
               "reg": RegConfig, "model": ModelConfig, "mesh": MeshConfig,
               "evidence": EvidenceConfig}.get(key) if cls is FitConfig else None
        if sub is not None:
            values[key] = _from_dict(sub, value, f"{where} [{key}]")
        elif cls is FitConfig and key == "stages":
            values[key] = tuple(_from_dict(Stage, s, f"{where} [[stages]]") for s in value)
        else:
            values[key] = value
    return cls(**values)


def merge(base: FitConfig, overrides: dict, where: str) -> FitConfig:
    """``base`` with the (nested) keys of ``overrides`` replaced."""
    merged = to_dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    try:
        return validate(_from_dict(FitConfig, merged, where))
    except (TypeError, ValueError) as exc:
        raise ShadowcarveError(f"{where}: {exc}") from None


def validate(cfg: FitConfig) -> FitConfig:
    if cfg.method not in ("fit", "carve"):
        raise ValueError(f"method must be 'fit' or 'carve', not {cfg.method!r}")
    if cfg.shadow_test not in ("transmittance", "depth"):
        raise ValueError(f"shadow_test must be 'transmittance' or 'depth', not {cfg.shadow_test!r}")
    if cfg.bounds_from not in ("auto", "dataset", "carve"):
        raise ValueError(f"bounds_from must be auto, dataset or carve, not {cfg.bounds_from!r}")
    if cfg.method == "fit" and not cfg.stages:
        raise ValueError("a fit needs at least one stage")
    if cfg.mesh.surface_optical_depth <= 0:
        raise ValueError("mesh.surface_optical_depth must be > 0")
    if not isinstance(cfg.model.supersample, int) or cfg.model.supersample < 1:
        raise ValueError("model.supersample must be an integer >= 1")
    if cfg.mesh.source not in ("marched", "nodes"):
        raise ValueError(f"mesh.source must be 'marched' or 'nodes', not {cfg.mesh.source!r}")
    if cfg.mesh.rule not in ("fixed", "silhouette"):
        raise ValueError(f"mesh.rule must be 'fixed' or 'silhouette', not {cfg.mesh.rule!r}")
    if not cfg.mesh.fractions or min(cfg.mesh.fractions) <= 0:
        raise ValueError("mesh.fractions must be positive numbers")
    for s in cfg.stages:
        if s.resolution < 1 or s.iterations < 0 or s.sigma_px < 0 or s.lr <= 0:
            raise ValueError(f"invalid stage {s}")
    return cfg


def to_dict(cfg) -> dict:
    """Plain dict of a config (TOML-ready: no None values)."""
    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items() if v is not None}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return clean(dataclasses.asdict(cfg))


def load_toml(path) -> dict:
    if not Path(path).is_file():
        raise ShadowcarveError(f"config file {path} does not exist")
    return read_toml(path, ShadowcarveError)


def save_toml(cfg: FitConfig, path) -> None:
    Path(path).write_text(tomli_w.dumps(to_dict(cfg)))


def resolve(preset: str, config_file=None, flags: dict | None = None,
            lights: int = 1) -> FitConfig:
    """The preset (with its ``SEVERAL_LIGHTS`` changes when the dataset has ``lights`` > 1),
    then the TOML file, then the flags."""
    if preset not in PRESETS:
        raise ShadowcarveError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    cfg = PRESETS[preset]
    if lights > 1:
        cfg = merge(cfg, SEVERAL_LIGHTS, f"preset {preset!r} for several lights")
    if config_file is not None:
        cfg = merge(cfg, load_toml(config_file), str(config_file))
    if flags:
        cfg = merge(cfg, flags, "command line")
    return cfg
