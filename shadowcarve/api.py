"""The Python API: what the ``shadowcarve`` command line does, as functions.

Each function selects the CPU variant (``llvm_ad_rgb``) on its first call unless
:func:`shadowcarve.backend.init` already selected one; call that yourself first for
the GPU (``init("cuda")``). See ``docs/api.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh


def _ensure_backend() -> None:
    """Select the CPU variant unless a variant of ours is active (mitsuba is not imported
    before that: the libLLVM must be chosen first)."""
    import sys

    from .backend import VARIANTS, init

    mi = sys.modules.get("mitsuba")
    if mi is None or mi.variant() not in VARIANTS.values():
        init("cpu")


@dataclass
class FitResult:
    """What :func:`fit` made."""

    mesh: trimesh.Trimesh
    """The reconstructed surface (``RUN/mesh.ply``), world coordinates."""
    sigma: np.ndarray
    """The fitted extinction at the grid's nodes, float32 (res, res, res), [z, y, x]."""
    bounds: tuple
    """``((xmin, ymin, zmin), (xmax, ymax, zmax))`` of the grid."""
    metrics: dict
    """Everything in ``RUN/metrics.json`` (held-out mask and, with a ground truth,
    geometry numbers, for the fit and the carving baseline)."""
    run: Path
    """The run folder."""
    config: object
    """The :class:`~shadowcarve.fitting.config.FitConfig` the fit ran with."""
    z_depth: np.ndarray | None = None
    """A depth-map fit's z-depth per view pixel, float (h, w) (``RUN/depth_map.npz``);
    None for the density fit."""


def synth(scene, out=None, views: int | None = None, resolution: int | None = None) -> Path:
    """Render a scene's ground-truth shadow dataset; returns the dataset folder.

    Parameters
    ----------
    scene
        A Mitsuba 3 scene file (with its TOML sidecar, docs/scenes.md).
    out
        Dataset folder (default ``data/SCENE_NAME``).
    views, resolution
        Override the orbit's number of cameras and the image width.
    """
    _ensure_backend()
    from .scene.loader import load_scene
    from .synthesis.synthesize import synthesize

    loaded = load_scene(scene, views=views, resolution=resolution)
    out = Path(out) if out is not None else Path("data") / Path(scene).stem
    synthesize(loaded, out)
    return out


def load_dataset(source):
    """A :class:`~shadowcarve.data.dataset.Dataset`: a dataset folder read and checked,
    or a scene file's dataset (synthesised into ``data/NAME`` on first use)."""
    _ensure_backend()
    from .data.cache import resolve_dataset
    from .data.dataset import load_dataset as load

    return load(resolve_dataset(Path(source)))


def fit(source, out=None, preset: str | None = None, config=None, overrides: dict | None = None,
        resume: bool = False, renders: bool = True, on_stage=None, on_step=None) -> FitResult:
    """Reconstruct a mesh and a density grid from a scene's or a dataset's shadow masks.

    Parameters
    ----------
    source
        A scene file (synthesised once) or a dataset folder (``transforms.json``).
    out
        Run folder (default: a fresh folder under ``runs/``). Required with ``resume``.
    preset
        ``quick``, ``default`` (when None) or ``best``; with ``resume``, None means the
        run's own configuration.
    config
        A TOML file overriding the preset (docs/fit.md).
    overrides
        Nested dict of settings applied last, e.g. ``{"seed": 1, "data": {"views": 25}}``.
    resume
        Continue the interrupted run in ``out``; refused if ``preset``, ``config`` or
        ``overrides`` would change its configuration.
    renders
        Also draw the report's plots and mesh renders.
    on_stage, on_step
        Progress callbacks: ``on_stage(k, stage)``, ``on_step(k, i, record)``.
    """
    _ensure_backend()
    from .errors import ShadowcarveError
    from .fitting.pipeline import run_fit
    from .fitting.presets import resolve
    from .fitting.runs import run_config

    if resume and out is None:
        raise ShadowcarveError("resume needs the run folder (out)")
    if resume and preset is None and config is None and not overrides:
        cfg = run_config(Path(out))
    else:
        lights = len(load_dataset(source).lights)
        cfg = resolve(preset or "default", config, overrides, lights=lights)
    out = Path(out) if out is not None else _fresh_run_dir(Path(source))
    metrics = run_fit(source, out, cfg, resume=resume, on_stage=on_stage, on_step=on_step,
                      renders=renders)
    with np.load(out / "density.npz") as data:
        sigma = np.asarray(data["sigma"], np.float32)
        bounds = tuple(tuple(float(x) for x in row) for row in data["bounds"])
    z_depth = None
    if (out / "depth_map.npz").is_file():
        with np.load(out / "depth_map.npz") as data:
            z_depth = np.asarray(data["z_depth"])
    return FitResult(mesh=trimesh.load(out / "mesh.ply", force="mesh"), sigma=sigma,
                     bounds=bounds, metrics=metrics, run=out, config=cfg, z_depth=z_depth)


def _fresh_run_dir(source: Path) -> Path:
    """``runs/NAME-YYYYmmdd-HHMMSS`` (with a counter if taken)."""
    import time

    base = Path("runs") / f"{source.stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    out, n = base, 1
    while out.exists():
        out, n = Path(f"{base}-{n}"), n + 1
    return out
