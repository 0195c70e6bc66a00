"""Exact shadow masks of a mesh reproduce synth's masks of the same object."""

import numpy as np
import trimesh

from shadowcarve.data.dataset import load_dataset
from shadowcarve.fitting.frames import load_frames
from shadowcarve.fitting.mesh_masks import mask_iou

from .test_fit import sphere_dataset

SPOT = ('<emitter type="spot"><float name="cutoff_angle" value="12"/><transform name="to_world">'
        '<lookat origin="1, 3, 0.5" target="0, 0.2, 0" up="0, 0, 1"/></transform></emitter>')


def ball(radius: float) -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    mesh.apply_translation([0.0, 0.5, 0.0])
    return mesh


def test_the_true_ball_explains_its_masks_and_others_do_not(tmp_path):
    """Under 8 point lights: the ball itself scores near 1; a smaller or a larger ball
    less; no mesh at all (a bare floor is lit everywhere) scores 0."""
    ds = load_dataset(sphere_dataset(tmp_path, views=8, size=32))
    frames = load_frames(ds, 32, 10)
    true, small, large, empty = mask_iou(
        [ball(0.4), ball(0.34), ball(0.46), trimesh.Trimesh()], frames, np.arange(len(frames.train)),
        ds.lights, ds.receivers)
    assert true > 0.98
    assert small < true - 0.05 and large < true - 0.05
    assert empty == 0.0


def test_spot_light_cone_is_shadow(tmp_path):
    """Surfaces outside a spot light's cone are in shadow, as synth renders them."""
    data = sphere_dataset(tmp_path, views=8, size=32, lights=SPOT)
    ds = load_dataset(data)
    frames = load_frames(ds, 32, 10)
    (score,) = mask_iou([ball(0.4)], frames, np.arange(len(frames.train)), ds.lights,
                        ds.receivers)
    assert score > 0.98
    assert frames.masks.mean() > 0.3  # the cone leaves most of the floor dark
