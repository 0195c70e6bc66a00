"""The ragged deep shadow map reads as the dense texture it stands for."""

import drjit as dr
import numpy as np

from shadowcarve.model.ragged import RaggedLayout, lookup


def _ragged(rng, res, stored, block):
    """A random layout over ``res * res`` rays and random stored values."""
    import mitsuba as mi

    n = res * res
    first = rng.integers(0, stored, n)
    stop = np.minimum(first + rng.integers(0, 3 * block, n), stored)
    empty = rng.random(n) < 0.2
    stop[empty] = first[empty]  # rays that meet no occupied cell
    layout = RaggedLayout.from_ranges(mi.UInt32(first.astype(np.uint32)),
                                      mi.UInt32(stop.astype(np.uint32)), stored, block)
    data = mi.Float(rng.random(layout.size).astype(np.float32))
    return layout, data


def test_the_ragged_map_expands_to_zeros_stored_blocks_and_last_values(variant):
    import mitsuba as mi

    rng = np.random.default_rng(0)
    res, stored, block = 5, 24, 8
    first = np.array([0, 3, 9, 23, 0] * 5, np.uint32)
    stop = np.array([0, 12, 10, 24, 24] * 5, np.uint32)
    layout = RaggedLayout.from_ranges(mi.UInt32(first), mi.UInt32(stop), stored, block)
    data = np.asarray(rng.random(layout.size), np.float32)
    dense = np.asarray(layout.dense(mi.Float(data), stored)).reshape(res * res, stored)
    k_first = first.astype(np.int64) // block
    k_stop = np.minimum(-(-stop.astype(np.int64) // block), stored // block)
    k_stop = np.maximum(k_stop, k_first)
    base = np.concatenate([[0], np.cumsum(k_stop - k_first)[:-1]])
    assert layout.blocks == int((k_stop - k_first).sum())
    for ray in range(res * res):
        last = data[layout.blocks * block + ray]
        for j in range(stored):
            k = j // block
            if k < k_first[ray]:
                want = 0.0
            elif k < k_stop[ray]:
                want = data[(base[ray] + k - k_first[ray]) * block + j % block]
            else:
                want = last
            assert dense[ray, j] == want, (ray, j)


def test_the_ragged_lookup_is_the_dense_texture_and_its_gradient(variant):
    """Values and gradients at random points, the map's borders and beyond them."""
    import mitsuba as mi

    rng = np.random.default_rng(1)
    res, stored, block = 6, 32, 8
    layout, data = _ragged(rng, res, stored, block)
    coords = rng.uniform(-0.1, 1.1, (3, 500)).astype(np.float32)
    coords[:, :8] = [[0, 1, 0, 1, 0.5, 0.5, 0, 1]] * 3
    point = mi.Point3f(*(mi.Float(c) for c in coords))
    weights = mi.Float(rng.random(500).astype(np.float32))
    results = []
    for path in ("ragged", "dense"):
        values = mi.Float(np.asarray(data))
        dr.enable_grad(values)
        if path == "ragged":
            got = lookup(layout, values, point, res, stored)
        else:
            tensor = mi.TensorXf(layout.dense(values, stored), shape=(res, res, stored, 1))
            texture = mi.Texture3f(tensor, filter_mode=dr.FilterMode.Linear,
                                   wrap_mode=dr.WrapMode.Clamp)
            got = texture.eval(point)[0]
        dr.backward(dr.sum(got * weights))
        results.append((np.asarray(dr.detach(got)), np.asarray(dr.grad(values))))
    (v_ragged, g_ragged), (v_dense, g_dense) = results
    assert np.ptp(v_dense) > 0.1
    np.testing.assert_allclose(v_ragged, v_dense, atol=1e-6)
    np.testing.assert_allclose(g_ragged, g_dense, atol=1e-5)
