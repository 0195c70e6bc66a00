#!/usr/bin/env python3
"""How a fit's time and memory grow with grid resolution, views and image size.

    python scripts/scaling.py                         # all three axes
    python scripts/scaling.py --axis grid --values 32 64 128
    python scripts/scaling.py --json                  # one JSON line per point
    python scripts/scaling.py --axis grid --sparse always --out runs/scaling_sparse.jsonl
    python scripts/scaling.py --axis grid --values 256 --scene bunny_lights8 --supersample 1
    python scripts/scaling.py --axis grid --values 48 96 144 192 --sparse always --start fitted

Each point runs in its own process (its peak memory is its own): it loads a bunny
dataset (``--scene``: another bundled scene at its own views and size), carves the
hull (48^3), and runs one fit stage at the point's grid resolution for a few steps,
the grid marched ``--supersample`` times finer (2, one light's default). The stage
starts opaque inside the hull (``--start hull``) or, as a finer stage of a
coarse-to-fine fit does, from a fitted grid upsampled to the point's resolution
(``--start fitted``: the last checkpoint of ``shadowcarve fit scenes/SCENE.xml``,
fitted once into ``runs/scaling/fitted-SCENE``, or ``--checkpoint``). It reports
the set-up time (reading the masks, the signed-distance targets, carving), the median
time of a step after each light's first (which compile the kernels), and the peak resident
memory. Views and image sizes other than the bundled 100 x 128 px are synthesised into
``runs/scaling/data`` first. A line ``time ~ size^k`` is fitted in log-log to each
axis; the results go to ``docs/scaling.jsonl`` and a table on stdout.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
AXES = {"grid": [32, 64, 96, 128], "views": [25, 50, 100, 200, 400],
        "image": [32, 64, 128, 256, 512]}
#: What the other axes are held at.
BASE = {"grid": 32, "views": 100, "image": 128}

POINT = r"""
import json, resource, sys, time
import numpy as np
from shadowcarve.backend import init
init("cpu")
from shadowcarve.data.dataset import load_dataset
from shadowcarve.fitting.carve import carve
from shadowcarve.fitting.config import DataConfig, FitConfig, ModelConfig, Stage
from shadowcarve.fitting.frames import load_frames
from shadowcarve.fitting.trainer import Trainer
root, res, steps, image = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
sparse, supersample, checkpoint = sys.argv[5], int(sys.argv[6]), sys.argv[7]
t0 = time.perf_counter()
ds = load_dataset(root)
frames = load_frames(ds, image, 10)
stage = Stage(res, 1.0, steps, 0.1)
cfg = FitConfig(data=DataConfig(image_size=image), stages=(stage,),
                model=ModelConfig(sparse=sparse, supersample=supersample))
frames.targets(stage.sigma_px)  # what a stage computes first
hull = carve(frames, ds.lights, ds.receivers, ds.bounds, 48, 20)
setup = time.perf_counter() - t0
trainer = Trainer(frames, ds.lights, ds.receivers, ds.bounds, cfg, hull)
if checkpoint:  # run_stage upsamples it to the stage's grid, as a finer stage does
    from shadowcarve.fitting.optim import Adam
    from shadowcarve.model.grid import DensityGrid
    saved = np.load(checkpoint)
    r0 = int(saved["res"])
    trainer.grid = DensityGrid(ds.bounds, r0, np.asarray(saved["raw"]).reshape((r0,) * 3))
    trainer.adam = Adam(r0**3, cfg.optim.beta1, cfg.optim.beta2)
trainer.run_stage(0)
t = np.diff([0.0] + [r["time"] for r in trainer.history.steps])
warm = t[len(trainer.train_lights):]  # each light's first step compiles its kernels
print(json.dumps({"setup_s": setup, "first_step_s": float(t[0]),
                  "occupied": trainer.occupied_share,
                  "step_s": float(np.median(warm if len(warm) else t)),
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def dataset(views: int, image: int) -> Path:
    """The bunny at ``views`` cameras and ``image`` px (synthesised once)."""
    if (views, image) == (BASE["views"], BASE["image"]):
        folder = REPO / "data" / "bunny"
        if not (folder / "transforms.json").is_file():
            subprocess.run([sys.executable, "-m", "shadowcarve", "synth", "scenes/bunny.xml"],
                           check=True, cwd=REPO, capture_output=True)
        return folder
    folder = REPO / "runs" / "scaling" / "data" / f"bunny_v{views}_s{image}"
    if not (folder / "transforms.json").is_file():
        subprocess.run([sys.executable, "-m", "shadowcarve", "synth", "scenes/bunny.xml",
                        "--views", str(views), "--resolution", str(image), "--out", str(folder)],
                       check=True, cwd=REPO, capture_output=True)
    return folder


def scene_dataset(name: str) -> Path:
    """A bundled scene's dataset as ``synth`` writes it (synthesised once)."""
    folder = REPO / "data" / name
    if not (folder / "transforms.json").is_file():
        subprocess.run([sys.executable, "-m", "shadowcarve", "synth", f"scenes/{name}.xml"],
                       check=True, cwd=REPO, capture_output=True)
    return folder


def fitted_checkpoint(scene: str) -> Path:
    """The last checkpoint of the default fit of ``scene`` (fitted once)."""
    run = REPO / "runs" / "scaling" / f"fitted-{scene}"
    if not (run / "checkpoint.npz").is_file():
        scene_dataset(scene)
        subprocess.run([sys.executable, "-m", "shadowcarve", "fit", f"scenes/{scene}.xml",
                        "--out", str(run), "--no-renders"],
                       check=True, cwd=REPO, capture_output=True)
    return run / "checkpoint.npz"


def measure(axis: str, value: int, steps: int, sparse: str = "auto", scene: str = "bunny",
            supersample: int = 2, start: str = "hull", checkpoint: str = "") -> dict:
    point = {**BASE, axis: value}
    if scene == "bunny":
        root = dataset(point["views"], point["image"])
    elif axis == "grid":
        root = scene_dataset(scene)
    else:
        raise SystemExit("--scene other than bunny: only the grid axis")
    if start == "fitted" and not checkpoint:
        checkpoint = str(fitted_checkpoint(scene))
    began = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", POINT, str(root), str(point["grid"]),
                           str(steps), str(point["image"]), sparse, str(supersample),
                           checkpoint],
                          capture_output=True, text=True, cwd=REPO, check=False)
    if done.returncode != 0:
        return {"axis": axis, **point, "error": done.stderr.strip().splitlines()[-1:]}
    out = json.loads(done.stdout.strip().splitlines()[-1])
    return {"axis": axis, **point, "scene": scene, "supersample": supersample,
            "sparse": sparse, "start": start, **out,
            "process_s": time.perf_counter() - began}


def exponent(rows: list[dict], axis: str, key: str) -> float | None:
    pts = [(r[axis], r[key]) for r in rows if r.get("axis") == axis and key in r]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--axis", choices=sorted(AXES), nargs="+", default=sorted(AXES))
    parser.add_argument("--values", type=int, nargs="+", help="points of a single --axis")
    parser.add_argument("--steps", type=int, default=5, help="fit steps per point")
    parser.add_argument("--json", action="store_true", help="print one JSON line per point")
    parser.add_argument("--sparse", default="auto", choices=("auto", "always", "never"),
                        help="the fit's model.sparse (auto: sparse where it pays)")
    parser.add_argument("--scene", default="bunny",
                        help="a bundled scene (scenes/NAME.xml); other than the bunny, "
                             "grid axis only")
    parser.add_argument("--supersample", type=int, default=2,
                        help="marched nodes per fit node along an axis (model.supersample)")
    parser.add_argument("--start", default="hull", choices=("hull", "fitted"),
                        help="the stage's start: opaque inside the carved hull, or the "
                             "scene's default fit upsampled to the point's grid")
    parser.add_argument("--checkpoint", default="",
                        help="with --start fitted: a checkpoint.npz of a fit of the same "
                             "dataset to start from instead")
    parser.add_argument("--out", default=str(REPO / "docs" / "scaling.jsonl"))
    args = parser.parse_args()
    rows = []
    for axis in args.axis:
        for value in (args.values if args.values else AXES[axis]):
            rows.append(measure(axis, value, args.steps, args.sparse, args.scene,
                                args.supersample, args.start, args.checkpoint))
            print(json.dumps(rows[-1]) if args.json else rows[-1], file=sys.stderr, flush=True)
    Path(args.out).write_text("".join(json.dumps(r) + "\n" for r in rows))
    print("| axis | grid | views | image px | set-up s | step s | peak MB |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['axis']} | {r['grid']} | {r['views']} | {r['image']} | failed: "
                  f"{r['error']} | | |")
            continue
        print(f"| {r['axis']} | {r['grid']} | {r['views']} | {r['image']} | {r['setup_s']:.1f} | "
              f"{r['step_s']:.3f} | {r['peak_mb']:.0f} |")
    for axis in args.axis:
        parts = [f"{key} ~ {axis}^{k:.2f}" for key in ("setup_s", "step_s", "peak_mb")
                 if (k := exponent(rows, axis, key)) is not None]
        print(f"\n{axis}: " + ", ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
