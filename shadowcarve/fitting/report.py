"""Plots, mesh renders and ``report.md`` of a run folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from .mesh import SURFACE_OPTICAL_DEPTH
from .methods import METHOD_NAMES


def plot_history(history, path: Path) -> None:
    """Mask loss over steps and the evaluation numbers at the end of each stage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    steps = history.steps
    if steps:
        a.plot([s["time"] for s in steps], [s["mask_loss"] for s in steps], lw=0.8)
        a.set_yscale("log")
    a.set_xlabel("wall time (s)")
    a.set_ylabel("mask MSE (training batch)")
    for key, style in (("mask_iou", "o-"), ("volumetric_iou", "s-")):
        pts = [(e["time"], e[key]) for e in history.evals if key in e]
        if pts:
            b.plot(*zip(*pts), style, label=key.replace("_", " "))
    b.set_xlabel("wall time (s)")
    b.set_ylim(0, 1)
    if b.get_legend_handles_labels()[0]:
        b.legend()
    b.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def mask_panel(rows: list[tuple[str, list[np.ndarray]]], titles: list[str], path: Path) -> None:
    """A grid of images: one row per held-out frame (target, fit, carving)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(rows), len(titles), figsize=(2.4 * len(titles), 2.4 * len(rows)),
                             squeeze=False)
    for r, (label, images) in enumerate(rows):
        for c, img in enumerate(images):
            axes[r, c].imshow(img, cmap="gray", vmin=0, vmax=1)
            axes[r, c].set_xticks([])
            axes[r, c].set_yticks([])
            if r == 0:
                axes[r, c].set_title(titles[c], fontsize=9)
        axes[r, 0].set_ylabel(label, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def render_meshes(meshes: list[tuple[str, trimesh.Trimesh]], path: Path) -> None:
    """pyvista off-screen renders of meshes side by side (same camera)."""
    import pyvista as pv
    import vtk

    vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_OFF)
    plotter = pv.Plotter(off_screen=True, shape=(1, len(meshes)), window_size=(320 * len(meshes), 320))
    bounds = [m.bounds for _, m in meshes if len(m.faces)]
    lo = np.min([b[0] for b in bounds], 0) if bounds else np.zeros(3)
    hi = np.max([b[1] for b in bounds], 0) if bounds else np.ones(3)
    centre, size = (lo + hi) / 2, float(np.max(hi - lo))
    for i, (title, mesh) in enumerate(meshes):
        plotter.subplot(0, i)
        if len(mesh.faces):
            faces = np.hstack([np.full((len(mesh.faces), 1), 3), mesh.faces]).ravel()
            plotter.add_mesh(pv.PolyData(np.asarray(mesh.vertices), faces), color="tan",
                             smooth_shading=True)
        plotter.add_text(title, font_size=10)
        plotter.camera_position = [tuple(centre + size * np.array([1.2, 0.9, 1.6])),
                                   tuple(centre), (0, 1, 0)]
    plotter.screenshot(str(path))
    plotter.close()


def format_metric(x) -> str:
    """A metric as shown to users: three significant digits, so that a Chamfer distance
    of 0.0154 does not read as 0.015; anything but a float as it is."""
    return f"{x:.3g}" if isinstance(x, float) else str(x)


def view_lines(metrics: dict) -> list[str]:
    """The ground-truth camera's depth and normal errors (DeepShadow's metrics)."""
    view = metrics.get("view")
    if not view:
        return []
    lines = ["Seen from the ground-truth camera, inside the silhouette "
             "(docs/peers.md):", "", "| | depth error / range | normal error (deg) |",
             "|---|---|---|"]
    lines += [f"| {name} | {v['depth_error']:.3f} | {v['normal_error_deg']:.1f} |"
              for name, v in view.items()]
    return lines + [""]


def evidence_lines(metrics: dict) -> list[str]:
    """What the masks did not decide: pruned parts and the open part of the hull."""
    lines = []
    hull = metrics.get("hull", {})
    if hull.get("carving") == "full box, twice as fine":
        lines.append("Carved hull: carved again twice as fine (the first missed observed "
                     "shadows; docs/fit.md step 3); it casts "
                     f"{100 * hull['shadow_recall']:.0f} % of them"
                     + ("." if hull.get("trusted", True) else ", too few: the fit acted in "
                        "the whole box."))
    if metrics.get("method") == "fit" and hull.get("start") == "empty" \
            and hull.get("trusted", True) and "box_share" in hull:
        lines.append("Start: from empty space, not from the carved hull: carving proved only "
                     f"{100 * (1 - hull['box_share']):.0f} % of the box empty, so the masks "
                     "add what they need (docs/fit.md step 5).")
    prune = metrics.get("prune")
    if prune and prune.get("parts", 0) > 1:
        lines.append(f"Pruned: {prune['removed']} of {prune['parts']} parts of the fitted solid "
                     f"({100 * prune['removed_fraction']:.1f} % of its volume) changed no "
                     "training mask and were removed.")
    layers = (prune or {}).get("layers") or {}
    if layers.get("removed"):
        lines.append(f"Pruned: {layers['removed']} of {layers['pieces']} layers lying on a "
                     f"receiver ({100 * layers['removed_fraction']:.1f} % of the solid's volume) "
                     "changed no training mask and were removed.")
    fill = (prune or {}).get("fill") or {}
    if fill.get("filled"):
        lines.append(f"Filled: {fill['filled']} of {fill['pieces']} pieces of the space the "
                     "result's outlines enclose from every camera (their volume "
                     f"{100 * fill['filled_fraction']:.1f} % of the solid's) changed no "
                     "training mask: the masks cannot tell a shell from a solid there, and "
                     "the result is the solid.")
    refined = (prune or {}).get("refined") or {}
    if refined:
        lines.append(f"Refined: {refined['steps']} more steps of the last stage from the edited "
                     "grid, then the edits above again on their result (docs/fit.md step 6).")
    und = metrics.get("undetermined")
    if und:
        share = 100 * und["fraction"]
        verdict = ("the masks pin the shape down" if share < 15 else
                   "part of the shape is a choice the masks do not make: add a light or views"
                   " to decide it")
        lines.append(f"Undetermined: {share:.0f} % of the space the masks do not prove empty "
                     f"(the carved hull) is empty in the result; {verdict} "
                     "(undetermined.png).")
    return lines + ([""] if lines else [])


def mesh_line(metrics: dict) -> str:
    """How the mesh was made."""
    pairs = metrics.get("smooth_pairs", 0)
    if metrics.get("method") == "depth_map":
        spacing = ", ".join(f"{x:g}" for x in metrics.get("depth_map", {}).get("node_px", []))
        return ("Method: the camera's depth map (docs/fit.md), its nodes "
                f"{spacing} px apart stage by stage; the mesh is the solid under it, cut "
                f"where the depth difference is 0, then {pairs} Taubin smoothing pairs.")
    return (f"Mesh density level: sigma = {metrics['density_level']:.3g} (one voxel's "
            f"optical depth {metrics.get('surface_optical_depth', SURFACE_OPTICAL_DEPTH):.3g}"
            f", cut from the marched field, then {pairs} Taubin smoothing pairs).")


def choice_lines(metrics: dict) -> list[str]:
    """Which of the two methods ``auto`` fitted was kept, and why."""
    choice = metrics.get("method_choice")
    if not choice:
        return []
    kept = choice["kept"]
    other = next(m for m in choice["candidates"] if m != kept)
    cands = choice["candidates"]
    score = {m: format_metric(c.get("mask_iou", "—")) for m, c in cands.items()}
    secs = {m: sum(c.get("stages_s", [])) for m, c in cands.items()}
    return [f"Method (`auto`, one camera looking straight down): both the density fit and the "
            f"depth map were fitted; kept the {METHOD_NAMES[kept]}, whose prediction of the "
            f"held-out masks agrees better with them (mask IoU {score[kept]} against "
            f"{score[other]}; their stages took {secs[kept]:.1f} and {secs[other]:.1f} s; the "
            f"{METHOD_NAMES[other]}'s mesh is mesh_{other}.ply). The stage times above are "
            f"the {METHOD_NAMES[kept]}'s.", ""]


def write_report(path: Path, metrics: dict, cfg_text: str, images: list[str]) -> None:
    """``report.md``: the metrics table, the timings and the figures."""
    lines = [f"# shadowcarve fit: {metrics.get('input', '')}", ""]
    rows = [("held-out mask IoU", "mask_iou"), ("held-out pixel error", "pixel_error"),
            ("held-out mask IoU of the mesh (exact shadows)", "mesh_mask_iou"),
            ("volumetric IoU", "volumetric_iou"), ("Chamfer / diagonal", "chamfer"),
            ("F-score @ 1 %", "fscore")]
    lines += ["| metric | fit | carving baseline |", "|---|---|---|"]
    fit, carve = metrics.get("fit", {}), metrics.get("carve", {})
    for label, key in rows:
        if key in fit or key in carve:
            lines.append(f"| {label} | {format_metric(fit.get(key, '—'))} | {format_metric(carve.get(key, '—'))} |")
    lines += ["", f"Wall time: {metrics['time']['total_s']:.1f} s in total "
              f"(carving {metrics['time']['carve_s']:.1f} s; stages "
              + ", ".join(f"{t:.1f}" for t in metrics["time"]["stages_s"]) + " s). "
              f"Peak memory: {metrics['peak_memory_mb']:.0f} MB.", "",
              (f"Working image width: {metrics.get('image_width', '?')} px. "
               f"Bounds ({metrics['bounds_from']}): {metrics['bounds']}. " + mesh_line(metrics)),
              ""]
    lines += choice_lines(metrics) + view_lines(metrics) + evidence_lines(metrics)
    lines += [f"![{Path(img).stem}]({img})" for img in images]
    lines += ["", "## Configuration", "", "```toml", cfg_text.strip(), "```", ""]
    path.write_text("\n".join(lines))
