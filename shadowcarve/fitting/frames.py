"""The training and held-out frames of a dataset at the fit's working resolution."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from skimage.transform import resize

from ..cameras import Intrinsics, pixel_rays
from ..data.dataset import Dataset
from ..errors import DatasetError


@dataclass
class FrameSet:
    """Cameras, lights and masks of a dataset, resampled to the working resolution."""

    intrinsics: Intrinsics
    """Working-resolution intrinsics, shared by every frame."""
    full_size: tuple[int, int]
    """(w, h) of the dataset's masks."""
    cameras: np.ndarray
    """Camera-to-world matrices, shape (n_cameras, 4, 4)."""
    frame_camera: np.ndarray
    """Camera index of each frame, shape (F,)."""
    frame_light: np.ndarray
    """Light index of each frame, shape (F,)."""
    full_masks: np.ndarray
    """Binary masks at the dataset's resolution, bool (F, H, W)."""
    masks: np.ndarray
    """Shadow coverage per working pixel in [0, 1], float32 (F, h, w)."""
    train: np.ndarray
    """Training frames, bool (F,)."""
    heldout: np.ndarray
    """Held-out (evaluation) frames, bool (F,); never also training frames. Frames that
    are neither were left out by ``DataConfig.views``."""
    _rays: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def n_pixels(self) -> int:
        return self.intrinsics.w * self.intrinsics.h

    def rays(self):
        """World rays of every camera's working pixels: origins, directions, float32
        (n_cameras * h * w, 3).

        Computed once (carving, the trainer and the outline evidence all need them); do
        not modify the arrays.
        """
        if self._rays is None:
            # float32, what Dr.Jit and Mitsuba trace them in: half the memory of float64.
            pairs = [pixel_rays(self.intrinsics, c2w) for c2w in self.cameras]
            self._rays = (np.concatenate([p[0] for p in pairs]).astype(np.float32),
                          np.concatenate([p[1] for p in pairs]).astype(np.float32))
        return self._rays

    def coarsened(self, factor: int) -> FrameSet:
        """The same frames with pixels ``factor`` times wider (coverage box-filtered)."""
        if factor <= 1:
            return self
        w = max(1, self.intrinsics.w // factor)
        h = max(1, round(w * self.intrinsics.h / self.intrinsics.w))
        masks = np.stack([downsample(m, (h, w)) for m in self.masks])
        return dataclasses.replace(self, intrinsics=self.intrinsics.scaled(w, h), masks=masks,
                                   _rays=None)

    def targets(self, sigma_px: float) -> np.ndarray:
        """Masks smoothed by a signed distance transform of width ``sigma_px`` working pixels.

        The target is ``1/2 + 1/2 tanh(d / sigma)`` with ``d`` the signed distance to
        the mask's boundary (positive in shadow), computed on the full-resolution
        binary mask and box-filtered to the working resolution; ``sigma_px = 0``
        gives the plain coverage. Returns float32 (F, h, w).
        """
        return self.targets_for([sigma_px])[sigma_px]

    def targets_for(self, sigmas_px) -> dict:
        """:meth:`targets` for several widths at once, ``{sigma_px: (F, h, w)}``: each
        frame's distance transform (the expensive part) is computed once for all."""
        sigmas = sorted({float(s) for s in sigmas_px})
        out = {s: self.masks for s in sigmas if s <= 0}
        smooth_sigmas = [s for s in sigmas if s > 0]
        if not smooth_sigmas:
            return out
        scale = self.full_size[0] / self.intrinsics.w
        for s in smooth_sigmas:
            out[s] = np.empty_like(self.masks)
        for i, mask in enumerate(self.full_masks):
            distance = signed_distance(mask)
            for s in smooth_sigmas:
                smooth = 0.5 + 0.5 * np.tanh(distance / (s * scale))
                out[s][i] = downsample(smooth, self.masks.shape[1:])
        return out


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """Pixel distance to the mask boundary, positive inside (boundary pixels are +-0.5)."""
    if mask.all():
        return np.full(mask.shape, float(max(mask.shape)))
    if not mask.any():
        return np.full(mask.shape, -float(max(mask.shape)))
    inside = ndimage.distance_transform_edt(mask)
    outside = ndimage.distance_transform_edt(~mask)
    return np.where(mask, inside - 0.5, 0.5 - outside)


def downsample(image: np.ndarray, shape) -> np.ndarray:
    """Area-average an image to ``shape`` (exact box filter for integer factors)."""
    h, w = image.shape
    if (h, w) == tuple(shape):
        return image.astype(np.float32)
    if h % shape[0] == 0 and w % shape[1] == 0:
        fy, fx = h // shape[0], w // shape[1]
        return image.reshape(shape[0], fy, shape[1], fx).mean(axis=(1, 3)).astype(np.float32)
    return resize(image.astype(np.float32), shape, order=1, anti_aliasing=True).astype(np.float32)


#: Working widths the automatic image size chooses from.
WIDTH_LADDER = (32, 48, 64, 96, 128, 192, 256)


def thin_fraction(masks: np.ndarray, width: int) -> float:
    """Fraction of the shadow pixels of ``masks`` (bool (F, H, W)) that lie in parts
    narrower than two pixels of an image ``width`` wide: what such a working image erases
    or blurs into its neighbours (a morphological opening with a square of that size)."""
    if not width > 0:
        return 1.0
    f = masks.shape[2] / width
    if not 2 * f < min(masks.shape[1:]):
        return 1.0  # a square wider than the mask: the opening erases every part
    size = max(1, int(round(2 * f)))
    if size <= 1:
        return 0.0
    square = np.ones((size, size), bool)
    lost = sum(int((m & ~ndimage.binary_opening(m, structure=square)).sum()) for m in masks)
    return lost / max(int(masks.sum()), 1)


def compact_masks(masks: np.ndarray, width: float, max_thin: float) -> bool:
    """Whether at most ``max_thin`` of the shadow pixels of ``masks`` (bool (F, H, W); a
    sample of the frames is enough) lie in parts narrower than two pixels of an image
    ``width`` wide: no legs, rods or wires that a coarse image or march loses."""
    return thin_fraction(masks, width) <= max_thin


def centre_depths(frames: FrameSet, lo, hi) -> np.ndarray:
    """Depth of the box ``lo``..``hi``'s centre along each camera's view axis, for the
    cameras it is in front of, shape (n,) with n <= n_cameras."""
    centre = 0.5 * (np.asarray(lo, float) + np.asarray(hi, float))
    # OpenGL cameras look along their -z axis.
    depth = -np.einsum("cj,cj->c", frames.cameras[:, :3, 2], centre - frames.cameras[:, :3, 3])
    return depth[depth > 0]


def voxel_footprint(frames: FrameSet, lo, hi, resolution: int) -> float:
    """Width in pixels of the dataset's masks that one node spacing of a grid of
    ``resolution`` nodes per axis over the box ``lo``..``hi`` covers at the box's centre:
    the median over the cameras in front of it (0 if none is). The spacing is the
    geometric mean of the three axes'."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    spacing = float(np.prod(hi - lo)) ** (1.0 / 3.0) / resolution
    focal = frames.intrinsics.fl_x * frames.full_size[0] / frames.intrinsics.w
    depth = centre_depths(frames, lo, hi)
    return float(np.median(focal * spacing / depth)) if depth.size else 0.0


def pixel_length(frames: FrameSet, lo, hi) -> float:
    """World width of one working pixel at the centre of the box ``lo``..``hi``: the
    median over the cameras in front of it (0 if none is)."""
    depth = centre_depths(frames, lo, hi)
    return float(np.median(depth) / frames.intrinsics.fl_x) if depth.size else 0.0


def mask_sample(masks: np.ndarray) -> np.ndarray:
    """About 24 of the frames' masks, evenly spread: enough to judge their thin parts."""
    return masks[::max(1, len(masks) // 24)]


def working_width(masks: np.ndarray, min_width: int, max_thin: float) -> int:
    """The smallest width of :data:`WIDTH_LADDER` (at least ``min_width``, at most the
    masks' own) at which at most ``max_thin`` of the shadow pixels lie in parts narrower
    than two working pixels; the masks' own width (up to 256) if none is.

    Parameters
    ----------
    masks : numpy.ndarray
        Binary masks, bool (F, H, W); a sample of the frames is enough.
    """
    full = masks.shape[2]
    for width in WIDTH_LADDER:
        if min_width <= width < full and thin_fraction(masks, width) <= max_thin:
            return width
    return min(full, WIDTH_LADDER[-1]) if full > min_width else full


def load_frames(ds: Dataset, image_size: int, holdout_every: int, views: int = 0,
                min_size: int = 64, max_thin: float = 0.25) -> FrameSet:
    """Read every mask of ``ds`` and set up the working resolution and the held-out split.

    ``image_size`` 0 chooses the working width from the masks (:func:`working_width`
    with ``min_size`` and ``max_thin``). ``views > 0`` trains on that many of the
    training cameras, evenly spread in the dataset's order; the held-out frames stay the
    same, so runs with different ``views`` are evaluated on the same frames.
    """
    sizes = {(f.intrinsics.w, f.intrinsics.h) for f in ds.frames}
    if len(sizes) > 1:
        raise DatasetError(f"{ds.root}: frames of different image sizes are not supported yet")
    full = ds.frames[0].intrinsics
    if len({f.intrinsics for f in ds.frames}) > 1:
        raise DatasetError(f"{ds.root}: frames with different intrinsics are not supported yet")
    full_masks = ds.masks()
    if not full_masks.any():
        raise DatasetError(f"{ds.root}: every mask is empty: there is no shadow to fit")
    if image_size <= 0:
        image_size = working_width(mask_sample(full_masks), min_size, max_thin)
    w = min(int(image_size), full.w)
    intr = full.scaled(w, max(1, round(w * full.h / full.w)))
    # Frames of one physical camera share its rays.
    keys = [f.camera_index if f.camera_index is not None else tuple(np.round(f.c2w, 9).ravel())
            for f in ds.frames]
    index = {k: i for i, k in enumerate(dict.fromkeys(keys))}
    frame_camera = np.array([index[k] for k in keys])
    cameras = np.stack([ds.frames[int(np.argmax(frame_camera == i))].c2w for i in range(len(index))])
    masks = np.stack([downsample(m.astype(np.float32), (intr.h, intr.w)) for m in full_masks])
    # Hold out whole cameras; with a single camera, hold out whole lights instead.
    unit = frame_camera if len(cameras) > 1 else np.array([f.light_index for f in ds.frames])
    held = (unit % holdout_every == holdout_every // 2) if holdout_every > 0 \
        else np.zeros(len(unit), bool)
    if held.all():
        held[:] = False
    return FrameSet(intrinsics=intr, full_size=(full.w, full.h), cameras=cameras,
                    frame_camera=frame_camera,
                    frame_light=np.array([f.light_index for f in ds.frames]),
                    full_masks=full_masks, masks=masks,
                    train=~held & chosen_cameras(frame_camera, ~held, views), heldout=held)


def chosen_cameras(frame_camera: np.ndarray, train: np.ndarray, views: int) -> np.ndarray:
    """Frames (bool (F,)) of ``views`` training cameras evenly spread in order; all if 0."""
    cams = np.unique(frame_camera[train])
    if views <= 0 or views >= len(cams):
        return np.ones(len(frame_camera), bool)
    keep = cams[np.unique(np.round(np.linspace(0, len(cams) - 1, views)).astype(int))]
    return np.isin(frame_camera, keep)
