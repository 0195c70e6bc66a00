"""Regularisers against known answers, and their gradients against finite differences."""

import drjit as dr
import numpy as np
import pytest

from shadowcarve.fitting import regularizers

from .gradcheck import check_gradient


def ball(res: int, radius: float) -> np.ndarray:
    """An opaque ball ([z, y, x] nodes at cell centres of the unit cube), extinction per voxel."""
    c = (np.arange(res) + 0.5) / res - 0.5
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    inside = x**2 + y**2 + z**2 < radius**2
    return np.where(inside, 50.0 * res, 0.0)  # optical depth 50 per voxel: alpha = 1


@pytest.mark.parametrize("res", [48, 96])
def test_surface_area_of_a_ball(res):
    """Differences summed over the axes measure each axis' projected area twice:
    a sphere gives 3 * 2 pi r^2 = 6 pi r^2 (the anisotropic total variation). With the
    smoothing eps = 0.2 a unit step counts sqrt(1 + eps^2) - eps instead of 1."""
    import mitsuba as mi

    r = 0.3
    area = regularizers.surface_area(mi.Float(ball(res, r).ravel().astype(np.float32)), res,
                                     1.0 / res, eps=1e-3)
    assert float(area[0]) == pytest.approx(6 * np.pi * r**2, rel=0.03)
    smooth = regularizers.surface_area(mi.Float(ball(res, r).ravel().astype(np.float32)), res,
                                       1.0 / res, eps=0.2)
    assert float(smooth[0]) == pytest.approx(float(area[0]) * (np.sqrt(1.04) - 0.2), rel=0.01)


def test_surface_area_of_empty_and_full_space_is_zero():
    import mitsuba as mi

    for value in (0.0, 1e6):
        area = regularizers.surface_area(dr.full(mi.Float, value, 8**3), 8, 0.125)
        assert float(area[0]) == pytest.approx(0.0, abs=1e-6)


def test_surface_area_gradient():
    res = 4
    sigma0 = np.random.default_rng(3).random(res**3) * 3

    def loss(sigma):
        return regularizers.surface_area(sigma, res, 0.25)

    assert np.abs(check_gradient(loss, sigma0)).max() > 1e-3


def test_surface_area_step_descends_and_stays_in_the_allowed_region():
    """A small step lowers the area of a bumpy field, moves nothing outside ``allowed``,
    and has the requested size at the gradient's RMS."""
    import mitsuba as mi

    from shadowcarve.elements import Bounds
    from shadowcarve.model.grid import DensityGrid

    res = 12
    grid = DensityGrid(Bounds((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)), res,
                       np.random.default_rng(5).normal(0, 2, (res,) * 3).astype(np.float32))
    allowed = np.ones((res,) * 3, bool)
    allowed[:, :, : res // 2] = False
    step = regularizers.surface_area_step(grid.raw, grid.activation, res, grid.voxel_size,
                                          mi.Bool(allowed.ravel()), 0.05)
    s = np.asarray(step)
    assert np.all(s[~allowed.ravel()] == 0) and np.abs(s).max() > 0
    assert np.sqrt(np.mean(s**2)) == pytest.approx(0.05, rel=1e-3)

    def area(raw):
        return float(regularizers.surface_area(grid.activation(raw), res, grid.voxel_size,
                                               regularizers.AREA_STEP_EPS)[0])

    assert area(grid.raw - step) < area(grid.raw)


def test_total_variation_treats_everything_below_the_floor_as_one_empty_value(variant):
    """A block of density next to the frozen outside (-30) costs what it costs next to
    space at the floor: only differences above the floor are smoothed."""
    import mitsuba as mi

    res = 8
    raw = np.full((res, res, res), -30.0, np.float32)
    raw[2:6, 2:6, 2:6] = 5.0
    at_floor = np.where(raw > -2.0, raw, -2.0).astype(np.float32)

    def tv(values, floor=None):
        return float(regularizers.total_variation(mi.Float(values.ravel()), res, floor)[0])

    assert tv(raw, mi.Float(-2.0)) == pytest.approx(tv(at_floor), rel=1e-6)
    assert tv(raw) > 10 * tv(raw, mi.Float(-2.0))  # unfloored, the cliff to -30 dominates
    # The gradient with the floor: nothing flows into nodes below it.
    x = mi.Float(raw.ravel())
    dr.enable_grad(x)
    dr.backward(regularizers.total_variation(x, res, mi.Float(-2.0)))
    grad = np.asarray(dr.grad(x)).reshape(raw.shape)
    assert np.all(grad[raw < -2.0] == 0) and np.any(grad[raw > 0] != 0)


def test_face_weights_measure_world_area_in_a_flat_box():
    """A 0.5 x 0.1 x 0.5 cuboid in a 1 x 0.2 x 1 box on a 40^3 grid (voxels 5 times
    flatter than wide): with the weights the surface area is its world area, 0.7, over the
    face of the box's volume, 0.2^(2/3); counted per node pair it would be 1.5 whatever the
    cuboid's proportions. In a cube every weight is 1."""
    import mitsuba as mi

    res = 40
    assert regularizers.face_weights((2.0, 2.0, 2.0)) == pytest.approx((1.0, 1.0, 1.0))
    solid = np.zeros((res, res, res))
    solid[10:30, 10:30, 10:30] = 50.0 * res  # [z, y, x]; opaque nodes
    sigma = mi.Float(solid.ravel().astype(np.float32))
    weights = regularizers.face_weights((1.0, 0.2, 1.0))
    area = float(regularizers.surface_area(sigma, res, 0.2 / res, 1e-4, weights)[0])
    assert area == pytest.approx(0.7 / 0.2 ** (2 / 3), rel=0.01)
    assert float(regularizers.surface_area(sigma, res, 0.2 / res, 1e-4)[0]) == \
        pytest.approx(1.5, rel=0.01)


def test_weighted_priors_gradients():
    res = 4
    x0 = np.random.default_rng(5).random(res**3) * 3
    weights = regularizers.face_weights((1.0, 0.3, 0.6))

    def area(sigma):
        return regularizers.surface_area(sigma, res, 0.3 / res, 1e-3, weights)

    def tv(raw):
        return regularizers.total_variation(raw, res, None, weights)

    assert np.abs(check_gradient(area, x0)).max() > 1e-3
    assert np.abs(check_gradient(tv, x0)).max() > 1e-3
