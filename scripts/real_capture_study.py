#!/usr/bin/env python3
"""The real-capture path measured on synthetic photos, and robustness to a coarse light pose.

    python scripts/real_capture_study.py                 # about 10 min here
    python scripts/real_capture_study.py --preset quick  # faster, rougher

Part 1 (photos): ``scenes/bunny_photo.xml`` renders photos with dark patches on the
bunny, a checkered floor, ambient light and sensor noise. The bunny is fitted from
its exact masks, then from masks that ``shadowcarve import`` thresholds from the
photos alone (poses from the dataset, the light and the floor given), with the
exact dataset's bounds and with carved bounds.

Part 2 (light pose): the seed's setting (``data/bunny``, exact masks) fitted with
the light moved by 1, 2, 5 and 10 % of the scene size (the ground truth's
bounding-box diagonal) in two random directions, and with the light at the
camera nearest to it (as when a phone films beside the flashlight).

Every fit is its own ``shadowcarve fit`` process; results go to
``OUT/summary.json`` and a Markdown table on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

#: Scene and data paths are the repository's, whatever the working directory.
ROOT = Path(__file__).resolve().parent.parent

import numpy as np


def shadowcarve(*args: str) -> None:
    done = subprocess.run([sys.executable, "-m", "shadowcarve", *args], capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"shadowcarve {' '.join(args)} failed: {done.stderr.strip()}")


def fit(source: Path, run: Path, preset: str) -> dict:
    if not (run / "metrics.json").is_file():
        shadowcarve("fit", str(source), "--preset", preset, "--out", str(run))
    m = json.loads((run / "metrics.json").read_text())
    return {"volumetric_iou": m["fit"]["volumetric_iou"], "chamfer": m["fit"]["chamfer"],
            "fscore": m["fit"]["fscore"], "mask_iou": m["fit"]["mask_iou"],
            "carve_iou": m["carve"]["volumetric_iou"], "total_s": m["time"]["total_s"]}


def with_light(src: Path, dst: Path, position) -> Path:
    """A copy of dataset ``src`` (files linked) whose light is at ``position``."""
    dst.mkdir(parents=True, exist_ok=True)
    meta = json.loads((src / "transforms.json").read_text())
    meta["lights"][0]["position"] = [float(x) for x in position]
    for name in ("masks", "images", "depth", meta["gt_mesh_path"]):
        link = dst / name
        if not link.exists():
            link.symlink_to((src / name).resolve())
    (dst / "transforms.json").write_text(json.dumps(meta, indent=1))
    return dst


def mask_agreement(exact: Path, imported: Path) -> float:
    """Mean IoU of imported against exact masks (same frame order)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from shadowcarve.data.dataset import load_dataset

    a, b = load_dataset(exact), load_dataset(imported)
    scores = []
    for i in range(len(a.frames)):
        x, y = a.mask(i), b.mask(i)
        scores.append(np.count_nonzero(x & y) / max(np.count_nonzero(x | y), 1))
    return float(np.mean(scores))


def photos_part(out: Path, preset: str) -> dict:
    rows = {"exact masks": fit(Path("scenes/bunny_photo.xml"), out / "photo_exact", preset)}
    data = Path("data/bunny_photo")
    meta = json.loads((data / "transforms.json").read_text())
    light = [str(x) for x in meta["lights"][0]["position"]]
    common = ["--light", *light, "--floor", "0", "1", "0", "0",
              "--gt-mesh", str(data / meta["gt_mesh_path"])]
    bounds = [str(x) for x in meta["bounds"][0] + meta["bounds"][1]]
    for name, extra in (("imported, dataset bounds", ["--bounds", *bounds]),
                        ("imported, carved bounds", [])):
        target = out / "data" / name.replace(", ", "_").replace(" ", "_")
        if not (target / "transforms.json").is_file():
            shadowcarve("import", str(data), "--out", str(target), *common, *extra)
        rows[name] = fit(target, out / target.name, preset)
        rows[name]["mask_agreement"] = mask_agreement(data, target)
    # The COLMAP path: the same poses as a COLMAP model with sparse points like
    # COLMAP's (on the bunny, the floor, and far clutter); floor and bounds estimated.
    target = out / "data" / "imported_colmap"
    if not (target / "transforms.json").is_file():
        model = out / "data" / "colmap" / "sparse" / "0"
        write_model(data, model, data / meta["gt_mesh_path"])
        shadowcarve("import", str(model), "--images", str(data / "images"), "--out",
                    str(target), "--light", *light, "--gt-mesh", str(data / meta["gt_mesh_path"]))
    rows["imported via COLMAP, floor and bounds estimated"] = {
        **fit(target, out / target.name, preset), "mask_agreement": mask_agreement(data, target)}
    return rows


def write_model(data: Path, model: Path, gt_mesh: Path, seed: int = 0) -> None:
    """``data``'s poses as a COLMAP model with synthetic sparse points."""
    import trimesh

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from shadowcarve.data.capture import read_nerfstudio, write_colmap

    rng = np.random.default_rng(seed)
    poses = read_nerfstudio(data)
    surface = trimesh.load(gt_mesh, force="mesh").sample(800, seed=seed)
    r, a = 3.0 * np.sqrt(rng.random(1500)), rng.uniform(0, 2 * np.pi, 1500)
    floor = np.c_[r * np.cos(a), np.zeros(1500), r * np.sin(a)]
    clutter = rng.normal(size=(100, 3)) * 6.0 + [0.0, 3.0, 0.0]
    poses.points = np.r_[surface, floor, clutter] + rng.normal(0.0, 0.003, (2400, 3))
    write_colmap(poses, model)


def light_part(out: Path, preset: str, seed: int = 0) -> dict:
    data = Path("data/bunny")
    rows = {"exact light": fit(Path("scenes/bunny.xml"), out / "light_exact", preset)}
    meta = json.loads((data / "transforms.json").read_text())
    import trimesh

    gt = trimesh.load(data / meta["gt_mesh_path"], force="mesh")
    size = float(np.linalg.norm(gt.bounds[1] - gt.bounds[0]))
    light = np.array(meta["lights"][0]["position"])
    rng = np.random.default_rng(seed)
    for pct in (1, 2, 5, 10):
        for k in range(2):
            v = rng.normal(size=3)
            moved = light + pct / 100 * size * v / np.linalg.norm(v)
            name = f"moved {pct} % (direction {k + 1})"
            ds = with_light(data, out / "data" / f"light_{pct}pct_{k}", moved)
            rows[name] = {**fit(ds, out / f"light_{pct}pct_{k}", preset), "offset_pct": pct}
    cameras = np.array([f["transform_matrix"] for f in meta["frames"]])[:, :3, 3]
    nearest = cameras[np.argmin(np.linalg.norm(cameras - light, axis=1))]
    offset = 100 * float(np.linalg.norm(nearest - light)) / size
    ds = with_light(data, out / "data" / "light_at_camera", nearest)
    rows["at the nearest camera"] = {**fit(ds, out / "light_at_camera", preset),
                                     "offset_pct": offset}
    return rows


def table(rows: dict) -> str:
    lines = ["| run | volumetric IoU | Chamfer | F-score | held-out mask IoU | carve IoU | extra |",
             "|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        extra = ", ".join(f"{k} {r[k]:.3g}" for k in ("offset_pct", "mask_agreement") if k in r)
        lines.append(f"| {name} | {r['volumetric_iou']:.3f} | {r['chamfer']:.4f} | "
                     f"{r['fscore']:.3f} | {r['mask_iou']:.3f} | {r['carve_iou']:.3f} | {extra} |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="default")
    parser.add_argument("--out", default=str(ROOT / "runs" / "real_capture"))
    parser.add_argument("--part", choices=("photos", "light", "both"), default="both")
    args = parser.parse_args()
    if getattr(args, "out", None):
        args.out = str(Path(args.out).resolve())
    os.chdir(ROOT)
    out = Path(args.out)
    summary = {}
    if args.part in ("photos", "both"):
        summary["photos"] = photos_part(out, args.preset)
        print(table(summary["photos"]), end="\n\n", flush=True)
    if args.part in ("light", "both"):
        summary["light"] = light_part(out, args.preset)
        print(table(summary["light"]), flush=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
