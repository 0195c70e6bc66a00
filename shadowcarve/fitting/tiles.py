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
        self.pixels: list[np.ndarray] = []
        self.has_shadow: np.ndarray | None = None
        self.p_shadow: np.ndarray | None = None
        if self.share > 0:
            ax, ay = _origin_matrix(w, self.tw), _origin_matrix(h, self.th)
            shadow = masks > 0
            counts = shadow.reshape(len(masks), -1).sum(1)
            self.has_shadow = counts > 0
            self.pixels = [np.flatnonzero(m) for m in shadow]
            # Two products, not one three-operand einsum (which loops over all five axes).
            self.p_shadow = ay.T @ shadow.astype(np.float64) @ ax
            self.p_shadow /= np.maximum(counts, 1)[:, None, None]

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
        mix = (1 - self.share) * uniform + self.share * self.p_shadow[frames, y0, x0]
        weight = np.where(self.has_shadow[frames], uniform / mix, 1.0)
        return x0, y0, weight
