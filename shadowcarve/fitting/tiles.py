"""Which pixel tiles of the training frames a step fits: uniform, or partly over the shadows.

A small shadow (the rim of a flat object, a thin leg's) lies in few of the uniformly drawn
tiles, so most steps give its voxels no data gradient while the priors act on them every
step; under Adam's per-voxel normalisation that sporadic gradient moves them less than a
steady one of the same mean. Drawing a share of the tiles over shadow pixels, each tile
weighted by (uniform probability / mixture probability), keeps the expected loss the
uniform one and makes the shadow's gradient steadier.
"""

from __future__ import annotations

import numpy as np


def _origin_matrix(n: int, tile: int) -> np.ndarray:
    """(n, n - tile + 1): probability that a tile drawn to hold pixel ``x`` (offset
    uniform in the tile, origin clipped into the image) starts at each origin."""
    out = np.zeros((n, n - tile + 1))
    for x in range(n):
        for a in range(tile):
            out[x, min(max(x - a, 0), n - tile)] += 1.0 / tile
    return out


class TileSampler:
    """Tile origins for frames: uniform, and a share ``shadow_share`` over shadow pixels.

    Parameters
    ----------
    masks : np.ndarray
        Shadow coverage of every frame, (F, h, w); a pixel with coverage > 0 is a shadow
        pixel.
    tile : tuple of int
        (tw, th), the tile's size in pixels.
    shadow_share : float
        Share of tiles drawn over shadow pixels, in [0, 1).
    """

    def __init__(self, masks: np.ndarray, tile: tuple[int, int], shadow_share: float):
        self.tw, self.th = tile
        _, h, w = masks.shape
        self.width, self.nx, self.ny = w, w - self.tw + 1, h - self.th + 1
        self.share = float(shadow_share)
        self.masks = masks  # read, never written: the frame set's own array
        self.pixels: list[np.ndarray] = []
        self.has_shadow: np.ndarray | None = None
        if self.share > 0:
            self.ax, self.ay = _origin_matrix(w, self.tw), _origin_matrix(h, self.th)
            self.pixels = [np.flatnonzero(m > 0) for m in masks]
            self.counts = np.array([len(p) for p in self.pixels])
            self.has_shadow = self.counts > 0

    def shadow_probability(self, frames: np.ndarray, x0: np.ndarray, y0: np.ndarray):
        """Probability that a tile drawn over a shadow pixel of frame ``frames[i]`` starts
        at ``(x0[i], y0[i])``, float (n,); 0 for a frame without shadow.

        Only pixels inside the tile can send their tiles to its origin (clipping moves an
        origin inward, never past the pixel), so the sum runs over the tile's own pixels:
        ``sum_{y,x} shadow[y, x] ay[y, y0] ax[x, x0] / count`` without a table of every
        origin of every frame.
        """
        dy, dx = np.arange(self.th), np.arange(self.tw)
        y = y0[:, None] + dy  # (n, th)
        x = x0[:, None] + dx  # (n, tw)
        shadow = self.masks[frames[:, None, None], y[:, :, None], x[:, None, :]] > 0
        wy = self.ay[y, y0[:, None]]  # (n, th)
        wx = self.ax[x, x0[:, None]]  # (n, tw)
        p = np.einsum("nij,ni,nj->n", shadow, wy, wx)
        return p / np.maximum(self.counts[frames], 1)

    def draw(self, rng: np.random.Generator, frames: np.ndarray):
        """Origins (x0, y0) and weights of one tile per entry of ``frames`` (int (n,))."""
        n = len(frames)
        x0, y0 = rng.integers(0, self.nx, n), rng.integers(0, self.ny, n)
        weight = np.ones(n)
        if self.share <= 0:
            return x0, y0, weight
        over = rng.random(n) < self.share
        for i in np.flatnonzero(over):
            px = self.pixels[frames[i]]
            if len(px):
                p = px[rng.integers(len(px))]
                y, x = divmod(int(p), self.width)
                x0[i] = min(max(x - rng.integers(self.tw), 0), self.nx - 1)
                y0[i] = min(max(y - rng.integers(self.th), 0), self.ny - 1)
        uniform = 1.0 / (self.nx * self.ny)
        mix = (1 - self.share) * uniform + self.share * self.shadow_probability(frames, x0, y0)
        weight = np.where(self.has_shadow[frames], uniform / mix, 1.0)
        return x0, y0, weight
