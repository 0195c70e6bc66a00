"""Camera poses of a real capture: a COLMAP sparse model or a nerfstudio ``transforms.json``.

Both are turned into OpenGL camera-to-world matrices (the dataset's convention) and
pinhole intrinsics. Lens distortion is not modelled: undistort the images first
(``colmap image_undistorter``, or nerfstudio's processing, which does it).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cameras import Intrinsics
from ..errors import DatasetError
from .dataset import check_rigid

#: OpenCV/COLMAP camera space (+X right, +Y down, +Z forward) to OpenGL (+Y up, -Z forward).
OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])
#: COLMAP camera models without distortion (params: f | fx fy, cx, cy).
PINHOLE_MODELS = ("SIMPLE_PINHOLE", "PINHOLE")
#: nerfstudio's distortion keys; any non-zero one means the images need undistorting.
DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")


@dataclass
class CapturePoses:
    """Posed photos, sorted by file name (the order they were taken in, for video frames)."""

    images: list[Path]
    """Absolute paths of the photos, length N."""
    c2w: np.ndarray
    """OpenGL camera-to-world matrices, shape (N, 4, 4)."""
    intrinsics: list[Intrinsics]
    """Pinhole intrinsics per photo, length N."""
    points: np.ndarray | None = None
    """Sparse scene points (COLMAP's ``points3D``), shape (M, 3), or None."""


def read_colmap(model_dir, images_dir) -> CapturePoses:
    """Read a COLMAP sparse model (``cameras``, ``images``, ``points3D``; .bin or .txt).

    Parameters
    ----------
    model_dir
        Folder of the model, e.g. ``sparse/0``.
    images_dir
        Folder the model's image names are relative to.
    """
    import pycolmap

    model_dir, images_dir = Path(model_dir), Path(images_dir)
    if not model_dir.is_dir():
        raise DatasetError(f"COLMAP model folder {model_dir} does not exist")
    try:
        rec = pycolmap.Reconstruction(str(model_dir))
    except Exception as exc:  # pycolmap raises its own types for unreadable models
        raise DatasetError(f"{model_dir}: cannot read the COLMAP model: {exc}") from None
    posed = sorted((im for im in rec.images.values() if im.has_pose), key=lambda im: im.name)
    if not posed:
        raise DatasetError(f"{model_dir}: the COLMAP model has no posed images")
    c2w, intrinsics, paths = [], [], []
    for im in posed:
        cam = im.camera
        if cam.model_name not in PINHOLE_MODELS:
            raise DatasetError(f"{model_dir}: image {im.name} uses the {cam.model_name} camera "
                               "model; undistort first (colmap image_undistorter) so that it "
                               f"is one of {PINHOLE_MODELS}")
        intrinsics.append(Intrinsics(w=int(cam.width), h=int(cam.height),
                                     fl_x=float(cam.focal_length_x),
                                     fl_y=float(cam.focal_length_y),
                                     cx=float(cam.principal_point_x),
                                     cy=float(cam.principal_point_y)))
        w2c = np.eye(4)
        # A method since pycolmap 3.12's rigs and frames (a property before).
        pose = im.cam_from_world() if callable(im.cam_from_world) else im.cam_from_world
        w2c[:3] = np.asarray(pose.matrix())
        c2w.append(np.linalg.inv(w2c) @ OPENCV_TO_OPENGL)
        paths.append(_existing(images_dir / im.name))
    points = np.array([p.xyz for p in rec.points3D.values()]).reshape(-1, 3)
    return CapturePoses(images=paths, c2w=np.stack(c2w), intrinsics=intrinsics,
                        points=points if len(points) else None)


def write_colmap(poses: CapturePoses, model_dir) -> None:
    """Write posed photos as a COLMAP model (PINHOLE cameras), the inverse of :func:`read_colmap`.

    For synthetic studies of the COLMAP path; image names are the photos' file names
    and ``poses.points`` become ``points3D`` (without tracks).
    """
    import pycolmap

    rec = pycolmap.Reconstruction()
    cameras: dict[Intrinsics, int] = {}
    for i, (path, c2w, intr) in enumerate(zip(poses.images, poses.c2w, poses.intrinsics)):
        if intr not in cameras:
            cameras[intr] = len(cameras) + 1
            cam = pycolmap.Camera.create_from_model_name(cameras[intr], "PINHOLE", 1.0,
                                                         intr.w, intr.h)
            cam.params = [intr.fl_x, intr.fl_y, intr.cx, intr.cy]
            rec.add_camera_with_trivial_rig(cam)
        w2c = np.linalg.inv(np.asarray(c2w) @ OPENCV_TO_OPENGL)
        image = pycolmap.Image(name=Path(path).name, camera_id=cameras[intr], image_id=i + 1)
        rec.add_image_with_trivial_frame(
            image, pycolmap.Rigid3d(pycolmap.Rotation3d(w2c[:3, :3]), w2c[:3, 3]))
    for p in (poses.points if poses.points is not None else []):
        rec.add_point3D(np.asarray(p, float), pycolmap.Track())
    Path(model_dir).mkdir(parents=True, exist_ok=True)
    rec.write(str(model_dir))


def read_nerfstudio(path) -> CapturePoses:
    """Read a nerfstudio ``transforms.json`` (OpenGL camera-to-world, pinhole intrinsics).

    ``path`` is the file or its folder; image paths are relative to that folder.
    Intrinsics may be global or per frame, as in nerfstudio.
    """
    path = Path(path)
    path = path / "transforms.json" if path.is_dir() else path
    if not path.is_file():
        raise DatasetError(f"{path} does not exist")
    try:
        meta = json.loads(path.read_text())
        frames = meta["frames"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise DatasetError(f"{path}: not a nerfstudio transforms.json ({exc})") from None
    if not frames:
        raise DatasetError(f"{path}: no frames")
    rows = []
    for i, frame in enumerate(frames):
        values = {**meta, **frame}
        what = f"{path} frame {i}"
        if any(float(values.get(k, 0.0)) != 0.0 for k in DISTORTION_KEYS):
            raise DatasetError(f"{what}: has lens distortion; undistort the images first")
        try:
            intr = Intrinsics(w=int(values["w"]), h=int(values["h"]),
                              fl_x=float(values["fl_x"]), fl_y=float(values["fl_y"]),
                              cx=float(values["cx"]), cy=float(values["cy"]))
            name = frame["file_path"]
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"{what}: missing or invalid {exc}") from None
        rows.append((name, check_rigid(frame["transform_matrix"], what), intr))
    rows.sort(key=lambda r: r[0])
    return CapturePoses(images=[_existing(path.parent / r[0]) for r in rows],
                        c2w=np.stack([r[1] for r in rows]), intrinsics=[r[2] for r in rows])


def _existing(path: Path) -> Path:
    if not path.is_file():
        raise DatasetError(f"image {path} does not exist")
    return path.resolve()
