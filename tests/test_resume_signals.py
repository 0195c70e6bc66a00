"""A fit killed in a subprocess (SIGINT, or SIGKILL with no chance to clean up), at a stage
boundary or mid-stage, and resumed with ``--resume``, ends with the grid of an uninterrupted
run of the same seed, for ``quick`` and ``default``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

#: Each preset's stages, cut short so a fit takes seconds; the area step and the oblique
#: shadow bias are off because with either same-seed runs are not bitwise stable (the
#: parallel sums' rounding differs from run to run; tests/test_fit.py, docs/fit.md step 5).
SMALL = {"quick": "[[stages]]\nresolution = 8\nsigma_px = 2.0\niterations = 40\nlr = 0.3\n"
                  "[[stages]]\nresolution = 12\nsigma_px = 1.0\niterations = 300\nlr = 0.2\n",
         "default": "[[stages]]\nresolution = 8\nsigma_px = 2.0\niterations = 40\nlr = 0.3\n"
                    "[[stages]]\nresolution = 16\nsigma_px = 1.0\niterations = 300\nlr = 0.2\n"}
COMMON = ("[reg]\narea_step = 0.0\n[model]\nshadow_bias_max_voxels = 0.0\n"
          "[carve]\nresolution = 16\niterations = 2\n"
          "[score]\nsurface_samples = 5000\niou_lattice = 48\n")


def _fit(tiny, out, preset, toml, resume=False):
    argv = [sys.executable, "-m", "shadowcarve", "fit", str(tiny), "--out", str(out),
            "--no-renders"]
    argv += ["--resume"] if resume else ["--preset", preset, "--config", str(toml)]
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_for(path, proc, timeout=240.0):
    start = time.monotonic()
    while not path.exists():
        if proc.poll() is not None or time.monotonic() - start > timeout:
            raise AssertionError(f"{path} never appeared: {proc.communicate()[1][-500:]}")
        time.sleep(0.05)


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["quick", "default"])
@pytest.mark.parametrize("how", ["SIGINT at a stage boundary", "SIGKILL mid-stage"])
def test_a_killed_fit_resumes_to_the_same_grid(tiny, tmp_path, preset, how):
    toml = tmp_path / "small.toml"
    toml.write_text(COMMON + SMALL[preset])
    whole = _fit(tiny, tmp_path / "whole", preset, toml)
    assert whole.wait(timeout=600) == 0, whole.communicate()[1][-500:]
    whole.communicate()
    cut = tmp_path / "cut"
    proc = _fit(tiny, cut, preset, toml)
    _wait_for(cut / "checkpoint.npz", proc)  # the first stage is done
    if how.startswith("SIGINT"):
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=120)[1]
        assert proc.returncode == 130, err[-500:]
    else:
        time.sleep(0.5)  # into the second stage
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=60)
    assert not (cut / "metrics.json").exists()
    again = _fit(tiny, cut, preset, toml, resume=True)
    err = again.communicate(timeout=600)[1]
    assert again.returncode == 0, err[-500:]
    a = np.load(tmp_path / "whole" / "density.npz")["raw"]
    b = np.load(cut / "density.npz")["raw"]
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)
    assert (cut / "config.toml").read_text() == (tmp_path / "whole" / "config.toml").read_text()
