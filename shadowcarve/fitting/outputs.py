"""Writing a run folder: meshes, grids, the history, plots, renders and report.md."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..files import write_atomic
from ..scene.meshes import write_mesh_atomic
from . import report
from .config import save_toml
from .evaluate import RunMetrics, predict_frame
from .evidence import undetermined


def write_history(path: Path, trainer) -> None:
    """``metrics.jsonl``: one line per step and per evaluation."""
    lines = [json.dumps({"kind": "step", **rec}) for rec in trainer.history.steps]
    lines += [json.dumps({"kind": "eval", **rec}) for rec in trainer.history.evals]
    write_atomic(path, "\n".join(lines) + "\n")


def write_run(state, metrics: RunMetrics, out, renders: bool = True) -> None:
    """Everything a finished fit leaves in ``out``.

    ``mesh.ply`` and ``carve_mesh.ply``, ``density.npz`` (raw values, extinction, the mesh's
    level) and ``density.vol`` (the marched field as a Mitsuba grid volume),
    ``config.toml``, ``metrics.json``, ``metrics.jsonl`` and ``report.md``; with
    ``renders``, also the plots and pyvista renders the report shows.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fitted = state.trainer is not None
    write_mesh_atomic(state.mesh, out / "mesh.ply")
    write_mesh_atomic(state.carve_mesh, out / "carve_mesh.ply")
    np.savez(out / "density.npz", sigma=state.grid.sigma_numpy(), raw=np.asarray(state.grid.raw),
             bounds=np.asarray(state.bounds.to_json()), resolution=state.grid.res,
             density_level=metrics.density_level,
             supersample=state.cfg.model.supersample if fitted else 1)
    view = state.evaluator.view(state.grid) if fitted else state.grid
    view.write_vol(out / "density.vol")
    save_toml(state.cfg, out / "config.toml")
    if fitted:
        write_history(out / "metrics.jsonl", state.trainer)
    images = []
    if renders:
        images = _figures(state, view, out)
    numbers = metrics.to_json()
    write_atomic(out / "metrics.json", json.dumps(numbers, indent=1))
    report.write_report(out / "report.md", numbers, (out / "config.toml").read_text(), images)


def _figures(state, view, out: Path) -> list[str]:
    """The report's pictures; returns their names."""
    ev, ds, fitted = state.evaluator, state.dataset, state.trainer is not None
    if fitted:
        report.plot_history(state.trainer.history, out / "loss.png")
    rows = []
    for i in [int(i) for i in np.flatnonzero(state.frames.heldout)][:4]:
        rows.append((f"frame {i}", [ds.mask(i).astype(float),
                                    predict_frame(ev.model(fitted), view, ds, i),
                                    predict_frame(ev.model(False), state.carve_grid, ds, i)]))
    if rows:
        report.mask_panel(rows, ["target", "fit" if fitted else "carve", "carving"],
                          out / "masks.png")
    meshes = [("ground truth", state.gt)] if state.gt is not None else []
    meshes += [("fit", state.mesh)] if fitted else []
    meshes += [("carving", state.carve_mesh)]
    report.render_meshes(meshes, out / "meshes.png")
    if fitted:
        undetermined(state.open_space, view.sigma_numpy() >= ev.level(state.grid),
                     out / "undetermined.png")
    if ds.view_gt is not None:
        from .view_metrics import view_metrics

        view_metrics(ds, {"fit": state.mesh, "carve": state.carve_mesh, "flat floor": None},
                     out / "view.png")
    return [n for n in ("loss.png", "masks.png", "meshes.png", "undetermined.png", "view.png")
            if (out / n).is_file()]
