#!/usr/bin/env python3
"""Fill what a fit's own solid hides from every camera and shades from every light.

    python scripts/unseen_fill.py runs/validation-default/*_l1_s1
    python scripts/unseen_fill.py runs/results-default/bunny --json

An empty node of a run's marched field that its solid (the field at the mesh's level)
hides from every training camera (the segment from the node to the camera's centre meets
the solid, or the node projects outside the image) and shades from every light (the
segment toward the light meets the solid) cannot change any mask of an opaque object
with that solid: no camera sees it, and every light path through it was blocked before.
For each run folder the script fills those nodes, cuts the mesh again as the fit cuts it
and prints the volumetric IoU, Chamfer distance and F-score before and after, with the
share of the filled nodes that lie inside the ground truth (docs/validation.md, "Tried
and not adopted"). A markdown table, one row per run and a mean row.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

#: Segments start this many voxels (the grid's largest spacing) from their node, so that
#: the solid a node lies against does not hide it from the side it faces.
START_VOXELS = 1.5


def blocked(solid: np.ndarray, lo, spacing, points: np.ndarray, target=None,
            direction=None) -> np.ndarray:
    """Whether the segment from each point toward ``target`` (or along ``direction``, to
    the box's side) meets ``solid``.

    Parameters
    ----------
    solid : numpy.ndarray
        bool (Z, Y, X), the nodes' cells of a grid with its low corner at ``lo`` and node
        spacing ``spacing`` (x, y, z).
    points : numpy.ndarray
        (N, 3) world positions.

    Returns
    -------
    numpy.ndarray
        bool (N,).
    """
    counts = np.array(solid.shape[::-1])
    lo, spacing = np.asarray(lo, float), np.asarray(spacing, float)
    hi = lo + counts * spacing
    if target is not None:
        d = np.asarray(target, float)[None] - points
        length = np.linalg.norm(d, axis=1)
        d = d / np.maximum(length, 1e-12)[:, None]
    else:
        d = np.broadcast_to(np.asarray(direction, float), points.shape)
        length = np.full(len(points), np.inf)
    step = 0.5 * float(spacing.min())
    out = np.zeros(len(points), bool)
    alive = np.arange(len(points))
    t = START_VOXELS * float(spacing.max())
    while len(alive):
        p = points[alive] + t * d[alive]
        going = np.all((p >= lo) & (p < hi), axis=1) & (t < length[alive] - step)
        ijk = np.clip(np.floor((p - lo) / spacing).astype(int), 0, counts - 1)
        hit = going & solid[ijk[:, 2], ijk[:, 1], ijk[:, 0]]
        out[alive[hit]] = True
        alive = alive[going & ~hit]
        t += step
    return out


def node_points(shape, lo, spacing, index: np.ndarray) -> np.ndarray:
    """World positions (N, 3) of the nodes ``index`` (flat, [z, y, x] order) of a grid of
    ``shape`` with its low corner at ``lo`` and node spacing ``spacing`` (x, y, z)."""
    zyx = np.stack(np.unravel_index(index, shape), 1)
    return np.asarray(lo, float) + (zyx[:, ::-1] + 0.5) * np.asarray(spacing, float)


def unseen_empty(solid: np.ndarray, lo, spacing, cameras, intrinsics, lights) -> np.ndarray:
    """The empty nodes of ``solid`` hidden from every camera and shaded from every light.

    Parameters
    ----------
    cameras : sequence of numpy.ndarray
        Camera-to-world matrices (4, 4) of the training cameras, all with ``intrinsics``.
    lights : sequence of shadowcarve.elements.Light

    Returns
    -------
    numpy.ndarray
        bool, the shape of ``solid``.
    """
    from shadowcarve.cameras import in_image, project

    empty = np.flatnonzero(~solid.ravel())
    points = node_points(solid.shape, lo, spacing, empty)
    left = np.ones(len(points), bool)
    for light in lights:
        idx = np.flatnonzero(left)
        if light.type == "directional":
            dark = blocked(solid, lo, spacing, points[idx], direction=-np.asarray(light.direction))
        else:
            dark = blocked(solid, lo, spacing, points[idx], target=light.position)
        left[idx[~dark]] = False
    for c2w in cameras:
        idx = np.flatnonzero(left)
        if not len(idx):
            break
        seen = in_image(intrinsics, project(intrinsics, c2w, points[idx]))
        hidden = blocked(solid, lo, spacing, points[idx], target=c2w[:3, 3])
        left[idx[seen & ~hidden]] = False
    out = np.zeros(solid.size, bool)
    out[empty[left]] = True
    return out.reshape(solid.shape)


def run_row(run: Path) -> dict:
    """One run folder: the nodes filled and the numbers before and after."""
    import trimesh
    from scipy import ndimage

    from shadowcarve.backend import init

    init("cpu")
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.elements import Bounds
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.mesh import extract
    from shadowcarve.fitting.metrics import GroundTruth, geometry, inside_mesh
    from shadowcarve.model.grid import DensityGrid
    from shadowcarve.tomlfile import read_toml

    m = json.loads((run / "metrics.json").read_text())
    cfg = read_toml(run / "config.toml", ValueError)
    ds = load_dataset(Path(m["dataset"]))
    score = cfg.get("score", {})
    gt = GroundTruth(trimesh.load(ds.root / ds.gt_mesh_path, force="mesh"),
                     samples=int(score.get("surface_samples", 100_000)),
                     lattice_n=int(score.get("iou_lattice", 96)))
    bounds = Bounds.from_json(m["bounds"])
    with np.load(run / "density.npz") as data:
        res, factor = int(data["resolution"]), int(data["supersample"])
        raw, level = np.asarray(data["raw"]).reshape((res,) * 3), float(data["density_level"])
    sigma = DensityGrid(bounds, res, raw).marched(factor).sigma_numpy()
    solid = ndimage.binary_fill_holes(sigma >= level)
    lo = np.asarray(bounds.lo, float)
    spacing = (np.asarray(bounds.hi, float) - lo) / sigma.shape[0]
    frames = load_frames(ds, int(m["image_width"]), int(cfg["data"]["holdout_every"]),
                         int(cfg["data"]["views"]))
    cameras = [frames.cameras[c] for c in np.unique(frames.frame_camera[frames.train])]
    fill = unseen_empty(solid, lo, spacing, cameras, frames.intrinsics, ds.lights)
    filled = sigma.copy()
    filled[fill] = 2.0 * level
    pairs = int(m.get("smooth_pairs", 10))
    before = geometry(extract(sigma, bounds, level, smooth_pairs=pairs), gt).to_json()
    after = geometry(extract(filled, bounds, level, smooth_pairs=pairs), gt).to_json()
    index = np.flatnonzero(fill)
    inside = inside_mesh(gt.mesh, node_points(fill.shape, lo, spacing, index)) \
        if len(index) else None
    return {"run": run.name, "filled_nodes": int(fill.sum()),
            "filled_share_of_solid": float(fill.sum() / max(solid.sum(), 1)),
            "filled_inside_truth": float(np.mean(inside)) if inside is not None else None,
            "before": before, "after": after}


def table(rows: list[dict]) -> str:
    keys = ("volumetric_iou", "chamfer", "fscore")
    lines = ["| run | nodes filled (share of the solid) | inside the truth | "
             "IoU before / after | Chamfer before / after | F-score before / after |",
             "|---|---|---|---|---|---|"]

    def cells(before, after):
        return [f"{before[k]:.4f} / {after[k]:.4f}" if k == "chamfer" else
                f"{before[k]:.3f} / {after[k]:.3f}" for k in keys]

    for r in rows:
        inside = "—" if r["filled_inside_truth"] is None else f"{r['filled_inside_truth']:.2f}"
        lines.append("| " + " | ".join([r["run"], f"{r['filled_nodes']} "
                                        f"({r['filled_share_of_solid']:.3f})", inside,
                                        *cells(r["before"], r["after"])]) + " |")
    mean = {side: {k: float(np.mean([r[side][k] for r in rows])) for k in keys}
            for side in ("before", "after")}
    lines.append("| mean | | | " + " | ".join(cells(mean["before"], mean["after"])) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="run folders with a ground truth")
    parser.add_argument("--json", action="store_true", help="one JSON line per run")
    args = parser.parse_args(argv)
    rows = []
    for run in args.runs:
        rows.append(run_row(Path(run)))
        if args.json:
            print(json.dumps(rows[-1]), flush=True)
    if not args.json:
        print(table(rows))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
