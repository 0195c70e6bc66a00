#!/usr/bin/env python3
"""Where the loss leads from the true shape: one fit stage started from the voxelised truth.

    python scripts/fit_from_truth.py data/stool_l1 --out runs/from_truth/stool_l1
    python scripts/fit_from_truth.py data/stool_l1 --out runs/from_hull/stool_l1 --start hull

The dataset's ground-truth mesh is voxelised on the stage's grid (the share of each voxel
inside it, times 4 optical depths per voxel) and a single stage of the ``default`` preset's
forward model, priors and pruning runs from there (``--start hull``: from the carved hull,
as a fit does, for comparison). Prints the run's numbers as one JSON line. When a fit
started from the truth ends with held-out masks at least as good as the default fit's and a
far better shape, the default fit ended in a worse optimum of the same loss; when it leaves
the truth for another shape, the loss itself prefers that shape.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def truth_start(mesh, depth_per_voxel: float = 4.0):
    """A ``Trainer.initial_grid`` that returns ``mesh`` voxelised on the stage's grid."""
    from shadowcarve.fitting.metrics import voxel_fraction
    from shadowcarve.model.grid import DensityGrid

    def initial_grid(trainer, stage):
        grid = DensityGrid(trainer.bounds, stage.resolution)
        fraction = voxel_fraction(mesh, trainer.bounds, stage.resolution)
        # Outside the truth a trace of density (4e-4 per voxel, far below the mesh level)
        # rather than the activation's floor, as in every study run reported.
        sigma = np.maximum(fraction, 1e-4) * depth_per_voxel / grid.voxel_size
        return DensityGrid(trainer.bounds, stage.resolution,
                           grid.activation.raw_for(sigma).astype(np.float32), grid.activation)

    return initial_grid


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("data", type=Path, help="a dataset folder with a ground-truth mesh")
    parser.add_argument("--out", type=Path, required=True, help="run folder")
    parser.add_argument("--start", choices=("truth", "hull"), default="truth")
    parser.add_argument("--res", type=int, default=48)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--lr", type=float, default=0.15)
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from shadowcarve.backend import init

    init("cpu")
    import trimesh

    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting import trainer
    from shadowcarve.fitting.pipeline import run_fit
    from shadowcarve.fitting.presets import resolve

    ds = load_dataset(args.data)
    if args.start == "truth":
        # A study's start, not a fit's: the trainer has no such option, so this process
        # replaces how it makes its first grid.
        mesh = trimesh.load(ds.root / ds.gt_mesh_path, force="mesh")
        trainer.Trainer.initial_grid = truth_start(mesh)
    stage = {"resolution": args.res, "sigma_px": 48.0 / args.res, "iterations": args.steps,
             "lr": args.lr}
    cfg = resolve("default", None, {"stages": [stage], "compact_stages": []},
                  lights=len(ds.lights))
    fit = run_fit(args.data, args.out, cfg, renders=False)["fit"]
    print(json.dumps({"data": args.data.name, "start": args.start,
                      **{k: round(fit[k], 4) for k in ("volumetric_iou", "chamfer", "fscore",
                                                       "mask_iou")}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
