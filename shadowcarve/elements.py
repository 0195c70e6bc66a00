"""What a scene contains besides cameras: lights and known receivers.

These small records are shared by the scene loader, synthesis, the dataset
format and (later) the forward model, and convert to and from the JSON of
``transforms.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LIGHT_TYPES = ("point", "spot", "directional")


#: Largest coordinate magnitude taken as a position, direction or extent (world units):
#: anything beyond is a corrupt value, not a scene.
MAX_COORD = 1e6


def _vec(values, n: int = 3) -> tuple[float, ...]:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size != n or not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > MAX_COORD):
        raise ValueError(f"expected {n} finite numbers of at most {MAX_COORD:g} in magnitude, "
                         f"got {values!r}")
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class Light:
    """A delta light: point, spot or directional.

    Intensities are those of Mitsuba's plugins: radiant intensity (W/sr) for
    point and spot lights, irradiance (W/m^2) for directional lights.
    """

    type: str
    """``point``, ``spot`` or ``directional``."""
    position: tuple[float, float, float] | None = None
    """World position (point, spot)."""
    direction: tuple[float, float, float] | None = None
    """Direction the light travels in (directional, spot axis); normalised on construction."""
    intensity: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """RGB intensity (point, spot) or irradiance (directional)."""
    cutoff_angle_deg: float | None = None
    """Spot: half-angle beyond which there is no light."""
    beam_width_deg: float | None = None
    """Spot: half-angle of full intensity; Mitsuba blends smoothly to the cutoff."""

    def __post_init__(self):
        for key in ("position", "direction", "intensity"):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _vec(getattr(self, key)))
        if self.direction is not None:
            norm = float(np.linalg.norm(self.direction))
            if norm == 0:
                raise ValueError("light direction is the zero vector")
            object.__setattr__(self, "direction", tuple(x / norm for x in self.direction))
        if self.type not in LIGHT_TYPES:
            raise ValueError(f"unknown light type {self.type!r}; expected one of {LIGHT_TYPES}")
        if self.type in ("point", "spot") and self.position is None:
            raise ValueError(f"a {self.type} light needs a position")
        if self.type in ("directional", "spot") and self.direction is None:
            raise ValueError(f"a {self.type} light needs a direction")
        if self.type == "spot" and self.cutoff_angle_deg is None:
            raise ValueError("a spot light needs cutoff_angle_deg")

    def toward(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit directions from world points to the light, and the distances to it.

        Parameters
        ----------
        points : numpy.ndarray, shape (N, 3)

        Returns
        -------
        directions : numpy.ndarray, shape (N, 3)
        distances : numpy.ndarray, shape (N,)
            ``inf`` for a directional light.
        """
        points = np.asarray(points, float)
        if self.type == "directional":
            return (np.broadcast_to(-np.asarray(self.direction), points.shape),
                    np.full(len(points), np.inf))
        diff = np.asarray(self.position) - points
        length = np.linalg.norm(diff, axis=1)
        return diff / np.maximum(length, 1e-12)[:, None], length

    def in_cone(self, to_light: np.ndarray) -> np.ndarray:
        """Whether points whose unit directions toward the light are ``to_light`` (N, 3)
        lie inside its cone: always for point and directional lights; bool (N,)."""
        if self.type != "spot":
            return np.ones(len(to_light), bool)
        cos_cut = np.cos(np.radians(self.cutoff_angle_deg))
        return (-np.asarray(to_light) @ np.asarray(self.direction)) >= cos_cut

    def to_json(self) -> dict:
        out: dict = {"type": self.type}
        for key in ("position", "direction", "intensity", "cutoff_angle_deg", "beam_width_deg"):
            value = getattr(self, key)
            if value is not None:
                out[key] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_json(cls, obj: dict) -> "Light":
        kind = obj.get("type")
        return cls(
            type=kind,
            position=obj.get("position"),
            direction=obj.get("direction"),
            intensity=_vec(obj.get("intensity", (1.0, 1.0, 1.0))),
            cutoff_angle_deg=obj.get("cutoff_angle_deg"),
            beam_width_deg=obj.get("beam_width_deg"),
        )


@dataclass(frozen=True)
class Receiver:
    """A known planar receiver (a floor, a wall): a parallelogram.

    Points are ``center + a * axis_u + b * axis_v`` for ``a, b`` in [-1, 1].
    """

    name: str
    """The shape's id in the scene."""
    center: tuple[float, float, float]
    axis_u: tuple[float, float, float]
    """Half-edge vector."""
    axis_v: tuple[float, float, float]
    """Half-edge vector."""
    type: str = "rectangle"

    def __post_init__(self):
        for key in ("center", "axis_u", "axis_v"):
            object.__setattr__(self, key, _vec(getattr(self, key)))

    @property
    def normal(self) -> np.ndarray:
        """Unit normal ``axis_u x axis_v``, shape (3,)."""
        n = np.cross(self.axis_u, self.axis_v)
        return n / np.linalg.norm(n)

    def to_json(self) -> dict:
        return {"type": self.type, "name": self.name, "center": list(self.center),
                "axis_u": list(self.axis_u), "axis_v": list(self.axis_v),
                "normal": [float(x) for x in self.normal]}

    @classmethod
    def from_json(cls, obj: dict) -> "Receiver":
        if obj.get("type", "rectangle") != "rectangle":
            raise ValueError(f"unknown receiver type {obj.get('type')!r}; expected 'rectangle'")
        rec = cls(name=str(obj.get("name", "receiver")), center=_vec(obj["center"]),
                  axis_u=_vec(obj["axis_u"]), axis_v=_vec(obj["axis_v"]))
        if np.linalg.norm(np.cross(rec.axis_u, rec.axis_v)) == 0:
            raise ValueError(f"receiver {rec.name!r} is degenerate (parallel axes)")
        return rec


@dataclass(frozen=True)
class Bounds:
    """Axis-aligned box in world space."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))

    def __post_init__(self):
        object.__setattr__(self, "lo", _vec(self.lo))
        object.__setattr__(self, "hi", _vec(self.hi))
        extent = np.asarray(self.hi) - np.asarray(self.lo)
        if not np.all(extent > 1e-6 * max(float(extent.max()), 1e-300)):
            raise ValueError(f"bounds must have max > min on every axis, got {self.lo} .. {self.hi}")

    def to_json(self) -> list:
        return [list(self.lo), list(self.hi)]

    @classmethod
    def from_json(cls, obj) -> "Bounds":
        if not isinstance(obj, (list, tuple)) or len(obj) != 2:
            raise ValueError("bounds must be [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
        return cls(lo=_vec(obj[0]), hi=_vec(obj[1]))

    @classmethod
    def around(cls, lo, hi, margin: float) -> "Bounds":
        """Box ``lo..hi`` grown by ``margin`` times its largest extent on each side."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        pad = margin * float(np.max(hi - lo))
        return cls(lo=_vec(lo - pad), hi=_vec(hi + pad))
