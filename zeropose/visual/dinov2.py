"""DINOv2 visual backend (the paper's ViT feature extractor), loaded from a local weight file.

The network is timm's DINOv2 ViT (``vit_small_patch14_dinov2`` etc.) built with
``pretrained=False`` and ``img_size=224`` (a 16 x 16 grid of 14 px patches, P = 256); its
weights come only from the file you pass -- nothing is ever downloaded. Accepted files:

* the official checkpoints published by facebookresearch/dinov2
  (``dinov2_vits14_pretrain.pth`` ...): keys ``cls_token``, ``pos_embed`` (1, 1 + 37*37, C) for
  518 px, ``mask_token``, ``patch_embed.proj.*``, ``blocks.N.{norm1,attn.qkv,attn.proj,ls1.gamma,
  norm2,mlp.fc1,mlp.fc2,ls2.gamma}.*`` (ViT-g: ``mlp.w12`` / ``mlp.w3``), ``norm.*``;
* the same in timm's layout, as ``.pth`` or ``.safetensors`` (optionally nested under
  ``model`` / ``state_dict`` / ``teacher`` and prefixed ``module.`` / ``backbone.``).

The position embedding is resampled once to 16 x 16 exactly as the official model does at run
time for a 224 px input (bicubic, ``scale_factor = (16 + 0.1) / 37``, no antialiasing), so the
features equal those of the official ``forward_features`` at 224 px.

Outputs: ``image`` = final-norm CLS token, ``patches`` = final-norm patch tokens, each
L2-normalised; ``patch_valid`` = patches whose 14 x 14 cell is at least 30 % covered by the mask.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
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
from zeropose.errors import BackendLoadError
from zeropose.visual.base import VisualEmbeddings

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
CROP_SIZE = 224
PATCH_SIZE = 14
GRID = CROP_SIZE // PATCH_SIZE  # 16
PATCH_VALID_MIN_COVERAGE = 0.3
_POS_INTERP_OFFSET = 0.1  # the official DINOv2 interpolate_pos_encoding offset


@dataclass(frozen=True)
class DINOv2Arch:
    """One DINOv2 architecture: timm model name and the shapes a checkpoint of it has."""

    arch: str
    timm_name: str
    embed_dim: int
    depth: int
    num_heads: int
    swiglu: bool = False


ARCHS: dict[str, DINOv2Arch] = {
    "vits14": DINOv2Arch("vits14", "vit_small_patch14_dinov2", 384, 12, 6),
    "vitb14": DINOv2Arch("vitb14", "vit_base_patch14_dinov2", 768, 12, 12),
    "vitl14": DINOv2Arch("vitl14", "vit_large_patch14_dinov2", 1024, 24, 16),
    "vitg14": DINOv2Arch("vitg14", "vit_giant_patch14_dinov2", 1536, 40, 24, swiglu=True),
}
PRECISIONS = ("fp32", "fp16", "bf16")
_BLOCK_RE = re.compile(r"^blocks\.(\d+)\.")


def build_dinov2_model(arch: str, *, device: str = "cpu", meta: bool = False):
    """The timm DINOv2 ViT for ``arch`` at 224 px, without weights (random, or on the meta device)."""
    spec = _arch(arch)
    set_offline_env()
    torch = import_optional("torch", "dinov2")
    timm = import_optional("timm", "dinov2")
    kwargs = dict(pretrained=False, img_size=CROP_SIZE, num_classes=0)
    if meta:
        with torch.device("meta"):
            return timm.create_model(spec.timm_name, **kwargs)
    return timm.create_model(spec.timm_name, **kwargs).to(device)


def resample_pos_embed_official(pos_embed, grid: int = GRID):
    """(1, 1 + M*M, C) position embedding -> (1, 1 + grid*grid, C) as official DINOv2 does it.

    Bicubic, ``scale_factor = (grid + 0.1) / M``, no antialiasing, computed in float32; the class
    position stays as is. A (1, 1 + grid*grid, C) input is returned unchanged.
    """
    torch = import_optional("torch", "dinov2")
    n = pos_embed.shape[1] - 1
    m = int(round(math.sqrt(n)))
    if pos_embed.ndim != 3 or pos_embed.shape[0] != 1 or m * m != n:
        raise ValueError(f"pos_embed must be (1, 1 + M*M, C), got {tuple(pos_embed.shape)}")
    if m == grid:
        return pos_embed
    dtype = pos_embed.dtype
    pe = pos_embed.float()
    cls_pos, patch_pos = pe[:, :1], pe[:, 1:]
    dim = pe.shape[-1]
    scale = float((grid + _POS_INTERP_OFFSET) / m)
    patch_pos = torch.nn.functional.interpolate(
        patch_pos.reshape(1, m, m, dim).permute(0, 3, 1, 2),
        scale_factor=(scale, scale),
        mode="bicubic",
        antialias=False,
    )
    if patch_pos.shape[-2:] != (grid, grid):
        raise ValueError(f"pos_embed resampling gave {tuple(patch_pos.shape[-2:])}, expected {(grid, grid)}")
    patch_pos = patch_pos.permute(0, 2, 3, 1).reshape(1, grid * grid, dim)
    return torch.cat([cls_pos, patch_pos], dim=1).to(dtype)


class DINOv2Backend:
    """DINOv2 ViT-{S,B,L,g}/14 embeddings of 224 px crops, from a local weight file.

    weights: path of the checkpoint (see module doc). arch: "vits14" | "vitb14" | "vitl14" |
    "vitg14". device: a torch device string ("cpu", "cuda:0", ...); nothing is moved anywhere
    else. precision: "fp32", or "fp16" / "bf16" (autocast, CUDA devices only). batch_size: crops
    per forward pass. setting_name: the setting that named ``weights`` (for error messages).

    Raises :class:`~zeropose.errors.BackendLoadError` for a missing / unreadable / wrong-arch file
    and :class:`~zeropose.errors.NeuralDependencyError` (an ImportError) without torch / timm.
    """

    name = "dinov2"
    crop_size = CROP_SIZE

    def __init__(
        self,
        weights: str | Path,
        arch: str = "vits14",
        device: str = "cpu",
        precision: str = "fp32",
        batch_size: int = 32,
        *,
        setting_name: str = WEIGHT_SETTINGS["dinov2"],
    ) -> None:
        spec = _arch(arch)
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        expected = _expected(spec)
        path = require_weights_file(weights, setting=setting_name, expected=expected)
        set_offline_env()
        torch = import_optional("torch", "dinov2")
        self._torch = torch
        self._device = torch_device(torch, device, "dinov2")
        if precision != "fp32" and self._device.type != "cuda":
            raise ValueError(f"precision {precision!r} needs a CUDA device (got device {device!r}); use 'fp32'")

        state = _read_state_dict(path, setting_name, expected)
        state = convert_checkpoint(state, arch, path=path, setting=setting_name)
        model = build_dinov2_model(arch, meta=True)
        try:
            model.load_state_dict(state, strict=True, assign=True)
        except RuntimeError as exc:
            raise BackendLoadError(
                setting=setting_name, path=path, expected=expected,
                problem=f"weights do not fit the {arch} network: {_short(exc)}",
            ) from exc
        leftovers = [n for n, t in list(model.named_parameters()) + list(model.named_buffers()) if t.is_meta]
        if leftovers:
            raise BackendLoadError(
                setting=setting_name, path=path, expected=expected,
                problem=f"checkpoint leaves tensors unset: {leftovers[:5]}",
            )
        model = model.eval().requires_grad_(False).to(self._device)

        self._model = model
        self.arch = arch
        self.precision = precision
        self.batch_size = int(batch_size)
        self.embed_dim = spec.embed_dim
        self.num_patches = GRID * GRID
        self.weights_path = path
        self.weights_sha256 = sha256_file(path)
        self.version = f"{arch}-{self.weights_sha256[:12]}"
        self._mean = torch.tensor(IMAGENET_MEAN, dtype=torch.float32, device=self._device).view(1, 3, 1, 1)
        self._std = torch.tensor(IMAGENET_STD, dtype=torch.float32, device=self._device).view(1, 3, 1, 1)

    @property
    def device(self) -> str:
        return str(self._device)

    def embed(self, crops: np.ndarray, masks: np.ndarray) -> VisualEmbeddings:
        """crops (B, 224, 224, 3) uint8 RGB, masks (B, 224, 224) bool -> embeddings.

        Returns image (B, C) float32, patches (B, 256, C) float32 (both L2-normalised, C = 384 /
        768 / 1024 / 1536), patch_valid (B, 256) bool (row-major 16 x 16 grid).
        """
        crops = np.asarray(crops)
        masks = np.asarray(masks)
        S = self.crop_size
        if crops.ndim != 4 or crops.shape[1:] != (S, S, 3) or crops.dtype != np.uint8:
            raise ValueError(f"crops must be (B, {S}, {S}, 3) uint8, got {crops.shape} {crops.dtype}")
        if masks.shape != crops.shape[:3]:
            raise ValueError(f"masks must be {crops.shape[:3]} bool, got {masks.shape} {masks.dtype}")
        masks = masks.astype(bool, copy=False)
        B, C, P = crops.shape[0], self.embed_dim, self.num_patches
        image = np.zeros((B, C), np.float32)
        patches = np.zeros((B, P, C), np.float32)
        for start in range(0, B, self.batch_size):
            stop = min(B, start + self.batch_size)
            img, pat = self._forward(crops[start:stop])
            image[start:stop] = img
            patches[start:stop] = pat
        coverage = masks.reshape(B, GRID, PATCH_SIZE, GRID, PATCH_SIZE).mean(axis=(2, 4), dtype=np.float64)
        patch_valid = (coverage >= PATCH_VALID_MIN_COVERAGE).reshape(B, P)
        return VisualEmbeddings(image=image, patches=patches, patch_valid=patch_valid)

    def _forward(self, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """crops (b, 224, 224, 3) uint8 -> (CLS (b, C), patches (b, 256, C)) float32, L2-normalised."""
        torch = self._torch
        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(crops)).to(self._device)
            x = x.permute(0, 3, 1, 2).float().div_(255.0)
            x = (x - self._mean) / self._std
            if self.precision == "fp32":
                tokens = self._model.forward_features(x)
            else:
                dtype = torch.float16 if self.precision == "fp16" else torch.bfloat16
                with torch.autocast(device_type=self._device.type, dtype=dtype):
                    tokens = self._model.forward_features(x)
            tokens = torch.nn.functional.normalize(tokens.float(), dim=-1)
            return tokens[:, 0].cpu().numpy(), tokens[:, 1:].cpu().numpy()


# ----------------------------------------------------------------------------- helpers


def _arch(arch: str) -> DINOv2Arch:
    if arch not in ARCHS:
        raise ValueError(f"arch must be one of {tuple(ARCHS)}, got {arch!r}")
    return ARCHS[arch]


def _expected(spec: DINOv2Arch) -> str:
    return (
        f"a DINOv2 {spec.arch} checkpoint (.pth or .safetensors; official facebookresearch/dinov2 or timm "
        f"key layout; embed dim {spec.embed_dim}, {spec.depth} blocks, patch size {PATCH_SIZE})"
    )


def _short(exc: BaseException, limit: int = 400) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[:limit] + " ..."


def _read_state_dict(path: Path, setting: str, expected: str) -> dict[str, Any]:
    """Read a .safetensors or torch checkpoint (weights only, on CPU) into a flat dict."""
    torch = import_optional("torch", "dinov2")
    try:
        if path.suffix.lower() == ".safetensors":
            st = import_optional("safetensors.torch", "dinov2")
            obj: Any = st.load_file(str(path), device="cpu")
        else:
            obj = torch.load(str(path), map_location="cpu", weights_only=True)
    except ImportError:
        raise
    except Exception as exc:  # noqa: BLE001  (any unreadable file is one user-facing condition)
        raise BackendLoadError(
            setting=setting, path=path, expected=expected,
            problem=f"not a readable checkpoint ({type(exc).__name__}: {_short(exc, 200)})",
        ) from exc
    for _ in range(3):  # unwrap {"model": ...} / {"state_dict": ...} / {"teacher": ...}
        if isinstance(obj, dict) and "cls_token" not in obj:
            inner = next((obj[k] for k in ("model", "state_dict", "teacher") if isinstance(obj.get(k), dict)), None)
            if inner is None:
                break
            obj = inner
    if not isinstance(obj, dict) or not obj:
        raise BackendLoadError(
            setting=setting, path=path, expected=expected,
            problem=f"checkpoint holds a {type(obj).__name__}, not a state dict",
        )
    for prefix in ("module.", "backbone."):
        if all(isinstance(k, str) and k.startswith(prefix) for k in obj):
            obj = {k[len(prefix):]: v for k, v in obj.items()}
    bad = [k for k, v in obj.items() if not isinstance(v, torch.Tensor)]
    if bad:
        raise BackendLoadError(
            setting=setting, path=path, expected=expected,
            problem=f"state dict has non-tensor entries: {bad[:5]}",
        )
    return dict(obj)


def official_key_to_timm(key: str) -> str | None:
    """Official DINOv2 key -> timm key (ViT-g ``mlp.w12`` / ``mlp.w3`` -> ``mlp.fc1`` / ``mlp.fc2``); None to drop."""
    if key == "mask_token":
        return None  # used by DINOv2 training only
    key = re.sub(r"^(blocks\.\d+\.mlp\.)w12\.", r"\1fc1.", key)
    return re.sub(r"^(blocks\.\d+\.mlp\.)w3\.", r"\1fc2.", key)


def convert_checkpoint(
    state: dict[str, Any],
    arch: str,
    *,
    path: str | Path | None = None,
    setting: str = WEIGHT_SETTINGS["dinov2"],
) -> dict[str, Any]:
    """Check that ``state`` (a flat state dict) is a DINOv2 ``arch`` checkpoint; return it in timm's layout.

    The position embedding is resampled to 16 x 16 (:func:`resample_pos_embed_official`), tensors
    are cast to float32. Raises :class:`BackendLoadError` (naming ``setting`` and ``path``) if not.
    """
    spec = _arch(arch)
    expected = _expected(spec)

    def fail(problem: str) -> BackendLoadError:
        return BackendLoadError(setting=setting, path=path, expected=expected, problem=problem)

    missing = [k for k in ("cls_token", "pos_embed", "patch_embed.proj.weight") if k not in state]
    if missing:
        raise fail(f"not a DINOv2 ViT checkpoint (no {', '.join(missing)}; {len(state)} keys, e.g. {list(state)[:4]})")
    if "register_tokens" in state:
        raise fail("this is a DINOv2-with-registers checkpoint (register_tokens), which is not supported")
    dim = int(state["cls_token"].shape[-1])
    depth = len({int(m.group(1)) for k in state if (m := _BLOCK_RE.match(k))})
    proj = state["patch_embed.proj.weight"]
    patch = int(proj.shape[-1]) if proj.ndim == 4 else -1
    if (dim, depth, patch) != (spec.embed_dim, spec.depth, PATCH_SIZE):
        guess = next((a.arch for a in ARCHS.values() if (a.embed_dim, a.depth) == (dim, depth)), None)
        what = f"a {guess} checkpoint" if guess and patch == PATCH_SIZE else "another network"
        raise fail(
            f"checkpoint is {what} (embed dim {dim}, {depth} blocks, patch size {patch}), "
            f"but arch={spec.arch!r} needs embed dim {spec.embed_dim}, {spec.depth} blocks, patch size {PATCH_SIZE}"
        )
    out: dict[str, Any] = {}
    for k, v in state.items():
        key = official_key_to_timm(k)
        if key is not None:
            out[key] = v.float()
    try:
        out["pos_embed"] = resample_pos_embed_official(out["pos_embed"]).contiguous()
    except ValueError as exc:
        raise fail(str(exc)) from exc
    return out
