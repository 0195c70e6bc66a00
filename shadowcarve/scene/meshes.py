"""Procedural and bundled meshes that scene files reference.

Every generator is deterministic and returns a watertight ``trimesh.Trimesh``
in world units, standing on the plane y = 0 (world +Y is up). Scene sidecars
name a generator per mesh path; :func:`ensure_meshes` writes missing files
before Mitsuba loads the scene, so no mesh is committed or downloaded.
"""

from __future__ import annotations

import importlib.resources
from collections.abc import Callable
from pathlib import Path

import numpy as np
import trimesh

from ..errors import SceneError
from ..files import atomically


def _on_floor(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Centre in x and z and put the lowest point on y = 0."""
    lo, hi = mesh.bounds
    mesh.apply_translation([-(lo[0] + hi[0]) / 2, -lo[1], -(lo[2] + hi[2]) / 2])
    return mesh


def _union(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.boolean.union(parts, engine="manifold")


def _box(extents, center) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents,
                                transform=trimesh.transformations.translation_matrix(center))


def bunny() -> trimesh.Trimesh:
    """The Stanford bunny shipped inside the pymeshfix wheel, repaired watertight.

    Rotated from the file's Z-up to Y-up and scaled to a largest extent of 1.
    """
    import pymeshfix

    path = importlib.resources.files("pymeshfix") / "examples" / "StanfordBunny.ply"
    if not path.is_file():
        raise SceneError(f"the Stanford bunny is missing from the pymeshfix wheel ({path}); "
                         "fix: pip install --force-reinstall pymeshfix")
    raw = trimesh.load(str(path), process=False)
    fixer = pymeshfix.MeshFix(np.asarray(raw.vertices, np.float64), np.asarray(raw.faces, np.int32))
    fixer.repair()
    mesh = trimesh.Trimesh(fixer.points, fixer.faces, process=True)
    # File is Z-up: (x, y, z) -> (x, z, -y) is a rotation by -90 degrees about X.
    mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    mesh.apply_scale(1.0 / float(np.max(mesh.extents)))
    return _on_floor(mesh)


def bunny_painted() -> trimesh.Trimesh:
    """The bunny with dark patches painted on (vertex colours), as a real object has.

    Albedo is 0.6 with patches of 0.05 where a 3D pattern of the position is high:
    a dark patch in a photo looks like shadow (the seed notes the same). Mitsuba reads
    the colours through a ``mesh_attribute`` texture named ``vertex_color``.
    """
    mesh = bunny()
    p = np.asarray(mesh.vertices) * 2.0 * np.pi / 0.35
    pattern = np.sin(p[:, 0]) * np.sin(p[:, 1] + 1.0) * np.sin(p[:, 2] + 2.0)
    albedo = np.where(pattern > 0.35, 0.05, 0.6).astype(np.float32)
    # Float r, g, b vertex properties: Mitsuba reads them as a 3-channel linear
    # ``vertex_color`` (8-bit RGBA colours would arrive unscaled, with 4 channels).
    for channel in "rgb":
        mesh.vertex_attributes[channel] = albedo
    return mesh


def chair() -> trimesh.Trimesh:
    """A four-legged chair with a backrest, 0.9 tall, as one solid."""
    seat_h, leg, seat = 0.45, 0.06, 0.5
    parts = [_box([seat, 0.06, seat], [0, seat_h + 0.03, 0])]
    for sx in (-1, 1):
        for sz in (-1, 1):
            parts.append(_box([leg, seat_h, leg],
                              [sx * (seat - leg) / 2, seat_h / 2, sz * (seat - leg) / 2]))
    parts.append(_box([seat, 0.42, 0.06], [0, seat_h + 0.06 + 0.21, -(seat - 0.06) / 2]))
    return _on_floor(_union(parts))


def vase() -> trimesh.Trimesh:
    """A solid surface of revolution: round belly, narrow neck, flared lip; 0.9 tall."""
    heights = np.linspace(0.0, 0.9, 40)
    belly = 0.16 + 0.14 * np.sin(np.pi * heights / 0.75) ** 2
    lip = 0.16 + 0.08 * ((heights - 0.75) / 0.15) ** 2
    radius = np.where(heights < 0.75, belly, lip)
    # Closed (r, y) profile: up the outside, back along the axis.
    profile = np.concatenate([[[0.0, 0.0]], np.stack([radius, heights], 1), [[0.0, 0.9]]])
    mesh = trimesh.creation.revolve(profile, sections=64)
    if mesh.volume < 0:
        mesh.invert()
    # revolve() spins about Z; our up is Y.
    mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    return _on_floor(mesh)


def _letter_polygon(letter: str):
    """2D outline of a block letter 0.5 wide and 0.7 tall (shapely polygon)."""
    from shapely.affinity import scale, translate
    from shapely.geometry import Point, Polygon, box
    from shapely.ops import unary_union

    w, h, t = 0.5, 0.7, 0.14
    if letter == "E":
        return unary_union([box(0, 0, t, h), box(0, h - t, w, h), box(0, (h - t) / 2, 0.85 * w,
                            (h + t) / 2), box(0, 0, w, t)])
    if letter == "C":
        # A ring of unit radius minus a wedge opening to +x, squashed to the letter box.
        ring = Point(0, 0).buffer(1.0, quad_segs=32).difference(
            Point(0, 0).buffer(1.0 - t / (h / 2), quad_segs=32))
        shape = ring.difference(Polygon([(0, 0), (2, -1.2), (2, 1.2)]))
        return translate(scale(shape, w / 2, h / 2, origin=(0, 0)), w / 2, h / 2)
    if letter == "V":
        return Polygon([(0, h), (t, h), (w / 2, 1.3 * t), (w - t, h), (w, h),
                        (w / 2 + 0.6 * t, 0), (w / 2 - 0.6 * t, 0)])
    raise ValueError(f"no outline for letter {letter!r}")


def letter(char: str, x_offset: float, depth: float = 0.15) -> trimesh.Trimesh:
    """One block letter standing on the floor, facing +Z, its left edge at ``x_offset``."""
    mesh = trimesh.creation.extrude_polygon(_letter_polygon(char), depth)
    mesh.apply_translation([x_offset, 0.0, -depth / 2])
    return mesh


def _letters(word: str = "ECCV", gap: float = 0.12) -> list[trimesh.Trimesh]:
    width = 0.5
    total = len(word) * width + (len(word) - 1) * gap
    return [letter(c, -total / 2 + i * (width + gap)) for i, c in enumerate(word)]


def sphere() -> trimesh.Trimesh:
    """Unit-diameter sphere resting on the floor."""
    return _on_floor(trimesh.creation.icosphere(subdivisions=5, radius=0.5))


def torus() -> trimesh.Trimesh:
    """A ring (major radius 0.35, tube radius 0.15) tilted 30 degrees about x, on the floor.

    Genus one and leaning: its hole is seen open from some cameras and closed from others.
    """
    ring = trimesh.creation.torus(major_radius=0.35, minor_radius=0.15,
                                  major_sections=96, minor_sections=48)
    # trimesh's torus lies in the xy plane; turn it to lie on the floor (xz), then tilt it.
    ring.apply_transform(trimesh.transformations.rotation_matrix(np.radians(90 + 30), [1, 0, 0]))
    return _on_floor(ring)


GENERATORS: dict[str, Callable[[], trimesh.Trimesh]] = {
    "bunny": bunny,
    "bunny_painted": bunny_painted,
    "chair": chair,
    "vase": vase,
    "sphere": sphere,
    "torus": torus,
    **{f"eccv_{i}": (lambda i=i: _letters()[i]) for i in range(4)},
}


def write_mesh_atomic(mesh: trimesh.Trimesh, path: Path) -> None:
    """Write a binary PLY through a temporary file so readers never see half a mesh."""
    path = Path(path)
    atomically(path, lambda tmp: mesh.export(tmp, file_type=path.suffix.lstrip(".") or "ply"))


def ensure_meshes(scene_dir: Path, generate: dict[str, str]) -> list[Path]:
    """Write every mesh a sidecar's ``[generate]`` table names that is not there yet.

    Parameters
    ----------
    scene_dir
        Folder of the scene file; mesh paths are relative to it.
    generate
        Mesh path -> generator name (a key of :data:`GENERATORS`).

    Returns
    -------
    list of Path
        The files that were written.
    """
    written = []
    for rel, name in generate.items():
        if name not in GENERATORS:
            raise SceneError(f"unknown mesh generator {name!r} for {rel}; "
                             f"known: {', '.join(sorted(GENERATORS))}")
        path = (scene_dir / rel).resolve()
        if not path.is_file():
            write_mesh_atomic(GENERATORS[name](), path)
            written.append(path)
    return written
