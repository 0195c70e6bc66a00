"""The shadow tests end to end: reference values and gradients for every light type."""

import drjit as dr
import numpy as np
import pytest

from shadowcarve.cameras import Intrinsics, look_at, pixel_rays
from shadowcarve.elements import Bounds, Receiver
from shadowcarve.model import reference
from shadowcarve.model.grid import DensityGrid
from shadowcarve.model.shadow import ShadowConfig, ShadowModel

from .gradcheck import check_gradient
from .test_lightmap import LIGHTS, smooth_sigma

BOUNDS = Bounds((-0.5, 0.0, -0.5), (0.5, 1.0, 0.5))
FLOOR = Receiver(name="floor", center=(0, 0, 0), axis_u=(5, 0, 0), axis_v=(0, 0, -5))


def camera_rays(res=24, eye=(1.6, 1.4, 1.9)):
    import mitsuba as mi

    o, d = pixel_rays(Intrinsics.from_fov(res, res, 45.0), look_at(eye, (0, 0.35, 0), (0, 1, 0)))
    return (mi.Point3f(*o.T.astype(np.float32)), mi.Vector3f(*d.T.astype(np.float32)), o, d)


def reference_transmittance_shadow(sigma, light, o, d, step, bias):
    """Composite 1 - V along each ray by brute force (V marched to the light per sample)."""
    lo, hi = np.asarray(BOUNDS.lo), np.asarray(BOUNDS.hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[:, 1] < 0, -o[:, 1] / d[:, 1], np.inf)
        on_floor = np.all(np.abs((o + np.nan_to_num(t_floor)[:, None] * d)[:, [0, 2]]) <= 5, 1)
        t_floor = np.where(on_floor, t_floor, np.inf)
        ta, tb = (lo - o) / d, (hi - o) / d
    t_in = np.maximum(np.nanmax(np.minimum(ta, tb), 1), 0)
    t_out = np.minimum(np.nanmin(np.maximum(ta, tb), 1), t_floor)
    n = np.maximum(np.ceil((t_out - t_in) / step), 0).astype(int)
    dt = np.where(n > 0, (t_out - t_in) / np.maximum(n, 1), 0)
    trans, shadow = np.ones(len(o)), np.zeros(len(o))
    for k in range(n.max()):
        t = t_in + (k + 0.5) * dt
        x = o + t[:, None] * d
        tau = np.where(k < n, reference.trilinear(sigma, (x - lo) / (hi - lo)) * dt, 0)
        vis = np.exp(-reference.optical_depth_to_light(sigma, BOUNDS, light, x, 0.01, bias))
        shadow += trans * (1 - np.exp(-tau)) * (1 - vis)
        trans *= np.exp(-tau)
    hit = np.isfinite(t_floor)
    x_floor = o + np.where(hit, t_floor, 0)[:, None] * d
    v_floor = np.exp(-reference.optical_depth_to_light(sigma, BOUNDS, light, x_floor, 0.01))
    if light.type == "spot":
        to_x = x_floor - np.asarray(light.position)
        cos = to_x @ np.asarray(light.direction) / np.linalg.norm(to_x, axis=1)
        v_floor = np.where(cos >= np.cos(np.radians(light.cutoff_angle_deg)), v_floor, 0)
    return shadow + np.where(hit, trans * (1 - v_floor), 0)


@pytest.mark.parametrize("name", ["point", "directional", "spot"])
def test_transmittance_test_matches_brute_force(name):

    res = 24
    sigma = smooth_sigma(res) * 3
    grid = DensityGrid(BOUNDS, res, raw=grid_raw(sigma, res))
    model = ShadowModel([LIGHTS[name]], [FLOOR], BOUNDS)
    O, D, o, d = camera_rays(res=14)
    with dr.suspend_grad():
        got = np.asarray(model.predict(grid, grid.sigma(), 0, O, D).shadow)
    step = model.step_length(grid)
    bias = model.config.shadow_bias_voxels * grid.voxel_size
    want = reference_transmittance_shadow(grid.sigma_numpy().astype(np.float64), LIGHTS[name],
                                          o, d, step, bias)
    err = np.abs(got - want)
    assert want.max() > 0.5 and np.mean(err) < 0.005 and np.percentile(err, 99) < 0.03, \
        (np.mean(err), np.percentile(err, 99))


def grid_raw(sigma, res):
    return DensityGrid(BOUNDS, res).activation.raw_for(sigma).astype(np.float32)


@pytest.mark.parametrize("test", ["transmittance", "depth"])
@pytest.mark.parametrize("name", ["point", "directional", "spot"])
def test_shadow_gradients(test, name):
    """Finite differences of the predicted masks, receiver term included."""
    import mitsuba as mi

    res = 6
    grid = DensityGrid(BOUNDS, res)
    model = ShadowModel([LIGHTS[name]], [FLOOR], BOUNDS,
                        ShadowConfig(test=test, beta=0.2, light_res_factor=3))
    O, D, _, _ = camera_rays(res=16)
    rng = np.random.default_rng(5)
    target = mi.Float(rng.random(16 * 16).astype(np.float32))

    def loss(raw):
        grid.raw = raw
        pred = model.predict(grid, grid.sigma(), 0, O, D)
        return dr.sum(dr.square(pred.shadow - target))

    raw0 = rng.normal(size=res**3) * 0.5 + 1.5
    # The depth test's clip has kinks: a small step keeps the differences off them. The
    # transmittance test is smooth, and a larger step keeps float32 round-off small.
    grad = check_gradient(loss, raw0, eps=1e-2 if test == "depth" else 4e-2)
    assert np.abs(grad).max() > 1e-4


def test_shadow_gradients_through_the_marched_grid():
    """The fit's path: a coarse raw grid, marched post-activated at twice the resolution.

    The gradient holds the oblique shadow bias fixed, so the finite differences do too:
    the bias is that of the unperturbed grid."""
    import mitsuba as mi

    from shadowcarve.fitting.config import shadow_config
    from shadowcarve.fitting.presets import resolve

    res = 4
    grid = DensityGrid(BOUNDS, res)
    model = ShadowModel([LIGHTS["point"]], [FLOOR], BOUNDS,
                        shadow_config(resolve("default", lights=4)))
    assert model.config.shadow_bias_max_voxels > model.config.shadow_bias_voxels
    O, D, _, _ = camera_rays(res=16)
    rng = np.random.default_rng(6)
    target = mi.Float(rng.random(16 * 16).astype(np.float32))
    start = rng.normal(size=res**3) * 0.5 + 1.5
    grid.raw = mi.Float(start.astype(np.float32))
    frozen = mi.Float(np.asarray(grid.marched(2).sigma()))
    model._node_bias = lambda view, sigma, *rest: ShadowModel._node_bias(model, view, frozen,
                                                                         *rest)

    def loss(raw):
        grid.raw = raw
        view = grid.marched(2)
        pred = model.predict(view, view.sigma(), 0, O, D)
        return dr.sum(dr.square(pred.shadow - target))

    grad = check_gradient(loss, start, eps=4e-2)
    assert np.abs(grad).max() > 1e-4


def test_empty_scene_predicts_the_lit_floor():
    """No density: the floor is lit everywhere, rays that miss the floor see nothing."""

    grid = DensityGrid(BOUNDS, 8, raw=np.full((8,) * 3, -40.0, np.float32))
    model = ShadowModel([LIGHTS["point"]], [FLOOR], BOUNDS)
    O, D, _, _ = camera_rays()
    with dr.suspend_grad():
        pred = model.predict(grid, grid.sigma(), 0, O, D)
    assert np.abs(np.asarray(pred.shadow)).max() < 1e-3
    assert np.abs(np.asarray(pred.opacity)).max() < 1e-3


@pytest.mark.parametrize("angle, want", [(0.0, 4.0), (60.0, 8.0), (80.0, 12.0), (90.0, 12.0),
                                         (91.4326, 8.0), (120.0, 4.0), (180.0, 4.0)])
def test_shadow_bias_grows_as_a_lit_face_turns_from_the_light(angle, want):
    """A dense half-space y < 0.5 lit by a directional light at ``angle`` from its outward
    normal +y: the bias at the face's nodes is base / cos(angle), clipped at the maximum;
    past the terminator it falls back to the base (half way at cos = -0.025); flat density
    (deep inside, outside) keeps the base."""
    import mitsuba as mi

    from shadowcarve.elements import Light

    res = 16
    c = (np.arange(res) + 0.5) / res
    y = np.broadcast_to(c[None, :, None], (res,) * 3)
    sigma = np.clip((0.5 - y) * 320.0, 0.0, 40.0)  # a ramp two voxels wide, flat around
    a = np.radians(angle)
    light = Light(type="directional", direction=(-np.sin(a), -np.cos(a), 0.0))
    config = ShadowConfig(shadow_bias_voxels=4.0, shadow_bias_max_voxels=12.0)
    model = ShadowModel([light], [FLOOR], BOUNDS, config)
    grid = DensityGrid(BOUNDS, res)
    nodes = mi.UInt32(np.arange(res**3, dtype=np.uint32))
    values = mi.Float(sigma.ravel().astype(np.float32))
    bias = model._node_bias(grid, values, 0, grid.node_positions(), nodes)
    bias = np.asarray(bias).reshape((res,) * 3) / grid.voxel_size
    np.testing.assert_allclose(bias[:, [6, 7], :], want, rtol=1e-4)
    flat = (np.arange(res) < 5) | (np.arange(res) > 8)
    np.testing.assert_allclose(bias[:, flat, :], 4.0, rtol=1e-4)


def test_shadow_bias_is_the_base_where_the_density_is_nearly_flat():
    """Rounding noise in near-empty space must not pick an oblique bias."""
    import mitsuba as mi

    from shadowcarve.elements import Light

    res = 8
    noise = np.random.default_rng(3).normal(size=(res,) * 3) * 1e-6
    light = Light(type="directional", direction=(-1.0, -0.05, 0.0))
    model = ShadowModel([light], [FLOOR], BOUNDS, ShadowConfig(shadow_bias_max_voxels=12.0))
    grid = DensityGrid(BOUNDS, res)
    values = mi.Float((0.01 + noise.ravel()).astype(np.float32))
    bias = np.asarray(model._node_bias(grid, values, 0, grid.node_positions(), None))
    np.testing.assert_allclose(bias / grid.voxel_size, 4.0, rtol=1e-6)


def test_uniform_shadow_bias_is_a_length():
    model = ShadowModel([LIGHTS["point"]], [FLOOR], BOUNDS, ShadowConfig(shadow_bias_voxels=3.0,
                                                                     shadow_bias_max_voxels=3.0))
    grid = DensityGrid(BOUNDS, 8)
    assert model._node_bias(grid, grid.sigma(), 0, grid.node_positions(), None) == \
        pytest.approx(3.0 * grid.voxel_size)


def test_box_filter_matches_scipys_with_clamped_faces(variant):
    import mitsuba as mi
    from scipy import ndimage

    from shadowcarve.model.shadow import _box_filtered

    res = 9
    values = np.random.default_rng(5).random((res,) * 3).astype(np.float32)
    ours = np.asarray(_box_filtered(mi.Float(values.ravel()), res, 1)).reshape((res,) * 3)
    np.testing.assert_allclose(ours, ndimage.uniform_filter(values, 3, mode="nearest"),
                               rtol=1e-5, atol=1e-6)


def test_box_filtered_normals_follow_a_voxel_staircase_better(variant):
    """A plane voxelised as a staircase: the raw central differences turn with its steps,
    those of the box-filtered density point along the plane's normal."""
    import mitsuba as mi

    from shadowcarve.model.shadow import _box_filtered, _density_gradient

    res = 24
    grid = DensityGrid(BOUNDS, res)
    c = (np.arange(res) + 0.5) / res
    zz, yy, xx = np.meshgrid(c, c, c, indexing="ij")
    normal = np.array([1.0, 2.0, 0.0]) / np.sqrt(5.0)
    inside = (xx * normal[0] + yy * normal[1]) < 0.9
    values = mi.Float(np.where(inside, 40.0, 0.0).ravel().astype(np.float32))
    idx = mi.UInt32(np.arange(res**3, dtype=np.uint32))

    def angles(field):
        g = np.stack([np.asarray(a) for a in _density_gradient(field, grid, idx)], -1)
        norm = np.linalg.norm(g, axis=-1)
        cos = -(g @ normal) / np.maximum(norm, 1e-30)
        return np.degrees(np.arccos(np.clip(cos, -1, 1))), norm

    raw, norm = angles(values)
    blurred, _ = angles(_box_filtered(values, res, 1))
    # The staircase's own nodes, away from the box's faces.
    inner = np.zeros((res,) * 3, bool)
    inner[2:-2, 2:-2, 2:-2] = True
    at = (norm.reshape((res,) * 3) > 0) & inner
    assert at.sum() > 100
    raw, blurred = raw.reshape((res,) * 3)[at], blurred.reshape((res,) * 3)[at]
    assert np.mean(blurred) < 0.5 * np.mean(raw)
    assert np.percentile(blurred, 90) < 15.0 < np.percentile(raw, 90)


def test_a_light_ray_spacing_bounds_the_light_maps_rays_not_below_the_grids_need():
    from shadowcarve.model.light_views import rays_for_spacing

    grid = DensityGrid(BOUNDS, 64)  # two rays per node: 128 per side
    light = LIGHTS["point"]
    for spacing in (0.05, 0.001):
        model = ShadowModel([light], [FLOOR], BOUNDS, ShadowConfig(light_ray_spacing=spacing))
        rays = {v.res for v in model.shadow_map(0, grid).views}
        assert rays == {min(128, rays_for_spacing(light, BOUNDS, spacing))}
    assert rays == {128}  # the finer spacing asks for more than the grid does
    unbounded = ShadowModel([light], [FLOOR], BOUNDS, ShadowConfig())
    assert {v.res for v in unbounded.shadow_map(0, grid).views} == {128}
