"""The dataset format: a round trip and the errors bad input gives."""

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from shadowcarve.data.dataset import load_dataset, to_json
from shadowcarve.errors import DatasetError
from shadowcarve.scene.loader import load_scene
from shadowcarve.synthesis.synthesize import synthesize


@pytest.fixture(scope="module")
def scene_xml(tmp_path_factory):
    """A sphere, a floor, a point and a directional light, three cameras."""
    from .conftest import FLOOR, write_scene

    folder = tmp_path_factory.mktemp("scene")
    body = FLOOR + """
    <shape type="sphere" id="ball"><point name="center" x="0" y="0.5" z="0"/><float name="radius" value="0.3"/></shape>
    <emitter type="point"><point name="position" x="0.8" y="2" z="0.5"/></emitter>
    <emitter type="directional"><vector name="direction" x="0.3" y="-1" z="0"/></emitter>"""
    sidecar = """
        receivers = ["floor"]
        [camera]
        width = 24
        height = 16
        [orbit]
        views = 3
        target = [0.0, 0.3, 0.0]
    """
    return write_scene(folder, body, sidecar)


@pytest.fixture(scope="module")
def dataset_dir(scene_xml, tmp_path_factory):
    """The scene's dataset, written once for this module."""
    out = tmp_path_factory.mktemp("data") / "ds"
    synthesize(load_scene(scene_xml), out)
    return out


@pytest.fixture
def copy(dataset_dir, tmp_path):
    """A private copy to break."""
    target = tmp_path / "ds"
    shutil.copytree(dataset_dir, target)
    return target


def edit_json(root, change):
    path = root / "transforms.json"
    obj = json.loads(path.read_text())
    change(obj)
    path.write_text(json.dumps(obj))


def test_round_trip(dataset_dir, tmp_path):
    ds = load_dataset(dataset_dir)
    assert len(ds.frames) == 3 * 2 and len(ds.lights) == 2
    assert [f.light_index for f in ds.frames] == [0, 1] * 3
    assert ds.lights[1].type == "directional"
    assert ds.receivers[0].name == "floor"
    np.testing.assert_allclose(ds.receivers[0].normal, [0, 1, 0], atol=1e-6)
    masks = ds.masks()
    assert masks.shape == (6, 16, 24) and masks.dtype == bool and masks.any()
    assert ds.depth(0).shape == (16, 24) and ds.depth(0).max() > 0
    # write what we read to a new place and read it again: identical description
    again = tmp_path / "again"
    shutil.copytree(dataset_dir, again)
    (again / "transforms.json").write_text(json.dumps(to_json(ds)))
    assert to_json(load_dataset(again)) == to_json(ds)


def test_deterministic(scene_xml, dataset_dir, tmp_path):
    """Synthesis is byte-for-byte repeatable."""
    synthesize(load_scene(scene_xml), tmp_path / "again")
    files = sorted(p.relative_to(dataset_dir) for p in dataset_dir.rglob("*") if p.is_file())
    assert len(files) == 1 + 1 + 6 + 6 + 3  # json, mesh, masks, images, depths
    for rel in files:
        assert (dataset_dir / rel).read_bytes() == (tmp_path / "again" / rel).read_bytes(), rel


@pytest.mark.parametrize("change, message", [
    (lambda o: o.pop("frames"), "'frames' is missing"),
    (lambda o: o.update(lights=[]), "no light"),
    (lambda o: o["frames"][1].update(light_index=7), "frame 1: light_index 7 is out of range"),
    (lambda o: o["frames"][0]["transform_matrix"][0].__setitem__(0, 2.0), "frame 0: .* not rigid"),
    (lambda o: o["frames"][0].update(transform_matrix=[[0] * 4] * 3 + [[0, 0, 0, 1]]),
     "frame 0: .* singular"),
    (lambda o: o["frames"][2].update(transform_matrix=[[1, 0, 0]]), "frame 2: .* 4x4"),
    (lambda o: o.update(w=32), "is 24x16, expected 32x16"),
    (lambda o: o["frames"][0].update(shadow_mask_path="masks/nope.png"), "does not exist"),
    (lambda o: o.pop("fl_x"), "missing camera intrinsic 'fl_x'"),
])
def test_bad_json_is_reported(copy, change, message):
    edit_json(copy, change)
    with pytest.raises(DatasetError, match=message) as err:
        load_dataset(copy)
    assert "\n" not in str(err.value)


def test_non_binary_mask(copy):
    ds = load_dataset(copy)
    path = copy / ds.frames[3].shadow_mask_path
    Image.fromarray(np.full((16, 24), 128, np.uint8)).save(path)
    with pytest.raises(DatasetError, match="frame 3: mask .* is not binary"):
        load_dataset(copy)


def test_missing_and_malformed(tmp_path):
    with pytest.raises(DatasetError, match="is not a dataset"):
        load_dataset(tmp_path)
    (tmp_path / "transforms.json").write_text("{not json")
    with pytest.raises(DatasetError, match="invalid JSON"):
        load_dataset(tmp_path)


def _saved_as(mask: np.ndarray, kind: str) -> Image.Image:
    grey = np.where(mask, 255, 0).astype(np.uint8)
    if kind == "1-bit":
        return Image.fromarray(mask)
    if kind == "16-bit":
        return Image.fromarray(mask.astype(np.uint16) * 65535)
    if kind == "palette":  # index 0 white, 1 black: the indices are not the grey levels
        img = Image.fromarray((~mask).astype(np.uint8), mode="P")
        img.putpalette([255, 255, 255, 0, 0, 0])
        return img
    return Image.fromarray(np.stack([grey, np.full_like(grey, 255)], -1), mode="LA")


@pytest.mark.parametrize("kind", ["1-bit", "16-bit", "palette", "grey and alpha"])
def test_masks_of_other_pixel_formats_read_as_8_bit_ones(copy, kind):
    """A mask saved as a 1-bit, 16-bit, palette or grey-and-alpha PNG loads as the same
    mask as the 8-bit grey one."""
    ds = load_dataset(copy)
    path = copy / ds.frames[3].shadow_mask_path
    mask = ds.mask(3)
    assert mask.any() and not mask.all()
    _saved_as(mask, kind).save(path)
    assert np.array_equal(load_dataset(copy).mask(3), mask)
