"""Depth and normal errors seen from a dataset's ground-truth camera (DeepShadow's metrics).

Both depth maps, the truth's and the reconstruction's, are z-depths from the same
camera; both normal maps are computed from them the same way (:func:`normals_from_depth`:
the back-projected points' forward differences along image x and y, crossed, pointing
back at the camera), as DeepShadow's ``train.py`` does for its prediction before its
``norm_diff``. DeepShadow compares that prediction with a rendered normal image instead;
here the truth's normals come from the truth's depth, so the two sides differ only in
the depth they are made from.

Inside the silhouette: ``depth_error`` is the mean absolute z-depth error over the
truth's depth range (its largest minus its smallest value); ``normal_error_deg`` the
mean angle between the normals.
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..cameras import Intrinsics, pixel_rays
from ..data import images
from ..data.dataset import Dataset
from ..model.rays import receiver_distance


def normals_from_depth(z: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Unit camera-space normals of a z-depth map (h, w) -> (h, w, 3), facing the camera."""
    h, w = z.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    points = np.stack([(u - intr.cx) / intr.fl_x * z, -(v - intr.cy) / intr.fl_y * z, -z], -1)
    du = np.diff(points, axis=1, append=points[:, -1:] * 2 - points[:, -2:-1])
    dv = np.diff(points, axis=0, append=points[-1:] * 2 - points[-2:-1])
    n = np.cross(du, dv)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    # Face the camera (+z in camera space: the camera looks down -z).
    return np.where(n[..., 2:3] < 0, -n, n)


def mesh_z_depth(mesh: trimesh.Trimesh | None, ds: Dataset, frame: int) -> np.ndarray:
    """z-depth of the first hit of ``mesh`` or the dataset's receivers (without any, the
    bounds' far plane, :func:`far_plane`) from a frame's camera, (h, w); where nothing is
    hit, the largest depth seen."""
    import mitsuba as mi

    from ..model.jit import point_array, vector_array
    from .metrics import mesh_scene

    intr, c2w = ds.frames[frame].intrinsics, ds.frames[frame].c2w
    origins, directions = pixel_rays(intr, c2w)
    t = receiver_distance(origins, directions, ds.receivers or far_plane(ds, frame))
    if mesh is not None and len(mesh.faces):
        si = mesh_scene(mesh).ray_intersect(mi.Ray3f(point_array(origins),
                                                     vector_array(directions)))
        t_mesh = np.where(np.asarray(si.is_valid()), np.asarray(si.t), np.inf)
        t = np.minimum(t, t_mesh)
    forward = -np.asarray(c2w)[:3, 2]
    z = t * (directions @ forward)
    finite = np.isfinite(z)
    z = np.where(finite, z, z[finite].max() if finite.any() else 0.0)
    return z.reshape(intr.h, intr.w)


def far_plane(ds: Dataset, frame: int) -> list:
    """A plane square to the camera's axis through the bounds' corner farthest along it:
    what an empty box shows (the flat baseline of a relief with no floor)."""
    from ..elements import Receiver

    if ds.bounds is None:
        return []
    c2w = np.asarray(ds.frames[frame].c2w)
    forward, right, up = -c2w[:3, 2], c2w[:3, 0], c2w[:3, 1]
    corners = np.array([[x, y, z] for x in (ds.bounds.lo[0], ds.bounds.hi[0])
                        for y in (ds.bounds.lo[1], ds.bounds.hi[1])
                        for z in (ds.bounds.lo[2], ds.bounds.hi[2])])
    depth = float(((corners - c2w[:3, 3]) @ forward).max())
    size = 100.0 * depth
    return [Receiver("far plane", tuple(c2w[:3, 3] + depth * forward), tuple(size * right),
                     tuple(size * up))]


def view_truth(ds: Dataset, gt_mesh: trimesh.Trimesh | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """The ground-truth z-depth (h, w) and the silhouette (bool (h, w); all True if none):
    the dataset's ``view_ground_truth``, else ``gt_mesh`` seen from frame 0's camera (its
    silhouette: the pixels that see it before a receiver)."""
    gt = ds.view_gt
    if gt is None:
        z = mesh_z_depth(gt_mesh, ds, 0)
        bare = mesh_z_depth(None, ds, 0)
        return z, z < bare - 1e-6 * np.abs(bare).max()
    z = images.read_depth(ds.root / gt["z_depth_path"])
    if "silhouette_path" in gt:
        sil = images.read_gray(ds.root / gt["silhouette_path"]) > 127
    else:
        sil = np.ones(z.shape, bool)
    # Pixels that see no surface are scored nowhere and stand at the farthest surface.
    seen = images.seen_surface(z)
    return np.where(seen, z, z[seen].max() if seen.any() else 0.0), sil & seen


def view_errors(z: np.ndarray, z_gt: np.ndarray, silhouette: np.ndarray,
                intr: Intrinsics) -> dict:
    """``depth_error`` (fraction of the truth's depth range) and ``normal_error_deg``
    inside ``silhouette``."""
    span = float(z_gt.max() - z_gt.min()) or 1.0
    n, n_gt = normals_from_depth(z, intr), normals_from_depth(z_gt, intr)
    angle = np.degrees(np.arccos(np.clip(np.sum(n * n_gt, -1), -1.0, 1.0)))
    return {"depth_error": float(np.mean(np.abs(z - z_gt)[silhouette]) / span),
            "normal_error_deg": float(np.mean(angle[silhouette]))}


def has_view_truth(ds: Dataset, gt_mesh, n_cameras: int) -> bool:
    """Whether the view metrics apply: a ground-truth depth map, or a ground-truth mesh
    and a single camera."""
    return ds.view_gt is not None or (gt_mesh is not None and n_cameras == 1)


def view_metrics(ds: Dataset, meshes: dict, picture=None, gt_mesh=None) -> dict:
    """View errors of each named mesh (None: the receivers alone, the flat-floor
    baseline; an array: a z-depth map from the frame's camera itself), and optionally a
    picture of depths and errors. The truth is :func:`view_truth`'s."""
    z_gt, sil = view_truth(ds, gt_mesh)
    frame = (ds.view_gt or {}).get("camera_frame", 0)
    intr = ds.frames[frame].intrinsics
    depths = {name: mesh if isinstance(mesh, np.ndarray) else mesh_z_depth(mesh, ds, frame)
              for name, mesh in meshes.items()}
    out = {name: view_errors(z, z_gt, sil, intr) for name, z in depths.items()}
    if picture is not None:
        _picture(z_gt, depths, sil, intr, picture)
    return out


def _picture(z_gt, depths: dict, sil, intr, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["truth", *depths]
    fig, axes = plt.subplots(3, len(names), figsize=(2.4 * len(names), 7.2), squeeze=False)
    lo, hi = float(z_gt.min()), float(z_gt.max())
    for c, name in enumerate(names):
        z = z_gt if name == "truth" else depths[name]
        axes[0, c].imshow(z, cmap="viridis_r", vmin=lo, vmax=hi)
        axes[1, c].imshow((normals_from_depth(z, intr) + 1) / 2)
        err = np.abs(z - z_gt) / max(hi - lo, 1e-9) * sil
        axes[2, c].imshow(err, cmap="magma", vmin=0, vmax=0.5)
        axes[0, c].set_title(name, fontsize=9)
        for r in range(3):
            axes[r, c].set_xticks([])
            axes[r, c].set_yticks([])
    for r, label in enumerate(("z-depth", "normals", "|depth error| / range")):
        axes[r, 0].set_ylabel(label, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
