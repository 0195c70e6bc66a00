"""Deep shadow maps against a direct march to the light, and their gradients."""

import drjit as dr
import numpy as np
import pytest

from shadowcarve.elements import Bounds, Light
from shadowcarve.model import reference
from shadowcarve.model.grid import DensityGrid
from shadowcarve.model.light_views import light_views, rays_for_spacing
from shadowcarve.model.lightmap import DeepShadowMap

from .gradcheck import check_gradient

BOUNDS = Bounds((-0.5, 0.0, -0.5), (0.5, 1.0, 0.5))
LIGHTS = {
    "point": Light(type="point", position=(0.8, 2.0, 0.5)),
    "point inside": Light(type="point", position=(0.1, 0.4, -0.2)),
    "point on a face": Light(type="point", position=(0.5, 0.5, 0.0)),
    "directional": Light(type="directional", direction=(0.3, -1.0, 0.2)),
    "spot": Light(type="spot", position=(0.0, 2.5, 0.3), direction=(0.0, -1.0, -0.1),
                  cutoff_angle_deg=30.0),
}


def smooth_sigma(res):
    """A smooth blob, so that interpolation errors are small and the test is about the map."""
    c = (np.arange(res) + 0.5) / res
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    return 6.0 * np.exp(-((x - 0.5) ** 2 + (y - 0.45) ** 2 + (z - 0.5) ** 2) / 0.04)


def test_views_cover_the_box():
    assert len(light_views(LIGHTS["directional"], BOUNDS, 16, 0.05)) == 1
    assert 1 <= len(light_views(LIGHTS["point"], BOUNDS, 16, 0.05)) <= 3
    assert len(light_views(LIGHTS["point inside"], BOUNDS, 16, 0.05)) == 6


@pytest.mark.parametrize("name", sorted(LIGHTS))
def test_optical_depth_matches_direct_march(name):
    import mitsuba as mi

    res = 24
    sigma = smooth_sigma(res)
    light = LIGHTS[name]
    smap = DeepShadowMap(light, BOUNDS, 64, 0.01).build(
        mi.Float(sigma.ravel().astype(np.float32)), res)
    rng = np.random.default_rng(0)
    x = rng.random((300, 3)) * [1.4, 1.2, 1.4] + [-0.7, -0.1, -0.7]  # inside and around
    if light.type != "directional":  # keep away from the singular point itself
        x = x[np.linalg.norm(x - np.asarray(light.position), axis=1) > 0.05]
    with dr.suspend_grad():
        got = np.asarray(smap.optical_depth(mi.Point3f(*x.T.astype(np.float32))))
    want = reference.optical_depth_to_light(sigma, BOUNDS, light, x, step=0.002)
    assert np.isfinite(got).all()
    err = np.abs(got - want)
    assert np.median(err) < 0.01 and np.percentile(err, 95) < 0.04 * max(want.max(), 1), \
        (np.median(err), np.percentile(err, 95), want.max())


def test_a_built_map_keeps_its_own_density():
    """A marched map is a value: building the same geometry through another density
    leaves it as it was, and the geometry itself holds neither density's maps."""
    import mitsuba as mi

    res = 24
    sigma = smooth_sigma(res)
    smap = DeepShadowMap(LIGHTS["point"], BOUNDS, 32, 0.02)
    x = mi.Point3f(*np.array([[0.0, 0.3, 0.0], [0.1, 0.2, -0.1]], np.float32).T)
    with dr.suspend_grad():
        first = smap.build(mi.Float(sigma.ravel().astype(np.float32)), res)
        before = np.asarray(first.optical_depth(x))
        second = smap.build(mi.Float((3.0 * sigma).ravel().astype(np.float32)), res)
        np.testing.assert_allclose(np.asarray(second.optical_depth(x)), 3.0 * before,
                                   rtol=1e-3)
        np.testing.assert_array_equal(np.asarray(first.optical_depth(x)), before)
    assert before.min() > 0.1
    assert not hasattr(smap, "tau")


@pytest.mark.parametrize("name", ["point", "directional", "point inside"])
def test_gradient_through_the_light_march(name):
    import mitsuba as mi

    res = 6
    grid = DensityGrid(BOUNDS, res)
    smap = DeepShadowMap(LIGHTS[name], BOUNDS, 12, 0.05)
    rng = np.random.default_rng(4)
    x = mi.Point3f(*(rng.random((60, 3)) * [1, 1, 1] + [-0.5, 0, -0.5]).T.astype(np.float32))
    weights = mi.Float(rng.normal(size=60).astype(np.float32))

    def loss(raw):
        sigma = grid.activation(raw)
        return dr.sum(smap.build(sigma, res).visibility(x) * weights)

    grad = check_gradient(loss, rng.normal(size=res**3) * 0.5 + 2.0, eps=2e-2)
    assert np.abs(grad).max() > 1e-4


def _widest_gap(light, res):
    """The largest world distance between neighbouring light rays of ``light``'s views of
    ``res`` rays per side, at the box's farthest distance from the light."""
    gaps = []
    for v in light_views(light, BOUNDS, res, 0.05):
        u0, u1, v0, v1 = v.window
        c = (np.arange(res) + 0.5) / res
        uu, vv = np.meshgrid(u0 + c * (u1 - u0), v0 + c * (v1 - v0))
        fwd, right, up = (np.asarray(a, float) for a in (v.forward, v.right, v.up))
        offsets = uu[..., None] * right + vv[..., None] * up
        if v.perspective:
            d = fwd + offsets
            points = v.r_range[1] * d / np.linalg.norm(d, axis=-1, keepdims=True)
        else:
            points = offsets
        gaps += [np.linalg.norm(np.diff(points, axis=a), axis=-1).max() for a in (0, 1)]
    return max(gaps)


@pytest.mark.parametrize("name", ["point", "point inside", "directional", "spot"])
def test_rays_for_spacing_spaces_the_rays_that_far_apart_at_most(name):
    spacing = 0.02
    n = rays_for_spacing(LIGHTS[name], BOUNDS, spacing)
    assert _widest_gap(LIGHTS[name], n) <= spacing
    assert _widest_gap(LIGHTS[name], n * 3 // 4) > spacing  # not far more rays than needed
