#!/usr/bin/env python3
"""Fit the validation suite's shapes as DeepShadow's setting and tabulate it.

    python scripts/validate_overhead.py                       # default preset, 10 shapes, 4 reliefs
    python scripts/validate_overhead.py --only cone cup --write FILE.md
    python scripts/validate_overhead.py -- --method fit        # the density fit instead

Each shape of ``shadowcarve.scene.suite`` is seen by one camera straight down under
20 point lights (``scene.overhead.write_overhead_scene``), and so is each of a few reliefs that fill
the view and continue beyond it, with no floor (``scene.overhead.write_relief_scene``); each is
synthesised and fitted as
``shadowcarve fit DATASET --preset P --out runs/overhead-P/NAME`` in its own process; the
table has the view metrics against the shape's own depth from that camera (depth error
over its depth range and normal error inside its silhouette, as on DeepShadow's data,
docs/peers.md) beside the flat floor's and carving's, and the volumetric numbers. An entry
whose run folder already has a ``metrics.json`` made the same way is not fitted again.
"""

from __future__ import annotations

import argparse
import functools
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from shadowcarve.scene.overhead import write_overhead_scene, write_relief_scene  # noqa: E402
from shadowcarve.scene.suite import suite  # noqa: E402
from shadowcarve.sweep import add_ray_argument, fit_in_process, run_jobs  # noqa: E402

#: Shapes fitted by default: one or two of each category, each with a top the camera sees.
SHAPES = ("stool", "table", "flat_ring", "nut", "bowl", "l_shape", "three_objects", "plate",
          "tower", "cone")


@dataclass(frozen=True)
class Relief:
    """A relief entry (``scene.overhead.relief_mesh``)."""

    seed: int

    @property
    def shape(self) -> str:
        return f"relief_{self.seed}"


def run_entry(entry, preset: str, out: Path, extra: list[str]) -> dict | None:
    """Write, synthesise and fit one entry (or read its finished run)."""
    scenes = ROOT / "data" / "overhead" / "scenes"
    scene = write_relief_scene(entry.seed, scenes) if isinstance(entry, Relief) else \
        write_overhead_scene(entry, scenes)
    data = ROOT / "data" / "overhead" / scene.stem
    if not (data / "transforms.json").is_file():
        subprocess.run([sys.executable, "-m", "shadowcarve", "synth", str(scene), "--out",
                        str(data)], check=True, cwd=ROOT, capture_output=True)
    return fit_in_process([str(data), "--preset", preset, *extra], out / scene.stem,
                          {"preset": preset, "extra": extra}, ROOT)


def _f(value, digits=3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _method(metrics: dict) -> str:
    """What a run kept, with each candidate's held-out mask IoU where ``auto`` fitted two."""
    choice = metrics.get("method_choice")
    if not choice:
        return metrics["method"]
    scores = ", ".join(f"{m} {_f(c.get('mask_iou'))}" for m, c in choice["candidates"].items())
    return f"{choice['kept']} ({scores})"


def rows_table(rows) -> str:
    """Markdown: one row per entry, then the mean and the worst."""
    out = ["| scene | method | depth error fit / carve / flat | normal error (deg) fit / "
           "carve / flat | IoU fit / carve | F-score fit / carve | held-out mask IoU | "
           "time (s) |", "|---|---|---|---|---|---|---|---|"]
    for entry, m in rows:
        v, f, c = m.get("view", {}), m.get("fit", {}), m["carve"]
        depth = " / ".join(_f(v.get(k, {}).get("depth_error")) for k in ("fit", "carve",
                                                                          "flat floor"))
        normal = " / ".join(_f(v.get(k, {}).get("normal_error_deg"), 1)
                            for k in ("fit", "carve", "flat floor"))
        out.append(f"| {entry.shape} | {_method(m)} | {depth} | {normal} | "
                   f"{_f(f.get('volumetric_iou'))} / {_f(c.get('volumetric_iou'))} | "
                   f"{_f(f.get('fscore'))} / {_f(c.get('fscore'))} | {_f(f.get('mask_iou'))} | "
                   f"{m['time']['total_s']:.0f} |")

    def stat(get, fn):
        vals = [get(m) for _, m in rows]
        vals = [x for x in vals if x is not None]
        return fn(vals) if vals else None

    mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
    for name, fn_err, fn_score in (("mean", mean, mean), ("worst", max, min)):
        depth = " / ".join(_f(stat(lambda m, k=k: m.get("view", {}).get(k, {})
                                   .get("depth_error"), fn_err))
                           for k in ("fit", "carve", "flat floor"))
        normal = " / ".join(_f(stat(lambda m, k=k: m.get("view", {}).get(k, {})
                                    .get("normal_error_deg"), fn_err), 1)
                            for k in ("fit", "carve", "flat floor"))
        iou = " / ".join(_f(stat(lambda m, k=k: m.get(k, {}).get("volumetric_iou"), fn_score))
                         for k in ("fit", "carve"))
        fs = " / ".join(_f(stat(lambda m, k=k: m.get(k, {}).get("fscore"), fn_score))
                        for k in ("fit", "carve"))
        mask = _f(stat(lambda m: m.get("fit", {}).get("mask_iou"), fn_score))
        secs = stat(lambda m: m["time"]["total_s"], fn_err)
        out.append(f"| **{name}** | | {depth} | {normal} | {iou} | {fs} | {mask} | "
                   f"{secs:.0f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="default")
    parser.add_argument("--only", nargs="+", default=list(SHAPES), help="shape names to fit")
    parser.add_argument("--reliefs", type=int, default=4, help="reliefs to fit (0: none)")
    parser.add_argument("--seed", type=int, default=0, help="draw of the suite's shapes")
    parser.add_argument("--out", default=None, help="runs folder (default runs/overhead-PRESET)")
    parser.add_argument("--write", default=None, help="also write the table to this file")
    parser.add_argument("extra", nargs="*", help="after --: more flags for every fit")
    add_ray_argument(parser)
    args = parser.parse_args(argv)
    entries = [e for e in suite(args.seed, (1,)) if e.shape in args.only]
    entries += [Relief(1000 * args.seed + k) for k in range(args.reliefs)]
    if not entries:
        print(f"validate_overhead.py: no shape matches --only {args.only}", file=sys.stderr)
        return 2
    out = Path(args.out).resolve() if args.out else ROOT / "runs" / f"overhead-{args.preset}"
    job = functools.partial(run_entry, preset=args.preset, out=out, extra=args.extra)
    found = {}
    for entry, metrics in run_jobs(job, entries, args.ray, args.ray_cpus):
        if metrics is not None:
            found[entry] = metrics
            v = metrics.get("view", {}).get("fit", {})
            print(f"{entry.shape}: normal error {v.get('normal_error_deg', float('nan')):.1f}, "
                  f"IoU {metrics.get('fit', {}).get('volumetric_iou', float('nan')):.3f} in "
                  f"{metrics['time']['total_s']:.0f} s", file=sys.stderr, flush=True)
    rows = [(e, found[e]) for e in entries if e in found]
    text = rows_table(rows) + "\n"
    print(text)
    if args.write:
        Path(args.write).write_text(text)
    return 0 if len(rows) == len(entries) else 1


if __name__ == "__main__":
    sys.exit(main())
