"""Tiles drawn partly over shadows: the draws follow the stated mixture and the weights
undo it, so the expected loss is the uniform tiles' one."""

import numpy as np

from shadowcarve.fitting.tiles import TileSampler


def _masks():
    masks = np.zeros((2, 10, 12), np.float32)
    masks[0, 1, 2] = masks[0, 7, 10] = 1.0  # one near a corner: clipped origins
    masks[0, 4:6, 5] = 0.5
    return masks  # frame 1 has no shadow


def _shadow_probabilities(sampler, frame):
    """``sampler.shadow_probability`` at every origin of ``frame``, (ny, nx)."""
    y0, x0 = (a.ravel() for a in np.mgrid[:sampler.ny, :sampler.nx])
    frames = np.full(len(x0), frame)
    return sampler.shadow_probability(frames, x0, y0).reshape(sampler.ny, sampler.nx)


def test_shadow_probability_is_the_whole_frames_product():
    """Summed over a tile's own pixels, it equals the table over every origin at once:
    ay^T @ shadow @ ax / (shadow pixels), the clipped origins at the borders included."""
    masks = _masks()
    sampler = TileSampler(masks, (4, 3), shadow_share=0.5)
    shadow = (masks[0] > 0).astype(np.float64)
    table = sampler.ay.T @ shadow @ sampler.ax / shadow.sum()
    np.testing.assert_allclose(_shadow_probabilities(sampler, 0), table, atol=1e-15)
    assert np.all(_shadow_probabilities(sampler, 1) == 0.0)


def test_draws_follow_the_mixture_and_weights_undo_it():
    sampler = TileSampler(_masks(), (4, 3), shadow_share=0.75)
    rng = np.random.default_rng(0)
    n = 200_000
    x0, y0, weight = sampler.draw(rng, np.zeros(n, int))
    counts = np.zeros((sampler.ny, sampler.nx))
    np.add.at(counts, (y0, x0), 1.0)
    uniform = 1.0 / (sampler.nx * sampler.ny)
    p_shadow = _shadow_probabilities(sampler, 0)
    mix = 0.25 * uniform + 0.75 * p_shadow
    np.testing.assert_allclose(p_shadow.sum(), 1.0)
    np.testing.assert_allclose(counts / n, mix, atol=4e-3)
    # Unbiased: the weighted mean of any function of the origin is its uniform mean.
    g = np.sin(x0 * 1.3) + y0
    grid_y, grid_x = np.mgrid[:sampler.ny, :sampler.nx]
    expected = np.mean(np.sin(grid_x * 1.3) + grid_y)
    assert abs(np.mean(weight * g) - expected) < 0.03 * abs(expected)


def test_frames_without_shadow_and_a_zero_share_stay_uniform():
    rng = np.random.default_rng(1)
    x0, y0, weight = TileSampler(_masks(), (4, 3), 0.75).draw(rng, np.ones(1000, int))
    assert np.all(weight == 1.0)
    sampler = TileSampler(_masks(), (4, 3), 0.0)
    assert sampler.has_shadow is None
    x0, y0, weight = sampler.draw(rng, np.zeros(1000, int))
    assert np.all(weight == 1.0) and x0.max() == sampler.nx - 1 and y0.max() == sampler.ny - 1
