"""The depth-map shadow model (``model/depthmap.py``) and its fit (``fitting/depth_map.py``):
a slow NumPy reference, finite differences, an analytic shadow and a whole small fit."""

from __future__ import annotations

from pathlib import Path

import drjit as dr
import numpy as np
import pytest

from shadowcarve.cameras import Intrinsics, look_at
from shadowcarve.fitting.methods import METHOD_NAMES
from shadowcarve.model.depthmap import (
    MAX_SHARPNESS,
    MIN_RUN_PX,
    NO_SLOPE,
    DepthGrid,
    DepthMapShadows,
)
from shadowcarve.model.jit import float_array

from .conftest import FLOOR, write_scene
from .gradcheck import check_gradient


def overhead_grid(n: int = 24, size: int = 16) -> DepthGrid:
    """A camera 10 above the floor z = 0 looking straight down; nodes one pixel apart."""
    intr = Intrinsics.from_fov(size, size, 20.0)
    c2w = look_at([0.0, 0.0, 10.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    margin = (n - size) / 2
    return DepthGrid(intr, c2w, (-margin, size + margin), (-margin, size + margin), (n, n),
                     near=8.0, far=10.0)


def reference_shadow(grid: DepthGrid, theta: np.ndarray, lights: np.ndarray, pixel: int,
                     light: int, tau: float, samples: int, jitter: float = 0.5) -> float:
    """The module docstring's soft horizon test, one pixel at a time, in float64."""
    from scipy.ndimage import map_coordinates

    def depth_at(u, v):
        cu, cv = grid.node_coords(np.asarray(u), np.asarray(v))
        return grid.depth(map_coordinates(theta.reshape(grid.shape).astype(np.float64),
                                          [np.atleast_1d(cv), np.atleast_1d(cu)], order=1,
                                          mode="nearest"))

    w = grid.intr.w
    u, v = pixel % w + 0.5, pixel // w + 0.5
    zp = depth_at(u, v)[0]
    p = grid.points(np.array(u), np.array(v), np.array(zp))
    forward = -grid.c2w[:3, 2]
    to_light = lights[light] - p
    rise = -to_light @ forward
    if rise <= 0:
        return 0.0
    t_top = min(max((zp - grid.near) / rise, 0.0), 1.0)
    slopes = []
    for k in range(samples):
        q = p + to_light * t_top * (k + jitter) / samples
        cam = np.linalg.inv(grid.c2w)[:3] @ np.append(q, 1.0)
        zq = -cam[2]
        uq = grid.intr.fl_x * cam[0] / zq + grid.intr.cx
        vq = -grid.intr.fl_y * cam[1] / zq + grid.intr.cy
        offset = q - p
        run = np.sqrt(max(offset @ offset - (offset @ forward) ** 2, 1e-20))
        if run * grid.intr.fl_x / zp >= MIN_RUN_PX and t_top > 0:
            slopes.append((zq - depth_at(uq, vq)[0]) / run)
        else:
            slopes.append(NO_SLOPE)
    slopes = np.array(slopes)
    top = slopes.max()
    if top <= NO_SLOPE * 0.5:
        return 0.0
    t_max = tau * MAX_SHARPNESS
    lse = top + t_max * np.log(np.exp((slopes - top) / t_max).sum())
    return float(1.0 / (1.0 + np.exp(-lse / tau)))


LIGHTS = np.array([[6.0, 1.0, 3.0], [-2.0, -5.0, 6.0]])


def bump(grid: DepthGrid, height: float = 0.6) -> np.ndarray:
    """A smooth bump in the middle of the nodes (theta, flat)."""
    r, c = np.meshgrid(np.arange(grid.shape[0]), np.arange(grid.shape[1]), indexing="ij")
    d2 = (r - grid.shape[0] / 2) ** 2 + (c - grid.shape[1] / 2) ** 2
    return (height * np.exp(-d2 / 12.0)).ravel().astype(np.float32)


def test_shadow_matches_the_numpy_reference():
    grid = overhead_grid()
    theta = bump(grid)
    model = DepthMapShadows(grid, LIGHTS, samples=24)
    rng = np.random.default_rng(0)
    pixels = rng.choice(grid.intr.w * grid.intr.h, 40, replace=False)
    lights = rng.integers(0, 2, 40)
    got = np.asarray(model.shadow(float_array(theta), pixels, lights, 0.05))
    want = [reference_shadow(grid, theta, LIGHTS, p, li, 0.05, 24) for p, li in zip(pixels, lights)]
    np.testing.assert_allclose(got, want, atol=2e-3)
    assert np.ptp(want) > 0.5, "the cases should include lit and shadowed pixels"


def test_gradient_matches_finite_differences():
    import mitsuba as mi

    grid = overhead_grid()
    model = DepthMapShadows(grid, LIGHTS, samples=24)
    pixels = np.arange(grid.intr.w * grid.intr.h)
    target = float_array(np.random.default_rng(1).random(2 * len(pixels)) > 0.6)

    def loss(theta: mi.Float) -> mi.Float:
        shadow = model.shadow(theta, np.tile(pixels, 2), np.repeat([0, 1], len(pixels)), 0.2)
        return dr.mean(dr.square(shadow - target))

    grad = check_gradient(loss, bump(grid), eps=2e-3, n_check=10)
    assert np.count_nonzero(grad) > 20


def test_a_box_casts_its_analytic_shadow():
    """A block 1 tall under a light at 45 degrees: its shadow on the floor reaches 1
    beyond the block's side away from the light."""
    intr = Intrinsics.from_fov(64, 64, 40.0)
    c2w = look_at([0.0, 0.0, 10.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    grid = DepthGrid(intr, c2w, (0.0, 64.0), (0.0, 64.0), (128, 128), near=8.0, far=10.0)
    u, v = grid.node_uv()
    footprint = 10.0 / intr.fl_x  # world units per pixel on the floor
    x, y = (u - intr.cx) * footprint, -(v - intr.cy) * footprint
    theta = np.where((np.abs(x) < 0.5) & (np.abs(y) < 0.5), 0.5, 0.0).astype(np.float32)
    light = np.array([[1000.0, 0.0, 1000.0]])  # 45 degrees, toward +x
    model = DepthMapShadows(grid, light, samples=256)
    shadow = np.asarray(model.shadow(float_array(theta), np.arange(64 * 64),
                                     np.zeros(64 * 64, int), 0.01)).reshape(64, 64)
    pu = (np.arange(64) + 0.5 - intr.cx) * footprint
    row = shadow[32]
    on_floor = np.abs(pu) > 0.5 + 2 * footprint
    # Shadowed floor: from the block's -x side out to x = -1.5; lit elsewhere on the row.
    want = (pu < -0.5) & (pu > -1.5)
    agree = (row > 0.5) == want
    assert agree[on_floor & (np.abs(pu + 1.5) > 2 * footprint)].all()
    # The block's top is lit.
    assert (row[np.abs(pu) < 0.5 - 2 * footprint] < 0.5).all()


@pytest.mark.parametrize("tau", [1e-3, 0.5])
def test_extreme_softness_stays_finite(tau):
    grid = overhead_grid()
    model = DepthMapShadows(grid, LIGHTS, samples=16)
    theta = float_array(bump(grid, 1.0))
    dr.enable_grad(theta)
    pixels = np.arange(grid.intr.w * grid.intr.h)
    shadow = model.shadow(theta, pixels, np.zeros(len(pixels), int), tau)
    dr.backward(dr.mean(shadow))
    assert np.isfinite(np.asarray(shadow)).all()
    assert np.isfinite(np.asarray(dr.grad(theta))).all()


def overhead_box_dataset(folder: Path, size: int = 48) -> Path:
    """A box 0.3 tall on a floor, one camera straight down, 8 point lights at 35-60
    degrees, synthesised into ``folder/data``."""
    from shadowcarve.scene.loader import load_scene
    from shadowcarve.synthesis.synthesize import synthesize

    lights = "".join(
        f'<emitter type="point"><point name="position" x="{4 * np.cos(a) * np.cos(e):.4f}" '
        f'y="{4 * np.sin(e):.4f}" z="{4 * np.sin(a) * np.cos(e):.4f}"/>'
        f'<rgb name="intensity" value="30"/></emitter>'
        for a, e in zip(np.linspace(0, 2 * np.pi, 8, endpoint=False) + 0.3,
                        np.radians(np.linspace(35, 60, 8))))
    box = """
    <shape type="cube">
        <transform name="to_world"><scale x="0.3" y="0.15" z="0.2"/>
            <translate y="0.15"/></transform>
    </shape>"""
    sensor = f"""
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 2, 0" target="0, 0, 0" up="0, 0, -1"/>
        </transform>
        <film type="hdrfilm"><integer name="width" value="{size}"/>
            <integer name="height" value="{size}"/></film>
    </sensor>"""
    scene = load_scene(write_scene(folder / "scene", FLOOR + box + lights + sensor,
                                   'receivers = ["floor"]\n'))
    synthesize(scene, folder / "data")
    return folder / "data"


SHORT = {"depth_map": {"stages": [
    {"node_px": 4.0, "iterations": 120, "tau": 0.1, "sigma_px": 1.0, "samples": 64},
    {"node_px": 2.0, "iterations": 80, "tau": 0.05, "sigma_px": 0.5, "samples": 96}]},
    "score": {"surface_samples": 5000, "iou_lattice": 48}}


def test_one_camera_looking_down_fits_its_depth_map(tmp_path):
    """``method = "depth_map"`` on a box seen from above: its top comes out at its
    height, and every output is written."""
    import shadowcarve

    data = overhead_box_dataset(tmp_path)
    result = shadowcarve.fit(data, out=tmp_path / "run",
                             overrides={**SHORT, "method": "depth_map"})
    metrics = result.metrics
    assert metrics["method"] == "depth_map" and result.z_depth.shape == (48, 48)
    for name in ("depth_map.npz", "mesh.ply", "density.vol", "report.md", "view.png",
                 "metrics.jsonl", "masks.png"):
        assert (tmp_path / "run" / name).is_file(), name
    view = metrics["view"]
    assert view["fit"]["depth_error"] < 0.5 * view["flat floor"]["depth_error"]
    assert metrics["depth_map"]["node_px"] == [4.0, 2.0]
    # One held-out light, a shadow a few pixels wide at 48 px: a broken model scores ~0.
    assert metrics["fit"]["mask_iou"] > 0.3
    z = np.load(tmp_path / "run" / "depth_map.npz")["z_depth"]
    # The box's top (0.3 above the floor, 2 below the camera) in the middle of the view,
    # within a quarter of its height (the flat floor is the whole height off).
    assert abs(float(np.median(z[20:28, 20:28])) - 1.7) < 0.075


def test_auto_fits_both_methods_for_one_camera_looking_straight_down():
    """One camera straight down: both methods, the depth map first without a floor and
    the density fit first on one; an oblique camera or several cameras: the density fit."""
    from shadowcarve.elements import Receiver
    from shadowcarve.errors import DatasetError
    from shadowcarve.fitting.methods import candidate_methods, looks_down

    floor = [Receiver("floor", (0, 0, 0), (1, 0, 0), (0, 0, -1))]  # normal +y
    down = look_at([0, 0, 3], [0, 0, 0], [0, 1, 0])
    onto_floor = look_at([0, 2, 0], [0, 0, 0], [0, 0, -1])
    oblique = look_at([0, 1.9, 2.6], [0, 0.4, 0], [0, 1, 0])

    def methods(cameras, receivers, method="auto"):
        return candidate_methods(method, np.stack(cameras), receivers)

    assert methods([down], []) == ("depth_map", "fit")
    assert methods([onto_floor], floor) == ("fit", "depth_map")
    assert methods([down], floor) == ("fit",)  # straight down a box axis, not at the floor
    assert methods([oblique], []) == ("fit",) and methods([oblique], floor) == ("fit",)
    assert methods([down, down], []) == ("fit",)
    assert methods([down], [], "fit") == ("fit",) and methods([oblique], floor, "depth_map") \
        == ("depth_map",)
    with pytest.raises(DatasetError, match="one camera"):
        methods([down, oblique], [], "depth_map")
    assert looks_down(onto_floor, floor) and not looks_down(oblique, floor)


def test_the_held_out_masks_decide_which_result_is_kept():
    from shadowcarve.fitting.methods import Candidate, kept

    def candidate(method, iou):
        return Candidate(method, None, None, heldout={} if iou is None else {"mask_iou": iou})

    assert kept([candidate("fit", 0.7), candidate("depth_map", 0.8)]).method == "depth_map"
    assert kept([candidate("depth_map", 0.8), candidate("fit", 0.7)]).method == "depth_map"
    # A tie, or nothing held out to judge by: the first (the prior for the scene).
    assert kept([candidate("fit", 0.8), candidate("depth_map", 0.8)]).method == "fit"
    assert kept([candidate("depth_map", None), candidate("fit", None)]).method == "depth_map"
    assert kept([candidate("fit", None), candidate("depth_map", 0.1)]).method == "depth_map"


def test_auto_fits_a_relief_both_ways_and_says_which_it_kept(tmp_path, capsys, monkeypatch):
    import json

    from shadowcarve.cli import main
    from shadowcarve.scene.overhead import write_relief_scene

    monkeypatch.chdir(tmp_path)  # the scene is synthesised into ./data

    xml = write_relief_scene(0, tmp_path / "scenes", width=24)
    depth = '[{node_px = 8.0, iterations = 3, tau = 0.1, sigma_px = 1.0, samples = 16}]'
    grid = '[{resolution = 8, sigma_px = 1.0, iterations = 3, lr = 0.3}]'
    (tmp_path / "short.toml").write_text(f"stages = {grid}\n[depth_map]\nstages = {depth}\n")
    run = tmp_path / "run"
    assert main(["fit", str(xml), "--config", str(tmp_path / "short.toml"), "--out",
                 str(run), "--no-renders"]) == 0
    err = capsys.readouterr().err
    assert "fitting both the density grid and the camera's depth map" in err
    assert "SEVERAL_LIGHTS" in err  # the density fit's several-light settings apply to it
    metrics = json.loads((run / "metrics.json").read_text())
    choice = metrics["method_choice"]
    scores = {m: c["mask_iou"] for m, c in choice["candidates"].items()}
    assert set(scores) == {"fit", "depth_map"} and metrics["method"] == choice["kept"]
    # The kept one scores at least as well; on a tie the depth map (a relief's prior).
    other = "fit" if choice["kept"] == "depth_map" else "depth_map"
    assert scores[choice["kept"]] > scores[other] or \
        (scores[choice["kept"]] == scores[other] and choice["kept"] == "depth_map")
    assert metrics["fit"]["mask_iou"] == pytest.approx(scores[choice["kept"]])
    assert f"kept the {METHOD_NAMES[choice['kept']]}" in err
    assert (run / f"mesh_{other}.ply").is_file()
    assert f"{METHOD_NAMES[other]} (not kept)" in metrics["view"]
    assert "Method (`auto`, one camera looking straight down)" in (run / "report.md").read_text()
    assert (run / "depth_map.npz").is_file() == (choice["kept"] == "depth_map")


def test_the_area_step_flattens_bumps_and_leaves_flat_ground():
    from shadowcarve.fitting.depth_map import area_step

    grid = overhead_grid()
    model = DepthMapShadows(grid, LIGHTS, samples=8)
    bumpy = float_array(bump(grid) + 0.05 * np.random.default_rng(2).random(grid.size))
    before = float(model.surface_area(bumpy)[0])
    after = float(model.surface_area(bumpy - area_step(model, bumpy, 0.01))[0])
    assert after < before
    flat = float_array(np.full(grid.size, 0.3, np.float32))
    assert np.abs(np.asarray(area_step(model, flat, 0.01))).max() < 1e-9
    # A tilted plane: only its rim can lose area; inside, the plane is already least.
    tilted = np.full(grid.shape, 0.3) + 0.01 * np.arange(grid.shape[1])[None]
    step = np.abs(np.asarray(area_step(model, float_array(tilted), 0.01)).reshape(grid.shape))
    assert step[1:-1, 1:-1].max() < 1e-2 * step.max()


def test_slope_change_is_zero_on_planes_and_matches_a_numpy_reference():
    grid = overhead_grid()
    model = DepthMapShadows(grid, LIGHTS, samples=8)
    nv, nu = grid.shape
    tilted = 0.2 + 0.01 * np.arange(nu)[None] + 0.02 * np.arange(nv)[:, None]
    assert abs(float(model.slope_change(float_array(np.broadcast_to(tilted, grid.shape)
                                                     .ravel().astype(np.float32)))[0])) < 1e-6
    theta = bump(grid)
    z = grid.depth(theta.reshape(grid.shape)).astype(np.float64)
    spacing = (grid.u_range[1] - grid.u_range[0]) / nu / grid.intr.fl_x * grid.far
    d_u = (z[1:-1, :-2] + z[1:-1, 2:] - 2 * z[1:-1, 1:-1]) / spacing
    d_v = (z[:-2, 1:-1] + z[2:, 1:-1] - 2 * z[1:-1, 1:-1]) / spacing
    eps = 1e-3
    expected = np.mean(np.sqrt(d_u**2 + d_v**2 + eps**2) - eps)
    assert expected > 1e-3
    assert float(model.slope_change(float_array(theta.astype(np.float32)))[0]) == \
        pytest.approx(expected, rel=1e-4)
    # A wider smoothing than the default, so the finite differences' step stays inside it.
    grad = check_gradient(lambda x: model.slope_change(x, eps=0.5), theta, eps=1e-3,
                          n_check=10)
    assert np.abs(grad).max() > 0


def test_depth_heights_invert_the_depth_map():
    from shadowcarve.fitting.depth_map import depth_heights

    grid = overhead_grid()
    theta = bump(grid).reshape(grid.shape)
    z = grid.pixel_depth(theta)
    back = depth_heights(z, grid)
    assert back.shape == grid.shape and back.min() >= 0 and back.max() <= 1
    np.testing.assert_allclose(back[2:-2, 2:-2], theta[2:-2, 2:-2], atol=0.03)


def test_on_a_floor_auto_refines_the_density_fit_s_depth(tmp_path):
    """With a floor the density fit runs first; the depth map starts from its depth and
    runs only its finest stage."""
    import shadowcarve

    data = overhead_box_dataset(tmp_path)
    grid = [{"resolution": 16, "sigma_px": 1.0, "iterations": 60, "lr": 0.3}]
    result = shadowcarve.fit(data, out=tmp_path / "run", renders=False,
                             overrides={**SHORT, "stages": grid})
    candidates = result.metrics["method_choice"]["candidates"]
    assert list(candidates) == ["fit", "depth_map"]
    assert len(candidates["depth_map"]["stages_s"]) == 1
    assert result.metrics["view"]["fit"]["depth_error"] < \
        0.5 * result.metrics["view"]["flat floor"]["depth_error"]
