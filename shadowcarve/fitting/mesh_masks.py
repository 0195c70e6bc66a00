"""Exact shadow masks of a mesh: what the training masks would be if the mesh were the object.

A candidate mesh, the dataset's known receivers and its lights make a small
Mitsuba scene that is ray traced exactly as ``synth`` renders ground truth: one
ray through each pixel centre, then one shadow ray toward the frame's light. A
pixel is in shadow when its ray meets a surface that the light does not reach
(occluded, lit from the other side, or outside a spot light's cone); a ray that
meets nothing is not in shadow. A fit reports the IoU of its mesh's masks with
the held-out masks (``mesh_mask_iou``): how well the mesh itself, not the
density it was cut from, explains shadows it was not fitted to.
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..elements import Light, Receiver
from ..model.jit import bool_array, float_array, point_array, vector_array
from .frames import FrameSet
from .metrics import mesh_shape


def _receiver_shape(rec: Receiver):
    import mitsuba as mi

    # Mitsuba's rectangle spans [-1, 1]^2 of its local xy plane, normal +z.
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = rec.axis_u, rec.axis_v, rec.normal, rec.center
    return mi.load_dict({"type": "rectangle", "to_world": mi.ScalarTransform4f(m.tolist())})


def occluder_scene(mesh: trimesh.Trimesh, receivers: list[Receiver]):
    """A Mitsuba scene of ``mesh`` (if it has faces) and the receivers, for ray casting."""
    import mitsuba as mi

    shapes = {f"receiver_{k}": _receiver_shape(r) for k, r in enumerate(receivers)}
    if len(mesh.faces):
        shapes["mesh"] = mesh_shape(mesh)
    return mi.load_dict({"type": "scene", **shapes})


def shadow_masks(scene, light: Light, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Exact shadow state of each camera ray's first surface under ``light``.

    Parameters
    ----------
    scene : mi.Scene
        The occluders (``occluder_scene``).
    light : Light
    origins, directions : numpy.ndarray, shape (N, 3)

    Returns
    -------
    numpy.ndarray, bool (N,)
    """
    import mitsuba as mi

    if not len(scene.shapes()):
        return np.zeros(len(origins), bool)
    ray = mi.Ray3f(point_array(origins), vector_array(directions))
    si = scene.ray_intersect(ray)
    valid = np.asarray(si.is_valid(), bool)
    points = np.asarray(si.p, np.float64).reshape(3, -1).T
    normals = np.asarray(si.n, np.float64).reshape(3, -1).T
    to_light, dist = light.toward(np.where(valid[:, None], points, 0.0))
    # A surface is lit from the side the viewer is on (two-sided surfaces, as synth does).
    same_side = np.einsum("ij,ij->i", normals, to_light) * \
        np.einsum("ij,ij->i", normals, -directions) > 0
    shadow_ray = si.spawn_ray(vector_array(to_light))
    shadow_ray.maxt = float_array(np.where(np.isfinite(dist), dist * (1 - 1e-4), np.inf))
    occluded = np.asarray(scene.ray_test(shadow_ray, bool_array(valid & same_side)), bool)
    return valid & (~same_side | occluded | ~light.in_cone(to_light))


def frame_masks(mesh: trimesh.Trimesh, frames: FrameSet, chosen, lights: list[Light],
                receivers: list[Receiver]) -> np.ndarray:
    """Exact shadow masks of ``mesh`` for the frames ``chosen``, at the working resolution.

    Returns
    -------
    numpy.ndarray
        bool (len(chosen), h * w).
    """
    chosen = np.asarray(chosen, int)
    origins, directions = frames.rays()
    n = frames.n_pixels
    scene = occluder_scene(mesh, receivers)
    out = np.zeros((len(chosen), n), bool)
    for light in np.unique(frames.frame_light[chosen]):
        rows = np.flatnonzero(frames.frame_light[chosen] == light)
        pix = (frames.frame_camera[chosen[rows]][:, None] * n + np.arange(n)).ravel()
        out[rows] = shadow_masks(scene, lights[light], origins[pix],
                                 directions[pix]).reshape(len(rows), n)
    return out


def mask_iou(meshes, frames: FrameSet, chosen, lights: list[Light],
             receivers: list[Receiver]) -> list[float]:
    """IoU of each mesh's exact shadow masks with the masks of frames ``chosen``
    (working-resolution coverage > 1/2), pooled over the frames.

    Parameters
    ----------
    meshes : sequence of trimesh.Trimesh
    frames : FrameSet
    chosen : sequence of int
        Frame indices (e.g. the held-out frames).

    Returns
    -------
    list of float
        One IoU per mesh; 0 where neither mask has a shadow pixel.
    """
    chosen = np.asarray(chosen, int)
    target = frames.masks[chosen].reshape(len(chosen), -1) > 0.5
    out = []
    for mesh in meshes:
        pred = frame_masks(mesh, frames, chosen, lights, receivers)
        union = np.count_nonzero(pred | target)
        out.append(float(np.count_nonzero(pred & target) / union) if union else 0.0)
    return out
