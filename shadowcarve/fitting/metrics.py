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


def lattice(gt: trimesh.Trimesh, n: int = IOU_LATTICE) -> np.ndarray:
    """Regular lattice over the ground truth's box grown by 10 %, shape (n^3, 3)."""
    lo, hi = gt.bounds
    pad = 0.1 * (hi - lo)
    axes = [np.linspace(lo[i] - pad[i], hi[i] + pad[i], n) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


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

    def __init__(self, mesh: trimesh.Trimesh, seed: int = 0):
        self.mesh = mesh
        self.points = lattice(mesh)
        self.inside = inside_mesh(mesh, self.points)
        self.diagonal = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
        self.samples = trimesh.sample.sample_surface(mesh, SURFACE_SAMPLES,
                                                     seed=np.random.default_rng(seed))[0]
        self.tree = cKDTree(self.samples)


def geometry(mesh: trimesh.Trimesh, gt: GroundTruth, seed: int = 1) -> GeometryMetrics:
    """IoU, Chamfer and F-score of ``mesh`` against ``gt``."""
    ours = inside_mesh(mesh, gt.points)
    union = np.count_nonzero(ours | gt.inside)
    iou = np.count_nonzero(ours & gt.inside) / union if union else 0.0
    if len(mesh.faces) == 0:
        return GeometryMetrics(iou=float(iou), chamfer=float("inf"), fscore=0.0)
    a = trimesh.sample.sample_surface(mesh, SURFACE_SAMPLES, seed=np.random.default_rng(seed))[0]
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
