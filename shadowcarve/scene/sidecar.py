"""The TOML sidecar: what shadowcarve needs beyond Mitsuba's vocabulary.

Mitsuba 3 rejects unknown properties in a scene file, so ``scene.xml`` stays a
plain Mitsuba scene and ``scene.toml`` beside it says which shapes are known
receivers, where the cameras are, the image size, optional reconstruction
bounds, and which meshes to generate on demand. See ``docs/scenes.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..cameras import Orbit
from ..elements import Bounds
from ..errors import SceneError
from ..tomlfile import read_toml


@dataclass(frozen=True)
class CameraSettings:
    """Image size and field of view for orbit cameras."""

    width: int = 128
    """Image width in pixels."""
    height: int = 128
    """Image height in pixels."""
    fov_deg: float = 40.0
    """Horizontal field of view in degrees."""


@dataclass(frozen=True)
class RenderSettings:
    """How the RGB images (what a real capture would give) are rendered."""

    exposure: float = 1.0
    """Linear scale applied before the sRGB curve."""
    ambient: float = 0.0
    """Uniform ambient radiance added to every surface, times its albedo."""
    noise: float = 0.0
    """Standard deviation of Gaussian sensor noise on the 8-bit images, as a fraction of
    full scale (0.02 is about 5 grey levels); seeded per frame, so synthesis stays
    deterministic. Masks are exact either way."""


@dataclass(frozen=True)
class Sidecar:
    """Everything ``scene.toml`` can say. All of it is optional."""

    receivers: tuple[str, ...] = ()
    """Ids of the shapes that are known receivers (floor, walls), not to be reconstructed."""
    generate: dict[str, str] = field(default_factory=dict)
    """Mesh path (relative to the scene file) -> generator name, built when missing."""
    camera: CameraSettings = CameraSettings()
    """Image size and field of view of orbit cameras."""
    orbit: Orbit | None = None
    """A camera orbit; when absent the scene file's own sensors are used."""
    bounds: Bounds | None = None
    """Reconstruction box; when absent it is derived."""
    render: RenderSettings = RenderSettings()
    """RGB rendering settings."""


_KNOWN = {
    "": {"receivers", "generate", "camera", "orbit", "bounds", "render"},
    "camera": {"width", "height", "fov_deg"},
    "orbit": {"views", "radius", "elevation_deg", "target", "up"},
    "bounds": {"min", "max"},
    "render": {"exposure", "ambient", "noise"},
}


def _check_keys(table: dict, section: str, path: Path) -> None:
    unknown = set(table) - _KNOWN[section]
    if unknown:
        where = f"[{section}]" if section else "top level"
        raise SceneError(f"{path}: unknown key(s) {sorted(unknown)} in {where}; "
                         f"known: {sorted(_KNOWN[section])}")


def sidecar_path(scene_path: Path) -> Path:
    """``scene.xml`` -> ``scene.toml``."""
    return scene_path.with_suffix(".toml")


def load_sidecar(scene_path: Path) -> Sidecar:
    """Read the sidecar of ``scene_path``; a missing sidecar means all defaults.

    Raises
    ------
    SceneError
        On TOML syntax errors, unknown keys or invalid values.
    """
    path = sidecar_path(scene_path)
    if not path.is_file():
        return Sidecar()
    data = read_toml(path, SceneError)
    _check_keys(data, "", path)
    for section in ("camera", "orbit", "bounds", "render"):
        if section in data:
            _check_keys(data[section], section, path)
    try:
        orbit = None
        if "orbit" in data:
            o = data["orbit"]
            orbit = Orbit(views=int(o.get("views", 100)), radius=float(o.get("radius", 3.0)),
                          elevation_deg=tuple(o.get("elevation_deg", (10.0, 60.0))),
                          target=tuple(o.get("target", (0.0, 0.0, 0.0))),
                          up=tuple(o.get("up", (0.0, 1.0, 0.0))))
            if orbit.views < 1 or orbit.radius <= 0:
                raise ValueError("orbit needs views >= 1 and radius > 0")
        bounds = None
        if "bounds" in data:
            bounds = Bounds.from_json([data["bounds"]["min"], data["bounds"]["max"]])
        camera = CameraSettings(**data.get("camera", {}))
        if camera.width < 1 or camera.height < 1 or not 0 < camera.fov_deg < 180:
            raise ValueError("camera needs width, height >= 1 and 0 < fov_deg < 180")
        return Sidecar(receivers=tuple(data.get("receivers", ())),
                       generate=dict(data.get("generate", {})), camera=camera, orbit=orbit,
                       bounds=bounds, render=RenderSettings(**data.get("render", {})))
    except (KeyError, TypeError, ValueError) as exc:
        raise SceneError(f"{path}: {exc}") from None
