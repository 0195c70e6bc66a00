"""The dataset format (``DIR/transforms.json``): reading, writing, validating.

The format is nerfstudio's ``transforms.json`` plus lights, receivers, bounds
and one frame per (camera, light) pair; ``docs/data_format.md`` is its
specification. Everything that reads a dataset goes through :func:`load_dataset`,
which checks it and fails with a one-line :class:`DatasetError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cameras import Intrinsics
from ..elements import MAX_COORD, Bounds, Light, Receiver
from ..errors import DatasetError
from ..files import write_atomic
from . import images

FORMAT_NAME = "shadowcarve"
FORMAT_VERSION = 1
DEPTH_CONVENTION = "ray_distance"
_INTRINSIC_KEYS = ("w", "h", "fl_x", "fl_y", "cx", "cy")


@dataclass(frozen=True)
class Frame:
    """One (camera, light) observation."""

    c2w: np.ndarray
    """OpenGL camera-to-world matrix, shape (4, 4)."""
    light_index: int
    """Index into :attr:`Dataset.lights`."""
    shadow_mask_path: str
    """Relative path of the 8-bit mask PNG (255 = in shadow)."""
    intrinsics: Intrinsics
    """This frame's camera intrinsics (the top-level ones unless overridden)."""
    depth_file_path: str | None = None
    """Relative path of the float32 EXR of ray distances (0 = no surface)."""
    file_path: str | None = None
    """Relative path of the RGB image."""
    camera_index: int | None = None
    """Frames of the same physical camera share this index."""


@dataclass
class Dataset:
    """A shadow dataset in memory; image files are read on demand."""

    root: Path
    """Folder holding ``transforms.json``; frame paths are relative to it."""
    intrinsics: Intrinsics
    """Default camera intrinsics."""
    lights: list[Light]
    frames: list[Frame]
    bounds: Bounds | None = None
    """Box known to contain the objects, if any."""
    receivers: list[Receiver] = field(default_factory=list)
    gt_mesh_path: str | None = None
    """Relative path of the ground-truth mesh (PLY, world coordinates)."""
    view_gt: dict | None = None
    """Ground truth seen from one camera (``view_ground_truth`` in transforms.json):
    ``camera_frame`` (the frame whose camera it is seen from), ``z_depth_path`` (EXR,
    depth along the camera's axis), optional ``silhouette_path`` (PNG, nonzero = object)
    and ``normal_path`` (PNG, kept as given)."""

    def mask(self, i: int) -> np.ndarray:
        """Frame ``i``'s shadow mask, bool, shape (h, w)."""
        return images.read_gray(self.root / self.frames[i].shadow_mask_path) > 127

    def masks(self) -> np.ndarray:
        """All masks stacked, bool, shape (frames, h, w) (frames must share a size)."""
        return np.stack([self.mask(i) for i in range(len(self.frames))])

    def depth(self, i: int) -> np.ndarray:
        """Frame ``i``'s depth (ray distance), float32, shape (h, w)."""
        path = self.frames[i].depth_file_path
        if path is None:
            raise DatasetError(f"frame {i} has no depth_file_path")
        return images.read_depth(self.root / path)


def _intrinsics_json(intr: Intrinsics) -> dict:
    return {k: getattr(intr, k) for k in _INTRINSIC_KEYS}


def to_json(ds: Dataset) -> dict:
    """The ``transforms.json`` object of a dataset."""
    out = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "camera_model": "OPENCV",
           **_intrinsics_json(ds.intrinsics), "depth_convention": DEPTH_CONVENTION,
           "lights": [light.to_json() for light in ds.lights],
           "receivers": [r.to_json() for r in ds.receivers]}
    if ds.bounds is not None:
        out["bounds"] = ds.bounds.to_json()
    if ds.gt_mesh_path is not None:
        out["gt_mesh_path"] = ds.gt_mesh_path
    if ds.view_gt is not None:
        out["view_ground_truth"] = ds.view_gt
    frames = []
    for f in ds.frames:
        obj = {"file_path": f.file_path, "shadow_mask_path": f.shadow_mask_path,
               "depth_file_path": f.depth_file_path,
               "transform_matrix": np.asarray(f.c2w, float).round(10).tolist(),
               "light_index": f.light_index, "camera_index": f.camera_index}
        if f.intrinsics != ds.intrinsics:
            obj.update(_intrinsics_json(f.intrinsics))
        frames.append({k: v for k, v in obj.items() if v is not None})
    out["frames"] = frames
    return out


def write_transforms(ds: Dataset) -> Path:
    """Write ``ds.root / transforms.json`` atomically and return its path."""
    path = Path(ds.root) / "transforms.json"
    write_atomic(path, json.dumps(to_json(ds), indent=1) + "\n")
    return path


def check_rigid(matrix, what: str) -> np.ndarray:
    """A 4x4 rigid transform as an array, or a :class:`DatasetError` saying why not."""
    try:
        m = np.asarray(matrix, dtype=np.float64)
    except (TypeError, ValueError):
        raise DatasetError(f"{what}: transform_matrix is not numeric") from None
    if m.shape != (4, 4) or not np.all(np.isfinite(m)) or np.any(np.abs(m) > MAX_COORD):
        raise DatasetError(f"{what}: transform_matrix must be 4x4 and finite, of at most "
                           f"{MAX_COORD:g} in magnitude (shape {m.shape})")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
        raise DatasetError(f"{what}: transform_matrix's last row must be [0, 0, 0, 1]")
    rot = m[:3, :3]
    det = np.linalg.det(rot)
    if abs(det) < 1e-8:
        raise DatasetError(f"{what}: transform_matrix is singular (det {det:.3g})")
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-4) or det < 0:
        raise DatasetError(f"{what}: transform_matrix is not rigid (rotation part not "
                           f"orthonormal with det +1; det {det:.4g})")
    return m


def _parse_intrinsics(obj: dict, base: Intrinsics | None, what: str) -> Intrinsics:
    values = {}
    for key in _INTRINSIC_KEYS:
        if key in obj:
            values[key] = obj[key]
        elif base is not None:
            values[key] = getattr(base, key)
        else:
            raise DatasetError(f"{what}: missing camera intrinsic {key!r}")
    try:
        intr = Intrinsics(w=int(values["w"]), h=int(values["h"]),
                          **{k: float(values[k]) for k in ("fl_x", "fl_y", "cx", "cy")})
    except (TypeError, ValueError):
        raise DatasetError(f"{what}: camera intrinsics must be numbers") from None
    if intr.w < 1 or intr.h < 1 or intr.fl_x <= 0 or intr.fl_y <= 0:
        raise DatasetError(f"{what}: need w, h >= 1 and focal lengths > 0")
    return intr


def _parse_frame(i: int, obj: dict, base: Intrinsics, n_lights: int) -> Frame:
    what = f"frame {i}"
    if not isinstance(obj, dict):
        raise DatasetError(f"{what}: must be an object")
    for key in ("transform_matrix", "shadow_mask_path"):
        if key not in obj:
            raise DatasetError(f"{what}: missing {key!r}")
    light_index = obj.get("light_index", 0)
    if isinstance(light_index, bool) or not isinstance(light_index, int) or \
            not 0 <= light_index < n_lights:
        raise DatasetError(f"{what}: light_index {light_index!r} is out of range "
                           f"(the dataset has {n_lights} light(s))")
    for key in ("shadow_mask_path", "depth_file_path", "file_path"):
        if key in obj and obj[key] is not None and not isinstance(obj[key], str):
            raise DatasetError(f"{what}: {key} must be a path (a string)")
    camera = obj.get("camera_index")
    if camera is not None and (isinstance(camera, bool) or not isinstance(camera, int)):
        raise DatasetError(f"{what}: camera_index must be an integer")
    return Frame(c2w=check_rigid(obj["transform_matrix"], what), light_index=light_index,
                 shadow_mask_path=str(obj["shadow_mask_path"]),
                 intrinsics=_parse_intrinsics(obj, base, what),
                 depth_file_path=obj.get("depth_file_path"), file_path=obj.get("file_path"),
                 camera_index=obj.get("camera_index"))


def _check_frame_files(root: Path, i: int, frame: Frame) -> None:
    intr = frame.intrinsics
    for key in ("shadow_mask_path", "depth_file_path", "file_path"):
        rel = getattr(frame, key)
        if rel is None:
            continue
        path = root / rel
        if not path.is_file():
            raise DatasetError(f"frame {i}: {key} {rel} does not exist")
        try:
            size = images.image_size(path)
        except Exception as exc:  # PIL/OpenEXR raise many types for corrupt files
            raise DatasetError(f"frame {i}: cannot read {rel}: {exc}") from None
        if size != (intr.w, intr.h):
            raise DatasetError(f"frame {i}: {rel} is {size[0]}x{size[1]}, "
                               f"expected {intr.w}x{intr.h}")
    values = np.unique(images.read_gray(root / frame.shadow_mask_path))
    if not np.all(np.isin(values, (0, 255))):
        raise DatasetError(f"frame {i}: mask {frame.shadow_mask_path} is not binary "
                           f"(values other than 0 and 255: {values[~np.isin(values, (0, 255))][:5].tolist()})")


def _parse_view_gt(obj, n_frames: int, path: Path) -> dict | None:
    if obj is None:
        return None
    if not isinstance(obj, dict) or not isinstance(obj.get("z_depth_path"), str):
        raise DatasetError(f"{path}: view_ground_truth must be an object with a z_depth_path")
    frame = obj.get("camera_frame", 0)
    if not isinstance(frame, int) or isinstance(frame, bool) or not 0 <= frame < n_frames:
        raise DatasetError(f"{path}: view_ground_truth.camera_frame {frame!r} is not a frame")
    for key in ("silhouette_path", "normal_path"):
        if key in obj and not isinstance(obj[key], str):
            raise DatasetError(f"{path}: view_ground_truth.{key} must be a path")
    return dict(obj)


def load_dataset(root, check_files: bool = True) -> Dataset:
    """Read and validate ``root/transforms.json``.

    Parameters
    ----------
    root
        Dataset folder.
    check_files
        Also check that every referenced file exists, has the right size and
        that masks are binary (reads every mask once).

    Raises
    ------
    DatasetError
        One line naming the first problem found.
    """
    root = Path(root)
    path = root / "transforms.json"
    if not path.is_file():
        raise DatasetError(f"{root} is not a dataset: {path} does not exist")
    try:
        obj = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: invalid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise DatasetError(f"{path}: must hold a JSON object")
    intr = _parse_intrinsics(obj, None, str(path))
    try:
        lights = [Light.from_json(x) for x in obj.get("lights", [])]
        receivers = [Receiver.from_json(x) for x in obj.get("receivers", [])]
        bounds = Bounds.from_json(obj["bounds"]) if "bounds" in obj else None
    except (AttributeError, KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: lights, receivers and bounds must be as docs/data_format.md "
                           f"says ({type(exc).__name__}: {exc})") from None
    if not lights:
        raise DatasetError(f"{path}: the dataset has no light ('lights' is missing or empty)")
    frames_json = obj.get("frames")
    if not isinstance(frames_json, list) or not frames_json:
        raise DatasetError(f"{path}: 'frames' is missing or empty")
    frames = [_parse_frame(i, f, intr, len(lights)) for i, f in enumerate(frames_json)]
    if not isinstance(obj.get("gt_mesh_path", ""), str):
        raise DatasetError(f"{path}: gt_mesh_path must be a path (a string)")
    ds = Dataset(root=root, intrinsics=intr, lights=lights, frames=frames, bounds=bounds,
                 receivers=receivers, gt_mesh_path=obj.get("gt_mesh_path"),
                 view_gt=_parse_view_gt(obj.get("view_ground_truth"), len(frames), path))
    if check_files:
        for i, frame in enumerate(frames):
            _check_frame_files(root, i, frame)
        if ds.gt_mesh_path is not None and not (root / ds.gt_mesh_path).is_file():
            raise DatasetError(f"{path}: gt_mesh_path {ds.gt_mesh_path} does not exist")
        for key in ("z_depth_path", "silhouette_path", "normal_path"):
            rel = (ds.view_gt or {}).get(key)
            if rel is not None and not (root / rel).is_file():
                raise DatasetError(f"{path}: view_ground_truth.{key} {rel} does not exist")
    return ds

