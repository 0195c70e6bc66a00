"""``shadowcarve inspect``: a picture of a dataset's cameras, lights and bounds.

Worth a look before a long run (as DVGO's camera dump is): a misplaced light or
a box that misses the object shows at once.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .data.dataset import Dataset


def summary(ds: Dataset) -> str:
    """A few lines of text: frames, cameras, lights, bounds, receivers."""
    cams = {tuple(np.round(f.c2w[:3, 3], 6)) for f in ds.frames}
    lines = [f"{ds.root}: {len(ds.frames)} frames, {len(cams)} cameras, "
             f"{ds.intrinsics.w}x{ds.intrinsics.h} px",
             *[f"  light {i}: {light.type} " + ", ".join(
                 f"{k} {np.round(v, 3).tolist()}" for k in ("position", "direction")
                 if (v := getattr(light, k)) is not None) for i, light in enumerate(ds.lights)],
             f"  bounds: {ds.bounds.to_json() if ds.bounds else 'none'}",
             *[f"  receiver {r.name}: centre {np.round(r.center, 3).tolist()}, "
               f"normal {np.round(r.normal, 3).tolist()}" for r in ds.receivers]]
    return "\n".join(lines)


def render(ds: Dataset, path: Path, size: int = 900) -> None:
    """Cameras (centre and viewing direction), lights, bounds, receivers and the ground truth."""
    import pyvista as pv
    import trimesh
    import vtk

    vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_OFF)
    plot = pv.Plotter(off_screen=True, window_size=(size, size))
    centres = np.array([f.c2w[:3, 3] for f in ds.frames])
    axes = np.array([-f.c2w[:3, 2] for f in ds.frames])
    scale = float(np.median(np.linalg.norm(centres - centres.mean(0), axis=1))) or 1.0
    plot.add_points(centres, color="royalblue", point_size=8, render_points_as_spheres=True)
    lines = np.concatenate([centres, centres + 0.15 * scale * axes])
    n = len(centres)
    plot.add_mesh(pv.PolyData(lines, lines=np.column_stack([np.full(n, 2), np.arange(n),
                                                            np.arange(n) + n]).ravel()),
                  color="royalblue")
    for light in ds.lights:
        if light.position is not None:
            plot.add_mesh(pv.Sphere(radius=0.04 * scale, center=light.position), color="gold")
        if light.direction is not None:
            start = (np.asarray(light.position) if light.position is not None
                     else -0.8 * scale * np.asarray(light.direction))
            plot.add_mesh(pv.Arrow(start=start, direction=light.direction, scale=0.3 * scale), color="orange")
    if ds.bounds is not None:
        lo, hi = ds.bounds.lo, ds.bounds.hi
        plot.add_mesh(pv.Box(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])), style="wireframe",
                      color="red", line_width=2)
    for rec in ds.receivers:
        c, u, v = (np.asarray(x) for x in (rec.center, rec.axis_u, rec.axis_v))
        # Draw at most the part of a large floor around the cameras.
        u = u * min(1.0, 1.5 * scale / np.linalg.norm(u))
        v = v * min(1.0, 1.5 * scale / np.linalg.norm(v))
        quad = np.array([c - u - v, c + u - v, c + u + v, c - u + v])
        plot.add_mesh(pv.PolyData(quad, faces=[4, 0, 1, 2, 3]), color="gray", opacity=0.3)
    if ds.gt_mesh_path:
        gt = trimesh.load(ds.root / ds.gt_mesh_path, force="mesh")
        faces = np.hstack([np.full((len(gt.faces), 1), 3), gt.faces]).ravel()
        plot.add_mesh(pv.PolyData(np.asarray(gt.vertices), faces), color="tan")
    focus = centres.mean(0) if ds.bounds is None else \
        (np.asarray(ds.bounds.lo) + np.asarray(ds.bounds.hi)) / 2
    plot.camera_position = [tuple(focus + scale * np.array([2.2, 2.6, 2.8])), tuple(focus),
                            (0.0, 1.0, 0.0)]
    plot.screenshot(str(path))
    plot.close()
