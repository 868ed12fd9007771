"""A loaded BOP dataset for one evaluation (``EvalContext``): the BOP19 targets grouped by
image (optionally the first N images), the GT of those images, the target models with
their metric points and symmetries, the cameras, and whether GT ``mask_visib`` masks exist;
plus loading one target frame of it as a pipeline ``Frame``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from zeropose.bop import dataset as ds
from zeropose.bop.eval_types import EvalConfig
from zeropose.bop.scores import BopEvalConfig
from zeropose.bop.symmetries import symmetry_transforms
from zeropose.registration.pointcloud import subsample_rows


def _resolve_targets(dataset_dir: Path, cfg: EvalConfig):
    tpath = Path(cfg.targets_file)
    if not tpath.is_absolute():
        tpath = dataset_dir / tpath
    if not tpath.is_file():
        raise FileNotFoundError(f"targets file {tpath} not found")
    targets = [t for t in ds.load_targets(tpath) if t.obj_id is not None and t.inst_count is not None]
    if not targets:
        raise ValueError(f"{tpath} has no BOP19 targets (obj_id + inst_count)")
    by_image: dict[tuple[int, int], dict[int, int]] = {}
    for t in targets:
        by_image.setdefault((t.scene_id, t.im_id), {})[t.obj_id] = t.inst_count
    keys = sorted(by_image)
    if cfg.max_images is not None:
        keys = keys[: cfg.max_images]
    keep = set(keys)
    return [t for t in targets if (t.scene_id, t.im_id) in keep], {k: by_image[k] for k in keys}


def _gt_masks_available(split_dir: Path, gts: dict) -> bool:
    for (s, i), img in gts.items():
        for g in range(len(img.instances)):
            if not ds.mask_visib_path(split_dir, s, i, g).is_file():
                return False
    return True


def load_frame(split_dir: Path, key, cams: dict, objs):
    from zeropose.pipeline import Frame

    s, i = key
    cam = cams[s][i]
    rgb = ds.load_rgb(ds.rgb_path(split_dir, s, i))
    depth = ds.load_depth(ds.depth_path(split_dir, s, i), cam["depth_scale"])
    return Frame.create(rgb, depth, cam["cam_K"], 1.0, object_ids=[str(o) for o in sorted(objs)], frame_id=f"{s}/{i}")


@dataclass
class EvalContext:
    """A loaded dataset (internal): paths, targets, GT, models and their metric points."""

    dataset_dir: Path
    split_dir: Path
    targets: list
    by_image: dict
    gts: dict
    models_info: dict
    models: dict
    mesh_files: dict
    info: dict
    syms: dict
    cams: dict
    have_masks: bool
    eval_cfg: BopEvalConfig


def load_context(dataset_dir: str | Path, cfg: EvalConfig) -> EvalContext:
    from zeropose.mesh import load_mesh

    dataset_dir = Path(dataset_dir)
    split_dir = dataset_dir / cfg.split
    models_dir = dataset_dir / "models"
    for p in (dataset_dir, split_dir, models_dir):
        if not p.is_dir():
            raise FileNotFoundError(f"{p} is not a folder (expected a BOP dataset)")
    targets, by_image = _resolve_targets(dataset_dir, cfg)
    gts = ds.load_split_gts(split_dir, targets)
    models_info = ds.load_models_info(models_dir / "models_info.json")
    obj_ids = sorted({t.obj_id for t in targets})
    missing = [o for o in obj_ids if o not in models_info]
    if missing:
        raise ValueError(f"objects {missing} have no entry in {models_dir / 'models_info.json'}")
    mesh_files = {o: ds.model_path(models_dir, o) for o in obj_ids}
    models = {o: load_mesh(mesh_files[o], units="mm") for o in obj_ids}
    eval_cfg = BopEvalConfig()
    info = {}
    for o in obj_ids:
        verts = subsample_rows(np.asarray(models[o].mesh.vertices, dtype=np.float64), cfg.max_model_points, cfg.seed)
        info[o] = {"points": verts, "diameter": float(models_info[o]["diameter"]), "entry": models_info[o]}
    syms = {o: np.stack(symmetry_transforms(models_info[o], eval_cfg.max_sym_disc_step)) for o in obj_ids}
    cams = {s: ds.load_scene_camera(ds.scene_camera_path(split_dir, s)) for s in sorted({k[0] for k in by_image})}
    return EvalContext(dataset_dir, split_dir, targets, by_image, gts, models_info, models, mesh_files, info, syms, cams,
                    _gt_masks_available(split_dir, gts), eval_cfg)
