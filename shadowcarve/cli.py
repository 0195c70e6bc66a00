"""The ``shadowcarve`` command line."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import __version__
from .errors import ShadowcarveError


def _progress():
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), transient=False)


def cmd_synth(args: argparse.Namespace) -> int:
    """Render a scene's ground-truth dataset."""
    from .scene.loader import load_scene
    from .synthesis.synthesize import synthesize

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


class _stop_between_steps:
    """Ctrl-C during a fit asks it to stop at the next step, where Python code runs (an
    interrupt inside a Dr.Jit kernel call would not arrive as KeyboardInterrupt); a
    second Ctrl-C stops at once."""

    def __enter__(self):
        import signal

        self.requested = False
        self._old = signal.signal(signal.SIGINT, self._request)
        return self

    def _request(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def check(self) -> None:
        if self.requested:
            raise KeyboardInterrupt

    def __exit__(self, *exc):
        import signal

        signal.signal(signal.SIGINT, self._old)
        return False


def shown_changes(changes: dict) -> dict:
    """``configfile.difference``'s settings as the several-light note prints them: the
    schedules as their grids, the compact masks' first with the thin masks' after it."""
    def grids(stages):
        return " → ".join(f"{st['resolution']}³" for st in stages)

    shown = {k: v for k, v in changes.items() if k not in ("stages", "compact_stages")}
    if "stages" in changes:
        shown["stages"] = grids(changes["stages"])
        if changes.get("compact_stages"):
            shown["stages"] = (f"{grids(changes['compact_stages'])} ({shown['stages']} where "
                               "the masks have parts thinner than two of its voxels)")
    return shown


def cmd_fit(args: argparse.Namespace) -> int:
    """Reconstruct a density grid and a mesh from shadow masks."""
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from .data.cache import resolve_dataset
    from .data.dataset import load_dataset
    from .fitting.configfile import difference
    from .fitting.methods import METHOD_NAMES, candidate_methods, dataset_cameras
    from .fitting.pipeline import run_fit
    from .fitting.presets import PRESETS, resolve
    from .fitting.report import format_metric
    from .fitting.runs import run_config

    flags: dict = {}
    if args.method:
        flags["method"] = args.method
    if args.shadow_test:
        flags["shadow_test"] = args.shadow_test
    if args.seed is not None:
        flags["seed"] = args.seed
    if args.resume and args.preset is None and args.config is None and not flags:
        cfg = run_config(Path(args.out))  # the folder's own configuration
    else:
        # The presets depend on the number of lights, so the dataset comes first (a scene
        # is synthesised here once and found in its cache by run_fit).
        preset = args.preset or "default"
        dataset = load_dataset(resolve_dataset(Path(args.input)))
        lights = len(dataset.lights)
        cfg = resolve(preset, args.config, flags, lights=lights)
        changes = difference(resolve(preset, lights=lights), PRESETS[preset])
        # A depth map of several cameras is refused by the fit itself, with its reason.
        methods = (cfg.method,) if cfg.method != "auto" else \
            candidate_methods("auto", dataset_cameras(dataset), dataset.receivers)
        if len(methods) > 1:
            print("note: one camera looking straight down: fitting both the density grid and "
                  "the camera's depth map, and keeping the one that predicts the held-out "
                  "masks better (method = 'auto'; docs/fit.md)", file=sys.stderr)
        elif methods == ("depth_map",):
            print(f"note: fitting the camera's depth map (method = {cfg.method!r}; "
                  "docs/fit.md)", file=sys.stderr)
        if changes and "fit" in methods:
            print(f"note: the dataset has {lights} lights, so preset {preset!r} fits with "
                  + ", ".join(f"{k} = {v}" for k, v in shown_changes(changes).items())
                  + " (fitting.presets.SEVERAL_LIGHTS, several_lights_stages, "
                  "several_lights_thin_stages; --config overrides them)", file=sys.stderr)
    from .api import _fresh_run_dir

    out = Path(args.out) if args.out else _fresh_run_dir(Path(args.input))
    columns = (TextColumn("[bold]{task.description}"), BarColumn(),
               TextColumn("{task.completed}/{task.total}"), TextColumn("loss {task.fields[loss]}"),
               TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns) as bar, _stop_between_steps() as stop:
        tasks = {}

        def on_stage(k, stage):
            stop.check()
            tasks[k] = bar.add_task(f"stage {k + 1} {stage.label}", total=stage.iterations,
                                    loss="-")

        def on_step(k, i, record):
            stop.check()
            if i % 5 == 0 or i + 1 == bar.tasks[tasks[k]].total:
                bar.update(tasks[k], completed=i + 1, loss=f"{record['mask_loss']:.4f}")

        try:
            metrics = run_fit(args.input, out, cfg, resume=args.resume, on_stage=on_stage,
                              on_step=on_step, renders=not args.no_renders)
        except KeyboardInterrupt:
            bar.stop()
            print(f"shadowcarve: interrupted; {out} holds the last finished stage "
                  f"(continue with --resume --out {out})", file=sys.stderr)
            return 130
    summary = metrics.get("fit", metrics["carve"])
    shown = ", ".join(f"{k} {format_metric(v)}" for k, v in summary.items())
    print(f"wrote {out}/report.md in {metrics['time']['total_s']:.1f} s: {shown}")
    choice = metrics.get("method_choice")
    if choice:
        scores = ", ".join(f"{METHOD_NAMES[m]} {format_metric(c.get('mask_iou', '—'))}"
                           for m, c in choice["candidates"].items())
        print(f"note: kept the {METHOD_NAMES[choice['kept']]} (held-out mask IoU: {scores})",
              file=sys.stderr)
    hull = metrics.get("hull", {})
    if metrics["method"] == "fit" and hull.get("start") == "empty":
        why = "it misses observed shadows" if not hull.get("trusted", True) else \
            f"carving proved only {100 * (1 - hull.get('box_share', 1.0)):.0f} % of the box empty"
        print(f"note: the fit started from empty space, not from the carved hull ({why}; "
              "optim.start, docs/fit.md step 5)", file=sys.stderr)
    if metrics["bounds_from"] == "carve":
        print(f"note: the bounds were carved from the masks ({metrics['bounds']}); with few "
              "lights they are loose, which costs accuracy: give bounds if you know them "
              "(docs/real_captures.md)", file=sys.stderr)
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    """Summarise a dataset and draw its cameras, lights and bounds."""
    from .data.cache import resolve_dataset
    from .data.dataset import load_dataset
    from .overview import render, summary

    ds = load_dataset(resolve_dataset(Path(args.input)))
    print(summary(ds))
    out = Path(args.out)
    render(ds, out)
    print(f"wrote {out}")
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    """Posed photos (COLMAP or nerfstudio), or a DeepShadow scene -> a shadow dataset."""
    from .data.capture import read_colmap, read_nerfstudio
    from .data.importer import ImportConfig, import_capture

    src = Path(args.source)
    fmt = args.format
    if fmt == "auto":
        fmt = "deepshadow" if (src / "params.json").is_file() else \
            "nerfstudio" if src.suffix == ".json" or (src / "transforms.json").is_file() else \
            "colmap" if any((src / f"cameras.{ext}").is_file() for ext in ("bin", "txt")) else None
        if fmt is None:
            raise ShadowcarveError(f"{src}: not a DeepShadow scene (params.json), a nerfstudio "
                                   "transforms.json nor a COLMAP model folder (cameras.bin / "
                                   "cameras.txt); name one with --format")
    if fmt == "deepshadow":
        from .data.deepshadow import import_deepshadow

        ds = import_deepshadow(src, args.out)
        print(f"wrote {args.out}/transforms.json: 1 camera x {len(ds.lights)} lights, "
              f"{'a floor' if ds.receivers else 'no floor (relief mode)'}")
        return 0
    if fmt == "nerfstudio":
        poses = read_nerfstudio(src)
    else:
        poses = read_colmap(src, Path(args.images) if args.images else src.parent.parent / "images")
    threshold = args.threshold if args.threshold in ("otsu", "otsu-per-image") \
        else _gray_level(args.threshold)
    floor = args.floor[0] if len(args.floor) == 1 else tuple(float(x) for x in args.floor)
    if isinstance(floor, str) and floor not in ("auto", "none"):
        raise ShadowcarveError("--floor takes auto, none or four numbers NX NY NZ D")
    cfg = ImportConfig(threshold=threshold, clean_px=args.clean,
                       light_frame=None if args.light else args.light_frame,
                       light_position=tuple(args.light) if args.light else None,
                       skip_frames=args.skip_frames, floor=floor,
                       bounds=[args.bounds[:3], args.bounds[3:]] if args.bounds
                       else ("none" if args.no_bounds else "auto"),
                       falloff=not args.no_falloff,
                       gt_mesh=Path(args.gt_mesh) if args.gt_mesh else None)
    if cfg.gt_mesh is not None and not cfg.gt_mesh.is_file():
        raise ShadowcarveError(f"--gt-mesh {cfg.gt_mesh} does not exist")
    start = time.perf_counter()
    with _progress() as bar:
        task = bar.add_task(f"import {src.name}", total=len(poses.images))
        ds = import_capture(poses, cfg, args.out,
                            progress=lambda done, total: bar.update(task, completed=done,
                                                                    total=total))
    print(f"wrote {args.out}/transforms.json: {len(ds.frames)} views, light at "
          f"{tuple(round(x, 3) for x in ds.lights[0].position)}, "
          f"{'a floor' if ds.receivers else 'no floor'} in {time.perf_counter() - start:.1f} s")
    if ds.bounds is None:
        print("note: no bounds (no sparse points to take them from): the fit will carve a box "
              "from the masks, which with one light is loose and can ruin the fit; give "
              "--bounds if you know them (docs/real_captures.md)", file=sys.stderr)
    return 0


def _gray_level(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ShadowcarveError("--threshold takes otsu, otsu-per-image or a gray level 0-255, "
                               f"not {text!r}") from None
    if not 0 <= value <= 255:
        raise ShadowcarveError(f"--threshold {value} is outside 0-255")
    return value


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
    fit.add_argument("--preset", default=None, choices=("quick", "default", "best"),
                     help="named configuration (default: default; with --resume: the run's own)")
    fit.add_argument("--config", help="TOML file overriding the preset (see docs/fit.md)")
    fit.add_argument("--resume", action="store_true",
                     help="continue an interrupted run in --out from its last finished stage")
    fit.add_argument("--method", choices=("auto", "fit", "depth_map", "carve"),
                     help="optimise a density grid, the one camera's depth map, or carve only "
                          "(default auto: depth_map for a relief seen from above, else fit)")
    fit.add_argument("--shadow-test", choices=("depth", "transmittance"),
                     help="the forward model's shadow test (default transmittance)")
    fit.add_argument("--seed", type=int, help="random seed of batches and jitter")
    fit.add_argument("--no-renders", action="store_true",
                     help="skip the plots and mesh renders (report.md has the numbers only)")
    fit.set_defaults(func=cmd_fit)

    imp = sub.add_parser("import", help="turn posed photos (COLMAP, nerfstudio) into a dataset",
                         description="Threshold posed photos into shadow masks and write a "
                         "dataset; the light is a photo's camera centre or a given position "
                         "(see docs/real_captures.md).")
    imp.add_argument("source", help="nerfstudio transforms.json (or its folder), or a COLMAP "
                     "sparse model folder (e.g. project/sparse/0)")
    imp.add_argument("--out", required=True, help="dataset folder to write")
    imp.add_argument("--format", choices=("auto", "colmap", "nerfstudio", "deepshadow"),
                     default="auto", help="what SOURCE is (default: recognised from its files)")
    imp.add_argument("--images", help="COLMAP: folder of the photos (default SOURCE/../../images)")
    imp.add_argument("--threshold", default="otsu",
                     help="otsu (one level from all photos, default), otsu-per-image, or a "
                     "gray level 0-255 below which a pixel is shadow")
    imp.add_argument("--clean", type=int, default=1, metavar="PX",
                     help="radius of the mask clean-up (opening + closing), 0 for none")
    imp.add_argument("--light-frame", type=int, default=0, metavar="K",
                     help="the light is at the camera of photo K in name order (default 0)")
    imp.add_argument("--light", type=float, nargs=3, metavar=("X", "Y", "Z"),
                     help="explicit point-light position (instead of --light-frame)")
    imp.add_argument("--skip-frames", type=int, metavar="N",
                     help="the first N photos are not views (default: up to the light frame)")
    imp.add_argument("--floor", nargs="+", default=["auto"], metavar="F",
                     help="auto (plane fitted to COLMAP points), none, or NX NY NZ D")
    imp.add_argument("--bounds", type=float, nargs=6, metavar="B",
                     help="reconstruction box XMIN YMIN ZMIN XMAX YMAX ZMAX (default: the box "
                     "of COLMAP's points on the object; without points the fit carves one)")
    imp.add_argument("--no-bounds", action="store_true",
                     help="write no bounds even with COLMAP points (the fit carves them)")
    imp.add_argument("--no-falloff", action="store_true",
                     help="threshold the raw photos (default: divide by the light's fall-off "
                     "across the floor first)")
    imp.add_argument("--gt-mesh", help="a ground-truth mesh in the poses' coordinates, for metrics")
    imp.set_defaults(func=cmd_import)

    look = sub.add_parser("inspect", help="draw a dataset's cameras, lights and bounds",
                          description="Print a summary of a dataset (or a scene's, synthesised "
                          "first) and render its cameras, lights, bounds and receivers.")
    look.add_argument("input", help="scene file (.xml) or dataset folder")
    look.add_argument("--out", default="inspect.png", help="PNG to write (default inspect.png)")
    look.set_defaults(func=cmd_inspect)
    return parser


def one_line(text: str) -> str:
    """``text`` with each character that would break it across lines or not print (a
    control character in a path read from a user's file) written as its escape."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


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
        print(f"shadowcarve: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("shadowcarve: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
