"""The scene -> dataset cache: a scene file is synthesised once into ``data/NAME``."""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from pathlib import Path

from ..errors import ShadowcarveError


def referenced_files(scene: Path) -> list[Path]:
    """The files a scene file names (meshes, textures, included scenes), resolved
    against its folder as Mitsuba resolves them, in the order they appear."""
    try:
        root = ET.parse(scene).getroot()
    except ET.ParseError:
        return []  # the loader reports the syntax error
    names = [el.get("value") for el in root.iter("string") if el.get("name") == "filename"]
    names += [el.get("filename") for el in root.iter("include")]
    return [scene.parent / n for n in names if n]  # an absolute name stays itself


def scene_hash(scene: Path) -> str:
    """Hash of what synthesis depends on: the scene file, its sidecar and the files
    the scene names (an edited mesh makes a new dataset)."""
    h = hashlib.sha256(scene.read_bytes())
    sidecar = scene.with_suffix(".toml")
    if sidecar.is_file():
        h.update(sidecar.read_bytes())
    for path in referenced_files(scene):
        if path.is_file():
            h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()[:16]


def resolve_dataset(source: Path, data_root: Path = Path("data"), progress=None) -> Path:
    """The dataset folder for ``source``: itself, or a cached synthesis of a scene file
    (``data_root/NAME``, made again when the scene or its sidecar changes)."""
    source = Path(source)
    if source.is_dir():
        return source
    if source.suffix.lower() != ".xml":
        raise ShadowcarveError(f"{source} is neither a dataset folder nor a scene (.xml) file")
    if not source.is_file():
        raise ShadowcarveError(f"scene file {source} does not exist")
    out = Path(data_root) / source.stem
    stamp = out / ".scene_hash"
    digest = scene_hash(source)
    if stamp.is_file() and stamp.read_text() == digest and (out / "transforms.json").is_file():
        return out
    from ..scene.loader import load_scene
    from ..synthesis.synthesize import synthesize

    synthesize(load_scene(source), out, progress=progress)
    stamp.write_text(digest)
    return out
