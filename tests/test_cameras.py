"""The OpenGL camera convention, checked against Mitsuba's own sensor."""

import numpy as np
import pytest

from shadowcarve.cameras import Intrinsics, Orbit, look_at, pixel_rays, project
from shadowcarve.scene.loader import camera_from_sensor, load_scene

from .conftest import FLOOR, write_scene


def test_look_at_is_opengl():
    c2w = look_at([0, 0, 5], [0, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(c2w[:3, 2], [0, 0, 1], atol=1e-12)  # -Z looks at the target
    np.testing.assert_allclose(c2w[:3, 1], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(c2w[:3, 0], [1, 0, 0], atol=1e-12)
    assert np.linalg.det(c2w[:3, :3]) == pytest.approx(1.0)


def test_known_pose_is_not_mirrored():
    """Camera on +Z looking at the origin: world +X is image right, world +Y is image top."""
    intr = Intrinsics.from_fov(64, 48, 60.0)
    c2w = look_at([0, 0, 5], [0, 0, 0], [0, 1, 0])
    uv = project(intr, c2w, np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0]]))
    assert uv[0, 0] > intr.cx and uv[0, 1] == pytest.approx(intr.cy)
    assert uv[1, 1] < intr.cy and uv[1, 0] == pytest.approx(intr.cx)
    np.testing.assert_allclose(uv[2], [intr.cx, intr.cy])


def test_project_inverts_pixel_rays():
    intr = Intrinsics(w=20, h=10, fl_x=30.0, fl_y=25.0, cx=9.0, cy=6.0)
    c2w = look_at([1, 2, 3], [0, 0.5, 0], [0, 1, 0])
    o, d = pixel_rays(intr, c2w)
    uv = project(intr, c2w, o + 2.0 * d)
    uu, vv = np.meshgrid(np.arange(20) + 0.5, np.arange(10) + 0.5)
    np.testing.assert_allclose(uv, np.stack([uu.ravel(), vv.ravel()], 1), atol=1e-9)


def test_pixel_rays_match_mitsuba_sensor(tmp_path):
    """Our rays through pixel centres equal Mitsuba's perspective sensor's rays."""
    import mitsuba as mi

    body = FLOOR + """
    <sensor type="perspective" id="cam">
        <float name="fov" value="50"/>
        <transform name="to_world"><lookat origin="1, 2, 3" target="0, 0.3, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/></film>
    </sensor>
    <shape type="sphere" id="ball"/>
    <emitter type="point"><point name="position" x="0" y="3" z="0"/></emitter>"""
    scene = load_scene(write_scene(tmp_path, body, 'receivers = ["floor"]'))
    sensor = scene.mi_scene.sensors()[0]
    view = camera_from_sensor(sensor)
    o, d = pixel_rays(view.intrinsics, view.c2w)
    uu, vv = np.meshgrid(np.arange(32) + 0.5, np.arange(24) + 0.5)
    film_pos = mi.Point2f((uu.ravel() / 32).astype(np.float32), (vv.ravel() / 24).astype(np.float32))
    ray, _ = sensor.sample_ray(0.0, 0.0, film_pos, mi.Point2f(0.5, 0.5))
    np.testing.assert_allclose(np.asarray(ray.d).reshape(3, -1).T, d, atol=1e-5)
    # Mitsuba starts its rays on the near plane: same line, so the offset is along d.
    offset = np.asarray(ray.o).reshape(3, -1).T - o
    np.testing.assert_allclose(np.cross(offset, d), 0.0, atol=1e-5)


def test_orbit_band_and_count():
    orbit = Orbit(views=50, radius=2.0, elevation_deg=(10.0, 40.0), target=(0, 1, 0))
    poses = orbit.poses()
    assert poses.shape == (50, 4, 4)
    offsets = poses[:, :3, 3] - np.array([0, 1, 0])
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), 2.0)
    elevation = np.degrees(np.arcsin(offsets[:, 1] / 2.0))
    assert elevation.min() >= 10.0 and elevation.max() <= 40.0
    # every camera looks at the target
    forward = -poses[:, :3, 2]
    np.testing.assert_allclose(np.einsum("ij,ij->i", forward, -offsets / 2.0), 1.0, atol=1e-9)
    np.testing.assert_allclose(orbit.poses(), poses)  # deterministic


def test_synthesized_image_is_not_mirrored(tmp_path):
    """A ball at world (+1, +1) seen from +Z lands in the image's top-right quadrant."""
    from shadowcarve.synthesis.render import render_cameras

    body = """
    <sensor type="perspective">
        <float name="fov" value="60"/>
        <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="30"/></film>
    </sensor>
    <shape type="sphere" id="ball"><point name="center" x="1" y="1" z="0"/><float name="radius" value="0.3"/></shape>
    <emitter type="point"><point name="position" x="0" y="0" z="5"/></emitter>"""
    scene = load_scene(write_scene(tmp_path, body))
    depth = render_cameras(scene, scene.cameras)[0].depth
    rows, cols = np.nonzero(depth > 0)
    assert len(rows) > 10
    assert rows.max() < 15 and cols.min() >= 20  # top half (v down), right half


def test_in_image_keeps_the_pixels_inside_and_drops_points_behind():
    from shadowcarve.cameras import in_image

    intr = Intrinsics(4, 2, 1.0, 1.0, 2.0, 1.0)
    uv = np.array([[0.0, 0.0], [3.99, 1.99], [4.0, 1.0], [1.0, 2.0], [-0.01, 1.0],
                   [np.nan, np.nan]])
    assert in_image(intr, uv).tolist() == [True, True, False, False, False, False]
