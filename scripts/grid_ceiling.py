#!/usr/bin/env python3
"""What a grid can show at best: the truth voxelised on a fit's grid, cut as a fit is cut.

    python scripts/grid_ceiling.py runs/validation-default/*_l1
    python scripts/grid_ceiling.py runs/results-default/bunny --res 96 128

For every run folder (its ``metrics.json`` and ``density.npz``) the dataset's ground-truth
mesh is voxelised over the run's bounds on the run's grid (and on each ``--res``): the
share of each voxel inside the mesh (3^3 samples), cut at a half by the mesh extraction
of a fit (cavities filled, ``mesh.smooth_pairs`` of smoothing) and scored like a fit
(volumetric IoU, Chamfer distance, F-score). A result on that grid can hardly score
better, so the gap between this ceiling and the fit is what the fit leaves, and the gap
between the ceiling and 1 is what the grid cannot hold. Prints a markdown table, one row
per run and a mean row.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def ceiling(gt, bounds, res: int, smooth_pairs: int) -> dict:
    """IoU / Chamfer / F of the truth voxelised on a ``res``^3 grid over ``bounds``."""
    from shadowcarve.fitting.mesh import extract
    from shadowcarve.fitting.metrics import geometry, voxel_fraction

    fraction = voxel_fraction(gt.mesh, bounds, res)
    mesh = extract(fraction.astype(np.float32), bounds, 0.5, smooth_pairs=smooth_pairs)
    return geometry(mesh, gt).to_json()


def run_row(run: Path, extra: list[int]) -> dict:
    """The fit's numbers and the ceilings of one run folder."""
    import trimesh

    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.elements import Bounds
    from shadowcarve.fitting.metrics import GroundTruth

    m = json.loads((run / "metrics.json").read_text())
    ds = load_dataset(Path(m["dataset"]))
    gt = GroundTruth(trimesh.load(ds.root / ds.gt_mesh_path, force="mesh"))
    bounds = Bounds.from_json(m["bounds"])
    with np.load(run / "density.npz") as data:
        res = int(data["sigma"].shape[0])
    row = {"run": run.name, "res": res, "fit": {k: m["fit"][k] for k in
                                                ("volumetric_iou", "chamfer", "fscore")}}
    for r in [res, *extra]:
        row[r] = ceiling(gt, bounds, r, int(m.get("smooth_pairs", 10)))
    return row


def table(rows: list[dict], extra: list[int]) -> str:
    """Markdown: per run, the fit's and each ceiling's IoU / Chamfer / F, then the means."""
    def cell(d):
        return f"{d['volumetric_iou']:.3f} / {d['chamfer']:.4f} / {d['fscore']:.3f}"

    res = rows[0]["res"]
    heads = ["run", "fit", f"truth on the fit's {res}³"] + [f"truth on {r}³" for r in extra]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    keys = ["fit", res, *extra]
    for row in rows:
        lines.append("| " + " | ".join([row["run"]] + [cell(row[k]) for k in keys]) + " |")
    if len(rows) > 1:
        mean = [{q: float(np.mean([row[k][q] for row in rows])) for q in
                 ("volumetric_iou", "chamfer", "fscore")} for k in keys]
        lines.append("| mean | " + " | ".join(cell(d) for d in mean) + " |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders")
    parser.add_argument("--res", type=int, nargs="*", default=[],
                        help="also voxelise on these grids")
    parser.add_argument("--json", action="store_true", help="one JSON line per run instead")
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from shadowcarve.backend import init

    init("cpu")
    rows = []
    for run in args.runs:
        rows.append(run_row(run, args.res))
        if args.json:
            print(json.dumps({str(k): v for k, v in rows[-1].items()}), flush=True)
    if not args.json:
        print(table(rows, args.res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
