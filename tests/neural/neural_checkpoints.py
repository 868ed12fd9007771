"""Random-weight checkpoints in the layouts the projects publish, made by the tests (nothing is
downloaded): DINOv2 (facebookresearch/dinov2 key names) and ultralytics YOLOv8 / FastSAM."""

from __future__ import annotations

from copy import deepcopy
from datetime import datetime


# Key names and shapes follow facebookresearch/dinov2 (dinov2/models/vision_transformer.py,
# layers/block.py, layers/swiglu_ffn.py, hub/backbones.py: img_size=518, patch 14, block_chunks=0).
def official_shapes(dim: int, depth: int, swiglu: bool = False, img_size: int = 518) -> dict[str, tuple]:
    g = img_size // 14
    shapes = {
        "cls_token": (1, 1, dim),
        "pos_embed": (1, 1 + g * g, dim),
        "mask_token": (1, dim),
        "patch_embed.proj.weight": (dim, 3, 14, 14),
        "patch_embed.proj.bias": (dim,),
    }
    hidden = 4 * dim
    if swiglu:  # SwiGLUFFNFused: hidden = (int(hidden * 2 / 3) + 7) // 8 * 8
        h = (int(hidden * 2 / 3) + 7) // 8 * 8
        mlp = {"mlp.w12.weight": (2 * h, dim), "mlp.w12.bias": (2 * h,), "mlp.w3.weight": (dim, h), "mlp.w3.bias": (dim,)}
    else:
        mlp = {"mlp.fc1.weight": (hidden, dim), "mlp.fc1.bias": (hidden,),
               "mlp.fc2.weight": (dim, hidden), "mlp.fc2.bias": (dim,)}
    for i in range(depth):
        block = {"norm1.weight": (dim,), "norm1.bias": (dim,), "attn.qkv.weight": (3 * dim, dim),
                 "attn.qkv.bias": (3 * dim,), "attn.proj.weight": (dim, dim), "attn.proj.bias": (dim,),
                 "ls1.gamma": (dim,), "norm2.weight": (dim,), "norm2.bias": (dim,), **mlp, "ls2.gamma": (dim,)}
        shapes.update({f"blocks.{i}.{k}": s for k, s in block.items()})
    shapes.update({"norm.weight": (dim,), "norm.bias": (dim,)})
    return shapes


def random_official_state(dim: int, depth: int, seed: int) -> dict:
    """A random DINOv2 state dict (official key layout) with sane scales: norms ~1, weights ~0.02."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    out = {}
    for k, shape in official_shapes(dim, depth).items():
        t = torch.randn(shape, generator=gen)
        if k.endswith(("norm1.weight", "norm2.weight")) or k == "norm.weight" or k.endswith("gamma"):
            t = 1.0 + 0.1 * t
        elif k == "mask_token":
            t = torch.zeros(shape)
        else:
            t = 0.02 * t
        out[k] = t
    return out


def build_ultralytics(cfg: str, nc: int, seed: int):
    """A random ultralytics model from its yaml (``yolov8s-seg.yaml`` = FastSAM-s's network)."""
    import torch
    from ultralytics.nn.tasks import DetectionModel, SegmentationModel

    torch.manual_seed(seed)
    cls = SegmentationModel if "seg" in cfg else DetectionModel
    return cls(cfg, nc=nc, verbose=False)


def save_ultralytics_checkpoint(model, path) -> None:
    """The checkpoint dict ultralytics' ``Model.save`` / trainer write: a pickled fp16 module + metadata."""
    import torch
    import ultralytics

    torch.save(
        {
            "date": datetime(2024, 1, 1).isoformat(),
            "version": ultralytics.__version__,
            "license": "AGPL-3.0 License (https://ultralytics.com/license)",
            "docs": "https://docs.ultralytics.com",
            "epoch": -1,
            "best_fitness": None,
            "model": deepcopy(model).half(),
            "ema": None,
            "updates": None,
            "optimizer": None,
            "train_args": {"task": "segment" if "Segment" in type(model).__name__ else "detect", "imgsz": 640},
        },
        path,
    )
