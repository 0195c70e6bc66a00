#!/usr/bin/env python3
"""What outlines alone could give: the visual hull of the true object's silhouettes.

    python scripts/visual_hull.py bunny --image-size 64 128

An oracle, not a method: it ray-traces the dataset's ground-truth mesh from every
training camera (one ray through each pixel centre at the working image size), keeps
the points of the metrics' lattice (``fit.metrics.lattice``) that project inside every
camera's silhouette, and prints that hull's volumetric IoU with the ground truth and
the fraction of the ground truth it keeps (recall; below 1 where thin parts fall
between pixel centres). A fit sees the object's outline only where the object and the
floor behind it differ in shadow state (``fitting/silhouette.py``), so this bounds what the
outline term can contribute. Needs the dataset (``data/NAME``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def silhouette(scene, intr, c2w) -> np.ndarray:
    """Whether each pixel centre's ray meets the mesh in ``scene``, bool (h, w)."""
    import mitsuba as mi

    from shadowcarve.cameras import pixel_rays

    o, d = pixel_rays(intr, c2w)
    ray = mi.Ray3f(mi.Point3f(*o.T.astype(np.float32)), mi.Vector3f(*d.T.astype(np.float32)))
    return np.asarray(scene.ray_intersect(ray).is_valid(), bool).reshape(intr.h, intr.w)


def hull_inside(gt, frames) -> np.ndarray:
    """Which of ``gt.points`` lie inside every training camera's silhouette, bool (N,).

    A point that projects outside a camera's image (or behind it) is not carved by it.
    """
    from shadowcarve.cameras import project
    from shadowcarve.fitting.metrics import mesh_scene

    scene = mesh_scene(gt.mesh)
    inside = np.ones(len(gt.points), bool)
    for cam in np.unique(frames.frame_camera[frames.train]):
        sil = silhouette(scene, frames.intrinsics, frames.cameras[cam])
        uv = project(frames.intrinsics, frames.cameras[cam], gt.points)
        with np.errstate(invalid="ignore"):
            u, v = np.floor(uv[:, 0]), np.floor(uv[:, 1])
            seen = (u >= 0) & (u < sil.shape[1]) & (v >= 0) & (v < sil.shape[0])
        keep = np.ones(len(u), bool)
        keep[seen] = sil[v[seen].astype(int), u[seen].astype(int)]
        inside &= keep
    return inside


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset", help="a dataset folder, or NAME for data/NAME")
    parser.add_argument("--image-size", type=int, nargs="+", default=[64])
    parser.add_argument("--holdout-every", type=int, default=10)
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from shadowcarve.backend import init

    init("cpu")
    import trimesh

    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.metrics import GroundTruth

    path = Path(args.dataset)
    ds = load_dataset(path if path.is_dir() else ROOT / "data" / args.dataset)
    if not ds.gt_mesh_path:
        print(f"{ds.root}: no ground-truth mesh", file=sys.stderr)
        return 2
    gt = GroundTruth(trimesh.load(ds.root / ds.gt_mesh_path, force="mesh"))
    for size in args.image_size:
        frames = load_frames(ds, size, args.holdout_every)
        inside = hull_inside(gt, frames)
        both = np.count_nonzero(inside & gt.inside)
        iou = both / np.count_nonzero(inside | gt.inside)
        cams = len(np.unique(frames.frame_camera[frames.train]))
        print(f"{ds.root.name} {size} px, {cams} cameras: visual hull IoU {iou:.3f}, "
              f"recall {both / np.count_nonzero(gt.inside):.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
