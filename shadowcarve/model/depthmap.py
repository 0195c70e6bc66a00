"""Shadows of a surface given as one camera's depth map (a height field seen from above).

With a single camera every mask pixel sees one surface point, and the shadows it shows
are cast by the surface that camera sees (and by its continuation beyond the frame).
The surface is therefore represented as that camera's z-depth on a grid of nodes that
covers the image and a margin around it (:class:`DepthGrid`), not as a density in a
box: the camera ray's hit is the node's back-projection, and a point is in shadow when
the surface rises above its ray to the light somewhere along the way.

The shadow test is a horizon test, like DeepShadow's viewshed: along the ray from a
surface point ``P`` to the light, ``K`` samples ``Q_k`` are projected into the camera,
and ``a_k = (z(Q_k) - D(Q_k)) / s_k`` compares the sample's depth with the surface's
depth at its pixel, over its distance ``s_k`` across the view axis from ``P`` (a slope:
how far the surface rises above the ray per unit run). ``P`` is shadowed when
``max_k a_k > 0``; the model's soft shadow is ``sigmoid(LSE_tau(a) / tau)`` with the
log-sum-exp ``tau log sum_k exp(a_k / tau)``, so the gradient goes to the samples
nearest to blocking the ray. Dividing by the run makes the test independent of the
scene's scale and makes the first samples test the surface's own slope against the
light's (attached shadow).
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..cameras import Intrinsics
from .jit import float_array, opaque_float, point3, uint_array

#: Samples closer than this many pixels to the shaded point are not tested: below a
#: pixel the bilinear surface between nodes is not what the masks resolve.
MIN_RUN_PX = 1.0
#: The log-sum-exp's temperature as a share of the sigmoid's: its bias (up to
#: ``tau * MAX_SHARPNESS * log K`` where many samples are near the maximum) stays small.
MAX_SHARPNESS = 0.125
#: A masked sample's slope (far below any threshold; exp underflows to 0).
NO_SLOPE = -1e3


@dataclass(frozen=True)
class DepthGrid:
    """Where a depth map's nodes lie: a grid over the image plane of one camera.

    Node ``(r, c)`` sits at pixel coordinates ``u = u_lo + (c + 0.5) * (u_hi - u_lo) / nu``
    (likewise ``v``); its value ``theta`` in [0, 1] is the height above the far plane
    as a share of the depth range: ``z = far - (far - near) * theta``.
    """

    intr: Intrinsics
    c2w: np.ndarray
    """Camera-to-world matrix (4, 4), OpenGL convention."""
    u_range: tuple[float, float]
    v_range: tuple[float, float]
    shape: tuple[int, int]
    """(nv, nu) nodes."""
    near: float
    """z-depth of the highest surface allowed (``theta = 1``)."""
    far: float
    """z-depth of the floor or the box's bottom (``theta = 0``)."""

    @property
    def size(self) -> int:
        return self.shape[0] * self.shape[1]

    def resized(self, shape) -> DepthGrid:
        return DepthGrid(self.intr, self.c2w, self.u_range, self.v_range, tuple(shape),
                         self.near, self.far)

    def node_uv(self) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates of every node, each (nv, nu)."""
        nv, nu = self.shape
        u = self.u_range[0] + (np.arange(nu) + 0.5) * (self.u_range[1] - self.u_range[0]) / nu
        v = self.v_range[0] + (np.arange(nv) + 0.5) * (self.v_range[1] - self.v_range[0]) / nv
        return np.meshgrid(u, v)

    def depth(self, theta: np.ndarray) -> np.ndarray:
        """z-depth of node values (NumPy)."""
        return self.far - (self.far - self.near) * np.asarray(theta)

    def points(self, u, v, z) -> np.ndarray:
        """World points of pixel coordinates and z-depths (NumPy), shape (..., 3)."""
        i = self.intr
        cam = np.stack([(u - i.cx) / i.fl_x * z, -(v - i.cy) / i.fl_y * z, -z], -1)
        return cam @ self.c2w[:3, :3].T + self.c2w[:3, 3]

    def theta_at(self, theta: np.ndarray, u, v) -> np.ndarray:
        """Node values bilinear at pixel coordinates ``u, v`` (NumPy, clamped at the edge
        as the Dr.Jit model is), shaped like ``u``."""
        from scipy.ndimage import map_coordinates

        cu, cv = self.node_coords(np.asarray(u, np.float64), np.asarray(v, np.float64))
        return map_coordinates(np.asarray(theta, np.float64).reshape(self.shape), [cv, cu],
                               order=1, mode="nearest")

    def pixel_depth(self, theta: np.ndarray) -> np.ndarray:
        """z-depth at every pixel centre of the view, bilinear in the nodes, (h, w)."""
        u, v = np.meshgrid(np.arange(self.intr.w) + 0.5, np.arange(self.intr.h) + 0.5)
        return self.depth(self.theta_at(theta, u, v))

    def node_coords(self, u, v):
        nv, nu = self.shape
        cu = (u - self.u_range[0]) / (self.u_range[1] - self.u_range[0]) * nu - 0.5
        cv = (v - self.v_range[0]) / (self.v_range[1] - self.v_range[0]) * nv - 0.5
        return cu, cv


class DepthMapShadows:
    """The soft shadow model of a depth map (module docstring) on Dr.Jit arrays.

    Parameters
    ----------
    grid
        Where the nodes lie.
    lights : numpy.ndarray, shape (L, 3)
        Point lights, world coordinates.
    samples
        Samples ``K`` per ray to the light.
    """

    def __init__(self, grid: DepthGrid, lights: np.ndarray, samples: int = 128):
        self.grid, self.samples = grid, int(samples)
        self.lights = np.asarray(lights, np.float64).reshape(-1, 3)
        self._light_x, self._light_y, self._light_z = (float_array(c) for c in self.lights.T)

    def _bilinear(self, theta, cu, cv):
        """theta (flat mi.Float over the nodes) at continuous node coordinates, clamped."""
        import mitsuba as mi

        nv, nu = self.grid.shape
        cu = dr.clip(cu, 0.0, nu - 1.0)
        cv = dr.clip(cv, 0.0, nv - 1.0)
        u0 = dr.minimum(mi.UInt32(dr.floor(cu)), nu - 2) if nu > 1 else mi.UInt32(0)
        v0 = dr.minimum(mi.UInt32(dr.floor(cv)), nv - 2) if nv > 1 else mi.UInt32(0)
        fu, fv = cu - mi.Float(u0), cv - mi.Float(v0)
        i00 = v0 * nu + u0
        g = [dr.gather(mi.Float, theta, i00 + off) for off in (0, 1, nu, nu + 1)]
        return dr.lerp(dr.lerp(g[0], g[1], fu), dr.lerp(g[2], g[3], fu), fv)

    def _node_coords(self, u, v):
        g = self.grid
        nv, nu = g.shape
        su = opaque_float(nu / (g.u_range[1] - g.u_range[0]))
        sv = opaque_float(nv / (g.v_range[1] - g.v_range[0]))
        return (u - opaque_float(g.u_range[0])) * su - 0.5, \
            (v - opaque_float(g.v_range[0])) * sv - 0.5

    def _depth(self, values):
        g = self.grid
        return opaque_float(g.far) - opaque_float(g.far - g.near) * values

    def shadow(self, theta, pixels: np.ndarray, lights: np.ndarray, tau: float,
               jitter=None):
        """Soft shadow in [0, 1] of view pixels under lights.

        Parameters
        ----------
        theta : mi.Float, shape (nv * nu,)
            Node values (differentiable).
        pixels : numpy.ndarray of int, shape (N,)
            Flat view pixel indices ``v * w + u``.
        lights : numpy.ndarray of int, shape (N,)
            Light index of each pixel's frame.
        tau
            Softness of the horizon test, in units of slope.
        jitter : numpy.ndarray, shape (N,), optional
            Offset of the samples along each ray in [0, 1) (0.5 when omitted).

        Returns
        -------
        mi.Float, shape (N,)
        """
        import mitsuba as mi

        g, k = self.grid, self.samples
        n = len(pixels)
        w = g.intr.w
        ray = dr.arange(mi.UInt32, n * k) // k
        step = mi.Float(dr.arange(mi.UInt32, n * k) % k)
        px = dr.gather(mi.UInt32, uint_array(pixels), ray)
        li = dr.gather(mi.UInt32, uint_array(lights), ray)
        u = mi.Float(px % w) + 0.5
        v = mi.Float(px // w) + 0.5
        zp = self._depth(self._bilinear(theta, *self._node_coords(u, v)))
        p_world = self._unproject(u, v, zp)
        light = mi.Point3f(dr.gather(mi.Float, self._light_x, li),
                           dr.gather(mi.Float, self._light_y, li),
                           dr.gather(mi.Float, self._light_z, li))
        forward = point3(-g.c2w[:3, 2])
        to_light = light - p_world
        rise = -dr.dot(to_light, mi.Vector3f(forward))  # depth decrease per unit t
        # The ray leaves the box where its depth reaches the near plane.
        t_top = dr.select(rise > 0, (zp - opaque_float(g.near)) / dr.maximum(rise, 1e-12), 0.0)
        t_top = dr.clip(t_top, 0.0, 1.0)
        j = float_array(jitter) if jitter is not None else opaque_float(0.5)
        if jitter is not None:
            j = dr.gather(mi.Float, j, ray)
        t = t_top * (step + j) / k
        q = p_world + to_light * t
        zq, uq, vq = self._project(q)
        dq = self._depth(self._bilinear(theta, *self._node_coords(uq, vq)))
        offset = q - p_world
        along = dr.dot(offset, mi.Vector3f(forward))
        run = dr.sqrt(dr.maximum(dr.squared_norm(offset) - dr.square(along), 1e-20))
        run_px = run * opaque_float(g.intr.fl_x) / zp
        slope = (zq - dq) / run
        valid = (run_px >= MIN_RUN_PX) & (rise > 0) & (t_top > 0)
        slope = dr.select(valid, slope, NO_SLOPE)
        top = dr.detach(dr.block_reduce(dr.ReduceOp.Max, slope, k))
        top_each = dr.gather(mi.Float, top, ray)
        tau_v = opaque_float(tau)
        tau_max = opaque_float(tau * MAX_SHARPNESS)
        total = dr.block_sum(dr.exp((slope - top_each) / tau_max), k)
        lse = top + tau_max * dr.log(total)
        return dr.select(top > NO_SLOPE * 0.5, dr.rcp(1.0 + dr.exp(-lse / tau_v)), 0.0)

    def _unproject(self, u, v, z):
        import mitsuba as mi

        i, c2w = self.grid.intr, self.grid.c2w
        x = (u - opaque_float(i.cx)) / opaque_float(i.fl_x) * z
        y = -(v - opaque_float(i.cy)) / opaque_float(i.fl_y) * z
        cam = [x, y, -z]
        out = []
        for row in range(3):
            out.append(sum(cam[c] * opaque_float(c2w[row, c]) for c in range(3))
                       + opaque_float(c2w[row, 3]))
        return mi.Point3f(*out)

    def _project(self, q):
        i, c2w = self.grid.intr, self.grid.c2w
        d = [q[r] - opaque_float(c2w[r, 3]) for r in range(3)]
        cam = [sum(d[r] * opaque_float(c2w[r, c]) for r in range(3)) for c in range(3)]
        z = -cam[2]
        zs = dr.maximum(z, 1e-9)
        u = opaque_float(i.fl_x) * cam[0] / zs + opaque_float(i.cx)
        v = -opaque_float(i.fl_y) * cam[1] / zs + opaque_float(i.cy)
        return z, u, v

    def slope_change(self, theta, eps: float = 1e-3):
        """Mean change of the surface's slope from node to node (a differentiable mi.Float
        of one element): at each interior node the second differences of the depth along
        u and v over the lateral node spacing on the far plane, their norm smoothed by
        ``eps``. Zero on any plane; a step costs its height once at each of its edges."""
        import mitsuba as mi

        g = self.grid
        nv, nu = g.shape
        spacing = (g.u_range[1] - g.u_range[0]) / nu / g.intr.fl_x * g.far
        rows, cols = np.meshgrid(np.arange(1, nv - 1), np.arange(1, nu - 1), indexing="ij")
        i = (rows * nu + cols).ravel()
        z = [self._depth(dr.gather(mi.Float, theta, uint_array(i + off)))
             for off in (0, -1, 1, -nu, nu)]
        d_u = (z[1] + z[2] - 2.0 * z[0]) / spacing
        d_v = (z[3] + z[4] - 2.0 * z[0]) / spacing
        return dr.mean(dr.sqrt(d_u * d_u + d_v * d_v + eps * eps) - eps)

    def surface_area(self, theta):
        """Area of the surface through the nodes as a height field over the far plane
        (two triangles per cell; each node at its pixel's lateral position on the far
        plane and at its depth), a differentiable mi.Float of one element. Unlike the
        back-projected surface's area it does not shrink as the surface nears the camera."""
        import mitsuba as mi

        g = self.grid
        nv, nu = g.shape
        u, v = g.node_uv()
        x = (u - g.intr.cx) / g.intr.fl_x * g.far
        y = -(v - g.intr.cy) / g.intr.fl_y * g.far
        rows, cols = np.meshgrid(np.arange(nv - 1), np.arange(nu - 1), indexing="ij")
        i00 = uint_array((rows * nu + cols).ravel())
        corner = {}
        for name, off, du, dv in (("00", 0, 0, 0), ("01", 1, 1, 0), ("10", nu, 0, 1),
                                  ("11", nu + 1, 1, 1)):
            z = self._depth(dr.gather(mi.Float, theta, i00 + off))
            corner[name] = mi.Vector3f(float_array(x[rows + dv, cols + du]),
                                       float_array(y[rows + dv, cols + du]), z)
        a = dr.norm(dr.cross(corner["01"] - corner["00"], corner["10"] - corner["00"]))
        b = dr.norm(dr.cross(corner["01"] - corner["11"], corner["10"] - corner["11"]))
        return dr.sum(0.5 * (a + b))
