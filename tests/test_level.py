"""The mesh level rule: the silhouette rule against an analytic density."""

import numpy as np

from shadowcarve.cameras import Intrinsics, look_at
from shadowcarve.elements import Bounds, Light
from shadowcarve.fitting.frames import FrameSet
from shadowcarve.fitting.level import camera_rays, silhouette_agreement
from shadowcarve.model.grid import DensityGrid
from shadowcarve.model.shadow import ShadowModel

R_CORE, R_EDGE, RES = 0.3, 0.6, 32
BOUNDS = Bounds((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
CANDIDATES = (1.0, 0.5, 0.25, 0.1)


def ramp_sigma(r, peak):
    """A dense core and a linear ramp to zero at R_EDGE: a soft-edged ball."""
    return peak * np.clip((R_EDGE - r) / (R_EDGE - R_CORE), 0.0, 1.0)


def frames_around(n=4, size=48):
    """n cameras on the equator at distance 3 looking at the origin (no masks needed)."""
    eyes = [(3 * np.cos(a), 0.0, 3 * np.sin(a)) for a in np.linspace(0, 2 * np.pi, n, False)]
    cams = np.stack([look_at(e, (0, 0, 0), (0, 1, 0)) for e in eyes])
    empty = np.zeros((n, size, size), np.float32)
    return FrameSet(intrinsics=Intrinsics.from_fov(size, size, 40.0), full_size=(size, size),
                    cameras=cams, frame_camera=np.arange(n), frame_light=np.zeros(n, int),
                    full_masks=empty.astype(bool), masks=empty, train=np.ones(n, bool),
                    heldout=np.zeros(n, bool))


def opacity_radius(peak):
    """Impact parameter where a chord's optical depth through the ball is ln 2 (numeric)."""
    b = np.linspace(0.0, R_EDGE, 4001)
    s = np.linspace(-R_EDGE, R_EDGE, 4001)
    tau = np.trapezoid(ramp_sigma(np.hypot(b[:, None], s[None, :]), peak), s, axis=1)
    return float(np.interp(-np.log(2), -tau, b))


def test_the_best_silhouette_level_is_where_the_density_looks_opaque():
    grid0 = DensityGrid(BOUNDS, RES)
    h = grid0.voxel_size
    peak = 3.0 / h  # opaque core: optical depth 3 per voxel
    axis = (np.arange(RES) + 0.5) / RES * 2 - 1
    z, y, x = np.meshgrid(axis, axis, axis, indexing="ij")
    sigma = ramp_sigma(np.sqrt(x**2 + y**2 + z**2), peak)
    grid = DensityGrid(BOUNDS, RES, grid0.activation.raw_for(sigma).astype(np.float32),
                       grid0.activation)
    light = Light(type="point", position=(0.0, 5.0, 0.0), intensity=(1.0, 1.0, 1.0))
    model = ShadowModel([light], [], BOUNDS)
    origins, directions = camera_rays(frames_around())
    taus = [f * np.log(2) for f in CANDIDATES]
    scores = silhouette_agreement(model, grid, grid, grid.voxel_size, origins, directions, taus)
    # Each candidate level set is a sphere; the one closest to the analytic opacity
    # silhouette agrees best, and the ramp puts it below sigma h = ln 2.
    radii = [R_EDGE - (R_EDGE - R_CORE) * f * np.log(2) / (peak * h) for f in CANDIDATES]
    best = int(np.argmin(np.abs(np.array(radii) - opacity_radius(peak))))
    assert int(np.argmax(scores)) == best
    assert CANDIDATES[best] < 1.0
    assert max(scores) > 0.9
