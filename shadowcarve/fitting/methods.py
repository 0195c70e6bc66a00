"""Which method fits a dataset, and, where two apply, which result the data keep.

A density grid (``fit``) can stand an object on legs and let the shadows shape sides no
camera sees; the one camera's depth map (``depth_map``) resolves a surface seen from
above at the masks' own pixel size but is a height field, solid all the way down. For
one camera looking straight down both apply and neither is better on every object
(docs/validation.md, "Seen from above"), so ``method = "auto"`` fits both and keeps the
one whose own prediction of the held-out masks agrees better with them: the masks that
neither fit saw decide, not a rule about the scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DatasetError

#: A camera counts as looking straight down when its axis is within this many degrees of
#: the floor's normal (or, without a floor, of a box axis).
LOOKS_DOWN_DEG = 10.0

#: How the report names each method.
METHOD_NAMES = {"fit": "density fit", "depth_map": "depth map", "carve": "carving"}


def looks_down(c2w: np.ndarray, receivers) -> bool:
    """Whether a camera's axis is within :data:`LOOKS_DOWN_DEG` of the first receiver's
    normal, or without receivers of a coordinate axis."""
    forward = -np.asarray(c2w)[:3, 2]
    forward = forward / np.linalg.norm(forward)
    if receivers:
        normal = np.asarray(receivers[0].normal, np.float64)
        cos = abs(forward @ normal) / np.linalg.norm(normal)
    else:
        cos = np.abs(forward).max()
    return bool(cos >= np.cos(np.radians(LOOKS_DOWN_DEG)))


def candidate_methods(method: str, cameras: np.ndarray, receivers) -> tuple[str, ...]:
    """The methods a fit runs, the one kept on a tie first.

    Parameters
    ----------
    method : str
        ``FitConfig.method``.
    cameras : numpy.ndarray, shape (C, 4, 4)
        The dataset's distinct camera-to-world poses.
    receivers : list of Receiver

    Returns
    -------
    tuple of str
        ``(method,)`` unless ``method`` is ``auto``; then both methods for one camera
        looking straight down (the depth map first for a relief with no floor, which a
        density box has nothing to stand on; the density fit first on a floor), else
        ``("fit",)``.
    """
    if method != "auto":
        if method == "depth_map" and len(cameras) != 1:
            raise DatasetError(f"method 'depth_map' needs one camera; the dataset has "
                               f"{len(cameras)}")
        return (method,)
    if len(cameras) == 1 and looks_down(cameras[0], receivers):
        return ("fit", "depth_map") if receivers else ("depth_map", "fit")
    return ("fit",)


def dataset_cameras(dataset) -> np.ndarray:
    """A dataset's distinct camera poses (C, 4, 4), from its frames."""
    poses = {tuple(np.round(np.asarray(f.c2w), 9).ravel()): f.c2w for f in dataset.frames}
    return np.stack(list(poses.values()))


@dataclass
class Candidate:
    """One method's finished result while ``auto`` weighs two (``pipeline.FitState``'s
    result fields)."""

    method: str
    grid: object
    """The result's DensityGrid."""
    mesh: object
    """Its trimesh.Trimesh."""
    trainer: object = None
    """The density fit's Trainer (None for a depth map)."""
    depth: object = None
    """The DepthMapResult (None for a density fit)."""
    prune: dict = field(default_factory=dict)
    stages_s: list = field(default_factory=list)
    heldout: dict = field(default_factory=dict)
    """``mask_iou`` and ``pixel_error`` of its own prediction of the held-out masks."""

    def view_source(self):
        """What the view metrics score: the depth map itself, or the mesh."""
        return self.depth.z_depth() if self.depth is not None else self.mesh


def kept(candidates: list[Candidate]) -> Candidate:
    """The candidate whose prediction of the held-out masks has the highest IoU; the first
    where none is higher (a tie, or no held-out frames to judge by)."""
    def score(c: Candidate) -> float:
        value = c.heldout.get("mask_iou")
        return -1.0 if value is None else float(value)

    best = candidates[0]
    for c in candidates[1:]:
        if score(c) > score(best):
            best = c
    return best


def choice_record(candidates: list[Candidate], best: Candidate) -> dict:
    """``metrics.json``'s ``method_choice``: what each candidate scored and which was kept."""
    return {"kept": best.method, "rule": "held-out mask IoU of each method's own prediction",
            "candidates": {c.method: {**c.heldout, "stages_s": c.stages_s}
                           for c in candidates}}


def view_sources(state) -> dict:
    """What the view metrics score, by row name, for a ``pipeline.FitState``: the result
    (``fit``; a depth map's own z-depth), each result ``auto`` did not keep, carving and
    the flat floor (None)."""
    rows = {"fit": state.depth.z_depth() if state.depth is not None else state.mesh}
    rows.update({f"{METHOD_NAMES[c.method]} (not kept)": c.view_source() for c in state.others})
    return {**rows, "carve": state.carve_mesh, "flat floor": None}
