#!/usr/bin/env python3
"""Where a fit's volume is wrong: slices of fit vs ground-truth occupancy.

    python scripts/error_slices.py runs/results-default/bunny --out docs/bunny_slices.png

Reads ``RUN/mesh.ply`` and the ground truth of the run's dataset, tests a 64^3
lattice over the ground truth's box (grown by 10 %) for inside/outside both, and
draws five slices across each axis: white where both are solid, red where only
the fit is (extra material), blue where only the ground truth is (missed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a fit's run folder (with mesh.ply and metrics.json)")
    parser.add_argument("--out", default="slices.png")
    parser.add_argument("--n", type=int, default=64, help="lattice points per axis")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from shadowcarve.backend import init

    init("cpu")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import trimesh

    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.metrics import inside_mesh, lattice

    run = Path(args.run)
    dataset = load_dataset(json.loads((run / "metrics.json").read_text())["dataset"],
                           check_files=False)
    gt = trimesh.load(dataset.root / dataset.gt_mesh_path, force="mesh")
    points = lattice(gt, args.n)
    n = args.n
    truth = inside_mesh(gt, points).reshape(n, n, n)  # [x, y, z]
    fit = inside_mesh(trimesh.load(run / "mesh.ply", force="mesh"), points).reshape(n, n, n)
    fig, axes = plt.subplots(3, 5, figsize=(15, 9))
    for row, axis in enumerate(range(3)):
        for col, k in enumerate(np.linspace(0.2 * n, 0.8 * n, 5).astype(int)):
            index = [slice(None)] * 3
            index[axis] = k
            t, f = truth[tuple(index)], fit[tuple(index)]
            img = np.zeros((*t.shape, 3))
            img[t & f], img[t & ~f], img[~t & f] = (1, 1, 1), (0.2, 0.4, 1), (1, 0.2, 0.2)
            others = [a for a in "xyz" if a != "xyz"[axis]]
            ax = axes[row, col]
            ax.imshow(np.transpose(img, (1, 0, 2)), origin="lower")
            ax.set(title=f"{'xyz'[axis]} slice {k}/{n}", xlabel=others[0], ylabel=others[1])
            ax.set_xticks([]), ax.set_yticks([])
    fig.suptitle(f"{run}: white both, red fit only (extra), blue ground truth only (missed)")
    fig.tight_layout()
    fig.savefig(args.out, dpi=70)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
