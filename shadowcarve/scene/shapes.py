"""Procedural solids for the validation suite: seeded, watertight, built from primitives.

Each builder takes a ``numpy.random.Generator`` and returns a watertight
``trimesh.Trimesh`` in world units (+Y up), standing on y = 0 unless it is meant to
float. Sizes are drawn around the bundled scenes' scale (about one unit across), so
one camera orbit fits every shape. Nothing here reads a mesh file.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from .meshes import _box, _on_floor, _union


def _turn(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    """Rotate about the vertical axis by a random angle (copy)."""
    out = mesh.copy()
    out.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi),
                                                                [0, 1, 0]))
    return out


def _cylinder(radius: float, height: float, center, sections: int = 32) -> trimesh.Trimesh:
    """Vertical cylinder (axis +Y) centred at ``center``."""
    m = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    m.apply_translation(center)
    return m


def _rod(a, b, radius: float, sections: int = 16) -> trimesh.Trimesh:
    """A cylinder from point ``a`` to point ``b``, slightly overlapping both ends."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = b - a
    length = float(np.linalg.norm(axis))
    m = trimesh.creation.cylinder(radius=radius, height=length + radius, sections=sections)
    align = trimesh.geometry.align_vectors([0, 0, 1], axis / length)
    m.apply_transform(align)
    m.apply_translation((a + b) / 2)
    return m


def tube(points: np.ndarray, radius: float, sections: int = 16) -> trimesh.Trimesh:
    """A closed tube of circular section along a closed polyline ``points`` (N, 3)."""
    n = len(points)
    tangent = np.roll(points, -1, 0) - np.roll(points, 1, 0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    # Parallel transport of a normal frame around the loop (no twist build-up to speak of
    # for the smooth curves used here; the seam is closed by index, not by frame).
    normal = np.cross(tangent[0], [0.0, 1.0, 0.3])
    normal /= np.linalg.norm(normal)
    normals = []
    for t in tangent:
        normal = normal - (normal @ t) * t
        normal /= np.linalg.norm(normal)
        normals.append(normal)
    normals = np.array(normals)
    binormals = np.cross(tangent, normals)
    angle = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring = (np.cos(angle)[None, :, None] * normals[:, None] +
            np.sin(angle)[None, :, None] * binormals[:, None])
    vertices = (points[:, None] + radius * ring).reshape(-1, 3)
    faces = []
    for i in range(n):
        j = (i + 1) % n
        for k in range(sections):
            q = (k + 1) % sections
            a, b, c, d = i * sections + k, i * sections + q, j * sections + q, j * sections + k
            faces += [[a, b, c], [a, c, d]]
    mesh = trimesh.Trimesh(vertices, np.array(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


# -- thin parts ----------------------------------------------------------------------------

def stool(rng):
    """A round seat on three or four thin legs."""
    legs, r_leg = int(rng.integers(3, 5)), rng.uniform(0.025, 0.04)
    h, r_seat = rng.uniform(0.45, 0.6), rng.uniform(0.25, 0.32)
    parts = [_cylinder(r_seat, 0.05, [0, h + 0.025, 0])]
    for k in range(legs):
        a = 2 * np.pi * k / legs
        foot = [0.8 * r_seat * np.cos(a), 0.0, 0.8 * r_seat * np.sin(a)]
        top = [0.7 * r_seat * np.cos(a), h + 0.01, 0.7 * r_seat * np.sin(a)]
        parts.append(_rod(foot, top, r_leg))
    return _on_floor(_turn(_union(parts), rng))


def insect(rng):
    """A body on six thin bent legs with two antennae (legs 1-2 working pixels wide)."""
    body_r, leg_r = rng.uniform(0.16, 0.2), rng.uniform(0.015, 0.025)
    lift = rng.uniform(0.15, 0.22)
    body = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    body.apply_scale([1.6 * body_r, 0.7 * body_r, body_r])
    body.apply_translation([0, lift + 0.5 * body_r, 0])
    parts = [body]
    for side in (-1, 1):
        for k, x in enumerate((-0.6, 0.0, 0.6)):
            hip = [x * body_r, lift + 0.5 * body_r, side * 0.7 * body_r]
            knee = [x * body_r * 1.3, lift + 0.9 * body_r, side * 2.0 * body_r]
            foot = [x * body_r * 1.6, 0.0, side * 2.8 * body_r]
            parts += [_rod(hip, knee, leg_r), _rod(knee, foot, leg_r)]
        head = [1.5 * body_r, lift + 0.7 * body_r, side * 0.3 * body_r]
        tip = [2.6 * body_r, lift + 1.8 * body_r, side * 1.0 * body_r]
        parts.append(_rod(head, tip, 0.8 * leg_r))
    return _on_floor(_turn(_union(parts), rng))


def wire_cube(rng):
    """The twelve edges of a cube as thin rods."""
    s, r = rng.uniform(0.5, 0.7), rng.uniform(0.02, 0.035)
    corners = np.array([[x, y, z] for x in (-s / 2, s / 2) for y in (0, s) for z in (-s / 2, s / 2)])
    parts = []
    for i in range(8):
        for j in range(i + 1, 8):
            if np.isclose(np.linalg.norm(corners[i] - corners[j]), s):
                parts.append(_rod(corners[i], corners[j], r))
    for c in corners:
        parts.append(trimesh.creation.icosphere(subdivisions=2, radius=r * 1.3).apply_translation(c))
    mesh = _union(parts)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(0.5, [1, 0, 0]))
    return _on_floor(_turn(mesh, rng))


def table(rng):
    """A thin square table top on four thin legs."""
    w, h, leg = rng.uniform(0.6, 0.8), rng.uniform(0.4, 0.55), rng.uniform(0.03, 0.05)
    parts = [_box([w, 0.04, 0.7 * w], [0, h + 0.02, 0])]
    for sx in (-1, 1):
        for sz in (-1, 1):
            parts.append(_box([leg, h + 0.01, leg], [sx * (w / 2 - leg), h / 2, sz * (0.35 * w - leg)]))
    return _on_floor(_turn(_union(parts), rng))


# -- holes and higher genus ----------------------------------------------------------------

def flat_ring(rng):
    """A torus lying on the floor."""
    R, r = rng.uniform(0.3, 0.4), rng.uniform(0.07, 0.12)
    ring = trimesh.creation.torus(major_radius=R, minor_radius=r, major_sections=64,
                                  minor_sections=24)
    ring.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return _on_floor(ring)


def standing_ring(rng):
    """A torus standing on its edge (its hole faces sideways)."""
    R, r = rng.uniform(0.3, 0.38), rng.uniform(0.06, 0.1)
    ring = trimesh.creation.torus(major_radius=R, minor_radius=r, major_sections=64,
                                  minor_sections=24)
    return _on_floor(_turn(ring, rng))


def nut(rng):
    """A hexagonal nut: a six-sided prism with a round hole, lying flat."""
    R, h = rng.uniform(0.3, 0.4), rng.uniform(0.15, 0.25)
    hexagon = trimesh.creation.cylinder(radius=R, height=h, sections=6)
    hole = trimesh.creation.cylinder(radius=rng.uniform(0.4, 0.55) * R, height=2 * h, sections=32)
    mesh = trimesh.boolean.difference([hexagon, hole], engine="manifold")
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return _on_floor(_turn(mesh, rng))


def knot(rng):
    """A (2, 3) torus knot as a tube, tilted."""
    s, r = rng.uniform(0.16, 0.2), rng.uniform(0.05, 0.07)
    t = np.linspace(0, 2 * np.pi, 240, endpoint=False)
    p, q = 2, 3
    pts = np.stack([(2 + np.cos(q * t)) * np.cos(p * t), np.sin(q * t) * 1.2,
                    (2 + np.cos(q * t)) * np.sin(p * t)], 1) * s
    mesh = tube(pts, r)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0.3, 0.8), [1, 0, 0]))
    return _on_floor(_turn(mesh, rng))


def pretzel(rng):
    """A thick plate with two through-holes (genus two), standing at an angle."""
    w, t = rng.uniform(0.7, 0.9), rng.uniform(0.12, 0.18)
    plate = _box([w, 0.45 * w, t], [0, 0, 0])
    holes = [_cylinder(0.12 * w, 3 * t, [sx * 0.22 * w, 0, 0]) for sx in (-1, 1)]
    for h in holes:
        h.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0], [0, 0, 0]))
    mesh = trimesh.boolean.difference([plate, *holes], engine="manifold")
    mesh.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0.4, 0.9), [1, 0, 0]))
    return _on_floor(_turn(mesh, rng))


# -- concave -------------------------------------------------------------------------------

def _vessel(outer_r: float, height: float, wall: float, bottom: float) -> trimesh.Trimesh:
    outer = _cylinder(outer_r, height, [0, height / 2, 0], 48)
    inner = _cylinder(outer_r - wall, height, [0, bottom + height / 2, 0], 48)
    return trimesh.boolean.difference([outer, inner], engine="manifold")


def bowl(rng):
    """A hemispherical bowl, open upward."""
    R, wall = rng.uniform(0.35, 0.45), rng.uniform(0.05, 0.08)
    outer = trimesh.creation.icosphere(subdivisions=4, radius=R)
    inner = trimesh.creation.icosphere(subdivisions=4, radius=R - wall)
    top = _box([3 * R, 2 * R, 3 * R], [0, R, 0])
    mesh = trimesh.boolean.difference([outer, inner, top], engine="manifold")
    return _on_floor(mesh)


def cup(rng):
    """A cylindrical cup, open upward, with a handle."""
    R, h, wall = rng.uniform(0.2, 0.26), rng.uniform(0.45, 0.6), rng.uniform(0.04, 0.06)
    body = _vessel(R, h, wall, 0.06)
    t = np.linspace(-np.pi / 2, np.pi / 2, 24)
    handle = [_rod([R - wall + 0.16 * np.cos(a0) + wall, h / 2 + 0.16 * np.sin(a0), 0],
                   [R - wall + 0.16 * np.cos(a1) + wall, h / 2 + 0.16 * np.sin(a1), 0], 0.025)
              for a0, a1 in zip(t[:-1], t[1:])]
    return _on_floor(_turn(_union([body, *handle]), rng))


def l_shape(rng):
    """An L-shaped block."""
    a, b, t = rng.uniform(0.6, 0.8), rng.uniform(0.5, 0.7), rng.uniform(0.2, 0.3)
    mesh = _union([_box([a, t, t], [a / 2, t / 2, 0]), _box([t, b, t], [t / 2, b / 2, 0])])
    return _on_floor(_turn(mesh, rng))


def box_open(rng):
    """An open-topped box (a tray with high walls)."""
    w, h, wall = rng.uniform(0.55, 0.75), rng.uniform(0.3, 0.4), rng.uniform(0.04, 0.06)
    outer = _box([w, h, 0.8 * w], [0, h / 2, 0])
    inner = _box([w - 2 * wall, h, 0.8 * w - 2 * wall], [0, wall + h / 2, 0])
    return _on_floor(_turn(trimesh.boolean.difference([outer, inner], engine="manifold"), rng))


# -- several objects -----------------------------------------------------------------------

def _apart(meshes: list[trimesh.Trimesh], rng, spread: float) -> trimesh.Trimesh:
    """Place meshes on the floor at distinct spots (no two overlapping), as one mesh."""
    placed, centres = [], []
    for m in meshes:
        m = _on_floor(m)
        r = 0.5 * float(np.max(m.extents[[0, 2]]))
        for _ in range(200):
            c = rng.uniform(-spread, spread, 2)
            if all(np.linalg.norm(c - c2) > r + r2 + 0.05 for c2, r2 in centres):
                break
        centres.append((c, r))
        placed.append(m.apply_translation([c[0], 0, c[1]]))
    return trimesh.util.concatenate(placed)


def cone_and_box(rng):
    """A cone and a box, apart: the cone is the one-light sheet case."""
    cone = trimesh.creation.cone(radius=rng.uniform(0.18, 0.24), height=rng.uniform(0.5, 0.65),
                                 sections=48)
    cone.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    box = _box(rng.uniform(0.2, 0.32, 3), [0, 0, 0])
    return _apart([cone, _turn(box, rng)], rng, 0.35)


def three_objects(rng):
    """A sphere, a cylinder and a box of different sizes."""
    parts = [trimesh.creation.icosphere(subdivisions=3, radius=rng.uniform(0.12, 0.18)),
             _cylinder(rng.uniform(0.08, 0.12), rng.uniform(0.3, 0.5), [0, 0, 0]),
             _turn(_box(rng.uniform(0.12, 0.25, 3), [0, 0, 0]), rng)]
    return _apart(parts, rng, 0.45)


def five_pebbles(rng):
    """Five ellipsoids from small to large."""
    parts = []
    for k in range(5):
        e = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        size = 0.05 + 0.035 * k
        e.apply_scale(size * rng.uniform(0.7, 1.3, 3))
        parts.append(_turn(e, rng))
    return _apart(parts, rng, 0.5)


# -- flat, tall, floating ------------------------------------------------------------------

def plate(rng):
    """A thin square plate lying on the floor."""
    w = rng.uniform(0.5, 0.7)
    return _on_floor(_turn(_box([w, rng.uniform(0.04, 0.06), 0.8 * w], [0, 0, 0]), rng))


def disc(rng):
    """A thin disc lying on the floor."""
    return _on_floor(_cylinder(rng.uniform(0.28, 0.38), rng.uniform(0.04, 0.07), [0, 0, 0], 64))


def pole(rng):
    """A tall thin cylinder on a small base."""
    h, r = rng.uniform(0.8, 1.0), rng.uniform(0.035, 0.05)
    return _on_floor(_union([_cylinder(r, h, [0, h / 2, 0]), _cylinder(3.5 * r, 0.05, [0, 0.025, 0])]))


def tower(rng):
    """A tall thin square tower, slightly tapered by a step."""
    w, h = rng.uniform(0.12, 0.18), rng.uniform(0.8, 1.0)
    mesh = _union([_box([w, 0.6 * h, w], [0, 0.3 * h, 0]),
                   _box([0.65 * w, 0.45 * h, 0.65 * w], [0, 0.75 * h, 0])])
    return _on_floor(_turn(mesh, rng))


def floating_sphere(rng):
    """A sphere floating above the floor (nothing holds it)."""
    r = rng.uniform(0.18, 0.26)
    s = trimesh.creation.icosphere(subdivisions=4, radius=r)
    s.apply_translation([0, r + rng.uniform(0.2, 0.35), 0])
    return s


def floating_box(rng):
    """A tilted box floating above the floor."""
    box = _box(rng.uniform(0.25, 0.4, 3), [0, 0, 0])
    box.apply_transform(trimesh.transformations.rotation_matrix(0.6, [1, 0, 1]))
    box = _on_floor(_turn(box, rng))
    return box.apply_translation([0, rng.uniform(0.2, 0.3), 0])


def cone(rng):
    """A cone standing on its base (the one-light sheet case, alone)."""
    c = trimesh.creation.cone(radius=rng.uniform(0.25, 0.32), height=rng.uniform(0.55, 0.7),
                              sections=48)
    c.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    return _on_floor(c)


def arch(rng):
    """An arch: two pillars under a lintel (a through-hole at the floor)."""
    w, h, t = rng.uniform(0.6, 0.8), rng.uniform(0.45, 0.6), rng.uniform(0.1, 0.14)
    mesh = _union([_box([t, h, t], [-(w - t) / 2, h / 2, 0]), _box([t, h, t], [(w - t) / 2, h / 2, 0]),
                   _box([w, t, t], [0, h + t / 2 - 0.01, 0])])
    return _on_floor(_turn(mesh, rng))


#: Shape name -> (category, builder).
SHAPES: dict[str, tuple[str, Callable[[np.random.Generator], trimesh.Trimesh]]] = {
    "stool": ("thin", stool), "insect": ("thin", insect), "wire_cube": ("thin", wire_cube),
    "table": ("thin", table),
    "flat_ring": ("genus", flat_ring), "standing_ring": ("genus", standing_ring),
    "nut": ("genus", nut), "knot": ("genus", knot), "pretzel": ("genus", pretzel),
    "bowl": ("concave", bowl), "cup": ("concave", cup), "l_shape": ("concave", l_shape),
    "box_open": ("concave", box_open),
    "cone_and_box": ("several", cone_and_box), "three_objects": ("several", three_objects),
    "five_pebbles": ("several", five_pebbles),
    "plate": ("flat", plate), "disc": ("flat", disc),
    "pole": ("tall", pole), "tower": ("tall", tower),
    "floating_sphere": ("floating", floating_sphere), "floating_box": ("floating", floating_box),
    # The cone comes last so that its light is "behind": under the high light its shadow
    # falls entirely under its own base, and its masks would be empty.
    "arch": ("genus", arch), "cone": ("solid", cone),
}
