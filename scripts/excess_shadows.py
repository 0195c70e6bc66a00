#!/usr/bin/env python3
"""Whether any mask could ask a fit's excess material to go: by its shadow or its outline.

    python scripts/excess_shadows.py runs/validation-default/*_l1

For every run folder with a ground truth, the points of the scoring lattice (96³ over the
truth's box + 10 %) that the fit's mesh holds and the truth does not are its excess. Each
excess point is put in the first class that fits it:

- **outlined**: the truth shadows it from every light, and a camera sees the fit's surface
  in front of it dark (in the truth's shadow from every light) where that camera's ray, in
  the truth, reaches lit floor: the mask shows lit floor where the fit shows a dark
  surface, so the masks ask it to go;
- **in shadow**: the truth shadows it from every light and no camera outlines it so: it is
  dark like the shadow around it;
- **seen**: for some light it is lit, and the floor point its shadow falls on is lit in
  the truth and seen by a camera whose ray to it misses both the truth and the fit: that
  camera's mask shows lit floor where the fit casts shadow, so the masks ask it to go;
- **in the truth's shadow**: its shadow falls where the truth's own shadow is, for every
  light that lights it;
- **hidden**: its shadow falls on floor that no camera sees past the truth and the fit
  (behind or under the fit's own material, or outside every view).

Prints a markdown table, one row per run and a mean row (each class as a share of the
excess; the excess as a share of the truth's volume). Rays are Mitsuba's, against the
meshes; the floor is the dataset's first receiver, as an infinite plane.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CLASSES = ("outlined", "in shadow", "seen", "in the truth's shadow", "hidden")


def blocked(scene, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether the segment from each ``a`` to ``b`` ((N, 3) each) meets ``scene``, its
    ends trimmed by 1e-3 so that neither end point's own surface counts."""
    import mitsuba as mi

    if len(a) == 0:
        return np.zeros(0, bool)
    d = b - a
    length = np.linalg.norm(d, axis=1)
    d = d / length[:, None]
    start = (a + 1e-3 * d).T.astype(np.float32)
    ray = mi.Ray3f(mi.Point3f(*start), mi.Vector3f(*d.T.astype(np.float32)))
    ray.maxt = mi.Float((length - 2e-3).astype(np.float32))
    return np.array(scene.ray_test(ray), bool)


def first_hit(scene, eye: np.ndarray, points: np.ndarray):
    """Where the rays from ``eye`` (3,) toward ``points`` (N, 3) first meet ``scene``: the
    points (N, 3), whether they met it (N,), and the unit directions (N, 3)."""
    import mitsuba as mi

    d = points - eye
    d /= np.linalg.norm(d, axis=1)[:, None]
    o = np.broadcast_to(eye, d.shape)
    ray = mi.Ray3f(mi.Point3f(*o.T.astype(np.float32)), mi.Vector3f(*d.T.astype(np.float32)))
    t = np.array(scene.ray_intersect(ray).t)
    return eye + np.where(np.isfinite(t), t, 0.0)[:, None] * d, np.isfinite(t), d


def outlined(points, truth, fit, lights, cameras, intr, floor) -> np.ndarray:
    """Which ``points`` (in the truth's shadow from every light) some camera sees behind a
    dark surface of the fit where, in the truth, its ray reaches lit floor (class
    "outlined" of the module's docstring)."""
    from shadowcarve.cameras import in_image, project
    from shadowcarve.model.rays import receiver_distance

    def dark(x):
        out = np.ones(len(x), bool)
        for pos in lights:
            out &= blocked(truth, x, np.broadcast_to(pos, x.shape))
        return out

    done = np.zeros(len(points), bool)
    for c2w in cameras:
        idx = np.flatnonzero(~done)
        uv = project(intr, c2w, points[idx])
        idx = idx[in_image(intr, uv)]
        if not len(idx):
            continue
        eye = c2w[:3, 3]
        front, met, d = first_hit(fit, eye, points[idx])
        t = receiver_distance(np.broadcast_to(eye, d.shape), d, [floor], bounded=False)
        ground = eye + np.where(np.isfinite(t), t, 0.0)[:, None] * d
        floor_seen = np.isfinite(t) & ~blocked(truth, np.broadcast_to(eye, ground.shape), ground)
        floor_lit = ~dark(ground)
        done[idx[met & floor_seen & floor_lit & dark(front)]] = True
    return done


def classify(run: Path) -> dict:
    """The share of ``run``'s excess in each of :data:`CLASSES`, and the excess's volume
    as a share of the truth's."""
    import mitsuba as mi
    import trimesh

    from shadowcarve.cameras import in_image, project
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.metrics import GroundTruth, inside_lattice
    from shadowcarve.model.rays import receiver_distance

    ds = load_dataset(Path(json.loads((run / "metrics.json").read_text())["dataset"]))
    truth_path = str(ds.root / ds.gt_mesh_path)
    truth = mi.load_dict({"type": "scene", "t": {"type": "ply", "filename": truth_path}})
    both = mi.load_dict({"type": "scene", "t": {"type": "ply", "filename": truth_path},
                         "f": {"type": "ply", "filename": str(run / "mesh.ply")}})
    gt = GroundTruth(trimesh.load(truth_path, force="mesh"))
    lattice = np.stack(np.meshgrid(*gt.axes, indexing="ij"), -1).reshape(-1, 3)
    fit = inside_lattice(trimesh.load(run / "mesh.ply", force="mesh"), gt.axes).reshape(-1)
    inside = gt.inside.reshape(-1)
    points = lattice[fit & ~inside]
    floor = ds.receivers[0]
    cameras = {f.camera_index: np.asarray(f.c2w, float) for f in ds.frames}
    intr = ds.frames[0].intrinsics
    lights = [np.asarray(light.position, float) for light in ds.lights]
    lit_any = np.zeros(len(points), bool)
    seen = np.zeros(len(points), bool)
    shadowed_floor = np.ones(len(points), bool)  # in the truth's shadow for every lighting light
    for pos in lights:
        lit = ~blocked(truth, points, np.broadcast_to(pos, points.shape))
        lit_any |= lit
        reach = np.linalg.norm(points - pos, axis=1)
        u = (points - pos) / np.maximum(reach, 1e-12)[:, None]
        t = receiver_distance(np.broadcast_to(pos, u.shape), u, [floor], bounded=False)
        falls = lit & np.isfinite(t) & (t > reach)  # the shadow reaches the floor beyond it
        spot = pos + np.where(np.isfinite(t), t, 0.0)[:, None] * u
        dark = np.zeros(len(points), bool)
        idx = np.flatnonzero(falls)
        dark[idx] = blocked(truth, spot[idx], np.broadcast_to(pos, (len(idx), 3)))
        shadowed_floor &= ~lit | dark
        for c2w in cameras.values():
            idx = np.flatnonzero(falls & ~dark & ~seen & in_image(intr, project(intr, c2w, spot)))
            if len(idx):
                eye = np.broadcast_to(c2w[:3, 3], (len(idx), 3))
                seen[idx[~blocked(both, eye, spot[idx])]] = True
    fit_only = mi.load_dict({"type": "scene",
                             "f": {"type": "ply", "filename": str(run / "mesh.ply")}})
    shadowed = np.flatnonzero(~lit_any)
    edge = np.zeros(len(points), bool)
    edge[shadowed] = outlined(points[shadowed], truth, fit_only, lights, cameras.values(), intr,
                              floor)
    n = max(len(points), 1)
    shares = {"outlined": float(np.sum(edge) / n),
              "in shadow": float(np.sum(~lit_any & ~edge) / n),
              "seen": float(np.sum(lit_any & seen) / n),
              "in the truth's shadow": float(np.sum(lit_any & ~seen & shadowed_floor) / n)}
    shares["hidden"] = 1.0 - sum(shares.values()) if len(points) else 0.0
    return {"excess": len(points) / max(int(inside.sum()), 1), **shares}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from shadowcarve.backend import init

    init()
    rows = []
    print("| run | excess / truth | " + " | ".join(CLASSES) + " |")
    print("|---|---|" + "---|" * len(CLASSES))
    for run in args.runs:
        row = classify(run)
        rows.append(row)
        print(f"| {run.name} | {row['excess']:.2f} | "
              + " | ".join(f"{row[c]:.2f}" for c in CLASSES) + " |", flush=True)
    mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    print(f"| mean | {mean['excess']:.2f} | " + " | ".join(f"{mean[c]:.2f}" for c in CLASSES)
          + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
