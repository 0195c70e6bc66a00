"""The ``shadowcarve`` command line."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import __version__
from .errors import ShadowcarveError


def _progress():
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, \
        TimeElapsedColumn, TimeRemainingColumn

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), transient=False)


def cmd_synth(args: argparse.Namespace) -> int:
    """Render a scene's ground-truth dataset."""
    from .scene.loader import load_scene
    from .synth.synthesize import synthesize

    start = time.perf_counter()
    scene = load_scene(args.scene, views=args.views, resolution=args.resolution)
    out = Path(args.out) if args.out else Path("data") / Path(args.scene).stem
    with _progress() as bar:
        task = bar.add_task(f"synth {Path(args.scene).name}", total=len(scene.cameras))
        result = synthesize(scene, out, progress=lambda done, total: bar.update(task,
                                                                              completed=done))
    intr = scene.cameras[0].intrinsics
    print(f"wrote {out}/transforms.json: {result.cameras} cameras x {len(scene.lights)} "
          f"light(s) = {result.frames} frames at {intr.w}x{intr.h} "
          f"in {time.perf_counter() - start:.1f} s")
    return 0


def cmd_fit(args: argparse.Namespace) -> int:
    """Reconstruct a density grid and a mesh from shadow masks."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    from .fit.config import resolve
    from .fit.pipeline import run_fit

    flags: dict = {}
    if args.method:
        flags["method"] = args.method
    if args.shadow_test:
        flags["shadow_test"] = args.shadow_test
    if args.seed is not None:
        flags["seed"] = args.seed
    cfg = resolve(args.preset, args.config, flags)
    out = Path(args.out) if args.out else _fresh_run_dir(Path(args.input))
    columns = (TextColumn("[bold]{task.description}"), BarColumn(),
               TextColumn("{task.completed}/{task.total}"), TextColumn("loss {task.fields[loss]}"),
               TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns) as bar:
        tasks = {}

        def on_stage(k, stage):
            tasks[k] = bar.add_task(f"stage {k + 1}/{len(cfg.stages)} {stage.resolution}³ "
                                    f"σ={stage.sigma_px:g}px", total=stage.iterations, loss="-")

        def on_step(k, i, record):
            if i % 5 == 0 or i + 1 == cfg.stages[k].iterations:
                bar.update(tasks[k], completed=i + 1, loss=f"{record['mask_loss']:.4f}")

        try:
            metrics = run_fit(args.input, out, cfg, resume=args.resume, on_stage=on_stage,
                              on_step=on_step)
        except KeyboardInterrupt:
            bar.stop()
            print(f"shadowcarve: interrupted; {out} holds the last finished stage "
                  f"(continue with --resume --out {out})", file=sys.stderr)
            return 130
    summary = metrics.get("fit", metrics["carve"])
    shown = ", ".join(f"{k} {v:.3f}" for k, v in summary.items())
    print(f"wrote {out}/report.md in {metrics['time']['total_s']:.1f} s: {shown}")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    """Summarise a dataset and draw its cameras, lights and bounds."""
    from .data.dataset import load_dataset
    from .fit.pipeline import resolve_dataset
    from .inspect import render, summary

    ds = load_dataset(resolve_dataset(Path(args.input)))
    print(summary(ds))
    out = Path(args.out)
    render(ds, out)
    print(f"wrote {out}")
    return 0


def _fresh_run_dir(source: Path) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{source.stem}-{stamp}"
    out, n = base, 1
    while out.exists():
        out, n = Path(f"{base}-{n}"), n + 1
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shadowcarve", description="3D shape from binary shadow masks.")
    parser.add_argument("--version", action="version", version=f"shadowcarve {__version__}")
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu",
                        help="cpu: Dr.Jit LLVM (llvm_ad_rgb, default); cuda: cuda_ad_rgb")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    synth = sub.add_parser("synth", help="render a ground-truth shadow dataset from a scene",
                           description="Render exact shadow masks, depths and RGB images "
                           "of a Mitsuba scene into a dataset folder (transforms.json).")
    synth.add_argument("scene", help="Mitsuba 3 scene file (scene.toml beside it is its sidecar)")
    synth.add_argument("--out", help="output folder (default: data/SCENE_NAME)")
    synth.add_argument("--views", type=int, help="number of orbit cameras (overrides the sidecar)")
    synth.add_argument("--resolution", type=int,
                       help="image width in pixels; height keeps the aspect ratio")
    synth.set_defaults(func=cmd_synth)

    fit = sub.add_parser("fit", help="reconstruct shape from a scene's or a dataset's shadow masks",
                         description="Fit a density grid to shadow masks (a scene is synthesised "
                         "into data/NAME first, once), extract a mesh, report metrics.")
    fit.add_argument("input", help="scene file (.xml) or dataset folder (transforms.json)")
    fit.add_argument("--out", help="run folder (default: a fresh folder under runs/)")
    fit.add_argument("--preset", default="default", choices=("quick", "default", "best"))
    fit.add_argument("--config", help="TOML file overriding the preset (see docs/fit.md)")
    fit.add_argument("--resume", action="store_true",
                     help="continue an interrupted run in --out from its last finished stage")
    fit.add_argument("--method", choices=("fit", "carve"), help="optimise, or carve only")
    fit.add_argument("--shadow-test", choices=("depth", "transmittance"),
                     help="the forward model's shadow test (default transmittance)")
    fit.add_argument("--seed", type=int, help="random seed of batches and jitter")
    fit.set_defaults(func=cmd_fit)

    look = sub.add_parser("inspect", help="draw a dataset's cameras, lights and bounds",
                          description="Print a summary of a dataset (or a scene's, synthesised "
                          "first) and render its cameras, lights, bounds and receivers.")
    look.add_argument("input", help="scene file (.xml) or dataset folder")
    look.add_argument("--out", default="inspect.png", help="PNG to write (default inspect.png)")
    look.set_defaults(func=cmd_inspect)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "resume", False) and not args.out:
        parser.error("--resume needs --out (the run folder to continue)")
    for name in ("views", "resolution"):
        value = getattr(args, name, None)
        if value is not None and value < 1:
            parser.error(f"--{name} must be >= 1")
    try:
        from .backend import init

        init(args.device)
        return args.func(args)
    except ShadowcarveError as exc:
        print(f"shadowcarve: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("shadowcarve: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
