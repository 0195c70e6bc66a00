"""Meshes from grids by marching cubes (scikit-image), in world coordinates.

The density level is fixed by a rule, never picked per object: the surface is
where one voxel length of density has a fixed optical depth,
``sigma * h = SURFACE_OPTICAL_DEPTH`` with ``h`` the fit's voxel size. Carved hulls (occupancy
0/1) are cut at 0.5. Either mesh can then be smoothed by Taubin's filter, which takes
out the terracing of a cut through voxels without shrinking the shape.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy import ndimage
from skimage.measure import marching_cubes

from ..elements import Bounds

#: Optical depth of one voxel at the surface where the mesh is cut by default (one
#: voxel length absorbs 7 % of the light): the best mean volumetric IoU of the candidates
#: 0.05, 0.07, 0.1 and 0.15 over the bundled scenes (docs/fit.md, step 7).
SURFACE_OPTICAL_DEPTH = 0.07

#: Taubin's filter (1995): a shrinking Laplacian step of ``LAMBDA`` and an inflating one of
#: ``MU`` per pair, so that smoothing leaves the volume about where it was. Its pass-band,
#: 1/LAMBDA - 1/MU = 0.11, is just above the 0.01-0.1 the paper suggests; these values
#: were not tuned (only the number of pairs was, docs/fit.md step 7).
TAUBIN_LAMBDA, TAUBIN_MU = 0.5, 0.53

#: One voxel length absorbs half the light: the ``silhouette`` rule's reference level.
HALF_ABSORBING = float(np.log(2.0))


def density_level(voxel_size: float, optical_depth: float = SURFACE_OPTICAL_DEPTH) -> float:
    """Extinction at the surface for a grid with this voxel size (``sigma h = optical_depth``)."""
    return optical_depth / voxel_size


def fill_cavities(volume: np.ndarray, level: float) -> np.ndarray:
    """``volume`` with enclosed regions below ``level`` raised to just above it.

    No shadow can see inside a closed surface, so a cavity there is an artefact
    (of the sparsity prior, or of a start from empty space), not evidence.
    """
    solid = volume >= level
    filled = ndimage.binary_fill_holes(solid)
    out = volume.copy()
    out[filled & ~solid] = 2.0 * level
    return out


def taubin_smooth(mesh: trimesh.Trimesh, pairs: int) -> trimesh.Trimesh:
    """``mesh`` after ``pairs`` Taubin steps (a shrinking and an inflating Laplacian step each).

    A copy; the input is left as it is. Topology does not change, only vertex positions.
    """
    out = mesh.copy()
    if pairs > 0 and len(out.faces):
        # trimesh alternates the two steps per iteration, so an odd count would end on a
        # shrinking step; whole pairs keep the volume.
        trimesh.smoothing.filter_taubin(out, lamb=TAUBIN_LAMBDA, nu=TAUBIN_MU,
                                        iterations=2 * pairs)
    return out


def extract(volume: np.ndarray, bounds: Bounds, level: float,
            fill: bool = True, smooth_pairs: int = 0) -> trimesh.Trimesh:
    """Marching cubes of a node grid ([z, y, x], texel centres) at ``level``, world coordinates.

    The volume is padded with one layer below the level so the surface closes at
    the box's faces; with ``fill``, enclosed cavities are filled first; with
    ``smooth_pairs`` > 0 the mesh is then smoothed (``taubin_smooth``). An empty
    result is an empty mesh, not an error.
    """
    if fill:
        volume = fill_cavities(volume, level)
    res = np.asarray(volume.shape)
    padded = np.pad(volume.astype(np.float32), 1, mode="constant",
                    constant_values=min(float(volume.min()), level) - 1.0)
    if padded.max() <= level:
        return trimesh.Trimesh()
    verts, faces, _, _ = marching_cubes(padded, level=level)
    # Padded index i (z, y, x) is node i - 1, at unit coordinate (i - 1 + 0.5) / res.
    lo, ext = np.asarray(bounds.lo), np.asarray(bounds.hi) - np.asarray(bounds.lo)
    zyx = (verts - 0.5) / res
    world = lo + zyx[:, ::-1] * ext
    # marching_cubes orients faces for increasing values; our inside has higher values.
    mesh = trimesh.Trimesh(world, faces[:, ::-1], process=True)
    if mesh.volume < 0:
        mesh.invert()
    return taubin_smooth(mesh, smooth_pairs) if smooth_pairs else mesh
