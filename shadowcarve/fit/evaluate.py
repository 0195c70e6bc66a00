"""Predicting masks of whole frames, and the evaluation numbers of a grid."""

from __future__ import annotations

import drjit as dr
import numpy as np

from ..cameras import pixel_rays
from ..data.dataset import Dataset
from ..model.grid import DensityGrid
from ..model.shadow import ShadowModel
from .metrics import mask_metrics


def predict_frame(model: ShadowModel, grid: DensityGrid, ds: Dataset, i: int) -> np.ndarray:
    """Predicted shadow probability of dataset frame ``i`` at its own resolution, (h, w)."""
    import mitsuba as mi

    frame = ds.frames[i]
    o, d = pixel_rays(frame.intrinsics, frame.c2w)
    with dr.suspend_grad():
        pred = model.predict(grid, grid.sigma(), frame.light_index,
                             mi.Point3f(*o.T.astype(np.float32)),
                             mi.Vector3f(*d.T.astype(np.float32)), 0.5)
        return np.asarray(pred.shadow).reshape(frame.intrinsics.h, frame.intrinsics.w)


def heldout_metrics(model: ShadowModel, grid: DensityGrid, ds: Dataset,
                    frames: list[int]) -> dict:
    """Mask IoU and pixel error over the held-out frames, at full resolution."""
    if not frames:
        return {}
    preds = np.stack([predict_frame(model, grid, ds, i) for i in frames])
    targets = np.stack([ds.mask(i) for i in frames])
    return mask_metrics(preds, targets)
