"""The scene -> dataset cache: a dataset is made again when anything it depends on changes."""

from __future__ import annotations

import json

import numpy as np
import trimesh

from shadowcarve.data.cache import referenced_files, resolve_dataset, scene_hash

from .conftest import FLOOR, write_scene

SIDECAR = """
    receivers = ["floor"]
    [camera]
    width = 32
    height = 32
    fov_deg = 40.0
    [orbit]
    views = 3
    radius = 3.0
    elevation_deg = [20.0, 50.0]
    target = [0.0, 0.3, 0.0]
"""
BODY = FLOOR + """
    <shape type="ply" id="object"><string name="filename" value="meshes/box.ply"/></shape>
    <emitter type="point" id="lamp">
        <point name="position" x="1" y="3" z="1"/><rgb name="intensity" value="20"/>
    </emitter>"""


def _write_box(path, size):
    path.parent.mkdir(parents=True, exist_ok=True)
    box = trimesh.creation.box([size] * 3)
    box.apply_translation([0, size / 2, 0])
    box.export(path)


def test_the_scene_names_its_mesh(tmp_path):
    xml = write_scene(tmp_path, BODY, SIDECAR)
    assert referenced_files(xml) == [tmp_path / "meshes" / "box.ply"]


def test_an_edited_mesh_makes_a_new_dataset(tmp_path):
    xml = write_scene(tmp_path / "scene", BODY, SIDECAR)
    mesh = tmp_path / "scene" / "meshes" / "box.ply"
    _write_box(mesh, 0.3)
    before = scene_hash(xml)
    first = resolve_dataset(xml, tmp_path / "data")
    assert len(json.loads((first / "transforms.json").read_text())["frames"]) == 3
    stamp = (first / ".scene_hash").stat().st_mtime_ns
    assert resolve_dataset(xml, tmp_path / "data") == first  # unchanged: the cache answers
    assert (first / ".scene_hash").stat().st_mtime_ns == stamp

    _write_box(mesh, 0.6)  # the same scene and sidecar, another mesh
    assert scene_hash(xml) != before
    assert resolve_dataset(xml, tmp_path / "data") == first
    gt = trimesh.load(first / "gt_mesh.ply")
    np.testing.assert_allclose(gt.bounds[1] - gt.bounds[0], 0.6, atol=1e-5)
