"""Mesh extraction: geometric oracles with known answers (a sphere's volume and area)."""

import numpy as np
import pytest

from shadowcarve.elements import Bounds
from shadowcarve.fitting.mesh import extract, taubin_smooth

RADIUS = 0.35
UNIT = Bounds(lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0))


def voxel_ball(n: int) -> np.ndarray:
    """Occupancy (0/1) of a ball of radius ``RADIUS`` at the unit cube's centre, [z, y, x]."""
    c = (np.arange(n) + 0.5) / n
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    return (((x - 0.5) ** 2 + (y - 0.5) ** 2 + (z - 0.5) ** 2) < RADIUS**2).astype(np.float32)


def test_smoothing_takes_out_the_terracing_of_a_voxelised_sphere():
    # Cut at 0.5, a 0/1 grid gives a terraced surface: the right volume but too much area.
    mesh = extract(voxel_ball(32), UNIT, 0.5)
    volume, area = 4.0 / 3.0 * np.pi * RADIUS**3, 4.0 * np.pi * RADIUS**2
    assert mesh.volume == pytest.approx(volume, rel=0.01)
    assert mesh.area > 1.05 * area
    smooth = extract(voxel_ball(32), UNIT, 0.5, smooth_pairs=10)
    assert smooth.volume == pytest.approx(volume, rel=0.01)
    assert smooth.area == pytest.approx(area, rel=0.015)
    assert len(smooth.faces) == len(mesh.faces) and smooth.is_watertight


def test_smoothing_copies_and_zero_pairs_is_the_identity():
    mesh = extract(voxel_ball(16), UNIT, 0.5)
    before = mesh.vertices.copy()
    assert np.array_equal(taubin_smooth(mesh, 0).vertices, before)
    moved = taubin_smooth(mesh, 3)
    assert np.array_equal(mesh.vertices, before) and not np.allclose(moved.vertices, before)
    assert len(taubin_smooth(extract(np.zeros((4, 4, 4), np.float32), UNIT, 0.5), 3).faces) == 0
