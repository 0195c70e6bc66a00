"""The validation suite seen as DeepShadow sees its scenes: one camera straight down.

:func:`write_overhead_scene` writes a suite entry's shape on its floor under
:data:`OVERHEAD_LIGHTS` point lights around it; :func:`write_relief_scene` a relief that
fills the view and continues beyond it, with no floor (:func:`relief_mesh`). Both are
ordinary scene files; ``scripts/validate_overhead.py`` synthesises and fits them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .meshes import write_mesh_atomic
from .suite import SCENE_XML, SuiteEntry, emitters_xml, entry_mesh

#: The overhead variant (DeepShadow's setting): one camera straight down from this
#: height, this many point lights around the object at this distance, elevations spread
#: evenly over this range (degrees).
OVERHEAD_CAMERA_HEIGHT = 2.5
OVERHEAD_LIGHTS = 20
OVERHEAD_LIGHT_DISTANCE = 6.0
OVERHEAD_ELEVATIONS = (25.0, 60.0)

_OVERHEAD_TOML = """receivers = ["floor"]
"""

_SENSOR = """    <sensor type="perspective" id="camera">
        <float name="fov" value="35"/>
        <transform name="to_world">
            <lookat origin="0, {height}, 0" target="0, 0, 0" up="0, 0, -1"/>
        </transform>
        <film type="hdrfilm"><integer name="width" value="{width}"/>
            <integer name="height" value="{width}"/></film>
    </sensor>"""


def overhead_light_positions(seed: int, centre: np.ndarray) -> np.ndarray:
    """The overhead variant's point lights, shape (:data:`OVERHEAD_LIGHTS`, 3)."""
    rng = np.random.default_rng([seed, 11])
    n = OVERHEAD_LIGHTS
    azimuth = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
    el = np.radians(np.linspace(*OVERHEAD_ELEVATIONS, n)[rng.permutation(n)])
    d = OVERHEAD_LIGHT_DISTANCE
    return centre[None] + d * np.stack([np.cos(el) * np.cos(azimuth), np.sin(el),
                                        np.cos(el) * np.sin(azimuth)], 1)


def write_overhead_scene(entry: SuiteEntry, root, width: int = 128) -> Path:
    """Write the entry's shape seen by one camera straight down under
    :data:`OVERHEAD_LIGHTS` point lights, as ``root/SHAPE_top/SHAPE_top.xml``; returns the
    XML path. Existing files are kept (a cache)."""
    name = f"{entry.shape}_top" + ("" if entry.draw == 0 else f"_s{entry.draw}")
    folder = Path(root) / name
    xml = folder / f"{name}.xml"
    if entry_mesh(entry, folder, xml) is None:
        return xml
    emitters = emitters_xml(overhead_light_positions(entry.seed, np.zeros(3)))
    body = SCENE_XML.format(name=name, category=entry.category, placement="overhead",
                       plural="s", shape=entry.shape, emitters=emitters)
    body = body.replace("</scene>", _SENSOR.format(height=OVERHEAD_CAMERA_HEIGHT, width=width)
                        + "\n</scene>")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.toml").write_text(_OVERHEAD_TOML)
    xml.write_text(body)
    return xml


def relief_mesh(rng: np.random.Generator, half: float = 1.6, n: int = 129):
    """A relief that fills the overhead camera's view and continues beyond it: a height
    field over [-half, half]^2 of random bumps and ridges, 0 to about 0.6 high, closed
    underneath (y up)."""
    import trimesh

    x = np.linspace(-half, half, n)
    xx, zz = np.meshgrid(x, x)
    h = np.zeros_like(xx)
    for _ in range(rng.integers(10, 20)):
        c, s, a = rng.uniform(-half, half, 2), rng.uniform(0.1, 0.35), rng.uniform(0.1, 0.3)
        h += a * np.exp(-((xx - c[0]) ** 2 + (zz - c[1]) ** 2) / (2 * s * s))
    k, phase = rng.uniform(2.0, 5.0, 2), rng.uniform(0, 2 * np.pi, 2)
    h += 0.06 * (np.sin(k[0] * xx + phase[0]) * np.cos(k[1] * zz + phase[1]) + 1.0)
    top = np.stack([xx, h, zz], -1).reshape(-1, 3)
    bottom = top.copy()
    bottom[:, 1] = -0.05
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    faces = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3),
                            np.stack([b, c, d], -1).reshape(-1, 3)])
    rim = np.concatenate([idx[0, :-1], idx[:-1, -1], idx[-1, ::-1][:-1], idx[::-1, 0][:-1]])
    nxt = np.roll(rim, -1)
    m = n * n
    sides = np.concatenate([np.stack([rim, nxt, rim + m], -1), np.stack([nxt, nxt + m, rim + m], -1)])
    mesh = trimesh.Trimesh(np.concatenate([top, bottom]),
                           np.concatenate([faces, faces[:, ::-1] + m, sides]), process=True)
    trimesh.repair.fix_normals(mesh)
    # Turned off the pixel grid: camera rays along the triangles' shared diagonals slip
    # between them.
    mesh.apply_transform(trimesh.transformations.rotation_matrix(0.3, [0, 1, 0]))
    return mesh


def write_relief_scene(seed: int, root, width: int = 128) -> Path:
    """Write relief ``seed`` (:func:`relief_mesh`) seen by the overhead camera under
    :data:`OVERHEAD_LIGHTS` point lights, with no floor, as ``root/relief_SEED/``; returns
    the XML path (existing files are kept)."""
    name = f"relief_{seed}"
    folder = Path(root) / name
    xml = folder / f"{name}.xml"
    mesh_path = folder / "meshes" / "relief.ply"
    if xml.is_file() and mesh_path.is_file():
        return xml
    write_mesh_atomic(relief_mesh(np.random.default_rng([seed, 13])), mesh_path)
    emitters = emitters_xml(overhead_light_positions(seed, np.zeros(3)))
    body = (f'<?xml version="1.0" encoding="utf-8"?>\n<!-- A relief ({name}); generated. -->\n'
            '<scene version="3.0.0">\n    <shape type="ply" id="object">\n'
            '        <string name="filename" value="meshes/relief.ply"/>\n'
            '        <bsdf type="diffuse"><rgb name="reflectance" value="0.7"/></bsdf>\n'
            f'    </shape>\n{emitters}\n'
            + _SENSOR.format(height=OVERHEAD_CAMERA_HEIGHT, width=width) + "\n</scene>\n")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.toml").write_text("receivers = []\n")
    xml.write_text(body)
    return xml
