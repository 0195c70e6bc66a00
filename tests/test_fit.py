"""shadowcarve fit: presets, a known answer, resuming, bad input."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from shadowcarve.cli import main
from shadowcarve.elements import Bounds
from shadowcarve.errors import DatasetError, ShadowcarveError
from shadowcarve.fitting.config import marched_factor, schedule_for, shadow_config
from shadowcarve.fitting.configfile import difference, load_toml, merge
from shadowcarve.fitting.mesh import SURFACE_OPTICAL_DEPTH, extract
from shadowcarve.fitting.pipeline import run_fit
from shadowcarve.fitting.presets import PRESETS, resolve

from .conftest import sphere_dataset

#: Scoring against the ground truth on fewer points: a barely fitted mesh far from the
#: ground truth makes the Chamfer queries slow, and the tests need only its order.
SMALL_SCORE = {"surface_samples": 5000, "iou_lattice": 48}


def shrunk(preset):
    """A preset with every stage (of both schedules) and the refinement after the edits
    cut to 2 iterations, and small images."""
    base = PRESETS[preset]
    stages = [dict(s.__dict__, iterations=2) for s in base.stages]
    compact = [dict(s.__dict__, iterations=2) for s in base.compact_stages]
    refine = min(base.evidence.refine_steps, 2)
    return merge(base, {"stages": stages, "compact_stages": compact, "data": {"image_size": 16},
                        "evidence": {"refine_steps": refine},
                        "optim": {"start": "hull"}, "score": SMALL_SCORE,
                        "carve": {"resolution": 16, "iterations": 2}}, preset)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_preset_runs(preset, tiny, tmp_path):
    metrics = run_fit(tiny, tmp_path / "run", shrunk(preset))
    for name in ("mesh.ply", "density.npz", "density.vol", "config.toml", "metrics.json",
                 "metrics.jsonl", "loss.png", "masks.png", "meshes.png", "report.md",
                 "carve_mesh.ply"):
        assert (tmp_path / "run" / name).is_file(), name
    assert set(metrics["fit"]) >= {"mask_iou", "mesh_mask_iou", "pixel_error", "volumetric_iou",
                                   "chamfer", "fscore"}
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert written["method"] == "fit" and written["hull"]["start"] == "hull"
    # The tiny sphere's masks are compact: a preset with a compact schedule ran it.
    ran = load_toml(tmp_path / "run" / "config.toml")["stages"]
    expected = PRESETS[preset].compact_stages or PRESETS[preset].stages
    assert [s["supersample"] for s in ran] == [s.supersample for s in expected]
    refined = PRESETS[preset].evidence.refine_steps > 0  # a stage's time of its own
    assert len(written["time"]["stages_s"]) == len(expected) + refined
    assert ("refined" in written["prune"]) == refined


def test_carve_method_and_depth_test(tiny, tmp_path):
    cfg = merge(shrunk("quick"), {"method": "carve"}, "test")
    metrics = run_fit(tiny, tmp_path / "carve", cfg, renders=False)
    assert "fit" not in metrics and metrics["carve"]["volumetric_iou"] > 0
    cfg = merge(shrunk("quick"), {"shadow_test": "depth"}, "test")
    assert np.isfinite(run_fit(tiny, tmp_path / "depth", cfg, renders=False)["fit"]["mask_iou"])


def test_sphere_is_recovered(tmp_path):
    """A sphere under 8 lights, 24 views of 32 px, fitted at 16^3 then 32^3.

    The fit issue asks for volumetric IoU >= 0.9 here (measured 0.908 with the default
    shadow bias that follows the light's angle, 0.935 with a fixed 4-voxel bias; no
    binarisation, the surface-area step, the grid marched twice as fine and the mesh
    cut at sigma h = 0.1; carving alone 0.60). The schedule is its own
    (sigma 2 -> 1 px, 80 + 80 steps): the quick preset's sigma of 3 px is coarse for
    32 px images.
    """
    data = sphere_dataset(tmp_path)
    stages = [{"resolution": 16, "sigma_px": 2.0, "iterations": 80, "lr": 0.3},
              {"resolution": 32, "sigma_px": 1.0, "iterations": 80, "lr": 0.2}]
    cfg = merge(PRESETS["quick"], {"data": {"image_size": 32}, "carve": {"resolution": 32},
                                   "score": SMALL_SCORE, "stages": stages}, "test")
    metrics = run_fit(data, tmp_path / "run", cfg, renders=False)
    assert metrics["fit"]["volumetric_iou"] >= 0.9
    assert metrics["fit"]["volumetric_iou"] > metrics["carve"]["volumetric_iou"]
    assert metrics["fit"]["mask_iou"] > 0.8


@pytest.mark.parametrize(("cut", "area_step", "bias_max"), [
    ("stage boundary", 0.0, None), ("mid-stage", None, None), ("stage boundary", 0.0, 0.0),
    pytest.param("stage boundary", None, None, marks=pytest.mark.slow),
    pytest.param("mid-stage", 0.0, None, marks=pytest.mark.slow)])
def test_resume_gives_the_same_result(tiny, tmp_path, area_step, cut, bias_max):
    """A run interrupted (Ctrl-C) and resumed ends where an uninterrupted one does.

    Without the surface-area step, node by node, with the oblique shadow bias (the
    default, ``None``; a bias that jumped with the density's direction would send
    same-seed runs apart) and with the fixed one (0). With the step (the default,
    ``None``), same-seed runs end in one of two states a hundredth apart in raw value at
    a few dozen nodes, so those may differ. With the oblique bias, same-seed runs of the
    compact schedule (marched as the grid is) already differ at 0.2 % of the nodes by up
    to 0.26, so there the resume is held to the fine schedule; the fixed bias resumes
    through the compact one."""
    cfg = shrunk("default")
    if bias_max is None:
        cfg = merge(cfg, {"compact_stages": []}, "test")
    if bias_max is not None:
        cfg = merge(cfg, {"model": {"shadow_bias_max_voxels": bias_max}}, "test")
    if area_step is not None:
        cfg = merge(cfg, {"reg": {"area_step": area_step}}, "test")
    whole = run_fit(tiny, tmp_path / "whole", cfg, renders=False)

    def interrupt_stage(k, stage):
        if cut == "stage boundary" and k == 1:
            raise KeyboardInterrupt

    def interrupt_step(k, i, record):
        if cut == "mid-stage" and k == 1 and i == 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_fit(tiny, tmp_path / "cut", cfg, on_stage=interrupt_stage, on_step=interrupt_step,
                renders=False)
    assert not (tmp_path / "cut" / "metrics.json").exists()
    resumed = run_fit(tiny, tmp_path / "cut", cfg, resume=True, renders=False)
    a = np.load(tmp_path / "whole" / "density.npz")["raw"]
    b = np.load(tmp_path / "cut" / "density.npz")["raw"]
    # Same-seed whole runs differ by up to 0.01 in raw value at a few nodes (the parallel
    # sums' rounding, which Adam's normalised steps carry to nodes of tiny gradient);
    # one step more or less moves over half of the nodes by more than 0.01.
    diff = np.abs(a - b)
    assert np.mean(diff > 1e-2) < 1e-3  # at most 0.1 % of the nodes
    if area_step == 0.0:
        assert diff.max() < 0.05
    assert resumed["fit"]["mask_iou"] == pytest.approx(whole["fit"]["mask_iou"], abs=1e-3)
    assert (tmp_path / "cut" / "config.toml").read_text() == \
        (tmp_path / "whole" / "config.toml").read_text()


def test_the_sparse_path_fits_what_the_dense_path_fits(tiny, tmp_path):
    """A whole fit marched only where the occupancy says density can be (every step, the
    edits, the evaluation) ends where the fit over every cell does, to the same tolerance
    as two same-seed runs."""
    runs = {}
    for mode in ("always", "never"):
        cfg = merge(shrunk("quick"), {"model": {"sparse": mode}}, "test")
        runs[mode] = run_fit(tiny, tmp_path / mode, cfg, renders=False)
    a = np.load(tmp_path / "always" / "density.npz")["raw"]
    b = np.load(tmp_path / "never" / "density.npz")["raw"]
    diff = np.abs(a - b)
    assert np.mean(diff > 1e-2) < 1e-3 and diff.max() < 0.05
    assert runs["always"]["fit"]["mask_iou"] == pytest.approx(runs["never"]["fit"]["mask_iou"],
                                                              abs=1e-3)


def test_resume_is_refused_with_another_configuration(tiny, tmp_path, capsys):
    cfg = shrunk("quick")
    run_fit(tiny, tmp_path / "run", cfg, renders=False)
    before = (tmp_path / "run" / "config.toml").read_text()
    other = merge(cfg, {"seed": 5}, "test")
    with pytest.raises(ShadowcarveError, match="another configuration.*seed = 5"):
        run_fit(tiny, tmp_path / "run", other, resume=True, renders=False)
    assert (tmp_path / "run" / "config.toml").read_text() == before  # history kept
    # The CLI: a different preset is refused in one line with exit status 2.
    assert main(["fit", str(tiny), "--resume", "--out", str(tmp_path / "run"),
                 "--preset", "default"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another configuration" in err[0]
    # A checkpoint of another dataset or configuration is refused too.
    from shadowcarve.fitting.trainer import Trainer

    with pytest.raises(ShadowcarveError, match="another configuration or dataset"):
        Trainer.load(object.__new__(Trainer), tmp_path / "run" / "checkpoint.npz", "other")


def test_bad_inputs(tiny, tmp_path, capsys):
    with pytest.raises(DatasetError, match="is not a dataset"):
        run_fit(tmp_path, tmp_path / "run", shrunk("quick"), renders=False)
    broken = tmp_path / "broken"
    shutil.copytree(tiny, broken)
    obj = json.loads((broken / "transforms.json").read_text())
    obj["frames"][0]["w"] = 99
    (broken / "transforms.json").write_text(json.dumps(obj))
    with pytest.raises(DatasetError, match="expected 99x16"):
        run_fit(broken, tmp_path / "run", shrunk("quick"), renders=False)
    dark = tmp_path / "nolight"
    shutil.copytree(tiny, dark)
    obj = json.loads((dark / "transforms.json").read_text())
    obj["lights"] = []
    (dark / "transforms.json").write_text(json.dumps(obj))
    with pytest.raises(DatasetError, match="no light"):
        run_fit(dark, tmp_path / "run", shrunk("quick"), renders=False)
    empty = tmp_path / "empty"
    shutil.copytree(tiny, empty)
    from PIL import Image
    for mask in (empty / "masks").iterdir():
        Image.fromarray(np.zeros((16, 16), np.uint8)).save(mask)
    with pytest.raises(DatasetError, match="every mask is empty"):
        run_fit(empty, tmp_path / "run", shrunk("quick"), renders=False)
    with pytest.raises(ShadowcarveError, match="unknown preset"):
        resolve("fast")
    # the CLI: one line, exit 2, no traceback
    assert main(["fit", str(tmp_path / "missing.xml"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("shadowcarve: error:") and err.count("\n") == 1 and "Traceback" not in err


def test_config_precedence(tmp_path):
    toml = tmp_path / "c.toml"
    toml.write_text('seed = 7\nshadow_test = "depth"\n[optim]\nrays_per_batch = 1024\n')
    cfg = resolve("quick", toml, {"shadow_test": "transmittance"})
    assert cfg.seed == 7 and cfg.optim.rays_per_batch == 1024
    assert cfg.shadow_test == "transmittance"  # the flag beats the file
    assert cfg.stages == PRESETS["quick"].stages  # the preset fills the rest
    toml.write_text("[optim]\nbogus = 1\n")
    with pytest.raises(ShadowcarveError, match="unknown key"):
        resolve("quick", toml)


def test_presets_for_several_lights(tmp_path):
    one, several = resolve("default"), resolve("default", lights=8)
    assert (one.data.min_image_size, one.reg.area_step, one.model.supersample) == (128, 0.1, 2)
    assert (several.data.min_image_size, several.reg.area_step, several.model.supersample) == \
        (128, 0.0, 1)
    assert one.data.image_size == several.data.image_size == 0  # chosen from the masks
    # One light climbs to 48³ and ends there on sharper targets; several lights run their
    # own schedule (a long 48³ stage), with a 96³ finish where the masks have thin parts.
    default = PRESETS["default"]
    assert several.compact_stages == default.several_lights_stages != one.stages
    assert several.stages == default.several_lights_thin_stages
    assert several.stages[:-1] == several.compact_stages
    assert [st.resolution for st in several.stages] == [16, 48, 96]
    assert several.stages[-1].sigma_px * 96 == several.stages[-2].sigma_px * 48
    assert schedule_for(several, compact=True).stages == default.several_lights_stages
    assert schedule_for(several, compact=False).stages == default.several_lights_thin_stages
    assert [st.resolution for st in one.stages] == [16, 24, 32, 48, 48]
    assert one.stages[-1].sigma_px < one.stages[-2].sigma_px
    assert schedule_for(one, compact=True).stages == default.compact_stages
    quick, quick8 = resolve("quick"), resolve("quick", lights=8)
    assert (quick.data.min_image_size, quick8.data.min_image_size, quick8.model.supersample) == \
        (48, 128, 1)
    changes = difference(several, one)
    assert changes.pop("stages") == [dict(st.__dict__) for st in several.stages]
    assert changes.pop("compact_stages") == [dict(st.__dict__) for st in several.compact_stages]
    assert changes == {"reg.area_step": 0.0, "model.supersample": 1, "optim.shadow_tiles": 0.5}
    assert one.model.shadow_bias_max_voxels == several.model.shadow_bias_max_voxels == 12.0
    assert one.optim.shadow_tiles == 0.0
    assert quick8.stages == quick.stages and quick8.carve == quick.carve
    toml = tmp_path / "c.toml"
    toml.write_text("[data]\nimage_size = 64\n")  # the file still beats the preset
    cfg = resolve("best", toml, lights=2)
    assert (cfg.data.image_size, cfg.reg.area_step) == (64, 0.0)
    toml.write_text("[[stages]]\nresolution = 8\nsigma_px = 1.0\niterations = 2\nlr = 0.2\n")
    own = resolve("default", toml, lights=8)  # a schedule of one's own wins with any lights
    assert [st.resolution for st in own.stages] == [8] and own.several_lights_stages == ()
    assert own.compact_stages == own.several_lights_thin_stages == ()
    toml.write_text("[[several_lights_stages]]\nresolution = 8\nsigma_px = 1.0\n"
                    "iterations = 2\nlr = 0.2\n")
    own = resolve("default", toml, lights=8)  # so does a several-light schedule of one's own
    assert [st.resolution for st in own.stages] == [8] and own.compact_stages == ()


def test_cli_says_when_the_preset_is_for_several_lights(tiny, tmp_path, capsys):
    toml = tmp_path / "small.toml"
    toml.write_text("[carve]\nresolution = 16\n[score]\nsurface_samples = 5000\n"
                    "iou_lattice = 48\n[[stages]]\nresolution = 8\nsigma_px = 1.0\n"
                    "iterations = 2\nlr = 0.2\n")
    several = sphere_dataset(tmp_path / "ring", views=6, size=16)
    assert main(["fit", str(several), "--config", str(toml), "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "the dataset has 8 lights" in err and "reg.area_step = 0.0" in err
    assert "model.supersample = 1" in err
    assert "stages = 16³ → 48³ (16³ → 48³ → 96³ where the masks have parts thinner" in err
    # Six cameras: the start rule decides from the hull; the note says what it chose.
    start = json.loads((tmp_path / "a" / "metrics.json").read_text())["hull"]["start"]
    assert start in ("hull", "empty")
    assert ("the fit started from empty space" in err) == (start == "empty")
    assert "area_step = 0.0" in (tmp_path / "a" / "config.toml").read_text()
    assert main(["fit", str(tiny), "--config", str(toml), "--out", str(tmp_path / "b")]) == 0
    assert "the dataset has" not in capsys.readouterr().err
    assert "area_step = 0.1" in (tmp_path / "b" / "config.toml").read_text()


def test_a_box_carving_cannot_bound_starts_the_fit_from_empty_space(tmp_path):
    # Eleven training cameras. A box over all the floor they see leaves carving no lit
    # floor beside it to start from, so the hull is the whole box; started opaque in it
    # the fit would keep a slab wherever the masks are silent.
    one = '<emitter type="point"><point name="position" x="1.5" y="3" z="1"/></emitter>'
    data = sphere_dataset(tmp_path / "ds", views=12, size=16, lights=one)
    for half, start in ((0.6, "hull"), (1.5, "empty")):
        box = [[-half, 0.0, -half], [half, 2 * half, half]]
        cfg = merge(shrunk("quick"), {"bounds": box, "optim": {"start": "auto"}}, "test")
        run_fit(data, tmp_path / start, cfg, renders=False)
        hull = json.loads((tmp_path / start / "metrics.json").read_text())["hull"]
        assert hull["start"] == start and (hull["box_share"] > 0.9) == (start == "empty"), half
        report = (tmp_path / start / "report.md").read_text()
        assert ("Start: from empty space" in report) == (start == "empty")


def _stage_losses(tiny, out, model_supersample: int, stage_supersample: int) -> list:
    stage = {"resolution": 8, "sigma_px": 1.0, "iterations": 3, "lr": 0.2}
    cfg = merge(shrunk("quick"), {
        "model": {"supersample": model_supersample},
        "stages": [dict(stage, supersample=stage_supersample), stage]}, "test")
    run_fit(tiny, out, cfg, renders=False)
    steps = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    return [s["loss"] for s in steps if "loss" in s]


def test_a_stage_marches_at_its_own_supersampling(tiny, tmp_path):
    # A first stage marching as it is, in a fit that ends supersampled, takes the steps a
    # fit marching as it is throughout takes; the stage after it does not.
    mixed = _stage_losses(tiny, tmp_path / "mixed", 2, 1)
    plain = _stage_losses(tiny, tmp_path / "plain", 1, 0)
    fine = _stage_losses(tiny, tmp_path / "fine", 2, 0)
    assert len(mixed) == len(plain) == 6
    assert np.allclose(mixed[:3], plain[:3], rtol=1e-5)
    assert not np.allclose(mixed[:3], fine[:3], rtol=1e-3)
    assert not np.allclose(mixed[3:], plain[3:], rtol=1e-3)
    cfg = merge(PRESETS["default"], {"stages": [
        {"resolution": 16, "sigma_px": 3.0, "iterations": 1, "lr": 0.3, "supersample": 1},
        {"resolution": 48, "sigma_px": 1.0, "iterations": 1, "lr": 0.2}]}, "test")
    assert [marched_factor(cfg, s) for s in cfg.stages] == [1, 2] and marched_factor(cfg) == 2
    first, last = shadow_config(cfg, cfg.stages[0]), shadow_config(cfg)
    assert first.samples_per_voxel == 2 * last.samples_per_voxel  # per marched voxel
    assert 2 * first.shadow_bias_voxels == last.shadow_bias_voxels
    # The light rays' spacing is a world length, a fraction of the masks' pixel at any grid.
    pixel = 0.03
    assert shadow_config(cfg, cfg.stages[0], pixel).light_ray_spacing == \
        shadow_config(cfg, pixel=pixel).light_ray_spacing == pixel / cfg.model.light_rays_per_pixel
    assert last.light_ray_spacing == 0.0  # no pixel given: no bound


def test_a_stage_keeps_the_targets_of_the_stages_still_to_run(tiny):
    # A frame set's worth of smoothed masks per width: a finished stage's go.
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.trainer import Trainer

    ds = load_dataset(tiny)
    stages = [{"resolution": 8, "sigma_px": s, "iterations": 1, "lr": 0.2}
              for s in (2.0, 1.0, 1.0, 0.5)]
    cfg = merge(shrunk("quick"), {"stages": stages}, "test")
    frames = load_frames(ds, 16, cfg.data.holdout_every)
    trainer = Trainer(frames, ds.lights, ds.receivers, ds.bounds, cfg, None)
    kept = []
    for k in range(len(stages)):
        trainer.run_stage(k)
        kept.append(sorted(trainer._targets))
    trainer.refine(1)
    kept.append(sorted(trainer._targets))
    assert kept == [[0.5, 1.0, 2.0], [0.5, 1.0], [0.5, 1.0], [0.5], [0.5]]


def test_views_and_eval_every(tiny, tmp_path):
    cfg = merge(shrunk("quick"), {"data": {"views": 3, "image_size": 16}, "eval_every": 1,
                                  "stages": [{"resolution": 8, "sigma_px": 1.0,
                                              "iterations": 3, "lr": 0.2}]}, "test")
    run_fit(tiny, tmp_path / "run", cfg, renders=False)
    evals = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text()
             .splitlines() if '"eval"' in line]
    assert [e["step"] for e in evals] == [1, 2, 3]
    times = [e["time"] for e in evals]
    assert times == sorted(times) and all("volumetric_iou" in e for e in evals)


def test_outline_pixels_all_see_the_object(tmp_path):
    """Every pixel marked as certainly seeing the object does see the sphere (exact rays)."""
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.carve import carve
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.silhouette import object_pixels
    from shadowcarve.fitting.start import clip_to_receivers

    one = '<emitter type="point"><point name="position" x="1.5" y="3" z="1"/></emitter>'
    ds = load_dataset(sphere_dataset(tmp_path, views=24, size=32, lights=one))
    frames = load_frames(ds, 32, 10)
    bounds = clip_to_receivers(ds.bounds, ds, frames)
    hull = carve(frames, ds.lights, ds.receivers, bounds, 32, 20)
    marked = object_pixels(frames, ds.lights, ds.receivers, bounds, hull)
    origins, directions = frames.rays()
    rays = (frames.frame_camera[:, None] * frames.n_pixels
            + np.arange(frames.n_pixels)).reshape(marked.shape)[marked]
    # Ray-sphere test against the ball of radius 0.4 at (0, 0.5, 0).
    oc = origins[rays] - np.array([0.0, 0.5, 0.0])
    b = np.sum(oc * directions[rays], axis=1)
    disc = b**2 - (np.sum(oc**2, axis=1) - 0.4**2)
    assert marked.sum() > 20
    assert np.all(disc > 0)
    assert not marked[~frames.train].any()


def read_vol(path) -> np.ndarray:
    """A one-channel float32 gridvolume file's values, [z, y, x]."""
    raw = Path(path).read_bytes()
    nx, ny, nz = np.frombuffer(raw[8:20], "<i4")
    return np.frombuffer(raw[48:], "<f4").reshape(nz, ny, nx)


def test_mesh_is_cut_at_the_configured_level(tiny, tmp_path):
    base = run_fit(tiny, tmp_path / "a", shrunk("quick"), renders=False)
    assert base["surface_optical_depth"] == SURFACE_OPTICAL_DEPTH
    # The mesh is the level set of the marched field, which density.vol holds.
    bounds = Bounds.from_json(base["bounds"])
    pairs = shrunk("quick").mesh.smooth_pairs
    assert pairs > 0
    marched = extract(read_vol(tmp_path / "a" / "density.vol"), bounds, base["density_level"],
                      smooth_pairs=pairs)
    mesh = trimesh.load(tmp_path / "a" / "mesh.ply", force="mesh")
    assert len(mesh.faces) > 100 and mesh.volume == pytest.approx(marched.volume, rel=1e-6)
    half = 0.5 * SURFACE_OPTICAL_DEPTH
    cfg = merge(shrunk("quick"), {"mesh": {"surface_optical_depth": half}}, "test")
    lower = run_fit(tiny, tmp_path / "b", cfg, renders=False)
    assert lower["density_level"] == pytest.approx(base["density_level"] * 0.5)
    assert lower["surface_optical_depth"] == half
    with pytest.raises(ShadowcarveError):
        merge(shrunk("quick"), {"mesh": {"surface_optical_depth": 0.0}}, "test")


def test_batched_prediction_and_targets_match_one_at_a_time(tmp_path):
    """Evaluation predicts the frames of a light together and smooths every stage's
    targets in one pass; both must give exactly what one frame / one width at a time gives."""
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.evaluate import predict_frames
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.model.grid import DensityGrid
    from shadowcarve.model.shadow import ShadowModel

    root = sphere_dataset(tmp_path, views=6, size=24)
    ds = load_dataset(root)
    grid = DensityGrid(ds.bounds, 8, np.random.default_rng(0).normal(size=(8,) * 3))
    model = ShadowModel(ds.lights, ds.receivers, ds.bounds)
    frames = list(range(0, len(ds.frames), 3))
    assert len({ds.frames[i].light_index for i in frames}) > 1
    together = predict_frames(model, grid, ds, frames)
    for i, pred in zip(frames, together):
        np.testing.assert_array_equal(pred, predict_frames(model, grid, ds, [i])[0])
    fs = load_frames(ds, 12, 0)
    many = fs.targets_for([2.0, 0.0, 1.0])
    for sigma in (2.0, 0.0, 1.0):
        np.testing.assert_array_equal(many[sigma], fs.targets(sigma))


@pytest.mark.parametrize("overrides, message", [
    ({"data": {"image_size": "96"}}, "data.image_size must be int, not str"),
    ({"data": {"image_size": -1}}, "data.image_size must be >= 0"),
    ({"optim": {"init_opacity": 1.5}}, "optim.init_opacity must be <= 0.999"),
    ({"reg": {"hull": 1}}, "reg.hull must be bool"),
    ({"method": "sculpt"}, "method must be one of"),
    ({"stages": [{"resolution": 16, "sigma_px": 1.0, "iterations": 5}]}, r"needs \['lr'\]"),
    ({"stages": [{"resolution": 16.5, "sigma_px": 1.0, "iterations": 5, "lr": 0.1}]},
     r"stages\[0\].resolution must be int"),
    ({"bounds": [[0, 0, 0], [1, -1, 1]]}, "bounds must be"),
    ({"mesh": {"source": "nodes"}}, "unknown key"),
    ({"data": 3}, "data must be a table"),
    ({"depth_map": {"stages": [{"node_px": 4.0, "iterations": 5, "tau": 0.1}]}},
     r"depth_map.stages\[0\] needs \['sigma_px'\]"),
    ({"depth_map": {"stages": {"node_px": 4.0}}}, "depth_map.stages must be a list"),
])
def test_config_values_are_checked_against_their_fields(overrides, message):
    with pytest.raises(ShadowcarveError, match=message) as caught:
        merge(PRESETS["quick"], overrides, "here")
    assert "\n" not in str(caught.value) and str(caught.value).startswith("here: ")


def test_ints_are_taken_where_floats_are_expected():
    cfg = merge(PRESETS["quick"], {"optim": {"init_opacity": 0}, "reg": {"tv": 0}}, "here")
    assert cfg.optim.init_opacity == 0.0 and isinstance(cfg.reg.tv, float)


def test_depth_map_settings_survive_the_run_folder(tmp_path):
    from shadowcarve.fitting.configfile import load_toml, save_toml

    stages = [{"node_px": 4.0, "iterations": 7, "tau": 0.1, "sigma_px": 1.0, "samples": 32}]
    cfg = merge(PRESETS["quick"], {"method": "depth_map", "depth_map": {"stages": stages}},
                "here")
    save_toml(cfg, tmp_path / "config.toml")
    again = merge(PRESETS["quick"], load_toml(tmp_path / "config.toml"), "file")
    assert again == cfg and again.depth_map.stages[0].iterations == 7


def test_depth_map_needs_one_camera(tiny, tmp_path):
    cfg = merge(shrunk("quick"), {"method": "depth_map"}, "test")
    with pytest.raises(DatasetError, match="needs one camera"):
        run_fit(tiny, tmp_path / "run", cfg, renders=False)


def test_the_refinement_runs_after_the_edits_and_edits_again(tiny, tmp_path):
    """``evidence.refine_steps`` more steps of the last stage from the edited grid, then the
    edits once more: its steps follow the schedule's in the history, and the record keeps
    the first edits beside the second."""
    cfg = merge(shrunk("quick"), {"evidence": {"refine_steps": 3}}, "test")
    metrics = run_fit(tiny, tmp_path / "run", cfg, renders=False)
    refined = metrics["prune"]["refined"]
    assert refined["steps"] == 3 and "fill" in refined["first"]
    assert metrics["prune"]["changed"]  # so the refined grid is scored, not the schedule's end
    assert "volumetric_iou" in refined["first"]["numbers"]  # the first edits, scored
    assert "volumetric_iou" in metrics["prune"]["before"]  # and the schedule's end
    steps = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text()
             .splitlines() if '"kind": "step"' in line]
    ran = len(load_toml(tmp_path / "run" / "config.toml")["stages"])
    assert [s["step"] for s in steps if s["stage"] == ran] == [0, 1, 2]
    assert len(metrics["time"]["stages_s"]) == ran + 1
