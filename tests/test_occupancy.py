"""The sparse path: an occupancy's cells, and the marchers on them against the dense ones.

Where density is zero outside the occupied cells, the sparse path must give the dense
path's predictions, and the dense path's gradients at every node that can hold density.
"""

import drjit as dr
import numpy as np
import pytest

from shadowcarve.model import reference
from shadowcarve.model.cells import FIRST_SLOT, SOLID_SLOT, pack, unpack_gradient
from shadowcarve.model.grid import DensityGrid
from shadowcarve.model.jit import padded_size
from shadowcarve.model.march import march
from shadowcarve.model.occupancy import BRICK, Occupancy
from shadowcarve.model.shadow import ShadowConfig, ShadowModel

from .gradcheck import check_gradient
from .test_lightmap import LIGHTS
from .test_march import random_segments
from .test_shadow_model import BOUNDS, FLOOR, camera_rays, grid_raw


def blob(res: int, seed: int = 0) -> np.ndarray:
    """A random node mask [z, y, x]: a ball of nodes and a few loose ones."""
    rng = np.random.default_rng(seed)
    z, y, x = np.meshgrid(*(np.arange(res),) * 3, indexing="ij")
    c = (res - 1) / 2
    mask = (x - c) ** 2 + (y - c * 0.8) ** 2 + (z - c) ** 2 <= (res * 0.3) ** 2
    mask.flat[rng.choice(res**3, 3, replace=False)] = True
    return mask


def test_a_node_occupies_the_cells_it_is_a_corner_of():
    mask = np.zeros((4, 4, 4), bool)
    mask[1, 1, 1] = True
    occ = Occupancy.from_nodes(mask)
    assert occ.n_cells == 8 and occ.slots == 10 and occ.share == pytest.approx(8 / 27)
    slot = np.asarray(occ.slot).reshape(3, 3, 3)
    assert np.all(slot[:2, :2, :2] >= FIRST_SLOT) and np.count_nonzero(slot) == 8
    assert sorted(np.unique(slot[slot > 0])) == list(range(FIRST_SLOT, FIRST_SLOT + 8))
    nodes = np.asarray(occ.nodes)
    assert len(nodes) == 27 and set(np.unravel_index(nodes, (4, 4, 4))[0]) == {0, 1, 2}
    corner = Occupancy.from_nodes(np.pad(np.ones((1, 1, 1), bool), ((0, 3),) * 3))
    assert corner.n_cells == 1 and list(np.asarray(corner.nodes)) == [0, 1, 4, 5, 16, 17, 20, 21]


def test_sparse_pack_is_the_dense_pack_of_its_cells():
    """Slot s holds cell cells[s - FIRST_SLOT]'s corners exactly as the dense copy; the
    empty and solid slots are zero without solid cells, and so is the padding after the
    last occupied cell; and unpacking is pack's transpose."""
    import mitsuba as mi

    res, rng = 5, np.random.default_rng(1)
    occ = Occupancy.from_nodes(blob(res))
    assert occ.capacity == padded_size(occ.slots) > occ.slots  # the padding is exercised
    for channels in (1, 2):
        xs = [rng.random(res**3) for _ in range(channels)]
        fields = [mi.Float(x.astype(np.float32)) for x in xs]
        sparse = np.asarray(pack(fields, res, occ)).reshape(occ.capacity, -1)
        dense = np.asarray(pack(fields, res)).reshape((res - 1) ** 3, -1)
        np.testing.assert_array_equal(sparse[:FIRST_SLOT], 0)
        np.testing.assert_array_equal(sparse[occ.slots:], 0)
        np.testing.assert_array_equal(sparse[FIRST_SLOT:occ.slots], dense[np.asarray(occ.cells)])
        y = rng.random(sparse.size)
        back = unpack_gradient(mi.Float(y.astype(np.float32)), res, channels, occ)
        lhs = float(sparse.ravel().astype(np.float64) @ y)
        rhs = sum(float(np.asarray(b, np.float64) @ x) for b, x in zip(back, xs))
        assert lhs == pytest.approx(rhs, rel=1e-5)


def sparse_field(res: int, seed: int):
    """Random density on a blob's nodes, zero elsewhere, its mask and its occupancy."""
    rng = np.random.default_rng(seed)
    mask = blob(res, seed)
    sigma = np.where(mask, rng.random((res,) * 3) * 4, 0.0)
    return sigma, mask, Occupancy.from_nodes(mask)


def test_sparse_march_matches_the_reference():
    import mitsuba as mi

    res = 6
    sigma, _, occ = sparse_field(res, 2)
    vis = np.random.default_rng(3).random((res,) * 3)
    seg, a = random_segments(60, seed=4)
    with dr.suspend_grad():
        out = march(mi.Float(sigma.ravel().astype(np.float32)), seg, res,
                    vis=mi.Float(vis.ravel().astype(np.float32)), occupancy=occ)
    ref = reference.march(sigma, a["origin"], a["direction"], a["t_start"], a["step"],
                          a["count"], a["jitter"], vis)
    for got, want in zip(out, ref):
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("with_vis", [False, True])
def test_sparse_march_gradients_match_finite_differences(with_vis):
    """Finite differences at the nodes that can hold density (the others are frozen)."""
    import mitsuba as mi

    res = 5
    sigma0, mask, occ = sparse_field(res, 5)
    seg, _ = random_segments(50, seed=6)
    rng = np.random.default_rng(7)
    g_t, g_d, g_s = (mi.Float(rng.normal(size=50).astype(np.float32)) for _ in range(3))
    inside = np.flatnonzero(mask)
    vis = mi.Float(rng.random(res**3).astype(np.float32)) if with_vis else None

    def loss(values):
        sigma = mi.Float(sigma0.ravel().astype(np.float32))
        dr.scatter(sigma, values, mi.UInt32(inside.astype(np.uint32)))
        trans, depth, visible = march(sigma, seg, res, vis, occupancy=occ)
        return dr.sum(trans * g_t + depth * g_d + visible * g_s)

    grad = check_gradient(loss, sigma0.ravel()[inside])
    assert np.abs(grad).max() > 1e-3


def scene(res: int, seed: int):
    """A grid whose raw values are random inside a blob and frozen-empty outside, as a fit
    leaves space that carving emptied."""
    from shadowcarve.fitting.fit_occupancy import EMPTY_RAW

    rng = np.random.default_rng(seed)
    mask = blob(res, seed)
    raw = np.where(mask, rng.normal(size=(res,) * 3) * 0.5 + 7.0, EMPTY_RAW)
    return DensityGrid(BOUNDS, res, raw.astype(np.float32)), mask


def dense_and_sparse(grid: DensityGrid, model: ShadowModel, occupancy: Occupancy) -> list:
    """Shadow, depth and the raw values' gradient of a loss, on the dense path and then on
    the sparse one (flat NumPy arrays)."""
    import mitsuba as mi

    O, D, _, _ = camera_rays(res=20)
    target = mi.Float(np.random.default_rng(9).random(400).astype(np.float32))
    results = []
    for occ in (None, occupancy):
        raw = mi.Float(np.asarray(dr.detach(grid.raw)))
        dr.enable_grad(raw)
        grid.raw = raw
        pred = model.predict(grid, grid.sigma(), 0, O, D, occupancy=occ)
        dr.backward(dr.sum(dr.square(pred.shadow - target)))
        results.append((np.asarray(dr.detach(pred.shadow)), np.asarray(dr.detach(pred.depth)),
                        np.asarray(dr.grad(raw))))
    return results


@pytest.mark.parametrize("test, bias_max", [("transmittance", 0.0), ("transmittance", 12.0),
                                            ("depth", 0.0)])
@pytest.mark.parametrize("name", ["point", "directional"])
def test_sparse_prediction_and_gradients_equal_the_dense_ones(test, bias_max, name):

    res = 8
    grid, mask = scene(res, 8)
    occ = Occupancy.from_nodes(mask)
    assert 0.1 < occ.share < 0.9
    model = ShadowModel([LIGHTS[name]], [FLOOR], BOUNDS,
                        ShadowConfig(test=test, beta=0.2, light_res_factor=3,
                                     shadow_bias_max_voxels=bias_max))
    (s0, d0, g0), (s1, d1, g1) = dense_and_sparse(grid, model, occ)
    g0, g1 = g0.reshape((res,) * 3), g1.reshape((res,) * 3)
    assert s0.max() > 0.3
    np.testing.assert_allclose(s1, s0, atol=2e-6)
    np.testing.assert_allclose(d1, d0, rtol=1e-5, atol=1e-6)
    scale = np.abs(g0[mask]).max()
    assert scale > 1e-4
    np.testing.assert_allclose(g1[mask], g0[mask], rtol=1e-4, atol=1e-5 * scale)


def test_sparse_shadow_gradients_match_finite_differences():
    """The whole forward model on the sparse path, light map and visibility included."""
    import mitsuba as mi

    res = 6
    grid, mask = scene(res, 10)
    occ = Occupancy.from_nodes(mask)
    raw_all = np.asarray(grid.raw, np.float64)
    inside = np.flatnonzero(mask)
    model = ShadowModel([LIGHTS["point"]], [FLOOR], BOUNDS, ShadowConfig(light_res_factor=3))
    O, D, _, _ = camera_rays(res=16)
    target = mi.Float(np.random.default_rng(11).random(256).astype(np.float32))

    def loss(values):
        raw = mi.Float(raw_all.astype(np.float32))
        dr.scatter(raw, values, mi.UInt32(inside.astype(np.uint32)))
        grid.raw = raw
        pred = model.predict(grid, grid.sigma(), 0, O, D, occupancy=occ)
        return dr.sum(dr.square(pred.shadow - target))

    grad = check_gradient(loss, raw_all[inside], eps=4e-2)
    assert np.abs(grad).max() > 1e-4


@pytest.mark.parametrize("name", ["point", "directional"])
def test_light_map_skips_empty_space_and_stops_where_opaque(name):
    """On a grid of several bricks with a small dense ball, the sparse light map marches
    a fraction of the slices and still gives the dense map's visibility and gradients."""
    from shadowcarve.model.lightmap import occupied_range

    res = 40
    z, y, x = np.meshgrid(*(np.arange(res),) * 3, indexing="ij")
    mask = (x - 12) ** 2 + (y - 16) ** 2 + (z - 20) ** 2 <= 36
    sigma = np.where(mask, 400.0, 0.0)
    grid = DensityGrid(BOUNDS, res, grid_raw(sigma, res))
    occ = Occupancy.from_nodes(mask)
    model = ShadowModel([LIGHTS[name]], [FLOOR], BOUNDS)
    import mitsuba as mi

    maps, grads = [], []
    for occupancy in (None, occ):
        sigma = mi.Float(np.asarray(dr.detach(grid.sigma())))
        dr.enable_grad(sigma)
        smap = model.shadow_map(0, grid).build(sigma, res, occupancy)
        vis = [dr.exp(-smap.dense_tau(k)) for k in range(len(smap.views))]
        weights = [mi.Float(np.random.default_rng(k).random(dr.width(v)).astype(np.float32))
                   for k, v in enumerate(vis)]
        dr.backward(sum(dr.sum(w * v) for w, v in zip(weights, vis)))
        maps.append([np.asarray(dr.detach(v), np.float64) for v in vis])
        grads.append(np.asarray(dr.grad(sigma)).reshape((res,) * 3)[mask])
    assert min(dense.min() for dense in maps[0]) < 1e-9  # opaque: rays stop inside it
    for dense, sparse in zip(*maps):
        np.testing.assert_allclose(sparse, dense, atol=1e-6)
    scale = np.abs(grads[0]).max()
    assert scale > 0
    np.testing.assert_allclose(grads[1], grads[0], rtol=1e-3, atol=1e-5 * scale)
    marched = total = 0
    for view, rays in zip(smap.views, smap.rays):
        first, stop = occupied_range(rays, view, res, occ)
        marched += int(dr.sum(stop - first)[0])
        total += view.slices * view.res**2
    assert 0 < marched < 0.3 * total



def test_ragged_layouts_are_made_once_per_occupancy():
    """A map built again on the same occupancy reuses its layouts; on another occupancy
    it makes that one's, and reads what a fresh map reads."""
    import mitsuba as mi

    res = 24
    z, y, x = np.meshgrid(*(np.arange(res),) * 3, indexing="ij")
    balls = [(x - c) ** 2 + (y - 12) ** 2 + (z - 12) ** 2 <= 16 for c in (8, 15)]
    model = ShadowModel([LIGHTS["point"]], [FLOOR], BOUNDS)
    grid = DensityGrid(BOUNDS, res)
    smap = model.shadow_map(0, grid)
    points = grid.node_positions()
    for ball in balls:
        occ = Occupancy.from_nodes(ball)
        sigma = mi.Float(np.where(ball, 50.0, 0.0).astype(np.float32).ravel())
        first = smap.build(sigma, res, occ)
        again = smap.build(sigma, res, occ)
        assert all(a is b for a, b in zip(first.layouts, again.layouts))
        fresh = ShadowModel([LIGHTS["point"]], [FLOOR], BOUNDS).shadow_map(0, grid)
        theirs_map = fresh.build(sigma, res, occ)
        for mine, theirs in zip(again.layouts, theirs_map.layouts):
            np.testing.assert_array_equal(np.asarray(mine.k_first), np.asarray(theirs.k_first))
            np.testing.assert_array_equal(np.asarray(mine.k_stop), np.asarray(theirs.k_stop))
        np.testing.assert_array_equal(np.asarray(again.visibility(points)),
                                      np.asarray(theirs_map.visibility(points)))


def test_dropped_layouts_let_the_old_occupancy_go():
    """A model's cached layouts keep the occupancy they were made for alive; after
    ``drop_layouts`` nothing of the model holds it, and the next build makes new ones."""
    import gc
    import weakref

    import mitsuba as mi

    res = 16
    z, y, x = np.meshgrid(*(np.arange(res),) * 3, indexing="ij")
    ball = (x - 8) ** 2 + (y - 8) ** 2 + (z - 8) ** 2 <= 16
    sigma = mi.Float(np.where(ball, 50.0, 0.0).astype(np.float32).ravel())
    model = ShadowModel([LIGHTS["point"]], [FLOOR], BOUNDS)
    grid = DensityGrid(BOUNDS, res)
    occ = Occupancy.from_nodes(ball)
    first = model.shadow_map(0, grid).build(sigma, res, occ).layouts
    alive = weakref.ref(occ)
    del occ
    gc.collect()
    assert alive() is not None  # the cached layouts hold it
    model.drop_layouts()
    gc.collect()
    assert alive() is None
    again = model.shadow_map(0, grid).build(sigma, res, Occupancy.from_nodes(ball)).layouts
    assert all(a is not b for a, b in zip(first, again))


def test_a_sparse_fit_is_the_dense_fit(tmp_path):
    """The whole fit on both paths: the same losses step for step and the same density,
    while the sparse one marched a part of the cells."""
    import json

    from shadowcarve.fitting.configfile import merge
    from shadowcarve.fitting.pipeline import run_fit
    from shadowcarve.fitting.presets import PRESETS

    from .conftest import sphere_dataset
    from .test_fit import SMALL_SCORE

    data = sphere_dataset(tmp_path)
    stages = [{"resolution": 12, "sigma_px": 2.0, "iterations": 20, "lr": 0.3},
              {"resolution": 24, "sigma_px": 1.0, "iterations": 40, "lr": 0.2}]
    runs = {}
    for mode in ("never", "always"):
        cfg = merge(PRESETS["quick"], {"data": {"image_size": 32}, "carve": {"resolution": 24},
                                       "score": SMALL_SCORE, "stages": stages,
                                       "model": {"sparse": mode}}, mode)
        run_fit(data, tmp_path / mode, cfg, renders=False)
        lines = (tmp_path / mode / "metrics.jsonl").read_text().splitlines()
        steps = [r for r in map(json.loads, lines) if r["kind"] == "step"]
        heldout = json.loads((tmp_path / mode / "metrics.json").read_text())["fit"]
        runs[mode] = (np.array([r["loss"] for r in steps]), [r["occupied"] for r in steps],
                      np.load(tmp_path / mode / "density.npz")["sigma"], heldout)
    (loss0, occupied0, sigma0, heldout0) = runs["never"]
    (loss1, occupied1, sigma1, heldout1) = runs["always"]
    assert set(occupied0) == {1.0} and max(occupied1) < 0.95
    # Threads add gradients in no fixed order, and Adam's normalisation can carry a float's
    # difference at a node near zero gradient to a few per cent: a handful of nodes may
    # differ that much, on either path alike, and a step's loss by about a part in 10^3.
    np.testing.assert_allclose(loss1, loss0, rtol=5e-3)
    close = np.isclose(sigma1, sigma0, rtol=1e-2, atol=1e-3 * sigma0.max())
    assert close.mean() > 0.999
    np.testing.assert_allclose(sigma1, sigma0, rtol=0.1, atol=1e-3 * sigma0.max())
    # The held-out masks are predicted on the fit's path too.
    assert heldout0["mask_iou"] > 0.5
    np.testing.assert_allclose(heldout1["mask_iou"], heldout0["mask_iou"], atol=2e-3)
    np.testing.assert_allclose(heldout1["pixel_error"], heldout0["pixel_error"], atol=1e-3)


def test_the_occupancy_follows_the_density():
    """Raw nodes above the floor, grown by the band, inside the allowed region; upsampled
    as the marched grid is."""
    from scipy import ndimage

    from shadowcarve.fitting.fit_occupancy import OCCUPANCY_BAND, marched_nonempty

    res = 10
    raw = np.full((res,) * 3, -30.0)
    raw[4, 4, 4] = raw[4, 4, 5] = 1.0
    raw[1, 1, 1] = -5.0  # below the floor: empty
    grown = ndimage.binary_dilation(raw > -3.0, iterations=OCCUPANCY_BAND)
    np.testing.assert_array_equal(marched_nonempty(raw, -3.0, None, 1), grown)
    allowed = np.ones((res,) * 3)
    allowed[:, :, 6:] = 0
    np.testing.assert_array_equal(marched_nonempty(raw, -3.0, allowed, 1), grown & (allowed > 0))
    fine = marched_nonempty(raw, -3.0, None, 2)
    assert fine.shape == (2 * res,) * 3
    # A marched node counts exactly where some counted raw node is in its stencil.
    near = ndimage.binary_dilation(np.kron(grown, np.ones((2, 2, 2))), np.ones((3, 3, 3)))
    assert fine[9, 9, 9] and not fine[2, 2, 2] and np.all(near[fine])
    assert np.all(marched_nonempty(np.full((4,) * 3, -30.0), -3.0, None, 1))  # nothing yet


def test_an_occupancy_without_the_solid_cell_marches_every_occupied_cell():
    """``solid=False`` (the edits' tests, which predict each grid once) maps nothing to the
    opaque cell; the cells it marches are those the solid cell and its inside cover."""
    from shadowcarve.fitting.fit_occupancy import grid_occupancy

    grid, _ = solid_scene(12, 3)
    with_solid = grid_occupancy(grid, 1)
    without = grid_occupancy(grid, 1, solid=False)
    assert with_solid.n_solid > 0 and without.n_solid == 0
    assert without.n_cells == with_solid.n_cells + with_solid.n_solid


def solid_scene(res: int, seed: int, per_voxel: float | None = None):
    """An opaque block (carving's opaque density, or ``per_voxel`` optical depth per
    voxel, perturbed) in frozen-empty space."""
    from shadowcarve.fitting.carve import OPAQUE_PER_VOXEL
    from shadowcarve.fitting.fit_occupancy import EMPTY_RAW

    rng = np.random.default_rng(seed)
    grid = DensityGrid(BOUNDS, res)
    block = np.zeros((res,) * 3, bool)
    block[2:res - 3, 3:res - 2, 2:res - 2] = True
    per_voxel = OPAQUE_PER_VOXEL if per_voxel is None else per_voxel
    sigma = per_voxel / grid.voxel_size * rng.uniform(0.5, 1.5, (res,) * 3)
    raw = np.where(block, grid.activation.raw_for(sigma), EMPTY_RAW).astype(np.float32)
    return DensityGrid(BOUNDS, res, raw, grid.activation), block


@pytest.mark.parametrize("name", ["point", "directional"])
def test_a_solid_inside_gives_the_dense_prediction_and_surface_gradients(name):
    """Cells deep inside opaque density read one opaque slot: the predictions and the
    gradients at the nodes that stay occupied are the dense ones."""
    from scipy import ndimage

    from shadowcarve.fitting.fit_occupancy import SOLID_CELL_DEPTH, marched_solid

    res = 12
    grid, block = solid_scene(res, 3)
    nonempty = ndimage.binary_dilation(block, iterations=1)
    solid = marched_solid(grid.sigma_numpy(), grid.voxel_size, 1) & nonempty
    occ = Occupancy.from_nodes(nonempty, solid, SOLID_CELL_DEPTH / grid.voxel_size)
    every = Occupancy.from_nodes(nonempty)
    assert occ.n_solid > 0 and occ.n_cells + occ.n_solid == every.n_cells
    slot = np.asarray(occ.slot)
    assert np.count_nonzero(slot == SOLID_SLOT) == occ.n_solid
    model = ShadowModel([LIGHTS[name]], [FLOOR], BOUNDS,
                        ShadowConfig(beta=0.2, light_res_factor=3, shadow_bias_max_voxels=12.0))
    (s0, d0, g0), (s1, d1, g1) = dense_and_sparse(grid, model, occ)
    assert s0.max() > 0.3 and s0.min() < 0.1
    np.testing.assert_allclose(s1, s0, atol=2e-6)
    np.testing.assert_allclose(d1, d0, rtol=1e-5, atol=1e-6)
    kept = np.asarray(occ.nodes)
    scale = np.abs(g0[kept]).max()
    assert scale > 1e-4
    np.testing.assert_allclose(g1[kept], g0[kept], rtol=1e-4, atol=1e-5 * scale)
    # The nodes left out are those no ray reaches: their dense gradient is nothing.
    left_out = np.setdiff1d(np.asarray(every.nodes), kept)
    assert len(left_out) > 0 and np.abs(g0[left_out]).max() < 1e-5 * scale


@pytest.mark.parametrize("name", ["point", "directional"])
def test_light_rays_store_nothing_past_where_the_solid_makes_them_opaque(name):
    """Deep inside a thick solid (bricks whose neighbours are all solid) a light ray's
    stored slices end a few samples in: the map holds fewer, with the same visibility and
    gradients as the map that stores the rays' whole occupied range."""
    import mitsuba as mi
    from scipy import ndimage

    from shadowcarve.fitting.fit_occupancy import SOLID_CELL_DEPTH, marched_solid
    from shadowcarve.model.lightmap import (
        BLOCK,
        OPAQUE_DEPTH,
        LightMarch,
        occupied_range,
        stored_slices,
    )
    from shadowcarve.model.ragged import RaggedLayout

    res = 64
    grid, block = solid_scene(res, 4, per_voxel=-np.log(0.1))  # the fit's start, 0.9 a voxel
    nonempty = ndimage.binary_dilation(block, iterations=1)
    solid = marched_solid(grid.sigma_numpy(), grid.voxel_size, 1) & nonempty
    occ = Occupancy.from_nodes(nonempty, solid, SOLID_CELL_DEPTH / grid.voxel_size)
    # Deep bricks, by their definition: every cell of it and of the 26 bricks around it
    # solid (none on the grid's border).
    cells, n = res - 1, occ.brick_res
    inside = np.zeros((n * BRICK,) * 3, bool)
    inside[:cells, :cells, :cells] = (np.asarray(occ.slot) == SOLID_SLOT).reshape((cells,) * 3)
    deep = np.zeros((n,) * 3, bool)
    for b in np.ndindex(*deep.shape):
        lo = [max(i - 1, 0) * BRICK for i in b]
        hi = [(i + 2) * BRICK for i in b]
        deep[b] = min(b) > 0 and max(b) < n - 1 and \
            inside[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]].all()
    assert deep.any()
    np.testing.assert_array_equal(np.asarray(occ.bricks).reshape(deep.shape) == 2.0, deep)
    smap = ShadowModel([LIGHTS[name]], [FLOOR], BOUNDS).shadow_map(0, grid)
    results = {}
    for voxel in (0.0, grid.voxel_size):  # 0: no stop in the solid
        sigma = mi.Float(np.asarray(dr.detach(grid.sigma())))
        dr.enable_grad(sigma)
        vis, size = [], 0
        for k, (view, rays) in enumerate(zip(smap.views, smap.rays)):
            stored = stored_slices(view)
            layout = RaggedLayout.from_ranges(*occupied_range(rays, view, res, occ, voxel),
                                              stored, BLOCK)
            tau = dr.custom(LightMarch, sigma, rays, view, res, occ, layout)
            vis.append(dr.exp(-layout.dense(tau, stored)))
            size += layout.size
        weights = [mi.Float(np.random.default_rng(k).random(dr.width(v)).astype(np.float32))
                   for k, v in enumerate(vis)]
        dr.backward(sum(dr.sum(w * v) for w, v in zip(weights, vis)))
        results[voxel] = (size, [np.asarray(dr.detach(v)) for v in vis],
                          np.asarray(dr.grad(sigma)))
    (size0, vis0, grad0), (size1, vis1, grad1) = results[0.0], results[grid.voxel_size]
    assert size1 < 0.95 * size0
    for whole, stopped in zip(vis0, vis1):  # optical depths up to where rays stop
        np.testing.assert_allclose(np.minimum(-np.log(np.maximum(stopped, 1e-38)), OPAQUE_DEPTH),
                                   np.minimum(-np.log(np.maximum(whole, 1e-38)), OPAQUE_DEPTH),
                                   atol=1e-4)
    scale = np.abs(grad0).max()
    assert scale > 0
    np.testing.assert_allclose(grad1, grad0, rtol=1e-4, atol=1e-6 * scale)


def brute_force_distance(tau: np.ndarray, cap: float) -> np.ndarray:
    """Dijkstra over the 26-neighbour moves of ``fit_occupancy.optical_distance``, from empty
    nodes and from outside the grid."""
    import heapq
    import itertools

    from scipy import ndimage

    cost = ndimage.grey_erosion(tau, size=(3, 3, 3), mode="constant", cval=0.0)
    top = [n - 1 for n in tau.shape]
    dist = np.full(tau.shape, np.inf)
    heap = []
    for n in itertools.product(*(range(k) for k in tau.shape)):
        on_border = min(n) == 0 or any(a == t for a, t in zip(n, top))
        start = 0.0 if cost[n] <= 0 else (cost[n] if on_border else np.inf)
        if start < dist[n]:
            dist[n] = start
            heapq.heappush(heap, (start, n))
    moves = [m for m in itertools.product((-1, 0, 1), repeat=3) if any(m)]
    while heap:
        d, n = heapq.heappop(heap)
        if d > dist[n]:
            continue
        for m in moves:
            q = tuple(a + b for a, b in zip(n, m))
            if min(q) < 0 or any(a > t for a, t in zip(q, top)):
                continue
            if d + cost[q] < dist[q]:
                dist[q] = d + cost[q]
                heapq.heappush(heap, (dist[q], q))
    return np.minimum(dist, cap)


def test_the_optical_distance_is_the_shortest_path_s():
    from shadowcarve.fitting.fit_occupancy import optical_distance

    rng = np.random.default_rng(4)
    tau = np.zeros((11, 11, 11))
    tau[1:10, 1:10, 1:10] = rng.uniform(1.5, 3.0, (9, 9, 9))
    tau[5, 1:5, 5] = 0.0  # a tunnel into the block
    got = optical_distance(tau, 12.0)
    np.testing.assert_allclose(got, brute_force_distance(tau, 12.0), rtol=1e-5, atol=1e-5)
    assert got.max() > 3.0 and got[5, 3, 5] == 0.0 and got[5, 6, 5] < got[6, 6, 5]


@pytest.mark.parametrize("slab", [1, 3, 5])
def test_the_optical_distance_relaxed_slab_by_slab_is_the_shortest_path(slab):
    """Slabs thinner than the grid, and a winding tunnel whose shortest path runs against
    the order the slabs are relaxed in, so that later sweeps over a shrinking box finish it."""
    from shadowcarve.fitting.fit_occupancy import optical_distance

    rng = np.random.default_rng(7)
    tau = np.zeros((14, 12, 13))
    tau[1:13, 1:11, 1:12] = rng.uniform(0.5, 3.0, (12, 10, 11))
    tau[12, 5, 1:6] = 0.0  # into the block at the last plane, then back up toward the first
    tau[2:13, 5, 5] = 0.0
    tau[2, 2:6, 5] = 0.0
    got = optical_distance(tau, 12.0, slab=slab)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, brute_force_distance(tau, 12.0), rtol=1e-5, atol=1e-5)
    assert got[2, 3, 5] == 0.0 and 0.0 < got[6, 8, 8] < 12.0


def test_the_optical_distance_follows_a_front_one_node_at_a_time():
    """A dead-end corridor through an opaque wall, entered from the grid's side: each
    relaxation moves the front one node along it and changes nothing else, so the next
    one must look beyond the nodes that changed."""
    from shadowcarve.fitting.fit_occupancy import optical_distance

    tau = np.full((7, 7, 15), 1000.0)
    tau[3, 3, :12] = 0.1
    got = optical_distance(tau, 50.0)
    np.testing.assert_allclose(got, brute_force_distance(tau, 50.0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got[3, 3, 1:13], 0.1 * np.arange(1, 13), rtol=1e-5)


def test_solid_nodes_are_deep_inside_opaque_density():
    from shadowcarve.fitting.fit_occupancy import SOLID_DEPTH, marched_solid, optical_distance

    res, h = 12, 0.1
    sigma = np.zeros((res,) * 3)
    sigma[1:11, 1:11, 1:11] = 0.4 * SOLID_DEPTH / h
    solid = marched_solid(sigma, h, 1)
    np.testing.assert_array_equal(solid, optical_distance(sigma * h, SOLID_DEPTH) >= SOLID_DEPTH)
    # The block's outer layer costs nothing (its neighbourhoods reach empty space), each
    # layer in 0.4 of the depth: the third layer in is solid.
    assert solid[6, 6, 6] and solid[6, 6, 4] and not solid[6, 6, 3]
    fine = marched_solid(sigma, h, 2)
    assert fine.shape == (2 * res,) * 3 and fine.any()
    coarse = np.kron(solid, np.ones((2, 2, 2), bool))
    assert np.all(coarse[fine])  # a marched node is solid only among solid fit nodes
