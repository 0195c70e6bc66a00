"""Conservative carving: what it removes must be empty, whatever the image size."""

import numpy as np
import pytest

from shadowcarve.data.dataset import load_dataset
from shadowcarve.fitting import carve as carving
from shadowcarve.fitting.frames import load_frames
from shadowcarve.fitting.start import clip_to_receivers
from shadowcarve.model.grid import DensityGrid

from .conftest import point_lights
from .test_fit import sphere_dataset


@pytest.fixture(scope="module")
def sharp(tmp_path_factory):
    """The 8-light sphere (radius 0.4 at y = 0.5), 24 views of 128 px."""
    return load_dataset(sphere_dataset(tmp_path_factory.mktemp("sharp"), size=128))


def carved_away(ds, image_size: int, res: int, factor=None, monkeypatch=None):
    """(removed, total) voxel centres inside the sphere."""
    frames = load_frames(ds, image_size, 10)
    bounds = clip_to_receivers(ds.bounds, ds, frames)
    if factor is not None:
        monkeypatch.setattr(carving, "pixel_factor", lambda *args: factor)
    hull = carving.carve(frames, ds.lights, ds.receivers, bounds, res, 20)
    grid = DensityGrid(bounds, res)
    p = grid.node_positions()
    centres = np.stack([np.asarray(p.x), np.asarray(p.y), np.asarray(p.z)], axis=1)
    depth = 0.4 - np.linalg.norm(centres - [0.0, 0.5, 0.0], axis=1)
    inside = depth > 0
    return int(np.count_nonzero(inside & ~hull.ravel())), int(np.count_nonzero(inside))


def test_pixel_factor_keeps_evidence_pixels_a_voxel_wide(sharp):
    frames = load_frames(sharp, 128, 10)
    bounds = clip_to_receivers(sharp.bounds, sharp, frames)
    def factor(frames, res):
        return carving.pixel_factor(frames, bounds, DensityGrid(bounds, res).voxel_size)

    assert factor(frames, 8) > factor(frames, 32) >= 1
    assert factor(load_frames(sharp, 16, 10), 32) == 1


@pytest.mark.parametrize("res", [16, 24])
def test_carving_keeps_the_object_with_small_pixels(sharp, res):
    """128 px images against a coarse carving grid: pixels a fifth of a voxel wide at 16^3
    (measured without the pixel factor: all 1208 inside centres carved at 16^3, 220 of
    4224 at 24^3; with it, none)."""
    lost, inside = carved_away(sharp, 128, res)
    assert inside > 1000 and lost == 0


def test_small_pixels_without_the_factor_carve_the_object(sharp, monkeypatch):
    """The failure that the pixel factor prevents (so the test above can fail)."""
    lost, inside = carved_away(sharp, 128, 16, factor=1, monkeypatch=monkeypatch)
    assert lost > 0.5 * inside


HIGH_LIGHTS = point_lights(0.67, 3.13, 30 + 90 * np.arange(4))  # 78 degrees up
PLATE = ('<shape type="cube" id="plate"><transform name="to_world">'
         '<scale x="0.3" y="0.025" z="0.24"/><translate y="0.025"/></transform></shape>')


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    """A plate 0.05 thick on the floor under four lights 78 degrees high, 24 views of 64 px:
    its top is lit like the floor and its shadow falls under itself."""
    from shadowcarve.scene.loader import load_scene
    from shadowcarve.synthesis.synthesize import synthesize

    from .conftest import FLOOR, write_scene

    folder = tmp_path_factory.mktemp("plate")
    sidecar = """
        receivers = ["floor"]
        [camera]
        width = 64
        height = 64
        fov_deg = 40.0
        [orbit]
        views = 24
        radius = 3.0
        elevation_deg = [15.0, 65.0]
        target = [0.0, 0.025, 0.0]
    """
    scene = load_scene(write_scene(folder / "scene", FLOOR + PLATE + HIGH_LIGHTS, sidecar))
    synthesize(scene, folder / "data")
    return load_dataset(folder / "data")


def test_the_hull_keeps_a_plate_lit_on_top(plate):
    """The shadow-volume start carves a plate lit on top away (its shadowed floor is seen
    lit, through it) while the plate's shadow stays cast by its rim; the fit's hull is
    carved from the full box and keeps it."""
    from shadowcarve.fitting.evaluate import Evaluator
    from shadowcarve.fitting.presets import resolve
    from shadowcarve.fitting.start import checked_hull, choose_bounds

    cfg = resolve("default", lights=len(plate.lights))
    frames = load_frames(plate, 64, 10)
    bounds, _ = choose_bounds(plate, frames, cfg)
    res = cfg.carve.resolution
    p = DensityGrid(bounds, res).node_positions()
    centres = np.stack([np.asarray(p.x), np.asarray(p.y), np.asarray(p.z)], axis=1)
    inside = np.all(np.abs(centres - [0.0, 0.025, 0.0]) < [0.3, 0.025, 0.24], axis=1)
    assert inside.sum() > 50

    first = carving.carve(frames, plate.lights, plate.receivers, bounds, res, 20,
                          shadow_volume_start=True)
    assert np.mean(first.ravel()[inside]) < 0.5
    hull, check = checked_hull(plate, frames, bounds, cfg, Evaluator(plate, frames, bounds, cfg))
    assert check["trusted"]
    assert np.mean(hull.ravel()[inside]) > 0.9


CONE_AND_BOX = (
    '<shape type="ply" id="cone"><string name="filename" value="cone.ply"/></shape>'
    '<shape type="cube" id="box"><transform name="to_world"><scale value="0.1"/>'
    '<translate x="0.45" y="0.1" z="0.3"/></transform></shape>')


@pytest.fixture(scope="module")
def lit_cone(tmp_path_factory):
    """A cone (radius 0.25, height 0.7) under a light 78 degrees high, steeper than its
    sides: lit all over, it casts no shadow beyond its base; a box beside it casts one.
    60 views of 128 px, so that light paths at the cone's side graze it within a voxel."""
    import trimesh

    from shadowcarve.scene.loader import load_scene
    from shadowcarve.synthesis.synthesize import synthesize

    from .conftest import FLOOR, write_scene

    folder = tmp_path_factory.mktemp("lit_cone")
    cone = trimesh.creation.cone(0.25, 0.7, sections=64)
    cone.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    (folder / "scene").mkdir()
    cone.export(folder / "scene" / "cone.ply")
    sidecar = """
        receivers = ["floor"]
        [camera]
        width = 128
        height = 128
        fov_deg = 40.0
        [orbit]
        views = 60
        radius = 3.0
        elevation_deg = [15.0, 65.0]
        target = [0.0, 0.3, 0.0]
    """
    light = point_lights(0.67, 3.13, [30])
    scene = load_scene(write_scene(folder / "scene", FLOOR + CONE_AND_BOX + light, sidecar))
    synthesize(scene, folder / "data")
    return load_dataset(folder / "data")


def cone_kept(ds, res: int, **rules) -> float:
    """The share of the cone's voxel centres that carving (with ``rules``) keeps."""
    frames = load_frames(ds, 128, 10)
    bounds = clip_to_receivers(ds.bounds, ds, frames)
    hull = carving.carve(frames, ds.lights, ds.receivers, bounds, res, 20,
                         **{"shadow_volume_start": False, **rules})
    p = DensityGrid(bounds, res).node_positions()
    x, y, z = np.asarray(p.x), np.asarray(p.y), np.asarray(p.z)
    inside = (y > 0) & (np.hypot(x, z) < 0.25 * (1 - y / 0.7))
    assert inside.sum() > 100
    return float(hull.ravel()[inside].mean())


@pytest.mark.parametrize("res", [16, 24])
def test_a_sight_clearance_keeps_an_object_lit_all_over(lit_cone, res):
    assert cone_kept(lit_cone, res, sight_clearance=1) == 1.0


@pytest.mark.parametrize("res", [16, 24])
def test_a_floor_consensus_keeps_more_of_an_object_lit_all_over(lit_cone, res):
    """The consensus slows the chain below (floor under the cone is reached clear by few of
    the rays that reach it) without stopping it at these sizes."""
    assert cone_kept(lit_cone, res, floor_consensus=0.3) > cone_kept(lit_cone, res) + 0.1


def test_carving_without_a_sight_clearance_eats_an_object_lit_all_over(lit_cone):
    """What the clearance and the consensus prevent (so the tests above can fail): light
    paths that graze the cone carve a voxel of it, rays let through those holes reach lit
    floor behind and carve their light paths deeper, round after round."""
    assert cone_kept(lit_cone, 16, sight_clearance=0) < 0.8


def test_the_shadow_volume_start_carves_an_object_lit_all_over(lit_cone):
    """Why the fit's hull does not start from the shadow volume: the floor under the cone
    is seen lit (through the cone), so the cone's voxels are left out of it."""
    assert cone_kept(lit_cone, 16, shadow_volume_start=True) < 0.5


def test_the_report_says_when_the_hull_was_carved_again():
    from shadowcarve.fitting.report import evidence_lines

    def text(**hull):
        return " ".join(evidence_lines({"hull": hull}))

    assert "Carved hull" not in text(carving="full box", shadow_recall=0.97, trusted=True)
    assert "twice as fine" in text(carving="full box, twice as fine", shadow_recall=0.95,
                                   trusted=True)
    assert "whole box" in text(carving="full box, twice as fine", shadow_recall=0.6,
                               trusted=False)
