"""Bundled scenes, the sidecar, and what each scene element makes synthesis do."""

import numpy as np
import pytest

from shadowcarve.data.dataset import load_dataset
from shadowcarve.errors import SceneError
from shadowcarve.scene.loader import ground_truth_mesh, load_scene
from shadowcarve.scene.sidecar import load_sidecar
from shadowcarve.synthesis.render import render_cameras
from shadowcarve.synthesis.synthesize import synthesize

from .conftest import FLOOR, SCENES, write_scene

BUNDLED = sorted(p.name for p in SCENES.glob("*.xml"))
LIGHT = '<emitter type="point"><point name="position" x="0.5" y="2" z="0.5"/></emitter>'
BALL = '<shape type="sphere" id="ball"><point name="center" x="0" y="0.5" z="0"/>' \
       '<float name="radius" value="0.3"/></shape>'
ORBIT = """
    [camera]
    width = 16
    height = 16
    [orbit]
    views = 2
    target = [0.0, 0.3, 0.0]
"""


def test_the_required_scenes_are_bundled():
    for name in ("bunny", "bunny_lights8", "bunny_onecam", "bunny_sun", "cuboid", "chair",
                 "vase", "eccv"):
        assert f"{name}.xml" in BUNDLED


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scene_synthesises(name, tmp_path):
    has_orbit = load_sidecar(SCENES / name).orbit is not None
    scene = load_scene(SCENES / name, views=2 if has_orbit else None, resolution=16)
    result = synthesize(scene, tmp_path / "ds")
    ds = load_dataset(tmp_path / "ds")
    assert result.frames == len(ds.frames) == len(scene.cameras) * len(scene.lights)
    assert len(scene.cameras) == (2 if has_orbit else 1)
    assert ds.masks().any(), "no shadow at all: the light or cameras are misplaced"
    gt = ground_truth_mesh(scene)
    assert gt.is_watertight and gt.volume > 0
    lo, hi = np.asarray(ds.bounds.lo), np.asarray(ds.bounds.hi)
    assert np.all(gt.bounds[0] >= lo) and np.all(gt.bounds[1] <= hi)


def test_light_counts_of_the_multi_light_scenes():
    assert len(load_scene(SCENES / "bunny_lights8.xml", views=1, resolution=8).lights) == 8
    onecam = load_scene(SCENES / "bunny_onecam.xml", resolution=8)
    assert len(onecam.cameras) == 1 and len(onecam.lights) >= 16
    sun = load_scene(SCENES / "bunny_sun.xml", views=1, resolution=8)
    assert [light.type for light in sun.lights] == ["directional"]


def test_no_floor_means_no_floor(tmp_path):
    """Without a receiver, rays that miss the object see nothing: mask 0, depth 0."""
    scene = load_scene(write_scene(tmp_path, BALL + LIGHT, ORBIT))
    render = render_cameras(scene, scene.cameras)[0]
    background = render.depth == 0
    assert background.mean() > 0.3
    assert not render.masks[0][background].any()
    assert scene.receivers == []


def test_each_light_is_simulated_alone(tmp_path):
    two = LIGHT + '<emitter type="point"><point name="position" x="-1" y="2" z="0"/></emitter>'
    scene = load_scene(write_scene(tmp_path, FLOOR + BALL + two, 'receivers = ["floor"]' + ORBIT))
    render = render_cameras(scene, scene.cameras)[0]
    assert render.masks.shape[0] == 2
    assert not np.array_equal(render.masks[0], render.masks[1])


def test_spot_light_cone(tmp_path):
    """Outside a spot light's cone the floor receives no light: it is in shadow."""
    spot = """<emitter type="spot"><float name="cutoff_angle" value="15"/>
        <transform name="to_world"><lookat origin="0, 3, 0" target="0, 0, 0" up="0, 0, 1"/></transform>
    </emitter>"""
    high_ball = BALL.replace('y="0.5"', 'y="5"')  # out of view, casts no shadow in the cone
    scene = load_scene(write_scene(tmp_path, FLOOR + high_ball + spot,
                                   'receivers = ["floor"]' + ORBIT))
    assert scene.lights[0].type == "spot" and scene.lights[0].cutoff_angle_deg == 15
    render = render_cameras(scene, scene.cameras)[0]
    on_floor = render.depth > 0
    dark = render.masks[0] & on_floor
    assert dark.any() and (on_floor & ~render.masks[0]).any()


def test_ambient_lifts_shadows(tmp_path):
    sidecar = 'receivers = ["floor"]\n[render]\nambient = 0.1\n' + ORBIT
    scene = load_scene(write_scene(tmp_path, FLOOR + BALL + LIGHT, sidecar))
    render = render_cameras(scene, scene.cameras)[0]
    assert np.all(render.rgb[0][render.masks[0]].sum(-1) > 0)


@pytest.mark.parametrize("body, sidecar, message", [
    (BALL + LIGHT, "bogus = 1", "unknown key"),
    (BALL + LIGHT, "receivers = ['wall']" + ORBIT, r"receiver\(s\) \['wall'\] are not shape ids"),
    (BALL, ORBIT, "has no light"),
    (FLOOR + LIGHT, 'receivers = ["floor"]' + ORBIT, "no object to reconstruct"),
    (BALL + LIGHT, "", "no cameras"),
    (BALL + '<shape type="rectangle"><emitter type="area"/></shape>', ORBIT,
     "is a AreaLight; shadowcarve simulates point, spot and directional"),
    (BALL + LIGHT, ORBIT + "radius = -1\n", "radius > 0"),
    (BALL + LIGHT + "<shape type='ply'><string name='filename' value='nope.ply'/></shape>", ORBIT,
     "Mitsuba cannot load it"),
])
def test_bad_scenes(tmp_path, body, sidecar, message):
    path = write_scene(tmp_path, body, sidecar)
    with pytest.raises(SceneError, match=message) as err:
        load_scene(path)
    assert "\n" not in str(err.value)


def test_views_need_an_orbit(tmp_path):
    with pytest.raises(SceneError, match="--views needs an"):
        load_scene(SCENES / "bunny_onecam.xml", views=3)
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "missing.xml")
