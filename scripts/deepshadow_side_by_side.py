"""Run DeepShadow's public ``train.py`` on one of its scenes and score its depth maps as
shadowcarve scores its own (``fitting/view_metrics.py``), side by side.

DeepShadow's code is run unmodified, in its own interpreter (one with torch, kornia and
OpenCV: ``--python``), from a copy in ``OUT/code``. A ``sitecustomize`` put on its path
stands in for three things: its TensorBoard writer (which here records the scalars and
the normalised predicted depth it logs every 50 epochs, with the wall time, into
``OUT/log.jsonl`` and ``OUT/depth_EPOCH.npy``), ``torchvision.utils.make_grid`` (only
used for a logged picture; the PyPI torchvision wheel does not load beside a CPU-only
torch) and ``StepLR``'s removed ``verbose`` argument. Its predicted depth is recovered
inside the silhouette from the logged normalised map and the logged minimum and maximum.

    python scripts/deepshadow_side_by_side.py --python /path/to/python --object cactus \
        --dataset data/ds_cactus --minutes 30 --out runs/deepshadow_cactus

``--dataset`` is the scene imported by ``shadowcarve import --format deepshadow``; its
ground truth is what both methods are scored against. The table (markdown) goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SITECUSTOMIZE = '''
import json, os, sys, time, types
import numpy as np
import torch.optim.lr_scheduler as _sched

_OUT = os.environ["SIDE_BY_SIDE_OUT"]
_START = time.time()


class _StepLR(_sched.StepLR):
    def __init__(self, *args, verbose=None, **kwargs):
        super().__init__(*args, **kwargs)


_sched.StepLR = _StepLR


class SummaryWriter:
    def __init__(self, *args, **kwargs):
        self.log = open(os.path.join(_OUT, "log.jsonl"), "a")

    def add_scalar(self, tag, value, step):
        self.log.write(json.dumps({"tag": tag, "value": float(value), "epoch": int(step),
                                   "wall_s": time.time() - _START}) + "\\n")
        self.log.flush()

    def add_image(self, tag, image, step):
        if tag in ("depth pred normed", "depth_GT normed"):
            name = "depth" if tag.startswith("depth pred") else "gt_normed"
            np.save(os.path.join(_OUT, f"{name}_{int(step)}.npy"), np.asarray(image)[0])


_tb = types.ModuleType("torch.utils.tensorboard")
_tb.SummaryWriter = SummaryWriter
sys.modules["torch.utils.tensorboard"] = _tb

_tv = types.ModuleType("torchvision")
_tv.utils = types.ModuleType("torchvision.utils")


def _make_grid(tensors):
    import torch
    return torch.cat([t.float() for t in tensors], dim=-1)


_tv.utils.make_grid = _make_grid
sys.modules["torchvision"] = _tv
sys.modules["torchvision.utils"] = _tv.utils
'''


def run_peer(args, out: Path) -> float:
    """Run DeepShadow's training in ``out/code``; returns its wall time in seconds."""
    code, shim = out / "code", out / "shim"
    if code.exists():
        shutil.rmtree(code)
    shutil.copytree(args.peer, code)
    shim.mkdir(parents=True, exist_ok=True)
    (shim / "sitecustomize.py").write_text(SITECUSTOMIZE)
    (out / "log.jsonl").unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=str(shim), SIDE_BY_SIDE_OUT=str(out))
    cmd = [args.python, "-u", "train.py", "--object", args.object, "--dev", "cpu",
           "--data_path", str(Path(args.data).resolve()), "--save_dir", str(out / "models"),
           "--epochs", str(args.epochs)]
    start = time.perf_counter()
    with open(out / "train.log", "w") as log:
        proc = subprocess.Popen(cmd, cwd=code, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            if proc.wait(timeout=args.minutes * 60 if args.minutes else None):
                raise SystemExit(f"DeepShadow failed: see {out / 'train.log'}")
        except subprocess.TimeoutExpired:
            proc.terminate()
            proc.wait()
            print(f"stopped after {args.minutes} min", file=sys.stderr)
    return time.perf_counter() - start


def oriented(image: np.ndarray, reference: np.ndarray):
    """The transpose/flip of ``image`` that best matches ``reference`` (same shape)."""
    candidates = {"as is": lambda a: a, "transposed": lambda a: a.T,
                  "flipped up-down": np.flipud, "flipped left-right": np.fliplr}
    errors = {name: float(np.mean(np.abs(f(image) - reference))) for name, f in candidates.items()
              if f(image).shape == reference.shape}
    best = min(errors, key=errors.get)
    return candidates[best], best, errors[best]


def score(out: Path, dataset: Path) -> list[dict]:
    """View errors of every logged DeepShadow depth map against the dataset's truth."""
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.view_metrics import view_errors, view_truth

    ds = load_dataset(dataset)
    z_gt, sil = view_truth(ds)
    intr = ds.frames[ds.view_gt.get("camera_frame", 0)].intrinsics
    records = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    by_epoch: dict[int, dict] = {}
    for r in records:
        by_epoch.setdefault(r["epoch"], {})[r["tag"]] = r["value"]
        by_epoch[r["epoch"]]["wall_s"] = r["wall_s"]
    gt_span = z_gt.max() - z_gt.min()
    rows = []
    for epoch in sorted(by_epoch):
        path = out / f"depth_{epoch}.npy"
        tags = by_epoch[epoch]
        if not path.is_file() or "Model/max_depth_value" not in tags:
            continue
        lo, hi = tags["Model/min_depth_value"], tags["Model/max_depth_value"]
        normed_gt = np.load(out / f"gt_normed_{epoch}.npy")
        turn, how, err = oriented(normed_gt, (z_gt - z_gt.min()) / gt_span)
        z = turn(np.load(path)) * (hi - lo) + lo
        z = np.where(sil, z, z_gt)  # only the silhouette is scored; this keeps normals finite
        rows.append({"epoch": epoch, "wall_s": tags["wall_s"], "orientation": how,
                     "orientation_error": err,
                     "own_normal_error_deg": tags.get("normals mean angle error"),
                     **view_errors(z, z_gt, sil, intr)})
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python", required=True, help="interpreter with torch, kornia, cv2")
    parser.add_argument("--peer", default=str(ROOT.parent / "shared/peers/deep_shadow"),
                        help="DeepShadow's code")
    parser.add_argument("--data", default=str(ROOT.parent / "shared/data/deepshadow"),
                        help="folder holding the scene as DeepShadow publishes it")
    parser.add_argument("--object", default="cactus")
    parser.add_argument("--dataset", required=True, help="the same scene, imported")
    parser.add_argument("--epochs", type=int, default=1300, help="DeepShadow's own default: 1300")
    parser.add_argument("--minutes", type=float, default=None,
                        help="stop the training after this long (its logged epochs are scored)")
    parser.add_argument("--out", required=True)
    parser.add_argument("--score-only", action="store_true", help="score a finished run")
    args = parser.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    if not args.score_only:
        wall = run_peer(args, out)
        print(f"DeepShadow, {args.epochs} epochs: {wall:.0f} s", file=sys.stderr)
    rows = score(out, Path(args.dataset))
    (out / "scores.json").write_text(json.dumps(rows, indent=1))
    print("| epoch | time (s) | depth error | normal error (depth-map normals) | "
          "normal error (its own log) |")
    print("|---|---|---|---|---|")
    for r in rows:
        own = r["own_normal_error_deg"]
        print(f"| {r['epoch']} | {r['wall_s']:.0f} | {r['depth_error']:.3f} | "
              f"{r['normal_error_deg']:.1f}° | {'' if own is None else f'{own:.1f}°'} |")
    if rows:
        print(f"(depth maps {rows[-1]['orientation']}; normalised truth matched to "
              f"{rows[-1]['orientation_error']:.4f})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
