"""``shadowcarve import``: posed photos of a real capture -> a shadow dataset.

What the photos cannot say is supplied or estimated here:

- the **light**: a point light at the centre of one photo's camera (the seed filmed
  its first frames from beside the flashlight and used the first frame's pose), or
  a position given in the poses' coordinates. The photos taken for the light are
  not used as views.
- the **floor**: a plane fitted by RANSAC to COLMAP's sparse points (the dominant
  plane of a table-top capture), or given as ``n . x + d = 0``, or none.
- the **bounds**: the box of COLMAP's sparse points that stand on the floor and that
  most photos see (the object in the middle of every view), or given, or none (the
  fit then carves a box from the masks, which with one light is loose).
- the **scale** is the poses' own (COLMAP's is arbitrary): nothing in a fit depends
  on it, since all lengths are relative to the bounds and in voxels.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cameras import in_image, pixel_rays, project
from ..elements import Bounds, Light, Receiver
from ..errors import DatasetError
from ..model.rays import receiver_distance
from . import images
from .capture import CapturePoses
from .dataset import Dataset, Frame, write_transforms
from .masks import gray_histogram, normalised_gray, otsu_level, shadow_mask

#: Floor half-size as a multiple of the cameras' spread: a receiver without edges in view.
FLOOR_EXTENT = 100.0


@dataclass(frozen=True)
class ImportConfig:
    """How photos become masks and where the light and the floor are."""

    threshold: str | float = "otsu"
    """``"otsu"`` (one level from all photos), ``"otsu-per-image"``, or a gray level 0-255
    below which a pixel is shadow."""
    clean_px: int = 1
    """Radius of the morphological clean-up of each mask, pixels (0: none)."""
    light_frame: int | None = 0
    """Photo (in name order) whose camera centre is the light; None with ``light_position``."""
    light_position: tuple[float, float, float] | None = None
    """Explicit point-light position in the poses' coordinates (overrides ``light_frame``)."""
    skip_frames: int | None = None
    """First photos (in name order) not used as views; default: the light photo, if any."""
    floor: str | tuple[float, float, float, float] = "auto"
    """``"auto"`` (RANSAC on the sparse points), ``"none"``, or (nx, ny, nz, d)."""
    bounds: str | list = "auto"
    """Reconstruction box ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``; ``"auto"``: the box of
    the sparse points above the floor that most photos see (none without points, and
    the fit carves one); ``"none"``: let the fit carve it."""
    falloff: bool = True
    """With a floor, divide each photo by the light's irradiance on the floor (cos / r^2)
    before thresholding: a flashlight's fall-off darkens far floor like a shadow."""
    gt_mesh: Path | None = None
    """A ground-truth mesh in the poses' coordinates (e.g. a scan), copied for evaluation."""


def fit_plane(points: np.ndarray, seed: int = 0, iterations: int = 500):
    """The dominant plane of a point cloud, by RANSAC and a least-squares refit.

    Returns
    -------
    normal : numpy.ndarray, shape (3,)
        Unit normal.
    d : float
        Offset: the plane is ``normal . x + d = 0``.
    inliers : float
        Fraction of the points within the inlier distance.
    """
    if points is None or len(points) < 3:
        raise DatasetError("cannot fit a floor: the model has fewer than 3 sparse points; "
                           "give --floor NX NY NZ D or --floor none")
    rng = np.random.default_rng(seed)
    lo, hi = np.percentile(points, [5, 95], axis=0)
    tol = 0.005 * float(np.linalg.norm(hi - lo))
    best = np.zeros(len(points), bool)
    for _ in range(iterations):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-12:
            continue
        n /= np.linalg.norm(n)
        inside = np.abs((points - a) @ n) < tol
        if inside.sum() > best.sum():
            best = inside
    centre = points[best].mean(axis=0)
    normal = np.linalg.svd(points[best] - centre)[2][-1]
    return normal, -float(normal @ centre), float(best.mean())


def floor_receiver(normal, d: float, cameras: np.ndarray) -> Receiver:
    """A (practically unbounded) floor ``normal . x + d = 0`` facing the cameras."""
    normal = np.asarray(normal, float)
    normal, d = normal / np.linalg.norm(normal), d / np.linalg.norm(normal)
    if np.median(cameras @ normal + d) < 0:
        normal, d = -normal, -d
    mean = cameras.mean(axis=0)
    centre = mean - (mean @ normal + d) * normal
    helper = np.eye(3)[np.argmin(np.abs(normal))]
    u = np.cross(helper, normal)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    size = FLOOR_EXTENT * float(np.max(np.linalg.norm(cameras - centre, axis=1)))
    return Receiver(name="floor", center=centre, axis_u=u * size, axis_v=v * size)


#: A sparse point belongs to the object when at least this fraction of the photos see it.
SEEN_BY = 0.5
#: Margin of the point-derived bounds, as a fraction of their largest extent.
POINTS_MARGIN = 0.1


def points_bounds(poses: CapturePoses, floor: Receiver | None) -> Bounds | None:
    """The box of the sparse points on the object: above the floor, inside most photos.

    The box reaches down to the floor (the object stands on it) and is grown by
    :data:`POINTS_MARGIN`. None when there are too few such points (fewer than 10).
    """
    if poses.points is None:
        return None
    pts = poses.points
    if floor is not None:
        lo, hi = np.percentile(pts, [5, 95], axis=0)
        height = (pts - np.asarray(floor.center)) @ floor.normal
        pts = pts[height > 0.01 * float(np.linalg.norm(hi - lo))]
    seen = np.zeros(len(pts))
    for c2w, intr in zip(poses.c2w, poses.intrinsics):
        uv = project(intr, c2w, pts)
        seen += in_image(intr, uv)
    pts = pts[seen >= SEEN_BY * len(poses.c2w)]
    if len(pts) < 10:
        return None
    if floor is not None:  # down to the object's footprint on the floor
        height = (pts - np.asarray(floor.center)) @ floor.normal
        pts = np.concatenate([pts, pts - height[:, None] * floor.normal])
    lo, hi = np.percentile(pts, [1, 99], axis=0)
    return Bounds.around(lo, hi, POINTS_MARGIN)


def floor_irradiance(intr, c2w: np.ndarray, floor: Receiver, light: Light) -> np.ndarray:
    """Relative irradiance ``cos / r^2`` of the light at each pixel's floor point, (h, w).

    NaN where the pixel's ray misses the floor's plane (in front of the camera).
    """
    origins, directions = pixel_rays(intr, c2w)
    n = floor.normal
    t = receiver_distance(origins, directions, [floor], bounded=False)
    hit = np.isfinite(t)
    points = origins + np.where(hit, t, 0.0)[:, None] * directions
    to_light, r = light.toward(points)
    cos = np.clip(to_light @ n, 0.0, None)
    return np.where(hit, cos / r**2, np.nan).reshape(intr.h, intr.w)


def check_size(poses: CapturePoses, k: int) -> None:
    """A photo must have the size its intrinsics say."""
    w, h = images.image_size(poses.images[k])
    intr = poses.intrinsics[k]
    if (w, h) != (intr.w, intr.h):
        raise DatasetError(f"{poses.images[k]} is {w}x{h}, the poses say {intr.w}x{intr.h}")


def choose_light(poses: CapturePoses, cfg: ImportConfig) -> tuple[Light, int]:
    """The point light, and how many leading photos are not views."""
    if cfg.light_position is not None:
        position, default_skip = cfg.light_position, 0
    elif cfg.light_frame is not None:
        if not 0 <= cfg.light_frame < len(poses.images):
            raise DatasetError(f"light frame {cfg.light_frame} is out of range "
                               f"(there are {len(poses.images)} photos)")
        position, default_skip = poses.c2w[cfg.light_frame][:3, 3], cfg.light_frame + 1
    else:
        raise DatasetError("no light: give a light frame or a light position")
    skip = default_skip if cfg.skip_frames is None else cfg.skip_frames
    if skip >= len(poses.images):
        raise DatasetError(f"skipping {skip} photos leaves no views")
    return Light(type="point", position=tuple(float(x) for x in position)), skip


def import_capture(poses: CapturePoses, cfg: ImportConfig, out, progress=None) -> Dataset:
    """Threshold every photo into a mask and write the dataset to ``out``.

    Parameters
    ----------
    poses
        The posed photos (:func:`~shadowcarve.data.capture.read_colmap` or
        :func:`~shadowcarve.data.capture.read_nerfstudio`).
    cfg
        Masks, light and floor.
    out
        Dataset folder (created); the photos are copied into ``out/images``.
    progress
        Optional callable ``progress(done, total)``.
    """
    root = Path(out)
    light, skip = choose_light(poses, cfg)
    cameras = poses.c2w[:, :3, 3]
    if cfg.floor == "none":
        receivers = []
    elif cfg.floor == "auto":
        normal, d, _ = fit_plane(poses.points)
        receivers = [floor_receiver(normal, d, cameras)]
    else:
        receivers = [floor_receiver(cfg.floor[:3], float(cfg.floor[3]), cameras)]
    views = list(range(skip, len(poses.images)))
    for k in views:
        check_size(poses, k)

    def gray(k: int) -> np.ndarray:
        irradiance = floor_irradiance(poses.intrinsics[k], poses.c2w[k], receivers[0], light) \
            if cfg.falloff and receivers else None
        return normalised_gray(images.read_rgb(poses.images[k]), irradiance)

    if cfg.threshold == "otsu":  # one level from the pooled histogram (a first pass)
        level = otsu_level(sum(gray_histogram(gray(k)) for k in views))
    frames = []
    (root / "images").mkdir(parents=True, exist_ok=True)
    for done, k in enumerate(views):
        src = poses.images[k]
        g = gray(k)
        if cfg.threshold == "otsu-per-image":
            level = otsu_level(gray_histogram(g))
        elif not isinstance(cfg.threshold, str):
            level = float(cfg.threshold)
        name = f"{len(frames):04d}_{src.stem}"
        shutil.copyfile(src, root / "images" / f"{name}{src.suffix}")
        images.write_mask(root / "masks" / f"{name}.png", shadow_mask(g, level, cfg.clean_px))
        frames.append(Frame(c2w=poses.c2w[k], light_index=0, intrinsics=poses.intrinsics[k],
                            shadow_mask_path=f"masks/{name}.png",
                            file_path=f"images/{name}{src.suffix}", camera_index=len(frames)))
        if progress is not None:
            progress(done + 1, len(views))
    gt_path = None
    if cfg.gt_mesh is not None:
        gt_path = "gt_mesh" + Path(cfg.gt_mesh).suffix
        shutil.copyfile(cfg.gt_mesh, root / gt_path)
    if cfg.bounds == "auto":
        bounds = points_bounds(poses, receivers[0] if receivers else None)
    else:
        bounds = None if cfg.bounds == "none" else Bounds.from_json(cfg.bounds)
    dataset = Dataset(root=root, intrinsics=frames[0].intrinsics, lights=[light], frames=frames,
                      bounds=bounds, receivers=receivers, gt_mesh_path=gt_path)
    write_transforms(dataset)
    return dataset
