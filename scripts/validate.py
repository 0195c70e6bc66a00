#!/usr/bin/env python3
"""Fit the validation suite of procedural shapes with one preset and tabulate it.

    python scripts/validate.py                          # default preset, every entry
    python scripts/validate.py --preset quick --only cone cup --lights 1
    python scripts/validate.py --write docs/validation.md

The suite (``shadowcarve.scene.suite``) is written as ordinary scene files under
``data/validation/scenes`` on first use; each entry is then fitted as
``shadowcarve fit SCENE --preset P --out runs/validation-P/NAME`` in its own process
(so its wall time and peak memory are its own). An entry whose run folder already has
a ``metrics.json`` made with the same preset is not fitted again, so an interrupted
sweep resumes where it stopped. Paths are taken from the repository, not the working
directory.
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from shadowcarve.errors import ShadowcarveError  # noqa: E402
from shadowcarve.scene.suite import SEVERAL, suite, write_suite_scene  # noqa: E402
from shadowcarve.sweep import add_ray_argument, fit_in_process, run_jobs  # noqa: E402

KEYS = ("volumetric_iou", "chamfer", "fscore", "mask_iou")


def run_entry(entry, preset: str, out: Path, extra: list[str]) -> dict | None:
    """Fit one entry (or read its finished run); its metrics.json with ``process_s``."""
    scene = write_suite_scene(entry, ROOT / "data" / "validation" / "scenes")
    return fit_in_process([str(scene), "--preset", preset, *extra], out / entry.name,
                          {"preset": preset, "extra": extra}, ROOT)


def _fmt(value, key: str) -> str:
    return "—" if value is None else (f"{value:.4f}" if key == "chamfer" else f"{value:.3f}")


def table(rows: list[tuple]) -> str:
    """Markdown: one row per entry, then per category and overall mean and worst."""
    out = ["| scene | category | light | IoU fit / carve | Chamfer fit / carve | "
           "F-score fit / carve | held-out mask IoU | undetermined | time (s) |",
           "|---|---|---|---|---|---|---|---|---|"]
    for entry, m in rows:
        f, c = m.get("fit", {}), m["carve"]
        cells = [f"{_fmt(f.get(k), k)} / {_fmt(c.get(k), k)}" for k in KEYS[:3]]
        und = m.get("undetermined", {}).get("fraction")
        out.append(f"| {entry.name} | {entry.category} | {entry.placement} | " + " | ".join(cells)
                   + f" | {_fmt(f.get('mask_iou'), 'mask_iou')} | {_fmt(und, '')} | "
                   f"{m['time']['total_s']:.0f} |")
    return "\n".join(out)


def summary(rows: list[tuple]) -> str:
    """Markdown: mean and worst per number of lights and per category."""
    out = ["| lights | group | n | IoU mean / worst | Chamfer mean / worst | "
           "F-score mean / worst | mask IoU mean | fit beats carving (IoU and Chamfer) | "
           "mean time (s) |", "|---|---|---|---|---|---|---|---|---|"]
    for lights in sorted({e.lights for e, _ in rows}):
        sel = [(e, m) for e, m in rows if e.lights == lights]
        groups = [("all", sel)] + [(cat, [(e, m) for e, m in sel if e.category == cat])
                                   for cat in sorted({e.category for e, _ in sel})]
        for name, group in groups:
            fits = [m.get("fit", m["carve"]) for _, m in group]

            def col(key, worst, fits=fits):
                vals = [f[key] for f in fits if key in f]
                return f"{_fmt(sum(vals) / len(vals), key)} / {_fmt(worst(vals), key)}" \
                    if vals else "—"

            masks = [f["mask_iou"] for f in fits if "mask_iou" in f]
            beats = sum(1 for _, m in group if "fit" in m
                        and m["fit"]["volumetric_iou"] > m["carve"]["volumetric_iou"]
                        and m["fit"]["chamfer"] < m["carve"]["chamfer"])
            secs = sum(m["time"]["total_s"] for _, m in group) / len(group)
            out.append(f"| {lights} | {name} | {len(group)} | {col('volumetric_iou', min)} | "
                       f"{col('chamfer', max)} | {col('fscore', min)} | "
                       f"{_fmt(sum(masks) / len(masks), '') if masks else '—'} | "
                       f"{beats} of {len(group)} | {secs:.0f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="default")
    parser.add_argument("--only", nargs="+", default=None, help="shape names to fit")
    parser.add_argument("--lights", nargs="+", type=int, default=[1, SEVERAL],
                        help=f"light counts of the variants (1 and/or {SEVERAL})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the suite's shapes")
    parser.add_argument("--out", default=None, help="runs folder (default runs/validation-PRESET)")
    parser.add_argument("--write", default=None, help="also write the tables to this Markdown file")
    parser.add_argument("extra", nargs="*", help="after --: more flags for every fit")
    add_ray_argument(parser)
    args = parser.parse_args(argv)
    entries = [e for e in suite(args.seed, tuple(args.lights))
               if args.only is None or e.shape in args.only]
    if not entries:
        print(f"validate.py: no suite entry matches --only {args.only}", file=sys.stderr)
        return 2
    out = Path(args.out).resolve() if args.out else ROOT / "runs" / f"validation-{args.preset}"
    job = functools.partial(run_entry, preset=args.preset, out=out, extra=args.extra)
    found = {}
    try:
        for entry, metrics in run_jobs(job, entries, args.ray, args.ray_cpus):
            if metrics is not None:
                found[entry] = metrics
                f = metrics.get("fit", metrics["carve"])
                print(f"{entry.name}: IoU {f['volumetric_iou']:.3f} in "
                      f"{metrics['time']['total_s']:.0f} s", file=sys.stderr, flush=True)
    except ShadowcarveError as exc:
        print(f"validate.py: {exc}", file=sys.stderr)
        return 2
    rows = [(entry, found[entry]) for entry in entries if entry in found]
    text = f"{summary(rows)}\n\n{table(rows)}\n"
    print(text)
    if args.write:
        Path(args.write).write_text(text)
    return 0 if len(rows) == len(entries) else 1


if __name__ == "__main__":
    sys.exit(main())
