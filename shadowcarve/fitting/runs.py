"""A run folder as the truth about its result: its configuration, its checkpoint's stamp,
and reading a finished run back."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from ..data.dataset import Dataset, load_dataset
from ..elements import Bounds
from ..errors import ShadowcarveError
from ..model.grid import DensityGrid
from .config import FitConfig
from .configfile import difference, load_toml, merge, to_dict

CHECKPOINT = "checkpoint.npz"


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


def load_run(run: Path, check_files: bool = True) -> tuple[Dataset, DensityGrid, FitConfig]:
    """A finished run's dataset, fitted grid and configuration, read back from its
    ``metrics.json``, ``density.npz`` and ``config.toml`` (for studies of a fit)."""
    run = Path(run)
    ds = load_dataset(json.loads((run / "metrics.json").read_text())["dataset"],
                      check_files=check_files)
    with np.load(run / "density.npz") as data:
        res = int(data["resolution"])
        grid = DensityGrid(Bounds.from_json(data["bounds"].tolist()), res,
                           np.asarray(data["raw"], np.float32).reshape((res,) * 3))
    return ds, grid, run_config(run)
