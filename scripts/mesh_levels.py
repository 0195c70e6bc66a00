#!/usr/bin/env python3
"""How much the mesh's density level matters: re-cut fitted grids at other levels.

    python scripts/mesh_levels.py runs/results-default/bunny_lights8 runs/results-default/cuboid
    python scripts/mesh_levels.py --optical-depths 0.05,0.1,0.2 runs/results-default/torus
    python scripts/mesh_levels.py --self-consistency runs/results-default/bunny

For every run folder (its ``density.npz`` and ``metrics.json``) and every level
``sigma * h`` in ``--optical-depths`` (h the fitted grid's voxel size), cut from
the field of the run's ``mesh.source`` and smoothed as its ``mesh.smooth_pairs`` says: the
volumetric IoU, Chamfer distance and F-score of that cut against the dataset's
ground truth (no refit), and over several such runs a last line with the mean (and the
worst IoU) per level. With ``--self-consistency`` also,
without any ground truth, the agreement of the cut's silhouettes (ray-traced
from 12 training cameras) with the fitted density's own predicted opacity
silhouettes (opacity > 0.5) from the same cameras: IoU and area ratio.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

#: Default levels: ln 2 (one voxel absorbs half the light) down to 0.03.
OPTICAL_DEPTHS = (0.693, 0.35, 0.2, 0.15, 0.1, 0.07, 0.05, 0.03)


def silhouettes(ds, grid, meshes, cfg):
    """Mesh vs density silhouettes from the level rule's training cameras: [(IoU, area
    ratio)] per mesh (the density as the run's forward model marches it)."""
    from shadowcarve.fitting import level
    from shadowcarve.fitting.config import marched_factor
    from shadowcarve.fitting.evaluate import fitted_model
    from shadowcarve.fitting.frames import load_frames

    frames = load_frames(ds, cfg.data.image_size, 10)
    origins, directions = level.camera_rays(frames)
    model = fitted_model(ds, frames, grid.bounds, cfg)
    seen, hits = level.silhouettes(model, grid.marched(marched_factor(cfg)), meshes,
                                   origins, directions)
    return [(np.count_nonzero(hit & seen) / max(np.count_nonzero(hit | seen), 1),
             np.count_nonzero(hit) / max(np.count_nonzero(seen), 1)) for hit in hits]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="fit run folders")
    parser.add_argument("--optical-depths", type=lambda text: [float(v) for v in text.split(",")],
                        default=OPTICAL_DEPTHS, help="levels sigma * h to cut at, comma-separated")
    parser.add_argument("--self-consistency", action="store_true")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from shadowcarve.backend import init

    init("cpu")
    import trimesh

    from shadowcarve.fitting.config import marched_factor
    from shadowcarve.fitting.mesh import density_level, extract
    from shadowcarve.fitting.metrics import GroundTruth, geometry
    from shadowcarve.fitting.runs import load_run

    scores = []  # per run with a ground truth: (IoU, Chamfer, F) per level
    for run in map(Path, args.runs):
        ds, grid, cfg = load_run(run, check_files=False)
        sigma = grid.marched(marched_factor(cfg)).sigma_numpy()  # what the mesh is cut from
        meshes = [extract(sigma, grid.bounds, density_level(grid.voxel_size, tau),
                          smooth_pairs=cfg.mesh.smooth_pairs) for tau in args.optical_depths]
        gt = GroundTruth(trimesh.load(ds.root / ds.gt_mesh_path, force="mesh")) \
            if ds.gt_mesh_path else None
        sil = silhouettes(ds, grid, meshes, cfg) if args.self_consistency else None
        cells, row = [], []
        for k, tau in enumerate(args.optical_depths):
            text = f"{tau:g}:"
            if gt is not None:
                g = geometry(meshes[k], gt)
                row.append((g.iou, g.chamfer, g.fscore))
                text += f" IoU {g.iou:.3f} Chamfer {g.chamfer:.4f} F {g.fscore:.3f}"
            if sil is not None:
                text += f" silhouette IoU {sil[k][0]:.3f} area {sil[k][1]:.2f}"
            cells.append(text)
        print(f"{run.name}: " + " | ".join(cells), flush=True)
        if row:
            scores.append(row)
    if len(scores) > 1:
        mean, worst = np.mean(scores, axis=0), np.min(scores, axis=0)
        print(f"mean over {len(scores)} runs: " + " | ".join(
            f"{tau:g}: IoU {m[0]:.3f} (worst {w[0]:.3f}) Chamfer {m[1]:.4f} F {m[2]:.3f}"
            for tau, m, w in zip(args.optical_depths, mean, worst)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
