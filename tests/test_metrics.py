"""Geometry metrics against known answers (spheres), and the training-view subset."""

import numpy as np
import pytest
import trimesh

from shadowcarve.fitting.frames import chosen_cameras
from shadowcarve.fitting.metrics import GroundTruth, geometry, inside_mesh


@pytest.fixture(scope="module")
def unit_sphere():
    return GroundTruth(trimesh.creation.icosphere(subdivisions=5, radius=1.0))


def test_identical_mesh_scores_perfectly(variant, unit_sphere):
    m = geometry(unit_sphere.mesh, unit_sphere)
    assert m.iou > 0.995
    assert m.chamfer < 2e-3
    assert m.fscore > 0.99


def test_scaled_sphere_has_the_known_iou_and_chamfer(variant, unit_sphere):
    big = trimesh.creation.icosphere(subdivisions=5, radius=1.1)
    m = geometry(big, unit_sphere)
    assert m.iou == pytest.approx(1 / 1.1**3, rel=0.02)
    # Every point of either surface is 0.1 from the other: Chamfer = 0.1 / diagonal.
    assert m.chamfer == pytest.approx(0.1 / (2 * np.sqrt(3)), rel=0.05)
    assert m.fscore < 0.01  # 0.1 is far above 1 % of the diagonal (0.035)


def test_inside_mesh_counts_crossings(variant):
    box = trimesh.creation.box(extents=(2, 2, 2))
    pts = np.array([[0, 0, 0], [0.9, -0.9, 0.5], [1.1, 0, 0], [0, 0, -3]])
    assert inside_mesh(box, pts).tolist() == [True, True, False, False]


def test_chosen_cameras_spreads_evenly_and_keeps_all_when_asked():
    frame_camera = np.repeat(np.arange(10), 2)
    train = np.ones(20, bool)
    picked = np.unique(frame_camera[chosen_cameras(frame_camera, train, 3)])
    assert picked.tolist() == [0, 4, 9] or picked.tolist() == [0, 5, 9]
    assert chosen_cameras(frame_camera, train, 0).all()
    assert chosen_cameras(frame_camera, train, 50).all()
