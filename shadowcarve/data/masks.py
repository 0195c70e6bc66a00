"""Shadow masks from photographs, by intensity thresholding.

A pixel is taken for shadow when it is darker than a threshold: by default
Otsu's, computed once over all photos of a capture (one light, one exposure: a
photo in which the shadow is small or hidden still gets a sensible level), or
per photo, or a fixed gray level. Thresholding cannot tell a shadow from a dark surface, so a
dark patch on the object (or the floor) is taken for shadow as well; the seed
notes the same limitation. A clean-up (opening, then closing, with a disk)
removes specks from sensor noise and fills pinholes.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from skimage.filters import threshold_otsu

#: Rec. 709 luma weights of the 8-bit sRGB channels.
LUMA = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Gray levels of an 8-bit RGB image, (h, w, 3) -> float (h, w) in [0, 255]."""
    return np.asarray(rgb, float)[..., :3] @ LUMA


def disk(radius: int) -> np.ndarray:
    """Boolean disk structuring element, shape (2r + 1, 2r + 1)."""
    y, x = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    return x * x + y * y <= radius * radius


def linear(gray: np.ndarray) -> np.ndarray:
    """sRGB-encoded levels (0-255) to linear intensity in [0, 1]."""
    x = np.asarray(gray, float) / 255.0
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def encode(lin: np.ndarray) -> np.ndarray:
    """Linear intensity to sRGB-encoded levels (0-255), clipped."""
    x = np.clip(lin, 0.0, 1.0)
    return 255.0 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def normalised_gray(rgb: np.ndarray, irradiance: np.ndarray | None = None) -> np.ndarray:
    """Gray levels (0-255) of a photo, divided by the light's fall-off where known.

    Parameters
    ----------
    rgb : numpy.ndarray, uint8, shape (h, w, 3)
    irradiance : numpy.ndarray, shape (h, w), optional
        Relative irradiance the light would give each pixel's floor point (cos / r^2,
        NaN where the pixel sees no floor). The photo is divided by it, relative to
        its median (in linear intensity), so that the light's fall-off across the
        floor is not taken for shadow.

    Returns
    -------
    numpy.ndarray, float, shape (h, w)
    """
    gray = luminance(rgb)
    if irradiance is None or not np.isfinite(irradiance).any():
        return gray
    ratio = irradiance / np.nanmedian(irradiance)
    # Pixels without a floor point keep their level; the ratio is bounded so that
    # grazing, far floor (irradiance near 0) cannot blow up noise.
    ratio = np.clip(np.nan_to_num(ratio, nan=1.0), 0.05, 20.0)
    return encode(linear(gray) / ratio)


def otsu_level(histogram: np.ndarray) -> float:
    """Otsu's threshold of a 256-bin histogram of gray levels 0-255."""
    if np.count_nonzero(histogram) < 2:
        return np.inf
    return float(threshold_otsu(hist=(histogram, np.arange(256) + 0.5)))


def gray_histogram(gray: np.ndarray) -> np.ndarray:
    """Counts of gray levels in 256 unit bins over [0, 256)."""
    return np.histogram(gray, bins=256, range=(0.0, 256.0))[0]


def shadow_mask(gray: np.ndarray, level: float, clean_px: int = 1) -> np.ndarray:
    """Pixels darker than ``level``, cleaned up.

    Parameters
    ----------
    gray : numpy.ndarray, shape (h, w)
        Gray levels 0-255 (:func:`normalised_gray`).
    level : float
        Threshold: a pixel below it is shadow.
    clean_px : int
        Radius in pixels of the opening and closing; 0 keeps the raw threshold.

    Returns
    -------
    numpy.ndarray, bool, shape (h, w)
    """
    mask = gray < level
    if clean_px > 0:
        r = int(clean_px)
        # Pad by replication: a shadow that runs off the image keeps its edge.
        padded = np.pad(mask, 2 * r, mode="edge")
        padded = ndimage.binary_closing(ndimage.binary_opening(padded, disk(r)), disk(r))
        mask = padded[2 * r:-2 * r, 2 * r:-2 * r]
    return mask
