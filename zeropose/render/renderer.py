"""Offscreen renderer with one owning thread per GL context.

A GL context (OSMesa or EGL) belongs to the thread that made it, so every ``Renderer`` starts
one worker thread that creates the context and does all GL work; public methods hand it a
task and wait. Methods are therefore safe to call from any thread (calls are serialised).

Outputs follow the library conventions: depth is float32 mm along the optical axis (z, not
ray length), 0 where nothing was hit; cameras are OpenCV ``cam_from_model``.
"""

from __future__ import annotations

import queue
import threading
from collections import OrderedDict
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.geometry.transforms import invert_transform

# OpenCV camera (x right, y down, z forward) -> OpenGL camera (x right, y up, z backward).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])
SHADING_MODES = ("flat", "lit")


@dataclass(frozen=True)
class RenderOutput:
    """rgb (H, W, 3) uint8, depth (H, W) float32 mm (0 = empty), mask (H, W) bool."""

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray


@dataclass(frozen=True)
class SceneRender:
    """A multi-object render: rgb, depth as above; ``instance`` (H, W) int32, -1 = background,
    else the index of the visible object in the input list."""

    rgb: np.ndarray
    depth: np.ndarray
    instance: np.ndarray


def _as_trimesh(model: Any):
    return getattr(model, "mesh", model)


class Renderer:
    """Offscreen pyrender renderer owning its GL context in a dedicated thread.

    ``mesh_cache`` pyrender meshes (GPU buffers) are kept for the most recent distinct meshes.
    ``recycle_after``: the GL context is rebuilt after this many rendered images (pyrender on
    OSMesa keeps ~3 MB per lit render until its context is destroyed; measured: +130 MB per
    42 lit templates with one long-lived context, flat with recycling).
    """

    def __init__(self, mesh_cache: int = 16, recycle_after: int = 84) -> None:
        self._tasks: "queue.Queue[tuple[Callable[[], Any], Future] | None]" = queue.Queue()
        self._mesh_cache_size = mesh_cache
        self._meshes: "OrderedDict[int, tuple[Any, Any]]" = OrderedDict()
        self._renderer = None
        self._size: tuple[int, int] | None = None
        self._recycle_after = max(1, int(recycle_after))
        self._rendered = 0
        self._thread = threading.Thread(target=self._loop, name="zeropose-gl", daemon=True)
        self._closed = False
        self._thread.start()

    # -- thread plumbing -------------------------------------------------------------------
    def _loop(self) -> None:
        while True:
            item = self._tasks.get()
            if item is None:
                break
            fn, fut = item
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn())
            except BaseException as exc:  # delivered to the caller
                fut.set_exception(exc)
        if self._renderer is not None:
            try:
                self._renderer.delete()
            except Exception:
                pass
            self._renderer = None
        self._meshes.clear()

    def _call(self, fn: Callable[[], Any]) -> Any:
        if self._closed:
            raise RuntimeError("renderer is closed")
        fut: Future = Future()
        self._tasks.put((fn, fut))
        return fut.result()

    def close(self) -> None:
        """Release the GL context and stop the thread."""
        if not self._closed:
            self._closed = True
            self._tasks.put(None)
            self._thread.join(timeout=10)

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- GL-thread helpers -----------------------------------------------------------------
    def _gl(self, width: int, height: int):
        from zeropose.render.gl import import_pyrender

        pyrender = import_pyrender()
        if self._renderer is not None and self._rendered >= self._recycle_after:
            self._renderer.delete()
            self._renderer = None
            self._meshes.clear()
            self._rendered = 0
        if self._renderer is None:
            self._renderer = pyrender.OffscreenRenderer(width, height)
        elif self._size != (width, height):
            self._renderer.viewport_width = width
            self._renderer.viewport_height = height
        self._size = (width, height)
        return pyrender, self._renderer

    def _pyrender_mesh(self, pyrender, mesh):
        key = id(mesh)
        hit = self._meshes.get(key)
        if hit is not None and hit[0] is mesh:
            self._meshes.move_to_end(key)
            return hit[1]
        pm = pyrender.Mesh.from_trimesh(mesh, smooth=False if len(mesh.faces) < 50_000 else True)
        self._meshes[key] = (mesh, pm)
        while len(self._meshes) > self._mesh_cache_size:
            self._meshes.popitem(last=False)
        return pm

    @staticmethod
    def _camera(pyrender, K: np.ndarray, znear: float, zfar: float):
        # GL samples pixel u at u + 0.5; OpenCV puts pixel centres at integers: shift by half a pixel.
        return pyrender.IntrinsicsCamera(
            fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]) + 0.5, cy=float(K[1, 2]) + 0.5, znear=znear, zfar=zfar
        )

    @staticmethod
    def _lights(pyrender, scene, cam_node, intensity: float, color) -> None:
        light = pyrender.DirectionalLight(color=np.asarray(color, dtype=np.float64), intensity=intensity)
        scene.add(light, parent_node=cam_node)
        point = pyrender.PointLight(color=np.asarray(color, dtype=np.float64), intensity=intensity * 2e5)
        scene.add(point, parent_node=cam_node)

    # -- public API ------------------------------------------------------------------------
    def render_views(
        self,
        model: Any,
        cam_from_models: np.ndarray,
        K: np.ndarray,
        size: tuple[int, int],
        shading: str = "flat",
        znear: float | None = None,
        zfar: float | None = None,
        light_intensity: float = 3.0,
        light_color: Sequence[float] = (1.0, 1.0, 1.0),
        ambient: float = 0.3,
    ) -> list[RenderOutput]:
        """Render one model (CadModel or trimesh, mm) from V poses ``cam_from_models`` (V, 4, 4).

        K (3, 3) intrinsics; size (W, H) px. ``shading`` "flat" (colours as stored, no
        lighting) or "lit" (a camera-attached directional + point light and ambient light).
        """
        poses = np.asarray(cam_from_models, dtype=np.float64)
        if poses.ndim == 2:
            poses = poses[None]
        check_shape("cam_from_models", poses, (None, 4, 4))
        K = check_shape("K", np.asarray(K, dtype=np.float64), (3, 3))
        if shading not in SHADING_MODES:
            raise ValueError(f"shading must be one of {SHADING_MODES}, got {shading!r}")
        W, H = int(size[0]), int(size[1])
        mesh = _as_trimesh(model)
        extent = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
        dists = np.linalg.norm(poses[:, :3, 3], axis=1)
        zn = znear if znear is not None else max(1.0, float(dists.min() - extent) * 0.5)
        zf = zfar if zfar is not None else float(dists.max() + 2.0 * extent)

        def task() -> list[RenderOutput]:
            pyrender, r = self._gl(W, H)
            scene = pyrender.Scene(bg_color=np.zeros(4), ambient_light=np.full(3, ambient))
            scene.add(self._pyrender_mesh(pyrender, mesh))
            cam_node = scene.add(self._camera(pyrender, K, zn, zf), pose=np.eye(4))
            flags = pyrender.RenderFlags.FLAT if shading == "flat" else pyrender.RenderFlags.NONE
            if shading == "lit":
                self._lights(pyrender, scene, cam_node, light_intensity, light_color)
            outs = []
            for cam_from_model in poses:
                scene.set_pose(cam_node, invert_transform(cam_from_model) @ _CV_TO_GL)
                color, depth = r.render(scene, flags=flags)
                self._rendered += 1
                depth = np.ascontiguousarray(depth, dtype=np.float32)
                outs.append(RenderOutput(np.ascontiguousarray(color[:, :, :3]), depth, depth > 0))
            return outs

        return self._call(task)

    def render(self, model: Any, cam_from_model: np.ndarray, K: np.ndarray, size: tuple[int, int], **kw) -> RenderOutput:
        """Render one view; see :meth:`render_views`."""
        check_shape("cam_from_model", cam_from_model, (4, 4))
        return self.render_views(model, np.asarray(cam_from_model)[None], K, size, **kw)[0]

    def render_scene(
        self,
        models: Sequence[Any],
        cam_from_models: Sequence[np.ndarray],
        K: np.ndarray,
        size: tuple[int, int],
        shading: str = "lit",
        znear: float = 10.0,
        zfar: float = 10000.0,
        light_intensity: float = 3.0,
        light_color: Sequence[float] = (1.0, 1.0, 1.0),
        ambient: float = 0.3,
        extra_light_poses: Sequence[np.ndarray] = (),
    ) -> SceneRender:
        """Render several models (list of CadModel / trimesh) at their ``cam_from_model`` poses
        into one image with occlusion; returns rgb, depth and the visible instance index map."""
        if len(models) != len(cam_from_models):
            raise ValueError(f"got {len(models)} models but {len(cam_from_models)} poses")
        K = check_shape("K", np.asarray(K, dtype=np.float64), (3, 3))
        W, H = int(size[0]), int(size[1])
        meshes = [_as_trimesh(m) for m in models]
        poses = [check_shape("cam_from_model", np.asarray(p, dtype=np.float64), (4, 4)) for p in cam_from_models]

        def task() -> SceneRender:
            pyrender, r = self._gl(W, H)
            scene = pyrender.Scene(bg_color=np.zeros(4), ambient_light=np.full(3, ambient))
            nodes = []
            gl_from_cv = _CV_TO_GL  # the world frame here is the OpenCV camera frame
            for mesh, pose in zip(meshes, poses):
                # world = OpenCV camera frame; the pyrender camera sits at the origin, flipped to GL.
                nodes.append(scene.add(self._pyrender_mesh(pyrender, mesh), pose=pose))
            cam_node = scene.add(self._camera(pyrender, K, znear, zfar), pose=gl_from_cv)
            flags = pyrender.RenderFlags.FLAT if shading == "flat" else pyrender.RenderFlags.NONE
            if shading == "lit":
                self._lights(pyrender, scene, cam_node, light_intensity, light_color)
                for lp in extra_light_poses:
                    scene.add(pyrender.PointLight(color=np.asarray(light_color, float), intensity=light_intensity * 2e5), pose=lp)
            color, depth = r.render(scene, flags=flags)
            self._rendered += 2
            seg_map = {node: np.array([i + 1, 0, 0], dtype=np.uint8) for i, node in enumerate(nodes)}
            seg, _ = r.render(scene, flags=pyrender.RenderFlags.SEG, seg_node_map=seg_map)
            inst = seg[:, :, 0].astype(np.int32) - 1
            depth = np.ascontiguousarray(depth, dtype=np.float32)
            inst[depth <= 0] = -1
            return SceneRender(np.ascontiguousarray(color[:, :, :3]), depth, inst)

        return self._call(task)
