"""Honest numbers: held-out mask agreement, and geometry against a ground-truth mesh.

Volumetric IoU is measured on a regular lattice of points over the ground truth's
bounding box (grown by 10 %); a point is inside a mesh when a ray from it crosses
the mesh an odd number of times (Mitsuba's ray tracer does the counting), so the
fit and the carving baseline are measured the same way, through their meshes.
Chamfer distance is the mean of the two directed mean nearest-neighbour distances
between surface samples, divided by the ground truth's bounding-box diagonal;
the F-score uses a threshold of 1 % of that diagonal.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..model.jit import float_array, point_array, uint_array, vector3

#: Lattice points per axis for volumetric IoU.
IOU_LATTICE = 96
#: Surface samples per mesh for Chamfer distance and F-score.
SURFACE_SAMPLES = 100_000
#: F-score threshold as a fraction of the ground truth's bounding-box diagonal.
FSCORE_THRESHOLD = 0.01


def mesh_shape(mesh: trimesh.Trimesh):
    """``mesh`` as a Mitsuba shape (``mi.Mesh``)."""
    import mitsuba as mi

    shape = mi.Mesh("m", len(mesh.vertices), len(mesh.faces))
    params = mi.traverse(shape)
    params["vertex_positions"] = float_array(mesh.vertices)
    params["faces"] = uint_array(mesh.faces)
    params.update()
    return shape


def mesh_scene(mesh: trimesh.Trimesh):
    """A Mitsuba scene holding just ``mesh`` (for ray casting)."""
    import mitsuba as mi

    return mi.load_dict({"type": "scene", "mesh": mesh_shape(mesh)})


def inside_mesh(mesh: trimesh.Trimesh, points: np.ndarray, max_crossings: int = 64) -> np.ndarray:
    """Whether each point is inside a closed mesh (ray-crossing parity), bool (N,)."""
    import mitsuba as mi

    if len(mesh.faces) == 0:
        return np.zeros(len(points), bool)
    scene = mesh_scene(mesh)
    # An irrational-ish direction avoids rays running exactly along edges or faces.
    direction = np.array([0.5773, 0.5774, 0.5773])
    direction /= np.linalg.norm(direction)
    ray = mi.Ray3f(point_array(points), vector3(direction))
    count = dr.zeros(mi.UInt32, len(points))
    active = dr.full(mi.Bool, True, len(points))
    for _ in range(max_crossings):
        si = scene.ray_intersect(ray, active)
        active &= si.is_valid()
        count += dr.select(active, 1, 0)
        ray = si.spawn_ray(ray.d)
        if dr.none(active):
            break
    return (np.asarray(count) % 2) == 1


def lattice_axes(gt: trimesh.Trimesh, n: int = IOU_LATTICE) -> list[np.ndarray]:
    """The x, y and z coordinates of a regular lattice over the ground truth's box grown by
    10 %, ``n`` each."""
    lo, hi = gt.bounds
    pad = 0.1 * (hi - lo)
    return [np.linspace(lo[i] - pad[i], hi[i] + pad[i], n) for i in range(3)]


def lattice(gt: trimesh.Trimesh, n: int = IOU_LATTICE) -> np.ndarray:
    """The lattice of :func:`lattice_axes` as points, shape (n^3, 3), x slowest."""
    return np.stack(np.meshgrid(*lattice_axes(gt, n), indexing="ij"), -1).reshape(-1, 3)


def inside_lattice(mesh: trimesh.Trimesh, axes: list[np.ndarray],
                   max_crossings: int = 64) -> np.ndarray:
    """:func:`inside_mesh` for every point of a regular lattice, one ray per lattice line.

    A ray along +x through each (y, z) line of the lattice records where it crosses the
    mesh; a point is inside when an odd number of crossings lie before it. The lines are
    moved off the lattice by a thousandth of a spacing in y and z so that no ray runs
    exactly along an axis-aligned face or edge. Returns bool (nx * ny * nz,), in the order
    of :func:`lattice` (x slowest).
    """
    import mitsuba as mi

    x, y, z = (np.asarray(a, np.float64) for a in axes)
    if len(mesh.faces) == 0:
        return np.zeros(len(x) * len(y) * len(z), bool)
    step = [float(a[1] - a[0]) if len(a) > 1 else 1.0 for a in (y, z)]
    yy, zz = np.meshgrid(y + 1.0e-3 * np.sqrt(2.0) * step[0],
                         z + 1.0e-3 * np.sqrt(3.0) * step[1], indexing="ij")
    start = min(x[0], mesh.bounds[0][0]) - 1.0
    origins = np.stack([np.full(yy.size, start), yy.ravel(), zz.ravel()], -1)
    scene = mesh_scene(mesh)
    ray = mi.Ray3f(point_array(origins), vector3(np.array([1.0, 0.0, 0.0])))
    active = dr.full(mi.Bool, True, len(origins))
    hits = []
    for _ in range(max_crossings):
        si = scene.ray_intersect(ray, active)
        active &= si.is_valid()
        hits.append(np.where(np.asarray(active), np.asarray(si.p.x, np.float64), np.inf))
        ray = si.spawn_ray(ray.d)
        if dr.none(active):
            break
    crossings = np.stack(hits, -1)  # (lines, crossings), inf after a line's last one
    before = (crossings[:, None, :] < x[None, :, None]).sum(-1)  # (lines, nx)
    inside = before % 2 == 1
    # A line through a closed surface crosses it an even number of times; an odd count
    # means a crossing was missed (two sheets closer than the ray offset, a fold), which
    # would flip every point after it: those lines' points get a ray each instead.
    odd = np.flatnonzero(np.isfinite(crossings).sum(-1) % 2 == 1)
    if len(odd):
        points = np.stack([np.repeat(x[None, :], len(odd), 0),
                           np.repeat(yy.ravel()[odd, None], len(x), 1),
                           np.repeat(zz.ravel()[odd, None], len(x), 1)], -1).reshape(-1, 3)
        inside[odd] = inside_mesh(mesh, points, max_crossings).reshape(len(odd), len(x))
    inside = inside.reshape(len(y), len(z), len(x))
    return np.ascontiguousarray(inside.transpose(2, 0, 1)).ravel()


def voxel_fraction(mesh: trimesh.Trimesh, bounds, res: int, sub: int = 3) -> np.ndarray:
    """The share of each voxel of a ``res``^3 grid over ``bounds`` that lies inside
    ``mesh`` (``sub``^3 samples per voxel), float64 (res, res, res), [z, y, x]: a node grid
    as ``fitting.mesh.extract`` and ``DensityGrid`` read it (voxel centres at nodes)."""
    lo, hi = np.asarray(bounds.lo, float), np.asarray(bounds.hi, float)
    n = res * sub
    axes = [lo[i] + (np.arange(n) + 0.5) / n * (hi[i] - lo[i]) for i in range(3)]
    inside = inside_lattice(mesh, axes).reshape(n, n, n).transpose(2, 1, 0)
    return inside.reshape(res, sub, res, sub, res, sub).mean(axis=(1, 3, 5))


@dataclass(frozen=True)
class GeometryMetrics:
    """Geometry of a mesh against the ground truth."""

    iou: float
    """Volumetric intersection over union."""
    chamfer: float
    """Symmetric mean nearest-neighbour distance / ground-truth diagonal."""
    fscore: float
    """F-score at 1 % of the ground-truth diagonal."""

    def to_json(self) -> dict:
        return {"volumetric_iou": self.iou, "chamfer": self.chamfer, "fscore": self.fscore}


class GroundTruth:
    """A ground-truth mesh with what every evaluation against it reuses.

    The lattice's inside test, the surface samples and their k-d tree are computed
    once (the anytime evaluation measures a fit many times against one ground truth).
    """

    def __init__(self, mesh: trimesh.Trimesh, seed: int = 0, samples: int = SURFACE_SAMPLES,
                 lattice_n: int = IOU_LATTICE):
        self.mesh = mesh
        self.axes = lattice_axes(mesh, lattice_n)
        self.inside = inside_lattice(mesh, self.axes)
        self.diagonal = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
        self.n_samples = int(samples)
        self.samples = trimesh.sample.sample_surface(mesh, self.n_samples,
                                                     seed=np.random.default_rng(seed))[0]
        self.tree = cKDTree(self.samples)

    @property
    def points(self) -> np.ndarray:
        """The lattice as points, (n^3, 3), in the order of ``inside``."""
        return np.stack(np.meshgrid(*self.axes, indexing="ij"), -1).reshape(-1, 3)


def geometry(mesh: trimesh.Trimesh, gt: GroundTruth, seed: int = 1) -> GeometryMetrics:
    """IoU, Chamfer and F-score of ``mesh`` against ``gt``."""
    ours = inside_lattice(mesh, gt.axes)
    union = np.count_nonzero(ours | gt.inside)
    iou = np.count_nonzero(ours & gt.inside) / union if union else 0.0
    if len(mesh.faces) == 0:
        return GeometryMetrics(iou=float(iou), chamfer=float("inf"), fscore=0.0)
    a = trimesh.sample.sample_surface(mesh, gt.n_samples, seed=np.random.default_rng(seed))[0]
    # Queries far from the sampled surface prune badly; both cores help.
    d_ab = gt.tree.query(a, workers=-1)[0]
    d_ba = cKDTree(a).query(gt.samples, workers=-1)[0]
    chamfer = 0.5 * (d_ab.mean() + d_ba.mean()) / gt.diagonal
    tau = FSCORE_THRESHOLD * gt.diagonal
    precision, recall = np.mean(d_ab < tau), np.mean(d_ba < tau)
    fscore = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return GeometryMetrics(iou=float(iou), chamfer=float(chamfer), fscore=float(fscore))


def mask_metrics(pred: np.ndarray, target: np.ndarray) -> dict:
    """Shadow-mask IoU and pixel error of predicted probabilities against binary masks."""
    p = pred > 0.5
    union = np.count_nonzero(p | target)
    return {"mask_iou": float(np.count_nonzero(p & target) / union) if union else 1.0,
            "pixel_error": float(np.mean(p != target))}
