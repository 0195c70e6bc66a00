"""Configuration of a fit: one small dataclass per stage of the pipeline, and the
settings derived from it (the schedule a fit runs, its marched grid, its shadow model).

The presets and how a configuration is resolved are in :mod:`.presets`; reading, checking
and writing TOML in :mod:`.configfile`. Every field carries its allowed range or choices
in its metadata, which :func:`.configfile.merge` checks. Measured effects of the settings
are in docs/fit.md, not here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ..model.shadow import BIAS_RULES, ShadowConfig
from .mesh import SURFACE_OPTICAL_DEPTH
from .metrics import IOU_LATTICE, SURFACE_SAMPLES


def _range(lo=None, hi=None, choices=None) -> dict:
    """Field metadata: the allowed interval (inclusive) or choices of a value."""
    return {"lo": lo, "hi": hi, "choices": choices}


@dataclass(frozen=True)
class DataConfig:
    """Which pixels the fit sees."""

    image_size: int = field(default=0, metadata=_range(0))
    """Working image width in pixels (masks are box-filtered down to it; height keeps the
    aspect); 0 chooses it from the masks (``frames.working_width``): the smallest width
    from ``min_image_size`` up at which at most ``max_thin_fraction`` of the shadow pixels
    lie in parts narrower than two working pixels, so thin legs and rods survive while
    compact objects are fitted at a small size."""
    min_image_size: int = field(default=128, metadata=_range(1))
    """Smallest width the automatic choice takes (data narrower than it are used at their
    own width)."""
    max_thin_fraction: float = field(default=0.25, metadata=_range(0.0, 1.0))
    """Largest share of shadow pixels the automatic choice lets lie in sub-two-pixel parts
    (and the compact schedule's test in parts under two of its node spacings)."""
    holdout_every: int = field(default=10, metadata=_range(0))
    """Every n-th camera (all its frames) is held out for evaluation; 0 holds out none."""
    views: int = field(default=0, metadata=_range(0))
    """Train on this many of the training cameras, evenly spread (0: all of them)."""


@dataclass(frozen=True)
class CarveConfig:
    """Conservative shadow carving (baseline, bounds and the fit's allowed region)."""

    resolution: int = field(default=32, metadata=_range(2, 512))
    """Voxels per axis of the carving grid (also of the rough hull that finds bounds)."""
    iterations: int = field(default=20, metadata=_range(0))
    """Most rounds of carving (each can expose more lit floor to the next); stops when
    a round carves nothing."""
    start_margin: float = field(default=0.05, metadata=_range(0.0, 1.0))
    """Margin of the derived bounds around the carved hull, as a fraction of its extent."""
    sight_clearance: int = field(default=0, metadata=_range(0, 4))
    """Voxels a lit pixel's ray must pass clear of the hull to count as seeing the floor
    (0: none). 1 keeps an object lit all over that grazing light paths eat from its side,
    and leaves the hull looser around every thin part (docs/validation.md)."""
    floor_consensus: float = field(default=0.0, metadata=_range(0.0, 1.0))
    """Share of the rays reaching a floor cell that must reach it clear of the hull before
    a lit floor point there is taken as seen (0: none); another stop to the same chain."""


@dataclass(frozen=True)
class Stage:
    """One stage of the coarse-to-fine schedule."""

    resolution: int = field(metadata=_range(2, 1024))
    """Grid nodes per axis."""
    sigma_px: float = field(metadata=_range(0.0))
    """Width of the signed-distance smoothing of the target masks, in working-image pixels."""
    iterations: int = field(metadata=_range(0))
    """Optimiser steps."""
    lr: float = field(metadata=_range(1e-9))
    """Adam learning rate (raw units), decayed by ``lr_decay`` over the stage."""
    samples_per_voxel: float = field(default=ShadowConfig.samples_per_voxel,
                                     metadata=_range(0.1, 64.0))
    """Camera and light samples per voxel length along a ray (training and evaluation)."""
    supersample: int = field(default=0, metadata=_range(0, 4))
    """How much finer than the grid this stage marches it (``model.supersample``); 0: as
    ``model.supersample``."""

    @property
    def label(self) -> str:
        """What the progress bar shows."""
        return f"{self.resolution}³ σ={self.sigma_px:g}px"


@dataclass(frozen=True)
class OptimConfig:
    """Optimiser and batches."""

    rays_per_batch: int = field(default=8192, metadata=_range(64))
    """Camera rays per step (in 8 x 8 pixel tiles from random training frames)."""
    shadow_tiles: float = field(default=0.0, metadata=_range(0.0, 0.95))
    """Share of the tiles drawn over shadow pixels, reweighted so the expected loss is
    the uniform one (``fitting/tiles.py``); 0: every tile uniform."""
    lr_decay: float = field(default=0.5, metadata=_range(1e-6, 1.0))
    """Learning-rate factor reached at the end of each stage (exponential decay)."""
    beta1: float = field(default=0.9, metadata=_range(0.0, 0.999999))
    """Adam's first-moment decay."""
    beta2: float = field(default=0.99, metadata=_range(0.0, 0.999999))
    """Adam's second-moment decay."""
    init_opacity: float = field(default=0.9, metadata=_range(0.0, 0.999))
    """Opacity per voxel of the initial density inside the carved hull, when the fit
    starts from it (``start``)."""
    mask_loss: str = field(default="squared",
                           metadata=_range(choices=("squared", "absolute", "cross_entropy")))
    """Per-ray mask error: ``squared`` ``(s - t)^2``, ``absolute`` ``|s - t|``, or ``cross_entropy``
    ``-t log s - (1 - t) log(1 - s)`` (the predicted shadow ``s`` squeezed into
    ``[eps, 1 - eps]``, ``trainer.CROSS_ENTROPY_EPS``), whose gradient through a light path's
    optical depth does not vanish where the prediction is confidently wrong."""
    start: str = field(default="auto", metadata=_range(choices=("auto", "hull", "empty")))
    """``hull``: start opaque inside the carved hull and let the masks remove what they
    contradict; ``empty``: start from empty space and let the masks add what they need;
    ``auto``: ``hull`` when carving bounded the object (``trainer.carving_bounded``: a hull
    of at most ``trainer.MAX_ORBIT_HULL_SHARE`` of the box with at least
    ``carve.MIN_CAMERAS_FOR_SHADOW_VOLUME`` training cameras, at most
    ``trainer.MAX_HULL_SHARE`` with fewer) and its hull explains the observed shadows,
    else ``empty`` (a hull that is most of the box, started opaque, leaves a slab where
    the masks are silent)."""


@dataclass(frozen=True)
class RegConfig:
    """Regularisers, each weighted against the mean mask error (``optim.mask_loss``)."""

    tv: float = field(default=1e-3, metadata=_range(0.0))
    """Total variation of the raw grid (smoothness), each axis's differences weighted by
    the world area of the voxel faces they cross (``regularizers.face_weights``)."""
    area_step: float = field(default=0.1, metadata=_range(0.0))
    """Size of a plain-gradient step down the opacity field's surface area after each
    Adam step, as a fraction of the learning rate where the area's gradient is at its RMS
    (``regularizers.surface_area_step``): among shapes that cast the same shadows it
    prefers the one with the least surface, which with one light is the solid rather
    than material grown toward the light."""
    hull: bool = True
    """Keep space that carving proved empty empty (the fit only acts inside the hull)."""
    silhouette: float = field(default=3.0, metadata=_range(0.0))
    """Weight of the outline term: rays of pixels that certainly see the object (their
    mask disagrees with the floor point behind them, ``fitting/silhouette.py``) should
    be blocked before the floor: ``mean(object * T^2)``."""


@dataclass(frozen=True)
class ModelConfig:
    """How the forward model sees the grid (``model/shadow.py``, ``DensityGrid.marched``)."""

    supersample: int = field(default=2, metadata=_range(1, 4))
    """Rays march a grid this many times finer per axis whose nodes are the activation
    of the linearly upsampled raw values (post-activation): sharper surfaces for the
    same parameters. Samples per coarse voxel, the shadow bias and the light map's
    resolution stay as they are at 1."""
    shadow_bias_voxels: float = field(default=ShadowConfig.shadow_bias_voxels,
                                      metadata=_range(0.0, 64.0))
    """Transmittance test: light path skipped next to a camera sample, in voxels of the
    fit's grid (``model.shadow.ShadowConfig``, whose default this is)."""
    shadow_bias_max_voxels: float = field(default=12.0, metadata=_range(0.0, 64.0))
    """The longest bias, in voxels of the fit's grid, that a node gets where its density
    faces the light obliquely (``shadow_bias_voxels / cos(theta)``, clipped here: 12 is
    70 degrees): a light path crosses a lit face's density ramp over ``1 / cos(theta)``
    of its thickness. At or below ``shadow_bias_voxels``: the same bias at every node."""
    shadow_bias_rule: str = field(default="oblique", metadata=_range(choices=BIAS_RULES))
    """``oblique``: the two biases above; ``falling``: the light path from a node along
    which the density keeps falling, a lit face's own ramp at any angle, and neither
    length above (``model.shadow.ShadowConfig.shadow_bias_rule``)."""
    normal_blur_nodes: int = field(default=0, metadata=_range(0, 8))
    """Box-filter the marched density over this many nodes each way before taking the
    oblique bias's normal (``ShadowConfig.normal_blur_nodes``); 0: unfiltered."""
    light_rays_per_pixel: float = field(default=2.0, metadata=_range(0.0, 16.0))
    """Light rays need be no closer together, where they cross the box, than this many per
    working pixel at the box's centre (``ShadowConfig.light_ray_spacing``), whatever the
    grid: 2 samples the masks' pixels at their Nyquist rate. It bounds the light maps of
    fine grids only; 0: two rays per node at any grid."""
    sparse: str = field(default="auto", metadata=_range(choices=("auto", "always", "never")))
    """March only the cells that can hold density (``model/occupancy.py``): rays skip the
    empty space before and after them, light rays also stop where they turn opaque, and
    the packed grids and their gradients hold those cells only. The result is the dense
    path's. ``auto``: where that pays (``fitting.fit_occupancy.sparse_pays``: large grids that
    are mostly empty); ``always``; ``never`` (every cell, the reference)."""


@dataclass(frozen=True)
class MeshConfig:
    """Where the mesh is cut from the fitted density."""

    surface_optical_depth: float = field(default=SURFACE_OPTICAL_DEPTH, metadata=_range(1e-6))
    """The surface is the level set of the marched field (what ``density.vol`` holds)
    where one voxel length of the fit's grid has this optical depth."""
    smooth_pairs: int = field(default=10, metadata=_range(0, 1000))
    """Taubin smoothing of the cut mesh, in shrink-and-inflate pairs
    (``mesh.taubin_smooth``), for the fit's mesh and the carving baseline's alike; 0: none."""


@dataclass(frozen=True)
class EvidenceConfig:
    """What to do with material that no observation needs (``fitting/evidence.py``)."""

    prune: bool = True
    """Remove the parts of the fitted solid whose removal leaves the training masks'
    error unchanged (floaters, pieces hidden in the object's own shadow)."""
    min_pixels_per_frame: float = field(default=0.25, metadata=_range(0.0))
    """A part stays when taking it out raises the squared training-mask error by at
    least this many pixels per training frame."""
    layer_voxels: float = field(default=6.0, metadata=_range(0.0))
    """Also test, by the same rule, the layers of the solid on each receiver: the solid
    within this many voxels of the plane, except under what stands higher (skirts and
    mounds on the floor). 0 tests parts only."""
    fill: bool = True
    """Then fill, piece by piece by the same rule, the space inside the carved hull that
    the result's own outline encloses from every training camera (``fitting/enclosed.py``):
    where the masks cannot tell a shell from a solid, the result is the solid."""
    refine_steps: int = field(default=0, metadata=_range(0))
    """After the edits, this many more steps of the last stage, at its final learning
    rate, from the edited grid, and then the edits once more. 0: none."""


@dataclass(frozen=True)
class ScoreConfig:
    """How a result is scored against a ground-truth mesh (``fitting/metrics.py``)."""

    surface_samples: int = field(default=SURFACE_SAMPLES, metadata=_range(100))
    """Points sampled on each surface for Chamfer distance and F-score."""
    iou_lattice: int = field(default=IOU_LATTICE, metadata=_range(8, 512))
    """Lattice points per axis over the ground truth's box (+ 10 %) for volumetric IoU."""


@dataclass(frozen=True)
class DepthStage:
    """One stage of the depth-map fit (``fitting/depth_map.py``)."""

    node_px: float = field(metadata=_range(0.25, 64.0))
    """Spacing of the depth map's nodes, in view pixels."""
    iterations: int = field(metadata=_range(0))
    """Optimiser steps."""
    tau: float = field(metadata=_range(1e-4, 10.0))
    """Softness of the horizon test, in units of slope (``model/depthmap.py``)."""
    sigma_px: float = field(metadata=_range(0.0))
    """Width of the signed-distance smoothing of the target masks, in view pixels."""
    samples: int = field(default=128, metadata=_range(2, 4096))
    """Samples along each ray to the light."""

    @property
    def label(self) -> str:
        """What the progress bar shows."""
        return f"depth map, nodes {self.node_px:g} px apart, σ={self.sigma_px:g}px"


@dataclass(frozen=True)
class DepthMapConfig:
    """The fit of one camera's depth map (``method = "depth_map"``)."""

    stages: tuple[DepthStage, ...] = (
        DepthStage(8.0, 300, 0.1, 2.0, 128), DepthStage(4.0, 300, 0.05, 1.0, 192),
        DepthStage(2.0, 300, 0.03, 0.5, 256), DepthStage(1.0, 300, 0.02, 0.5, 384))
    """The coarse-to-fine schedule."""
    lr: float = field(default=0.02, metadata=_range(1e-9))
    """Adam's step in heights (shares of the depth range) at the first stage; each stage's
    is scaled by its node spacing, so a step changes slopes alike at every stage."""
    lr_decay: float = field(default=0.1, metadata=_range(1e-6, 1.0))
    """Learning-rate factor reached at the end of each stage (linear decay)."""
    beta1: float = field(default=0.9, metadata=_range(0.0, 0.999999))
    """Adam's first-moment decay."""
    beta2: float = field(default=0.99, metadata=_range(0.0, 0.999999))
    """Adam's second-moment decay."""
    area_step: float = field(default=0.0, metadata=_range(0.0))
    """Size of a plain-gradient step down the surface's area after each Adam step, as a
    fraction of the learning rate where the area's gradient is at its RMS (as
    ``reg.area_step``): a lit surface is only bounded in slope by the masks (steeper than
    the light it would shadow itself), and among the surfaces they allow this prefers the
    least area; flat parts do not move."""
    slope_change: float = field(default=0.0, metadata=_range(0.0))
    """Weight of the mean change of slope from node to node in the loss
    (``DepthMapShadows.slope_change``): among the surfaces the masks allow it prefers the
    one made of the fewest planes."""
    refine_density_fit: bool = True
    """Where ``method = "auto"`` fits the density grid first (a floor is seen) and it
    predicts some of the held-out shadows, start the depth map from its depth and run only
    the finest stage."""
    finest_from_masks: bool = True
    """Skip the stages whose nodes are closer than the working pixel the masks call for
    (``data.max_thin_fraction``'s rule, ``frames.working_width`` from 32 px up): nodes
    finer than the masks' thinnest parts fit their pixels' aliasing, not the surface."""
    lights_per_step: int = field(default=2, metadata=_range(1))
    """Training frames (each all its pixels) per step."""
    mesh_resolution: int = field(default=128, metadata=_range(8, 512))
    """Lattice nodes per axis the solid under the surface is meshed and voxelised on."""


@dataclass(frozen=True)
class FitConfig:
    """Everything a fit needs."""

    method: str = field(default="auto",
                        metadata=_range(choices=("auto", "fit", "depth_map", "carve")))
    """``fit`` (optimise a density grid), ``depth_map`` (optimise the one camera's depth
    map, ``fitting/depth_map.py``), ``carve`` (conservative carving only) or ``auto``:
    for one camera looking straight down both ``fit`` and ``depth_map``, keeping the one
    whose own prediction of the held-out masks agrees better with them
    (``fitting/methods.py``), else ``fit``."""
    shadow_test: str = field(default="transmittance",
                             metadata=_range(choices=("transmittance", "depth")))
    """``transmittance`` or ``depth`` (the seed's test)."""
    seed: int = field(default=0, metadata=_range(0))
    """Random seed of the batches and jitter."""
    bounds: list | None = None
    """Explicit bounds ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` (overrides ``bounds_from``)."""
    bounds_from: str = field(default="auto", metadata=_range(choices=("auto", "dataset", "carve")))
    """``carve``: the box of a carved hull grown from the region the cameras see;
    ``dataset``: the dataset's ``bounds``; ``auto``: the dataset's if it has them, else carve."""
    data: DataConfig = field(default_factory=DataConfig)
    carve: CarveConfig = field(default_factory=CarveConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    reg: RegConfig = field(default_factory=RegConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    mesh: MeshConfig = field(default_factory=MeshConfig)
    evidence: EvidenceConfig = field(default_factory=EvidenceConfig)
    score: ScoreConfig = field(default_factory=ScoreConfig)
    depth_map: DepthMapConfig = field(default_factory=DepthMapConfig)
    stages: tuple[Stage, ...] = ()
    """The coarse-to-fine schedule."""
    compact_stages: tuple[Stage, ...] = ()
    """A cheaper schedule run instead of ``stages`` where the masks are compact (at most
    ``data.max_thin_fraction`` of their shadow pixels in parts narrower than two node
    spacings of its finest grid as the cameras see it: no legs, rods or wires that
    marching the grid as it is would lose; ``start.marched_as_grid_keeps``;
    :func:`schedule_for`); empty: always ``stages``. With several lights ``resolve`` sets
    it to ``several_lights_stages`` where a thin-mask schedule is set, else empties it.
    Setting ``stages`` in a config file drops it unless the file sets it too."""
    several_lights_stages: tuple[Stage, ...] = ()
    """The schedule run instead of ``stages`` when the dataset has several lights
    (:func:`resolve`); empty: ``stages``. Setting ``stages`` in a config file drops it
    unless the file sets it too."""
    several_lights_thin_stages: tuple[Stage, ...] = ()
    """With several lights, the schedule run instead of ``several_lights_stages`` where the
    masks are not compact at its finest grid (the test of ``compact_stages``): parts
    narrower than two of its node spacings, which a finer last stage keeps; empty:
    ``several_lights_stages`` always. Setting either schedule in a config file drops it
    unless the file sets it too."""
    eval_every: int = field(default=0, metadata=_range(0))
    """Also evaluate every n steps within a stage (anytime curves); 0: only at the end of
    each stage. Evaluation time is not counted in the recorded training time."""


def schedule_for(cfg: FitConfig, compact: bool) -> FitConfig:
    """``cfg`` with the schedule its fit runs as ``stages``: ``compact_stages`` where the
    masks are ``compact`` and that schedule is set, else ``stages``."""
    if compact and cfg.compact_stages:
        return dataclasses.replace(cfg, stages=cfg.compact_stages)
    return cfg


def marched_factor(cfg: FitConfig, stage: Stage | None = None) -> int:
    """How many times finer per axis than the fit's grid ``stage`` marches it (default:
    the last stage, what the fit ends on, is evaluated with and writes)."""
    if stage is None and cfg.stages:
        stage = cfg.stages[-1]
    return (stage.supersample if stage is not None else 0) or cfg.model.supersample


def shadow_config(cfg: FitConfig, stage: Stage | None = None, pixel: float = 0.0):
    """The forward model's settings for the marched grid of a fit's ``stage`` (default:
    the last, what the fit ends on and is evaluated with), with the masks' working pixels
    ``pixel`` world units wide at the box (``frames.pixel_length``; 0: not bounding the
    light maps).

    ``samples_per_voxel`` is per voxel of the fit's grid; the marched grid is
    :func:`marched_factor` times finer, so its per-voxel settings are scaled to keep the
    samples per world length, the shadow bias's world length and the light map's rays
    the same.
    """
    if stage is None and cfg.stages:
        stage = cfg.stages[-1]
    samples_per_voxel = stage.samples_per_voxel if stage is not None else \
        Stage.samples_per_voxel
    f = marched_factor(cfg, stage)
    base = ShadowConfig()
    return ShadowConfig(test=cfg.shadow_test, samples_per_voxel=samples_per_voxel / f,
                        shadow_bias_voxels=cfg.model.shadow_bias_voxels * f,
                        shadow_bias_max_voxels=cfg.model.shadow_bias_max_voxels * f,
                        shadow_bias_rule=cfg.model.shadow_bias_rule,
                        normal_blur_nodes=cfg.model.normal_blur_nodes,
                        light_res_factor=base.light_res_factor / f,
                        light_ray_spacing=pixel / cfg.model.light_rays_per_pixel
                        if pixel > 0 and cfg.model.light_rays_per_pixel > 0 else 0.0)
