#!/usr/bin/env python3
"""Throughput of the camera-ray marcher, shadowcarve's Dr.Jit kernel next to a PyTorch peer.

Both implementations do the same work on the same rays: ``samples`` trilinear
density lookups per ray on an ``R^3`` grid, transmittance, weights, expected
depth; then the gradient of ``sum(g_T * T_end + g_D * depth)`` with respect to
every grid node. The PyTorch version is written the way DVGO-style code does it
(``F.grid_sample`` over an (N, S, 3) tensor of points, ``cumsum``/``exp``,
autograd), on the CPU with as many threads as Dr.Jit uses.

Rays are camera rays into the grid's box: 8 x 8 pixel tiles from 100 cameras
around it (as a fit samples them), so adjacent rays are coherent. Every
configuration runs in its own process, which reports its peak memory.

    python scripts/bench_forward.py                 # everything, a table
    python scripts/bench_forward.py --json          # one JSON line per measurement
    python scripts/bench_forward.py --grids 64 --rays 65536 --samples 128

Requires ``pip install torch==2.13.0`` for the peer (``--impl drjit`` without it).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np


def camera_rays(n_rays: int, seed: int = 0, tile: int = 8, image: int = 128):
    """``n_rays`` camera rays that hit the unit cube, from 8x8 pixel tiles of random cameras.

    Returns o, d (N, 3) and the box interval t0, t1 (N,). Rays of a tile that miss
    the box are dropped, so every ray carries all its samples.
    """
    rng = np.random.default_rng(seed)
    eyes = rng.normal(size=(100, 3))
    eyes = 0.5 + 2.5 * eyes / np.linalg.norm(eyes, axis=1, keepdims=True)
    origins, dirs = [], []
    focal = 0.5 * image / np.tan(np.radians(20))
    kept = 0
    while kept < n_rays:
        eye = eyes[rng.integers(100)]
        fwd = (0.5 - eye) / np.linalg.norm(0.5 - eye)
        right = np.cross(fwd, [0, 1, 0])
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        i0, j0 = rng.integers(0, image - tile, 2)
        ii, jj = np.meshgrid(np.arange(tile) + i0 + 0.5, np.arange(tile) + j0 + 0.5)
        d = (((ii - image / 2) / focal)[..., None] * right
             - ((jj - image / 2) / focal)[..., None] * up + fwd).reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        with np.errstate(divide="ignore"):
            ta, tb = (0 - eye) / d, (1 - eye) / d
        hit = np.maximum(ta, tb).min(1) > np.minimum(ta, tb).max(1) + 1e-3
        dirs.append(d[hit])
        origins.append(np.broadcast_to(eye, (int(hit.sum()), 3)))
        kept += int(hit.sum())
    o, d = np.concatenate(origins)[:n_rays], np.concatenate(dirs)[:n_rays]
    with np.errstate(divide="ignore"):
        ta, tb = (0 - o) / d, (1 - o) / d
    return o, d, np.maximum(np.minimum(ta, tb).max(1), 0), np.maximum(ta, tb).min(1)


def density(res: int, seed: int = 1) -> np.ndarray:
    c = (np.arange(res) + 0.5) / res
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    blob = 20 * np.exp(-((x - 0.5) ** 2 + (y - 0.5) ** 2 + (z - 0.5) ** 2) / 0.05)
    return (blob * (1 + 0.3 * np.random.default_rng(seed).random(blob.shape))).astype(np.float32)


def timed(fn, reps: int) -> float:
    """Median wall time of ``fn`` over ``reps`` runs after one warm-up (which compiles)."""
    fn()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def bench_drjit(res, n_rays, samples, reps):
    import drjit as dr

    from shadowcarve.backend import init

    init("cpu")
    import mitsuba as mi

    from shadowcarve.model.march import Segments, march

    o, d, t0, t1 = camera_rays(n_rays)
    f32 = np.float32
    seg = Segments(origin=mi.Point3f(*o.T.astype(f32)), direction=mi.Vector3f(*d.T.astype(f32)),
                   t_start=mi.Float(t0.astype(f32)), step=mi.Float(((t1 - t0) / samples).astype(f32)),
                   count=mi.UInt32(np.where(t1 > t0, samples, 0).astype(np.uint32)),
                   jitter=mi.Float(0.5))
    rng = np.random.default_rng(2)
    g_t, g_d = (mi.Float(rng.normal(size=n_rays).astype(f32)) for _ in range(2))
    sigma = mi.Float(density(res).ravel())

    @dr.freeze
    def forward(sigma, seg):
        with dr.suspend_grad():
            return march(sigma, seg, res, max_count=samples)[:2]

    @dr.freeze
    def forward_backward(sigma, seg, g_t, g_d):
        sigma = mi.Float(sigma)
        dr.enable_grad(sigma)
        trans, depth, _ = march(sigma, seg, res, max_count=samples)
        dr.backward(dr.sum(trans * g_t + depth * g_d))
        return dr.grad(sigma)

    def run_fwd():
        dr.eval(forward(sigma, seg))
        dr.sync_thread()

    def run_fb():
        dr.eval(forward_backward(sigma, seg, g_t, g_d))
        dr.sync_thread()

    return timed(run_fwd, reps), timed(run_fb, reps)


def bench_torch(res, n_rays, samples, reps, threads):
    import torch
    import torch.nn.functional as F

    torch.set_num_threads(threads)
    o, d, t0, t1 = camera_rays(n_rays)
    as_t = lambda a: torch.from_numpy(np.ascontiguousarray(a, np.float32))  # noqa: E731
    o, d, t0, dt = as_t(o), as_t(d), as_t(t0), as_t((t1 - t0) / samples)
    rng = np.random.default_rng(2)
    g_t, g_d = as_t(rng.normal(size=n_rays)), as_t(rng.normal(size=n_rays))
    sigma = as_t(density(res)).requires_grad_(True)
    k = torch.arange(samples, dtype=torch.float32) + 0.5

    def march_torch():
        t = t0[:, None] + k[None, :] * dt[:, None]
        pts = o[:, None, :] + t[..., None] * d[:, None, :]
        grid = (pts * 2 - 1).view(1, n_rays, samples, 1, 3)
        s = F.grid_sample(sigma[None, None], grid, mode="bilinear", padding_mode="border",
                          align_corners=False).view(n_rays, samples)
        tau = s * dt[:, None]
        cum = torch.cumsum(tau, 1)
        trans_before = torch.exp(-(cum - tau))
        weights = trans_before * (1 - torch.exp(-tau))
        return torch.exp(-cum[:, -1]), (weights * t).sum(1)

    def run_fwd():
        with torch.no_grad():
            march_torch()

    def run_fb():
        sigma.grad = None
        trans, depth = march_torch()
        (g_t * trans + g_d * depth).sum().backward()

    return timed(run_fwd, reps), timed(run_fb, reps)


def run_one(impl, res, n_rays, samples, reps, threads) -> dict:
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if impl == "drjit":
        fwd, fwd_bwd = bench_drjit(res, n_rays, samples, reps)
    else:
        fwd, fwd_bwd = bench_torch(res, n_rays, samples, reps, threads)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    work = n_rays * samples
    return {"impl": impl, "grid": res, "rays": n_rays, "samples": samples,
            "fwd_ms": round(fwd * 1e3, 2), "fwd_bwd_ms": round(fwd_bwd * 1e3, 2),
            "fwd_msps": round(work / fwd / 1e6, 1), "fwd_bwd_msps": round(work / fwd_bwd / 1e6, 1),
            "peak_rss_mb": round(peak / 1024), "peak_rss_growth_mb": round((peak - rss_before) / 1024),
            "threads": threads}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grids", type=int, nargs="+", default=[32, 64, 128])
    parser.add_argument("--rays", type=int, nargs="+", default=[16384, 65536])
    parser.add_argument("--samples", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--impl", nargs="+", default=["drjit", "torch"], choices=["drjit", "torch"])
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None,
                        help="CPU threads for both (default: Dr.Jit's thread count)")
    parser.add_argument("--json", action="store_true", help="one JSON line per measurement")
    parser.add_argument("--one", nargs=4, metavar=("IMPL", "GRID", "RAYS", "SAMPLES"),
                        help=argparse.SUPPRESS)  # internal: run one configuration here
    args = parser.parse_args()
    if args.threads is None:
        import drjit as dr

        args.threads = dr.thread_count()
    if args.one:
        impl, res, rays, samples = args.one[0], *map(int, args.one[1:])
        print(json.dumps(run_one(impl, res, rays, samples, args.reps, args.threads)))
        return 0
    results = []
    for res in args.grids:
        for rays in args.rays:
            for samples in args.samples:
                for impl in args.impl:
                    cmd = [sys.executable, __file__, "--one", impl, str(res), str(rays),
                           str(samples), "--reps", str(args.reps), "--threads", str(args.threads)]
                    out = subprocess.run(cmd, capture_output=True, text=True)
                    if out.returncode != 0:
                        print(out.stderr, file=sys.stderr)
                        return out.returncode
                    row = json.loads(out.stdout.strip().splitlines()[-1])
                    results.append(row)
                    if args.json:
                        print(json.dumps(row), flush=True)
    if not args.json:
        print_table(results)
    return 0


def print_table(results: list[dict]) -> None:
    """Markdown table: one row per configuration, Dr.Jit and PyTorch side by side."""
    by_key = {}
    for r in results:
        by_key.setdefault((r["grid"], r["rays"], r["samples"]), {})[r["impl"]] = r
    print("| grid | rays | samples | Dr.Jit fwd M/s | Dr.Jit fwd+bwd M/s | Dr.Jit peak MB "
          "| PyTorch fwd M/s | PyTorch fwd+bwd M/s | PyTorch peak MB | fwd+bwd ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (grid, rays, samples), row in sorted(by_key.items()):
        dj, pt = row.get("drjit"), row.get("torch")
        cells = [f"{grid}³", str(rays), str(samples)]
        for r in (dj, pt):
            cells += [str(r["fwd_msps"]), str(r["fwd_bwd_msps"]), str(r["peak_rss_growth_mb"])] \
                if r else ["", "", ""]
        ratio = f"{dj['fwd_bwd_msps'] / pt['fwd_bwd_msps']:.1f}×" if dj and pt else ""
        print("| " + " | ".join(cells + [ratio]) + " |")


if __name__ == "__main__":
    sys.exit(main())
