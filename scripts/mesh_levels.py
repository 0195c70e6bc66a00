#!/usr/bin/env python3
"""How much the mesh's density level matters: re-cut fitted grids at other levels.

    python scripts/mesh_levels.py runs/results-default/bunny_lights8 runs/results-default/cuboid
    python scripts/mesh_levels.py --self-consistency runs/results-default/bunny

For every run folder (its ``density.npz`` and ``metrics.json``) and every level
``sigma * h = f * ln 2``: the volumetric IoU and Chamfer distance of that cut
against the dataset's ground truth (no refit). With ``--self-consistency`` also,
without any ground truth, the agreement of the cut's silhouettes (ray-traced
from 12 training cameras) with the fitted density's own predicted opacity
silhouettes (opacity > 0.5) from the same cameras: IoU and area ratio.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

FACTORS = (1.0, 0.5, 0.25, 0.1)


def silhouettes(run: Path, sigma, bounds, meshes):
    """Mesh vs density silhouettes from 12 training cameras: [(IoU, area ratio)] per mesh."""
    import drjit as dr
    import mitsuba as mi

    from shadowcarve.cameras import pixel_rays
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fit.frames import load_frames
    from shadowcarve.fit.metrics import mesh_scene
    from shadowcarve.model.grid import DensityGrid
    from shadowcarve.model.shadow import ShadowConfig, ShadowModel

    metrics = json.loads((run / "metrics.json").read_text())
    data = np.load(run / "density.npz")
    ds = load_dataset(metrics["dataset"], check_files=False)
    frames = load_frames(ds, 64, 10)
    res = int(data["resolution"])
    grid = DensityGrid(bounds, res, np.asarray(data["raw"]).reshape((res,) * 3))
    cams = np.unique(frames.frame_camera[frames.train])
    cams = cams[np.linspace(0, len(cams) - 1, 12).astype(int)]
    rays = [pixel_rays(frames.intrinsics, frames.cameras[c]) for c in cams]
    o = mi.Point3f(*np.concatenate([r[0] for r in rays]).T.astype(np.float32))
    d = mi.Vector3f(*np.concatenate([r[1] for r in rays]).T.astype(np.float32))
    with dr.suspend_grad():
        model = ShadowModel(ds.lights, ds.receivers, bounds, ShadowConfig())
        seen = np.asarray(model.predict(grid, grid.sigma(), 0, o, d, 0.5).opacity) > 0.5
    out = []
    for mesh in meshes:
        hit = np.asarray(mesh_scene(mesh).ray_intersect(mi.Ray3f(o, d)).is_valid())
        out.append((np.count_nonzero(hit & seen) / max(np.count_nonzero(hit | seen), 1),
                    np.count_nonzero(hit) / max(np.count_nonzero(seen), 1)))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="fit run folders")
    parser.add_argument("--self-consistency", action="store_true")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from shadowcarve.backend import init

    init("cpu")
    import trimesh

    from shadowcarve.elements import Bounds
    from shadowcarve.fit.mesh import extract
    from shadowcarve.fit.metrics import GroundTruth, geometry

    for run in map(Path, args.runs):
        data = np.load(run / "density.npz")
        metrics = json.loads((run / "metrics.json").read_text())
        bounds = Bounds.from_json(data["bounds"].tolist())
        level = float(data["density_level"]) / metrics.get("surface_optical_depth", np.log(2))
        meshes = [extract(data["sigma"], bounds, level * f * np.log(2)) for f in FACTORS]
        gt_path = Path(metrics["dataset"]) / "gt_mesh.ply"
        cells = []
        gt = GroundTruth(trimesh.load(gt_path, force="mesh")) if gt_path.is_file() else None
        sil = silhouettes(run, data["sigma"], bounds, meshes) if args.self_consistency else None
        for k, f in enumerate(FACTORS):
            text = f"{f:g} ln2:"
            if gt is not None:
                g = geometry(meshes[k], gt)
                text += f" IoU {g.iou:.3f} Chamfer {g.chamfer:.4f}"
            if sil is not None:
                text += f" silhouette IoU {sil[k][0]:.3f} area {sil[k][1]:.2f}"
            cells.append(text)
        print(f"{run.name}: " + " | ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
