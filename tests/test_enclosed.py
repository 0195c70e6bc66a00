"""Solids, not shells: the fit's outline hull and the fill rule (``fitting/enclosed.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from shadowcarve.fitting.enclosed import fill_enclosed, outline_hull
from shadowcarve.fitting.evidence import TrainingError
from shadowcarve.model.grid import DensityGrid

RES = 24
#: The box shell's node range per axis [z, y, x] and its walls' thickness.
LO, HI, WALL = np.array([6, 2, 6]), np.array([18, 14, 18]), 2
LEVEL = 10.0


def _open_box(bounds, sigma_in=200.0):
    """A box shell open at the bottom (the side on the floor), as a grid of ``RES`` nodes."""
    sigma = np.zeros((RES,) * 3, np.float32)
    sigma[LO[0]:HI[0], LO[1]:HI[1], LO[2]:HI[2]] = sigma_in
    sigma[LO[0] + WALL:HI[0] - WALL, LO[1]:HI[1] - WALL, LO[2] + WALL:HI[2] - WALL] = 0.0
    grid = DensityGrid(bounds, RES)
    raw = grid.activation.raw_for(np.maximum(sigma, 1e-6)).astype(np.float32)
    return DensityGrid(bounds, RES, raw, grid.activation)


def _inside():
    """The shell's hollow, bool (RES, RES, RES)."""
    out = np.zeros((RES,) * 3, bool)
    out[LO[0] + WALL:HI[0] - WALL, LO[1]:HI[1] - WALL, LO[2] + WALL:HI[2] - WALL] = True
    return out


@pytest.fixture(scope="module")
def setting(tiny):
    """The tiny dataset's frames and a training error on them."""
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.config import shadow_config
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.presets import PRESETS
    from shadowcarve.model.shadow import ShadowModel

    ds = load_dataset(tiny)
    frames = load_frames(ds, 16, 10)
    model = ShadowModel(ds.lights, ds.receivers, ds.bounds, shadow_config(PRESETS["quick"]))
    return ds, frames, TrainingError(model, frames, 1)


def test_the_outline_hull_of_a_shell_open_underneath_holds_its_hollow(setting):
    """Cameras looking down never see into a box open at the bottom: its outlines are the
    solid box's, so its hollow is inside all of them, and space far from it is not."""
    ds, frames, error = setting
    hull = outline_hull(_open_box(ds.bounds), error, frames)
    assert hull[_inside()].all()
    z, y, x = np.indices((RES,) * 3)
    far = (np.maximum(LO[0] - z, z - HI[0] + 1) > 4) | (np.maximum(LO[2] - x, x - HI[2] + 1) > 4) \
        | (y - HI[1] + 1 > 4)
    assert not hull[far].any()


def test_the_outline_hull_among_some_nodes_is_the_whole_hull_there(setting):
    ds, frames, error = setting
    grid = _open_box(ds.bounds)
    among = np.zeros((RES,) * 3, bool)
    among[::2, 1::3] = True
    whole = outline_hull(grid, error, frames)
    part = outline_hull(grid, error, frames, among=among)
    assert whole[among].any() and not part[~among].any()
    np.testing.assert_array_equal(part[among], whole[among])


def test_the_outline_hull_projected_a_few_nodes_at_a_time_is_the_same(setting, monkeypatch):
    """Nodes projected into each camera in parts of 1000 (not a divisor of the grid's
    13824) give the hull of all of them at once."""
    from shadowcarve.fitting import enclosed

    ds, frames, error = setting
    grid = _open_box(ds.bounds)
    whole = outline_hull(grid, error, frames)
    monkeypatch.setattr(enclosed, "NODES_PER_PROJECTION", 1000)
    parts = outline_hull(grid, error, frames)
    assert whole.any() and not whole.all()
    np.testing.assert_array_equal(parts, whole)


class _Judge(TrainingError):
    """The real outlines, and an error that only asks whether the hollow is filled."""

    def __init__(self, error, cost_of_filling):
        self.__dict__.update(error.__dict__)
        self.cost = cost_of_filling

    def __call__(self, grid):
        return self.cost if grid.sigma_numpy()[12, 6, 12] > LEVEL else 0.0


@pytest.mark.parametrize("cost, filled", [(0.0, True), (100.0, False)])
def test_the_hollow_is_filled_unless_the_masks_refuse_it(setting, cost, filled):
    ds, frames, error = setting
    grid = _open_box(ds.bounds)
    allowed = np.ones((RES,) * 3, bool)
    out, report = fill_enclosed(grid, LEVEL, _Judge(error, cost), frames, allowed, 1.0)
    sigma = out.sigma_numpy()
    assert (sigma[_inside()] > LEVEL).all() == filled
    assert (report.filled > 0) == filled
    assert report.pieces >= 1
    assert (sigma > LEVEL).sum() >= (grid.sigma_numpy() > LEVEL).sum()


def test_nothing_is_filled_outside_the_allowed_space(setting):
    ds, frames, error = setting
    grid = _open_box(ds.bounds)
    out, report = fill_enclosed(grid, LEVEL, _Judge(error, 0.0), frames,
                                np.zeros((RES,) * 3, bool), 1.0)
    assert (report.pieces, report.filled) == (0, 0)
    assert np.array_equal(out.sigma_numpy(), grid.sigma_numpy())


def test_the_report_says_what_was_filled():
    from shadowcarve.fitting.report import evidence_lines

    def text(**fill):
        return " ".join(evidence_lines({"prune": {"fill": fill}}))

    assert "Filled: 3 of 5 pieces" in text(pieces=5, filled=3, filled_fraction=0.2)
    assert "Filled" not in text(pieces=5, filled=0, filled_fraction=0.0)


def test_the_report_says_when_the_fit_was_refined_after_the_edits():
    from shadowcarve.fitting.report import evidence_lines

    refined = {"refined": {"steps": 150, "first": {}}}
    assert "Refined: 150 more steps" in " ".join(evidence_lines({"prune": refined}))
    assert "Refined" not in " ".join(evidence_lines({"prune": {"removed": 0}}))
