"""Load a scene: the Mitsuba XML, its sidecar, and what shadowcarve derives from them.

Call :func:`shadowcarve.backend.init` before :func:`load_scene`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..cameras import MITSUBA_TO_OPENGL, Intrinsics
from ..elements import Bounds, Light, Receiver
from ..errors import SceneError
from .meshes import ensure_meshes
from .sidecar import RenderSettings, Sidecar, load_sidecar

#: Margin added around the objects' box when the sidecar gives no bounds,
#: as a fraction of the box's largest extent.
BOUNDS_MARGIN = 0.1


@dataclass(frozen=True)
class CameraView:
    """One camera: intrinsics and an OpenGL camera-to-world matrix."""

    intrinsics: Intrinsics
    c2w: np.ndarray
    """Shape (4, 4)."""


@dataclass
class Scene:
    """A loaded scene, ready for synthesis."""

    path: Path
    """The scene file."""
    mi_scene: object
    """The ``mitsuba.Scene``."""
    lights: list[Light]
    """The scene's lights, in the order of ``emitters``."""
    emitters: list
    """The matching ``mitsuba.Emitter`` objects."""
    receivers: list[Receiver]
    """Known receivers (floor, walls)."""
    objects: list
    """The ``mitsuba.Shape`` objects to reconstruct."""
    cameras: list[CameraView]
    """Cameras, from the orbit or the file's sensors."""
    bounds: Bounds
    """Reconstruction box."""
    render: RenderSettings
    """RGB rendering settings."""


def _np(value) -> np.ndarray:
    return np.asarray(value, dtype=np.float64).reshape(-1)


def _rgb(value) -> tuple[float, float, float]:
    arr = _np(value)
    arr = np.repeat(arr, 3) if arr.size == 1 else arr[:3]
    return tuple(float(x) for x in arr)


def _matrix(transform) -> np.ndarray:
    return np.asarray(transform.matrix, dtype=np.float64).reshape(4, 4)


def light_from_emitter(emitter) -> Light:
    """Convert a Mitsuba point, spot or directional emitter.

    Raises
    ------
    SceneError
        For emitter types shadowcarve does not simulate (area, environment).
    """
    import mitsuba as mi

    kind = emitter.class_name()
    params = mi.traverse(emitter)
    if kind == "PointLight":
        return Light(type="point", position=tuple(_np(params["position"])),
                     intensity=_rgb(params["intensity.value"]))
    if kind == "SpotLight":
        m = _matrix(params["to_world"])
        axis = m[:3, 2] / np.linalg.norm(m[:3, 2])
        return Light(type="spot", position=tuple(m[:3, 3]), direction=tuple(axis),
                     intensity=_rgb(params["intensity.value"]),
                     cutoff_angle_deg=float(_np(params["cutoff_angle"])[0]),
                     beam_width_deg=float(_np(params["beam_width"])[0]))
    if kind == "DirectionalEmitter":
        m = _matrix(params["to_world"])
        return Light(type="directional", direction=tuple(m[:3, 2] / np.linalg.norm(m[:3, 2])),
                     intensity=_rgb(params["irradiance.value"]))
    raise SceneError(f"emitter {emitter.id()!r} is a {kind}; shadowcarve simulates point, "
                     "spot and directional lights only")


def receiver_from_shape(shape) -> Receiver:
    """A ``rectangle`` shape as a :class:`Receiver`."""
    import mitsuba as mi

    if shape.class_name() != "Rectangle":
        raise SceneError(f"receiver {shape.id()!r} is a {shape.class_name()}; "
                         "receivers must be rectangles")
    m = _matrix(mi.traverse(shape)["to_world"])
    return Receiver(name=shape.id(), center=tuple(m[:3, 3]), axis_u=tuple(m[:3, 0]),
                    axis_v=tuple(m[:3, 1]))


def camera_from_sensor(sensor) -> CameraView:
    """A Mitsuba perspective sensor in shadowcarve's OpenGL convention."""
    import mitsuba as mi

    if sensor.class_name() != "PerspectiveCamera":
        raise SceneError(f"sensor {sensor.id()!r} is a {sensor.class_name()}; "
                         "only perspective sensors are supported")
    params = mi.traverse(sensor)
    offsets = np.concatenate([_np(params["principal_point_offset_x"]),
                              _np(params["principal_point_offset_y"])])
    if np.any(offsets != 0):
        raise SceneError(f"sensor {sensor.id()!r}: principal point offsets are not supported")
    w, h = (int(x) for x in sensor.film().size())
    intr = Intrinsics.from_fov(w, h, float(_np(params["x_fov"])[0]))
    return CameraView(intr, _matrix(sensor.world_transform()) @ MITSUBA_TO_OPENGL)


def _count_sensors(path: Path) -> int:
    try:
        return len(ET.parse(path).getroot().findall(".//sensor"))
    except ET.ParseError as exc:
        raise SceneError(f"{path}: not valid XML: {exc}") from None


def _cameras(path: Path, sidecar: Sidecar, mi_scene, views: int | None,
             resolution: int | None) -> list[CameraView]:
    if sidecar.orbit is not None:
        orbit = sidecar.orbit
        if views is not None:
            orbit = type(orbit)(**{**orbit.__dict__, "views": int(views)})
        cam = sidecar.camera
        intr = Intrinsics.from_fov(cam.width, cam.height, cam.fov_deg)
        cameras = [CameraView(intr, pose) for pose in orbit.poses()]
    else:
        if views is not None:
            raise SceneError(f"{path}: --views needs an [orbit] in {path.with_suffix('.toml').name}")
        if _count_sensors(path) == 0:
            raise SceneError(f"{path}: no cameras: add <sensor> elements or an [orbit] "
                             f"table to {path.with_suffix('.toml').name}")
        cameras = [camera_from_sensor(s) for s in mi_scene.sensors()]
    if resolution is not None:
        cameras = [CameraView(c.intrinsics.scaled(int(resolution), max(1, round(
            resolution * c.intrinsics.h / c.intrinsics.w))), c.c2w) for c in cameras]
    return cameras


def load_scene(path, views: int | None = None, resolution: int | None = None) -> Scene:
    """Load ``path`` (a Mitsuba 3 XML file) and its sidecar.

    Parameters
    ----------
    path
        Scene file.
    views
        Override the orbit's number of cameras.
    resolution
        Override the image width (height keeps the aspect ratio).

    Raises
    ------
    SceneError
        With a one-line message for anything shadowcarve cannot use.
    """
    import mitsuba as mi

    path = Path(path)
    if not path.is_file():
        raise SceneError(f"scene file {path} does not exist")
    sidecar = load_sidecar(path)
    ensure_meshes(path.parent, sidecar.generate)
    try:
        mi_scene = mi.load_file(str(path))
    except Exception as exc:  # Mitsuba raises RuntimeError with a multi-line message
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SceneError(f"{path}: Mitsuba cannot load it: {first}") from None

    shapes = {s.id(): s for s in mi_scene.shapes()}
    missing = [r for r in sidecar.receivers if r not in shapes]
    if missing:
        raise SceneError(f"{path}: receiver(s) {missing} are not shape ids in the scene "
                         f"(ids: {sorted(shapes)})")
    receivers = [receiver_from_shape(shapes[r]) for r in sidecar.receivers]
    objects = [s for s in mi_scene.shapes() if s.id() not in sidecar.receivers]
    if not objects:
        raise SceneError(f"{path}: no object to reconstruct (every shape is a receiver)")
    emitters = list(mi_scene.emitters())
    if not emitters:
        raise SceneError(f"{path}: the scene has no light")
    lights = [light_from_emitter(e) for e in emitters]

    if sidecar.bounds is not None:
        bounds = sidecar.bounds
    else:
        lo = np.min([_np(s.bbox().min) for s in objects], axis=0)
        hi = np.max([_np(s.bbox().max) for s in objects], axis=0)
        bounds = Bounds.around(lo, hi, BOUNDS_MARGIN)
    return Scene(path=path, mi_scene=mi_scene, lights=lights, emitters=emitters,
                 receivers=receivers, objects=objects,
                 cameras=_cameras(path, sidecar, mi_scene, views, resolution),
                 bounds=bounds, render=sidecar.render)


def object_mesh(shape) -> trimesh.Trimesh:
    """World-space triangle mesh of one object shape (spheres are tessellated)."""
    if shape.is_mesh():
        vertices = np.asarray(shape.vertex_positions_buffer(), np.float64).reshape(-1, 3)
        faces = np.asarray(shape.faces_buffer(), np.int64).reshape(-1, 3)
        # Mitsuba splits vertices along creases (a cube has 24); merge them back.
        return trimesh.Trimesh(vertices, faces, process=True)
    if shape.class_name() == "Sphere":
        bbox = shape.bbox()
        lo, hi = _np(bbox.min), _np(bbox.max)
        mesh = trimesh.creation.icosphere(subdivisions=5, radius=float(hi[0] - lo[0]) / 2)
        mesh.apply_translation((lo + hi) / 2)
        return mesh
    raise SceneError(f"shape {shape.id()!r} ({shape.class_name()}) has no mesh for the "
                     "ground truth; use a mesh, a rectangle, a cube or a sphere")


def ground_truth_mesh(scene: Scene) -> trimesh.Trimesh:
    """All objects as one mesh (the pieces are disjoint), world coordinates."""
    return trimesh.util.concatenate([object_mesh(s) for s in scene.objects])
