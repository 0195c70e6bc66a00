#!/usr/bin/env python3
"""Time the parts of a fit step that work on every node of the box, at fit grids of R³.

    python scripts/bench_dense_parts.py 96 192

Per resolution: the linear upsampling of the raw grid to the marched grid (2R per axis,
``model.supersample = 2``), the activation at its nodes and the adjoint of both; the total
variation and its adjoint. The sparse path cannot skip these: they are what
keeps a step's time growing with the box when its packed cells follow the surface
(docs/performance.md).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def timed(fn, repeats: int) -> float:
    """Seconds per call of ``fn`` after a first call that compiles its kernels."""
    import drjit as dr

    fn()
    dr.sync_thread()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    dr.sync_thread()
    return (time.perf_counter() - start) / repeats


def parts(res: int, repeats: int) -> dict:
    import drjit as dr
    import mitsuba as mi
    import numpy as np

    from shadowcarve.elements import Bounds
    from shadowcarve.fitting import regularizers
    from shadowcarve.model.grid import DensityGrid

    rng = np.random.default_rng(0)
    grid = DensityGrid(Bounds((-1, -1, -1), (1, 1, 1)), res,
                       rng.normal(size=(res,) * 3).astype(np.float32))
    floor = dr.opaque(mi.Float, -10.0)
    weights = regularizers.face_weights(grid.extent)

    def upsample():
        raw = mi.Float(grid.raw)
        dr.enable_grad(raw)
        grid.raw = raw
        dr.backward(dr.sum(grid.marched(2).sigma() * 1e-9))
        dr.eval(dr.grad(raw))

    def total_variation():
        raw = mi.Float(grid.raw)
        dr.enable_grad(raw)
        dr.backward(regularizers.total_variation(raw, res, floor, weights))
        dr.eval(dr.grad(raw))

    return {"upsample_s": timed(upsample, repeats), "tv_s": timed(total_variation, repeats)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("res", type=int, nargs="+", help="fit grid resolutions")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    from shadowcarve.backend import init

    init("cpu")
    print("| fit grid | upsampling, activation and adjoint s | total variation s |")
    print("|---|---|---|")
    for res in args.res:
        t = parts(res, args.repeats)
        print(f"| {res}³ | {t['upsample_s']:.3f} | {t['tv_s']:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
