"""The depth-map shadow model (``model/depthmap.py``) and its fit (``fitting/depth_map.py``):
a slow NumPy reference, finite differences, an analytic shadow and a whole small fit."""

from __future__ import annotations

from pathlib import Path

import drjit as dr
import numpy as np
import pytest

from shadowcarve.cameras import Intrinsics, look_at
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


def test_auto_takes_the_depth_map_for_a_relief_only():
    """One camera straight down and no floor: the depth map; a floor, an oblique camera
    or several cameras: the density fit."""
    from types import SimpleNamespace

    from shadowcarve.elements import Receiver
    from shadowcarve.fitting.config import PRESETS
    from shadowcarve.fitting.pipeline import looks_down, resolved_method

    floor = [Receiver("floor", (0, 0, 0), (1, 0, 0), (0, 0, -1))]
    down = look_at([0, 0, 3], [0, 0, 0], [0, 1, 0])
    oblique = look_at([0, 1.9, 2.6], [0, 0.4, 0], [0, 1, 0])
    cfg = PRESETS["default"]

    def method(cameras, receivers):
        return resolved_method(cfg, SimpleNamespace(cameras=np.stack(cameras)), receivers)

    assert method([down], []) == "depth_map"
    assert method([down], floor) == "fit" and method([oblique], []) == "fit"
    assert method([down, down], []) == "fit"
    assert looks_down(look_at([0, 2, 0], [0, 0, 0], [0, 0, -1]), floor)
    assert not looks_down(oblique, floor)


def test_the_cli_says_when_it_fits_a_relief_s_depth_map(tmp_path, capsys, monkeypatch):
    from shadowcarve.cli import main
    from shadowcarve.scene.overhead import write_relief_scene

    monkeypatch.chdir(tmp_path)  # the scene is synthesised into ./data

    xml = write_relief_scene(0, tmp_path / "scenes", width=24)
    stages = '[{node_px = 8.0, iterations = 3, tau = 0.1, sigma_px = 1.0, samples = 16}]'
    (tmp_path / "short.toml").write_text(f"[depth_map]\nstages = {stages}\n")
    assert main(["fit", str(xml), "--config", str(tmp_path / "short.toml"), "--out",
                 str(tmp_path / "run"), "--no-renders"]) == 0
    err = capsys.readouterr().err
    assert "fitting the camera's depth map" in err and "relief" in err
    assert "SEVERAL_LIGHTS" not in err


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
