"""Camera rays against the box and the receivers, turned into march segments."""

from __future__ import annotations

import drjit as dr
import numpy as np

from ..elements import Bounds, Receiver
from .jit import opaque_float, point3, vector3
from .march import Segments


def box_interval(origin, direction, bounds: Bounds):
    """Entry and exit distances of rays through an axis-aligned box.

    A ray parallel to a slab and lying in one of its planes gives ``0 * inf = NaN``
    there; it counts as inside that slab (the box is closed), so grazing rays
    march the face they slide along. Rays that miss have ``t_out < t_in``;
    starting inside gives ``t_in = 0``.
    """

    inv = dr.rcp(direction)
    lo, hi = point3(bounds.lo), point3(bounds.hi)
    t_a, t_b = (lo - origin) * inv, (hi - origin) * inv
    in_plane = dr.isnan(t_a) | dr.isnan(t_b)
    t_near = dr.select(in_plane, -dr.inf, dr.fmin(t_a, t_b))
    t_far = dr.select(in_plane, dr.inf, dr.fmax(t_a, t_b))
    t_in = dr.fmax(dr.fmax(dr.fmax(t_near.x, t_near.y), t_near.z), 0.0)
    t_out = dr.fmin(dr.fmin(t_far.x, t_far.y), t_far.z)
    return t_in, t_out


def receiver_hit(origin, direction, receivers: list[Receiver]):
    """Nearest hit of rays with the receivers.

    Returns
    -------
    t : mi.Float
        Hit distance, ``inf`` for none (rays parallel to a receiver never hit it).
    normal : mi.Vector3f
        Unit normal of the receiver hit (zero where there is none).
    """
    import mitsuba as mi

    n_rays = dr.width(origin)
    t_best = dr.full(mi.Float, dr.inf, n_rays)
    normal = dr.zeros(mi.Vector3f, n_rays)
    for rec in receivers:
        n = np.asarray(rec.normal)
        u, v = np.asarray(rec.axis_u), np.asarray(rec.axis_v)
        centre = point3(rec.center)
        denom = dr.dot(direction, vector3(n))
        ok = dr.abs(denom) > 1e-8
        t = dr.dot(centre - origin, vector3(n)) / dr.select(ok, denom, 1.0)
        p = dr.fma(direction, t, origin) - centre
        a = dr.dot(p, vector3(u / np.dot(u, u)))
        b = dr.dot(p, vector3(v / np.dot(v, v)))
        hit = ok & (t > 0) & (dr.abs(a) <= 1) & (dr.abs(b) <= 1) & (t < t_best)
        t_best = dr.select(hit, t, t_best)
        normal = dr.select(hit, vector3(n), normal)
    return t_best, normal


def receiver_distance(origins: np.ndarray, directions: np.ndarray, receivers,
                      bounded: bool = True) -> np.ndarray:
    """NumPy twin of :func:`receiver_hit`: nearest hit distance of rays (N, 3) with the
    receivers, ``inf`` for none; ``bounded=False`` intersects their infinite planes."""
    origins, directions = np.atleast_2d(origins), np.atleast_2d(directions)
    best = np.full(len(origins), np.inf)
    for rec in receivers:
        n, u, v = rec.normal, np.asarray(rec.axis_u), np.asarray(rec.axis_v)
        denom = directions @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((np.asarray(rec.center) - origins) @ n) / denom
        t = np.where(np.isfinite(t) & (np.abs(denom) > 1e-8), t, -1.0)
        hit = t > 0
        if bounded:
            p = origins + t[:, None] * directions - np.asarray(rec.center)
            hit &= (np.abs(p @ u / (u @ u)) <= 1) & (np.abs(p @ v / (v @ v)) <= 1)
        best = np.where(hit & (t < best), t, best)
    return best


def segments(origin, direction, bounds: Bounds, t_stop, step: float, jitter) -> Segments:
    """March segments for world rays: the part inside the box and before ``t_stop``.

    Parameters
    ----------
    origin, direction : mi.Point3f, mi.Vector3f
        World rays (unit directions).
    t_stop : mi.Float
        Where each ray ends (a receiver hit, or ``inf``).
    step : float
        Target sample spacing (world units); each ray's spacing is its segment
        length over ``ceil(length / step)`` so samples tile the segment exactly.
    jitter : mi.Float or float
        Sample offset within its interval, in [0, 1).
    """
    import mitsuba as mi

    t_in, t_out = box_interval(origin, direction, bounds)
    t_out = dr.fmin(t_out, t_stop)
    hits = t_out > t_in
    length = dr.select(hits, t_out - t_in, 0.0)
    t_in = dr.select(hits, t_in, 0.0)  # a miss may have t_in = inf: keep t finite
    count = mi.UInt32(dr.ceil(length / opaque_float(step)))
    seg_step = dr.select(count > 0, length / dr.maximum(mi.Float(count), 1.0), 0.0)
    lo, extent = np.asarray(bounds.lo), np.asarray(bounds.hi) - np.asarray(bounds.lo)
    return Segments(origin=(origin - point3(lo)) / vector3(extent),
                    direction=direction / vector3(extent), t_start=t_in,
                    step=seg_step, count=count,
                    jitter=jitter if isinstance(jitter, mi.Float) else mi.Float(jitter))
