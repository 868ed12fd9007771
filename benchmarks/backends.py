"""Time per image (and per crop) of each visual and proposal backend, beside the weight-free defaults.

Visual backends (``handcrafted`` vs ``dinov2`` ViT-S/14 and ViT-B/14) embed a batch of 42
crops of 224 px (one object's templates at the default onboarding level) and a batch of 100
proposal crops (a cluttered frame). Proposal backends (``rgbd`` vs ``fastsam`` FastSAM-s) run
on one 640 x 480 frame: the real YCB-V PoseCNN frame 000001 when the shared data is there,
else a synthetic one. Ratios are against the default of the same row group, measured in the
same run.

Weights: random-weight checkpoints in the official layouts are made in a temporary folder
(timing does not depend on the values), unless ``ZEROPOSE_DINOV2_WEIGHTS`` (architecture
``ZEROPOSE_DINOV2_ARCH``, default vits14) or ``ZEROPOSE_FASTSAM_WEIGHTS`` name real files.
Random FastSAM weights give near-uniform scores, so they run at ``conf`` 0.001 by default:
up to ``max_det`` masks, the post-processing worst case (real weights: FastSAM's 0.4).

Usage: python benchmarks/backends.py [--device cpu|cuda] [--fp16] [--repeat N]
  [--archs vits14,vitb14] [--template-crops 42] [--proposal-crops 100] [--fastsam-imgsz 640]
Times are medians of ``--repeat`` runs after one warm-up call (on 2 crops for the visual
backends, on the frame for proposal backends); the load column is the
backend's construction (reading weights, building the network).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import REAL, YCBV_K, peak_rss_mb, table

YCBV_FRAME = REAL / "ycbv-frames-no-gt" / "posecnn" / "000001"
YCBV_DEPTH_SCALE = 0.1  # depth PNG units: 0.1 mm


# --------------------------------------------------------------------------- inputs


def load_frame() -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """rgb (480, 640, 3) uint8, depth (480, 640) float32 mm, K (3, 3), and where it came from."""
    rgb_path, depth_path = Path(f"{YCBV_FRAME}-color.png"), Path(f"{YCBV_FRAME}-depth.png")
    if rgb_path.is_file() and depth_path.is_file():
        from zeropose.io import read_depth, read_rgb

        depth = read_depth(depth_path).astype(np.float32) * YCBV_DEPTH_SCALE
        return read_rgb(rgb_path), depth, np.array(YCBV_K, float), "YCB-V PoseCNN 000001 (real)"
    rng = np.random.default_rng(0)
    H, W = 480, 640
    rgb = np.full((H, W, 3), 110, np.uint8)
    depth = np.full((H, W), 900.0, np.float32)
    for _ in range(8):  # boxes standing 40-120 mm in front of a table at 900 mm
        x, y = rng.integers(0, W - 120), rng.integers(0, H - 100)
        w, h = rng.integers(40, 120), rng.integers(40, 100)
        rgb[y : y + h, x : x + w] = rng.integers(20, 240, 3)
        depth[y : y + h, x : x + w] = 900.0 - rng.uniform(40, 120)
    rgb = np.clip(rgb + rng.normal(0, 4, rgb.shape), 0, 255).astype(np.uint8)
    K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    return rgb, depth, K, "synthetic (shared YCB-V frame not found)"


def make_crops(rgb: np.ndarray, n: int, size: int = 224, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n square crops (n, size, size, 3) uint8 of elliptical regions of ``rgb`` and their masks (n, size, size) bool."""
    from zeropose.render.crop import crop_square

    rng = np.random.default_rng(seed)
    H, W = rgb.shape[:2]
    yy, xx = np.mgrid[:H, :W]
    crops = np.zeros((n, size, size, 3), np.uint8)
    masks = np.zeros((n, size, size), bool)
    for i in range(n):
        cx, cy = rng.uniform(60, W - 60), rng.uniform(60, H - 60)
        ax, ay = rng.uniform(15, 80), rng.uniform(15, 80)
        m = ((xx - cx) / ax) ** 2 + ((yy - cy) / ay) ** 2 <= 1.0
        c = crop_square(rgb, m, size)
        crops[i], masks[i] = c.rgb, c.mask
    return crops, masks


# --------------------------------------------------------------------------- random checkpoints


def save_random_dinov2(path: Path, arch: str, seed: int = 0) -> None:
    """A random DINOv2 ``arch`` checkpoint in facebookresearch/dinov2's key layout (fp16, 518 px positions)."""
    import torch

    from zeropose.visual.dinov2 import ARCHS

    spec = ARCHS[arch]
    if spec.swiglu:
        raise ValueError(f"random checkpoints are made for the MLP archs only, not {arch}")
    d, g = spec.embed_dim, 518 // 14
    shapes = {"cls_token": (1, 1, d), "pos_embed": (1, 1 + g * g, d), "mask_token": (1, d),
              "patch_embed.proj.weight": (d, 3, 14, 14), "patch_embed.proj.bias": (d,),
              "norm.weight": (d,), "norm.bias": (d,)}
    block = {"norm1.weight": (d,), "norm1.bias": (d,), "attn.qkv.weight": (3 * d, d), "attn.qkv.bias": (3 * d,),
             "attn.proj.weight": (d, d), "attn.proj.bias": (d,), "ls1.gamma": (d,), "norm2.weight": (d,),
             "norm2.bias": (d,), "mlp.fc1.weight": (4 * d, d), "mlp.fc1.bias": (4 * d,),
             "mlp.fc2.weight": (d, 4 * d), "mlp.fc2.bias": (d,), "ls2.gamma": (d,)}
    for i in range(spec.depth):
        shapes.update({f"blocks.{i}.{k}": s for k, s in block.items()})
    gen = torch.Generator().manual_seed(seed)
    state = {}
    for k, s in shapes.items():
        t = torch.randn(s, generator=gen)
        t = 1.0 + 0.1 * t if k.endswith(("norm1.weight", "norm2.weight", "norm.weight", "gamma")) else 0.02 * t
        state[k] = t.half()
    torch.save(state, path)


def save_random_fastsam_s(path: Path, seed: int = 0) -> None:
    """A random FastSAM-s (YOLOv8s-seg, 1 class) saved as ultralytics saves checkpoints."""
    from copy import deepcopy

    import torch

    from zeropose.backends_report import set_offline_env

    set_offline_env()
    import ultralytics
    from ultralytics.nn.tasks import SegmentationModel

    torch.manual_seed(seed)
    model = SegmentationModel("yolov8s-seg.yaml", nc=1, verbose=False)
    torch.save({"date": "2024-01-01T00:00:00", "version": ultralytics.__version__, "license": "AGPL-3.0 License",
                "epoch": -1, "best_fitness": None, "model": deepcopy(model).half(), "ema": None, "updates": None,
                "optimizer": None, "train_args": {"task": "segment", "imgsz": 640}}, path)


# --------------------------------------------------------------------------- timing


def timed(fn, repeat: int, warmup=None) -> tuple[float, object]:
    """Median wall seconds of ``repeat`` calls of ``fn`` after one warm-up call (of ``warmup``,
    default ``fn``), and the last result."""
    out = (warmup or fn)()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def built(factory) -> tuple[object, float]:
    t0 = time.perf_counter()
    obj = factory()
    return obj, time.perf_counter() - t0


def main() -> None:
    import torch

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", choices=["cpu", "cuda"], default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--fp16", action="store_true", help="DINOv2 under fp16 autocast (CUDA only)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--archs", default="vits14,vitb14")
    ap.add_argument("--template-crops", type=int, default=42)
    ap.add_argument("--proposal-crops", type=int, default=100)
    ap.add_argument("--fastsam-imgsz", type=int, default=640)
    ap.add_argument("--fastsam-conf", type=float, default=None, help="default: 0.4 (real weights), 0.001 (random)")
    ap.add_argument("--skip-visual", action="store_true")
    ap.add_argument("--skip-proposals", action="store_true")
    args = ap.parse_args()
    if args.fp16 and args.device != "cuda":
        ap.error("--fp16 needs --device cuda")
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    device = args.device
    precision = "fp16" if args.fp16 else "fp32"

    from zeropose.discovery import create_proposal_backend
    from zeropose.visual import create_visual_backend

    rgb, depth, K, source = load_frame()
    print(f"device {device} ({torch.cuda.get_device_name(0) if device == 'cuda' else f'{os.cpu_count()} CPU cores'}), "
          f"torch {torch.__version__}, {torch.get_num_threads()} torch threads, repeat {args.repeat}, frame: {source}")
    rows_v: list[dict] = []
    rows_p: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_visual:
            batches = {"templates": make_crops(rgb, args.template_crops, seed=1),
                       "proposals": make_crops(rgb, args.proposal_crops, seed=2)}
            backends = [("handcrafted", "-", "none", lambda: create_visual_backend("handcrafted"))]
            real_w, real_arch = os.environ.get("ZEROPOSE_DINOV2_WEIGHTS"), os.environ.get("ZEROPOSE_DINOV2_ARCH", "vits14")
            for arch in [a.strip() for a in args.archs.split(",") if a.strip()]:
                if real_w and arch == real_arch:
                    path, kind = real_w, "file"
                else:
                    path, kind = Path(tmp) / f"dinov2_{arch}_pretrain.pth", "random"
                    save_random_dinov2(path, arch)
                backends.append(("dinov2", f"{arch} {precision}", kind,
                                 lambda p=path, a=arch: create_visual_backend(
                                     "dinov2", weights=str(p), arch=a, device=device, precision=precision)))
            base: dict[str, float] = {}
            for name, variant, kind, factory in backends:
                backend, load_s = built(factory)
                for batch, (crops, masks) in batches.items():
                    s, _ = timed(lambda: backend.embed(crops, masks), args.repeat,
                                 warmup=lambda: backend.embed(crops[:2], masks[:2]))
                    base.setdefault(batch, s)
                    rows_v.append({"backend": name, "variant": variant, "weights": kind,
                                   "device": "cpu" if name == "handcrafted" else device, "batch": f"{batch} x{len(crops)}",
                                   "load_s": load_s, "s_per_batch": s, "ms_per_crop": 1000 * s / len(crops),
                                   "x_default": s / base[batch]})
                del backend
                if device == "cuda":
                    torch.cuda.empty_cache()

        if not args.skip_proposals:
            real_f = os.environ.get("ZEROPOSE_FASTSAM_WEIGHTS")
            if real_f:
                fpath, kind, conf = real_f, "file", 0.4
            else:
                fpath, kind, conf = Path(tmp) / "FastSAM-s.pt", "random", 0.001
                save_random_fastsam_s(fpath)
            conf = args.fastsam_conf if args.fastsam_conf is not None else conf
            props = [("rgbd", "-", "none", "cpu", lambda: create_proposal_backend("rgbd")),
                     ("fastsam", f"s imgsz {args.fastsam_imgsz} conf {conf:g}", kind, device,
                      lambda: create_proposal_backend("fastsam", weights=str(fpath), device=device,
                                                      imgsz=args.fastsam_imgsz, conf=conf))]
            base_p = None
            for name, variant, wkind, dev, factory in props:
                backend, load_s = built(factory)
                s, out = timed(lambda: backend.propose(rgb, depth, K), args.repeat)
                base_p = base_p or s
                rows_p.append({"backend": name, "variant": variant, "weights": wkind, "device": dev,
                               "frame": f"{rgb.shape[1]}x{rgb.shape[0]}", "load_s": load_s, "s_per_image": s,
                               "proposals": len(out), "x_default": s / base_p})
                del backend

    if rows_v:
        print("\nvisual backends: embedding a batch of 224 px crops (x_default: vs handcrafted, same batch)")
        print(table(rows_v, ["backend", "variant", "weights", "device", "batch", "load_s", "s_per_batch",
                             "ms_per_crop", "x_default"]))
    if rows_p:
        print("\nproposal backends: one frame (x_default: vs rgbd)")
        print(table(rows_p, ["backend", "variant", "weights", "device", "frame", "load_s", "s_per_image",
                             "proposals", "x_default"]))
    print(f"\npeak RSS: {peak_rss_mb():.0f} MB")
    if device == "cuda":
        print(f"peak CUDA memory: {torch.cuda.max_memory_allocated() / 2**20:.0f} MiB")


if __name__ == "__main__":
    main()
