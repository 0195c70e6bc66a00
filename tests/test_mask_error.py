"""The per-ray mask errors ``optim.mask_loss`` chooses between."""

import drjit as dr
import numpy as np
import pytest

from shadowcarve.fitting.trainer import CROSS_ENTROPY_EPS, mask_error

from .gradcheck import check_gradient

RNG = np.random.default_rng(5)
TARGET = RNG.random(64)


def _numpy_error(s: np.ndarray, t: np.ndarray, kind: str) -> np.ndarray:
    if kind == "squared":
        return (s - t) ** 2
    if kind == "absolute":
        return np.abs(s - t)
    s = CROSS_ENTROPY_EPS + (1 - 2 * CROSS_ENTROPY_EPS) * s
    return -(t * np.log(s) + (1 - t) * np.log(1 - s))


@pytest.mark.parametrize("kind", ["squared", "absolute", "cross_entropy"])
def test_mask_error_matches_its_formula(kind):
    import mitsuba as mi

    s = np.concatenate([[0.0, 1.0], RNG.random(62)])
    got = mask_error(mi.Float(s), mi.Float(TARGET), kind)
    np.testing.assert_allclose(np.asarray(got), _numpy_error(s, TARGET, kind), rtol=1e-5,
                               atol=1e-6)


@pytest.mark.parametrize("kind", ["squared", "cross_entropy"])
def test_mask_error_gradient(kind):
    import mitsuba as mi

    s0 = 0.05 + 0.9 * RNG.random(64)

    def loss(s):
        return dr.mean(mask_error(s, mi.Float(TARGET), kind))

    assert np.abs(check_gradient(loss, s0, eps=1e-3)).max() > 1e-3


def test_cross_entropy_pulls_hardest_where_the_prediction_is_confidently_wrong():
    """At a prediction of 0 for a shadow target of 1 the squeezed log still has a slope,
    larger than anywhere the prediction is closer: no clip cuts it."""
    import mitsuba as mi

    s = mi.Float([0.0, 0.5, 0.99])
    dr.enable_grad(s)
    dr.backward(dr.sum(mask_error(s, mi.Float([1.0, 1.0, 1.0]), "cross_entropy")))
    g = np.asarray(dr.grad(s))
    assert np.all(g < 0) and g[0] < g[1] < g[2]
    assert abs(g[0]) == pytest.approx((1 - 2 * CROSS_ENTROPY_EPS) / CROSS_ENTROPY_EPS, rel=1e-3)
