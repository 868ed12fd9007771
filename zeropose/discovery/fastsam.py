"""FastSAM proposal backend (the paper's class-agnostic segmenter), from a local ultralytics ``.pt``.

FastSAM-s / FastSAM-x are single-class YOLOv8-seg models; ``ultralytics.FastSAM`` loads them.
The file must exist locally: this backend never downloads (``YOLO_OFFLINE=1`` and
``YOLO_AUTOINSTALL=0`` are set before ultralytics is imported, and a missing path is refused
before ultralytics sees it, since ultralytics would otherwise try to fetch a bare asset name).

Modes:

* ``"everything"``: every mask FastSAM finds above ``conf``, after its NMS at ``iou``.
* ``"grid"``: the paper's point-grid prompting -- a uniform ``grid_points`` x ``grid_points``
  grid of foreground points (cell centres) is passed as FastSAM point prompts; ultralytics then
  keeps each "everything" mask that contains at least one grid point (masks are not merged).

Masks come back at frame resolution (``retina_masks=True``) as bool (H, W); masks smaller than
``min_area`` pixels are dropped. The score is FastSAM's box confidence. Proposals are sorted by
descending score.

Note: ultralytics checkpoints are pickled modules (loaded with ``weights_only=False`` by
ultralytics): only load weight files you trust.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from zeropose.backends_report import (
    WEIGHT_SETTINGS,
    import_optional,
    require_weights_file,
    set_offline_env,
    sha256_file,
    torch_device,
)
from zeropose.discovery.base import Proposal, check_propose_inputs
from zeropose.errors import BackendLoadError

MODES = ("everything", "grid")
def undo_pil_patch() -> None:
    """ultralytics replaces ``PIL.Image.open`` process-wide with a wrapper that, on an image it
    cannot identify, tries to install and import ``pi-heif``; that turns a plain "not an image"
    error elsewhere in the process (e.g. the service's upload checks) into an ImportError.
    Put PIL's own function back."""
    import sys

    patches = sys.modules.get("ultralytics.utils.patches")
    original = getattr(patches, "_image_open", None)
    if original is not None:
        from PIL import Image

        Image.open = original


_EXPECTED = "a FastSAM checkpoint (.pt saved by ultralytics: FastSAM-s.pt / FastSAM-x.pt, a 1-class YOLOv8-seg model)"


def point_grid(height: int, width: int, n: int) -> np.ndarray:
    """(n*n, 2) int64 pixel (x, y) of a uniform n x n grid of cell centres over a (height, width) image."""
    if height < 1 or width < 1 or n < 1:
        raise ValueError(f"need height, width, n >= 1, got {(height, width, n)}")
    offs = (np.arange(n) + 0.5) / n
    xs = np.minimum((offs * width).astype(np.int64), width - 1)
    ys = np.minimum((offs * height).astype(np.int64), height - 1)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


class FastSAMBackend:
    """Class-agnostic masks from FastSAM.

    weights: path of the FastSAM ``.pt``. device: torch device string ("cpu", "cuda:0"). imgsz:
    inference size (640; the FastSAM authors use 1024). conf / iou: FastSAM confidence and NMS
    IoU thresholds. min_area: smallest kept mask, px. mode: "everything" | "grid"; grid_points:
    points per side in grid mode. max_det: most masks per frame. setting_name: the setting that
    named ``weights`` (for error messages).
    """

    name = "fastsam"

    def __init__(
        self,
        weights: str | Path,
        device: str = "cpu",
        imgsz: int = 640,
        conf: float = 0.4,
        iou: float = 0.9,
        min_area: int = 128,
        mode: str = "everything",
        grid_points: int = 32,
        max_det: int = 300,
        *,
        setting_name: str = WEIGHT_SETTINGS["fastsam"],
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if int(imgsz) < 32 or int(imgsz) % 32:
            raise ValueError(f"imgsz must be a positive multiple of 32, got {imgsz}")
        if not (0.0 <= conf <= 1.0 and 0.0 <= iou <= 1.0):
            raise ValueError(f"conf and iou must lie in [0, 1], got conf={conf}, iou={iou}")
        if int(min_area) < 0 or int(grid_points) < 1 or int(max_det) < 1:
            raise ValueError(f"need min_area >= 0, grid_points >= 1, max_det >= 1, got {(min_area, grid_points, max_det)}")
        path = require_weights_file(weights, setting=setting_name, expected=_EXPECTED)
        set_offline_env()
        torch = import_optional("torch", "fastsam")
        import_optional("torchvision", "fastsam")
        fastsam_mod = import_optional("ultralytics.models.fastsam", "fastsam")
        undo_pil_patch()
        self._torch = torch
        self._device = torch_device(torch, device, "fastsam")

        try:
            model = fastsam_mod.FastSAM(str(path))
        except ImportError:
            raise
        except Exception as exc:  # noqa: BLE001  (ultralytics raises TypeError/RuntimeError/... for bad files)
            text = " ".join(str(exc).split())[:300]
            raise BackendLoadError(
                setting=setting_name, path=path, expected=_EXPECTED,
                problem=f"ultralytics could not load it ({type(exc).__name__}: {text})",
            ) from exc
        net = getattr(model, "model", None)
        names = getattr(net, "names", None) or {}
        tasks = import_optional("ultralytics.nn.tasks", "fastsam")
        if not isinstance(net, tasks.SegmentationModel):
            raise BackendLoadError(
                setting=setting_name, path=path, expected=_EXPECTED,
                problem=f"checkpoint holds a {type(net).__name__} (ultralytics task {model.task!r}), "
                f"not a segmentation model",
            )
        if len(names) != 1:
            raise BackendLoadError(
                setting=setting_name, path=path, expected=_EXPECTED,
                problem=f"checkpoint is a {len(names)}-class segmentation model; FastSAM has 1 class",
            )
        self._model = model
        self._lock = threading.Lock()  # ultralytics predictors keep per-call state
        self.imgsz = int(imgsz)
        self.conf = float(conf)
        self.iou = float(iou)
        self.min_area = int(min_area)
        self.mode = mode
        self.grid_points = int(grid_points)
        self.max_det = int(max_det)
        self.weights_path = path
        self.weights_sha256 = sha256_file(path)
        self.version = self.weights_sha256[:12]

    @property
    def device(self) -> str:
        return str(self._device)

    def propose(self, rgb: np.ndarray, depth_mm: np.ndarray, K: np.ndarray) -> list[Proposal]:
        """rgb (H, W, 3) uint8, depth_mm (H, W) float32 (unused), K (3, 3) (unused) -> proposals.

        Each proposal's mask is (H, W) bool with at least ``min_area`` pixels; sorted by score.
        """
        rgb, H, W = check_propose_inputs(rgb, depth_mm, K)
        bgr = np.ascontiguousarray(rgb[:, :, ::-1])  # ultralytics reads numpy images as BGR
        prompts = {}
        if self.mode == "grid":
            pts = point_grid(H, W, self.grid_points)
            prompts = {"points": pts.tolist(), "labels": [1] * len(pts)}
        with self._lock:
            results = self._model.predict(
                bgr,
                device=str(self._device),
                imgsz=self.imgsz,
                conf=self.conf,
                iou=self.iou,
                max_det=self.max_det,
                retina_masks=True,
                verbose=False,
                save=False,
                **prompts,
            )
        result = results[0]
        if result.masks is None or len(result) == 0:
            return []
        masks = result.masks.data
        if tuple(masks.shape[1:]) != (H, W):  # retina masks are at frame size already; be safe
            masks = self._torch.nn.functional.interpolate(masks[None].float(), size=(H, W), mode="bilinear")[0]
        masks = (masks > 0.5).cpu().numpy()
        scores = result.boxes.conf.float().cpu().numpy()
        areas = masks.reshape(len(masks), -1).sum(axis=1)
        order = np.argsort(-scores, kind="stable")
        return [
            Proposal(mask=masks[i], score=float(scores[i]))
            for i in order
            if areas[i] >= self.min_area
        ]
