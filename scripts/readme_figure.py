#!/usr/bin/env python3
"""The README's figure: three of a run's input shadow masks and its reconstructed mesh.

    python scripts/readme_figure.py runs/results-default/bunny_lights8 --out docs/figure.png

The run folder is one ``shadowcarve fit`` left (its ``metrics.json`` names the dataset).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a run folder of shadowcarve fit")
    parser.add_argument("--out", default=str(ROOT / "docs" / "figure.png"))
    parser.add_argument("--dataset", help="the run's dataset folder (default: the one metrics.json "
                        "names)")
    args = parser.parse_args(argv)
    run = Path(args.run)
    if not (run / "metrics.json").is_file() or not (run / "mesh.ply").is_file():
        print(f"readme_figure.py: {run} is not a finished run (no metrics.json / mesh.ply)",
              file=sys.stderr)
        return 2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    import trimesh

    from shadowcarve.backend import init
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.fitting.report import render_meshes

    init("cpu")
    metrics = json.loads((run / "metrics.json").read_text())
    ds = load_dataset(args.dataset or metrics["dataset"])
    picks = np.linspace(0, len(ds.frames) - 1, 3).round().astype(int)
    with tempfile.TemporaryDirectory() as tmp:
        render = Path(tmp) / "mesh.png"
        render_meshes([("", trimesh.load(run / "mesh.ply", force="mesh"))], render)
        mesh_img = plt.imread(render)
    fig, axes = plt.subplots(1, 4, figsize=(10, 2.7))
    for ax, i in zip(axes[:3], picks):
        ax.imshow(~ds.mask(int(i)), cmap="gray", vmin=0, vmax=1)
        ax.set_title(f"shadow mask {i}", fontsize=9)
    axes[3].imshow(mesh_img)
    iou = metrics.get("fit", {}).get("volumetric_iou")
    axes[3].set_title("reconstruction" + (f" (IoU {iou:.2f})" if iou else ""), fontsize=9)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(args.out, dpi=70)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
