"""The camera marcher against the NumPy reference and finite differences."""

import drjit as dr
import numpy as np
import pytest

from shadowcarve.model import reference
from shadowcarve.model.cells import pack, unpack_gradient
from shadowcarve.model.march import Segments, march

from .gradcheck import check_gradient


def random_segments(n, seed=0):
    import mitsuba as mi

    rng = np.random.default_rng(seed)
    origin = rng.random((n, 3)) * 0.3
    direction = rng.random((n, 3)) + 0.2
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    count = rng.integers(0, 37, n)
    count[0] = 0  # a ray with no samples
    arrays = dict(origin=origin, direction=direction, t_start=rng.random(n) * 0.1,
                  step=np.full(n, 0.03), count=count, jitter=rng.random(n))
    seg = Segments(origin=mi.Point3f(*origin.T.astype(np.float32)),
                   direction=mi.Vector3f(*direction.T.astype(np.float32)),
                   t_start=mi.Float(arrays["t_start"].astype(np.float32)),
                   step=mi.Float(arrays["step"].astype(np.float32)),
                   count=mi.UInt32(count.astype(np.uint32)),
                   jitter=mi.Float(arrays["jitter"].astype(np.float32)))
    return seg, arrays


@pytest.mark.parametrize("res", [1, 2, 3, 5])
def test_pack_and_unpack_are_adjoint(res):
    """<pack(x), y> == <x, unpack(y)>: the gradient reduction is the exact transpose."""
    import mitsuba as mi

    rng = np.random.default_rng(res)
    for channels in (1, 2):
        xs = [rng.random(res**3) for _ in range(channels)]
        packed = np.asarray(pack([mi.Float(x.astype(np.float32)) for x in xs], res), np.float64)
        y = rng.random(packed.size)
        back = unpack_gradient(mi.Float(y.astype(np.float32)), res, channels)
        lhs = float(packed @ y)
        rhs = sum(float(np.asarray(b, np.float64) @ x) for b, x in zip(back, xs))
        assert lhs == pytest.approx(rhs, rel=1e-5)


@pytest.mark.parametrize("res", [1, 2, 6])
def test_forward_matches_reference(res):
    import mitsuba as mi

    rng = np.random.default_rng(1)
    sigma, vis = rng.random((res,) * 3) * 4, rng.random((res,) * 3)
    seg, a = random_segments(50)
    with dr.suspend_grad():
        out = march(mi.Float(sigma.ravel().astype(np.float32)), seg, res,
                    vis=mi.Float(vis.ravel().astype(np.float32)))
    ref = reference.march(sigma, a["origin"], a["direction"], a["t_start"], a["step"],
                          a["count"], a["jitter"], vis)
    for got, want in zip(out, ref):
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-4, atol=1e-5)
    assert np.asarray(out[0])[0] == 1.0  # no samples: nothing absorbed


@pytest.mark.parametrize("with_vis", [False, True])
def test_forward_only_march_equals_the_differentiable_one(with_vis):
    """Without gradients the march skips the adjoint's stores; the outputs must not change."""
    import mitsuba as mi

    res = 4
    rng = np.random.default_rng(5)
    seg, _ = random_segments(64, seed=6)
    sigma = mi.Float((rng.random(res**3) * 5).astype(np.float32))
    vis = mi.Float(rng.random(res**3).astype(np.float32)) if with_vis else None
    with dr.suspend_grad():
        plain = march(sigma, seg, res, vis)
    attached = mi.Float(sigma)
    dr.enable_grad(attached)
    differentiable = march(attached, seg, res, vis)
    assert dr.grad_enabled(differentiable[0])  # it did take the adjoint's path
    for a, b in zip(plain, differentiable):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(dr.detach(b)))


@pytest.mark.parametrize("with_vis", [False, True])
def test_gradients_match_finite_differences(with_vis):
    import mitsuba as mi

    res = 5
    rng = np.random.default_rng(2)
    seg, _ = random_segments(40, seed=3)
    g_t, g_d, g_s = (mi.Float(rng.normal(size=40).astype(np.float32)) for _ in range(3))
    sigma0 = rng.random(res**3) * 3
    vis0 = rng.random(res**3)

    def loss_sigma(sigma):
        trans, depth, visible = march(sigma, seg, res, mi.Float(vis0.astype(np.float32))
                                      if with_vis else None)
        return dr.sum(trans * g_t + depth * g_d + visible * g_s)

    grad = check_gradient(loss_sigma, sigma0)
    assert np.abs(grad).max() > 1e-3
    if with_vis:
        def loss_vis(vis):
            trans, depth, visible = march(mi.Float(sigma0.astype(np.float32)), seg, res, vis)
            return dr.sum(trans * g_t + depth * g_d + visible * g_s)

        assert np.abs(check_gradient(loss_vis, vis0)).max() > 1e-3
