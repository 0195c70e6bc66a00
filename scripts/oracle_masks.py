#!/usr/bin/env python3
"""How well the forward model predicts the masks of the *true* shape.

    python scripts/oracle_masks.py cuboid
    python scripts/oracle_masks.py bunny_lights8 --res 32 64 --optical-depth 1 2 4

The dataset's ground-truth mesh is voxelised on the fit's grid (occupied fraction
of 3^3 sub-samples per voxel, times an optical depth per voxel), and its held-out
masks are predicted with the forward model exactly as a fit's are evaluated. A
fit cannot be expected to predict the masks better than the true shape does
unless it distorts the shape to suit the model; when it does (its held-out mask
IoU is higher than this), the model's bias, not the optimiser, shapes the result.
Needs the dataset (``data/NAME``, written by ``shadowcarve synth`` or a first fit).

    python scripts/oracle_masks.py --run runs/validation-default/cup_l1 --optical-depth 1 4

With ``--run`` the truth is voxelised on that run's grid over its bounds and marched
exactly as the run's fit was (its ``config.toml``: the marched factor, the shadow bias,
the samples), and the fit's own held-out mask IoU is printed beside it; a last line per grid
and factor sums the runs up (the truth's best over the optical depths against the fits').

    python scripts/oracle_masks.py --run runs/validation-default/*_l4 --marched-factor 1 2

``--marched-factor`` marches the truth at other factors than the run's (1: the nodes'
densities interpolated; 2 or more: the raw values interpolated onto a finer grid and
activated there, ``DensityGrid.marched``), and ``--res`` voxelises it on other grids.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def truth_grids(mesh, bounds, res: int, depths):
    """``(depth, DensityGrid)`` of the truth voxelised on ``res``^3 over ``bounds`` at each
    optical depth per voxel."""
    from shadowcarve.fitting.metrics import voxel_fraction
    from shadowcarve.model.grid import DensityGrid

    fraction = voxel_fraction(mesh, bounds, res)
    empty = DensityGrid(bounds, res)
    for depth in depths:
        raw = empty.activation.raw_for(fraction * depth / empty.voxel_size)
        yield depth, DensityGrid(bounds, res, raw.astype(np.float32), empty.activation)


def as_run(run: Path, depths, factors=None, resolutions=None) -> list[dict]:
    """The truth's held-out masks under a run's own forward model, beside the fit's.

    ``factors`` and ``resolutions`` (lists, or None for the run's own) vary the marched
    factor and the grid the truth is voxelised on. Returns one record per grid, factor and
    optical depth, each also printed as a line of JSON.
    """
    import trimesh

    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.elements import Bounds
    from shadowcarve.fitting.config import marched_factor
    from shadowcarve.fitting.evaluate import fitted_model, heldout_metrics
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.runs import run_config

    metrics = json.loads((run / "metrics.json").read_text())
    cfg = run_config(run)
    ds = load_dataset(Path(metrics["dataset"]))
    bounds = Bounds.from_json(metrics["bounds"])
    frames = load_frames(ds, cfg.data.image_size, cfg.data.holdout_every, cfg.data.views,
                         cfg.data.min_image_size, cfg.data.max_thin_fraction)
    heldout = [int(i) for i in np.flatnonzero(frames.heldout)]
    model = fitted_model(ds, frames, bounds, cfg)
    mesh = trimesh.load(ds.root / ds.gt_mesh_path, force="mesh")
    with np.load(run / "density.npz") as data:
        run_res = int(data["sigma"].shape[0])
    records = []
    for res in resolutions or [run_res]:
        for factor in factors or [marched_factor(cfg)]:
            for depth, grid in truth_grids(mesh, bounds, res, depths):
                numbers = heldout_metrics(model, grid.marched(factor), ds, heldout)
                records.append({"run": run.name, "res": res, "marched_factor": factor,
                                "optical_depth_per_voxel": depth,
                                "fit_mask_iou": round(metrics["fit"]["mask_iou"], 4),
                                **{k: round(v, 4) for k, v in numbers.items()}})
                print(json.dumps(records[-1]), flush=True)
    return records


def print_summary(records: list[dict]) -> None:
    """Per grid and marched factor over the runs: the truth's best held-out mask IoU over
    the optical depths, its mean against the fits', and on how many runs it is higher."""
    best: dict[tuple, dict[str, float]] = {}
    fits: dict[str, float] = {}
    for r in records:
        per_run = best.setdefault((r["res"], r["marched_factor"]), {})
        per_run[r["run"]] = max(per_run.get(r["run"], 0.0), r["mask_iou"])
        fits[r["run"]] = r["fit_mask_iou"]
    for (res, factor), per_run in sorted(best.items()):
        runs = sorted(per_run)
        higher = sum(per_run[n] > fits[n] for n in runs)
        print(f"res {res}, marched x{factor}: truth {np.mean([per_run[n] for n in runs]):.3f} "
              f"against the fits' {np.mean([fits[n] for n in runs]):.3f}; "
              f"the truth higher on {higher} of {len(runs)}", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", help="dataset name under data/")
    parser.add_argument("--run", type=Path, nargs="+",
                        help="run folders: march the truth as each did")
    parser.add_argument("--res", type=int, nargs="+",
                        help="grid nodes per axis (default: 32; with --run, the run's)")
    parser.add_argument("--marched-factor", type=int, nargs="+",
                        help="with --run: march the truth this much finer than its grid "
                             "(default: as the run did)")
    parser.add_argument("--optical-depth", type=float, nargs="+", default=[2.0],
                        help="optical depth per voxel inside the object")
    args = parser.parse_args()
    if (args.scene is None) == (args.run is None):
        parser.error("give a scene or --run RUN")
    sys.path.insert(0, str(ROOT))
    from shadowcarve.backend import init

    init("cpu")
    import trimesh

    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.evaluate import heldout_metrics
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.presets import PRESETS
    from shadowcarve.fitting.start import clip_to_receivers
    from shadowcarve.model.shadow import ShadowModel

    if args.run is not None:
        records = [r for run in args.run
                   for r in as_run(run, args.optical_depth, args.marched_factor, args.res)]
        print_summary(records)
        return 0
    if args.marched_factor:
        parser.error("--marched-factor needs --run")
    ds = load_dataset(ROOT / "data" / args.scene)
    data = PRESETS["default"].data
    frames = load_frames(ds, data.image_size, data.holdout_every)
    bounds = clip_to_receivers(ds.bounds, ds, frames)
    mesh = trimesh.load(ds.root / ds.gt_mesh_path, force="mesh")
    heldout = [int(i) for i in np.flatnonzero(frames.heldout)]
    model = ShadowModel(ds.lights, ds.receivers, bounds)
    for res in args.res or [32]:
        for depth, grid in truth_grids(mesh, bounds, res, args.optical_depth):
            numbers = heldout_metrics(model, grid, ds, heldout)
            print(json.dumps({"scene": args.scene, "res": res, "optical_depth_per_voxel": depth,
                              **{k: round(v, 4) for k, v in numbers.items()}}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
