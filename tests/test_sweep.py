"""Studies dispatch their fits one after another or through a local Ray, with the same
results, and resume from finished run folders either way."""

import functools
import json
import operator
import subprocess
import sys

import pytest

from shadowcarve.errors import ShadowcarveError
from shadowcarve.sweep import run_jobs

from .conftest import REPO

ray = pytest.importorskip("ray")  # a dev dependency: the CI has it

TINY = ("[data]\nimage_size = 16\nmin_image_size = 16\n[carve]\nresolution = 12\n"
        "iterations = 1\n[evidence]\nprune = false\n[score]\nsurface_samples = 5000\n"
        "[[stages]]\nresolution = 8\nsigma_px = 1.0\niterations = 2\nlr = 0.2\n")


def test_ray_and_sequential_give_the_same_results():
    triple = functools.partial(operator.mul, 3)
    assert list(run_jobs(triple, [1, 2, 5, 7])) == [(1, 3), (2, 6), (5, 15), (7, 21)]
    # In a process of its own: a Ray instance leaves helper processes that pytest's
    # strict warnings would report against whichever test runs next.
    code = ("import functools, operator\nfrom shadowcarve.sweep import run_jobs\n"
            "import ray\n"
            "out = sorted(run_jobs(functools.partial(operator.mul, 3), [1, 2, 5, 7], "
            "ray='auto', cpus=1))\n"
            "print(out, ray.is_initialized())\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    # The same results, and the Ray it started is shut down again.
    assert done.stdout.strip().splitlines()[-1] == "[(1, 3), (2, 6), (5, 15), (7, 21)] False"


def test_without_ray_installed_the_message_says_how(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(ShadowcarveError, match=r"pip install 'shadowcarve\[ray\]'"):
        list(run_jobs(abs, [1], ray="auto"))


def test_a_study_through_ray_resumes_sequentially(tmp_path):
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    argv = [sys.executable, "scripts/run_results.py", "--preset", "quick", "--scenes", "cuboid",
            "--config", str(toml), "--out", str(tmp_path / "runs")]
    with_ray = subprocess.run(argv + ["--ray", "auto", "--ray-cpus", "1"], cwd=REPO,
                              capture_output=True, text=True, check=False)
    assert with_ray.returncode == 0, with_ray.stderr[-2000:]
    metrics = tmp_path / "runs" / "cuboid" / "metrics.json"
    first = json.loads(metrics.read_text())
    assert first["fit"]["volumetric_iou"] >= 0 and "| cuboid |" in with_ray.stdout
    again = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, check=False)
    assert again.returncode == 0, again.stderr[-2000:]
    assert json.loads(metrics.read_text()) == first  # the finished run was not fitted again
    assert again.stdout == with_ray.stdout
