"""The validation suite: procedural shapes written as scenes, generated on demand.

Every entry is a shape of :data:`shadowcarve.scene.shapes.SHAPES` with a seed, a light
placement and a number of lights. :func:`write_suite_scene` writes it as an ordinary
scene (Mitsuba XML, TOML sidecar, the mesh as PLY), exactly as docs/scenes.md tells a
user to write their own, so the suite exercises the same path a user's object takes.

Light placements, relative to the cameras' band (100 orbit cameras at radius 3,
elevations 15-65 degrees):

``low``
    elevation 20 degrees, distance 3.2: long grazing shadows.
``high``
    elevation 78 degrees, distance 3.2: short shadows, nearly from above.
``behind``
    elevation 40 degrees, distance 6, beyond the cameras' band.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .meshes import write_mesh_atomic
from .shapes import SHAPES

PLACEMENTS = {"low": (20.0, 3.2), "high": (78.0, 3.2), "behind": (40.0, 6.0)}
#: Lights of the several-light variant (spread evenly in azimuth).
SEVERAL = 4


@dataclass(frozen=True)
class SuiteEntry:
    """One scene of the validation suite."""

    shape: str
    """Key of :data:`~shadowcarve.scene.shapes.SHAPES`."""
    lights: int
    """1 or :data:`SEVERAL`."""
    placement: str
    """Key of :data:`PLACEMENTS`."""
    seed: int
    """Seed of the shape's parameters and the lights' azimuth."""
    draw: int = 0
    """Which draw of the suite the entry belongs to (:func:`suite`'s ``seed``)."""

    @property
    def name(self) -> str:
        """``SHAPE_lN``, and ``_sK`` for draw ``K`` > 0: scene files, datasets and runs of
        different draws never share a folder."""
        name = f"{self.shape}_{'l1' if self.lights == 1 else f'l{self.lights}'}"
        return name if self.draw == 0 else f"{name}_s{self.draw}"

    @property
    def category(self) -> str:
        return SHAPES[self.shape][0]


#: Seeds of one draw's entries are ``DRAW_STRIDE * draw + i`` for the ``i``-th shape, so
#: draws share no seed.
DRAW_STRIDE = 1000


def suite(seed: int = 0, lights=(1, SEVERAL)) -> list[SuiteEntry]:
    """Every shape, each with every number of lights in ``lights``; placements cycle
    through low, high and behind in the shapes' order.

    ``seed`` picks the draw: 0 is the suite the defaults are chosen on; another draw
    gives every shape new parameters and the lights new azimuths (same placements), a
    check of the defaults on shapes they were not chosen on."""
    if not 0 <= seed < 2**31 // DRAW_STRIDE:
        raise ValueError(f"suite seed must be in [0, {2**31 // DRAW_STRIDE}), got {seed}")
    names = list(SHAPES)
    placements = list(PLACEMENTS)
    return [SuiteEntry(name, n, placements[i % len(placements)], DRAW_STRIDE * seed + i, seed)
            for i, name in enumerate(names) for n in lights]


def light_positions(entry: SuiteEntry, centre: np.ndarray) -> np.ndarray:
    """World positions of the entry's point lights, shape (lights, 3)."""
    elevation, distance = PLACEMENTS[entry.placement]
    rng = np.random.default_rng([entry.seed, 7])
    azimuth = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(entry.lights) / entry.lights
    el = np.radians(elevation)
    offsets = distance * np.stack([np.cos(el) * np.cos(azimuth), np.full_like(azimuth, np.sin(el)),
                                   np.cos(el) * np.sin(azimuth)], 1)
    return centre[None] + offsets


def emitters_xml(positions: np.ndarray) -> str:
    """Mitsuba point emitters at ``positions`` (n, 3), one per line."""
    return "\n".join(
        f'    <emitter type="point" id="light{k}">'
        f'<point name="position" x="{p[0]:.4f}" y="{p[1]:.4f}" z="{p[2]:.4f}"/>'
        f'<rgb name="intensity" value="40"/></emitter>' for k, p in enumerate(positions))


SCENE_XML = """<?xml version="1.0" encoding="utf-8"?>
<!-- Validation suite: {name} ({category}, {placement} light{plural}); generated. -->
<scene version="3.0.0">
    <shape type="ply" id="object">
        <string name="filename" value="meshes/{shape}.ply"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.7"/></bsdf>
    </shape>
    <shape type="rectangle" id="floor">
        <transform name="to_world"><scale value="10"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf>
    </shape>
{emitters}
</scene>
"""

_TOML = """receivers = ["floor"]

[camera]
width = {width}
height = {width}
fov_deg = 40.0

[orbit]
views = {views}
radius = 3.0
elevation_deg = [15.0, 65.0]
target = [0.0, {target:.4f}, 0.0]
up = [0.0, 1.0, 0.0]
"""


def entry_mesh(entry: SuiteEntry, folder: Path, xml: Path):
    """The entry's shape, generated and written to ``folder/meshes/SHAPE.ply``; None when
    ``xml`` and that mesh already exist (a scene folder is a cache)."""
    mesh_path = folder / "meshes" / f"{entry.shape}.ply"
    if xml.is_file() and mesh_path.is_file():
        return None
    mesh = SHAPES[entry.shape][1](np.random.default_rng(entry.seed))
    write_mesh_atomic(mesh, mesh_path)
    return mesh


def write_suite_scene(entry: SuiteEntry, root, width: int = 128, views: int = 100) -> Path:
    """Write the entry as ``root/NAME/NAME.xml`` (+ sidecar and mesh); returns the XML path.

    Existing files are rewritten only when missing, so a suite folder is a cache.
    """
    folder = Path(root) / entry.name
    xml = folder / f"{entry.name}.xml"
    mesh = entry_mesh(entry, folder, xml)
    if mesh is None:
        return xml
    lo, hi = mesh.bounds
    centre = np.array([0.0, 0.5 * (lo[1] + hi[1]), 0.0])
    emitters = emitters_xml(light_positions(entry, centre))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{entry.name}.toml").write_text(
        _TOML.format(width=width, views=views, target=centre[1]))
    xml.write_text(SCENE_XML.format(name=entry.name, category=entry.category, placement=entry.placement,
                               plural="s" if entry.lights > 1 else "", shape=entry.shape,
                               emitters=emitters))
    return xml

