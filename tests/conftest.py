"""Shared fixtures: the Dr.Jit variant and small scenes written on the fly."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from shadowcarve.backend import init

REPO = Path(__file__).resolve().parent.parent
SCENES = REPO / "scenes"


@pytest.fixture(scope="package", autouse=True)
def variant():
    """Every test runs on the CPU variant ``llvm_ad_rgb``."""
    info = init("cpu")
    assert info.variant == "llvm_ad_rgb"
    return info.variant


FLOOR = """
    <shape type="rectangle" id="floor">
        <transform name="to_world"><scale value="20"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf>
    </shape>"""


def write_scene(folder: Path, body: str, sidecar: str = "", name: str = "scene") -> Path:
    """Write ``name.xml`` (with ``body`` inside <scene>) and ``name.toml``; return the XML path."""
    folder.mkdir(parents=True, exist_ok=True)
    xml = folder / f"{name}.xml"
    xml.write_text(f'<scene version="3.0.0">\n{body}\n</scene>\n')
    if sidecar:
        (folder / f"{name}.toml").write_text(textwrap.dedent(sidecar))
    return xml


@pytest.fixture
def sphere_scene(tmp_path):
    """A sphere of radius 0.3 at (0, 0.5, 0) above a floor, one point light, 4 cameras."""
    body = FLOOR + """
    <shape type="sphere" id="ball">
        <point name="center" x="0" y="0.5" z="0"/><float name="radius" value="0.3"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" x="0.8" y="2.0" z="0.5"/><rgb name="intensity" value="10"/>
    </emitter>"""
    sidecar = """
        receivers = ["floor"]
        [camera]
        width = 64
        height = 48
        fov_deg = 50.0
        [orbit]
        views = 4
        radius = 2.5
        elevation_deg = [20.0, 60.0]
        target = [0.0, 0.3, 0.0]
    """
    return write_scene(tmp_path, body, sidecar)


def point_lights(radius: float, height: float, azimuths_deg) -> str:
    """Point emitters on a circle of ``radius`` at ``height``, one per azimuth (degrees)."""
    return "".join(
        f'<emitter type="point"><point name="position" x="{radius * np.cos(a):.3f}" '
        f'y="{height}" z="{radius * np.sin(a):.3f}"/><rgb name="intensity" value="40"/>'
        '</emitter>' for a in np.radians(azimuths_deg))


RING = point_lights(2.2, 3, 22.5 + 45 * np.arange(8))
BALL = ('<shape type="sphere" id="ball"><point name="center" x="0" y="0.5" z="0"/>'
        '<float name="radius" value="0.4"/></shape>')


def sphere_dataset(folder, views=24, size=32, lights=RING):
    """A ball of radius 0.4 on a floor, synthesised into ``folder/data``."""
    from shadowcarve.scene.loader import load_scene
    from shadowcarve.synthesis.synthesize import synthesize

    sidecar = f"""
        receivers = ["floor"]
        [camera]
        width = {size}
        height = {size}
        [orbit]
        views = {views}
        radius = 3.0
        elevation_deg = [3.0, 50.0]
        target = [0.0, 0.4, 0.0]
    """
    scene = load_scene(write_scene(folder / "scene", FLOOR + BALL + lights, sidecar))
    synthesize(scene, folder / "data")
    return folder / "data"


@pytest.fixture(scope="package")
def tiny(tmp_path_factory):
    """A sphere under one light, 8 views of 16 px."""
    one = '<emitter type="point"><point name="position" x="1.5" y="3" z="1"/></emitter>'
    return sphere_dataset(tmp_path_factory.mktemp("tiny"), views=8, size=16, lights=one)
