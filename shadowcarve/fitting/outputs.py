"""Writing a run folder: meshes, grids, the history, plots, renders and report.md."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..files import write_atomic
from ..scene.meshes import write_mesh_atomic
from . import report
from .config import marched_factor
from .configfile import save_toml
from .evaluate import RunMetrics, predict_frame, predict_frames
from .evidence import undetermined
from .methods import view_sources
from .view_metrics import has_view_truth, view_metrics


def write_history(path: Path, history) -> None:
    """``metrics.jsonl``: one line per step and per evaluation (a ``trainer.History``)."""
    lines = [json.dumps({"kind": "step", **rec}) for rec in history.steps]
    lines += [json.dumps({"kind": "eval", **rec}) for rec in history.evals]
    write_atomic(path, "\n".join(lines) + "\n")


def write_run(state, metrics: RunMetrics, out, renders: bool = True) -> None:
    """Everything a finished fit leaves in ``out``.

    ``mesh.ply`` and ``carve_mesh.ply`` (and ``mesh_METHOD.ply`` for each result
    ``method = "auto"`` fitted and did not keep), ``density.npz`` (raw values, extinction,
    the mesh's level) and ``density.vol`` (the marched field as a Mitsuba grid volume; for
    a depth-map fit the solid under it), ``depth_map.npz`` (a depth-map fit's z-depth per
    view pixel and its nodes), ``config.toml``, ``metrics.json``, ``metrics.jsonl`` and ``report.md``; with
    ``renders``, also the plots and pyvista renders the report shows.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fitted = state.trainer is not None
    history = state.trainer.history if fitted else \
        state.depth.history if state.depth is not None else None
    write_mesh_atomic(state.mesh, out / "mesh.ply")
    write_mesh_atomic(state.carve_mesh, out / "carve_mesh.ply")
    for other in state.others:
        write_mesh_atomic(other.mesh, out / f"mesh_{other.method}.ply")
    np.savez(out / "density.npz", sigma=state.grid.sigma_numpy(), raw=np.asarray(state.grid.raw),
             bounds=np.asarray(state.bounds.to_json()), resolution=state.grid.res,
             density_level=metrics.density_level,
             supersample=marched_factor(state.cfg) if fitted else 1)
    view = state.evaluator.view(state.grid) if fitted else state.grid
    view.write_vol(out / "density.vol")
    if state.depth is not None:
        d = state.depth
        np.savez(out / "depth_map.npz", z_depth=d.z_depth(), theta=d.theta,
                 u_range=d.grid.u_range, v_range=d.grid.v_range, near=d.grid.near,
                 far=d.grid.far, c2w=d.grid.c2w)
    save_toml(state.cfg, out / "config.toml")
    if history is not None:
        write_history(out / "metrics.jsonl", history)
    images = []
    if renders:
        images = _figures(state, view, out, history)
    numbers = metrics.to_json()
    write_atomic(out / "metrics.json", json.dumps(numbers, indent=1))
    report.write_report(out / "report.md", numbers, (out / "config.toml").read_text(), images)


def _figures(state, view, out: Path, history) -> list[str]:
    """The report's pictures; returns their names."""
    ev, ds, depth = state.evaluator, state.dataset, state.depth
    fitted = state.trainer is not None
    if history is not None:
        report.plot_history(history, out / "loss.png")
    heldout = [int(i) for i in np.flatnonzero(state.frames.heldout)][:4]
    if depth is not None:
        fit_masks = list(depth.heldout_masks[:len(heldout)])
    else:
        occupancy = ev.occupancy(state.grid) if fitted else None
        fit_masks = predict_frames(ev.model(fitted), view, ds, heldout, occupancy)
    rows = [(f"frame {i}", [ds.mask(i).astype(float), pred.astype(float),
                            predict_frame(ev.model(False), state.carve_grid, ds, i)])
            for i, pred in zip(heldout, fit_masks)]
    if rows:
        report.mask_panel(rows, ["target", "fit" if state.fitted else "carve", "carving"],
                          out / "masks.png")
    meshes = [("ground truth", state.gt)] if state.gt is not None else []
    meshes += [("fit", state.mesh)] if state.fitted else []
    meshes += [("carving", state.carve_mesh)]
    report.render_meshes(meshes, out / "meshes.png")
    if fitted:
        undetermined(state.open_space, view.sigma_numpy() >= ev.level(state.grid),
                     out / "undetermined.png")
    elif depth is not None:
        from .depth_map import nearest_resampled

        undetermined(nearest_resampled(state.open_space, state.grid.res),
                     state.grid.sigma_numpy() > 0, out / "undetermined.png")
    if has_view_truth(ds, state.gt, len(state.frames.cameras)):
        view_metrics(ds, view_sources(state), out / "view.png", gt_mesh=state.gt)
    return [n for n in ("loss.png", "masks.png", "meshes.png", "undetermined.png", "view.png")
            if (out / n).is_file()]
