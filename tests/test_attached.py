"""Attached shadows: faces turned away from the light are dark even where the part is
thinner than the shadow bias; the factor matches its NumPy twin and its gradients are
finite-difference checked."""

import drjit as dr
import numpy as np
import pytest

from shadowcarve.elements import Bounds, Light
from shadowcarve.model.attached import facing, facing_numpy
from shadowcarve.model.grid import DensityGrid
from shadowcarve.model.shadow import ShadowConfig, ShadowModel

from .gradcheck import check_gradient
from .test_lightmap import LIGHTS, smooth_sigma
from .test_shadow_model import BOUNDS, FLOOR, camera_rays, grid_raw


@pytest.mark.parametrize("name", ["point", "directional"])
def test_facing_matches_numpy(name):
    box = Bounds((-0.5, 0.0, -0.4), (0.5, 0.8, 0.5))  # not a cube: spacing per axis
    res = 12
    sigma = smooth_sigma(res) * 40
    grid = DensityGrid(box, res, raw=DensityGrid(box, res).activation.raw_for(sigma))
    with dr.suspend_grad():
        got = np.asarray(facing(grid, grid.sigma(), LIGHTS[name])).reshape((res,) * 3)
    want = facing_numpy(grid.sigma_numpy(), grid.extent, LIGHTS[name], box.lo)
    assert want.min() < 0.2 and want.max() > 0.8
    np.testing.assert_allclose(got, want, atol=2e-4)


def _plate(res=32):
    """An opaque plate 1.6 voxels thick, far thinner than the 4-voxel shadow bias."""
    box = Bounds((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    ax = (np.arange(res) + 0.5) / res * 2 - 1
    zz, yy, xx = np.meshgrid(ax, ax, ax, indexing="ij")
    inside = (np.abs(yy) < 0.05) & (np.abs(xx) < 0.5) & (np.abs(zz) < 0.5)
    grid = DensityGrid(box, res)
    sigma = np.where(inside, -np.log(0.01) / grid.voxel_size, 0.0)
    return box, DensityGrid(box, res, grid.activation.raw_for(sigma).astype(np.float32))


def test_a_thin_plate_is_dark_on_its_far_side_only_with_attached_shadows():
    import mitsuba as mi

    box, grid = _plate()
    light = Light(type="directional", direction=(0.2, -1.0, 0.1))  # from above
    o = np.array([[0.1, -2.0, 0.05], [0.1, 2.0, 0.05]], np.float32)  # below, above
    d = np.array([[0.1, 1.0, 0.0], [0.1, -1.0, 0.0]], np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    shadows = {}
    for attached in (False, True):
        model = ShadowModel([light], [], box, ShadowConfig(attached_shadows=attached))
        with dr.suspend_grad():
            pred = model.predict(grid, grid.sigma(), 0, mi.Point3f(*o.T), mi.Vector3f(*d.T))
        shadows[attached] = np.asarray(pred.shadow)
    below, above = 0, 1
    assert shadows[False][below] < 0.1  # the bias skips the whole plate: lit from below
    assert shadows[True][below] > 0.9  # the far side is dark, as the masks say
    assert shadows[True][above] < 0.1 and shadows[False][above] < 0.1


@pytest.mark.parametrize("name", ["point", "directional"])
def test_attached_shadow_gradients(name):
    """Finite differences of the predicted masks with the facing factor on."""
    import mitsuba as mi

    res = 6
    grid = DensityGrid(BOUNDS, res)
    model = ShadowModel([LIGHTS[name]], [FLOOR], BOUNDS,
                        ShadowConfig(light_res_factor=3, attached_shadows=True))
    O, D, _, _ = camera_rays(res=16)
    rng = np.random.default_rng(7)
    target = mi.Float(rng.random(16 * 16).astype(np.float32))

    def loss(raw):
        grid.raw = raw
        pred = model.predict(grid, grid.sigma(), 0, O, D)
        return dr.sum(dr.square(pred.shadow - target))

    raw0 = grid_raw(smooth_sigma(res) * 3, res).ravel() + rng.normal(size=res**3) * 0.3
    grad = check_gradient(loss, raw0, eps=4e-2)
    assert np.abs(grad).max() > 1e-4
