"""POST /v1/estimate: decode the frame, resolve the objects, run the pool, shape the answer."""

from __future__ import annotations

import base64
import dataclasses
import json
import logging
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from app.api.schemas import EstimateParams, EstimateResponse, InstanceOut, MaskRLE, PoseOut
from app.db.models import ObjectStatus
from app.problems import ProblemError
from app.repositories.objects import ObjectRepository
from app.services.images import decode_depth, decode_rgb, encode_png
from app.services.pool import PoolFull, PoolTimeout

if TYPE_CHECKING:
    from app.services.container import Services

log = logging.getLogger("app.estimate")

_FRAME_FIELDS = {"rgb": "rgb", "depth": "depth", "K": "params.K", "depth_scale": "params.depth_scale"}


def parse_params(text: str | bytes | None) -> EstimateParams:
    if text in (None, "", b""):
        raise ProblemError(422, "validation_error", "params is required (JSON with K, depth_scale, ...)", field="params")
    try:
        raw = json.loads(text)  # type: ignore[arg-type]
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ProblemError(422, "invalid_params", f"params is not valid JSON: {exc}", field="params") from None
    try:
        return EstimateParams.model_validate(raw)
    except ValidationError as exc:
        errors = [{"field": "params." + ".".join(str(p) for p in e["loc"]) if e["loc"] else "params",
                   "message": e["msg"], "type": e["type"]} for e in exc.errors()]
        first = errors[0]
        raise ProblemError(422, "invalid_params", f"{first['field']}: {first['message']}", field=first["field"],
                           errors=errors) from None


class EstimationService:
    def __init__(self, services: "Services") -> None:
        self.c = services

    def _resolve_objects(self, requested: list[str] | None) -> list[Any]:
        with self.c.sessions() as s:
            repo = ObjectRepository(s)
            if requested is None:
                objs = repo.ready()
                if not objs:
                    raise ProblemError(409, "no_ready_objects", "no object is ready; upload one and wait for its job",
                                       field="params.object_ids")
                return objs
            ids = list(dict.fromkeys(requested))
            found = repo.get_many(ids)
        unknown = [i for i in ids if i not in found]
        if unknown:
            raise ProblemError(404, "object_not_found", f"unknown object(s): {', '.join(unknown)}",
                               field="params.object_ids", objects=unknown)
        not_ready = [i for i in ids if found[i].status != ObjectStatus.READY]
        if not_ready:
            states = ", ".join(f"{i} ({found[i].status})" for i in not_ready)
            raise ProblemError(409, "object_not_ready", f"object(s) not ready: {states}", field="params.object_ids",
                               objects=not_ready)
        return [found[i] for i in ids]

    def _prepare(self, rgb_data: bytes, depth_data: bytes, params: EstimateParams
                 ) -> tuple[Any, list[Any], dict[str, str], dict]:
        """The frame, the objects' template sets, their names (id -> name, for the overlay's labels)
        and the decode / template-load timings."""
        from zeropose.pipeline import Frame, FrameError

        t0 = time.perf_counter()
        max_px = self.c.settings.max_image_pixels
        rgb = decode_rgb(rgb_data, max_px)
        depth = decode_depth(depth_data, max_px)
        t_decode = time.perf_counter() - t0
        try:  # validate the input before looking anything up: 422 comes before 404 / 409
            frame = Frame.create(rgb, depth, np.asarray(params.K_flat(), dtype=np.float64), params.depth_scale)
        except FrameError as exc:
            raise ProblemError(422, "invalid_frame", str(exc), field=_FRAME_FIELDS.get(exc.field, exc.field)) from None
        objs = self._resolve_objects(params.object_ids)
        frame = dataclasses.replace(frame, object_ids=tuple(o.id for o in objs))
        tl = time.perf_counter()
        sets = [self.c.objects.template_set(o) for o in objs]
        names = {o.id: o.name for o in objs if o.name}
        return frame, sets, names, {"decode_s": t_decode, "templates_s": time.perf_counter() - tl}

    async def estimate(self, rgb_data: bytes, depth_data: bytes, params_text: str | bytes | None, overlay: bool
                       ) -> EstimateResponse:
        from zeropose.pipeline import BackendMismatchError, PipelineConfig, draw_overlay

        t_req = time.perf_counter()
        params = parse_params(params_text)
        frame, sets, names, timings = await run_in_threadpool(self._prepare, rgb_data, depth_data, params)
        overrides = params.options.overrides()
        try:
            PipelineConfig().with_overrides(**overrides)
        except ValueError as exc:
            raise ProblemError(422, "invalid_params", str(exc), field="params.options") from None
        if self.c.pool is None:
            raise ProblemError(503, "not_ready", "the estimator pool is not loaded", headers={"Retry-After": "5"})

        def work(est: Any) -> tuple[Any, bytes | None]:
            est.check_templates(sets)
            result = est.estimate(frame, sets, overrides or None)
            png = encode_png(draw_overlay(frame, result, sets, names=names)) if overlay else None
            return result, png

        try:
            (result, png), queue_s = await self.c.pool.run(work, self.c.settings.request_timeout_s)
        except PoolFull as exc:
            raise ProblemError(503, "busy", f"estimator pool busy: {exc}; retry later",
                               headers={"Retry-After": str(self.c.settings.retry_after_s)}) from None
        except PoolTimeout as exc:
            raise ProblemError(504, "timeout", f"estimation did not finish: {exc}") from None
        except BackendMismatchError as exc:
            raise ProblemError(409, "backend_mismatch", str(exc), field="params.object_ids",
                               objects=[ts.object_id for ts in sets]) from None
        except Exception as exc:  # a backend failed on this frame; its estimator is back in the pool
            log.error("estimation failed: %s", type(exc).__name__, exc_info=(type(exc), exc, exc.__traceback__))
            raise ProblemError(500, "estimation_failed", "the estimator failed on this frame; quote the request_id "
                               "when reporting it", title="Estimation failed") from None
        m = self.c.metrics
        t = result.timings
        stages = {"discovery": t.discovery, "proposals": t.proposals, "embedding": t.embedding,
                  "orientation": t.orientation, "registration": t.registration, "total": t.total}
        for stage, secs in stages.items():
            m.stage_latency.labels(stage).observe(secs)
        timings = {**stages, **{k: round(v, 6) for k, v in timings.items()}, "queue_s": round(queue_s, 6)}
        timings["request_s"] = round(time.perf_counter() - t_req, 6)
        return EstimateResponse(
            instances=[_instance_out(i) for i in result.instances],
            num_proposals=int(result.num_proposals),
            timings=timings,
            backends={str(k): str(v) for k, v in result.backends.items()},
            object_ids=[ts.object_id for ts in sets],
            overlay_png_base64=base64.b64encode(png).decode("ascii") if png is not None else None,
        )


def _instance_out(inst: Any) -> InstanceOut:
    pose = None
    if inst.pose is not None:
        T = np.asarray(inst.pose.cam_from_model, dtype=np.float64)
        pose = PoseOut(
            R=T[:3, :3].tolist(), t_mm=T[:3, 3].tolist(), cam_from_model=T.tolist(),
            depth_fit=float(inst.pose.depth_fit), depth_fit_tol_mm=float(inst.pose.depth_fit_tol_mm),
            chamfer_mm=float(inst.pose.chamfer_mm), template_index=int(inst.pose.template_index),
            viewpoint_candidates=[int(v) for v in inst.pose.viewpoint_candidates],
        )
    rle = inst.rle()
    counts = rle["counts"]
    return InstanceOut(
        object_id=inst.object_id, score=float(inst.score), bbox=[int(v) for v in inst.bbox],
        mask=MaskRLE(size=[int(v) for v in rle["size"]], counts=counts.decode() if isinstance(counts, bytes) else counts),
        pose=pose, discovery_score=float(inst.discovery_score), patch_score=float(inst.patch_score),
        visibility=float(inst.visibility),
    )
