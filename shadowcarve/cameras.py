"""Pinhole cameras in the OpenGL/nerfstudio convention, and camera orbits.

Camera space: +X right, +Y up, -Z forward. Image space: u to the right, v
downward, pixel (i, j) centred at (i + 0.5, j + 0.5). Everything here is
plain NumPy so that it serves synthesis, the forward model and the tests alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Mitsuba's camera space is +X left, +Y up, +Z forward; OpenGL's differs by
#: a rotation of 180 degrees about Y.
MITSUBA_TO_OPENGL = np.diag([-1.0, 1.0, -1.0, 1.0])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels."""

    w: int
    """Image width."""
    h: int
    """Image height."""
    fl_x: float
    """Focal length along u."""
    fl_y: float
    """Focal length along v."""
    cx: float
    """Principal point u (``w / 2`` for a centred camera)."""
    cy: float
    """Principal point v."""

    @classmethod
    def from_fov(cls, w: int, h: int, fov_x_deg: float) -> "Intrinsics":
        """Centred camera with horizontal field of view ``fov_x_deg``."""
        fl = 0.5 * w / np.tan(0.5 * np.radians(fov_x_deg))
        return cls(w=int(w), h=int(h), fl_x=float(fl), fl_y=float(fl), cx=w / 2.0, cy=h / 2.0)

    def scaled(self, w: int, h: int) -> "Intrinsics":
        """The same camera at another image size."""
        sx, sy = w / self.w, h / self.h
        return Intrinsics(w=int(w), h=int(h), fl_x=self.fl_x * sx, fl_y=self.fl_y * sy,
                          cx=self.cx * sx, cy=self.cy * sy)


def look_at(eye, target, up) -> np.ndarray:
    """OpenGL camera-to-world matrix of a camera at ``eye`` looking at ``target``.

    Parameters
    ----------
    eye, target, up : array_like, shape (3,)

    Returns
    -------
    numpy.ndarray, shape (4, 4)
    """
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:  # looking along `up`: any perpendicular will do
        right = np.cross(forward, np.roll(up, 1))
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, true_up, -forward, eye
    return c2w


def pixel_rays(intr: Intrinsics, c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-space rays through every pixel centre, row-major (v, then u).

    Parameters
    ----------
    intr
        Camera intrinsics.
    c2w : numpy.ndarray, shape (4, 4)
        OpenGL camera-to-world matrix.

    Returns
    -------
    origins : numpy.ndarray, shape (h * w, 3)
    directions : numpy.ndarray, shape (h * w, 3)
        Unit vectors.
    """
    u = np.arange(intr.w) + 0.5
    v = np.arange(intr.h) + 0.5
    uu, vv = np.meshgrid(u, v)
    d_cam = np.stack([(uu - intr.cx) / intr.fl_x, -(vv - intr.cy) / intr.fl_y,
                      -np.ones_like(uu)], axis=-1).reshape(-1, 3)
    d_world = d_cam @ c2w[:3, :3].T
    d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
    origins = np.broadcast_to(c2w[:3, 3], d_world.shape).copy()
    return origins, d_world


def project(intr: Intrinsics, c2w: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Pixel coordinates (u, v) of world points; inverse of :func:`pixel_rays`.

    Parameters
    ----------
    points : numpy.ndarray, shape (N, 3)

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        NaN for points behind the camera.
    """
    w2c = np.linalg.inv(c2w)
    p = points @ w2c[:3, :3].T + w2c[:3, 3]
    depth = -p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([intr.cx + intr.fl_x * p[:, 0] / depth,
                       intr.cy - intr.fl_y * p[:, 1] / depth], axis=1)
    uv[depth <= 0] = np.nan
    return uv


def in_image(intr: Intrinsics, uv: np.ndarray) -> np.ndarray:
    """Which pixel coordinates ``uv`` (N, 2; NaN behind the camera, as :func:`project`
    gives them) fall inside the image: bool (N,)."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] < intr.w) \
            & (uv[:, 1] >= 0) & (uv[:, 1] < intr.h)


@dataclass(frozen=True)
class Orbit:
    """Cameras spread evenly over a band of a sphere, all looking at a target."""

    views: int = 100
    """Number of cameras."""
    radius: float = 3.0
    """Distance from the target."""
    elevation_deg: tuple[float, float] = (10.0, 60.0)
    """Lowest and highest elevation above the plane normal to ``up``, degrees."""
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Point every camera looks at."""
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    """World up direction."""

    def poses(self) -> np.ndarray:
        """Camera-to-world matrices on a Fibonacci spiral (equal area, deterministic).

        Returns
        -------
        numpy.ndarray, shape (views, 4, 4)
        """
        up = np.asarray(self.up, dtype=np.float64)
        up /= np.linalg.norm(up)
        side = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 0.0, 1.0])
        side /= np.linalg.norm(side)
        other = np.cross(side, up)
        lo, hi = np.radians(self.elevation_deg)
        i = np.arange(self.views) + 0.5
        # Uniform in sin(elevation) is uniform in area over the band.
        sin_el = np.sin(lo) + (np.sin(hi) - np.sin(lo)) * i / self.views
        cos_el = np.sqrt(1.0 - sin_el**2)
        azimuth = i * np.pi * (3.0 - np.sqrt(5.0))  # golden angle
        target = np.asarray(self.target, dtype=np.float64)
        poses = []
        for se, ce, az in zip(sin_el, cos_el, azimuth):
            offset = self.radius * (ce * np.cos(az) * side + ce * np.sin(az) * other + se * up)
            poses.append(look_at(target + offset, target, up))
        return np.stack(poses) if poses else np.zeros((0, 4, 4))
