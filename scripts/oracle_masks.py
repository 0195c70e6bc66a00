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
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def voxelised(mesh, bounds, res: int, sub: int = 3) -> np.ndarray:
    """Occupied fraction of each voxel of a res^3 grid over ``bounds``, [z, y, x]."""
    from shadowcarve.fitting.metrics import inside_mesh

    lo, hi = np.asarray(bounds.lo), np.asarray(bounds.hi)
    n = res * sub
    axes = [lo[i] + (np.arange(n) + 0.5) / n * (hi[i] - lo[i]) for i in range(3)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    inside = inside_mesh(mesh, np.stack([x, y, z], -1).reshape(-1, 3)).reshape(n, n, n)
    return inside.reshape(res, sub, res, sub, res, sub).mean(axis=(1, 3, 5))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", help="dataset name under data/")
    parser.add_argument("--res", type=int, nargs="+", default=[32])
    parser.add_argument("--optical-depth", type=float, nargs="+", default=[2.0],
                        help="optical depth per voxel inside the object")
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from shadowcarve.backend import init

    init("cpu")
    import trimesh

    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.config import PRESETS
    from shadowcarve.fitting.evaluate import heldout_metrics
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.pipeline import clip_to_receivers
    from shadowcarve.model.grid import DensityGrid
    from shadowcarve.model.shadow import ShadowModel

    ds = load_dataset(ROOT / "data" / args.scene)
    data = PRESETS["default"].data
    frames = load_frames(ds, data.image_size, data.holdout_every)
    bounds = clip_to_receivers(ds.bounds, ds, frames)
    mesh = trimesh.load(ds.root / ds.gt_mesh_path, force="mesh")
    heldout = [int(i) for i in np.flatnonzero(frames.heldout)]
    model = ShadowModel(ds.lights, ds.receivers, bounds)
    for res in args.res:
        fraction = voxelised(mesh, bounds, res)
        empty = DensityGrid(bounds, res)
        for depth in args.optical_depth:
            raw = empty.activation.raw_for(fraction * depth / empty.voxel_size)
            grid = DensityGrid(bounds, res, raw.astype(np.float32), empty.activation)
            numbers = heldout_metrics(model, grid, ds, heldout)
            print(json.dumps({"scene": args.scene, "res": res, "optical_depth_per_voxel": depth,
                              **{k: round(v, 4) for k, v in numbers.items()}}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
