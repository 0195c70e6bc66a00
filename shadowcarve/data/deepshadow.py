"""DeepShadow's published datasets (Karnieli et al., ECCV 2022) as shadowcarve datasets.

A scene folder holds ``params.json`` (``focal_length`` in pixels, ``cam_location_*``),
``all_object_lights.txt`` (``name x y z`` per point light, world coordinates, used as
given), ``0/<name>_shadow1.png`` per light (white = lit, grey at edges) and the ground
truth ``0/<base>_depth.exr`` (z-depth in channel R), ``_normal.png`` and
``_silhouette.png``. One camera at ``cam_location`` looks down world -Z with image up =
world +Y; DeepShadow projects a point to pixel *index* ``u = f x / z + w / 2``, so with
pixel centres at ``i + 0.5`` the principal point is ``w / 2 + 0.5``.

The floor is the plane z = cam_z - (the depth map's far value) when enough of the image
sees that far value (an object on a floor); otherwise the relief fills the frame and
there is no receiver (relief mode, docs/peers.md). Bounds are the view frustum between
the floor (or the deepest point) and the nearest depth, with a margin; in relief mode
they also reach beyond the view as far as a relief of the seen height can stand and
still shadow the view (:func:`shadow_reach`): the unseen surface there casts shadows
into the frame, so the box's sides are not assumed empty.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import trimesh

from ..cameras import Intrinsics
from ..elements import Bounds, Light, Receiver
from ..errors import DatasetError
from . import images
from .dataset import Dataset, Frame, write_transforms

#: The floor exists when at least this share of pixels lie within FLOOR_TOLERANCE of the
#: depth map's far value (a plane seen square-on has one depth).
FLOOR_SHARE = 0.1
FLOOR_TOLERANCE = 1e-3
#: Margin of the bounds, as a fraction of the depth range.
MARGIN = 0.1


def read_z_depth(path: Path) -> np.ndarray:
    """The EXR's R channel (or else its first channel), float32 (h, w).

    OpenEXR groups R, G, B (and A) into one ``RGB`` or ``RGBA`` channel of shape
    (h, w, 3 or 4); a lone channel (``R``, ``Z``, ``depth.V``) is (h, w)."""
    import OpenEXR

    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            name = next((c for c in ("RGB", "RGBA", "R") if c in channels), None)
            pixels = channels[name or next(iter(channels))].pixels
            z = np.asarray(pixels, np.float32)
    except Exception as exc:  # OpenEXR raises several types for unreadable files
        raise DatasetError(f"cannot read {path}: {exc}") from None
    return z if z.ndim == 2 else z[..., 0]


def _lights(path: Path) -> list[tuple[str, tuple]]:
    out = []
    for n, line in enumerate(path.read_text().splitlines()):
        parts = line.split()
        if not parts:
            continue
        try:
            out.append((parts[0], tuple(float(x) for x in parts[1:4])))
            if len(parts) < 4:
                raise ValueError
        except ValueError:
            raise DatasetError(f"{path}:{n + 1}: expected 'name x y z'") from None
    if not out:
        raise DatasetError(f"{path}: no light")
    return out


def floor_depth(z: np.ndarray) -> float | None:
    """The depth of a floor seen square-on (the far value held by many pixels), or None."""
    far = float(z.max())
    share = float(np.mean(z >= far - FLOOR_TOLERANCE * max(far - float(z.min()), 1e-9)))
    return far if share >= FLOOR_SHARE else None


def shadow_reach(lights: np.ndarray, z_low: float, height: float, foot: np.ndarray) -> np.ndarray:
    """How far beyond the view (x, y) a relief of ``height`` above ``z_low`` can stand and
    still cast a shadow into it: the relief's height times the lowest light's run over
    rise, at most the view's own half extent ``foot`` again."""
    rise = np.maximum(lights[:, 2] - z_low, 1e-6)
    run = np.abs(lights[:, :2]) / rise[:, None]
    return np.minimum(height * run.max(axis=0), foot)


def import_deepshadow(src, out) -> Dataset:
    """Convert the DeepShadow scene folder ``src`` into a dataset in ``out``.

    Raises
    ------
    DatasetError
        One line naming what is missing or malformed.
    """
    src, out = Path(src), Path(out)
    params_path = src / "params.json"
    if not params_path.is_file():
        raise DatasetError(f"{src}: not a DeepShadow scene (no params.json)")
    try:
        params = json.loads(params_path.read_text())
        f = float(params["focal_length"])
        cam = np.array([float(params[f"cam_location_{a}"]) for a in "xyz"])
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{params_path}: {exc}") from None
    lights = _lights(src / "all_object_lights.txt")
    depth_files = sorted((src / "0").glob("*_depth.exr"))
    if not depth_files:
        raise DatasetError(f"{src}/0: no *_depth.exr")
    base = depth_files[0].name[:-len("_depth.exr")]
    z = read_z_depth(depth_files[0])
    h, w = z.shape
    seen = images.seen_surface(z)
    if not seen.any():
        raise DatasetError(f"{depth_files[0]}: no pixel sees a surface")
    z_seen = z[seen]  # the floor, the depth range and the bounds: surfaces only
    intr = Intrinsics(w=w, h=h, fl_x=f, fl_y=f, cx=w / 2 + 0.5, cy=h / 2 + 0.5)
    c2w = np.eye(4)
    c2w[:3, 3] = cam
    frames = []
    for k, (name, _) in enumerate(lights):
        png = src / "0" / f"{name}_shadow1.png"
        if not png.is_file():
            raise DatasetError(f"{png} does not exist")
        lit = images.read_gray(png)
        if lit.shape != (h, w):
            raise DatasetError(f"{png} is {lit.shape[1]}x{lit.shape[0]}, expected {w}x{h}")
        rel = f"masks/l{k:02d}.png"
        images.write_mask(out / rel, lit < 128)  # white = lit; the middle grey splits
        frames.append(Frame(c2w=c2w, light_index=k, shadow_mask_path=rel, intrinsics=intr,
                            camera_index=0))
    view_gt = {"camera_frame": 0, "z_depth_path": "gt/z_depth.exr"}
    images.write_depth(out / view_gt["z_depth_path"], z)
    for key, suffix in (("silhouette_path", "_silhouette.png"), ("normal_path", "_normal.png")):
        if (src / "0" / f"{base}{suffix}").is_file():
            view_gt[key] = f"gt/{suffix[1:]}"
            shutil.copyfile(src / "0" / f"{base}{suffix}", out / view_gt[key])
    far = floor_depth(z_seen)
    near, deep = float(z_seen.min()), float(z_seen.max())
    margin = MARGIN * (deep - near)
    receivers, bottom = [], cam[2] - deep - margin
    half = np.array([w, h]) / 2 / f  # the frustum's half extent per unit depth
    if far is not None:
        extent = 4 * far * half.max()
        receivers = [Receiver("floor", (cam[0], cam[1], cam[2] - far), (extent, 0, 0),
                              (0, extent, 0))]
        bottom = cam[2] - far
    foot = (deep + margin) * half
    if far is None:  # relief mode: the box reaches as far as shadows cast into the view come from
        foot = foot + shadow_reach(np.array([p for _, p in lights]), cam[2] - deep,
                                   deep - near, foot)
    bounds = Bounds((cam[0] - foot[0], cam[1] - foot[1], bottom),
                    (cam[0] + foot[0], cam[1] + foot[1], cam[2] - near + margin))
    ds = Dataset(root=out, intrinsics=intr,
                 lights=[Light(type="point", position=p, intensity=(1.0, 1.0, 1.0))
                         for _, p in lights],
                 frames=frames, bounds=bounds, receivers=receivers, view_gt=view_gt)
    write_transforms(ds)
    return ds


def heightfield_mesh(z: np.ndarray, intr: Intrinsics, cam: np.ndarray) -> trimesh.Trimesh:
    """The surface a z-depth map (h, w) shows from a camera at ``cam`` looking down -Z:
    one vertex per pixel centre, two triangles per pixel square (open, no sides)."""
    h, w = z.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    points = np.stack([cam[0] + (u - intr.cx) / intr.fl_x * z,
                       cam[1] - (v - intr.cy) / intr.fl_y * z, cam[2] - z], -1).reshape(-1, 3)
    idx = np.arange(h * w).reshape(h, w)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    faces = np.concatenate([np.stack([a, d, c], -1).reshape(-1, 3),
                            np.stack([a, c, b], -1).reshape(-1, 3)])
    return trimesh.Trimesh(points, faces, process=False)
