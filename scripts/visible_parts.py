#!/usr/bin/env python3
"""How much of each part of a ground-truth object its shadow masks show.

    python scripts/visible_parts.py data/cone_and_box_l4 data/three_objects_l4

For a dataset with a ground-truth mesh, the mesh is split into its connected parts and
the exact shadow masks (``fitting/mesh_masks.py``: the rays ``synth`` casts, at the
dataset's own resolution) are made with every part and with each part left out. A part
whose removal changes few pixels per frame is one the masks hardly show: no method that
reads only these masks can be asked to recover it. The first line checks the premise:
the whole mesh reproduces the dataset's masks.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def visible_parts(root) -> dict:
    """Per part: volume and the pixels per frame its removal changes; and the whole mesh's
    disagreement with the dataset's masks."""
    import trimesh

    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.mesh_masks import frame_masks

    ds = load_dataset(root)
    if not ds.gt_mesh_path:
        raise SystemExit(f"{root}: the dataset has no ground-truth mesh")
    frames = load_frames(ds, ds.frames[0].intrinsics.w, 0)
    gt = trimesh.load(Path(ds.root) / ds.gt_mesh_path, force="mesh")
    parts = gt.split(only_watertight=False)
    every = np.arange(len(frames.frame_light))
    target = frames.full_masks.reshape(len(every), -1) > 0.5
    whole = frame_masks(gt, frames, every, ds.lights, ds.receivers)
    rows = []
    for k, part in enumerate(parts):
        rest = [q for j, q in enumerate(parts) if j != k]
        mesh = trimesh.util.concatenate(rest) if rest else trimesh.Trimesh()
        changed = frame_masks(mesh, frames, every, ds.lights, ds.receivers) != whole
        rows.append({"part": k, "volume": float(abs(part.volume)),
                     "bounds": part.bounds.round(3).tolist(),
                     "changed_px_per_frame": float(changed.sum(1).mean())})
    return {"dataset": str(root), "shadow_px_per_frame": float(target.sum(1).mean()),
            "mismatch_px_per_frame": float((whole != target).sum(1).mean()), "parts": rows}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("datasets", nargs="+", type=Path)
    args = parser.parse_args(argv)
    from shadowcarve.backend import init

    init("cpu")
    print("| dataset | part | share of volume | pixels per frame its removal changes "
          "| shadow pixels per frame | whole mesh vs masks (px per frame) |")
    print("|---|---|---|---|---|---|")
    for root in args.datasets:
        out = visible_parts(root)
        total = sum(p["volume"] for p in out["parts"]) or 1.0
        for p in out["parts"]:
            print(f"| {Path(root).name} | {p['part']} | {p['volume'] / total:.2f} "
                  f"| {p['changed_px_per_frame']:.1f} | {out['shadow_px_per_frame']:.1f} "
                  f"| {out['mismatch_px_per_frame']:.2f} |")


if __name__ == "__main__":
    main()
