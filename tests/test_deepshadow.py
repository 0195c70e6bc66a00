"""DeepShadow's published data: the importer's conventions, checked by ray tracing."""

from __future__ import annotations

import numpy as np
import pytest

from shadowcarve.cameras import pixel_rays
from shadowcarve.cli import main
from shadowcarve.data.dataset import load_dataset
from shadowcarve.data.deepshadow import heightfield_mesh, import_deepshadow
from shadowcarve.fitting.mesh_masks import occluder_scene, shadow_masks
from shadowcarve.fitting.view_metrics import (
    mesh_z_depth,
    normals_from_depth,
    view_errors,
    view_truth,
)

from .conftest import REPO

DATA = REPO.parent / "shared" / "data" / "deepshadow"
needs_data = pytest.mark.skipif(not (DATA / "cactus").is_dir(), reason="no DeepShadow data")


@needs_data
def test_cactus_masks_are_the_depth_maps_own_shadows(tmp_path):
    """The truth's depth map as a surface, ray traced under the lights as given, casts the
    given masks: the camera, pixel-centre, light and mask conventions are right."""
    ds = import_deepshadow(DATA / "cactus", tmp_path / "ds")
    assert len(ds.lights) == 20 and len(ds.receivers) == 1
    z, _ = view_truth(ds)
    frame = ds.frames[0]
    surface = heightfield_mesh(z, frame.intrinsics, frame.c2w[:3, 3])
    scene = occluder_scene(surface, [])
    # Rays a quarter pixel off the centres: through a vertex they can slip between triangles.
    intr = frame.intrinsics
    shifted = type(intr)(w=intr.w, h=intr.h, fl_x=intr.fl_x, fl_y=intr.fl_y,
                         cx=intr.cx - 0.25, cy=intr.cy - 0.25)
    origins, directions = pixel_rays(shifted, frame.c2w)
    agree = [np.mean(shadow_masks(scene, ds.lights[f.light_index], origins, directions)
                     .reshape(intr.h, intr.w) == ds.mask(i)) for i, f in enumerate(ds.frames)]
    assert np.mean(agree) >= 0.95 and min(agree) >= 0.9


@needs_data
def test_import_command_and_view_metrics(tmp_path, capsys):
    assert main(["import", "--format", "deepshadow", str(DATA / "sine_surface"),
                 "--out", str(tmp_path / "sine")]) == 0
    ds = load_dataset(tmp_path / "sine")
    assert ds.receivers == [] and ds.view_gt["camera_frame"] == 0  # relief mode: no floor
    z, sil = view_truth(ds)
    errors = view_errors(z, z, sil, ds.frames[0].intrinsics)
    assert errors["depth_error"] == 0.0 and errors["normal_error_deg"] < 1e-4
    # The truth's own surface, seen by the view metrics' ray caster, is the truth. Its
    # vertices sit a quarter pixel off the pixel centres (a ray exactly through a vertex
    # can slip between triangles), so depths agree to the slope over a quarter pixel.
    intr = ds.frames[0].intrinsics
    shifted = type(intr)(w=intr.w, h=intr.h, fl_x=intr.fl_x, fl_y=intr.fl_y,
                         cx=intr.cx + 0.25, cy=intr.cy + 0.25)
    surface = heightfield_mesh(z, shifted, ds.frames[0].c2w[:3, 3])
    again = mesh_z_depth(surface, ds, 0)
    inner = np.s_[2:-2, 2:-2]
    assert np.percentile(np.abs(again - z)[inner], 99) < 0.02 * (z.max() - z.min())
    assert main(["import", "--format", "deepshadow", str(tmp_path), "--out",
                 str(tmp_path / "x")]) == 2
    assert "params.json" in capsys.readouterr().err


def test_normals_of_a_tilted_plane():
    from shadowcarve.cameras import Intrinsics

    intr = Intrinsics(w=32, h=32, fl_x=40.0, fl_y=40.0, cx=16.0, cy=16.0)
    u, v = np.meshgrid(np.arange(32) + 0.5, np.arange(32) + 0.5)
    # The plane z_world = -5 + 0.5 x_world seen from the origin looking down -Z: depth
    # z = 5 - 0.5 x, x = (u - cx) / f z, so z = 5 / (1 + 0.5 (u - cx) / f).
    z = 5.0 / (1.0 + 0.5 * (u - 16.0) / 40.0)
    n = normals_from_depth(z, intr)
    expected = np.array([-0.5, 0.0, 1.0]) / np.linalg.norm([-0.5, 0.0, 1.0])
    assert np.allclose(n[5:-5, 5:-5], expected, atol=1e-6)


@needs_data
def test_pixels_that_see_nothing_change_neither_the_box_nor_the_scores(tmp_path):
    """A depth map whose renderer wrote 1e10 where a pixel sees no surface (the peer's own
    loader clips at 500 for this) imports to the same floor and bounds as without them,
    and its view truth leaves those pixels out."""
    import shutil

    from shadowcarve.data import images
    from shadowcarve.data.deepshadow import read_z_depth

    src = tmp_path / "cactus"
    shutil.copytree(DATA / "cactus", src)
    depth = src / "0" / "cactus_depth.exr"
    z = read_z_depth(depth)
    holes = np.zeros(z.shape, bool)
    holes[:6, :6] = True  # floor pixels in a corner
    assert np.all(z[holes] == z.max())
    images.write_depth(depth, np.where(holes, 1e10, z))
    plain = import_deepshadow(DATA / "cactus", tmp_path / "plain")
    holed = import_deepshadow(src, tmp_path / "holed")
    assert holed.bounds == plain.bounds and holed.receivers == plain.receivers
    z_plain, sil_plain = view_truth(plain)
    z_holed, sil_holed = view_truth(holed)
    assert not sil_holed[holes].any() and np.array_equal(sil_holed, sil_plain & ~holes)
    np.testing.assert_array_equal(z_holed, z_plain)  # the holes stand at the farthest surface


@pytest.mark.parametrize("channels", ["R", "RGB", "RGBA", "Z"])
def test_z_depth_is_read_from_any_channel_layout(tmp_path, channels):
    import OpenEXR

    from shadowcarve.data.deepshadow import read_z_depth

    z = np.random.default_rng(0).uniform(1, 2, (5, 7)).astype(np.float32)
    other = np.zeros_like(z)
    pixels = {"R": z, "Z": z, "RGB": np.stack([z, other, other], -1),
              "RGBA": np.stack([z, other, other, other + 1], -1)}[channels]
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {channels: pixels}) as f:
        f.write(str(tmp_path / "d.exr"))
    np.testing.assert_array_equal(read_z_depth(tmp_path / "d.exr"), z)


def test_zero_and_huge_depths_see_nothing():
    from shadowcarve.data.images import seen_surface

    z = np.array([[0.0, 2.0, 2.5], [1e10, np.inf, np.nan], [-1.0, 3.0, 2.0]])
    expected = np.array([[False, True, True], [False, False, False], [False, True, True]])
    np.testing.assert_array_equal(seen_surface(z), expected)
