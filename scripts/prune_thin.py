#!/usr/bin/env python3
"""Re-prune saved fits with the thin-piece test and score them (no refit).

    python scripts/prune_thin.py runs/validation-default/*_l1 --widths 3,5

For every run folder: the fitted grid (``density.npz``, already pruned of its parts) is
pruned again with ``prune_unsupported(..., thin_width=W)`` for each width, re-meshed as
the fit meshes, and scored against the dataset's ground truth; a last line has the means.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="fit run folders with a ground truth")
    parser.add_argument("--widths", type=lambda t: [int(v) for v in t.split(",")], default=[3, 5])
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from shadowcarve.backend import init

    init("cpu")
    import trimesh

    from shadowcarve.fitting.config import marched_factor
    from shadowcarve.fitting.evaluate import Evaluator
    from shadowcarve.fitting.evidence import TrainingError, prune_unsupported
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.mesh import extract
    from shadowcarve.fitting.metrics import GroundTruth, geometry
    from shadowcarve.fitting.runs import load_run

    rows = []
    for run in map(Path, args.runs):
        ds, grid, cfg = load_run(run, check_files=False)
        width = json.loads((run / "metrics.json").read_text())["image_width"]
        frames = load_frames(ds, width, cfg.data.holdout_every, cfg.data.views,
                             cfg.data.min_image_size, cfg.data.max_thin_fraction)
        truth = trimesh.load(ds.root / ds.gt_mesh_path, force="mesh")
        ev, gt = Evaluator(ds, frames, grid.bounds, cfg, truth), GroundTruth(truth)
        error = TrainingError(ev.model(), frames, marched_factor(cfg), cfg.model.sparse)
        level, tolerance = ev.level(grid), cfg.evidence.min_pixels_per_frame * error.frames
        g = geometry(ev.mesh(grid), gt)
        row, text = [(g.iou, g.chamfer, g.fscore)], f"{run.name}: as fitted {g.iou:.3f}"
        for w in args.widths:
            pruned, report = prune_unsupported(grid, level, error, tolerance, thin_width=w)
            mesh = extract(ev.view(pruned).sigma_numpy(), grid.bounds, level,
                           smooth_pairs=cfg.mesh.smooth_pairs)
            g = geometry(mesh, gt)
            row.append((g.iou, g.chamfer, g.fscore))
            text += (f" | width {w}: {g.iou:.3f} / {g.chamfer:.4f} / {g.fscore:.3f}, removed "
                     f"{report.thin['removed']} of {report.thin['pieces']} pieces "
                     f"({report.thin['removed_fraction']:.2f} of the solid)")
        print(text, flush=True)
        rows.append(row)
    mean, worst = np.mean(rows, axis=0), np.min(rows, axis=0)
    names = ["as fitted"] + [f"width {w}" for w in args.widths]
    print("mean: " + " | ".join(f"{n}: IoU {m[0]:.3f} (worst {w[0]:.3f}) Chamfer {m[1]:.4f} "
                                f"F {m[2]:.3f}" for n, m, w in zip(names, mean, worst)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
