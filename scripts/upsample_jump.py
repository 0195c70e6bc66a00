"""What upsampling a fitted grid does to its predictions, before any optimiser step.

Loads a finished fit (``RUN/density.npz``) and prints its held-out mask IoU and pixel
error as fitted and after ``DensityGrid.upsampled`` to each ``--res``, with the run's
own forward model (the same evaluation as the fit's). A finer stage of the schedule
starts from the upsampled numbers and has to win back the difference first
(docs/accuracy_vs_time.md, section 0).

    python scripts/upsample_jump.py runs/results-default/bunny_lights8 --res 48 64
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a fit's run folder")
    parser.add_argument("--res", type=int, nargs="+", default=[48, 64],
                        help="resolutions to upsample to")
    args = parser.parse_args()

    from shadowcarve.backend import init

    init("cpu")
    from shadowcarve.fitting.config import marched_factor
    from shadowcarve.fitting.evaluate import fitted_model, heldout_metrics
    from shadowcarve.fitting.frames import load_frames
    from shadowcarve.fitting.runs import load_run

    ds, grid, cfg = load_run(args.run)
    res = grid.res
    frames = load_frames(ds, cfg.data.image_size, cfg.data.holdout_every, cfg.data.views)
    heldout = [int(i) for i in np.flatnonzero(frames.heldout)]
    model = fitted_model(ds, frames, grid.bounds, cfg)
    for r in [res, *args.res]:
        g = grid if r == res else grid.upsampled(r)
        numbers = heldout_metrics(model, g.marched(marched_factor(cfg)), ds, heldout)
        print(json.dumps({"res": r, "fitted_at": res, **{k: round(v, 4) for k, v in numbers.items()}}),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
