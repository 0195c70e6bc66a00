"""``shadowcarve synth``: render a scene's dataset and write it to disk."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from ..data import images
from ..data.dataset import Dataset, Frame, write_transforms
from ..scene.loader import Scene, ground_truth_mesh
from ..scene.meshes import write_mesh_atomic
from ..scene.sidecar import RenderSettings
from .render import CameraRender, render_cameras

#: Rays traced per wavefront; bounds memory (about 1 KiB per ray in flight).
RAYS_PER_BATCH = 1 << 20


@dataclass(frozen=True)
class SynthResult:
    """What :func:`synthesize` wrote."""

    dataset: Dataset
    cameras: int
    frames: int


def frame_paths(camera: int, light: int) -> dict[str, str]:
    """Relative file paths of one (camera, light) frame."""
    return {"file_path": f"images/c{camera:04d}_l{light:02d}.png",
            "shadow_mask_path": f"masks/c{camera:04d}_l{light:02d}.png",
            "depth_file_path": f"depth/c{camera:04d}.exr"}


def _write_camera(root: Path, camera: int, render: CameraRender,
                  settings: RenderSettings) -> None:
    images.write_depth(root / frame_paths(camera, 0)["depth_file_path"], render.depth)
    for light in range(render.masks.shape[0]):
        paths = frame_paths(camera, light)
        images.write_mask(root / paths["shadow_mask_path"], render.masks[light])
        # Noise seeded per frame: the dataset stays byte-for-byte reproducible.
        images.write_rgb(root / paths["file_path"], render.rgb[light] * settings.exposure,
                         noise=settings.noise, seed=(camera, light))


def _batches(scene: Scene) -> list[list[int]]:
    """Consecutive camera indices with one image size, about RAYS_PER_BATCH rays each."""
    batches: list[list[int]] = []
    for k, view in enumerate(scene.cameras):
        pixels = view.intrinsics.w * view.intrinsics.h
        last = batches[-1] if batches else None
        if (last is not None and scene.cameras[last[0]].intrinsics == view.intrinsics
                and (len(last) + 1) * pixels <= RAYS_PER_BATCH):
            last.append(k)
        else:
            batches.append([k])
    return batches


def synthesize(scene: Scene, out_dir, progress=None) -> SynthResult:
    """Render every camera under every light and write the dataset to ``out_dir``.

    Parameters
    ----------
    scene
        A loaded scene.
    out_dir
        Output folder (created; existing files of the same names are replaced).
    progress
        Optional callable ``progress(cameras_done, cameras_total)``.

    Returns
    -------
    SynthResult
    """
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    write_mesh_atomic(ground_truth_mesh(scene), root / "gt_mesh.ply")
    done = 0
    # PNG/EXR encoding releases the GIL, so writing overlaps the next batch's tracing.
    with ThreadPoolExecutor(max_workers=2) as pool:
        pending = []
        for batch in _batches(scene):
            renders = render_cameras(scene, [scene.cameras[k] for k in batch])
            pending += [pool.submit(_write_camera, root, k, r, scene.render)
                        for k, r in zip(batch, renders)]
            done += len(batch)
            if progress is not None:
                progress(done, len(scene.cameras))
        for job in pending:
            job.result()
    frames = [Frame(c2w=view.c2w, light_index=light, intrinsics=view.intrinsics,
                    camera_index=k, **frame_paths(k, light))
              for k, view in enumerate(scene.cameras) for light in range(len(scene.lights))]
    dataset = Dataset(root=root, intrinsics=scene.cameras[0].intrinsics, lights=scene.lights,
                      frames=frames, bounds=scene.bounds, receivers=scene.receivers,
                      gt_mesh_path="gt_mesh.ply")
    write_transforms(dataset)
    return SynthResult(dataset=dataset, cameras=len(scene.cameras), frames=len(frames))
