"""Kernels are shared between lights and between NumPy buffers: nothing recompiles.

Dr.Jit compiles a kernel per distinct source. A Python number that reaches a kernel is a
literal in its source, and a NumPy buffer's alignment decides between aligned and
unaligned loads; either makes a new light, a new box or a new batch a new kernel
(shadowcarve.model.jit). Before these were taken out, an 8-light fit compiled 495 kernels
and a 32-light one 1102 on a cold cache (docs/performance.md).
"""

import drjit as dr
import numpy as np

from shadowcarve.elements import Bounds, Light
from shadowcarve.model.grid import DensityGrid
from shadowcarve.model.jit import aligned, float_array
from shadowcarve.model.shadow import ShadowModel

from .test_lightmap import smooth_sigma
from .test_shadow_model import FLOOR, camera_rays

BOUNDS = Bounds((-0.5, 0.0, -0.5), (0.5, 1.0, 0.5))
#: Two point lights above the box at different heights: they see it through the same
#: five cube faces, with different windows, depth ranges and numbers of depth slices.
LIGHTS = [Light(type="point", position=(0.1, 2.0, 0.2)),
          Light(type="point", position=(0.3, 1.4, 0.2))]


def history_of(run) -> list:
    """Dr.Jit's kernel history of ``run()`` alone."""
    dr.sync_thread()
    dr.kernel_history()  # clears it
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        run()
        dr.sync_thread()
        return dr.kernel_history()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)


def compiled_kernels(run) -> int:
    """Kernels that ``run()`` had to compile (not found in Dr.Jit's kernel cache)."""
    history = history_of(run)
    return sum(1 for e in history if "cache_hit" in e and not e["cache_hit"]
               and not e.get("cache_disk", False))


def test_aligned_copies_start_on_the_boundary_and_keep_the_values():
    values = np.arange(1001, dtype=np.float64)[1:] * 0.5  # an odd offset into its buffer
    out = aligned(values, np.float32)
    assert out.ctypes.data % 64 == 0 and out.dtype == np.float32
    assert np.array_equal(out, values.astype(np.float32))


def test_a_second_light_and_a_second_batch_compile_nothing():
    """Predictions and gradients for light 1 reuse light 0's kernels; so does a new batch."""
    import mitsuba as mi

    res = 8
    grid = DensityGrid(BOUNDS, res, DensityGrid(BOUNDS, res).activation
                       .raw_for(smooth_sigma(res)).astype(np.float32))
    model = ShadowModel(LIGHTS, [FLOOR], BOUNDS)
    views = [model.shadow_map(i, grid).views for i in (0, 1)]
    assert [v.forward for v in views[0]] == [v.forward for v in views[1]]
    assert views[0][0].slices != views[1][0].slices
    origin, direction, _, _ = camera_rays(res=16)
    rng = np.random.default_rng(0)

    def step(light: int):
        # A fresh NumPy buffer each time, as a fit's batches are (its alignment varies).
        jitter = float_array(rng.random(16 * 16))
        dr.enable_grad(grid.raw)
        pred = model.predict(grid, grid.sigma(), light, origin, direction, jitter)
        dr.backward(dr.sum(dr.square(pred.shadow - 0.5)))
        dr.eval(dr.grad(grid.raw))
        grid.raw = mi.Float(dr.detach(grid.raw))

    step(0)  # compiles (or loads) the kernels
    assert compiled_kernels(lambda: step(0)) == 0
    assert compiled_kernels(lambda: step(1)) == 0


def launched_kernels(run) -> list:
    """The hashes of the kernels ``run()`` launched, in order."""
    return [e["hash"] for e in history_of(run) if e.get("type") == dr.KernelType.JIT]


def test_a_rebuilt_occupancy_of_another_size_runs_the_same_kernels():
    """A fit rebuilds its occupancy every few dozen steps with a few cells more or less:
    the sparse step's kernels (whose per-thread gradient copies are offset by their
    array's size) must stay the same, not compile anew at each rebuild."""
    import mitsuba as mi

    from shadowcarve.model.occupancy import Occupancy

    res = 24
    z, y, x = np.meshgrid(*(np.arange(res),) * 3, indexing="ij")
    ball = (x - 12) ** 2 + (y - 12) ** 2 + (z - 12) ** 2 <= 40
    grown = ball.copy()
    grown[12, 12, 19] = True  # one node more, next to the ball: 4 cells more
    masks = [ball, grown]
    occupancies = [Occupancy.from_nodes(m) for m in masks]
    assert occupancies[0].slots < occupancies[1].slots
    grid = DensityGrid(BOUNDS, res, DensityGrid(BOUNDS, res).activation
                       .raw_for(np.where(masks[0], 30.0, 1e-6)).astype(np.float32))
    model = ShadowModel(LIGHTS[:1], [FLOOR], BOUNDS)
    origin, direction, _, _ = camera_rays(res=16)

    def step(occupancy):
        dr.enable_grad(grid.raw)
        pred = model.predict(grid, grid.sigma(), 0, origin, direction, 0.5, occupancy)
        dr.backward(dr.sum(dr.square(pred.shadow - 0.5)))
        dr.eval(dr.grad(grid.raw))
        grid.raw = mi.Float(dr.detach(grid.raw))

    first, second = (launched_kernels(lambda o=o: step(o)) for o in occupancies)
    assert first == second
