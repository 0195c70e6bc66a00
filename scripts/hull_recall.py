#!/usr/bin/env python3
"""How much of the object a carved hull keeps, and how tight it is.

    python scripts/hull_recall.py data/disc_l1 data/cone_and_box_l4 --res 32
    python scripts/hull_recall.py data/*_l1 --start shadow-volume --clearance 0

For each dataset with a ground-truth mesh, carves the hull as the fit does (the
dataset's bounds, the default preset's working images and rounds) and tests the
carving grid's voxel centres against the mesh: recall (the share of the object's
centres the hull keeps; carving is meant to keep all) and precision (the share of
the hull's centres inside the object). ``--start`` and ``--clearance`` choose
carving's start, sight clearance and floor consensus (``shadowcarve.fitting.carve``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("datasets", nargs="+", help="dataset folders with a gt_mesh.ply")
    parser.add_argument("--res", type=int, default=None,
                        help="carving voxels per axis (default: the default preset's)")
    parser.add_argument("--start", choices=["full-box", "shadow-volume"], default="full-box")
    parser.add_argument("--clearance", type=int, default=None,
                        help="sight clearance in voxels (default: the default preset's)")
    parser.add_argument("--floor-consensus", type=float, default=None,
                        help="floor consensus share (default: the default preset's)")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from shadowcarve.backend import init

    init("cpu")
    import numpy as np
    import trimesh

    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting import carve as carving
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.metrics import inside_lattice
    from shadowcarve.fitting.presets import resolve
    from shadowcarve.fitting.start import choose_bounds

    print(f"start {args.start}\n")
    print("| dataset | voxels | clearance | consensus | recall | precision | time (s) |\n"
          "|---|---|---|---|---|---|---|")
    for root in args.datasets:
        ds = load_dataset(root)
        cfg = resolve("default", lights=len(ds.lights))
        res = args.res or cfg.carve.resolution
        clearance = cfg.carve.sight_clearance if args.clearance is None else args.clearance
        consensus = cfg.carve.floor_consensus if args.floor_consensus is None \
            else args.floor_consensus
        frames = load_frames(ds, cfg.data.image_size, cfg.data.holdout_every, cfg.data.views,
                             cfg.data.min_image_size, cfg.data.max_thin_fraction)
        bounds, _ = choose_bounds(ds, frames, cfg)
        gt = trimesh.load(Path(root) / ds.gt_mesh_path, force="mesh")
        lo, hi = np.asarray(bounds.lo), np.asarray(bounds.hi)
        axes = [lo[i] + (np.arange(res) + 0.5) * (hi[i] - lo[i]) / res for i in range(3)]
        truth = inside_lattice(gt, axes).reshape(res, res, res).transpose(2, 1, 0)
        t0 = time.perf_counter()
        hull = carving.carve(frames, ds.lights, ds.receivers, bounds, res, cfg.carve.iterations,
                             shadow_volume_start=args.start == "shadow-volume",
                             sight_clearance=clearance, floor_consensus=consensus)
        seconds = time.perf_counter() - t0
        kept = np.count_nonzero(hull & truth)
        print(f"| {Path(root).name} | {res}³ | {clearance} | {consensus} | "
              f"{kept / max(1, truth.sum()):.3f} | {kept / max(1, hull.sum()):.3f} | "
              f"{seconds:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
