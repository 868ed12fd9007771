"""Onboarding: CAD model -> templates -> visual and geometric embeddings (a TemplateSet)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

import zeropose
from zeropose.geometry.camera import backproject
from zeropose.geometry.transforms import apply_transform, invert_transform
from zeropose.onboarding.config import OnboardingConfig
from zeropose.onboarding.template_set import TemplateSet
from zeropose.registration.embedding import compute_geometric_embedding
from zeropose.registration.pointcloud import subsample_rows
from zeropose.render.crop import crop_square
from zeropose.render.viewpoints import template_poses


class OnboardingCancelled(Exception):
    """Raised when ``should_cancel`` returned True between two steps."""


class OnboardingError(ValueError):
    """The model cannot be onboarded (e.g. nothing visible in a template)."""


@dataclass(frozen=True)
class OnboardingTimings:
    """Wall seconds of each onboarding step."""

    render: float
    visual: float
    geometric: float
    total: float


@dataclass(frozen=True)
class OnboardingResult:
    templates: TemplateSet
    timings: OnboardingTimings


def template_intrinsics(radius: float, distance: float, size: int, fill: float) -> np.ndarray:
    """(3, 3) K such that the circumscribed sphere (radius mm at distance mm) spans ``fill`` of ``size`` px."""
    if not distance > radius > 0:
        raise ValueError(f"need distance > radius > 0, got distance={distance}, radius={radius}")
    f = fill * size / 2.0 * np.sqrt(distance**2 - radius**2) / radius
    c = (size - 1) / 2.0
    return np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])


def _sample_surface(mesh, n: int, seed: int, with_color: bool) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) float32 surface points and (n, 3) uint8 colours ((0, 3) without colours)."""
    import trimesh

    none = np.zeros((0, 3), np.uint8)
    if with_color:
        try:
            pts, _, col = trimesh.sample.sample_surface(mesh, n, seed=seed, sample_color=True)
            if col is not None and len(col) == len(pts):
                return np.asarray(pts, dtype=np.float32), np.asarray(col, dtype=np.uint8)[:, :3].copy()
        except (ValueError, IndexError, AttributeError, TypeError):
            pass
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts, dtype=np.float32), none


def onboard_timed(
    model: Any,
    config: OnboardingConfig | None = None,
    *,
    object_id: str,
    visual: Any = None,
    renderer: Any = None,
    progress: Callable[[int, int], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
) -> OnboardingResult:
    """Onboard ``model`` (a :class:`zeropose.mesh.CadModel`) and time each step.

    ``visual``: a :class:`~zeropose.visual.VisualBackend` (default: built from
    ``config.visual_backend``). ``renderer``: a shared :class:`~zeropose.render.Renderer`
    (default: a private one, closed afterwards). ``progress(done, total)`` is called as
    templates are finished; ``should_cancel()`` is polled between steps.
    """
    config = config or OnboardingConfig()
    t0 = time.perf_counter()
    if visual is None:
        from zeropose.visual import create_visual_backend

        visual = create_visual_backend(config.visual_backend)
    own_renderer = renderer is None
    if own_renderer:
        from zeropose.render.renderer import Renderer

        renderer = Renderer()

    def check_cancel() -> None:
        if should_cancel is not None and should_cancel():
            raise OnboardingCancelled(object_id)

    info = model.info
    radius = float(info.radius)
    center = np.asarray(info.center, dtype=np.float64)
    distance = config.distance_factor * radius
    S = config.render_size
    K = template_intrinsics(radius, distance, S, config.fill)
    poses = template_poses(config.num_templates, center, distance)
    R = len(poses)
    try:
        tr = time.perf_counter()
        renders = []
        chunk = 6
        for i in range(0, R, chunk):
            check_cancel()
            renders.extend(renderer.render_views(model, poses[i : i + chunk], K, (S, S), shading=config.shading))
        t_render = time.perf_counter() - tr
    finally:
        if own_renderer:
            renderer.close()

    crops_rgb = np.zeros((R, config.crop_size, config.crop_size, 3), np.uint8)
    crops_mask = np.zeros((R, config.crop_size, config.crop_size), bool)
    mask_area = np.zeros(R, np.int64)
    for i, out in enumerate(renders):
        if out.mask.sum() < 16:
            raise OnboardingError(f"template {i} of {object_id!r} shows nothing; is the mesh degenerate?")
        crop = crop_square(out.rgb, out.mask, config.crop_size)
        crops_rgb[i], crops_mask[i] = crop.rgb, crop.mask
        mask_area[i] = int(out.mask.sum())

    check_cancel()
    tv = time.perf_counter()
    emb = visual.embed(crops_rgb, crops_mask)
    t_visual = time.perf_counter() - tv

    tg = time.perf_counter()
    geometric = []
    for i, (out, cam_from_model) in enumerate(zip(renders, poses)):
        if i % 6 == 0:
            check_cancel()
        pts_cam = backproject(out.depth, K, out.mask)
        pts_cam = subsample_rows(pts_cam, config.max_template_points, config.seed + i)
        model_from_cam = invert_transform(cam_from_model)
        pts_model = apply_transform(model_from_cam, pts_cam)
        geometric.append(
            compute_geometric_embedding(pts_model, radius, config.geometry, viewpoint_model_mm=model_from_cam[:3, 3])
        )
        if progress is not None:
            progress(i + 1, R)
    model_points, model_colors = _sample_surface(model.mesh, config.model_points, config.seed, bool(getattr(model, "has_color", False)))
    t_geo = time.perf_counter() - tg

    meta = {
        "zeropose_version": zeropose.__version__,
        "config": config.to_dict(),
        "units": getattr(model, "units", "mm"),
        "mesh_hash": getattr(model, "content_hash", ""),
        "distance_mm": distance,
    }
    ts = TemplateSet(
        object_id=str(object_id),
        info=info,
        cam_from_model=poses,
        K=K,
        render_size=S,
        crops_rgb=crops_rgb,
        crops_mask=crops_mask,
        mask_area=mask_area,
        image_emb=np.ascontiguousarray(emb.image, dtype=np.float32),
        patch_emb=np.ascontiguousarray(emb.patches, dtype=np.float16),
        patch_valid=np.ascontiguousarray(emb.patch_valid, dtype=bool),
        geometric=tuple(geometric),
        model_points=model_points,
        model_colors=model_colors,
        visual_backend=visual.name,
        visual_version=visual.version,
        meta=meta,
    )
    total = time.perf_counter() - t0
    return OnboardingResult(ts, OnboardingTimings(t_render, t_visual, t_geo, total))


def onboard(model: Any, config: OnboardingConfig | None = None, **kwargs) -> TemplateSet:
    """Onboard ``model``; see :func:`onboard_timed` for the arguments. Deterministic."""
    return onboard_timed(model, config, **kwargs).templates
