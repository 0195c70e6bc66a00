"""The validation suite's shapes, draws and scene files."""

from __future__ import annotations

import numpy as np
import pytest

from shadowcarve.scene.loader import load_scene
from shadowcarve.scene.shapes import SHAPES
from shadowcarve.scene.suite import (
    PLACEMENTS,
    SEVERAL,
    light_positions,
    suite,
    write_suite_scene,
)


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_every_shape_is_a_watertight_solid_of_its_seed(name):
    build = SHAPES[name][1]
    a, b = build(np.random.default_rng(3)), build(np.random.default_rng(3))
    assert a.is_watertight and a.volume > 1e-3
    np.testing.assert_array_equal(a.vertices, b.vertices)  # a seed is one shape
    lo, hi = a.bounds
    assert np.all(hi - lo < 2.0), "the orbit (radius 3, 40 degree view) must frame it"
    if SHAPES[name][0] != "floating":
        assert abs(lo[1]) < 1e-6, "stands on the floor"
    else:
        assert lo[1] > 0.05, "floats above the floor"


def test_the_suite_covers_every_shape_with_both_light_counts():
    entries = suite()
    assert len(entries) == 2 * len(SHAPES) >= 48
    assert {e.name for e in entries} == {f"{s}_l{n}" for s in SHAPES for n in (1, SEVERAL)}
    assert {e.placement for e in entries} == set(PLACEMENTS)


def test_another_draw_shares_no_seed_folder_or_shape():
    first, second = suite(0, (1,)), suite(1, (1,))
    assert not {e.seed for e in first} & {e.seed for e in second}
    assert not {e.name for e in first} & {e.name for e in second}
    assert all(e.name.endswith("_s1") for e in second)
    assert [e.placement for e in first] == [e.placement for e in second]
    changed = [e0.shape for e0, e1 in zip(first, second)
               if not np.allclose(SHAPES[e0.shape][1](np.random.default_rng(e0.seed)).bounds,
                                  SHAPES[e1.shape][1](np.random.default_rng(e1.seed)).bounds)]
    assert len(changed) == len(SHAPES), "every shape is drawn anew"
    with pytest.raises(ValueError, match="seed"):
        suite(-1)


@pytest.mark.parametrize("placement", sorted(PLACEMENTS))
def test_lights_sit_at_their_placement(placement):
    entry = next(e for e in suite(0, (SEVERAL,)) if e.placement == placement)
    centre = np.array([0.0, 0.3, 0.0])
    pos = light_positions(entry, centre)
    elevation, distance = PLACEMENTS[placement]
    offsets = pos - centre
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), distance, rtol=1e-9)
    np.testing.assert_allclose(np.degrees(np.arcsin(offsets[:, 1] / distance)), elevation)
    azimuth = np.sort(np.arctan2(offsets[:, 2], offsets[:, 0]) % (2 * np.pi))
    np.testing.assert_allclose(np.diff(azimuth), 2 * np.pi / SEVERAL, atol=1e-9)


def test_a_written_entry_is_an_ordinary_scene(tmp_path):
    entry = next(e for e in suite(1, (SEVERAL,)) if e.shape == "cup")
    xml = write_suite_scene(entry, tmp_path, width=32, views=3)
    assert xml == tmp_path / "cup_l4_s1" / "cup_l4_s1.xml"
    scene = load_scene(xml)
    assert len(scene.lights) == SEVERAL
    assert len(scene.cameras) == 3
    assert write_suite_scene(entry, tmp_path) == xml  # a cache: written once


def test_overhead_and_relief_scenes_are_seen_from_straight_above(tmp_path):
    """The overhead variant: one camera looking straight down, OVERHEAD_LIGHTS lights at
    their elevations; a relief has no floor, so ``auto`` fits its depth map first."""
    from shadowcarve.fitting.methods import candidate_methods
    from shadowcarve.scene.overhead import (
        OVERHEAD_ELEVATIONS,
        OVERHEAD_LIGHTS,
        overhead_light_positions,
        relief_mesh,
        write_overhead_scene,
        write_relief_scene,
    )

    lights = overhead_light_positions(3, np.zeros(3))
    elevation = np.degrees(np.arcsin(lights[:, 1] / np.linalg.norm(lights, axis=1)))
    assert len(lights) == OVERHEAD_LIGHTS
    assert np.allclose(np.sort(elevation), np.linspace(*OVERHEAD_ELEVATIONS, OVERHEAD_LIGHTS))
    assert relief_mesh(np.random.default_rng(0)).is_watertight
    entry = suite(0, (1,))[0]
    for xml, floor in ((write_overhead_scene(entry, tmp_path), True),
                       (write_relief_scene(0, tmp_path), False)):
        scene = load_scene(xml)
        assert len(scene.cameras) == 1 and bool(scene.receivers) == floor
        c2w = scene.cameras[0].c2w
        assert np.allclose(-c2w[:3, 2], [0, -1, 0], atol=1e-6)
        assert candidate_methods("auto", np.stack([c2w]), scene.receivers) == \
            (("fit", "depth_map") if floor else ("depth_map", "fit"))
