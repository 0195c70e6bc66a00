"""Small helpers for building Dr.Jit values from NumPy data."""

from __future__ import annotations

import numpy as np


def point3(values):
    """A (broadcast) mi.Point3f from three numbers."""
    import mitsuba as mi

    return mi.Point3f(*(float(v) for v in np.asarray(values, np.float64).reshape(3)))


def vector3(values):
    """A (broadcast) mi.Vector3f from three numbers."""
    import mitsuba as mi

    return mi.Vector3f(*(float(v) for v in np.asarray(values, np.float64).reshape(3)))
