#!/usr/bin/env python3
"""What one light's binary shadow masks cannot tell apart: a second object with the same masks.

    python scripts/ambiguity.py                      # the cuboid; writes docs/ambiguity.json
    python scripts/ambiguity.py --scale 0.6 0.8 0.9  # other extensions

For a convex object ``K`` and a point light ``L``, the object grown toward the
light, ``K' = conv(K, L + s (K - L))`` (the union of the copies of ``K`` scaled
about the light by every factor in [s, 1]), has the same silhouette from the
light, so it casts the same shadow; everything it adds faces the light or runs
along light rays, so every camera sees it lit, in front of floor that was lit.
Binary shadow masks then cannot tell ``K`` from ``K'``. This script builds
``K'`` from the scene's ground truth (the cuboid: ``scenes/cuboid.xml``),
renders its dataset with the same cameras and light through ``shadowcarve synth``'s
exact ray tracer, and reports how many mask pixels differ and the volumetric
IoU of ``K'`` against ``K``. Any method, whatever it does, outputs one shape for
both datasets, so it cannot reach an IoU above ``t`` on both whenever
``IoU(K, K') < 2t - 1`` (the Jaccard distance is a metric).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def grown(gt, light: np.ndarray, scale: float, shrink: float = 0.1):
    """conv(K, C) as a trimesh, C the copy ``L + scale (K - L)`` of K (the vertices of
    ``gt``) shrunk by ``shrink`` about its centre.

    Without the shrink the added side faces would be made of light rays, lit at
    exactly zero angle, which a ray tracer resolves as noise; shrunk, they face the
    light at a small angle, and the copy still lies inside K's shadow cone.
    """
    import trimesh

    verts = np.asarray(gt.vertices)
    copy = light + scale * (verts - light)
    centre = copy.mean(axis=0)
    copy = centre + (1.0 - shrink) * (copy - centre)
    return trimesh.convex.convex_hull(np.vstack([verts, copy]))


def scene_with_object(scene_xml: Path, ply: Path, out_xml: Path) -> None:
    """``scene_xml`` with its first shape replaced by the PLY mesh ``ply`` (sidecar copied)."""
    text = scene_xml.read_text()
    start = text.index("<shape")
    end = text.index("</shape>", start) + len("</shape>")
    shape = (f'<shape type="ply" id="object"><string name="filename" value="{ply}"/>'
             '<bsdf type="diffuse"><rgb name="reflectance" value="0.75, 0.72, 0.68"/></bsdf>'
             "</shape>")
    out_xml.write_text(text[:start] + shape + text[end:])
    shutil.copy(scene_xml.with_suffix(".toml"), out_xml.with_suffix(".toml"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default=str(ROOT / "scenes" / "cuboid.xml"))
    parser.add_argument("--scale", type=float, nargs="+", default=[0.6, 0.8, 0.9])
    parser.add_argument("--json", default=str(ROOT / "docs" / "ambiguity.json"))
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from shadowcarve.backend import init

    init("cpu")
    from shadowcarve.data.dataset import load_dataset
    from shadowcarve.scene.loader import ground_truth_mesh, load_scene
    from shadowcarve.synthesis.synthesize import synthesize

    scene_xml = Path(args.scene).resolve()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scene = load_scene(scene_xml)
        if len(scene.lights) != 1 or scene.lights[0].type == "directional":
            raise SystemExit("the construction needs exactly one point or spot light")
        light = np.asarray(scene.lights[0].position)
        gt = ground_truth_mesh(scene)
        if not gt.is_convex:
            raise SystemExit("the construction needs a convex object")
        synthesize(scene, tmp / "truth")
        truth = load_dataset(tmp / "truth")
        rows = []
        for scale in args.scale:
            other = grown(gt, light, scale)
            ply = tmp / f"grown_{scale}.ply"
            other.export(ply)
            xml = tmp / f"grown_{scale}.xml"
            scene_with_object(scene_xml, ply, xml)
            synthesize(load_scene(xml), tmp / f"grown_{scale}")
            alt = load_dataset(tmp / f"grown_{scale}")
            a = np.stack([truth.mask(i) for i in range(len(truth.frames))])
            b = np.stack([alt.mask(i) for i in range(len(alt.frames))])
            differ = int(np.count_nonzero(a != b))
            # K lies inside K', so the IoU is a ratio of volumes (exact, and K' may leave
            # the metrics' lattice around K).
            iou = float(gt.volume / other.volume)
            rows.append({"scene": scene_xml.stem, "scale": scale, "frames": len(a),
                         "pixels": int(a.size), "shadow_pixels": int(np.count_nonzero(a)),
                         "differing_pixels": differ, "differing_fraction": differ / a.size,
                         "volumetric_iou_vs_truth": iou,
                         "best_iou_on_both": 0.5 * (1.0 + iou)})
            print(json.dumps(rows[-1]), flush=True)
    Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
