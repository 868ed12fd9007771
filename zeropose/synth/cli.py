"""``zeropose synth``: write a synthetic BOP dataset from CAD models."""

from __future__ import annotations

import json
import sys
from pathlib import Path

SHARED_MESHES = {
    1: "meshes/ycbv/obj_000001.ply",
    2: "meshes/ycbv/obj_000002.ply",
    3: "meshes/hope/hope_000002.ply",
    4: "tyol-scene19-frame10/models/obj_000019.ply",
}
DEFAULT_REAL_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"


def shared_model_paths(real_dir: str | Path = DEFAULT_REAL_DIR) -> dict[int, Path]:
    """Object id -> path of the shared real meshes (all mm) that exist under ``real_dir``."""
    real_dir = Path(real_dir)
    return {k: real_dir / rel for k, rel in SHARED_MESHES.items() if (real_dir / rel).is_file()}


def parse_model_args(values: list[str]) -> dict[int, Path]:
    """``["1=a.ply", "2=b.obj"]`` -> {1: Path("a.ply"), 2: Path("b.obj")}; raises ValueError."""
    out: dict[int, Path] = {}
    for v in values:
        key, sep, path = v.partition("=")
        if not sep or not key.strip().isdigit() or not path:
            raise ValueError(f"--models entries must be OBJ_ID=PATH with an integer id >= 1, got {v!r}")
        k = int(key)
        if k < 1 or k in out:
            raise ValueError(f"object id {k} is invalid (must be >= 1) or given twice")
        out[k] = Path(path)
    return out


def _run(args) -> int:
    from zeropose.synth.config import DepthNoiseConfig, ImageNoiseConfig, SceneConfig, SynthConfig
    from zeropose.synth.generate import timed_generate

    models = parse_model_args(args.models or [])
    if args.shared:
        shared = shared_model_paths(args.shared_dir)
        if not shared:
            raise FileNotFoundError(f"no shared meshes found under {args.shared_dir}")
        offset = max(models, default=0)
        models.update({offset + k: p for k, p in shared.items()})
    if not models:
        raise ValueError("give --models OBJ_ID=PATH ... and/or --shared")
    scene = SceneConfig(mode=args.mode, density=args.density, instances_per_object=(args.min_instances, args.max_instances))
    cfg = SynthConfig(
        num_scenes=args.scenes,
        images_per_scene=args.images,
        seed=args.seed,
        depth_scale=args.depth_scale,
        units=args.units,
        target_faces=args.target_faces,
        detect_symmetry=not args.no_symmetry,
        scene=scene,
        depth_noise=DepthNoiseConfig(enabled=not args.no_noise),
        image_noise=ImageNoiseConfig(enabled=not args.no_noise),
    )

    def progress(done: int, total: int) -> None:
        print(f"\r{done}/{total} images", end="", file=sys.stderr, flush=True)

    out, timing = timed_generate(models, args.out_dir, cfg, overwrite=args.overwrite, progress=progress)
    print(file=sys.stderr)
    print(json.dumps({
        "output": str(out), "objects": {str(k): str(p) for k, p in sorted(models.items())}, "images": timing.images,
        "setup_s": round(timing.setup_s, 2), "total_s": round(timing.total_s, 2), "images_per_s": round(timing.images_per_s, 3),
    }, indent=2))
    return 0


def add_parser(subparsers) -> None:
    """Register the ``synth`` subcommand on an argparse ``subparsers`` object."""
    s = subparsers.add_parser("synth", help="generate a synthetic BOP-format RGB-D test dataset from CAD models")
    s.add_argument("out_dir")
    s.add_argument("--models", nargs="+", default=[], metavar="OBJ_ID=PATH", help="object id = mesh file")
    s.add_argument("--shared", action="store_true", help="add the shared real meshes (ids after those of --models)")
    s.add_argument("--shared-dir", default=str(DEFAULT_REAL_DIR), help="folder of the shared real data")
    s.add_argument("--scenes", type=int, default=1)
    s.add_argument("--images", type=int, default=4, help="images per scene")
    s.add_argument("--mode", choices=["bin", "tabletop"], default="bin")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--units", default="mm", choices=["auto", "mm", "cm", "m", "in"])
    s.add_argument("--density", type=float, default=0.5, help="floor coverage by objects (occlusion)")
    s.add_argument("--min-instances", type=int, default=1)
    s.add_argument("--max-instances", type=int, default=3)
    s.add_argument("--depth-scale", type=float, default=1.0, help="mm per depth PNG unit (0.1 for sub-mm)")
    s.add_argument("--target-faces", type=int, default=None, help="decimate larger models to this many faces")
    s.add_argument("--no-symmetry", action="store_true", help="skip symmetry detection for models_info.json")
    s.add_argument("--no-noise", action="store_true", help="exact depth and clean colour")
    s.add_argument("--overwrite", action="store_true")
    s.set_defaults(fn=_run)


__all__ = ["SHARED_MESHES", "shared_model_paths", "parse_model_args", "add_parser"]
