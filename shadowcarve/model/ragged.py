"""A deep shadow map stored only where its light rays meet occupied cells.

On the sparse path a light ray's optical depth is 0 until the ray reaches occupied
space and holds its last value once the ray leaves it or turns opaque
(:class:`shadowcarve.model.lightmap.LightMarch`), so storing every slice of every ray
spends most of the map on copies of those two values. A :class:`RaggedLayout` keeps,
per ray, the blocks of ``BLOCK`` slices between where it meets occupied space and where
it leaves it, back to back, followed by each ray's last value; :func:`lookup` reads it
as the dense map's trilinear texture would (linear filtering, indices clamped to the
map), differentiably in the stored values.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from .jit import opaque_float, opaque_uint, padded_size


@dataclass
class RaggedLayout:
    """Where each light ray's stored blocks lie in a ragged map of one view.

    Entry ``(ray, j)`` of the dense map (slice ``j``) is 0 for ``j < BLOCK * k_first``,
    the stored value ``data[BLOCK * (base + k - k_first) + u]`` for ``j = BLOCK * k + u``
    with ``k_first <= k < k_stop``, and the ray's last value ``data[BLOCK * blocks + ray]``
    beyond.
    """

    k_first: object
    """mi.UInt32, one per ray: its first stored block."""
    k_stop: object
    """mi.UInt32, one per ray: one past its last stored block (``k_first`` where none)."""
    base: object
    """mi.UInt32, one per ray: where its blocks start in the array, in blocks."""
    blocks: int
    """Stored blocks over all rays."""
    rows: object
    """mi.UInt32, four per ray: ``k_first``, ``k_stop``, ``base`` and 0, so that a lookup
    reads a ray's three as one packet."""
    n_rays: int
    block: int
    """Slices per block."""

    @property
    def size(self) -> int:
        """Floats in the ragged array: the stored blocks and one last value per ray, padded
        to whole blocks (a block is written as one packet), then to
        :func:`~shadowcarve.model.jit.padded_size` (the adjoint of the lookups scatters
        into per-thread copies whose size is a kernel literal)."""
        return padded_size((self.blocks + -(-self.n_rays // self.block)) * self.block)

    @classmethod
    def from_ranges(cls, first, stop, stored: int, block: int) -> "RaggedLayout":
        """The layout that keeps slices ``[first, stop)`` of each ray (mi.UInt32 each),
        widened to whole blocks, of a map storing ``stored`` slices per ray."""
        import mitsuba as mi

        k_first = first // block
        k_stop = dr.maximum(dr.minimum((stop + block - 1) // block, stored // block), k_first)
        count = k_stop - k_first
        base = dr.prefix_sum(count)  # exclusive
        rows = dr.zeros(mi.UInt32, 4 * dr.width(first))
        dr.scatter(rows, mi.ArrayXu([k_first, k_stop, base, dr.zeros(mi.UInt32, dr.width(first))]),
                   dr.arange(mi.UInt32, dr.width(first)))
        dr.eval(k_first, k_stop, base, rows)
        return cls(k_first=k_first, k_stop=k_stop, base=base,
                   blocks=int(dr.sum(count)[0]) if dr.width(count) else 0, rows=rows,
                   n_rays=dr.width(first), block=block)

    def last_index(self, ray):
        """Index of each ray's last value."""
        return opaque_uint(self.blocks * self.block) + ray

    def value(self, data, ray, j, active=True):
        """The dense map's entry ``(ray, j)`` (mi.UInt32 each) read from ``data``; 0
        where ``active`` is False (nothing is loaded there, and no gradient is added)."""
        import mitsuba as mi

        b = self.block
        row = dr.gather(mi.ArrayXu, self.rows, ray, active, shape=(4, dr.width(ray)))
        kf, ks, start = row[0] * b, row[1] * b, row[2] * b
        stored_here = (j >= kf) & (j < ks)
        index = dr.select(stored_here, start + j - kf, self.last_index(ray))
        return dr.gather(mi.Float, data, index, active=active & (j >= kf))

    def dense(self, data, stored: int):
        """The whole dense map, ``n_rays * stored`` entries (ray-major); differentiable."""
        import mitsuba as mi

        i = dr.arange(mi.UInt32, self.n_rays * stored)
        return self.value(data, i // stored, i % stored)


def lookup(layout: RaggedLayout, data, coords, res: int, stored: int, active=True):
    """Trilinear lookup of a ragged map at texture coordinates, as ``mi.Texture3f`` with
    linear filtering and clamped indices reads the dense map of shape
    ``(res, res, stored)`` ([v, u, slice]).

    Parameters
    ----------
    coords : mi.Point3f
        (slice, u, v) in [0, 1] texture units.
    active : mi.Bool or bool
        Where to read; elsewhere the result is 0 and nothing is loaded (a point that
        another view owns costs no memory traffic, forward or adjoint).

    Returns
    -------
    mi.Float
    """
    import mitsuba as mi

    def axis(c, n):
        # Sizes are opaque: one kernel serves every view and light.
        p = dr.fma(c, opaque_float(n), -0.5)
        lo = dr.floor(p)
        w = p - lo
        i, top = mi.Int32(lo), dr.opaque(mi.Int32, n - 1)
        i0 = mi.UInt32(dr.clip(i, 0, top))
        i1 = mi.UInt32(dr.clip(i + 1, 0, top))
        return (i0, i1), (1.0 - w, w)

    (j0, j1), (wj0, wj1) = axis(coords.x, stored)
    (u0, u1), (wu0, wu1) = axis(coords.y, res)
    (v0, v1), (wv0, wv1) = axis(coords.z, res)
    side = opaque_uint(res)
    out = mi.Float(0.0)
    for v, wv in ((v0, wv0), (v1, wv1)):
        for u, wu in ((u0, wu0), (u1, wu1)):
            ray = dr.fma(v, side, u)
            pair = wj0 * layout.value(data, ray, j0, active) + \
                wj1 * layout.value(data, ray, j1, active)
            out = dr.fma(wv * wu, pair, out)
    return out
