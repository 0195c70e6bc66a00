"""A slow, obvious NumPy implementation of the forward model, to test the kernels against.

Nothing here is fast or clever: each function is the textbook formula, in
float64, one sample at a time along the rays.
"""

from __future__ import annotations

import numpy as np

from ..elements import Bounds, Light


def trilinear(grid: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Interpolate a node grid at unit-cube points (texel centres, clamped).

    Parameters
    ----------
    grid : numpy.ndarray, shape (R, R, R)
        Values indexed [z, y, x].
    p : numpy.ndarray, shape (N, 3)
        Points (x, y, z) in unit-cube coordinates.
    """
    res = grid.shape[0]
    g = np.clip(p * res - 0.5, 0, res - 1)
    i0 = np.minimum(np.floor(g).astype(int), max(res - 2, 0))
    f = g - i0
    i1 = np.minimum(i0 + 1, res - 1)
    out = np.zeros(len(p))
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                w = (np.where(dx, f[:, 0], 1 - f[:, 0]) * np.where(dy, f[:, 1], 1 - f[:, 1])
                     * np.where(dz, f[:, 2], 1 - f[:, 2]))
                z = np.where(dz, i1[:, 2], i0[:, 2])
                y = np.where(dy, i1[:, 1], i0[:, 1])
                x = np.where(dx, i1[:, 0], i0[:, 0])
                out += w * grid[z, y, x]
    return out


def march(sigma: np.ndarray, origin: np.ndarray, direction: np.ndarray, t_start: np.ndarray,
          step: np.ndarray, count: np.ndarray, jitter: np.ndarray, vis: np.ndarray | None = None):
    """Reference of :func:`shadowcarve.model.march.march`.

    Parameters
    ----------
    sigma, vis : numpy.ndarray, shape (R, R, R)
    origin, direction : numpy.ndarray, shape (N, 3), unit-cube frame
    t_start, step, jitter : numpy.ndarray, shape (N,)
    count : numpy.ndarray of int, shape (N,)

    Returns
    -------
    trans, depth, visible : numpy.ndarray, shape (N,)
    """
    n = len(origin)
    trans, depth, visible = np.ones(n), np.zeros(n), np.zeros(n)
    for k in range(int(count.max()) if n else 0):
        active = k < count
        t = t_start + (k + jitter) * step
        x = origin + t[:, None] * direction
        tau = np.where(active, trilinear(sigma, x) * step, 0.0)
        weight = trans * (1 - np.exp(-tau))
        depth += weight * t
        if vis is not None:
            visible += weight * trilinear(vis, x)
        trans = trans * np.exp(-tau)
    return trans, depth, visible


def optical_depth_to_light(sigma: np.ndarray, bounds: Bounds, light: Light, x: np.ndarray,
                           step: float, bias: float = 0.0) -> np.ndarray:
    """Optical depth from world points to a light, by marching toward it.

    Parameters
    ----------
    x : numpy.ndarray, shape (N, 3)
        World points.
    step : float
        Sample spacing (midpoint rule).
    bias : float
        Length of path next to ``x`` to skip.
    """
    lo, hi = np.asarray(bounds.lo), np.asarray(bounds.hi)
    to_light, length = light.toward(x)
    # Only the part of the path inside the box carries density: march just that.
    with np.errstate(divide="ignore", invalid="ignore"):
        s_a, s_b = (lo - x) / to_light, (hi - x) / to_light
    s_in = np.maximum(np.nanmax(np.minimum(s_a, s_b), axis=1), bias)
    s_out = np.minimum(np.nanmin(np.maximum(s_a, s_b), axis=1), length)
    tau = np.zeros(len(x))
    n_steps = int(np.ceil(np.max(np.maximum(s_out - s_in, 0)) / step)) if len(x) else 0
    for k in range(n_steps):
        s = s_in + (k + 0.5) * step
        p = x + s[:, None] * to_light
        inside = np.all((p >= lo) & (p <= hi), axis=1) & (s <= s_out)
        tau += np.where(inside, trilinear(sigma, (p - lo) / (hi - lo)) * step, 0.0)
    return tau


def falling_length(sigma: np.ndarray, bounds: Bounds, x: np.ndarray, to_light: np.ndarray,
                   step: float, count: int, tolerance: float) -> np.ndarray:
    """Reference of :func:`shadowcarve.model.falling.falling_length`.

    Parameters
    ----------
    sigma : numpy.ndarray, shape (R, R, R)
        Node densities [z, y, x].
    x, to_light : numpy.ndarray, shape (N, 3)
        World points and unit directions toward the light.
    step : float
        Walk step (world length); ``count`` steps at most.
    tolerance : float
        A sample below the last falling one by less than this fraction of it ends the walk.
    """
    lo, hi = np.asarray(bounds.lo), np.asarray(bounds.hi)
    res = sigma.shape[0]
    idx = np.clip(np.floor((x - lo) / (hi - lo) * res), 0, res - 1).astype(int)
    last = sigma[idx[:, 2], idx[:, 1], idx[:, 0]].astype(float)
    length = np.zeros(len(x))
    falling = last > 0
    for k in range(1, count + 1):
        p = x + (k * step) * to_light
        u = (p - lo) / (hi - lo)
        value = np.where(np.all((u >= 0) & (u <= 1), axis=1), trilinear(sigma, u), 0.0)
        falling &= value < last * (1 - tolerance)
        last = np.where(falling, value, last)
        length = np.where(falling, k * step, length)
    return length
