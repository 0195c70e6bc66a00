"""shadowcarve import: masks from photos, COLMAP and nerfstudio poses, the floor, the light."""

import json

import numpy as np
import pytest

from shadowcarve.cameras import Intrinsics, look_at
from shadowcarve.cli import main
from shadowcarve.data.capture import read_colmap, read_nerfstudio, write_colmap
from shadowcarve.data.dataset import load_dataset
from shadowcarve.data.importer import (
    ImportConfig,
    fit_plane,
    floor_irradiance,
    import_capture,
)
from shadowcarve.data.masks import (
    gray_histogram,
    normalised_gray,
    otsu_level,
    shadow_mask,
)
from shadowcarve.elements import Light, Receiver
from shadowcarve.scene.loader import load_scene
from shadowcarve.synthesis.synthesize import synthesize

from .conftest import FLOOR, write_scene

BODY = FLOOR + """
    <shape type="sphere" id="ball">
        <point name="center" x="0" y="0.5" z="0"/><float name="radius" value="0.3"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.8"/></bsdf>
    </shape>
    <emitter type="point"><point name="position" x="0.8" y="2.5" z="0.5"/>
        <rgb name="intensity" value="12"/></emitter>"""
SIDECAR = """
    receivers = ["floor"]
    [camera]
    width = 64
    height = 64
    fov_deg = 45.0
    [orbit]
    views = 10
    radius = 2.5
    elevation_deg = [35.0, 60.0]
    target = [0.0, 0.3, 0.0]
    [render]
    ambient = 0.05
    noise = 0.02
"""


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    """A synthetic capture: noisy photos with ambient light, and their exact masks."""
    root = tmp_path_factory.mktemp("capture")
    synthesize(load_scene(write_scene(root / "scene", BODY, SIDECAR)), root / "data")
    return root / "data"


def iou(a, b):
    return np.count_nonzero(a & b) / max(np.count_nonzero(a | b), 1)


def test_otsu_finds_a_dark_square_and_clean_up_removes_specks():
    rng = np.random.default_rng(0)
    img = np.full((64, 64, 3), 180.0)
    img[20:40, 10:30] = 40.0
    img[5, 50] = 10.0  # a dark speck
    img = np.clip(img + rng.normal(0, 5, img.shape), 0, 255).astype(np.uint8)
    gray = normalised_gray(img)
    level = otsu_level(gray_histogram(gray))
    assert 40 < level < 180
    truth = np.zeros((64, 64), bool)
    truth[20:40, 10:30] = True
    cleaned = shadow_mask(gray, level, clean_px=1)
    # Opening with a radius-1 disk (a cross) rounds off exactly the 4 corners.
    assert np.count_nonzero(cleaned != truth) == 4 and not cleaned[5, 50]
    assert shadow_mask(gray, level, clean_px=0)[5, 50]
    assert not shadow_mask(gray, 5.0, clean_px=0).any()


def test_fall_off_correction_evens_out_a_lit_floor():
    intr = Intrinsics.from_fov(48, 48, 50.0)
    c2w = look_at([0, 2.0, 1.2], [0, 0, 0], [0, 1, 0])
    floor = Receiver("floor", (0, 0, 0), (50, 0, 0), (0, 0, -50))
    light = Light("point", position=(0.0, 1.0, 0.0))
    e = floor_irradiance(intr, c2w, floor, light)
    assert np.isfinite(e).all() and 20 > e.max() / e.min() > 3
    # A floor of uniform albedo lit by the light alone photographs as ~ e; after the
    # correction it is uniform.
    lin = 0.5 * e / e.max()
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055) * 255
    flat = normalised_gray(np.repeat(srgb[..., None], 3, axis=2), e)
    assert flat.std() / flat.mean() < 0.02


def test_irradiance_directly_below_a_light_is_one_over_height_squared():
    intr = Intrinsics.from_fov(33, 33, 30.0)
    c2w = look_at([0, 3.0, 0.0], [0, 0, 0], [0, 0, -1])
    floor = Receiver("floor", (0, 0, 0), (50, 0, 0), (0, 0, -50))
    e = floor_irradiance(intr, c2w, floor, Light("point", position=(0.0, 2.0, 0.0)))
    assert e[16, 16] == pytest.approx(1 / 4, rel=1e-3)
    sky = floor_irradiance(intr, look_at([0, 1, 0], [0, 3, 5], [0, 1, 0]), floor,
                           Light("point", position=(0.0, 2.0, 0.0)))
    assert np.isnan(sky).all()


def test_ransac_plane_ignores_outliers():
    rng = np.random.default_rng(1)
    floor = np.c_[rng.uniform(-2, 2, 300), np.full(300, 0.2), rng.uniform(-2, 2, 300)]
    clutter = rng.uniform([-0.5, 0.2, -0.5], [0.5, 1.2, 0.5], (150, 3))
    normal, d, inliers = fit_plane(np.r_[floor, clutter])
    normal, d = (normal, d) if normal[1] > 0 else (-normal, -d)
    assert np.allclose(normal, [0, 1, 0], atol=1e-3) and d == pytest.approx(-0.2, abs=1e-3)
    assert inliers == pytest.approx(300 / 450, abs=0.02)


def test_nerfstudio_import_gives_masks_close_to_the_exact_ones(photos, tmp_path):
    poses = read_nerfstudio(photos / "transforms.json")
    cfg = ImportConfig(light_position=(0.8, 2.5, 0.5), floor=(0, 1, 0, 0))
    ds = import_capture(poses, cfg, tmp_path / "imported")
    ds = load_dataset(tmp_path / "imported")
    exact = load_dataset(photos)
    assert len(ds.frames) == len(exact.frames) and ds.receivers[0].normal[1] > 0.999
    scores = [iou(ds.mask(i), exact.mask(i)) for i in range(len(ds.frames))]
    assert min(scores) > 0.85, scores
    for a, b in zip(ds.frames, exact.frames):
        assert np.allclose(a.c2w, b.c2w)


def write_model(photos, folder):
    """The photos' poses as a COLMAP model, with sparse points on the floor and the ball."""
    poses = read_nerfstudio(photos)
    rng = np.random.default_rng(0)
    floor = np.c_[rng.uniform(-1.5, 1.5, 200), np.zeros(200), rng.uniform(-1.5, 1.5, 200)]
    v = rng.normal(size=(60, 3))
    ball = np.array([0, 0.5, 0]) + 0.3 * v / np.linalg.norm(v, axis=1, keepdims=True)
    poses.points = np.r_[floor, ball]
    write_colmap(poses, folder)
    return json.loads((photos / "transforms.json").read_text())


def test_colmap_import_light_from_the_first_photo_and_floor_from_points(photos, tmp_path):
    meta = write_model(photos, tmp_path / "sparse" / "0")
    poses = read_colmap(tmp_path / "sparse" / "0", photos / "images")
    first = np.array(meta["frames"][0]["transform_matrix"])
    assert np.allclose(poses.c2w[0], first, atol=1e-6)
    code = main(["import", str(tmp_path / "sparse" / "0"), "--images", str(photos / "images"),
                 "--out", str(tmp_path / "imported")])
    assert code == 0
    ds = load_dataset(tmp_path / "imported")
    assert len(ds.frames) == len(meta["frames"]) - 1  # the light's photo is not a view
    assert np.allclose(ds.lights[0].position, first[:3, 3], atol=1e-5)
    floor = ds.receivers[0]
    assert floor.normal[1] > 0.999 and abs(floor.center[1]) < 1e-6
    # Bounds from the points on the ball (radius 0.3 at y = 0.5), down to the floor.
    lo, hi = np.array(ds.bounds.lo), np.array(ds.bounds.hi)
    ball_lo, ball_hi = np.array([-0.3, 0.0, -0.3]), np.array([0.3, 0.8, 0.3])
    assert np.all(lo <= ball_lo + 0.02) and np.all(hi >= ball_hi - 0.02)
    assert np.all(lo >= ball_lo - 0.15) and np.all(hi <= ball_hi + 0.15)


def test_import_refuses_bad_input_in_one_line(photos, tmp_path, capsys):
    assert main(["import", str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    assert main(["import", str(photos), "--out", str(tmp_path / "x"),
                 "--threshold", "bright"]) == 2
    # nerfstudio poses have no sparse points: the floor must be given.
    assert main(["import", str(photos), "--out", str(tmp_path / "x")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all(line.startswith("shadowcarve: error:") for line in lines)
    assert "--floor" in lines[2]


def test_sensor_noise_is_seeded_and_leaves_masks_exact(photos, tmp_path):
    again = tmp_path / "again"
    synthesize(load_scene(write_scene(tmp_path / "s", BODY, SIDECAR)), again)
    quiet = tmp_path / "quiet"
    synthesize(load_scene(write_scene(tmp_path / "q", BODY, SIDECAR.replace("noise = 0.02", ""))),
               quiet)
    name = "c0003_l00.png"
    assert (again / "images" / name).read_bytes() == (photos / "images" / name).read_bytes()
    assert (quiet / "masks" / name).read_bytes() == (photos / "masks" / name).read_bytes()
    from shadowcarve.data.images import read_rgb
    diff = read_rgb(photos / "images" / name).astype(float) - read_rgb(quiet / "images" / name)
    assert 3.0 < diff.std() < 7.0  # 0.02 of full scale is 5.1 levels (less where clipped)


def test_import_without_bounds_says_so(photos, tmp_path, capsys):
    assert main(["import", str(photos), "--out", str(tmp_path / "d"), "--light", "0.8", "2.5",
                 "0.5", "--floor", "0", "1", "0", "0"]) == 0
    assert "note: no bounds" in capsys.readouterr().err
    assert load_dataset(tmp_path / "d").bounds is None
