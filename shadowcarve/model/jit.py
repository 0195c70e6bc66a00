"""Small helpers for building Dr.Jit values from NumPy data.

Two things make the same computation compile to a new kernel when they change, and
both are avoided here so that kernels are reused from step to step, from light to
light and from run to run (Dr.Jit's kernel cache, ``~/.drjit``, keys on the source):

- **Python numbers are kernel literals.** ``point3``/``vector3`` make opaque values
  (loaded from memory), so a light's position or a box's corner is not in the source.
- **Some array sizes are in the source.** A scatter-add into per-thread copies
  (``ReduceMode.Expand``, which Dr.Jit's AD also picks for the adjoint of a gather from
  a small array) offsets each thread's copy by the array's size, a literal. Arrays whose
  size follows the data (the sparse path's packed cells, its ragged light maps) are
  allocated at :func:`padded_size`, so that an occupancy rebuilt during a fit mostly
  lands on a size it already compiled for.
- **NumPy memory is used in place, and its alignment is in the source.** Dr.Jit maps
  a NumPy array instead of copying it and emits aligned or unaligned packet loads
  depending on where that memory lies, which differs between allocations. The
  ``*_array`` helpers hand it a copy at a
  64-byte boundary, so the loads are always the aligned kind.
"""

from __future__ import annotations

import ctypes
import gc

import drjit as dr
import numpy as np

_C_LIBRARY = ctypes.CDLL(None)

#: Byte boundary of the NumPy buffers given to Dr.Jit (a cache line, and the widest
#: packet load: 16 floats).
ALIGNMENT = 64


def release_cached_memory() -> None:
    """Give Dr.Jit's cache of freed allocations back to the system, and the C heap's free
    pages. Dr.Jit keeps freed blocks for reuse by size, so after a change of grid (a finer
    stage, the edits after the stages) the last grid's blocks would stay in the process
    beside the new ones; the C heap keeps the pages that NumPy's temporaries and the
    kernels' compilation freed wherever live blocks stand between them."""
    dr.sync_thread()
    dr.flush_malloc_cache()
    gc.collect()
    trim = getattr(_C_LIBRARY, "malloc_trim", None)  # glibc's; other C libraries lack it
    if trim is not None:
        trim(0)


def padded_size(n: int) -> int:
    """The least ``m * 2**k >= n`` with ``8 <= m < 16`` (``n`` itself below 16): at most
    12.5 % more than ``n``, and one of few values over any range of sizes."""
    n = int(n)
    if n < 16:
        return n
    shift = n.bit_length() - 4
    return -(-n >> shift) << shift


def aligned_empty(shape, dtype) -> np.ndarray:
    """An uninitialised C-contiguous array whose data starts at :data:`ALIGNMENT`."""
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape)) * dtype.itemsize
    raw = np.empty(nbytes + ALIGNMENT, np.uint8)
    start = (-raw.ctypes.data) % ALIGNMENT
    return raw[start:start + nbytes].view(dtype).reshape(shape)


def aligned(values, dtype) -> np.ndarray:
    """A C-contiguous copy of ``values`` as ``dtype`` whose data starts at :data:`ALIGNMENT`."""
    values = np.asarray(values, dtype)
    out = aligned_empty(values.shape, dtype)
    out[...] = values
    return out


def float_array(values):
    """mi.Float from any array (flattened)."""
    import mitsuba as mi

    return mi.Float(aligned(np.ravel(values), np.float32))


def uint_array(values, copy: bool = True):
    """mi.UInt32 from any array of non-negative integers (flattened).

    The LLVM backend maps the NumPy memory it is given rather than copying it, so by
    default it gets a copy of its own. ``copy=False`` hands over ``values`` itself, which
    must be an :func:`aligned_empty` uint32 array that nothing writes to afterwards.
    """
    import mitsuba as mi

    if not copy:
        if values.dtype != np.uint32 or values.ctypes.data % ALIGNMENT \
                or not values.flags.c_contiguous:
            raise ValueError("copy=False needs an aligned, contiguous uint32 array")
        return mi.UInt32(values.reshape(-1))
    return mi.UInt32(aligned(np.ravel(values), np.uint32))


def bool_array(values):
    """mi.Bool from any array (flattened)."""
    import mitsuba as mi

    return mi.Bool(aligned(np.ravel(values), bool))


def point_array(values):
    """mi.Point3f from an (n, 3) array."""
    import mitsuba as mi

    return mi.Point3f(*(float_array(c) for c in np.asarray(values).reshape(-1, 3).T))


def vector_array(values):
    """mi.Vector3f from an (n, 3) array."""
    import mitsuba as mi

    return mi.Vector3f(*(float_array(c) for c in np.asarray(values).reshape(-1, 3).T))


def opaque_float(value):
    """A (broadcast) opaque mi.Float: a per-dataset number that is not a kernel literal."""
    import mitsuba as mi

    return dr.opaque(mi.Float, float(value))


def opaque_uint(value):
    """A (broadcast) opaque mi.UInt32 (a count: loop bounds, strides)."""
    import mitsuba as mi

    return dr.opaque(mi.UInt32, int(value))


def point3(values):
    """A (broadcast) opaque mi.Point3f from three numbers."""
    import mitsuba as mi

    return dr.opaque(mi.Point3f, [float(v) for v in np.asarray(values, np.float64).reshape(3)])


def vector3(values):
    """A (broadcast) opaque mi.Vector3f from three numbers."""
    import mitsuba as mi

    return dr.opaque(mi.Vector3f, [float(v) for v in np.asarray(values, np.float64).reshape(3)])
