#!/usr/bin/env python3
"""What accuracy costs in time: sweep the knobs of a fit and draw the frontier.

    python scripts/accuracy_vs_time.py                 # the full sweep (about 2 h here)
    python scripts/accuracy_vs_time.py --quick         # a small sweep (a few minutes)
    python scripts/accuracy_vs_time.py --anytime       # IoU vs time within one fit per preset

Every configuration is the ``default`` preset (``quick`` with ``--quick``) with one
knob changed (rows ``seed=N`` show the run-to-run spread; rows ``preset=NAME`` are
the other presets as they are), run as its own ``shadowcarve fit`` process (so its wall time and peak
memory are its own) into ``OUT/SCENE/NAME``; a finished run with the same
configuration is reused, so an interrupted sweep continues where it stopped.
Results: a CSV (one row per run), a Markdown table on stdout and the IoU/time
Pareto frontier per scene (log time axis) as a PNG.

``fit_s`` is the time that produces the result (carving + the optimisation stages,
evaluation left out); ``total_s`` is the whole command (dataset loading, the
ground-truth evaluation at every stage end, meshes, renders and the report).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

#: Scene and data paths are the repository's, whatever the working directory.
ROOT = Path(__file__).resolve().parent.parent

import tomli_w

from shadowcarve.fitting.configfile import to_dict
from shadowcarve.fitting.presets import PRESETS, resolve
from shadowcarve.sweep import add_ray_argument, fit_in_process, run_jobs


def schedule(preset: str, which: str = "stages") -> list[dict]:
    """A preset's ``stages`` (or ``compact_stages``, ``several_lights_stages``) as
    ``[[stages]]`` tables."""
    return [dict(s.__dict__) for s in getattr(PRESETS[preset], which)]


def both(change) -> dict:
    """Overrides that apply ``change`` (a schedule to a schedule) to each of the default's
    schedules alike, so a knob's row changes the same thing whichever schedule the scene
    runs (``config.schedule_for``, ``several_lights_stages``)."""
    out = {}
    for which in ("stages", "compact_stages", "several_lights_stages"):
        spec = schedule("default", which)
        out[which] = change(spec) if spec else []
    return out


def scaled(spec: list[dict], spv: float | None = None, scale: float = 1.0) -> list[dict]:
    """``spec`` with every stage's steps times ``scale`` and, if given, ``spv`` samples
    per voxel."""
    out = []
    for stage in spec:
        stage = dict(stage, iterations=max(1, round(stage["iterations"] * scale)))
        if spv is not None:
            stage["samples_per_voxel"] = spv
        out.append(stage)
    return out


def final(res: int):
    """A change of schedule: the stages at its last resolution move to ``res`` (every
    stage to 16 for 16)."""
    def change(spec: list[dict]) -> list[dict]:
        last = spec[-1]["resolution"]
        return [dict(s, resolution=16 if res <= 16 else
                     (res if s["resolution"] == last else s["resolution"])) for s in spec]
    return change


def stage_count(n: int):
    """A change of schedule to one of 1, 3 or 4 grid resolutions that ends like it.

    The stages at the schedule's last resolution stay; the steps of those before them go
    to the first of them (1), or the first stage stays, a 32^3 stage of 200 steps (the
    older three-stage schedule's middle one) follows it, and the first stage at the last
    resolution gives up those steps (3); 4: the three with an 8^3 stage of 100 steps in
    front. The total of steps stays the same for 1 and 3.
    """
    def change(spec: list[dict]) -> list[dict]:
        last = spec[-1]["resolution"]
        head = [s for s in spec if s["resolution"] != last]
        tail = [dict(s) for s in spec if s["resolution"] == last]
        if n == 1 or not head:
            tail[0]["iterations"] += sum(s["iterations"] for s in head)
            return tail
        first = head[0]
        middle = dict(first, resolution=32, sigma_px=1.5, iterations=200, lr=0.2)
        tail[0]["iterations"] += sum(s["iterations"] for s in head[1:]) - middle["iterations"]
        three = [first, middle, *tail]
        return three if n == 3 else [dict(first, resolution=8, sigma_px=4.0, iterations=100,
                                          lr=0.3)] + three
    return change


def full_sweep() -> list[tuple[str, str, dict]]:
    """(knob, value, overrides of the default preset), one knob at a time."""
    runs = [("base", "default", {})]
    runs += [("resolution", str(r), both(final(r))) for r in (16, 32, 64)]
    runs += [("samples_per_voxel", str(s), both(lambda spec, s=s: scaled(spec, spv=s)))
             for s in (1.0, 4.0)]
    runs += [("iterations", f"x{s:g}", both(lambda spec, s=s: scaled(spec, scale=s)))
             for s in (0.25, 0.5, 2.0)]
    runs += [("stages", str(n), both(stage_count(n))) for n in (1, 3, 4)]
    runs += [("views", str(v), {"data": {"views": v}}) for v in (12, 25, 50)]
    runs += [("image_size", str(s), {"data": {"image_size": s}}) for s in (32, 48, 64, 96)]
    # 16384 rays per batch is the best preset (the preset=best row).
    runs += [("rays_per_batch", str(b), {"optim": {"rays_per_batch": b}}) for b in (2048, 4096)]
    runs += [("shadow_test", "depth", {"shadow_test": "depth"})]
    runs += [("area_step", "0", {"reg": {"area_step": 0.0}})]
    runs += [("supersample", "1", {"model": {"supersample": 1}})]
    runs += [("seed", str(k), {"seed": k}) for k in (1, 2)]
    runs += [("preset", name, {}) for name in ("quick", "best")]
    runs += [("combined", "best+x2", {"optim": {"rays_per_batch": 16384},
                                      "stages": scaled(schedule("best"), scale=2.0)})]
    return runs


def small_sweep(lights: int = 1) -> list[tuple[str, str, dict]]:
    """The sweep for the other scenes: the knobs that mattered on the bunny.

    With several lights the preset already has ``fitting.presets.SEVERAL_LIGHTS``'s values,
    so those rows would repeat the base: they become the one-light values instead (the
    difference between the preset and its several-light resolution).
    """
    keep = {("base", "default"), ("resolution", "16"), ("resolution", "64"),
            ("iterations", "x0.5"), ("iterations", "x2"), ("image_size", "32"),
            ("image_size", "64"), ("views", "25"), ("shadow_test", "depth"), ("seed", "1"),
            ("seed", "2"), ("preset", "quick"), ("preset", "best"), ("stages", "3"),
            ("area_step", "0"), ("supersample", "1")}
    runs = [r for r in full_sweep() if (r[0], r[1]) in keep]
    if lights > 1:
        # The preset already has the several-light values: try the one-light ones instead.
        from shadowcarve.fitting.configfile import difference
        from shadowcarve.fitting.presets import PRESETS, resolve

        # (the schedule is not among them: the `stages` rows change it)
        one_light = {key: value for key, value in
                     difference(PRESETS["default"], resolve("default", lights=lights)).items()
                     if "." in key}
        knobs = {key.split(".")[-1] for key in one_light}
        runs = [r for r in runs if r[0] not in knobs]
        for key, value in one_light.items():
            table, name = key.split(".")
            runs.append((name, str(value), {table: {name: value}}))
    return runs


def quick_sweep() -> list[tuple[str, str, dict]]:
    return [("base", "quick", {}),
            ("resolution", "16", {"stages": final(16)(schedule("quick"))}),
            ("shadow_test", "depth", {"shadow_test": "depth"})]


def scene_lights(scene: str) -> int:
    """Number of lights in the dataset of ``scenes/SCENE.xml``, found (or synthesised) the
    way ``shadowcarve fit`` finds it, since the presets depend on it."""
    from shadowcarve.backend import init

    init("cpu")
    from shadowcarve.data.cache import resolve_dataset
    from shadowcarve.data.dataset import load_dataset

    return len(load_dataset(resolve_dataset(Path(f"scenes/{scene}.xml"))).lights)


def run_one(scene: str, preset: str, overrides: dict, run: Path, lights: int = 1) -> dict | None:
    """Fit ``scene`` with ``preset`` + ``overrides`` into ``run`` (reused when already done)."""
    run.mkdir(parents=True, exist_ok=True)
    config = run / "overrides.toml"
    config.write_text(tomli_w.dumps(overrides))
    # The stamp is the whole resolved configuration, as the fit will resolve it, so that
    # a run made before the package's defaults changed is not reused.
    want = {"config": tomli_w.dumps(to_dict(resolve(preset, config, lights=lights)))}
    return fit_in_process([f"scenes/{scene}.xml", "--preset", preset, "--config", str(config)],
                          run, want, ROOT)


def row(scene: str, knob: str, value: str, m: dict) -> dict:
    fit, t = m.get("fit", {}), m["time"]
    return {"scene": scene, "knob": knob, "value": value, "name": f"{knob}={value}",
            "fit_s": round(t["carve_s"] + sum(t["stages_s"]), 2),
            "total_s": round(t["total_s"], 2), "peak_mb": round(m["peak_memory_mb"]),
            "volumetric_iou": fit.get("volumetric_iou"), "chamfer": fit.get("chamfer"),
            "fscore": fit.get("fscore"), "mask_iou": fit.get("mask_iou"),
            "carve_iou": m["carve"].get("volumetric_iou")}


def pareto(rows: list[dict]) -> list[dict]:
    """The rows no other row beats on both time (lower) and IoU (higher), by time."""
    rows = sorted(rows, key=lambda r: (r["fit_s"], -r["volumetric_iou"]))
    front, best = [], -1.0
    for r in rows:
        if r["volumetric_iou"] > best:
            front.append(r)
            best = r["volumetric_iou"]
    return front


def plot_frontier(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    knobs = list(dict.fromkeys(r["knob"] for r in rows))
    colours = {k: plt.cm.tab20(i % 20) for i, k in enumerate(knobs)}
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.5 * len(scenes), 5.0), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        mine = [r for r in rows if r["scene"] == scene and r["volumetric_iou"] is not None]
        for knob in knobs:
            pts = [r for r in mine if r["knob"] == knob]
            ax.scatter([r["fit_s"] for r in pts], [r["volumetric_iou"] for r in pts],
                       color=colours[knob], label=knob if ax is axes[0][0] else None)
            for r in pts:
                ax.annotate(r["value"], (r["fit_s"], r["volumetric_iou"]), fontsize=7,
                            xytext=(3, 3), textcoords="offset points")
        front = pareto(mine)
        ax.step([r["fit_s"] for r in front], [r["volumetric_iou"] for r in front], where="post",
                color="k", lw=1, label="Pareto frontier" if ax is axes[0][0] else None)
        ax.set_xscale("log")
        ax.set(title=scene, xlabel="fit time (s, log)", ylabel="volumetric IoU")
        ax.grid(alpha=0.3)
    fig.legend(loc="lower center", ncol=len(knobs) + 1, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(rows: list[dict]) -> str:
    fmt = {"volumetric_iou": "{:.3f}", "chamfer": "{:.4f}", "fscore": "{:.3f}",
           "mask_iou": "{:.3f}", "fit_s": "{:.1f}", "total_s": "{:.1f}"}
    cols = ["scene", "name", "fit_s", "total_s", "peak_mb", "volumetric_iou", "chamfer",
            "fscore", "mask_iou"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = [fmt[c].format(r[c]) if c in fmt and r[c] is not None else str(r[c])
                 for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _fit_job(job: tuple) -> dict | None:
    """One sweep row's fit (a Ray task with ``--ray``): ``run_one`` of a job tuple."""
    scene, preset, overrides, run, lights = job
    os.chdir(ROOT)
    return run_one(scene, preset, overrides, run, lights)


def sweep(args) -> list[dict]:
    preset = "quick" if args.quick else "default"
    jobs, labels = [], []
    for scene in args.scenes:
        lights = scene_lights(scene)  # also synthesises the dataset once, before any fit
        runs = quick_sweep() if args.quick else \
            (full_sweep() if scene == args.scenes[0] else small_sweep(lights))
        for knob, value, overrides in runs:
            # A "preset" row is that preset as it is; every other row changes one knob.
            jobs.append((scene, value if knob == "preset" else preset, overrides,
                         Path(args.out) / scene / f"{knob}={value}", lights))
            labels.append((scene, knob, value))
    found = {}
    for job, m in run_jobs(_fit_job, jobs, args.ray, args.ray_cpus):
        if m is not None:
            scene, knob, value = labels[jobs.index(job)]
            found[(scene, knob, value)] = row(scene, knob, value, m)
            print(f"{scene} {knob}={value}: IoU {found[(scene, knob, value)]['volumetric_iou']:.3f}"
                  f" in {found[(scene, knob, value)]['fit_s']:.1f} s", file=sys.stderr, flush=True)
    return [found[label] for label in labels if label in found]


def anytime(args) -> list[dict]:
    """IoU against the ground truth at checkpoints within one fit per preset."""
    rows = []
    lights = scene_lights(args.scenes[0])
    jobs = [(args.scenes[0], preset, {"eval_every": args.eval_every},
             Path(args.out) / "anytime" / preset, lights) for preset in args.presets]
    results = dict((job[1], m) for job, m in run_jobs(_fit_job, jobs, args.ray, args.ray_cpus))
    for preset in args.presets:
        run, m = Path(args.out) / "anytime" / preset, results[preset]
        if m is None:
            continue
        carve_s = m["time"]["carve_s"]
        rows.append({"preset": preset, "stage": -1, "step": 0, "time_s": round(carve_s, 2),
                     "volumetric_iou": m["carve"].get("volumetric_iou"),
                     "mask_iou": m["carve"].get("mask_iou")})
        for line in (run / "metrics.jsonl").read_text().splitlines():
            rec = json.loads(line)
            if rec["kind"] == "eval":
                rows.append({"preset": preset, "stage": rec["stage"], "step": rec["step"],
                             "time_s": round(carve_s + rec["time"], 2),
                             "volumetric_iou": rec.get("volumetric_iou"),
                             "mask_iou": rec.get("mask_iou")})
    return rows


def plot_anytime(rows: list[dict], path: Path, scene: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for preset in dict.fromkeys(r["preset"] for r in rows):
        pts = [r for r in rows if r["preset"] == preset]
        ax.plot([r["time_s"] for r in pts], [r["volumetric_iou"] for r in pts], "o-",
                ms=3, label=preset)
    ax.set_xscale("log")
    ax.set(title=f"{scene}: IoU during a fit (first point: the carved start)",
           xlabel="fit time (s, log; evaluation left out)", ylabel="volumetric IoU")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_csv(rows: list[dict], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a small sweep (quick preset)")
    parser.add_argument("--anytime", action="store_true", help="anytime curves instead of the sweep")
    parser.add_argument("--scenes", nargs="+", default=None,
                        help="scenes (default: bunny bunny_lights8 cuboid eccv; the first gets every "
                             "knob)")
    parser.add_argument("--presets", nargs="+", default=["quick", "default", "best"])
    parser.add_argument("--eval-every", type=int, default=25)
    parser.add_argument("--out", default=str(ROOT / "runs" / "accuracy_vs_time"),
                        help="folder of the runs")
    parser.add_argument("--docs", default=None,
                        help="where the CSV and PNG go (default docs/, with --quick OUT)")
    add_ray_argument(parser)
    args = parser.parse_args()
    if getattr(args, "out", None):
        args.out = str(Path(args.out).resolve())
    os.chdir(ROOT)
    args.scenes = args.scenes or (["bunny"] if args.quick or args.anytime
                                  else ["bunny", "bunny_lights8", "cuboid", "eccv"])
    docs = Path(args.docs or (args.out if args.quick else "docs"))
    if args.anytime:
        rows = anytime(args)
        if not rows:
            return 1
        write_csv(rows, docs / "anytime.csv")
        plot_anytime(rows, docs / "anytime.png", args.scenes[0])
        print("\n".join(f"{r['preset']} stage {r['stage']} step {r['step']}: "
                        f"{r['time_s']:.1f} s IoU {r['volumetric_iou']:.3f}" for r in rows))
        return 0
    rows = sweep(args)
    if not rows:
        return 1
    write_csv(rows, docs / "accuracy_vs_time.csv")
    plot_frontier(rows, docs / "accuracy_vs_time.png")
    print(table(rows))
    for scene in args.scenes:
        front = pareto([r for r in rows if r["scene"] == scene and r["volumetric_iou"] is not None])
        print(f"\n{scene} frontier: " + ", ".join(f"{r['name']} ({r['fit_s']:.0f} s, "
                                                 f"{r['volumetric_iou']:.3f})" for r in front))
    return 0


if __name__ == "__main__":
    sys.exit(main())
