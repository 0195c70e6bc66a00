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
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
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
