"""Adam on a density grid, with state that survives a change of resolution.

``mi.ad.Adam`` resets a parameter's moments when its shape changes; coarse-to-
fine fitting changes the shape at every stage, so the moments are resampled
with the grid instead (linearly, like the grid itself).
"""

from __future__ import annotations

import drjit as dr
import numpy as np

from ..model.jit import float_array


class Adam:
    """Adam (Kingma and Ba) for one flat mi.Float parameter.

    Parameters
    ----------
    size
        Number of elements.
    beta1, beta2, eps
        The usual constants.
    """

    def __init__(self, size: int, beta1: float = 0.9, beta2: float = 0.99, eps: float = 1e-8):
        import mitsuba as mi

        self.beta1, self.beta2, self.eps = beta1, beta2, eps
        self.m = dr.zeros(mi.Float, size)
        self.v = dr.zeros(mi.Float, size)
        self.t = 0

    def step(self, param, grad, lr: float):
        """The updated parameter (a new array, detached)."""
        import mitsuba as mi

        self.t += 1
        self.m = dr.fma(self.m, self.beta1, grad * (1.0 - self.beta1))
        self.v = dr.fma(self.v, self.beta2, dr.square(grad) * (1.0 - self.beta2))
        # Bias correction folded into the step size; opaque so lr changes do not recompile.
        scale = lr * np.sqrt(1.0 - self.beta2**self.t) / (1.0 - self.beta1**self.t)
        new = dr.detach(param) - dr.opaque(mi.Float, scale) * self.m / (dr.sqrt(self.v) + self.eps)
        dr.eval(new, self.m, self.v)
        return new

    def resampled(self, old_res: int, new_res: int) -> "Adam":
        """The same optimiser state on a grid of ``new_res`` nodes per axis."""
        import mitsuba as mi

        out = Adam(new_res**3, self.beta1, self.beta2, self.eps)
        out.t = self.t
        for name in ("m", "v"):
            tensor = mi.TensorXf(getattr(self, name), shape=(old_res,) * 3)
            fine = dr.resample(tensor, (new_res,) * 3, filter="linear").array
            setattr(out, name, dr.maximum(fine, 0.0) if name == "v" else fine)
        return out

    def state(self) -> dict:
        return {"m": np.asarray(self.m), "v": np.asarray(self.v), "t": self.t}

    @classmethod
    def from_state(cls, state: dict, beta1: float, beta2: float) -> "Adam":
        out = cls(len(state["m"]), beta1, beta2)
        out.m, out.v, out.t = float_array(state["m"]), float_array(state["v"]), int(state["t"])
        return out
