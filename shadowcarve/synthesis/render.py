"""Exact shadow masks, depth and direct-light RGB from a Mitsuba scene.

Per pixel: one camera ray through the pixel centre (``scene.ray_intersect``),
then per light one shadow ray toward it (``scene.ray_test``). Only the effects
the scene calls for are simulated: the scene's delta lights, one at a time, and
its shapes; no indirect light, no soft shadows, no anti-aliasing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..cameras import pixel_rays
from ..scene.loader import CameraView, Scene


@dataclass
class CameraRender:
    """What one camera sees, under each light in turn."""

    depth: np.ndarray
    """Ray distance to the first surface, 0 where there is none; float32 (h, w)."""
    masks: np.ndarray
    """In shadow (hit surface receives no light from that light); bool (lights, h, w)."""
    rgb: np.ndarray
    """Linear RGB radiance under each light alone; float32 (lights, h, w, 3)."""


def _trace(mi_scene, origins: np.ndarray, directions: np.ndarray):
    import mitsuba as mi

    ray = mi.Ray3f(mi.Point3f(*origins.T.astype(np.float32)),
                   mi.Vector3f(*directions.T.astype(np.float32)))
    return ray, mi_scene.ray_intersect(ray)


def _light_terms(scene: Scene, emitter, ray, si, ambient: float):
    """Shadow state and linear radiance of each hit point under one emitter.

    Returns
    -------
    shadow : numpy.ndarray, bool, shape (n,)
    radiance : numpy.ndarray, float32, shape (n, 3)
    """
    import drjit as dr
    import mitsuba as mi

    valid = si.is_valid()
    ds, weight = emitter.sample_direction(si, mi.Point2f(0.5, 0.5), valid)
    # A surface is lit from the side the viewer is on (two-sided surfaces).
    cos_light = dr.dot(si.n, ds.d)
    same_side = cos_light * dr.dot(si.n, -ray.d) > 0
    occluded = scene.mi_scene.ray_test(si.spawn_ray_to(ds.p), valid & same_side)
    # Zero weight: outside a spot light's cone.
    lit = valid & same_side & ~occluded & (dr.max(weight) > 0)
    albedo = si.bsdf().eval_diffuse_reflectance(si, valid)
    radiance = dr.select(lit, albedo * dr.inv_pi * weight * dr.abs(cos_light), 0.0)
    radiance += dr.select(valid, albedo * ambient, 0.0)
    shadow = valid & ~lit
    dr.eval(shadow, radiance)
    return (np.asarray(shadow, dtype=bool),
            np.asarray(radiance, dtype=np.float32).reshape(3, -1).T)


def render_cameras(scene: Scene, views: list[CameraView]) -> list[CameraRender]:
    """Render a batch of cameras (all must share an image size) in one wavefront.

    Parameters
    ----------
    scene
        A loaded scene.
    views
        Cameras to render; their pixels are traced together.

    Returns
    -------
    list of CameraRender
        One per view, in order.
    """
    import drjit as dr

    intr = views[0].intrinsics
    h, w = intr.h, intr.w
    rays = [pixel_rays(v.intrinsics, v.c2w) for v in views]
    origins = np.concatenate([r[0] for r in rays])
    directions = np.concatenate([r[1] for r in rays])
    ray, si = _trace(scene.mi_scene, origins, directions)
    depth = np.asarray(dr.select(si.is_valid(), si.t, 0.0), dtype=np.float32)
    per_light = [_light_terms(scene, e, ray, si, scene.render.ambient) for e in scene.emitters]
    masks = np.stack([s for s, _ in per_light]).reshape(len(per_light), len(views), h, w)
    rgb = np.stack([r for _, r in per_light]).reshape(len(per_light), len(views), h, w, 3)
    depth = depth.reshape(len(views), h, w)
    return [CameraRender(depth=depth[k], masks=masks[:, k], rgb=rgb[:, k])
            for k in range(len(views))]
