"""Central finite-difference checks of Dr.Jit gradients."""

from __future__ import annotations

import drjit as dr
import numpy as np


def check_gradient(loss, x0: np.ndarray, eps: float = 1e-2, n_check: int = 8,
                   rtol: float = 2e-2, atol_frac: float = 2e-3, seed: int = 0) -> np.ndarray:
    """Compare the AD gradient of ``loss`` at ``x0`` with central differences.

    Parameters
    ----------
    loss : callable
        ``loss(x: mi.Float) -> mi.Float`` (a scalar), built from Dr.Jit ops.
    x0 : numpy.ndarray
        Flat parameter vector.
    n_check : int
        Number of entries checked: the largest gradients and random others.

    Returns
    -------
    numpy.ndarray
        The AD gradient (so callers can assert it is non-trivial).
    """
    import mitsuba as mi

    x = mi.Float(x0.astype(np.float32))
    dr.enable_grad(x)
    value = loss(x)
    dr.backward(value)
    grad = np.asarray(dr.grad(x), np.float64)
    assert np.all(np.isfinite(grad)), "non-finite gradient"
    scale = max(np.abs(grad).max(), 1e-12)
    rng = np.random.default_rng(seed)
    top = np.argsort(-np.abs(grad))[: n_check // 2]
    others = rng.choice(len(x0), size=min(n_check - len(top), len(x0)), replace=False)
    for i in np.unique(np.concatenate([top, others])):
        step = np.zeros_like(x0)
        step[i] = eps
        with dr.suspend_grad():
            up = float(loss(mi.Float((x0 + step).astype(np.float32)))[0])
            down = float(loss(mi.Float((x0 - step).astype(np.float32)))[0])
        fd = (up - down) / (2 * eps)
        assert abs(grad[i] - fd) <= atol_frac * scale + rtol * abs(fd), \
            f"entry {i}: AD {grad[i]:.6g} vs finite difference {fd:.6g} (scale {scale:.3g})"
    return grad
