"""``generate_dataset``: CAD models in, a complete BOP-format test dataset out.

Layout written under ``out_dir``::

    models/obj_XXXXXX.ply, models/models_info.json
    <split>/<scene:06d>/{rgb,depth,mask,mask_visib}/..., scene_camera.json, scene_gt.json,
        scene_gt_info.json
    test_targets_bop19.json, camera.json, synth_config.json

The same seed and inputs give byte-identical files (see ``zeropose.synth.image`` for the
random streams).
"""

from __future__ import annotations

import json
import os
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from zeropose.synth.config import SynthConfig
from zeropose.synth.image import (
    STREAM_SCENE,
    RawImage,
    SynthImage,
    finish_image,
    render_view,
    rng_stream,
    silhouette_tile,
    view_silhouettes,
)
from zeropose.synth.models import SynthObject, load_object, write_models
from zeropose.synth.scene import SynthScene, build_scene
from zeropose.synth.writer import write_depth, write_json, write_mask, write_rgb


def _floats(a: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(a, dtype=np.float64).reshape(-1)]


def write_image_files(scene_dir: Path, im_id: int, im: SynthImage) -> None:
    """Write the PNGs of one image: rgb, depth and every instance's mask / mask_visib."""
    name = f"{im_id:06d}"
    write_rgb(scene_dir / "rgb" / f"{name}.png", im.rgb)
    write_depth(scene_dir / "depth" / f"{name}.png", im.depth)
    for g, (m, mv) in enumerate(zip(im.masks, im.masks_visib)):
        write_mask(scene_dir / "mask" / f"{name}_{g:06d}.png", m)
        write_mask(scene_dir / "mask_visib" / f"{name}_{g:06d}.png", mv)


def _json_entries(im: SynthImage, depth_scale: float) -> tuple[dict, list, list]:
    cam = {
        "cam_K": _floats(im.K),
        "depth_scale": float(depth_scale),
        "cam_R_w2c": _floats(im.cam_from_world[:3, :3]),
        "cam_t_w2c": _floats(im.cam_from_world[:3, 3]),
    }
    gts = [
        {"cam_R_m2c": _floats(T[:3, :3]), "cam_t_m2c": _floats(T[:3, 3]), "obj_id": int(o)}
        for o, T in zip(im.obj_ids, im.cam_from_models)
    ]
    return cam, gts, list(im.infos)


def _write_scene_json(scene_dir: Path, entries: dict[int, tuple[dict, list, list]]) -> None:
    for sub in ("rgb", "depth", "mask", "mask_visib"):
        (scene_dir / sub).mkdir(parents=True, exist_ok=True)
    write_json(scene_dir / "scene_camera.json", {k: e[0] for k, e in entries.items()})
    write_json(scene_dir / "scene_gt.json", {k: e[1] for k, e in entries.items()})
    write_json(scene_dir / "scene_gt_info.json", {k: e[2] for k, e in entries.items()})


def _targets(scene_id: int, entries: dict[int, tuple[dict, list, list]], min_visib: float) -> list[dict]:
    out = []
    for im_id, (_, gts, infos) in entries.items():
        counts: dict[int, int] = {}
        for gt, info in zip(gts, infos):
            if info["visib_fract"] >= min_visib:
                counts[gt["obj_id"]] = counts.get(gt["obj_id"], 0) + 1
        out += [
            {"im_id": int(im_id), "inst_count": int(c), "obj_id": int(o), "scene_id": int(scene_id)}
            for o, c in sorted(counts.items())
        ]
    return out


def _check_inputs(model_paths: dict, out_dir: Path, config: SynthConfig, overwrite: bool) -> list[tuple[int, Path]]:
    if not isinstance(config, SynthConfig):
        raise ValueError(f"config must be a SynthConfig, got {type(config).__name__}")
    if not model_paths:
        raise ValueError("model_paths must name at least one object, got none")
    items = []
    for k, p in model_paths.items():
        if isinstance(k, bool) or int(k) != k or int(k) < 1:
            raise ValueError(f"object ids must be ints >= 1, got {k!r}")
        p = Path(p)
        if not p.is_file():
            raise FileNotFoundError(f"model file for object {k} not found: {str(p)!r}")
        items.append((int(k), p))
    split = out_dir / config.split
    if not overwrite and split.is_dir() and any(split.iterdir()):
        raise ValueError(f"{split} already holds scenes; pass overwrite=True or choose another folder")
    return sorted(items)


def generate_dataset(
    model_paths: dict[int, str | Path],
    out_dir: str | Path,
    config: SynthConfig | None = None,
    *,
    renderer=None,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write a BOP-format dataset of ``config.num_scenes`` x ``config.images_per_scene`` images.

    model_paths: object id (>= 1) -> mesh file (in ``config.units``, mm by default).
    out_dir: dataset folder (created). renderer: a ``zeropose.render.Renderer`` for the scene
    views (else one is made and closed; give it ``mesh_cache`` >= the meshes of a scene); the
    silhouettes always go to a second, internal renderer (own GL context, runs in parallel).
    overwrite: allow writing into a split folder that already holds scenes. progress: called
    with (images done, images total), from this thread.
    Returns ``out_dir`` as a Path.
    """
    config = config if config is not None else SynthConfig()
    out_dir = Path(out_dir)
    items = _check_inputs(model_paths, out_dir, config, overwrite)
    objects: list[SynthObject] = [
        load_object(k, p, units=config.units, target_faces=config.target_faces, detect_symmetry=config.detect_symmetry)
        for k, p in items
    ]
    write_models(objects, out_dir / "models")
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    from zeropose.render import Renderer

    own = renderer is None
    if own:
        renderer = Renderer(mesh_cache=64)
    sil_renderer = Renderer(mesh_cache=64)  # its own GL context, at one fixed tile size
    tile = silhouette_tile(config)
    total = config.num_scenes * config.images_per_scene
    targets: list[dict] = []

    def jobs() -> Iterator[tuple[int, int, SynthScene]]:
        for scene_id in range(1, config.num_scenes + 1):
            scene = build_scene(objects, config.scene, rng_stream(config.seed, STREAM_SCENE, scene_id))
            for im_id in range(config.images_per_scene):
                yield scene_id, im_id, scene

    # a pipeline: one thread renders the next scene views, one the silhouettes (a second GL
    # context), this one shades, degrades and annotates, one writes PNGs. Outputs do not depend
    # on the timing.
    pools = [ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"zeropose-synth-{n}") for n in ("view", "sil", "io")]
    views, sils, io = pools
    queue: deque = deque()
    todo = jobs()

    def submit_next() -> None:
        job = next(todo, None)
        if job is None:
            return
        scene_id, im_id, scene = job
        view = views.submit(render_view, scene, config, renderer, scene_id, im_id)
        sil = sils.submit(lambda: view_silhouettes(scene, view.result(), sil_renderer, tile))
        queue.append((job, view, sil))

    pending = None
    entries: dict[int, tuple[dict, list, list]] = {}
    try:
        for _ in range(3):
            submit_next()
        done = 0
        while queue:
            (scene_id, im_id, scene), view, sil = queue.popleft()
            submit_next()
            im = finish_image(RawImage(view.result(), sil.result()), scene, config, scene_id, im_id)
            scene_dir = out_dir / config.split / f"{scene_id:06d}"
            entries[im_id] = _json_entries(im, config.depth_scale)
            if pending is not None:
                pending.result()  # at most one image waits to be written
            pending = io.submit(write_image_files, scene_dir, im_id, im)
            if im_id == config.images_per_scene - 1:
                _write_scene_json(scene_dir, entries)
                targets += _targets(scene_id, entries, config.min_visib_fract)
                entries = {}
            done += 1
            if progress is not None:
                progress(done, total)
        if pending is not None:
            pending.result()
    finally:
        for _, view, sil in queue:
            view.cancel()
            sil.cancel()
        for pool in pools:
            pool.shutdown(wait=True)
        sil_renderer.close()
        if own:
            renderer.close()
    write_json(out_dir / f"{config.split}_targets_bop19.json", targets)
    cam = config.camera
    write_json(out_dir / "camera.json", {
        "cx": (cam.width - 1) / 2.0, "cy": (cam.height - 1) / 2.0, "depth_scale": float(config.depth_scale),
        "fx": float(np.mean(cam.focal_px)), "fy": float(np.mean(cam.focal_px)), "height": cam.height, "width": cam.width,
    })
    (out_dir / "synth_config.json").write_text(json.dumps({
        "config": config.to_dict(), "models": {str(k): p.name for k, p in items},
    }, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return out_dir


@dataclass(frozen=True)
class GenerationTiming:
    """Wall-clock figures of a ``generate_dataset`` run: total_s, setup_s (until the first image
    was done: model loading, models/ export, first render), images, and images_per_s in the
    steady state (between the first and the last image; over the whole run if one image)."""

    total_s: float
    setup_s: float
    images: int
    images_per_s: float


def timed_generate(
    model_paths: dict[int, str | Path], out_dir: str | Path, config: SynthConfig | None = None, **kw
) -> tuple[Path, GenerationTiming]:
    """``generate_dataset`` that also returns its ``GenerationTiming``."""
    config = config if config is not None else SynthConfig()
    marks: list[float] = []
    user_progress = kw.pop("progress", None)

    def progress(done: int, total: int) -> None:
        marks.append(time.perf_counter())
        if user_progress is not None:
            user_progress(done, total)

    t0 = time.perf_counter()
    path = generate_dataset(model_paths, out_dir, config, progress=progress, **kw)
    total = time.perf_counter() - t0
    n = len(marks)
    rate = (n - 1) / (marks[-1] - marks[0]) if n > 1 and marks[-1] > marks[0] else n / total
    return path, GenerationTiming(total, marks[0] - t0 if marks else total, n, rate)


__all__ = ["GenerationTiming", "write_image_files", "generate_dataset", "timed_generate"]
