"""Material without evidence: connected parts, layers on a receiver, the removal rule, the
undetermined share."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest

from shadowcarve.elements import Bounds, Receiver
from shadowcarve.fitting.config import schedule_for
from shadowcarve.fitting.configfile import merge
from shadowcarve.fitting.evidence import (
    _along,
    prune_unsupported,
    receiver_layers,
    solid_parts,
    undetermined,
)
from shadowcarve.fitting.frames import compact_masks, thin_fraction, working_width
from shadowcarve.fitting.presets import PRESETS, resolve
from shadowcarve.model.grid import DensityGrid

BOX = Bounds((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))


class _Error:
    """A training error given as a function of the grid, with nothing to march."""

    def __init__(self, of_grid):
        self.of_grid = of_grid

    def __call__(self, grid):
        return self.of_grid(grid)

    @contextmanager
    def covering(self, grid):
        yield


def _grid_with(blobs, res=24, sigma_in=200.0):
    """A grid opaque inside axis-aligned blobs ``(lo, hi)`` in node indices."""
    sigma = np.zeros((res,) * 3, np.float32)
    for lo, hi in blobs:
        sigma[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = sigma_in
    grid = DensityGrid(BOX, res)
    raw = grid.activation.raw_for(np.maximum(sigma, 1e-6)).astype(np.float32)
    return DensityGrid(BOX, res, raw, grid.activation)


def test_parts_are_connected_solids_with_cavities_filled():
    sigma = np.zeros((12, 12, 12))
    sigma[1:6, 1:6, 1:6] = 1.0
    sigma[2:5, 2:5, 2:5] = 0.0  # a closed cavity: part of the solid
    sigma[8:10, 8:10, 8:10] = 1.0
    labels, n = solid_parts(sigma, 0.5)
    assert n == 2
    assert labels[3, 3, 3] == labels[1, 1, 1] != 0


def test_a_part_that_changes_no_mask_is_removed_and_a_needed_one_kept():
    grid = _grid_with([((2, 2, 2), (10, 10, 10)), ((16, 16, 16), (19, 19, 19))])
    level = 10.0

    def error(g):  # only the big block is seen by the "masks"
        s = g.sigma_numpy()
        return 0.0 if s[5, 5, 5] > level else 1000.0

    pruned, report = prune_unsupported(grid, level, _Error(error), min_pixels=1.0)
    assert (report.parts, report.removed) == (2, 1)
    s = pruned.sigma_numpy()
    assert s[5, 5, 5] > level and s[17, 17, 17] < 1e-3
    assert 0 < report.removed_fraction < 0.1


def test_two_floaters_that_hide_each_other_both_go():
    """Tested one at a time against the pruned grid, neither keeps the other."""
    grid = _grid_with([((2, 2, 2), (10, 10, 10)), ((14, 2, 2), (16, 4, 4)),
                       ((14, 18, 18), (16, 20, 20))])
    level = 10.0

    def error(g):  # each floater hides the other's effect; the pair alone is silent
        s = g.sigma_numpy()
        a, b = s[15, 3, 3] > level, s[15, 19, 19] > level
        return (0.0 if s[5, 5, 5] > level else 1000.0) + (5.0 if a != b else 0.0)

    _, report = prune_unsupported(grid, level, _Error(error), min_pixels=10.0)
    assert report.removed == 2


def _floaters_and_a_needed_speck(rise: float):
    """A needed block, 30 silent floaters of 2^3 nodes and one speck (a single node) whose
    removal raises the error by ``rise``; the error function counts its calls."""
    blobs = [((2, 2, 2), (10, 10, 10))]
    blobs += [((2 + 5 * a, 2 + 5 * b, 26), (4 + 5 * a, 4 + 5 * b, 28))
              for a in range(5) for b in range(6)]
    blobs += [((30, 30, 2), (31, 31, 3))]
    grid = _grid_with(blobs, res=32)
    calls = []

    def error(g):
        calls.append(1)
        s = g.sigma_numpy()
        return (0.0 if s[5, 5, 5] > 10.0 else 1000.0) + (0.0 if s[30, 30, 2] > 10.0 else rise)

    return grid, error, calls


def test_many_silent_parts_cost_few_tests_and_the_needed_speck_stays():
    """A refused group is halved: the 20 smallest parts (the speck among them) cost far
    fewer than 20 tests, and the result is the one-by-one result."""
    grid, error, calls = _floaters_and_a_needed_speck(rise=2.0)
    pruned, report = prune_unsupported(grid, 10.0, _Error(error), min_pixels=1.0)
    s = pruned.sigma_numpy()
    assert report.parts == 32 and report.removed == 30
    assert s[5, 5, 5] > 10.0 and s[30, 30, 2] > 10.0 and s[3, 3, 27] < 1e-3
    one_by_one = 1 + 1 + 20 + 12  # the base, the group, its 20 parts, the 12 largest
    assert len(calls) <= one_by_one - 10


def test_a_group_refused_by_much_is_tested_part_by_part():
    grid, error, calls = _floaters_and_a_needed_speck(rise=100.0)
    pruned, report = prune_unsupported(grid, 10.0, _Error(error), min_pixels=1.0)
    assert report.removed == 30 and pruned.sigma_numpy()[30, 30, 2] > 10.0
    assert len(calls) == 1 + 1 + 20 + 12


def test_undetermined_share():
    hull = np.zeros((8, 8, 8), bool)
    hull[2:6, 2:6, 2:6] = True  # 64 voxels
    solid = np.zeros((16, 16, 16), bool)
    solid[4:12, 4:8, 4:12] = True  # half of the hull, at twice the resolution
    out = undetermined(hull, solid)
    assert np.isclose(out["fraction"], 0.5)
    assert out["outside_hull_fraction"] == 0.0


def test_working_width_follows_the_thinnest_parts():
    masks = np.zeros((2, 128, 128), bool)
    masks[:, 40:70, 40:70] = True  # a compact shadow: 64 px keep it
    assert thin_fraction(masks, 64) == 0.0
    assert working_width(masks, 64, 0.25) == 64
    masks[:, 10:120, 100:102] = True  # plus long 2-px-wide legs
    masks[:, 10:120, 110:112] = True
    masks[:, 10:120, 118:120] = True
    assert thin_fraction(masks, 64) > 0.25
    assert working_width(masks, 64, 0.25) == 128
    assert working_width(masks[:, :, :64], 64, 0.25) == 64  # never above the data's own


def test_a_working_image_smaller_than_a_pixel_loses_every_part():
    # A camera with an absurd focal length makes one node cover millions of mask pixels:
    # the answer is "everything is thin", without building a square that size.
    masks = np.zeros((2, 16, 16), bool)
    masks[:, 4:12, 4:12] = True
    assert thin_fraction(masks, 16 / 1e7) == 1.0
    assert thin_fraction(masks, 0.0) == 1.0
    assert thin_fraction(masks, 1.0) == 1.0  # a square of 32 px on a 16 px mask
    assert thin_fraction(masks, 16) == 0.0


def test_the_compact_schedule_runs_where_the_masks_are_compact():
    masks = np.zeros((2, 128, 128), bool)
    masks[:, 40:70, 40:70] = True
    assert compact_masks(masks, 64, 0.25)
    masks[:, 10:120, 100:102] = masks[:, 10:120, 110:112] = masks[:, 10:120, 118:120] = True
    assert not compact_masks(masks, 64, 0.25)  # legs a 64 px image or march would lose
    one = PRESETS["default"]
    assert any(0 < s.supersample < one.model.supersample for s in one.compact_stages)
    assert schedule_for(one, True).stages == one.compact_stages
    assert schedule_for(one, False).stages == one.stages
    assert schedule_for(schedule_for(one, True), True) == schedule_for(one, True)
    several = resolve("default", lights=4)  # its own two schedules, not one light's
    assert schedule_for(several, True).stages == one.several_lights_stages
    assert schedule_for(several, False).stages == one.several_lights_thin_stages
    quick = resolve("quick", lights=4)  # one schedule: no test
    assert quick.compact_stages == () and schedule_for(quick, True).stages == quick.stages
    own = merge(one, {"stages": [{"resolution": 8, "sigma_px": 1.0, "iterations": 2,
                                  "lr": 0.2}]}, "a config file")
    assert own.compact_stages == () and schedule_for(own, True).stages == own.stages


def test_a_node_spacing_covers_focal_times_spacing_over_depth_pixels():
    from types import SimpleNamespace

    from shadowcarve.cameras import Intrinsics, look_at
    from shadowcarve.fitting.frames import pixel_length, voxel_footprint

    toward = look_at((0.0, 0.0, 3.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    away = look_at((0.0, 0.0, 3.0), (0.0, 0.0, 6.0), (0.0, 1.0, 0.0))
    # Working images of 64 px, the data's own 128 px: the footprint is in the data's pixels.
    frames = SimpleNamespace(intrinsics=Intrinsics(64, 64, 32.0, 32.0, 32.0, 32.0),
                             full_size=(128, 128), cameras=np.stack([toward, away]))
    lo, hi = (-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)
    assert np.isclose(voxel_footprint(frames, lo, hi, 10), 64.0 * 0.1 / 3.0)
    assert np.isclose(pixel_length(frames, lo, hi), 3.0 / 32.0)  # a working pixel
    frames.cameras = away[None]
    assert voxel_footprint(frames, lo, hi, 10) == 0.0  # no camera faces the box
    assert pixel_length(frames, lo, hi) == 0.0


def test_the_compact_test_asks_the_compact_schedules_grid_not_the_image():
    from types import SimpleNamespace

    from shadowcarve.cameras import Intrinsics, look_at
    from shadowcarve.fitting.start import marched_as_grid_keeps

    masks = np.zeros((2, 128, 128), bool)
    masks[:, 40:70, 40:70] = True
    masks[:, 10:120, 100:102] = masks[:, 10:120, 110:112] = masks[:, 10:120, 118:120] = True
    frames = SimpleNamespace(intrinsics=Intrinsics(128, 128, 64.0, 64.0, 64.0, 64.0),
                             full_size=(128, 128), full_masks=masks,
                             cameras=look_at((0.0, 0.0, 3.0), (0.0, 0.0, 0.0),
                                             (0.0, 1.0, 0.0))[None])
    box = Bounds((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5))
    cfg = PRESETS["default"]
    # 48 nodes across the box: a spacing is 0.44 px, so 2-px legs are four of them.
    assert marched_as_grid_keeps(frames, box, cfg)
    # 10 nodes: a spacing is 2.1 px and the legs fall below two of them.
    coarse = merge(cfg, {"compact_stages": [dict(s.__dict__, resolution=10)
                                            for s in cfg.compact_stages]}, "test")
    assert not marched_as_grid_keeps(frames, box, coarse)
    assert not marched_as_grid_keeps(frames, box, merge(cfg, {"compact_stages": []}, "test"))


def test_shadow_recall_tells_a_hull_that_misses_the_object(tiny):
    """An empty hull casts none of the observed shadows; the full box casts them all."""
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.config import shadow_config
    from shadowcarve.fitting.evidence import TrainingError
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.presets import PRESETS
    from shadowcarve.fitting.start import hull_grid
    from shadowcarve.model.shadow import ShadowModel

    ds = load_dataset(tiny)
    frames = load_frames(ds, 16, 10)
    model = ShadowModel(ds.lights, ds.receivers, ds.bounds, shadow_config(PRESETS["quick"]))
    error = TrainingError(model, frames, 1)
    empty, full = np.zeros((16,) * 3, bool), np.ones((16,) * 3, bool)
    assert error.shadow_recall(hull_grid(empty, ds.bounds)) == 0.0
    assert error.shadow_recall(hull_grid(full, ds.bounds)) > 0.9


def test_the_edits_march_every_tested_grid_with_the_covering_grids_occupancy(tiny):
    """Within ``covering(full)`` a grid holding less than ``full`` is marched with
    ``full``'s occupancy (the same object, so the same array sizes every test) and its
    error is the one its own occupancy gives."""
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.config import shadow_config
    from shadowcarve.fitting.evidence import TrainingError
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.start import hull_grid
    from shadowcarve.model.shadow import ShadowModel

    ds = load_dataset(tiny)
    frames = load_frames(ds, 16, 10)
    model = ShadowModel(ds.lights, ds.receivers, ds.bounds, shadow_config(PRESETS["quick"]))
    error = TrainingError(model, frames, 1, sparse="always")
    ball = np.zeros((16,) * 3, bool)
    ball[5:11, 2:8, 5:11] = True
    more = ball.copy()
    more[1:4, 9:13, 1:4] = True  # and a floater
    sub, full = hull_grid(ball, ds.bounds), hull_grid(more, ds.bounds)
    own_occupancy, own = error.view(sub)[1], error(sub)
    with error.covering(full):
        occupancy = error.view(sub)[1]
        assert occupancy is error.view(full)[1]
        covered = error(sub)
    assert occupancy.share > own_occupancy.share  # a different march ...
    np.testing.assert_allclose(covered, own, rtol=1e-4)  # ... the same error
    assert error.view(sub)[1] is not occupancy  # each grid its own again


FLOOR = Receiver("floor", (0.5, 0.0, 0.5), (0.5, 0.0, 0.0), (0.0, 0.0, -0.5))


def test_layers_on_the_floor_are_what_lies_low_away_from_what_stands_on_it():
    """A leg standing on the floor keeps its foot; a skirt around it and a flat mound
    beside it are layers; a block floating above the floor is none."""
    res = 24
    grid = DensityGrid(BOX, res)
    solid = np.zeros((res,) * 3, bool)  # [z, y, x]; the floor is y = 0
    solid[10:13, 0:20, 10:13] = True    # a leg
    solid[6:17, 0:2, 6:17] = True       # a skirt around its foot
    solid[2:5, 0:3, 18:22] = True       # a mound on its own
    solid[2:5, 10:14, 2:5] = True       # a floating block
    labels, n = receiver_layers(solid, grid, [FLOOR], 6.0)
    layer = labels > 0
    assert not layer[10:13, :, 10:13].any()        # the leg and its foot
    assert layer[6, 0, 6] and layer[16, 1, 16]     # the skirt's corners
    assert layer[2:5, 0:3, 18:22].all()            # the mound
    assert not layer[2:5, 10:14, 2:5].any()        # nothing above 6 voxels
    assert n == 2                                  # the skirt's ring and the mound
    # The layers hug the floor whichever way its normal points.
    down = Receiver("floor", FLOOR.center, FLOOR.axis_v, FLOOR.axis_u)
    assert np.array_equal(receiver_layers(solid, grid, [down], 6.0)[0] > 0, layer)


@pytest.mark.parametrize("slab", [1, 5])
def test_layers_measured_a_few_planes_at_a_time_are_the_whole_grids(slab):
    """Slab by slab, the layers of a random solid on a tilted floor are those measured
    over the whole grid at once, to the node."""
    res = 20
    grid = DensityGrid(Bounds((-0.7, 0.1, -0.2), (0.5, 0.9, 0.4)), res)
    solid = np.random.default_rng(3).random((res,) * 3) < 0.3
    tilted = Receiver("floor", (0.0, 0.2, 0.1), (0.5, 0.1, 0.0), (0.0, -0.1, -0.4))
    whole, n = receiver_layers(solid, grid, [FLOOR, tilted], 4.0, slab=res)
    labels, m = receiver_layers(solid, grid, [FLOOR, tilted], 4.0, slab=slab)
    assert n == m > 1 and np.array_equal(labels, whole)


def test_coordinates_along_a_direction_are_the_nodes_positions_projected():
    """What the layer test measures heights and feet with, one axis at a time, is the
    nodes' positions projected, on a box of unequal sides and a tilted direction."""
    grid = DensityGrid(Bounds((-0.7, 0.1, -0.2), (0.5, 0.9, 0.4)), 11)
    origin, direction = np.array([0.2, -0.3, 0.1]), np.array([0.3, 0.9, -0.4])
    np.testing.assert_allclose(_along(grid, origin, direction),
                               (grid.node_points() - origin) @ direction, atol=1e-12)


def test_a_layer_no_mask_needs_is_removed_and_its_leg_kept():
    res = 24
    legs = [((10, 0, 10), (13, 20, 13))]
    grid = _grid_with(legs + [((6, 0, 6), (17, 2, 17))], res)
    level = 10.0

    def error(g):  # the "masks" see the leg; the skirt changes nothing
        return 0.0 if g.sigma_numpy()[11, 15, 11] > level else 1000.0

    pruned, report = prune_unsupported(grid, level, _Error(error), 1.0, (FLOOR,), 6.0)
    assert report.parts == 1 and report.layers["removed"] == 1
    s = pruned.sigma_numpy()
    assert s[11, 15, 11] > level and s[11, 0, 11] > level  # the leg and its foot
    assert s[6, 0, 6] < 1e-3 and s[16, 1, 16] < 1e-3       # the skirt is gone
    _, kept = prune_unsupported(grid, level, _Error(lambda g: 1000.0 * (
        g.sigma_numpy()[6, 0, 6] < level)), 1.0, (FLOOR,), 6.0)
    assert kept.layers["removed"] == 0  # a skirt the masks need stays
    _, off = prune_unsupported(grid, level, _Error(error), 1.0, (FLOOR,), 0.0)
    assert off.layers is None and off.removed == 0


def test_a_run_is_scored_anew_when_any_edit_changed_its_grid():
    """The trainer's last evaluation stands for the result only if step 6 changed nothing:
    a layer removed or a piece filled with no part removed changes the grid too."""
    from types import SimpleNamespace

    from shadowcarve.fitting.pipeline import unedited_evaluation

    last = {"stage": 0, "step": 5, "time": 1.0, "mask_iou": 0.8, "volumetric_iou": 0.5}
    trainer = SimpleNamespace(history=SimpleNamespace(evals=[last]),
                              cfg=SimpleNamespace(stages=[SimpleNamespace(iterations=5)]))
    kept = {"mask_iou": 0.8, "volumetric_iou": 0.5}
    assert unedited_evaluation(trainer, {}) == kept  # no edits configured
    unchanged = {"removed": 0, "layers": {"removed": 0}, "fill": {"filled": 0}, "changed": False}
    assert unedited_evaluation(trainer, unchanged) == kept
    for edit in ({"layers": {"removed": 2}}, {"fill": {"filled": 3}}, {"removed": 1}):
        assert unedited_evaluation(trainer, {**unchanged, **edit, "changed": True}) is None
