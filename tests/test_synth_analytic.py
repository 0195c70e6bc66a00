"""Synthesis against closed form: a sphere above a floor under a point light."""

import numpy as np
from scipy import ndimage

from shadowcarve.cameras import pixel_rays
from shadowcarve.scene.loader import load_scene
from shadowcarve.synthesis.render import render_cameras

CENTER, RADIUS, LIGHT = np.array([0.0, 0.5, 0.0]), 0.3, np.array([0.8, 2.0, 0.5])


def ray_sphere(o, d):
    """Nearest positive hit distance of unit rays with the sphere, inf for a miss."""
    oc = o - CENTER
    b = np.einsum("ij,ij->i", oc, d)
    disc = b**2 - (np.einsum("ij,ij->i", oc, oc) - RADIUS**2)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc > 0) & (t > 0), t, np.inf)


def segment_hits_sphere(p, q):
    """Whether each segment p -> q passes within RADIUS of the centre."""
    d = q - p
    s = np.clip(np.einsum("ij,ij->i", CENTER - p, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    closest = p + s[:, None] * d
    return np.linalg.norm(closest - CENTER, axis=1) < RADIUS


def analytic(view):
    """Closed-form (mask, depth, hit kind) images: kind 0 none, 1 sphere, 2 floor."""
    o, d = pixel_rays(view.intrinsics, view.c2w)
    t_sphere = ray_sphere(o, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[:, 1] < 0, -o[:, 1] / d[:, 1], np.inf)
    t = np.minimum(t_sphere, t_floor)
    kind = np.where(np.isinf(t), 0, np.where(t_sphere <= t_floor, 1, 2))
    p = o + np.where(np.isinf(t), 0, t)[:, None] * d
    normal = (p - CENTER) / RADIUS
    to_light = LIGHT - p
    sphere_dark = np.einsum("ij,ij->i", normal, to_light) <= 0  # attached shadow
    floor_dark = segment_hits_sphere(p, np.broadcast_to(LIGHT, p.shape))  # cast shadow
    mask = np.where(kind == 1, sphere_dark, np.where(kind == 2, floor_dark, False))
    shape = (view.intrinsics.h, view.intrinsics.w)
    return mask.reshape(shape), np.where(kind == 0, 0, t).reshape(shape), kind.reshape(shape)


def boundary(*images):
    """Pixels whose 3x3 neighbourhood is not uniform in any of the images."""
    out = np.zeros(images[0].shape, bool)
    for img in images:
        img = img.astype(np.int64)
        out |= ndimage.maximum_filter(img, 3) != ndimage.minimum_filter(img, 3)
    return out


def test_masks_and_depth_match_closed_form(sphere_scene):
    scene = load_scene(sphere_scene)
    renders = render_cameras(scene, scene.cameras)
    seen = {"sphere dark": 0, "sphere lit": 0, "floor dark": 0, "floor lit": 0}
    for view, render in zip(scene.cameras, renders):
        mask, depth, kind = analytic(view)
        interior = ~boundary(mask, kind)
        assert render.masks.shape == (1,) + mask.shape
        assert np.array_equal(render.masks[0][interior], mask[interior])
        on_sphere = interior & (kind == 1)
        np.testing.assert_allclose(render.depth[on_sphere], depth[on_sphere], rtol=1e-5)
        on_floor = interior & (kind == 2)
        np.testing.assert_allclose(render.depth[on_floor], depth[on_floor], rtol=1e-4)
        assert np.all(render.depth[interior & (kind == 0)] == 0)
        assert interior.mean() > 0.8
        for name, where in (("sphere", on_sphere), ("floor", on_floor)):
            seen[f"{name} dark"] += int(mask[where].sum())
            seen[f"{name} lit"] += int((~mask[where]).sum())
    # The comparison covered attached and cast shadows and lit surfaces alike.
    assert min(seen.values()) > 20, seen


def test_rgb_is_dark_exactly_in_shadow(sphere_scene):
    scene = load_scene(sphere_scene)
    render = render_cameras(scene, scene.cameras[:1])[0]
    visible = render.depth > 0
    lum = render.rgb[0].sum(-1)
    assert np.all(lum[render.masks[0]] == 0)  # no ambient in this scene
    assert np.all(lum[visible & ~render.masks[0]] > 0)
