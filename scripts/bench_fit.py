#!/usr/bin/env python3
"""The same fit on the dense and the sparse path, side by side in one run.

    python scripts/bench_fit.py                               # the default bunny fit
    python scripts/bench_fit.py scenes/bunny_lights8.xml --preset default --repeats 2
    python scripts/bench_fit.py scenes/bunny.xml --config finer.toml   # any [[stages]]

Each fit is a ``shadowcarve fit`` process of its own (so its time and peak memory are
its own) with the same data, seed and schedule; only ``model.sparse`` differs
(``never`` against ``always``). With ``--repeats N`` the pair runs N times, alternating, so that the machine's drift hits
both alike. Printed: per stage the median step time of each path and their ratio, the
whole fit's time (carving and stages, evaluation left out), the peak memory and the
scores. This machine's speed drifts by up to 2x between days: quote the ratios.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import tomli_w

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from shadowcarve.tomlfile import read_toml  # noqa: E402

PATHS = {"dense": "never", "sparse": "always"}


def run(scene: str, preset: str, config: dict, sparse: str, out: Path) -> dict | None:
    """One fit (or its finished run in ``out``) and its timings."""
    from shadowcarve.sweep import fit_in_process

    merged = json.loads(json.dumps(config))
    merged.setdefault("model", {})["sparse"] = sparse
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.toml").write_text(tomli_w.dumps(merged))
    metrics = fit_in_process([scene, "--preset", preset, "--config", str(out / "bench.toml")],
                             out, {"preset": preset, "config": merged}, ROOT)
    if metrics is None:
        return None
    steps = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    steps = [s for s in steps if s.get("kind") == "step"]
    per_stage = {}
    for stage in sorted({s["stage"] for s in steps}):
        t = np.diff([s["time"] for s in steps if s["stage"] == stage])
        per_stage[stage] = float(np.median(t[1:])) if len(t) > 1 else float("nan")
    fit = metrics.get("fit", {})
    return {"step_s": per_stage, "fit_s": metrics["time"]["carve_s"] + sum(metrics["time"]["stages_s"]),
            "peak_mb": metrics["peak_memory_mb"], "iou": fit.get("volumetric_iou"),
            "chamfer": fit.get("chamfer"), "fscore": fit.get("fscore")}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default="scenes/bunny.xml")
    parser.add_argument("--preset", default="default")
    parser.add_argument("--config", help="a TOML of overrides for both paths (e.g. [[stages]])")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--out", default=str(ROOT / "runs" / "bench_fit"))
    args = parser.parse_args()
    config = read_toml(Path(args.config), ValueError) if args.config else {}
    name = Path(args.scene).stem
    results = {path: [] for path in PATHS}
    for r in range(args.repeats):
        for path, sparse in PATHS.items():
            got = run(args.scene, args.preset, config, sparse,
                      Path(args.out) / f"{name}_{args.preset}" / f"{path}_{r}")
            if got is None:
                return 1
            results[path].append(got)
            print(f"{path} #{r}: fit {got['fit_s']:.1f} s, IoU {got['iou']:.3f}", file=sys.stderr,
                  flush=True)
    med = {p: {"fit_s": float(np.median([g["fit_s"] for g in gs])),
               "peak_mb": float(np.max([g["peak_mb"] for g in gs])),
               "step_s": {k: float(np.median([g["step_s"][k] for g in gs])) for k in gs[0]["step_s"]},
               **{m: float(np.mean([g[m] for g in gs])) for m in ("iou", "chamfer", "fscore")}}
           for p, gs in results.items()}
    d, s = med["dense"], med["sparse"]
    print(f"{name}, preset {args.preset}, {args.repeats} pair(s)\n")
    print("| | dense | sparse | dense / sparse |\n|---|---|---|---|")
    for k in d["step_s"]:
        print(f"| stage {k} step ms | {1e3 * d['step_s'][k]:.1f} | {1e3 * s['step_s'][k]:.1f} | "
              f"{d['step_s'][k] / s['step_s'][k]:.2f} |")
    print(f"| whole fit s | {d['fit_s']:.1f} | {s['fit_s']:.1f} | {d['fit_s'] / s['fit_s']:.2f} |")
    print(f"| peak MB | {d['peak_mb']:.0f} | {s['peak_mb']:.0f} | {d['peak_mb'] / s['peak_mb']:.2f} |")
    for m in ("iou", "chamfer", "fscore"):
        print(f"| {m} | {d[m]:.4f} | {s[m]:.4f} | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
