#!/usr/bin/env python3
"""Fit every bundled scene with one preset and tabulate fit vs. carving baseline.

    python scripts/run_results.py                       # default preset, all scenes
    python scripts/run_results.py --preset quick --scenes bunny cuboid
    python scripts/run_results.py --config my.toml --out runs/results-my

Each scene runs as ``shadowcarve fit scenes/NAME.xml --out runs/results-PRESET/NAME``
in its own process (so wall time and peak memory are its own); the table is
printed as Markdown and the raw metrics are written to
``runs/results-PRESET/summary.json``. A scene whose run folder already holds a
finished fit made with the same preset and config is not fitted again, so an
interrupted run resumes where it stopped. ``--ray auto`` (or a cluster's address)
runs the fits as Ray tasks (``shadowcarve.sweep``).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
from pathlib import Path

#: Scene and data paths are the repository's, whatever the working directory.
ROOT = Path(__file__).resolve().parent.parent

from shadowcarve.errors import ShadowcarveError  # noqa: E402
from shadowcarve.sweep import add_ray_argument, fit_in_process, run_jobs  # noqa: E402

SCENES = ["bunny", "bunny_lights8", "cuboid", "chair", "vase", "eccv", "bunny_onecam",
          "bunny_sun", "bunny_photo", "torus"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="default")
    parser.add_argument("--scenes", nargs="+", default=SCENES)
    parser.add_argument("--out", default=None, help="folder of the runs (default runs/results-PRESET)")
    parser.add_argument("--config", default=None, help="a TOML file passed to every fit (--config)")
    add_ray_argument(parser)
    args = parser.parse_args()
    if getattr(args, "out", None):
        args.out = str(Path(args.out).resolve())
    if getattr(args, "config", None):
        args.config = str(Path(args.config).resolve())
    os.chdir(ROOT)
    out = Path(args.out or f"runs/results-{args.preset}").resolve()
    missing = [n for n in args.scenes if not (ROOT / "scenes" / f"{n}.xml").is_file()]
    if missing:
        print(f"run_results.py: no scene scenes/{missing[0]}.xml", file=sys.stderr)
        return 2
    job = functools.partial(run_scene, preset=args.preset, out=out, config=args.config)
    found = {}
    try:
        for name, metrics in run_jobs(job, args.scenes, args.ray, args.ray_cpus):
            if metrics is not None:
                found[name] = metrics
                print(f"{name}: done in {metrics['time']['total_s']:.0f} s", file=sys.stderr,
                      flush=True)
    except ShadowcarveError as exc:
        print(f"run_results.py: {exc}", file=sys.stderr)
        return 2
    summary = {name: found[name] for name in args.scenes if name in found}
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(table(summary))
    return 0 if len(summary) == len(args.scenes) else 1


def run_scene(name: str, preset: str, out: Path, config: str | None) -> dict | None:
    """Fit ``scenes/NAME.xml`` into ``out/NAME`` (or read the finished run made the same way)."""
    argv = [f"scenes/{name}.xml", "--preset", preset] + (["--config", config] if config else [])
    want = {"preset": preset, "config": Path(config).read_text() if config else None}
    return fit_in_process(argv, out / name, want, ROOT)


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
