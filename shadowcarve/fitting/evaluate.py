"""Predicting masks of whole frames, and the evaluation numbers of a grid."""

from __future__ import annotations

import drjit as dr
import numpy as np

from ..cameras import pixel_rays
from ..data.dataset import Dataset
from ..model.grid import DensityGrid
from ..model.jit import point_array, vector_array
from ..model.shadow import ShadowModel
from .metrics import mask_metrics

#: Most camera rays predicted in one call (four 256 x 256 frames): frames lit by the
#: same light share one call, so its light map and node visibility are made once.
MAX_RAYS_PER_CALL = 1 << 18


def _batches(ds: Dataset, indices: list[int]):
    """``indices`` split into runs of frames with one light and at most
    :data:`MAX_RAYS_PER_CALL` pixels together (a larger frame is a run of its own)."""
    by_light: dict[int, list[int]] = {}
    for i in indices:
        by_light.setdefault(ds.frames[i].light_index, []).append(i)
    for light, group in by_light.items():
        batch, n = [], 0
        for i in group:
            size = ds.frames[i].intrinsics.w * ds.frames[i].intrinsics.h
            if batch and n + size > MAX_RAYS_PER_CALL:
                yield light, batch
                batch, n = [], 0
            batch.append(i)
            n += size
        yield light, batch


def predict_frames(model: ShadowModel, grid: DensityGrid, ds: Dataset,
                   indices: list[int]) -> list[np.ndarray]:
    """Predicted shadow probability of dataset frames, each (h, w) at its own resolution.

    Frames lit by the same light are predicted together (every ray is independent
    given the light, so the values are those of predicting each frame alone).
    """

    out: dict[int, np.ndarray] = {}
    with dr.suspend_grad():
        sigma = grid.sigma()
        for light, batch in _batches(ds, indices):
            rays = [pixel_rays(ds.frames[i].intrinsics, ds.frames[i].c2w) for i in batch]
            o, d = (np.concatenate(a).astype(np.float32) for a in zip(*rays))
            pred = model.predict(grid, sigma, light, point_array(o), vector_array(d), 0.5)
            flat, start = np.asarray(pred.shadow), 0
            for i in batch:
                intr = ds.frames[i].intrinsics
                out[i] = flat[start:start + intr.w * intr.h].reshape(intr.h, intr.w)
                start += intr.w * intr.h
    return [out[i] for i in indices]


def predict_frame(model: ShadowModel, grid: DensityGrid, ds: Dataset, i: int) -> np.ndarray:
    """Predicted shadow probability of dataset frame ``i`` at its own resolution, (h, w)."""
    return predict_frames(model, grid, ds, [i])[0]


def heldout_metrics(model: ShadowModel, grid: DensityGrid, ds: Dataset,
                    frames: list[int]) -> dict:
    """Mask IoU and pixel error over the held-out frames, at full resolution."""
    if not frames:
        return {}
    preds = np.stack(predict_frames(model, grid, ds, frames))
    targets = np.stack([ds.mask(i) for i in frames])
    return mask_metrics(preds, targets)
