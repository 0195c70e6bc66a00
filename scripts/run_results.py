#!/usr/bin/env python3
"""Fit every bundled scene with one preset and tabulate fit vs. carving baseline.

    python scripts/run_results.py                       # default preset, all scenes
    python scripts/run_results.py --preset quick --scenes bunny cuboid
    python scripts/run_results.py --config my.toml --out runs/results-my

Each scene runs as ``shadowcarve fit scenes/NAME.xml --out runs/results-PRESET/NAME``
in its own process (so wall time and peak memory are its own); the table is
printed as Markdown and the raw metrics are written to
``runs/results-PRESET/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

#: Scene and data paths are the repository's, whatever the working directory.
ROOT = Path(__file__).resolve().parent.parent

SCENES = ["bunny", "bunny_lights8", "cuboid", "chair", "vase", "eccv", "bunny_onecam",
          "bunny_sun", "bunny_photo", "torus"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="default")
    parser.add_argument("--scenes", nargs="+", default=SCENES)
    parser.add_argument("--out", default=None, help="folder of the runs (default runs/results-PRESET)")
    parser.add_argument("--config", default=None, help="a TOML file passed to every fit (--config)")
    args = parser.parse_args()
    if getattr(args, "out", None):
        args.out = str(Path(args.out).resolve())
    if getattr(args, "config", None):
        args.config = str(Path(args.config).resolve())
    os.chdir(ROOT)
    out = Path(args.out or f"runs/results-{args.preset}")
    summary = {}
    missing = [n for n in args.scenes if not (ROOT / "scenes" / f"{n}.xml").is_file()]
    if missing:
        print(f"run_results.py: no scene scenes/{missing[0]}.xml", file=sys.stderr)
        return 2
    for name in args.scenes:
        run = out / name
        start = time.perf_counter()
        command = [sys.executable, "-m", "shadowcarve", "fit", f"scenes/{name}.xml",
                   "--preset", args.preset, "--out", str(run)]
        if args.config:
            command += ["--config", args.config]
        done = subprocess.run(command, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            print(f"{name}: failed: {done.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
            continue
        metrics = json.loads((run / "metrics.json").read_text())
        metrics["process_s"] = time.perf_counter() - start
        summary[name] = metrics
        print(f"{name}: done in {metrics['time']['total_s']:.0f} s", file=sys.stderr, flush=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(table(summary))
    return 0


def table(summary: dict) -> str:
    head = ("| scene | IoU fit / carve | Chamfer fit / carve | F-score fit / carve "
            "| held-out mask IoU fit / carve | mesh's mask IoU | fit time (s) | peak MB |")
    rows = [head, "|---|---|---|---|---|---|---|---|"]
    for name, m in summary.items():
        f, c = m.get("fit", {}), m["carve"]

        def pair(key, fmt="{:.3f}", f=f, c=c):
            if key not in c:
                return "—"
            return f"{fmt.format(f[key]) if key in f else '—'} / {fmt.format(c[key])}"

        mesh_iou = f"{f['mesh_mask_iou']:.3f}" if "mesh_mask_iou" in f else "—"
        rows.append(f"| {name} | {pair('volumetric_iou')} | {pair('chamfer', '{:.4f}')} | "
                    f"{pair('fscore')} | {pair('mask_iou')} | {mesh_iou} | {m['time']['total_s']:.0f} | "
                    f"{m['peak_memory_mb']:.0f} |")
    return "\n".join(rows)


if __name__ == "__main__":
    sys.exit(main())
