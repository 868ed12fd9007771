"""SAM proposal backend (segment-anything's automatic mask generator), from a local checkpoint.

Uses Meta's ``segment-anything`` package (Apache-2.0) and an official ``sam_vit_{b,l,h}_*.pth``
state dict given by path; nothing is downloaded. The generator prompts SAM with a uniform
``points_per_side`` x ``points_per_side`` point grid (as the paper does), filters masks by
predicted IoU and stability, and removes duplicates by box NMS. MobileSAM (TinyViT) checkpoints
are not supported (segment-anything cannot build that encoder).

Slow on CPU (the ViT-B image encoder alone takes tens of seconds per frame on two cores): meant
for a GPU ``device``.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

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

#: model type -> image-encoder embedding dim / depth of the official checkpoints.
SAM_TYPES: dict[str, tuple[int, int]] = {"vit_b": (768, 12), "vit_l": (1024, 24), "vit_h": (1280, 32)}
_PIXEL_MEAN = (123.675, 116.28, 103.53)  # segment_anything.modeling.Sam defaults (non-persistent buffers)
_PIXEL_STD = (58.395, 57.12, 57.375)


def _expected(model_type: str) -> str:
    dim, depth = SAM_TYPES[model_type]
    return (
        f"an official SAM {model_type} state dict (sam_{model_type}_*.pth from segment-anything; "
        f"image encoder embed dim {dim}, {depth} blocks)"
    )


def load_sam_model(path: str | Path, model_type: str, *, setting: str = WEIGHT_SETTINGS["sam"]):
    """Build segment-anything's ``Sam`` for ``model_type`` from a local state dict (on CPU, eval mode)."""
    if model_type not in SAM_TYPES:
        raise ValueError(f"model_type must be one of {tuple(SAM_TYPES)}, got {model_type!r}")
    expected = _expected(model_type)
    path = require_weights_file(path, setting=setting, expected=expected)
    set_offline_env()
    torch = import_optional("torch", "sam")
    sa = import_optional("segment_anything", "sam")

    def fail(problem: str) -> BackendLoadError:
        return BackendLoadError(setting=setting, path=path, expected=expected, problem=problem)

    try:
        state: Any = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001
        raise fail(f"not a readable checkpoint ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from exc
    if isinstance(state, dict) and "image_encoder.patch_embed.proj.weight" not in state:
        state = state.get("model", state.get("state_dict", state))
    if not isinstance(state, dict) or "image_encoder.patch_embed.proj.weight" not in state:
        keys = list(state)[:4] if isinstance(state, dict) else type(state).__name__
        raise fail(f"not a SAM checkpoint (no image_encoder.patch_embed.proj.weight; got {keys})")
    dim = int(state["image_encoder.patch_embed.proj.weight"].shape[0])
    depth = len({k.split(".")[2] for k in state if k.startswith("image_encoder.blocks.")})
    if (dim, depth) != SAM_TYPES[model_type]:
        guess = next((t for t, spec in SAM_TYPES.items() if spec == (dim, depth)), "another network")
        raise fail(f"checkpoint is {guess} (embed dim {dim}, {depth} blocks), but model_type={model_type!r}")
    with torch.device("meta"):
        sam = sa.sam_model_registry[model_type](checkpoint=None)
    try:
        sam.load_state_dict({k: v.float() for k, v in state.items()}, strict=True, assign=True)
    except RuntimeError as exc:
        raise fail(f"weights do not fit SAM {model_type}: {' '.join(str(exc).split())[:400]}") from exc
    sam.register_buffer("pixel_mean", torch.tensor(_PIXEL_MEAN).view(-1, 1, 1), persistent=False)
    sam.register_buffer("pixel_std", torch.tensor(_PIXEL_STD).view(-1, 1, 1), persistent=False)
    leftovers = [n for n, t in list(sam.named_parameters()) + list(sam.named_buffers()) if t.is_meta]
    if leftovers:
        raise fail(f"checkpoint leaves tensors unset: {leftovers[:5]}")
    return sam.eval().requires_grad_(False)


class SAMBackend:
    """Class-agnostic masks from SAM's automatic mask generator (point-grid prompting).

    weights: path of the SAM state dict; model_type: "vit_b" | "vit_l" | "vit_h"; device: torch
    device string. points_per_side, points_per_batch, pred_iou_thresh, stability_score_thresh,
    box_nms_thresh: ``SamAutomaticMaskGenerator`` settings (its defaults). min_area: smallest
    kept mask, px. setting_name: the setting that named ``weights`` (for error messages).
    """

    name = "sam"

    def __init__(
        self,
        weights: str | Path,
        model_type: str = "vit_b",
        device: str = "cpu",
        points_per_side: int = 32,
        points_per_batch: int = 64,
        pred_iou_thresh: float = 0.88,
        stability_score_thresh: float = 0.95,
        box_nms_thresh: float = 0.7,
        min_area: int = 128,
        *,
        setting_name: str = WEIGHT_SETTINGS["sam"],
    ) -> None:
        sam = load_sam_model(weights, model_type, setting=setting_name)
        path = require_weights_file(weights, setting=setting_name, expected=_expected(model_type))
        self.weights_path = path
        self.weights_sha256 = sha256_file(path)
        self.model_type = model_type
        self._setup(sam, f"{model_type}-{self.weights_sha256[:12]}", device, points_per_side, points_per_batch,
                    pred_iou_thresh, stability_score_thresh, box_nms_thresh, min_area)

    @classmethod
    def from_model(cls, sam, version: str, device: str = "cpu", points_per_side: int = 32, points_per_batch: int = 64,
                   pred_iou_thresh: float = 0.88, stability_score_thresh: float = 0.95, box_nms_thresh: float = 0.7,
                   min_area: int = 128) -> SAMBackend:
        """Wrap an already built ``segment_anything`` ``Sam`` module (e.g. a small one in tests)."""
        self = cls.__new__(cls)
        self.weights_path = None
        self.weights_sha256 = None
        self.model_type = "custom"
        self._setup(sam, version, device, points_per_side, points_per_batch, pred_iou_thresh,
                    stability_score_thresh, box_nms_thresh, min_area)
        return self

    def _setup(self, sam, version, device, points_per_side, points_per_batch, pred_iou_thresh,
               stability_score_thresh, box_nms_thresh, min_area) -> None:
        if int(points_per_side) < 1 or int(points_per_batch) < 1 or int(min_area) < 0:
            raise ValueError(
                f"need points_per_side >= 1, points_per_batch >= 1, min_area >= 0, "
                f"got {(points_per_side, points_per_batch, min_area)}"
            )
        torch = import_optional("torch", "sam")
        amg = import_optional("segment_anything.automatic_mask_generator", "sam")
        self._device = torch_device(torch, device, "sam")
        self._sam = sam.eval().requires_grad_(False).to(self._device)
        self._generator = amg.SamAutomaticMaskGenerator(
            self._sam,
            points_per_side=int(points_per_side),
            points_per_batch=int(points_per_batch),
            pred_iou_thresh=float(pred_iou_thresh),
            stability_score_thresh=float(stability_score_thresh),
            box_nms_thresh=float(box_nms_thresh),
            output_mode="binary_mask",
        )
        self._torch = torch
        self._lock = threading.Lock()  # the generator's predictor keeps the current image
        self.version = version
        self.points_per_side = int(points_per_side)
        self.min_area = int(min_area)

    @property
    def device(self) -> str:
        return str(self._device)

    def propose(self, rgb: np.ndarray, depth_mm: np.ndarray, K: np.ndarray) -> list[Proposal]:
        """rgb (H, W, 3) uint8, depth_mm (H, W) float32 (unused), K (3, 3) (unused) -> proposals.

        Masks are (H, W) bool with at least ``min_area`` pixels; score = SAM's predicted IoU;
        sorted by descending score.
        """
        rgb, _, _ = check_propose_inputs(rgb, depth_mm, K)
        with self._lock, self._torch.inference_mode():
            records = self._generator.generate(np.ascontiguousarray(rgb))
        records = sorted(records, key=lambda r: -float(r["predicted_iou"]))
        return [
            Proposal(mask=np.asarray(r["segmentation"], dtype=bool), score=float(r["predicted_iou"]))
            for r in records
            if int(np.count_nonzero(r["segmentation"])) >= self.min_area
        ]
