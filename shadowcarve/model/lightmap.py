"""Deep shadow maps: a light's optical depth, tabulated once per step.

Visibility from a light, ``V(x) = exp(-integral of sigma from x to the light)``,
is needed at every camera sample. Marching to the light from each sample would
cost a march per sample; instead we march once per step from the light through
the reconstruction box and store the cumulative optical depth along each light
ray at regular distances (a *deep shadow map*), then look it up trilinearly.

The views and their rays are in :mod:`shadowcarve.model.light_views`.
"""

from __future__ import annotations

import drjit as dr
import numpy as np

from ..elements import Bounds, Light
from .cells import (
    corner_weights,
    interpolate,
    locate,
    pack,
    packed_slots,
    unpack_gradient,
)
from .jit import opaque_float, opaque_uint, point3, vector3
from .light_views import LightView, ViewRays, light_views, view_rays
from .march import BLOCK
from .occupancy import BRICK, occupied_samples, slot_of
from .ragged import RaggedLayout, lookup

#: Optical depth past which a light ray of the sparse path stops: what lies behind is
#: lit by less than exp(-30) ~ 1e-13, which no mask can tell from nothing.
OPAQUE_DEPTH = 30.0


def occupied_range(rays: ViewRays, view: LightView, res: int, occupancy, voxel: float = 0.0):
    """Per light ray of ``view``, the slices ``[first, stop)`` that can meet occupied
    cells (:func:`shadowcarve.model.occupancy.occupied_samples`), and none past where it
    is opaque in the solid when ``voxel`` (the grid's smallest node spacing) is given."""
    import mitsuba as mi

    r0, r1 = view.r_range
    step = (r1 - r0) / view.slices
    r_first, dr_step = opaque_float(r0 + 0.5 * step), opaque_float(step)
    # A ray that reaches a brick deep inside the solid has crossed a brick of solid cells
    # to get there, BRICK voxels at least, and sampled all but one step of it: where that
    # makes it opaque, it needs no slice past the first coarse sample in such a brick
    # (what lies beyond is lit by less than exp(-OPAQUE_DEPTH)).
    deep_is_dark = occupancy.solid_sigma * (BRICK * voxel - step) >= OPAQUE_DEPTH
    first, stop = occupied_samples(rays.origin, rays.direction, r_first, dr_step,
                                   opaque_uint(view.slices), res, occupancy, deep_is_dark)
    # The coarse march clamps samples outside the box onto it, so a ray that starts or
    # ends beside an occupied brick on the box's face would march its whole length
    # there; only the samples inside the box (give or take one) hold density.
    slices = mi.Float(opaque_uint(view.slices))
    j_in = dr.clip(dr.floor((rays.t_in - r_first) / dr_step), 0.0, slices)
    j_out = dr.clip(dr.ceil((rays.t_out - r_first) / dr_step) + 1.0, 0.0, slices)
    first = dr.maximum(first, mi.UInt32(j_in))
    stop = dr.maximum(dr.minimum(stop, mi.UInt32(j_out)), first)
    return first, stop


def stored_slices(view: LightView) -> int:
    """Optical depths stored per light ray: ``slices + 1`` rounded up to a block."""
    return ((view.slices + 1 + BLOCK - 1) // BLOCK) * BLOCK


class LightMarch(dr.CustomOp):
    """Cumulative optical depth along light rays: ``tau[ray, j] = sum_{i<j} sigma_i dr_i``.

    Entry ``j`` is the optical depth from the start of the view's range to distance
    ``r0 + j * dr``. The adjoint is a suffix sum along each ray:
    ``dL/dsigma_i = dr_i * sum_{j>i} dL/dtau_j``.
    """

    def eval(self, sigma, rays: ViewRays, view: LightView, res: int, occupancy=None,
             layout: RaggedLayout | None = None, packed=None):
        import mitsuba as mi

        self.rays, self.view, self.res, self.occupancy = rays, view, res, occupancy
        self.layout = layout
        n_rays, stored = dr.width(rays.t_in), stored_slices(view)
        self.blocks = stored // BLOCK
        # Per view, so opaque (not literals): one kernel serves every light. Made once here,
        # not per sample in _sample.
        r0, r1 = view.r_range
        step = (r1 - r0) / view.slices
        self.step, self.r_first = opaque_float(step), opaque_float(r0 + 0.5 * step)
        self.slices = opaque_uint(view.slices)
        blocks = opaque_uint(self.blocks)
        if packed is None:  # DeepShadowMap.build packs once for all its views
            packed = pack([sigma], res, occupancy)
        lane = dr.arange(mi.UInt32, n_rays)
        # Where block k of each ray is stored, in blocks: row-major on the dense map, after
        # the ray's earlier stored blocks on a ragged one.
        row = (lambda k: lane * blocks + k) if layout is None else \
            (lambda k: layout.base + k - layout.k_first)

        def body(k, tau):
            values = []
            for u in range(BLOCK):
                values.append(tau)
                r, dt = self._sample(k * BLOCK + u)
                cell, frac = locate(dr.fma(rays.direction, r, rays.origin), res)
                corners = dr.gather(mi.ArrayXf, packed, slot_of(cell, occupancy),
                                    shape=(8, n_rays))
                tau = dr.fma(interpolate(corners, frac), dt, tau)
            dr.scatter(out, mi.ArrayXf(values), row(k))
            return k + 1, tau

        tau0 = dr.zeros(mi.Float, n_rays)
        if layout is None:  # every block of every ray
            out = dr.empty(mi.Float, n_rays * stored)
            dr.while_loop((mi.UInt32(0), tau0), lambda k, tau: k < blocks, body,
                          label="shadowcarve.lightmap.primal")
            dr.eval(out)
            return out
        # Only the stored blocks, between where the ray meets occupied space and where it
        # leaves it, and of those only up to where it is opaque: the rest hold its last value.
        out = dr.empty(mi.Float, layout.size)
        self.k_end, tau = dr.while_loop(
            (mi.UInt32(layout.k_first), tau0),
            lambda k, tau: (k < layout.k_stop) & (tau < OPAQUE_DEPTH),
            body, label="shadowcarve.lightmap.primal_sparse")

        def rest(k, tau):
            dr.scatter(out, mi.ArrayXf([tau] * BLOCK), row(k))
            return k + 1, tau

        dr.while_loop((mi.UInt32(self.k_end), tau), lambda k, tau: k < layout.k_stop, rest,
                      label="shadowcarve.lightmap.rest")
        dr.scatter(out, tau, layout.last_index(lane))
        dr.eval(out, self.k_end)
        return out

    def _sample(self, j):
        """Distance and effective length of sample ``j`` (0 outside the box or the range)."""
        import mitsuba as mi

        r = dr.fma(mi.Float(j), self.step, self.r_first)
        inside = (j < self.slices) & (r >= self.rays.t_in) & (r <= self.rays.t_out)
        return r, dr.select(inside, self.step, 0.0)

    def backward(self):
        import mitsuba as mi

        grad_out = self.grad_out()
        rays, res, layout = self.rays, self.res, self.layout
        n_rays = dr.width(rays.t_in)
        lane = dr.arange(mi.UInt32, n_rays)
        blocks = opaque_uint(self.blocks)
        occupancy = self.occupancy
        slots = packed_slots(res, occupancy)
        grad = dr.zeros(mi.Float, slots * 8)
        row = (lambda k: lane * blocks + k) if layout is None else \
            (lambda k: layout.base + k - layout.k_first)

        def gathered(k):
            return dr.gather(mi.ArrayXf, grad_out, row(k), shape=(BLOCK, n_rays))

        def body(k, prefix):
            g = gathered(k)
            for u in range(BLOCK):
                prefix = prefix + g[u]
                r, dt = self._sample(k * BLOCK + u)
                cell, frac = locate(dr.fma(rays.direction, r, rays.origin), res)
                g_sigma = (total - prefix) * dt
                dr.scatter_reduce(dr.ReduceOp.Add, grad,
                                  mi.ArrayXf([g_sigma * w for w in corner_weights(frac)]),
                                  slot_of(cell, occupancy), mode=dr.ReduceMode.Expand)
            return k + 1, prefix

        if layout is None:
            total = dr.block_sum(grad_out, self.blocks * BLOCK)
            dr.while_loop((mi.UInt32(0), dr.zeros(mi.Float, n_rays)), lambda k, p: k < blocks,
                          body, label="shadowcarve.lightmap.adjoint")
        else:  # entries before the stored blocks are constant 0: they add no gradient
            def summed(k, s):
                g = gathered(k)
                return k + 1, s + sum(g[u] for u in range(BLOCK))

            _, total = dr.while_loop(
                (mi.UInt32(layout.k_first), dr.gather(mi.Float, grad_out, layout.last_index(lane))),
                lambda k, s: k < layout.k_stop, summed, label="shadowcarve.lightmap.total")
            dr.while_loop((mi.UInt32(layout.k_first), dr.zeros(mi.Float, n_rays)),
                          lambda k, p: k < self.k_end, body,
                          label="shadowcarve.lightmap.adjoint_sparse")
        self.set_grad_in("sigma", unpack_gradient(grad, res, 1, occupancy)[0])

    def name(self):
        return "LightMarch"


class DeepShadowMap:
    """A light's shadow-map geometry: its views and light rays over the box, and the
    ragged layouts of the last occupancy. :meth:`build` marches a density through it and
    returns the optical depths as a :class:`MarchedShadowMap`; the geometry keeps none of
    them, so a cached geometry holds no density's maps once their prediction is done.

    Parameters
    ----------
    light, bounds
        The light and the reconstruction box.
    res
        Light rays per side of each view.
    step
        Distance between stored slices (world units).
    receivers
        Known receivers; the depth test needs where each light ray meets them.
    """

    def __init__(self, light: Light, bounds: Bounds, res: int, step: float, receivers=()):
        self.light, self.bounds = light, bounds
        self.views = light_views(light, bounds, res, step)
        self.rays = [view_rays(v, bounds, receivers) for v in self.views]
        self._ragged: tuple = (None, [])  # (occupancy, its layouts per view)

    def ragged_layouts(self, grid_res: int, occupancy) -> list:
        """Per view, the :class:`RaggedLayout` of its rays' slices that can meet
        ``occupancy``'s cells. It depends on the occupancy and the views only, so it is
        made once per occupancy (which a fit rebuilds every few dozen steps), not at every
        :meth:`build`: each making marches every light ray over the bricks and waits for
        the stored size."""
        if self._ragged[0] is not occupancy:
            self.drop_layouts()  # the old occupancy's memory goes first
            voxel = float(np.min(np.asarray(self.bounds.hi) - np.asarray(self.bounds.lo))) \
                / grid_res
            layouts = [RaggedLayout.from_ranges(
                *occupied_range(rays, view, grid_res, occupancy, voxel), stored_slices(view),
                BLOCK) for view, rays in zip(self.views, self.rays)]
            self._ragged = (occupancy, layouts)
        return self._ragged[1]

    def drop_layouts(self) -> None:
        """Forget the ragged layouts and the occupancy they were made for (which they
        keep alive until the next :meth:`build` with another one)."""
        self._ragged = (None, [])

    def build(self, sigma, grid_res: int, occupancy=None) -> "MarchedShadowMap":
        """March every view through ``sigma`` (differentiable) and make its lookups; with
        an ``occupancy``, through its occupied cells only, storing a ragged map."""
        import mitsuba as mi

        tau, readers = [], []
        layouts = [None] * len(self.views) if occupancy is None else \
            self.ragged_layouts(grid_res, occupancy)
        packed = pack([dr.detach(sigma)], grid_res, occupancy)  # shared by the views
        for view, rays, layout in zip(self.views, self.rays, layouts):
            stored = stored_slices(view)
            marched = dr.custom(LightMarch, sigma, rays, view, grid_res, occupancy, layout,
                                packed)
            if layout is None:
                tensor = mi.TensorXf(marched, shape=(view.res, view.res, stored, 1))
                texture = mi.Texture3f(tensor, filter_mode=dr.FilterMode.Linear,
                                       wrap_mode=dr.WrapMode.Clamp)
                readers.append(lambda c, own, t=texture: t.eval(c, own)[0])
            else:
                readers.append(lambda c, own, lay=layout, t=marched, n=view.res, s=stored:
                               lookup(lay, t, c, n, s, own))
            tau.append(marched)
        return MarchedShadowMap(self, tau, list(layouts), readers)

    def coordinates(self, view: LightView, x, bias=0.0):
        """Texture coordinates of world points in ``view``, whether the view owns them,
        and their distance from the light (along the view axis for a directional light)."""
        import mitsuba as mi

        fwd, right, up = (vector3(v) for v in (view.forward, view.right, view.up))
        q = x - point3(view.origin)
        z = dr.dot(q, fwd)
        u0, u1, v0, v1 = (opaque_float(w) for w in view.window)
        r0, r1 = view.r_range
        if view.perspective:
            safe_z = dr.select(z > 0, z, 1.0)
            u, v = dr.dot(q, right) / safe_z, dr.dot(q, up) / safe_z
            r = dr.safe_sqrt(dr.squared_norm(q))  # finite gradient at the light
            # A point belongs to the cube face of its dominant axis.
            axis = [i for i in range(3) if view.forward[i] != 0][0]
            own = z > 0
            for other in range(3):
                if other != axis:
                    own &= dr.abs(q[axis]) >= dr.abs(q[other])
        else:
            u, v, r = dr.dot(q, right), dr.dot(q, up), z
            own = mi.Bool(True)
        own &= (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)
        # Per view and per dataset, so opaque: one kernel serves every light.
        stored = stored_slices(view)
        scale = opaque_float(view.slices / ((r1 - r0) * stored))
        offset = opaque_float(0.5 / stored)
        start = opaque_float(r0 + bias) if isinstance(bias, (int, float)) else \
            opaque_float(r0) + bias
        coords = mi.Point3f(dr.fma(r - start, scale, offset), (u - u0) / (u1 - u0),
                            (v - v0) / (v1 - v0))
        return coords, own, r


class MarchedShadowMap:
    """The optical depth from one light through one density, as textures over the views
    of its :class:`DeepShadowMap` (what :meth:`DeepShadowMap.build` returns).

    Attributes
    ----------
    geometry : DeepShadowMap
        The views and light rays marched.
    tau : list
        Per view, the marched optical depths: the dense map (``res * res`` rays by
        :func:`stored_slices` slices, ray-major) or, on the sparse path, a ragged one
        (:mod:`shadowcarve.model.ragged`; :meth:`dense_tau` expands either).
    layouts : list
        Per view, the ragged map's :class:`RaggedLayout`, or None for a dense map.
    """

    def __init__(self, geometry: DeepShadowMap, tau: list, layouts: list, readers: list):
        self.geometry, self.tau, self.layouts, self._readers = geometry, tau, layouts, readers
        self.light, self.views, self.rays = geometry.light, geometry.views, geometry.rays

    def coordinates(self, view: LightView, x, bias=0.0):
        """:meth:`DeepShadowMap.coordinates`."""
        return self.geometry.coordinates(view, x, bias)

    def dense_tau(self, k: int):
        """View ``k``'s map as dense storage, whichever way it is stored; differentiable."""
        layout = self.layouts[k]
        if layout is None:
            return self.tau[k]
        return layout.dense(self.tau[k], stored_slices(self.views[k]))

    def optical_depth(self, x, bias=0.0):
        """Optical depth from world points ``x`` (mi.Point3f) to the light; differentiable.

        ``bias`` (a length, or mi.Float per point) skips that much of the path next to
        ``x`` (a shadow-map bias): without it a point just inside a dense surface would
        shadow itself.
        """
        import mitsuba as mi

        tau = dr.zeros(mi.Float, dr.width(x))
        for view, read in zip(self.views, self._readers):
            coords, own, _ = self.coordinates(view, x, bias)
            # Masked reads: a point loads (and its adjoint scatters) only in the view
            # that owns it.
            tau += dr.select(own, read(coords, own), 0.0)
        return tau

    def visibility(self, x, bias=0.0):
        """``exp(-optical depth)``, times the cone of a spot light; differentiable."""

        vis = dr.exp(-self.optical_depth(x, bias))
        if self.light.type == "spot":
            axis = vector3(self.light.direction)
            to_x = dr.normalize(dr.detach(x) - point3(self.light.position))
            cos_cut = opaque_float(np.cos(np.radians(self.light.cutoff_angle_deg)))
            vis = dr.select(dr.dot(to_x, axis) >= cos_cut, vis, 0.0)
        return vis
