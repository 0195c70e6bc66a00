"""The exported grid, rendered by Mitsuba's own volumetric path tracer, agrees with the kernel."""

import drjit as dr
import numpy as np

from shadowcarve.cameras import MITSUBA_TO_OPENGL, Intrinsics, look_at, pixel_rays
from shadowcarve.elements import Bounds, Light, Receiver
from shadowcarve.model.grid import DensityGrid
from shadowcarve.model.march import march
from shadowcarve.model.rays import receiver_hit, segments
from shadowcarve.model.shadow import ShadowModel

from .test_lightmap import smooth_sigma

BOUNDS = Bounds((-0.5, 0.0, -0.5), (0.5, 1.0, 0.5))
LIGHT = Light(type="point", position=(0.9, 2.2, 0.6), intensity=(30.0, 30.0, 30.0))
# The floor sits just below the box: a floor in the plane of the medium's boundary leaves
# Mitsuba unsure whether a shadow ray starting on it is inside the medium.
FLOOR = Receiver(name="floor", center=(0, -0.01, 0), axis_u=(4, 0, 0), axis_v=(0, 0, -4))


def mitsuba_render(grid, vol_path, c2w, intr, with_medium, spp):
    import mitsuba as mi

    lo, ext = np.asarray(BOUNDS.lo), grid.extent
    scene = {
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": 16},
        "sensor": {"type": "perspective", "fov": float(np.degrees(2 * np.arctan(intr.w / 2 / intr.fl_x))),
                   "to_world": mi.ScalarTransform4f(c2w @ np.linalg.inv(MITSUBA_TO_OPENGL)),
                   "film": {"type": "hdrfilm", "width": intr.w, "height": intr.h,
                            "rfilter": {"type": "box"}, "pixel_format": "luminance"},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "light": {"type": "point", "position": list(LIGHT.position),
                  "intensity": {"type": "rgb", "value": 30.0}},
        "floor": {"type": "rectangle", "bsdf": {"type": "diffuse"},
                  "to_world": mi.ScalarTransform4f().translate([0, -0.01, 0])
                  .rotate([1, 0, 0], -90).scale(4)},
    }
    if with_medium:
        scene["box"] = {"type": "cube", "bsdf": {"type": "null"},
                        "interior": grid.mitsuba_medium(vol_path),
                        "to_world": mi.ScalarTransform4f().translate((lo + ext / 2).tolist())
                        .scale((ext / 2).tolist())}
    image = mi.render(mi.load_dict(scene), seed=1)
    return np.asarray(image)[..., 0]


def test_shadow_of_the_exported_medium(tmp_path):
    """Mitsuba's floor radiance with / without the medium = camera T x light visibility.

    Mitsuba renders the exported ``.vol`` as a heterogeneous medium with its
    ``volpath`` integrator (delta and ratio tracking); we predict the same ratio as
    the camera ray's transmittance times the floor point's visibility from the light.
    """
    import mitsuba as mi

    res = 24
    grid = DensityGrid(BOUNDS, res)
    grid.raw = mi.Float(grid.activation.raw_for(smooth_sigma(res) * 2).ravel().astype(np.float32))
    vol = tmp_path / "density.vol"
    grid.write_vol(vol)
    intr = Intrinsics.from_fov(32, 32, 55.0)
    c2w = look_at((1.3, 1.5, 1.8), (0.0, 0.3, 0.0), (0, 1, 0))
    with_medium = mitsuba_render(grid, vol, c2w, intr, True, spp=2048)
    without = mitsuba_render(grid, vol, c2w, intr, False, spp=2048)
    lit = without > 1e-3
    ratio = np.where(lit, with_medium / np.maximum(without, 1e-9), 0).ravel()

    # Mitsuba's box filter averages each pixel: average 4 x 4 of our rays per pixel too.
    o, d = pixel_rays(intr.scaled(4 * intr.w, 4 * intr.h), c2w)
    O, D = mi.Point3f(*o.T.astype(np.float32)), mi.Vector3f(*d.T.astype(np.float32))
    model = ShadowModel([LIGHT], [FLOOR], BOUNDS)
    with dr.suspend_grad():
        sigma = grid.sigma()
        t_recv, _ = receiver_hit(O, D, [FLOOR])
        trans, _, _ = march(sigma, segments(O, D, BOUNDS, t_recv, model.step_length(grid), 0.5),
                            res)
        smap = model.shadow_map(0, grid).build(sigma, res)
        vis = smap.visibility(dr.fma(D, dr.select(dr.isfinite(t_recv), t_recv, 0.0), O))
    def box_filter(x):
        return np.asarray(x).reshape(intr.h, 4, intr.w, 4).mean(axis=(1, 3)).ravel()

    ours = box_filter(trans * vis)
    on_floor = lit.ravel() & (box_filter(dr.isfinite(t_recv)) == 1)
    err = np.abs(ours - ratio)[on_floor]
    assert on_floor.sum() > 500 and (ours[on_floor] < 0.5).sum() > 30  # real shadow is compared
    # Measured: mean 0.0009, 99th percentile 0.012 (Mitsuba's noise at 2048 spp included).
    assert np.mean(err) < 0.005 and np.percentile(err, 99) < 0.03, (np.mean(err),
                                                                     np.percentile(err, 99))
