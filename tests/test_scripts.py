"""The study scripts run (their quick modes) and their helpers are right."""

import csv
import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest

from .conftest import REPO


def load(name):
    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while they are built
    spec.loader.exec_module(module)
    return module


def test_pareto_keeps_only_runs_nothing_beats():
    avt = load("accuracy_vs_time")
    rows = [{"name": n, "fit_s": t, "volumetric_iou": q}
            for n, t, q in [("a", 10, 0.5), ("b", 5, 0.6), ("c", 20, 0.7), ("d", 30, 0.65),
                            ("e", 5, 0.4)]]
    assert [r["name"] for r in avt.pareto(rows)] == ["b", "c"]


def test_every_sweep_configuration_is_a_valid_config():
    from shadowcarve.fitting.configfile import merge
    from shadowcarve.fitting.presets import PRESETS

    avt = load("accuracy_vs_time")
    for knob, value, overrides in avt.full_sweep() + avt.quick_sweep():
        merge(PRESETS["default"], overrides, f"{knob}={value}")


def test_no_sweep_row_repeats_the_base():
    """With several lights the default has SEVERAL_LIGHTS's values, so those rows would
    repeat the base; they become the one-light values, and every row differs. With one
    light every row of the full sweep differs too."""
    from shadowcarve.fitting.configfile import merge, to_dict
    from shadowcarve.fitting.presets import resolve

    avt = load("accuracy_vs_time")
    one, several = avt.small_sweep(1), avt.small_sweep(8)
    names = [f"{k}={v}" for k, v, _ in several]
    assert len(several) == len(one) + 1  # three one-light values replace two rows
    assert "area_step=0.1" in names
    assert "shadow_tiles=0.0" in names
    assert "area_step=0" not in names
    assert "supersample=2" in names and "supersample=1" not in names
    default = resolve("default", lights=8)
    base = to_dict(default)
    for knob, value, overrides in several:
        if knob in ("base", "preset", "seed"):
            continue
        changed = to_dict(merge(default, overrides, knob))
        assert changed != base, f"{knob}={value} repeats the base"
    # The bunny's full sweep with one light: no row repeats the default either (its
    # stage-count rows are built around whatever the default's schedule is).
    default = resolve("default")
    base = to_dict(default)
    rows = avt.full_sweep()
    assert {v for k, v, _ in rows if k == "stages"} == {"1", "3", "4"}
    for knob, value, overrides in rows:
        if knob not in ("base", "preset", "seed"):
            changed = to_dict(merge(default, overrides, knob))
            assert changed != base, f"{knob}={value} repeats the base"


@pytest.mark.slow  # three quick fits of the cuboid: 82 s warm on a slow day, the suite's longest
def test_quick_sweep_runs_end_to_end(tmp_path):
    done = subprocess.run([sys.executable, "scripts/accuracy_vs_time.py", "--quick",
                           "--scenes", "cuboid", "--out", str(tmp_path)],
                          cwd=REPO, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    with open(tmp_path / "accuracy_vs_time.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["name"] for r in rows] == ["base=quick", "resolution=16", "shadow_test=depth"]
    assert all(0 < float(r["volumetric_iou"]) <= 1 and float(r["fit_s"]) > 0 for r in rows)
    assert (tmp_path / "accuracy_vs_time.png").stat().st_size > 10_000
    assert "cuboid frontier:" in done.stdout


@pytest.mark.slow
def test_scaling_measures_a_point(tmp_path):
    done = subprocess.run([sys.executable, "scripts/scaling.py", "--axis", "grid", "--values",
                           "8", "16", "--steps", "2", "--out", str(tmp_path / "s.jsonl")],
                          cwd=REPO, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert "grid: setup_s ~ grid^" in done.stdout


@pytest.mark.slow
def test_scaling_starts_from_a_fitted_grid(tmp_path):
    """--start fitted refines the checkpoint's grid, upsampled: density in half the box
    occupies fewer cells than density everywhere."""
    shares = []
    for half in (False, True):
        raw = np.full((8, 8, 8), -2.0, np.float32)
        if half:
            raw[:, :, 4:] = -30.0
        checkpoint = tmp_path / f"checkpoint{int(half)}.npz"
        np.savez(checkpoint, raw=raw.ravel(), res=8)
        out = tmp_path / f"s{int(half)}.jsonl"
        done = subprocess.run([sys.executable, "scripts/scaling.py", "--axis", "grid",
                               "--values", "16", "--steps", "2", "--sparse", "always",
                               "--supersample", "1", "--start", "fitted",
                               "--checkpoint", str(checkpoint), "--out", str(out)],
                              cwd=REPO, capture_output=True, text=True, check=False)
        assert done.returncode == 0, done.stderr
        (row,) = [json.loads(line) for line in out.read_text().splitlines()]
        assert row["start"] == "fitted" and row["grid"] == 16
        shares.append(row["occupied"])
    assert shares[1] < 0.8 * shares[0]


def test_one_light_ambiguity_gives_the_same_masks(tmp_path):
    """The cuboid grown toward its light casts the same masks (scripts/ambiguity.py)."""
    out = tmp_path / "ambiguity.json"
    done = subprocess.run([sys.executable, "scripts/ambiguity.py", "--scale", "0.8",
                           "--json", str(out)], cwd=REPO, capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stderr
    (row,) = json.loads(out.read_text())
    assert row["differing_fraction"] < 1e-4
    assert row["volumetric_iou_vs_truth"] < 0.5
    assert row["best_iou_on_both"] < 0.95


@pytest.fixture(scope="module")
def sphere_run(tmp_path_factory):
    """A quick fit of a small sphere dataset (no renders): its folder and metrics."""
    from shadowcarve.fitting.pipeline import run_fit

    from .test_fit import shrunk, sphere_dataset

    folder = tmp_path_factory.mktemp("sphere_run")
    data = sphere_dataset(folder, views=8, size=16)
    return folder / "run", run_fit(data, folder / "run", shrunk("quick"), renders=False)


def test_mesh_levels_recuts_a_fit(sphere_run):
    """scripts/mesh_levels.py re-cuts a finished fit at the given levels, with GT metrics."""
    run, _ = sphere_run
    done = subprocess.run([sys.executable, "scripts/mesh_levels.py", "--optical-depths", "0.1,0.7",
                           str(run), str(run)], cwd=REPO, capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stderr
    *runs, mean = done.stdout.strip().splitlines()[-3:]
    assert runs[0] == runs[1]
    assert runs[0].startswith("run: 0.1: IoU ") and " | 0.7: IoU " in runs[0]
    # Over two copies of one run, the mean and the worst are that run's numbers.
    iou = runs[0].split("IoU ")[1].split()[0]
    assert mean.startswith(f"mean over 2 runs: 0.1: IoU {iou} (worst {iou})"), mean


def test_grid_ceiling_scores_the_truth_on_the_fits_grid(sphere_run):
    """scripts/grid_ceiling.py: the fit's row is the run's numbers, and a sphere voxelised on
    the fit's grid scores near 1 (better on a finer grid)."""
    run, metrics = sphere_run
    done = subprocess.run([sys.executable, "scripts/grid_ceiling.py", "--json", str(run),
                           "--res", "64"], cwd=REPO, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    row = json.loads(done.stdout.strip().splitlines()[-1])
    assert row["fit"]["volumetric_iou"] == pytest.approx(metrics["fit"]["volumetric_iou"])
    own = row[str(row["res"])]
    assert 0.85 < own["volumetric_iou"] < row["64"]["volumetric_iou"] + 0.01
    assert row["64"]["volumetric_iou"] > 0.95


def test_oracle_masks_marches_the_truth_as_the_run_did(sphere_run):
    """scripts/oracle_masks.py --run: the fit's own held-out mask IoU beside the truth's,
    which for a sphere the forward model predicts well, as the run marched it and twice as
    fine, with a summary line per marched factor."""
    run, metrics = sphere_run
    done = subprocess.run([sys.executable, "scripts/oracle_masks.py", "--run", str(run),
                           "--optical-depth", "4", "--marched-factor", "1", "2"], cwd=REPO,
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    records = [json.loads(line) for line in lines[:2]]
    assert [r["marched_factor"] for r in records] == [1, 2]
    for r in records:
        assert r["fit_mask_iou"] == pytest.approx(metrics["fit"]["mask_iou"], abs=1e-4)
        assert r["mask_iou"] > 0.75
    assert lines[2].startswith("res ") and "marched x1: truth" in lines[2]
    assert "marched x2: truth" in lines[3] and "of 1" in lines[3]


def test_fit_from_truth_starts_at_the_truth(sphere_run, tmp_path):
    """scripts/fit_from_truth.py with no steps returns the voxelised truth itself, where the
    fit it stands beside starts empty (this dataset has too few cameras to trust a hull)."""
    run, metrics = sphere_run
    data = json.loads((run / "metrics.json").read_text())["dataset"]
    scores = {}
    for start in ("truth", "hull"):
        done = subprocess.run([sys.executable, "scripts/fit_from_truth.py", data, "--out",
                               str(tmp_path / start), "--start", start, "--res", "16",
                               "--steps", "0"], cwd=REPO, capture_output=True, text=True,
                              check=False)
        assert done.returncode == 0, done.stderr
        scores[start] = json.loads(done.stdout.strip().splitlines()[-1])
    assert scores["truth"]["volumetric_iou"] > 0.6 and scores["truth"]["mask_iou"] > 0.6
    assert scores["hull"]["volumetric_iou"] == 0.0


def _box_shell(n: int, wall: int, open_side: str) -> tuple[np.ndarray, np.ndarray]:
    """A box's walls ``wall`` nodes thick on an n^3 grid standing on its floor (y = 0), one
    side (``top`` or ``bottom``) open: the solid and its inside, bool [z, y, x]."""
    solid = np.zeros((n, n, n), bool)
    lo, hi = n // 4, 3 * n // 4
    solid[lo:hi, 0:n // 2, lo:hi] = True
    inside = np.zeros_like(solid)
    ylo, yhi = (wall, n // 2) if open_side == "top" else (0, n // 2 - wall)
    inside[lo + wall:hi - wall, ylo:yhi, lo + wall:hi - wall] = True
    return solid & ~inside, inside


def test_unseen_empty_is_a_domes_inside_and_not_a_cups():
    """scripts/unseen_fill.py: under an upturned box on the floor, cameras around it and a
    light above, the box's inside and nothing else is hidden from every camera and shaded;
    the same box open at the top is lit inside, so nothing is."""
    from shadowcarve.cameras import Intrinsics, look_at
    from shadowcarve.elements import Light

    unseen_fill = load("unseen_fill")
    n = 32
    lo, spacing = np.array([-1.0, 0.0, -1.0]), np.full(3, 2.0 / n)
    intr = Intrinsics(w=64, h=64, fl_x=80.0, fl_y=80.0, cx=32.0, cy=32.0)
    target = np.array([0.0, 0.5, 0.0])

    def orbit(elevation):
        return [look_at(target + 5 * np.array([np.cos(a) * np.cos(elevation), np.sin(elevation),
                                               np.sin(a) * np.cos(elevation)]), target, (0, 1, 0))
                for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)]

    light = [Light("point", position=(0.3, 5.0, 0.2))]
    dome, inside = _box_shell(n, 3, "bottom")
    unseen = unseen_fill.unseen_empty(dome, lo, spacing, orbit(0.5), intr, light)
    assert inside.sum() > 500
    assert np.array_equal(unseen, inside)
    cup, cup_inside = _box_shell(n, 3, "top")
    assert not unseen_fill.unseen_empty(cup, lo, spacing, orbit(0.5), intr, light).any()
    # Lit from below, the cup's inside is dark: cameras high enough to see its bottom
    # leave nothing unseen, cameras too low to see it leave its bottom so.
    sun = [Light("directional", direction=(0.0, 1.0, 0.0))]
    assert not unseen_fill.unseen_empty(cup, lo, spacing, orbit(1.2), intr, sun).any()
    low = unseen_fill.unseen_empty(cup, lo, spacing, orbit(0.5), intr, sun)
    assert low.any() and not (low & ~cup_inside).any()
    assert low[:, 3, :].sum() > low[:, 12, :].sum()


def test_unseen_fill_recuts_a_run_as_the_fit_did(sphere_run):
    """scripts/unseen_fill.py on a fitted sphere: before filling, the re-cut mesh scores
    the run's own numbers; a solid sphere hides no empty space."""
    run, metrics = sphere_run
    done = subprocess.run([sys.executable, "scripts/unseen_fill.py", "--json", str(run)],
                          cwd=REPO, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    row = json.loads(done.stdout.strip().splitlines()[-1])
    for key in ("volumetric_iou", "chamfer", "fscore"):
        assert row["before"][key] == pytest.approx(metrics["fit"][key], abs=1e-6)
    assert row["filled_share_of_solid"] < 0.01


def test_upsample_jump_evaluates_a_fit_and_its_upsampled_grid(sphere_run):
    """scripts/upsample_jump.py: one line per resolution, the fitted one first."""
    run, metrics = sphere_run
    done = subprocess.run([sys.executable, "scripts/upsample_jump.py", str(run), "--res", "48"],
                          cwd=REPO, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    lines = [json.loads(x) for x in done.stdout.strip().splitlines()]
    assert [x["res"] for x in lines] == [32, 48] and lines[0]["fitted_at"] == 32
    # As fitted, the script reproduces the fit's own held-out evaluation.
    assert lines[0]["mask_iou"] == pytest.approx(metrics["fit"]["mask_iou"], abs=1e-3)


def test_visual_hull_of_a_sphere_converges_to_the_sphere(tmp_path):
    """scripts/visual_hull.py: the hull of 22 outlines closes in on the ball as pixels shrink."""
    from .test_fit import sphere_dataset

    data = sphere_dataset(tmp_path, views=24, size=64)
    done = subprocess.run([sys.executable, "scripts/visual_hull.py", str(data), "--image-size",
                           "16", "32", "64"], cwd=REPO, capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stderr
    rows = [line.split() for line in done.stdout.strip().splitlines()]
    iou = [float(w[w.index("IoU") + 1].rstrip(",")) for w in rows]
    recall = [float(w[-1]) for w in rows]
    # Pixel-centre sampling loses about half a pixel of outline, less at finer pixels; a
    # wrong projection (flipped v, a camera looking the wrong way) would carve the ball away.
    assert recall == sorted(recall) and iou == sorted(iou)
    assert recall[-1] > 0.93 and 0.9 < iou[-1] < 0.99


def test_side_by_side_turns_a_peer_map_to_the_truth_orientation():
    import numpy as np

    sbs = load("deepshadow_side_by_side")
    truth = np.random.default_rng(0).random((6, 6))
    for stored, name in ((truth, "as is"), (truth.T, "transposed"),
                         (truth[::-1], "flipped up-down"), (truth[:, ::-1], "flipped left-right")):
        turn, how, err = sbs.oriented(stored, truth)
        assert how == name and err == 0.0
        np.testing.assert_array_equal(turn(stored), truth)


def test_visible_parts_a_lone_ball_is_all_its_shadow(tiny):
    """The whole mesh reproduces the masks it was rendered into, and taking out its only
    part changes exactly its shadow pixels."""
    out = load("visible_parts").visible_parts(tiny)
    assert out["mismatch_px_per_frame"] < 0.5 and out["shadow_px_per_frame"] > 5
    (part,) = out["parts"]
    assert part["changed_px_per_frame"] > 0.9 * out["shadow_px_per_frame"]


def test_normal_error_floor_of_a_plane_is_zero_and_a_step_is_found():
    from shadowcarve.cameras import Intrinsics

    floor = load("normal_error_floor")
    intr = Intrinsics(w=32, h=32, fl_x=40.0, fl_y=40.0, cx=16.0, cy=16.0)
    v, u = np.mgrid[0:32, 0:32]
    plane = 2.0 + 0.01 * u + 0.005 * v
    inner = np.zeros((32, 32), bool)
    inner[4:-4, 4:-4] = True  # blurring and resizing change the border rows
    table, share = floor.rows(plane, inner, intr)
    assert share == 0.0
    assert max(normal for _, _, normal, _, _ in table) < 0.5
    step = np.where(u < 16, 2.0, 2.5)
    marked = floor.step_pixels(step)
    assert marked[:, 14:18].all() and not marked[:, :13].any() and not marked[:, 19:].any()
    assert floor.coarsened(step, 2).shape == step.shape


def test_overhead_table_has_a_row_per_entry_and_the_mean_and_worst():
    overhead = load("validate_overhead")
    entries = [overhead.Relief(0), overhead.Relief(1)]
    runs = [{"method": "depth_map", "time": {"total_s": t}, "carve": {"volumetric_iou": 0.1},
             "fit": {"volumetric_iou": iou, "fscore": 0.5, "mask_iou": 0.8},
             "view": {name: {"depth_error": d, "normal_error_deg": n}
                      for name, d, n in (("fit", d, n), ("carve", 0.5, 30.0),
                                         ("flat floor", 0.6, 40.0))}}
            for t, iou, d, n in ((10.0, 0.2, 0.1, 10.0), (30.0, 0.4, 0.3, 20.0))]
    lines = overhead.rows_table(list(zip(entries, runs))).splitlines()
    assert len(lines) == 2 + 2 + 2
    assert lines[2].startswith("| relief_0 | depth_map | 0.100 / 0.500 / 0.600 | 10.0 / 30.0")
    assert "| **mean** | | 0.200 / 0.500 / 0.600 | 15.0 / 30.0 / 40.0 | 0.300 / 0.100" in lines[4]
    assert "| **worst** | | 0.300 / 0.500 / 0.600 | 20.0 / 30.0 / 40.0 | 0.200 / 0.100" in lines[5]


def test_dense_parts_times_each_part():
    done = subprocess.run([sys.executable, "scripts/bench_dense_parts.py", "8", "--repeats",
                           "1"], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert done.returncode == 0, done.stderr
    row = done.stdout.strip().splitlines()[-1].split("|")
    assert row[1].strip() == "8³" and all(float(x) >= 0 for x in row[2:4])


def _run_with_extra_box(folder, data, lo, hi):
    """A run folder whose mesh is the dataset's truth and a box from ``lo`` to ``hi``."""
    import trimesh

    meta = json.loads((data / "transforms.json").read_text())
    truth = trimesh.load(data / meta["gt_mesh_path"], force="mesh")
    box = trimesh.creation.box(bounds=[lo, hi])
    folder.mkdir()
    trimesh.util.concatenate([truth, box]).export(folder / "mesh.ply")
    (folder / "metrics.json").write_text(json.dumps({"dataset": str(data)}))
    return folder


def test_excess_shadows_tells_material_the_masks_cannot_see_from_material_they_can(
        tiny, tmp_path):
    """Beside the ball, on floor the light reaches, a block casts a shadow the cameras see;
    a slab under the ball lies in its shadow, unseen; a post behind the ball, in its shadow
    too, stands dark against lit floor (the light is at (1.5, 3, 1))."""
    excess = load("excess_shadows")
    rows = {name: excess.classify(_run_with_extra_box(tmp_path / name, tiny, lo, hi))
            for name, lo, hi in [("beside", (0.15, 0.3, -0.46), (0.46, 0.45, -0.3)),
                                 ("under", (-0.4, 0.03, -0.3), (-0.2, 0.08, -0.1)),
                                 ("post", (-0.46, 0.03, -0.46), (-0.36, 0.6, -0.36))]}
    for row in rows.values():
        assert sum(row[c] for c in excess.CLASSES) == pytest.approx(1.0)
        assert 0 < row["excess"] < 0.2
    assert rows["beside"]["seen"] > 0.8
    assert rows["under"]["in shadow"] > 0.9
    assert rows["post"]["outlined"] > 0.4
