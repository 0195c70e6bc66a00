"""Tiles drawn partly over shadows: the draws follow the stated mixture and the weights
undo it, so the expected loss is the uniform tiles' one."""

import numpy as np

from shadowcarve.fitting.tiles import TileSampler


def _masks():
    masks = np.zeros((2, 10, 12), np.float32)
    masks[0, 1, 2] = masks[0, 7, 10] = 1.0  # one near a corner: clipped origins
    masks[0, 4:6, 5] = 0.5
    return masks  # frame 1 has no shadow


def test_draws_follow_the_mixture_and_weights_undo_it():
    sampler = TileSampler(_masks(), (4, 3), shadow_share=0.75)
    rng = np.random.default_rng(0)
    n = 200_000
    x0, y0, weight = sampler.draw(rng, np.zeros(n, int))
    counts = np.zeros((sampler.ny, sampler.nx))
    np.add.at(counts, (y0, x0), 1.0)
    uniform = 1.0 / (sampler.nx * sampler.ny)
    mix = 0.25 * uniform + 0.75 * sampler.p_shadow[0]
    np.testing.assert_allclose(sampler.p_shadow[0].sum(), 1.0)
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
    assert sampler.p_shadow is None
    x0, y0, weight = sampler.draw(rng, np.zeros(1000, int))
    assert np.all(weight == 1.0) and x0.max() == sampler.nx - 1 and y0.max() == sampler.ny - 1
