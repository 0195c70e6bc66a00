"""The named presets and how a fit's configuration is resolved from one.

Precedence: keyword overrides (the CLI's flags) beat a ``--config`` TOML file, which
beats the preset with its adaptation to the dataset (:data:`SEVERAL_LIGHTS`). The exact
configuration used is written to ``RUN/config.toml``, and a resumed run reads it back.
"""

from __future__ import annotations

import dataclasses

from ..errors import ShadowcarveError
from .config import DataConfig, FitConfig, OptimConfig, Stage
from .configfile import load_toml, merge

# quick: a short 32^3 finish on 48 px images; default: refined in steps of at most 1.5x
# per axis, the target's blur shrinking with the voxel (sigma * res = 48), where the masks
# are compact marched as the grid is, which the validation suite prefers with one light;
# the last 150 steps to targets half as blurred (sharper from the start loses the bundled
# one-light scenes; sharper at the end gains both); with several lights a long 48^3 stage
# straight after 16^3 (a short finer stage ends below where it started: upsampling first
# costs mask agreement) to targets half as blurred (sigma * res = 24); best: the two-stage
# schedule with twice the rays per step (docs/fit.md, presets).
_DEFAULT_STAGES = (Stage(16, 3.0, 150, 0.3), Stage(48, 1.0, 600, 0.2))
_SEVERAL_LIGHTS_STAGES = (Stage(16, 1.5, 150, 0.3), Stage(48, 0.5, 600, 0.2))
# Masks with parts narrower than two 48^3 node spacings: 100 more steps at 96^3 (sigma x res
# stays 24), which keep the wires and legs that 48^3 loses.
_SEVERAL_LIGHTS_THIN_STAGES = _SEVERAL_LIGHTS_STAGES + (Stage(96, 0.25, 100, 0.1),)
_CLIMB_STAGES = (Stage(16, 3.0, 150, 0.3), Stage(24, 2.0, 150, 0.25),
                 Stage(32, 1.5, 150, 0.2), Stage(48, 1.0, 300, 0.2),
                 Stage(48, 0.5, 150, 0.15))
# Compact masks run the same climb with every stage marched as the grid is.
_COMPACT_STAGES = tuple(dataclasses.replace(s, supersample=1) for s in _CLIMB_STAGES)
PRESETS: dict[str, FitConfig] = {
    "quick": FitConfig(data=DataConfig(min_image_size=48),
                       stages=(Stage(16, 3.0, 150, 0.3), Stage(32, 1.5, 60, 0.2))),
    "default": FitConfig(stages=_CLIMB_STAGES, compact_stages=_COMPACT_STAGES,
                         several_lights_stages=_SEVERAL_LIGHTS_STAGES,
                         several_lights_thin_stages=_SEVERAL_LIGHTS_THIN_STAGES),
    "best": FitConfig(optim=OptimConfig(rays_per_batch=16384), stages=_DEFAULT_STAGES),
}

#: What every preset changes when the dataset has several lights (before the ``--config``
#: file and the flags, which still override it). Several lights pin the shape down, so
#: finer images give a finer shape (``quick`` too works at 128 px or more), the
#: surface-area step only biases it, and the grid can be marched as it is; with one light
#: the step is what keeps the shape solid. The shadow tiles were chosen on the four-light
#: validation suite (docs/validation.md).
SEVERAL_LIGHTS = {"data": {"min_image_size": 128}, "reg": {"area_step": 0.0},
                  "model": {"supersample": 1}, "optim": {"shadow_tiles": 0.5}}



def resolve(preset: str, config_file=None, flags: dict | None = None,
            lights: int = 1) -> FitConfig:
    """The preset (with :data:`SEVERAL_LIGHTS` when the dataset has ``lights`` > 1), then
    the TOML file, then the flags; with several lights ``several_lights_stages``, where
    set, is the schedule run."""
    if preset not in PRESETS:
        raise ShadowcarveError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    cfg = PRESETS[preset]
    if lights > 1:
        cfg = merge(cfg, SEVERAL_LIGHTS, f"preset {preset!r} for several lights")
    if config_file is not None:
        cfg = merge(cfg, load_toml(config_file), str(config_file))
    if flags:
        cfg = merge(cfg, flags, "command line")
    if lights > 1:
        # With several lights the masks' test chooses between their own two schedules;
        # one light's compact schedule is not for them.
        compact = cfg.several_lights_stages if cfg.several_lights_thin_stages else ()
        cfg = dataclasses.replace(cfg, compact_stages=compact)
        if cfg.several_lights_stages:
            cfg = dataclasses.replace(
                cfg, stages=cfg.several_lights_thin_stages or cfg.several_lights_stages)
    return cfg
