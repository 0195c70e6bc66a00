"""The camera-ray marcher: a Dr.Jit kernel with a hand-written adjoint.

For each ray segment, samples ``k = 0 .. n-1`` at ``t_k = t_start + (k + jitter) dt``
with optical depth ``tau_k = sigma(x_k) dt``, transmittance before the sample
``T_k = exp(-sum_{j<k} tau_j)``, weight ``w_k = T_k (1 - exp(-tau_k))``, the
kernel returns

- ``T_end``: transmittance after the last sample,
- ``depth`` ``D = sum_k w_k t_k`` (un-normalised expected distance),
- ``visible`` ``S = sum_k w_k V(x_k)`` for a second interpolated field ``V``
  (the light's visibility), when one is given.

The adjoint is PRB-style but without a second lookup of the grid: the primal
pass stores, per sample, what the adjoint needs (``a_k = T_{k+1} t_k + D_k``,
``b_k = T_{k+1} V_k + S_k`` and ``w_k``, where ``D_k``, ``S_k`` are prefix sums
up to and including ``k``), because

    dD/dtau_k = T_{k+1} t_k - (D - D_k),   dS/dtau_k = T_{k+1} V_k - (S - S_k),
    dT_end/dtau_k = -T_end,                 dS/dV_k = w_k.

So ``dL/dtau_k = g_D a_k + g_S b_k + c`` with the per-ray constant
``c = -g_D D - g_S S - g_T T_end``. Samples are processed in blocks of
:data:`BLOCK`, which lets the stores and loads be packet operations; the
gradient goes to the corner-packed grid as one packet scatter-add per sample
(``ReduceMode.Expand``: per-thread copies, no atomics).
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from .cells import (
    corner_weights,
    interpolate,
    locate,
    pack,
    packed_slots,
    unpack_gradient,
)
from .jit import opaque_uint
from .occupancy import occupied_samples, slot_of

#: Samples per loop iteration (and per packet store).
BLOCK = 8


@dataclass
class Segments:
    """Ray segments to march, in the grid's unit-cube frame (x, y, z).

    ``x(t) = origin + t * direction``; ``t`` is in world units, so that
    ``direction`` is the world direction divided by the box extent.
    """

    origin: object
    """mi.Point3f, unit-cube coordinates at t = 0."""
    direction: object
    """mi.Vector3f, unit-cube displacement per world unit of t."""
    t_start: object
    """mi.Float, world t where the segment starts."""
    step: object
    """mi.Float, world length of one sample interval (per ray)."""
    count: object
    """mi.UInt32, number of samples (0 for a ray that misses the box)."""
    jitter: object
    """mi.Float in [0, 1): sample offset within its interval (0.5 = midpoint)."""

    def width(self) -> int:
        return dr.width(self.count)


def occupied_part(seg: Segments, res: int, occupancy) -> Segments:
    """The same segments without the samples before and after the occupied cells along
    each ray (:func:`shadowcarve.model.occupancy.occupied_samples`); the samples kept
    lie where they lay."""
    import mitsuba as mi

    first, stop = occupied_samples(seg.origin, seg.direction,
                                   dr.fma(seg.jitter, seg.step, seg.t_start), seg.step,
                                   seg.count, res, occupancy)
    return Segments(origin=seg.origin, direction=seg.direction,
                    t_start=dr.fma(mi.Float(first), seg.step, seg.t_start),
                    step=seg.step, count=stop - first, jitter=seg.jitter)


def _sample(seg: Segments, n, t):
    """Step length of sample ``n`` (0 past the segment's end)."""
    import mitsuba as mi

    return dr.select(n < seg.count, seg.step, mi.Float(0.0))


def _read(packed, cell, frac, res: int, channels: int):
    """Interpolated values of each channel at (cell, frac)."""
    import mitsuba as mi

    width = dr.width(cell)
    v = dr.gather(mi.ArrayXf, packed, cell, shape=(8 * channels, width))
    return [interpolate([v[c * channels + ch] for c in range(8)], frac) for ch in range(channels)]


def primal(sigma, vis, seg: Segments, res: int, blocks: int, keep: bool, occupancy=None):
    """The forward march: ``(stores, (T_end, depth, visible))``.

    With ``keep`` it also writes, per sample, what the adjoint needs (``a_k``, and with
    ``vis`` ``b_k`` and ``w_k``); without, ``stores`` is None and nothing but the three
    outputs is written (evaluation: no memory traffic for an adjoint that never runs).
    With an ``occupancy`` the march reads a packed copy of its occupied cells only.
    """
    import mitsuba as mi

    channels = 1 if vis is None else 2
    n_rays = seg.width()
    if blocks == 0:  # no ray has a sample: nothing to trace (and no empty stores)
        return None, (dr.full(mi.Float, 1.0, n_rays), dr.zeros(mi.Float, n_rays),
                      dr.zeros(mi.Float, n_rays))
    packed = pack([sigma] if vis is None else [sigma, vis], res, occupancy)
    lane = dr.arange(mi.UInt32, n_rays)
    n_blocks = opaque_uint(blocks)  # depends on the box: not a literal
    n_stores = (1 + 2 * (channels - 1)) if keep else 0
    stores = [dr.empty(mi.Float, n_rays * blocks * BLOCK) for _ in range(n_stores)]

    def body(k, t, trans, depth, visible):
        a_vals, b_vals, w_vals = [], [], []
        for u in range(BLOCK):
            dt = _sample(seg, k * BLOCK + u, t)
            cell, frac = locate(dr.fma(seg.direction, t, seg.origin), res)
            values = _read(packed, slot_of(cell, occupancy), frac, res, channels)
            decay = dr.exp2(values[0] * (dt * -1.4426950408889634))
            weight = trans * (1.0 - decay)
            trans = trans * decay
            depth = dr.fma(weight, t, depth)
            if channels == 2:
                visible = dr.fma(weight, values[1], visible)
            if keep:
                a_vals.append(dr.fma(trans, t, depth))
                if channels == 2:
                    b_vals.append(dr.fma(trans, values[1], visible))
                    w_vals.append(weight)
            t = t + seg.step
        for store, vals in zip(stores, (a_vals, b_vals, w_vals)):
            dr.scatter(store, mi.ArrayXf(vals), lane * n_blocks + k)
        return k + 1, t, trans, depth, visible

    t0 = dr.fma(seg.jitter, seg.step, seg.t_start)
    state = (mi.UInt32(0), t0, dr.full(mi.Float, 1.0, n_rays), dr.zeros(mi.Float, n_rays),
             dr.zeros(mi.Float, n_rays))
    # Each ray runs its own blocks only (a loop's lanes stop together at the slowest).
    ray_blocks = (seg.count + (BLOCK - 1)) // BLOCK
    _, _, trans, depth, visible = dr.while_loop(state, lambda k, *_: k < ray_blocks, body,
                                                labels=("k", "t", "T", "D", "S"),
                                                label="shadowcarve.march.primal")
    dr.eval(trans, depth, visible, stores)
    return (stores if keep else None), (trans, depth, visible)


class CameraMarch(dr.CustomOp):
    """``(T_end, depth, visible) = march(sigma, vis)`` with an exact reverse-mode adjoint.

    Use through :func:`march`.
    """

    def eval(self, sigma, vis, seg: Segments, res: int, blocks: int, occupancy=None):
        self.seg, self.res, self.blocks, self.occupancy = seg, res, blocks, occupancy
        self.channels = 1 if vis is None else 2
        self.stores, self.outputs = primal(sigma, vis, seg, res, blocks, keep=True,
                                           occupancy=occupancy)
        return self.outputs

    def backward(self):
        import mitsuba as mi

        if self.stores is None:
            return  # no samples, no gradient
        g_trans, g_depth, g_vis = self.grad_out()
        trans, depth, visible = self.outputs
        seg, res, blocks, channels = self.seg, self.res, self.blocks, self.channels
        lane = dr.arange(mi.UInt32, seg.width())
        const = -g_depth * depth - g_vis * visible - g_trans * trans
        occupancy = self.occupancy
        slots = packed_slots(res, occupancy)
        grad = dr.zeros(mi.Float, slots * 8 * channels)
        n_blocks = opaque_uint(blocks)

        def body(k, t):
            loaded = [dr.gather(mi.ArrayXf, s, lane * n_blocks + k, shape=(BLOCK, seg.width()))
                      for s in self.stores]
            for u in range(BLOCK):
                dt = _sample(seg, k * BLOCK + u, t)
                cell, frac = locate(dr.fma(seg.direction, t, seg.origin), res)
                g_tau = dr.fma(g_depth, loaded[0][u], const)
                if channels == 2:
                    g_tau = dr.fma(g_vis, loaded[1][u], g_tau)
                    g_v = g_vis * loaded[2][u]
                g_sigma = g_tau * dt
                weights = corner_weights(frac)
                if channels == 1:
                    values = [g_sigma * w for w in weights]
                else:
                    values = [x for w in weights for x in (g_sigma * w, g_v * w)]
                dr.scatter_reduce(dr.ReduceOp.Add, grad, mi.ArrayXf(values),
                                  slot_of(cell, occupancy), mode=dr.ReduceMode.Expand)
                t = t + seg.step
            return k + 1, t

        t0 = dr.fma(seg.jitter, seg.step, seg.t_start)
        ray_blocks = (seg.count + (BLOCK - 1)) // BLOCK
        dr.while_loop((mi.UInt32(0), t0), lambda k, t: k < ray_blocks, body,
                      label="shadowcarve.march.adjoint")
        grads = unpack_gradient(grad, res, channels, occupancy)
        self.set_grad_in("sigma", grads[0])
        if channels == 2:
            self.set_grad_in("vis", grads[1])

    def name(self):
        return "CameraMarch"


def march(sigma, seg: Segments, res: int, vis=None, max_count: int | None = None,
          occupancy=None):
    """March ray segments through a node grid (differentiable in ``sigma`` and ``vis``).

    Parameters
    ----------
    sigma : mi.Float
        Extinction at the grid nodes, world units^-1, size ``res**3`` ([z, y, x] order).
    seg : Segments
        The segments; ``seg.count`` samples each.
    res : int
        Nodes per axis.
    vis : mi.Float, optional
        A second node field (e.g. light visibility) to composite: returns ``sum w_k V(x_k)``.
    max_count : int, optional
        Upper bound on ``seg.count`` (computed if omitted; costs a synchronisation).
    occupancy : Occupancy, optional
        The cells that can hold density (:mod:`shadowcarve.model.occupancy`); the others
        count as empty and get no gradient. Every cell by default.

    Returns
    -------
    trans, depth, visible : mi.Float
        Per ray; ``visible`` is zero when ``vis`` is None.
    """
    if max_count is None:
        max_count = int(dr.max(seg.count)[0]) if seg.width() else 0
    blocks = (max(int(max_count), 0) + BLOCK - 1) // BLOCK
    if not (dr.grad_enabled(sigma) or (vis is not None and dr.grad_enabled(vis))):
        return primal(sigma, vis, seg, res, blocks, keep=False, occupancy=occupancy)[1]
    return dr.custom(CameraMarch, sigma, vis, seg, res, blocks, occupancy)
