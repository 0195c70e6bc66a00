"""Geometry metrics against known answers (spheres), and the training-view subset."""

import numpy as np
import pytest
import trimesh

from shadowcarve.elements import Bounds
from shadowcarve.fitting.frames import chosen_cameras
from shadowcarve.fitting.metrics import (
    GroundTruth,
    geometry,
    inside_lattice,
    inside_mesh,
    lattice,
    lattice_axes,
    voxel_fraction,
)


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


def test_voxel_fraction_of_a_box_on_voxel_faces_is_exact(variant):
    """A box whose faces lie on voxel faces fills its voxels and nothing else; [z, y, x]."""
    box = trimesh.creation.box(bounds=[[-0.5, -0.25, 0.0], [0.5, 0.75, 0.5]])
    frac = voxel_fraction(box, Bounds((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)), 8)
    expect = np.zeros((8, 8, 8))
    expect[4:6, 3:7, 2:6] = 1.0  # z in [0, 0.5], y in [-0.25, 0.75], x in [-0.5, 0.5]
    np.testing.assert_array_equal(frac, expect)


def test_voxel_fraction_of_a_sphere_sums_to_its_volume(variant):
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.8)
    frac = voxel_fraction(sphere, Bounds((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)), 16)
    assert frac.sum() * (2.0 / 16) ** 3 == pytest.approx(4 / 3 * np.pi * 0.8**3, rel=0.01)
    assert 0.0 < frac[8, 8, 14] < 1.0 and frac[8, 8, 8] == 1.0 and frac[0, 0, 0] == 0.0


def test_inside_mesh_counts_crossings(variant):
    box = trimesh.creation.box(extents=(2, 2, 2))
    pts = np.array([[0, 0, 0], [0.9, -0.9, 0.5], [1.1, 0, 0], [0, 0, -3]])
    assert inside_mesh(box, pts).tolist() == [True, True, False, False]


def winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """The generalised winding number (sum of the triangles' signed solid angles / 4 pi,
    Van Oosterom and Strackee): 1 inside a closed, consistently oriented mesh, 0 outside,
    exactly, with no rays to miss a crossing. Slow: (points x faces) work."""
    tri = mesh.vertices[mesh.faces]
    out = np.zeros(len(points))
    for lo in range(0, len(points), 512):
        r = tri[None] - points[lo:lo + 512, None, None, :]  # (p, f, 3, 3)
        a, b, c = r[..., 0, :], r[..., 1, :], r[..., 2, :]
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc
               + np.einsum("pfi,pfi->pf", b, c) * la + np.einsum("pfi,pfi->pf", c, a) * lb)
        out[lo:lo + 512] = 2.0 * np.arctan2(det, den).sum(-1) / (4.0 * np.pi)
    return out


def _noisy_sphere():
    """A closed sphere with vertex noise of half an edge: folds where rays can slip."""
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    mesh.vertices += np.random.default_rng(3).normal(0.0, 0.03, mesh.vertices.shape)
    return mesh


@pytest.mark.parametrize("make", [
    lambda: trimesh.creation.box(extents=(1.0, 0.5, 2.0)),  # faces along the lattice's lines
    lambda: trimesh.creation.torus(0.5, 0.2), _noisy_sphere])
def test_lattice_inside_test_agrees_with_the_winding_number(variant, make):
    """The fast path (one ray per lattice line, ``inside_lattice``) against the exact,
    obvious one (the winding number at every point; |w| = 1 inside a fold, like parity),
    and no worse than one ray per point (``inside_mesh``): a few points next to the noisy
    sphere's folds may differ, out of 13,824."""
    mesh = make()
    points = lattice(mesh, 24)
    truth = np.abs(winding_number(mesh, points)) > 0.5
    fast = inside_lattice(mesh, lattice_axes(mesh, 24))
    assert fast.shape == truth.shape and 0.05 < truth.mean() < 0.95
    wrong = np.count_nonzero(fast != truth)
    assert wrong <= 4 and wrong <= np.count_nonzero(inside_mesh(mesh, points) != truth)


def test_chosen_cameras_spreads_evenly_and_keeps_all_when_asked():
    frame_camera = np.repeat(np.arange(10), 2)
    train = np.ones(20, bool)
    picked = np.unique(frame_camera[chosen_cameras(frame_camera, train, 3)])
    assert picked.tolist() == [0, 4, 9] or picked.tolist() == [0, 5, 9]
    assert chosen_cameras(frame_camera, train, 0).all()
    assert chosen_cameras(frame_camera, train, 50).all()


def test_a_fitted_grid_is_scored_on_the_held_out_masks_once(tiny, monkeypatch):
    """The evaluator keeps the last grid's held-out numbers: the method choice and the
    run's record read them without predicting the held-out frames again."""
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting import evaluate
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.pipeline import choose_bounds
    from shadowcarve.fitting.presets import resolve
    from shadowcarve.model.grid import DensityGrid

    ds = load_dataset(tiny)
    cfg = resolve("quick", lights=len(ds.lights))
    frames = load_frames(ds, 16, 4)
    bounds, _ = choose_bounds(ds, frames, cfg)
    ev = evaluate.Evaluator(ds, frames, bounds, cfg)
    calls = []
    real = evaluate.heldout_metrics
    monkeypatch.setattr(evaluate, "heldout_metrics",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    grid = DensityGrid(bounds, 8)
    first = ev.heldout_of(grid)
    assert ev.numbers(grid, None).mask_iou == first["mask_iou"] and len(calls) == 1
    other = DensityGrid(bounds, 8, np.full((8,) * 3, 2.0, np.float32))
    ev.numbers(other, None)
    assert len(calls) == 2
