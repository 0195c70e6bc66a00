"""The density grid: the scene representation that shadowcarve optimises.

Nodes sit at texel centres of the reconstruction box, ``R`` per axis, stored
[z, y, x] like ``mi.Texture3f`` and Mitsuba's ``gridvolume``. The optimised
parameter is an unconstrained ``raw`` value per node; the extinction is

    sigma = softplus(raw + shift) / h_ref,  clamped to ``sigma_max``,

with ``h_ref`` a fixed reference length (the box's largest extent / 64), so the
density scale does not change when the grid is upsampled, and ``shift`` chosen
so that ``raw = 0`` means a small opacity ``alpha_init`` per reference voxel.
Softplus keeps the density non-negative while its gradient (a sigmoid) never
vanishes: an all-zero start still learns, where ``max(sigma, 0)`` would not.
The stable form ``max(x, 0) + log1p(exp(-|x|))`` never overflows, and the
clamp keeps a huge ``raw`` from turning lookups into inf or NaN.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import drjit as dr
import numpy as np

from ..elements import Bounds
from .jit import float_array, point3, vector3

#: Reference resolution: h_ref = largest box extent / REFERENCE_RES.
REFERENCE_RES = 64


def softplus(x):
    """``log(1 + exp(x))`` without overflow; works on Dr.Jit and NumPy arrays."""
    if isinstance(x, np.ndarray):
        return np.maximum(x, 0) + np.log1p(np.exp(-np.abs(x)))
    return dr.maximum(x, 0.0) + dr.log(1.0 + dr.exp(-dr.abs(x)))


def inverse_softplus(y: float) -> float:
    """``x`` with ``softplus(x) = y`` (y > 0)."""
    return float(y + np.log(-np.expm1(-y)))


@dataclass(frozen=True)
class Activation:
    """Maps raw node values to extinction (world units^-1)."""

    h_ref: float
    """Reference length."""
    alpha_init: float = 1e-3
    """Opacity of one reference voxel at raw = 0 (a ray across the box absorbs about 10 %)."""
    sigma_max_per_voxel: float = 50.0
    """Clamp on the optical depth of one reference voxel (``sigma_max = this / h_ref``)."""

    @property
    def shift(self) -> float:
        return inverse_softplus(-np.log1p(-self.alpha_init))

    @property
    def sigma_max(self) -> float:
        return self.sigma_max_per_voxel / self.h_ref

    def __call__(self, raw):
        """Extinction from raw values (Dr.Jit or NumPy), differentiable."""
        sigma = softplus(raw + self.shift) * (1.0 / self.h_ref)
        if isinstance(sigma, np.ndarray):
            return np.minimum(sigma, self.sigma_max)
        return dr.minimum(sigma, self.sigma_max)

    def raw_for(self, sigma: np.ndarray) -> np.ndarray:
        """Raw values that give ``sigma`` (inverse of the activation, for initialisation)."""
        y = np.clip(np.asarray(sigma, np.float64) * self.h_ref, 1e-12, self.sigma_max_per_voxel)
        return (y + np.log(-np.expm1(-y))) - self.shift


class DensityGrid:
    """A differentiable extinction grid over a box.

    Parameters
    ----------
    bounds
        The box the grid covers.
    res
        Nodes per axis.
    raw : numpy.ndarray, shape (res, res, res), optional
        Initial raw values ([z, y, x]); zeros (the activation's low start) by default.
    activation
        Raw-to-extinction map; by default with ``h_ref`` from the box.
    """

    def __init__(self, bounds: Bounds, res: int, raw: np.ndarray | None = None,
                 activation: Activation | None = None):
        if res < 1:
            raise ValueError("grid resolution must be >= 1")
        self.bounds, self.res = bounds, int(res)
        extent = np.asarray(bounds.hi) - np.asarray(bounds.lo)
        self.activation = activation or Activation(h_ref=float(extent.max()) / REFERENCE_RES)
        if raw is None:
            raw = np.zeros((res, res, res), np.float32)
        raw = np.asarray(raw, np.float32)
        if raw.shape != (res, res, res):
            raise ValueError(f"raw must have shape {(res,) * 3}, got {raw.shape}")
        self.raw = float_array(raw)

    @property
    def extent(self) -> np.ndarray:
        return np.asarray(self.bounds.hi) - np.asarray(self.bounds.lo)

    @property
    def voxel_size(self) -> float:
        """Smallest node spacing (world units)."""
        return float(self.extent.min()) / self.res

    def sigma(self):
        """Extinction at the nodes (mi.Float, size res**3), differentiable in ``raw``."""
        return self.activation(self.raw)

    def marched(self, factor: int) -> "DensityGrid":
        """The field the forward model marches: ``factor`` times finer per axis.

        Each fine node's raw value is the linear interpolation of the coarse raw values
        (``dr.resample``), and the activation is applied at the fine nodes
        (post-activation, as DVGO does): where the raw values change sign steeply, the
        density rises within a fraction of a coarse voxel instead of over a whole one.
        Differentiable in ``self.raw``; ``factor = 1`` returns the grid itself.
        """
        import mitsuba as mi

        if factor == 1:
            return self
        fine = DensityGrid(self.bounds, self.res * factor, activation=self.activation)
        tensor = mi.TensorXf(self.raw, shape=(self.res,) * 3)
        fine.raw = dr.resample(tensor, (self.res * factor,) * 3, filter="linear").array
        return fine

    def sigma_numpy(self) -> np.ndarray:
        """Extinction at the nodes, shape (res, res, res), [z, y, x]."""
        with dr.suspend_grad():
            return np.asarray(self.sigma(), np.float32).reshape((self.res,) * 3)

    def node_points(self, index: np.ndarray | None = None) -> np.ndarray:
        """World positions (x, y, z) of the nodes, NumPy, shape (res, res, res, 3), [z, y, x];
        of the nodes ``index`` (flat indices into that order, shape (N,)) only, shape (N, 3)."""
        if index is None:
            ijk = np.stack(np.meshgrid(*(np.arange(self.res),) * 3, indexing="ij"), -1)[..., ::-1]
        else:
            index = np.asarray(index)
            ijk = np.stack([index % self.res, (index // self.res) % self.res,
                            index // (self.res * self.res)], axis=-1)
        return np.asarray(self.bounds.lo) + (ijk + 0.5) * (self.extent / self.res)

    def node_positions(self, index=None):
        """World positions of the nodes (mi.Point3f, [z, y, x] order), or of the nodes
        ``index`` (mi.UInt32) only."""
        import mitsuba as mi

        idx = dr.arange(mi.UInt32, self.res**3) if index is None else index
        ijk = mi.Vector3f(mi.Float(idx % self.res), mi.Float((idx // self.res) % self.res),
                          mi.Float(idx // (self.res * self.res)))
        unit = (ijk + 0.5) / self.res
        return point3(self.bounds.lo) + unit * vector3(self.extent)

    def upsampled(self, res: int) -> "DensityGrid":
        """The same field on ``res`` nodes per axis (trilinear resampling of ``raw``).

        Uses ``dr.resample(..., filter='linear')``: the default cubic filter
        overshoots, which here would create density out of nothing.
        """
        import mitsuba as mi

        with dr.suspend_grad():
            tensor = mi.TensorXf(self.raw, shape=(self.res,) * 3)
            fine = dr.resample(tensor, (res,) * 3, filter="linear")
            raw = np.asarray(fine.array, np.float32).reshape((res,) * 3)
        return DensityGrid(self.bounds, res, raw, self.activation)

    def write_vol(self, path) -> None:
        """Write the extinction as a Mitsuba ``gridvolume`` file (``.vol``, float32, 1 channel).

        Use it in a scene as a heterogeneous medium with ``to_world`` mapping the unit
        cube onto :attr:`bounds` (see :meth:`mitsuba_medium`).
        """
        sigma = self.sigma_numpy()
        lo, hi = self.bounds.lo, self.bounds.hi
        header = b"VOL" + struct.pack("<B", 3) + struct.pack("<i", 1)
        header += struct.pack("<3i", self.res, self.res, self.res) + struct.pack("<i", 1)
        header += struct.pack("<6f", *lo, *hi)
        Path(path).write_bytes(header + sigma.astype("<f4").tobytes())

    def mitsuba_medium(self, vol_path) -> dict:
        """A ``heterogeneous`` medium dict for ``mi.load_dict``: a pure absorber."""
        import mitsuba as mi

        lo, extent = np.asarray(self.bounds.lo), self.extent
        to_world = mi.ScalarTransform4f().translate(lo.tolist()).scale(extent.tolist())
        return {"type": "heterogeneous",
                "albedo": {"type": "rgb", "value": 0.0},
                "sigma_t": {"type": "gridvolume", "filename": str(vol_path),
                            "to_world": to_world, "filter_type": "trilinear"},
                "scale": 1.0}
