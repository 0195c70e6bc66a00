"""Hard cases stay numerically stable: finite values and gradients, right values where known."""

import drjit as dr
import numpy as np
import pytest

from shadowcarve.elements import Bounds, Light, Receiver
from shadowcarve.model.grid import DensityGrid
from shadowcarve.model.shadow import ShadowConfig, ShadowModel

BOUNDS = Bounds((-0.5, 0.0, -0.5), (0.5, 1.0, 0.5))
FLOOR = Receiver(name="floor", center=(0, 0, 0), axis_u=(5, 0, 0), axis_v=(0, 0, -5))
POINT = Light(type="point", position=(0.8, 2.0, 0.5))


def rays(origins, directions):
    import mitsuba as mi

    o = np.asarray(origins, np.float64).reshape(-1, 3)
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to(o, d.shape) if len(o) == 1 else o
    return mi.Point3f(*o.T.astype(np.float32)), mi.Vector3f(*d.T.astype(np.float32))


def fan(n=64, seed=0):
    """Rays from around the box toward random points in it."""
    rng = np.random.default_rng(seed)
    eye = np.array([1.5, 1.2, 1.8])
    return rays(eye, rng.random((n, 3)) * [1, 1, 1] + [-0.5, 0, -0.5] - eye)


def run(raw, origin, direction, light=POINT, test="transmittance", receivers=(FLOOR,),
        res=None, target=1.0, **config):
    """Prediction and gradient of an MSE loss; both must be finite."""

    raw = np.asarray(raw, np.float32)
    res = raw.shape[0]
    grid = DensityGrid(BOUNDS, res, raw)
    model = ShadowModel([light], list(receivers), BOUNDS, ShadowConfig(test=test, **config))
    dr.enable_grad(grid.raw)
    pred = model.predict(grid, grid.sigma(), 0, origin, direction)
    loss = dr.sum(dr.square(pred.shadow - target))
    dr.backward(loss)
    out = {k: np.asarray(getattr(pred, k)) for k in ("shadow", "opacity", "depth")}
    grad = np.asarray(dr.grad(grid.raw))
    for name, value in list(out.items()) + [("gradient", grad)]:
        assert np.all(np.isfinite(value)), f"non-finite {name}"
    return out, grad


TESTS = ["transmittance", "depth"]


@pytest.mark.parametrize("test", TESTS)
def test_all_zero_grid_still_learns(test):
    """raw = 0 everywhere (the default start): small density, and a gradient that is not zero."""
    out, grad = run(np.zeros((8,) * 3), *fan(), test=test)
    assert np.abs(grad).max() > 1e-6
    assert out["opacity"].max() < 0.2


@pytest.mark.parametrize("test", TESTS)
def test_empty_grid(test):
    """Nothing casts a shadow. The depth test compares interpolated light distances with
    exact ones, so on the floor it is only close to 0 (within its soft step)."""
    out, _ = run(np.full((8,) * 3, -60.0), *fan(), test=test)
    assert np.abs(out["shadow"]).max() < (1e-4 if test == "transmittance" else 0.05)


@pytest.mark.parametrize("test", TESTS)
def test_saturated_grid(test):
    """A density of 1e6 (raw far beyond the clamp): opaque, finite."""
    out, grad = run(np.full((8,) * 3, 1e6), *fan(), test=test)
    assert out["opacity"].min() > 0.999
    assert np.all(grad == 0)  # beyond the clamp nothing changes the output


def test_voxels_at_the_clamp_limit():
    grid = DensityGrid(BOUNDS, 8)
    raw = np.zeros((8,) * 3, np.float32)
    raw[2:5] = grid.activation.raw_for(np.array(grid.activation.sigma_max))  # exactly at the clamp
    raw[5] = 1e30
    run(raw, *fan(), test="transmittance")


def test_rays_that_miss_the_box():
    o, d = rays([3.0, 3.0, 3.0], [[1, 0, 0], [0, 1, 0], [1, 1, 1]])  # pointing away
    out, grad = run(np.ones((6,) * 3) * 3, o, d, target=0.0)
    np.testing.assert_array_equal(out["opacity"], 0.0)
    np.testing.assert_array_equal(out["shadow"], 0.0)
    assert np.all(grad == 0)


@pytest.mark.parametrize("origin, direction", [
    ([-1.0, 0.5, 0.5], [1, 0, 0]),        # slides along the face z = 0.5
    ([-1.0, 1.0, 0.5], [1, 0, 0]),        # along the edge y = 1, z = 0.5
    ([-0.5, 0.0, -0.5], [1, 1, 1]),       # from a corner, inside
    ([0.0, 0.5, 0.0], [0.3, -0.2, 1]),    # starts inside the box
    ([0.5, 1.0, 0.5], [-1, -1, -1]),      # starts on a corner
])
@pytest.mark.parametrize("test", TESTS)
def test_grazing_and_inside_rays(origin, direction, test):
    o, d = rays(origin, [direction])
    run(np.ones((6,) * 3) * 2, o, d, test=test)


@pytest.mark.parametrize("position", [(0.1, 0.4, -0.2), (0.5, 0.5, 0.0), (0.5, 1.0, 0.5)],
                         ids=["inside", "on a face", "on a corner"])
@pytest.mark.parametrize("test", TESTS)
def test_light_inside_or_on_the_box(position, test):
    run(np.ones((6,) * 3) * 2, *fan(), light=Light(type="point", position=position), test=test)


@pytest.mark.parametrize("light", [Light(type="point", position=(30.0, 0.01, 0.0)),
                                   Light(type="directional", direction=(1.0, -1e-4, 0.0))],
                         ids=["point", "directional"])
def test_light_grazing_the_floor(light):
    out, _ = run(np.ones((6,) * 3) * 2, *fan(), light=light)
    assert out["shadow"].max() <= 1.0 + 1e-5


def test_camera_ray_parallel_to_the_floor():
    o, d = rays([-2.0, 0.0, 0.0], [[1, 0, 0], [1, 0, 0.3]])  # in the floor's plane
    out, _ = run(np.ones((6,) * 3) * 2, o, d)
    assert np.all(out["depth"] >= 0)


def test_zero_length_segments():
    """Rays that reach the floor exactly where they enter the box march nothing."""
    o, d = rays([0.0, 0.0, 2.0], [[0, 0, -1]])  # along the floor, in the box's bottom face
    out, _ = run(np.ones((6,) * 3) * 2, o, d)
    o, d = rays([2.0, 1e-6, 0.0], [[-1, -1e-3, 0]])
    run(np.ones((6,) * 3) * 2, o, d)


def test_very_small_beta():
    run(np.ones((6,) * 3) * 2, *fan(), test="depth", beta=1e-9)


@pytest.mark.parametrize("res", [1, 2])
@pytest.mark.parametrize("test", TESTS)
def test_tiny_grids(res, test):
    out, grad = run(np.ones((res,) * 3), *fan(), test=test)
    assert grad.shape == (res**3,)
    if test == "transmittance":  # the depth test's clip may saturate: zero gradient is right
        assert np.abs(grad).max() > 0


@pytest.mark.parametrize("target", [0.0, 1.0], ids=["all lit", "all shadow"])
def test_uniform_targets(target):
    run(np.zeros((6,) * 3), *fan(), target=target)
