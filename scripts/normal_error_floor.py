"""How fine a surface must be for a normal-error target: the view metrics of the truth itself.

The view metrics (``shadowcarve.fitting.view_metrics``) compare normals that are finite
differences of depth maps, pixel by pixel. This script scores the ground truth's own
depth map after it has lost detail in two ways a reconstruction does: blurred by a
Gaussian of ``sigma`` pixels, and resolved only at ``f`` times the pixel size (resized
down by ``f`` with anti-aliasing and back up, bilinear). It also splits the silhouette into
the pixels at depth steps (where the depth changes by more than 5 % of its range to a
neighbour, and their neighbours) and the rest, and with ``--run`` scores that run's mesh
on both parts. Usage::

    python scripts/normal_error_floor.py data/ds_cactus [--run runs/ds_cactus]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy import ndimage
from skimage.transform import resize

#: A pixel is at a depth step when its depth gradient exceeds this share of the range.
STEP_SHARE = 0.05


def step_pixels(z: np.ndarray) -> np.ndarray:
    """Pixels at depth steps and their neighbours, bool (h, w)."""
    gy, gx = np.gradient(z)
    steep = np.hypot(gx, gy) > STEP_SHARE * float(z.max() - z.min())
    return ndimage.binary_dilation(steep, iterations=1)


def coarsened(z: np.ndarray, factor: float) -> np.ndarray:
    """``z`` resolved at ``factor`` times its pixel size, back at its own size (h, w)."""
    small = resize(z, (round(z.shape[0] / factor), round(z.shape[1] / factor)),
                   order=1, anti_aliasing=True)
    return resize(small, z.shape, order=1, anti_aliasing=False)


def angle_map(z: np.ndarray, z_gt: np.ndarray, intr) -> np.ndarray:
    """Per-pixel angle in degrees between the normals of two depth maps (h, w)."""
    from shadowcarve.fitting.view_metrics import normals_from_depth

    n, n_gt = normals_from_depth(z, intr), normals_from_depth(z_gt, intr)
    return np.degrees(np.arccos(np.clip(np.sum(n * n_gt, -1), -1.0, 1.0)))


def _mean(values: np.ndarray, where: np.ndarray) -> float:
    """Mean of ``values[where]``; NaN where nothing is selected."""
    return float(values[where].mean()) if where.any() else float("nan")


def rows(z_gt: np.ndarray, sil: np.ndarray, intr, run_depth: np.ndarray | None = None):
    """(what, depth error, normal error all / at steps / elsewhere) per degraded truth."""
    steps = step_pixels(z_gt) & sil
    span = float(z_gt.max() - z_gt.min()) or 1.0
    cases = [(f"truth blurred, sigma {s:g} px", ndimage.gaussian_filter(z_gt, s))
             for s in (0.5, 1.0, 2.0)]
    cases += [(f"truth at {f:g}x the pixel size", coarsened(z_gt, f)) for f in (2, 3)]
    if run_depth is not None:
        cases.append(("the run's mesh", run_depth))
    out = []
    for what, z in cases:
        a = angle_map(z, z_gt, intr)
        out.append((what, _mean(np.abs(z - z_gt), sil) / span, _mean(a, sil),
                    _mean(a, steps), _mean(a, sil & ~steps)))
    return out, float(steps.sum() / max(sil.sum(), 1))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("dataset", type=Path, help="a dataset with a view ground truth")
    parser.add_argument("--run", type=Path, help="a run folder of this dataset (its mesh.ply)")
    args = parser.parse_args(argv)

    import trimesh

    from shadowcarve.backend import init
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.view_metrics import mesh_z_depth, view_truth

    init("cpu")
    ds = load_dataset(args.dataset)
    z_gt, sil = view_truth(ds)
    frame = ds.view_gt.get("camera_frame", 0)
    run_depth = None
    if args.run is not None:
        run_depth = mesh_z_depth(trimesh.load(args.run / "mesh.ply", force="mesh"), ds, frame)
    table, share = rows(z_gt, sil, ds.frames[frame].intrinsics, run_depth)
    print(f"{args.dataset}: {share:.0%} of the silhouette's pixels are at depth steps\n")
    print("| depth map | depth error | normal error | at depth steps | elsewhere |")
    print("|---|---|---|---|---|")
    for what, depth, normal, at_steps, elsewhere in table:
        print(f"| {what} | {depth:.3f} | {normal:.1f}° | {at_steps:.1f}° | {elsewhere:.1f}° |")


if __name__ == "__main__":
    main()
