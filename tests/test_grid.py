"""The density grid: activation, resampling, and Mitsuba's gridvolume export."""

import drjit as dr
import numpy as np
import pytest

from shadowcarve.elements import Bounds
from shadowcarve.model.grid import DensityGrid, inverse_softplus, softplus
from shadowcarve.model.reference import trilinear

from .gradcheck import check_gradient

BOUNDS = Bounds((-0.5, 0.0, -0.5), (0.5, 1.0, 0.5))


def test_softplus_is_stable_and_invertible():
    x = np.array([-1e4, -30.0, 0.0, 3.0, 1e4])
    y = softplus(x)
    assert np.all(np.isfinite(y)) and y[-1] == 1e4 and y[0] == 0
    assert softplus(np.array([inverse_softplus(0.25)]))[0] == pytest.approx(0.25)


def test_activation_gradient_is_alive_everywhere():
    """Gradients at raw = 0 (the start), very negative and large raw are finite, and nonzero below the clamp."""
    import mitsuba as mi

    grid = DensityGrid(BOUNDS, 2)
    raw = mi.Float([0.0, -80.0, 5.0, 1e6, -1e6, 0.0, 2.0, 1e30])
    dr.enable_grad(raw)
    sigma = grid.activation(raw)
    dr.backward(dr.sum(sigma))
    grad = np.asarray(dr.grad(raw))
    assert np.all(np.isfinite(np.asarray(sigma))) and np.all(np.isfinite(grad))
    assert grad[0] > 0 and grad[2] > 0 and grad[1] >= 0
    assert grad[3] == 0  # at the clamp
    np.testing.assert_allclose(np.asarray(sigma)[0] * grid.activation.h_ref,
                               -np.log1p(-grid.activation.alpha_init), rtol=1e-5)


def test_raw_for_inverts_the_activation():
    grid = DensityGrid(BOUNDS, 4)
    sigma = np.array([0.1, 1.0, 30.0, 500.0])
    back = grid.activation(grid.activation.raw_for(sigma))
    np.testing.assert_allclose(back, sigma, rtol=1e-6)


def test_some_nodes_points_are_those_of_every_node_at_their_indices():
    """The positions of a few nodes, from their flat indices, are the full table's rows;
    node 0 is the corner cell's centre and the last index grows x fastest."""
    grid = DensityGrid(Bounds((-0.7, 0.1, -0.2), (0.5, 0.9, 0.4)), 5)
    every = grid.node_points()
    index = np.array([0, 1, 5, 25, 124, 63])
    np.testing.assert_array_equal(grid.node_points(index), every.reshape(-1, 3)[index])
    np.testing.assert_allclose(every[0, 0, 0], np.array([-0.7, 0.1, -0.2]) + 0.5 * grid.extent / 5)
    assert every[0, 0, 1, 0] > every[0, 0, 0, 0] and every[1, 0, 0, 2] > every[0, 0, 0, 2]


def test_upsampling_is_linear_and_keeps_the_field():
    """Linear resampling never overshoots and keeps a linear field exact."""
    c = (np.arange(8) + 0.5) / 8
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    raw = (x + 2 * y - z).astype(np.float32)
    fine = DensityGrid(BOUNDS, 8, raw).upsampled(16)
    fine_raw = np.asarray(fine.raw).reshape((16,) * 3)
    assert fine_raw.min() >= raw.min() - 1e-5 and fine_raw.max() <= raw.max() + 1e-5
    cf = (np.arange(16) + 0.5) / 16
    zf, yf, xf = np.meshgrid(cf, cf, cf, indexing="ij")
    interior = (slice(1, -1),) * 3
    np.testing.assert_allclose(fine_raw[interior], (xf + 2 * yf - zf)[interior], atol=1e-5)
    spike = np.zeros((8,) * 3, np.float32)
    spike[4, 4, 4] = 10.0
    up = np.asarray(DensityGrid(BOUNDS, 8, spike).upsampled(16).raw)
    assert up.min() >= -1e-6  # a cubic filter would ring below zero


def test_vol_file_is_a_mitsuba_gridvolume(tmp_path):
    """Mitsuba's gridvolume, loaded from our .vol, interpolates exactly like our grid."""
    import mitsuba as mi

    rng = np.random.default_rng(0)
    grid = DensityGrid(BOUNDS, 5, rng.normal(size=(5, 5, 5)).astype(np.float32) * 3)
    grid.write_vol(tmp_path / "d.vol")
    volume = mi.load_dict(grid.mitsuba_medium(tmp_path / "d.vol")["sigma_t"])
    p = rng.random((200, 3)) * [1.2, 1.2, 1.2] + [-0.6, -0.1, -0.6]
    it = dr.zeros(mi.Interaction3f, len(p))
    it.p = mi.Point3f(*p.T.astype(np.float32))
    theirs = np.asarray(volume.eval_1(it))
    unit = (p - np.asarray(BOUNDS.lo)) / grid.extent
    inside = np.all((unit >= 0) & (unit <= 1), axis=1)
    ours = trilinear(grid.sigma_numpy().astype(np.float64), unit)
    np.testing.assert_allclose(theirs[inside], ours[inside], rtol=1e-5, atol=1e-6)


def test_marched_grid_is_the_activation_of_interpolated_raw_values():
    """Post-activation: fine nodes = activation(linear interpolation of raw); sharper edges."""
    res = 8
    c = (np.arange(res) + 0.5) / res
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    raw = np.where(x < 0.5, 12.0, -12.0).astype(np.float32)  # a wall, solid for x < 1/2
    grid = DensityGrid(BOUNDS, res, raw)
    assert grid.marched(1) is grid
    fine = grid.marched(2)
    assert fine.res == 2 * res and fine.bounds == grid.bounds
    fine_raw = np.asarray(fine.raw).reshape((2 * res,) * 3)
    expected_raw = np.asarray(grid.upsampled(2 * res).raw).reshape((2 * res,) * 3)
    np.testing.assert_allclose(fine_raw, expected_raw, atol=1e-5)
    np.testing.assert_allclose(fine.sigma_numpy(), grid.activation(expected_raw), rtol=1e-5,
                               atol=1e-5)
    # At the fine node just past the wall (x = 17/32), interpolating the densities (what
    # marching the coarse grid does) gives a quarter of the solid's density; the
    # post-activated field there is all but empty: its edge is sharper.
    peak = float(grid.activation(np.float32(12.0)))
    past_wall = fine.sigma_numpy()[res, res, res]
    assert past_wall < 1e-3 * (0.25 * peak)


def test_marched_grid_gradient_matches_finite_differences():
    import mitsuba as mi

    rng = np.random.default_rng(3)
    res = 3
    raw0 = rng.normal(size=res**3) * 2.0
    weights = mi.Float(rng.random((2 * res) ** 3).astype(np.float32))

    def loss(raw):
        grid = DensityGrid(BOUNDS, res)
        grid.raw = raw
        return dr.sum(grid.marched(2).sigma() * weights) * grid.activation.h_ref

    grad = check_gradient(loss, raw0, eps=1e-2, n_check=10)
    assert np.count_nonzero(grad) == res**3
