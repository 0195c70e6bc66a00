"""The ``falling`` shadow bias (``model/falling.py``) against its NumPy reference and on
analytic ramps."""

import numpy as np
import pytest

from shadowcarve.elements import Light
from shadowcarve.model import reference
from shadowcarve.model.falling import FALL_TOLERANCE, STEPS_PER_VOXEL, falling_length
from shadowcarve.model.grid import DensityGrid
from shadowcarve.model.shadow import ShadowConfig, ShadowModel

from .test_lightmap import LIGHTS, smooth_sigma
from .test_shadow_model import BOUNDS, FLOOR


def walk(sigma: np.ndarray, light: Light,
         config: ShadowConfig = ShadowConfig(shadow_bias_rule="falling")):
    """Shadow bias (in voxels, [z, y, x]) at every node of ``sigma`` under ``light``,
    through :class:`ShadowModel` with ``config`` (by default the ``falling`` rule)."""
    import mitsuba as mi

    res = sigma.shape[0]
    grid = DensityGrid(BOUNDS, res)
    model = ShadowModel([light], [FLOOR], BOUNDS, config)
    values = mi.Float(sigma.ravel().astype(np.float32))
    length = model._node_bias(grid, values, 0, grid.node_positions(), None)
    return np.asarray(length).reshape((res,) * 3) / grid.voxel_size


@pytest.mark.parametrize("name", ["point", "directional"])
def test_falling_length_matches_the_reference(variant, name):
    import mitsuba as mi

    res = 20
    sigma = smooth_sigma(res).astype(np.float32)
    grid = DensityGrid(BOUNDS, res)
    x = grid.node_positions()
    light = LIGHTS[name]
    points = np.stack([np.asarray(x.x), np.asarray(x.y), np.asarray(x.z)], 1).astype(float)
    toward, _ = light.toward(points)
    ours = falling_length(mi.Float(sigma.ravel()), grid, mi.UInt32(np.arange(res**3)), x,
                          mi.Vector3f(*(mi.Float(toward[:, i]) for i in range(3))))
    step = grid.voxel_size / STEPS_PER_VOXEL
    count = int(np.ceil(np.linalg.norm(grid.extent) / grid.voxel_size * STEPS_PER_VOXEL))
    want = reference.falling_length(sigma, BOUNDS, points, toward, step, count, FALL_TOLERANCE)
    assert (want > 0).mean() > 0.2  # the blob's lit side, not a vacuous comparison
    np.testing.assert_allclose(np.asarray(ours), want, atol=1e-5)


def half_space(res: int) -> np.ndarray:
    """Dense below y = 0.5, a ramp two voxels wide, flat around (as in test_shadow_model)."""
    c = (np.arange(res) + 0.5) / res
    y = np.broadcast_to(c[None, :, None], (res,) * 3)
    return np.clip((0.5 - y) * 320.0, 0.0, 40.0)


@pytest.mark.parametrize("angle", [0.0, 60.0, 80.0])
def test_falling_bias_leaves_a_lit_faces_ramp(variant, angle):
    """Lit at ``angle`` from the face's normal, the walk from each ramp node ends on the
    first step past the face (the interpolated density is zero from the first empty node,
    y = c[8], up), whatever the angle: the ramp is skipped, nothing more."""
    res = 16
    a = np.radians(angle)
    length = walk(half_space(res), Light(type="directional",
                                         direction=(-np.sin(a), -np.cos(a), 0.0)))
    c = (np.arange(res) + 0.5) / res
    rise = np.cos(a) / STEPS_PER_VOXEL / res  # height gained per step
    for j in (6, 7):  # the ramp's nodes
        steps = np.ceil((c[8] - c[j]) / rise - 1e-9)
        # Columns whose walk stays inside the box (the light leans toward +x).
        near = c + steps * np.tan(a) * rise < 1.0
        assert near.sum() >= 4
        np.testing.assert_allclose(length[:, j, near], steps / STEPS_PER_VOXEL, atol=1e-4)


@pytest.mark.parametrize("angle", [120.0, 180.0])
def test_falling_bias_is_zero_on_faces_turned_away_and_inside(variant, angle):
    """Lit from behind, the density toward the light rises: no bias, so a face turned away
    is shadowed by its own body; deep inside (flat) and outside (empty) neither."""
    res = 16
    a = np.radians(angle)
    length = walk(half_space(res), Light(type="directional",
                                         direction=(-np.sin(a), -np.cos(a), 0.0)))
    np.testing.assert_array_equal(length, 0.0)


def test_falling_bias_clears_a_grazing_lit_face(variant):
    """The half-space lit 85 degrees from its normal: from the ramp's lower node the light
    path out of the ramp is 2 / cos 85 = 23 voxels long. The walk covers it; the oblique
    rule's bias stops at its cap, 12 voxels, inside the ramp."""
    res = 32
    c = (np.arange(res) + 0.5) / res
    y = np.broadcast_to(c[None, :, None], (res,) * 3)
    sigma = np.clip((c[res // 2] - y) * 20.0 * res, 0.0, 40.0)  # 40, 20, 0 at j = 14, 15, 16
    a = np.radians(85.0)
    light = Light(type="directional", direction=(-np.sin(a), -np.cos(a), 0.0))
    length = walk(sigma, light)
    oblique = walk(sigma, light, ShadowConfig(shadow_bias_voxels=4.0,
                                              shadow_bias_max_voxels=12.0))
    j = res // 2 - 2
    column = c + 2.0 * np.tan(a) / res < 1.0 - 0.5 / res  # the way out stays in the box
    assert column.sum() >= 4
    out = 2.0 / np.cos(a)
    assert np.all(length[:, j, column] >= out - 1.0 / STEPS_PER_VOXEL)
    assert np.all(length[:, j, column] <= out + 1.0 / STEPS_PER_VOXEL)
    np.testing.assert_allclose(oblique[:, j, column], 12.0, rtol=1e-2)  # at its cap


def test_the_rule_reaches_the_model_and_is_checked():
    from shadowcarve.errors import ShadowcarveError
    from shadowcarve.fitting.config import shadow_config
    from shadowcarve.fitting.presets import resolve

    cfg = resolve("default", flags={"model": {"shadow_bias_rule": "falling"}})
    assert shadow_config(cfg).shadow_bias_rule == "falling"
    assert shadow_config(resolve("default")).shadow_bias_rule == "oblique"
    with pytest.raises(ShadowcarveError):
        resolve("default", flags={"model": {"shadow_bias_rule": "steep"}})
    with pytest.raises(ValueError):
        ShadowConfig(shadow_bias_rule="steep")
