"""The two shadow tests: predicted shadow masks from a density grid.

(The transmittance test reads the light's visibility at a camera sample a short
``shadow_bias_voxels`` toward the light, like a shadow map's depth bias, longer where the
density faces the light obliquely.)

For a camera ray, the marcher gives the transmittance left at its end ``T`` and
``D = sum w_i t_i``. Where the ray then meets a known receiver (floor) at
``t_r``, that surface takes what is left, ``T``.

``transmittance`` (default). With ``V(x) = exp(-optical depth from x to the
light)`` from the light's deep shadow map, tabulated at the grid nodes:

    shadow = sum_i w_i (1 - V(x_i)) + T * hit * (1 - V(x_r))

i.e. the probability that the surface the ray sees is not lit. A ray that sees
nothing (no density, no receiver) predicts 0, as the masks define.

``depth`` (the seed's test). The expected surface point
``x = o + d (D + T t_far)`` (``t_far``: the receiver hit, else the box exit) is
compared with the light's expected-distance map at x's position in the light
view, read bilinearly (the seed's code reads the nearest pixel, which has no
gradient in the position):

    shadow = clip((dist(x) - D_light(x) - epsilon) / beta, 0, 1) * (1 - T (1 - hit))

``beta`` is the width of the soft step and ``epsilon`` its offset (the seed's
beta = 1e-2 and epsilon = 0), both as fractions of the box diagonal; the last
factor is the probability that the ray meets a surface at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..elements import Bounds, Light, Receiver
from .falling import falling_length
from .grid import DensityGrid
from .jit import opaque_float, point3, vector3
from .light_views import rays_for_spacing
from .lightmap import DeepShadowMap, MarchedShadowMap, stored_slices
from .march import march, occupied_part
from .rays import box_interval, receiver_hit, segments

SHADOW_TESTS = ("transmittance", "depth")
BIAS_RULES = ("oblique", "falling")

#: A density ramp whose voxel optical depth changes by this much per voxel gets half the
#: oblique bias; much fainter ramps (noise in near-empty space) keep the base bias.
FAINT_RAMP = 0.01
#: Beyond the terminator the oblique bias falls back to the base over this much of cos.
AWAY_BAND = 0.05


@dataclass(frozen=True)
class ShadowConfig:
    """Settings of the forward model."""

    test: str = "transmittance"
    """``transmittance`` or ``depth`` (the seed's test)."""
    samples_per_voxel: float = 2.0
    """Camera and light samples per voxel length along a ray."""
    light_res_factor: float = 2.0
    """Light rays per side of a shadow-map view, per grid node per side."""
    light_ray_spacing: float = 0.0
    """Fewer light rays than ``light_res_factor`` gives where rays this many world units
    apart wherever they cross the box suffice (0: no such bound). A fit sets a fraction of
    a working pixel at the box (``fitting.config.shadow_config``): a light map finer than
    the masks draws no detail their pixels can show."""
    beta: float = 1e-2
    """Depth test: soft-step width, as a fraction of the box diagonal."""
    epsilon: float = 0.0
    """Depth test: soft-step offset, as a fraction of the box diagonal."""
    shadow_bias_voxels: float = 4.0
    """Transmittance test: length of the light path next to a camera sample that is
    skipped, in voxels. Without it a lit surface shadows itself: for a dense
    half-space seen and lit at equal angles, the composited visibility is 1/2 at
    any density; a short bias lets a lit face shadow itself through its own density
    ramp, which erodes lit faces as a fit goes on."""
    shadow_bias_max_voxels: float = 0.0
    """Transmittance test: the bias at a node whose density faces the light at angle theta
    is ``shadow_bias_voxels / cos(theta)``, up to this many voxels; a light path crosses a
    lit face's density ramp in ``1 / cos(theta)`` of its thickness. At or below
    ``shadow_bias_voxels`` (the default here, 0; a fit's is 12,
    ``fitting.config.ModelConfig``): the same bias everywhere. The gradient holds
    the bias fixed, as it does a constant one."""
    shadow_bias_rule: str = "oblique"
    """Transmittance test: how long the bias is at a node. ``oblique``:
    ``shadow_bias_voxels``, longer where the density faces the light obliquely (above);
    ``falling``: the light path from the node along which the density keeps falling
    (a lit face's own ramp, :mod:`shadowcarve.model.falling`); the two lengths above are
    then not used."""
    normal_blur_nodes: int = 0
    """Oblique bias: the normal it follows is the gradient of the density box-filtered
    over this many nodes each way (0: of the density itself). On a voxel staircase the
    raw gradient turns from node to node, and at grazing light the bias with it."""

    def __post_init__(self):
        if self.test not in SHADOW_TESTS:
            raise ValueError(f"unknown shadow test {self.test!r}; choose one of {SHADOW_TESTS}")
        if self.shadow_bias_rule not in BIAS_RULES:
            raise ValueError(f"unknown shadow bias rule {self.shadow_bias_rule!r}; "
                             f"choose one of {BIAS_RULES}")


@dataclass
class Prediction:
    """Per-ray outputs of the forward model (mi.Float each)."""

    shadow: object
    """Predicted probability that the seen surface is in shadow."""
    opacity: object
    """1 - T: how much of the ray the density absorbs."""
    depth: object
    """Expected distance to the surface (receiver or box exit where there is no density)."""


class ShadowModel:
    """Predicts shadow masks for rays under one of a scene's lights.

    Parameters
    ----------
    lights, receivers, bounds
        From the dataset.
    config
        Forward-model settings.
    """

    def __init__(self, lights: list[Light], receivers: list[Receiver], bounds: Bounds,
                 config: ShadowConfig = ShadowConfig()):
        self.lights, self.receivers, self.bounds, self.config = lights, receivers, bounds, config
        self._maps: dict[tuple[int, int], DeepShadowMap] = {}
        self.diagonal = float(np.linalg.norm(np.asarray(bounds.hi) - np.asarray(bounds.lo)))

    def step_length(self, grid: DensityGrid) -> float:
        return grid.voxel_size / self.config.samples_per_voxel

    def shadow_map(self, light_index: int, grid: DensityGrid) -> DeepShadowMap:
        """The (cached) shadow-map geometry of a light at this grid resolution; it keeps
        no marched map, so the cache holds geometry only, and only for the resolution
        last asked for."""
        key = (light_index, grid.res)
        if key not in self._maps:
            # Another grid's geometry (its light rays, its ragged layouts and the occupancy
            # they were made for) is not kept beside this one's: a fit's model predicts
            # grid after finer grid.
            self._maps = {k: m for k, m in self._maps.items() if k[1] == grid.res}
            res = max(8, int(round(self.config.light_res_factor * grid.res)))
            if self.config.light_ray_spacing > 0:
                res = min(res, max(8, rays_for_spacing(self.lights[light_index], self.bounds,
                                                       self.config.light_ray_spacing)))
            self._maps[key] = DeepShadowMap(self.lights[light_index], self.bounds, res,
                                            self.step_length(grid), self.receivers)
        return self._maps[key]

    def drop_layouts(self) -> None:
        """Let go of every light's ragged layouts and so of the occupancy they were made
        for: a caller replacing its occupancy calls this first, or each light would keep
        the old one alive beside the new until that light is predicted again."""
        for geometry in self._maps.values():
            geometry.drop_layouts()

    def predict(self, grid: DensityGrid, sigma, light_index: int, origin, direction,
                jitter=0.5, occupancy=None) -> Prediction:
        """Differentiable prediction for world rays lit by light ``light_index``.

        Parameters
        ----------
        grid
            The grid (for its geometry; ``sigma`` carries the values and gradients).
        sigma : mi.Float
            ``grid.sigma()``, computed once per step and shared between lights.
        origin, direction : mi.Point3f, mi.Vector3f
            Camera rays (unit directions).
        jitter : mi.Float or float
            Sample offset in [0, 1): random while training, 0.5 for evaluation.
        occupancy : Occupancy, optional
            The cells of ``grid`` that can hold density; rays and light maps treat the
            others as empty (:mod:`shadowcarve.model.occupancy`). Every cell by default.
        """

        t_recv, normal = receiver_hit(origin, direction, self.receivers)
        hit = dr.isfinite(t_recv)
        seg, max_count = self._segments(grid, origin, direction, t_recv, jitter, occupancy)
        smap = self.shadow_map(light_index, grid).build(sigma, grid.res, occupancy)
        x_recv = dr.fma(direction, dr.select(hit, t_recv, 0.0), origin)
        if self.config.test == "transmittance":
            vis_nodes = self._node_visibility(smap, grid, sigma, light_index, occupancy)
            trans, depth, visible = march(sigma, seg, grid.res, vis=vis_nodes,
                                          max_count=max_count, occupancy=occupancy)
            v_recv = smap.visibility(x_recv) * self._facing(light_index, x_recv, normal, direction)
            shadow = (1.0 - trans) - visible + dr.select(hit, trans * (1.0 - v_recv), 0.0)
        else:
            trans, depth, _ = march(sigma, seg, grid.res, max_count=max_count,
                                    occupancy=occupancy)
            _, t_box = box_interval(origin, direction, self.bounds)
            t_far = dr.select(hit, t_recv, dr.maximum(t_box, 0.0))
            x_mean = dr.fma(direction, depth + trans * t_far, origin)
            shadow = self._depth_test(smap, x_mean) * (1.0 - dr.select(hit, 0.0, trans))
        depth_out = depth + trans * dr.select(hit, t_recv, 0.0)
        return Prediction(shadow=shadow, opacity=1.0 - trans, depth=depth_out)

    def opacity(self, grid: DensityGrid, sigma, origin, direction, occupancy=None):
        """``1 - T`` of camera rays up to the first receiver, no light involved: the
        outline of the density as a camera sees it (mi.Float per ray; arguments as
        :meth:`predict`'s, sampled at the middle of each interval)."""
        t_recv, _ = receiver_hit(origin, direction, self.receivers)
        seg, max_count = self._segments(grid, origin, direction, t_recv, 0.5, occupancy)
        return 1.0 - march(sigma, seg, grid.res, max_count=max_count, occupancy=occupancy)[0]

    def _segments(self, grid: DensityGrid, origin, direction, t_recv, jitter, occupancy):
        """The rays' sampled segments in the box up to ``t_recv`` and a bound on their
        sample count."""
        step = self.step_length(grid)
        seg = segments(origin, direction, self.bounds, t_recv, step, jitter)
        if occupancy is not None:
            seg = occupied_part(seg, grid.res, occupancy)
        # No segment inside the box is longer than its diagonal: a bound known on the
        # host, so the step needs no synchronisation (and can be frozen).
        return seg, int(np.ceil(self.diagonal / step)) + 1

    def _node_visibility(self, smap: MarchedShadowMap, grid: DensityGrid, sigma, light_index,
                         occupancy):
        """The light's visibility at the grid nodes; with an occupancy only at the corners
        of its occupied cells (the rest is never read), zero elsewhere."""
        import mitsuba as mi

        nodes = None if occupancy is None else occupancy.nodes
        x = grid.node_positions(nodes)
        vis = smap.visibility(x, self._node_bias(grid, sigma, light_index, x, nodes))
        if occupancy is None:
            return vis
        out = dr.zeros(mi.Float, grid.res**3)
        dr.scatter(out, vis, occupancy.nodes)
        return out

    def _node_bias(self, grid: DensityGrid, sigma, light_index: int, x, nodes):
        """Shadow bias (world length) at nodes ``nodes`` (all when None) at positions
        ``x``: ``shadow_bias_voxels / cos(theta)`` clipped to ``shadow_bias_max_voxels``,
        theta between the light and the density's outward normal (detached central
        differences); the base bias on faces turned away from the light (past a band
        ``AWAY_BAND`` wide in cos) and, blended, where the gradient is faint. With the
        ``falling`` rule, the walked length of :func:`falling.falling_length` instead.

        The oblique bias is continuous in ``sigma``, so that the parallel sums' rounding,
        which differs from run to run, cannot flip a node's bias and send same-seed fits
        apart; the falling walk is not.
        """
        import mitsuba as mi

        cfg = self.config
        idx = dr.arange(mi.UInt32, grid.res**3) if nodes is None else nodes
        if cfg.shadow_bias_rule == "falling":
            return falling_length(sigma, grid, idx, x, self._to_light(light_index, x))
        base = cfg.shadow_bias_voxels * grid.voxel_size
        if cfg.shadow_bias_max_voxels <= cfg.shadow_bias_voxels:
            return base
        gradient = _density_gradient(_box_filtered(dr.detach(sigma), grid.res,
                                                   cfg.normal_blur_nodes), grid, idx)
        norm = dr.norm(gradient)
        to_light = dr.normalize(self._to_light(light_index, x))
        cos = -dr.dot(gradient, to_light) / dr.maximum(norm, 1e-30)
        ratio = opaque_float(cfg.shadow_bias_max_voxels / cfg.shadow_bias_voxels)
        oblique = dr.minimum(1.0 / dr.maximum(dr.abs(cos), 1e-6), ratio)
        # Faces turned away keep the base bias (their own body shadows them); the
        # oblique bias falls to it over the first AWAY_BAND of cos beyond the terminator.
        oblique = 1.0 + (oblique - 1.0) * dr.clip(1.0 + cos * (1.0 / AWAY_BAND), 0.0, 1.0)
        # The change of one voxel's optical depth across one voxel, against FAINT_RAMP.
        ramp = norm * opaque_float(grid.voxel_size**2 / FAINT_RAMP)
        weight = dr.square(ramp) / (1.0 + dr.square(ramp))
        return opaque_float(base) * (1.0 + weight * (oblique - 1.0))

    def _to_light(self, light_index: int, x):
        """From points ``x`` toward light ``light_index`` (not normalised)."""
        light = self.lights[light_index]
        if light.type == "directional":
            return -vector3(light.direction)
        return point3(light.position) - x

    def _facing(self, light_index: int, x, normal, view_dir):
        """1 where the receiver is lit from the camera's side of it, else 0."""

        to_light = self._to_light(light_index, x)
        same_side = dr.dot(normal, to_light) * dr.dot(normal, -view_dir) > 0
        return dr.select(same_side, 1.0, 0.0)

    def _depth_test(self, smap: MarchedShadowMap, x):
        """The seed's soft depth comparison against the light's expected-distance map."""
        import mitsuba as mi

        beta = self.config.beta * self.diagonal
        eps = self.config.epsilon * self.diagonal
        shadow = dr.zeros(mi.Float, dr.width(x))
        for k, (view, rays) in enumerate(zip(smap.views, smap.rays)):
            dist_map = self._expected_distance(view, rays, smap.dense_tau(k))
            coords, own, dist = smap.coordinates(view, x)
            d_light = dist_map.eval(mi.Point2f(coords.y, coords.z))[0]
            soft = dr.clip((dist - d_light - eps) / beta, 0.0, 1.0)
            shadow += dr.select(own, soft, 0.0)
        return shadow

    def _expected_distance(self, view, rays, tau):
        """Texture of the light's expected distance ``sum w_j r_j + T r_end`` per light pixel.

        ``r_end`` is where the light ray meets a receiver; a light ray that meets none
        ends "at infinity" (far enough that every point on it compares as lit).
        """
        import mitsuba as mi

        stored = stored_slices(view)
        r0, r1 = view.r_range
        step = (r1 - r0) / view.slices
        n_rays = view.res * view.res
        j = dr.arange(mi.UInt32, n_rays * stored) % stored
        trans = dr.exp(-tau)
        # w_j = T_j - T_{j+1}; T_{j+1} of the last stored slice is the ray's end value.
        nxt = dr.gather(mi.Float, trans, dr.arange(mi.UInt32, n_rays * stored) + 1,
                        j + 1 < stored)
        last = dr.gather(mi.Float, trans, dr.arange(mi.UInt32, n_rays) * stored + stored - 1)
        nxt = dr.select(j + 1 < stored, nxt, dr.repeat(last, stored))
        r_mid = mi.Float(j) * step + (r0 + 0.5 * step)
        r_end = dr.select(dr.isfinite(rays.t_receiver), rays.t_receiver,
                          r1 + 1e4 * self.diagonal)
        dist = dr.block_sum((trans - nxt) * r_mid, stored) + last * r_end
        return mi.Texture2f(mi.TensorXf(dist, shape=(view.res, view.res, 1)))


def _box_filtered(values, res: int, half_width: int):
    """Node values (res^3, x fastest) averaged over a box ``2 half_width + 1`` nodes wide,
    the box clamped at the grid's faces (as a clamped texture would be); separable."""
    import mitsuba as mi

    if half_width <= 0:
        return values
    idx = dr.arange(mi.UInt32, res**3)
    for stride in (1, res, res * res):
        i = mi.Int32((idx // stride) % res)
        total = dr.zeros(mi.Float, res**3)
        for offset in range(-half_width, half_width + 1):
            j = dr.clip(i + offset, 0, res - 1)
            total += dr.gather(mi.Float, values, idx + mi.UInt32(j - i) * stride)
        values = total * (1.0 / (2 * half_width + 1))
        dr.eval(values)
    return values


def _density_gradient(sigma, grid: DensityGrid, idx):
    """Central differences of the node values ``sigma`` at nodes ``idx`` (one-sided at
    the box's faces), per world length: mi.Vector3f in world axes (x, y, z)."""
    import mitsuba as mi

    res = grid.res
    spacing = grid.extent / res
    grad = []
    for axis, stride in enumerate((1, res, res * res)):
        i = (idx // stride) % res
        lo = dr.select(i > 0, idx - stride, idx)
        hi = dr.select(i + 1 < res, idx + stride, idx)
        width = mi.Float(dr.select(i > 0, 1, 0) + dr.select(i + 1 < res, 1, 0))
        diff = dr.gather(mi.Float, sigma, hi) - dr.gather(mi.Float, sigma, lo)
        grad.append(diff / (dr.maximum(width, 1.0) * opaque_float(float(spacing[axis]))))
    return mi.Vector3f(*grad)
