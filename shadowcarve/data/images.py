"""Reading and writing the dataset's images: 8-bit PNG masks and RGB, float32 EXR depth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from ..files import atomically

#: Single channel name of depth EXRs (read by OpenEXR, OpenCV and Mitsuba as gray).
DEPTH_CHANNEL = "Y"


def write_mask(path: Path, mask: np.ndarray) -> None:
    """Write a boolean mask, shape (h, w), as an 8-bit PNG (255 = True)."""
    img = Image.fromarray(np.where(mask, 255, 0).astype(np.uint8), mode="L")
    atomically(Path(path), lambda p: img.save(p, format="PNG"))


def read_gray(path: Path) -> np.ndarray:
    """Read a PNG as uint8, shape (h, w); RGB(A) images are reduced to their first channel,
    1-bit images read 0 or 255 and 16-bit ones are scaled to 8 bits (so that a threshold
    at the middle grey means the same for all)."""
    with Image.open(path) as img:
        # A palette image's values are indices into its palette: read its grey levels.
        arr = np.asarray(img.convert("RGBA") if img.mode in ("P", "PA") else img)
    arr = arr if arr.ndim == 2 else arr[..., 0]
    if arr.dtype == bool:
        return np.where(arr, 255, 0).astype(np.uint8)
    if arr.dtype != np.uint8:
        # PIL reads 16-bit PNGs as uint16 or int32 ("I;16", "I"); 8-bit values in an int
        # array keep their scale.
        top = 65535 if arr.dtype == np.uint16 or arr.max(initial=0) > 255 else 255
        return np.round(np.clip(arr, 0, top) * (255.0 / top)).astype(np.uint8)
    return arr


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """Linear RGB in [0, inf) to 8-bit sRGB, same shape, dtype uint8."""
    x = np.clip(linear, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


def write_rgb(path: Path, linear_rgb: np.ndarray, noise: float = 0.0, seed=0) -> None:
    """Write linear RGB, shape (h, w, 3), as an 8-bit sRGB PNG.

    ``noise > 0`` adds Gaussian sensor noise of that standard deviation (a fraction
    of full scale) to the encoded values, from a generator seeded with ``seed``.
    """
    encoded = srgb_encode(linear_rgb)
    if noise > 0:
        rng = np.random.default_rng(seed)
        noisy = encoded + rng.normal(0.0, noise * 255.0, encoded.shape)
        encoded = np.clip(np.round(noisy), 0, 255).astype(np.uint8)
    img = Image.fromarray(encoded, mode="RGB")
    atomically(Path(path), lambda p: img.save(p, format="PNG"))


def read_rgb(path: Path) -> np.ndarray:
    """Read an image as uint8 RGB, shape (h, w, 3)."""
    with Image.open(path) as img:
        return np.asarray(img.convert("RGB"))


#: A z-depth this many times the median or more, or one that is not finite, is a pixel
#: that sees no surface (renderers write 1e10 or a half float's largest value there).
BACKGROUND_FACTOR = 100.0


def seen_surface(z: np.ndarray) -> np.ndarray:
    """The pixels of a z-depth map that see a surface (bool, same shape): finite, in front
    of the camera (renderers write 0 as well as huge values where a ray meets nothing)
    and below ``BACKGROUND_FACTOR`` times the median of the others."""
    ahead = np.isfinite(z) & (z > 0)
    if not ahead.any():
        return ahead
    return ahead & (z < BACKGROUND_FACTOR * float(np.median(z[ahead])))


def write_depth(path: Path, depth: np.ndarray) -> None:
    """Write a depth map, shape (h, w), as a single-channel float32 EXR (ZIP)."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    data = np.ascontiguousarray(depth, dtype=np.float32)

    def write(tmp):
        with OpenEXR.File(header, {DEPTH_CHANNEL: data}) as f:
            f.write(tmp)

    atomically(Path(path), write)


def read_depth(path: Path) -> np.ndarray:
    """Read a depth EXR written by :func:`write_depth`, shape (h, w), float32."""
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        channels = f.channels()
        name = DEPTH_CHANNEL if DEPTH_CHANNEL in channels else next(iter(channels))
        return np.asarray(channels[name].pixels, dtype=np.float32)


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG or EXR without decoding all of it."""
    path = Path(path)
    if path.suffix.lower() == ".exr":
        h, w = read_depth(path).shape
        return w, h
    with Image.open(path) as img:
        return img.size
