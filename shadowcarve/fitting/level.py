"""Silhouettes of level sets against the density's own: a study of the mesh's level.

The fit matches shadow masks through the forward model, whose camera rays call
a pixel "object" where the density's opacity ``1 - T`` passes 1/2. A grazing ray
crosses many voxels of a surface's density ramp, so that outline can lie outside
the level set ``sigma h = ln 2`` (measured with the grid marched as it is: the
ln 2 mesh's silhouettes were 6-8 % smaller than the density's own). These
functions compare a level set's ray-traced silhouettes with the opacity silhouettes of
the field the forward model marches, seen from a fixed set of training cameras
(``scripts/mesh_levels.py`` uses them to study the level; the fit itself cuts at the
fixed ``mesh.surface_optical_depth``).
"""

from __future__ import annotations

import drjit as dr
import numpy as np

from ..cameras import pixel_rays
from ..model.grid import DensityGrid
from ..model.jit import point_array, vector_array
from ..model.shadow import ShadowModel
from .frames import FrameSet
from .mesh import density_level, extract
from .metrics import mesh_scene

#: Training cameras the silhouettes are compared from (evenly spread).
SILHOUETTE_CAMERAS = 12


def camera_rays(frames: FrameSet, count: int = SILHOUETTE_CAMERAS):
    """Rays of ``count`` evenly spread training cameras at the working resolution.

    Returns
    -------
    origins, directions : numpy.ndarray, shape (count * h * w, 3)
    """
    cams = np.unique(frames.frame_camera[frames.train])
    cams = cams[np.unique(np.linspace(0, len(cams) - 1, count).round().astype(int))]
    rays = [pixel_rays(frames.intrinsics, frames.cameras[c]) for c in cams]
    return (np.concatenate([r[0] for r in rays]), np.concatenate([r[1] for r in rays]))


def silhouettes(model: ShadowModel, view: DensityGrid, meshes, origins, directions):
    """The opacity > 1/2 silhouette of ``view`` (the field ``model`` marches) and each
    mesh's ray-traced silhouette, for the given rays.

    Returns
    -------
    seen : numpy.ndarray, bool (N,)
    hits : list of numpy.ndarray, bool (N,), one per mesh (all False for an empty mesh)
    """
    import mitsuba as mi

    o, d = point_array(origins), vector_array(directions)
    with dr.suspend_grad():
        seen = np.asarray(model.predict(view, view.sigma(), 0, o, d, 0.5).opacity) > 0.5
    hits = [np.asarray(mesh_scene(m).ray_intersect(mi.Ray3f(o, d)).is_valid())
            if len(m.faces) else np.zeros(len(origins), bool) for m in meshes]
    return seen, hits


def silhouette_agreement(model: ShadowModel, view: DensityGrid, surface: DensityGrid,
                         voxel_size: float, origins, directions, optical_depths) -> list[float]:
    """IoU of each level's mesh silhouette with the opacity > 1/2 silhouette of ``view``,
    the field ``model`` marches. The meshes are cut from ``surface``'s nodes at the levels
    ``sigma * voxel_size = tau`` (``voxel_size``: the fit's grid's)."""
    sigma = surface.sigma_numpy()
    meshes = [extract(sigma, surface.bounds, density_level(voxel_size, tau))
              for tau in optical_depths]
    seen, hits = silhouettes(model, view, meshes, origins, directions)
    out = []
    for hit in hits:
        union = np.count_nonzero(hit | seen)
        out.append(np.count_nonzero(hit & seen) / union if union else 0.0)
    return out
