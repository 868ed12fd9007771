"""The ``zeropose`` command: onboard, estimate, synth, eval, backends, serve."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


_WEIGHT_ENV = {"dinov2": "ZEROPOSE_DINOV2_WEIGHTS", "fastsam": "ZEROPOSE_FASTSAM_WEIGHTS", "sam": "ZEROPOSE_SAM_WEIGHTS"}


def _backend_kwargs(name: str) -> dict:
    """Constructor arguments of a backend from the environment (weight files, device)."""
    import os

    env = _WEIGHT_ENV.get(name)
    if env is None:
        return {}
    path = os.environ.get(env)
    if not path:
        raise ValueError(f"backend {name!r} needs a weight file: set {env}=/path/to/file (see docs/NEURAL.md)")
    kw = {"weights": path}
    if os.environ.get("ZEROPOSE_DEVICE"):
        kw["device"] = os.environ["ZEROPOSE_DEVICE"]
    if name == "dinov2" and os.environ.get("ZEROPOSE_DINOV2_ARCH"):
        kw["arch"] = os.environ["ZEROPOSE_DINOV2_ARCH"]
    return kw


def _visual(name: str):
    from zeropose.visual import create_visual_backend

    return create_visual_backend(name, **_backend_kwargs(name))


def _onboard(args) -> int:
    from zeropose.mesh import load_mesh
    from zeropose.onboarding import OnboardingConfig, onboard_timed, save_template_set

    model = load_mesh(args.mesh, units=args.units, decimate=args.decimate)
    cfg = OnboardingConfig(num_templates=args.templates, visual_backend=args.visual)
    res = onboard_timed(model, cfg, object_id=args.id or Path(args.mesh).stem, visual=_visual(args.visual))
    out = Path(args.output or Path(args.mesh).with_suffix(".templates.npz").name)
    save_template_set(res.templates, out)
    print(json.dumps({
        "object_id": res.templates.object_id, "output": str(out), "templates": res.templates.num_templates,
        "units": model.units, "units_inferred": model.units_inferred, "units_reason": model.units_reason,
        "diameter_mm": round(model.info.diameter, 3), "models_info": model.info.to_bop(),
        "has_color": bool(model.has_color),
        "timings_s": {k: round(v, 3) for k, v in vars(res.timings).items()},
    }, indent=2))
    from zeropose.visual import untextured_cad_warning

    warning = untextured_cad_warning(bool(model.has_color), args.visual)
    if warning is not None:
        print(f"warning: {warning} (--visual dinov2, weights as in docs/NEURAL.md).", file=sys.stderr)
    return 0


def _load_objects(paths, units: str, templates: int, visual: str):
    from zeropose.onboarding import OnboardingConfig, load_template_set, onboard

    sets = []
    for p in paths:
        if p.endswith(".npz"):
            sets.append(load_template_set(p))
        else:
            from zeropose.mesh import load_mesh

            sets.append(onboard(load_mesh(p, units=units), OnboardingConfig(num_templates=templates, visual_backend=visual),
                                object_id=Path(p).stem, visual=_visual(visual)))
    return sets


def _estimate(args) -> int:
    from zeropose.io import parse_K, read_depth, read_rgb, result_to_json
    from zeropose.pipeline import Estimator, Frame, PipelineConfig

    frame = Frame.create(read_rgb(args.rgb), read_depth(args.depth), parse_K(args.K), depth_scale=args.depth_scale)
    sets = _load_objects(args.objects, args.units, args.templates, args.visual)
    cfg = PipelineConfig(visual_backend=args.visual, proposal_backend=args.proposals, top_k=args.top_k,
                         grey_cad_colour=args.grey_cad_colour)
    if args.score_threshold is not None:
        cfg = cfg.with_overrides(score_threshold=args.score_threshold)
    from zeropose.discovery import create_proposal_backend

    with Estimator(cfg, visual=_visual(args.visual), proposals=create_proposal_backend(args.proposals, **_backend_kwargs(args.proposals)),
                   workers=args.workers) as est:
        result = est.estimate(frame, sets)
    print(json.dumps(result_to_json(result, include_masks=args.masks), indent=2))
    if args.overlay:
        from PIL import Image

        from zeropose.pipeline import draw_overlay

        Image.fromarray(draw_overlay(frame, result, sets)).save(args.overlay)
        print(f"overlay written to {args.overlay}", file=sys.stderr)
    return 0


def _backends(args) -> int:
    from zeropose.backends_report import backend_status

    for s in backend_status(None):
        print(f"{s.kind:9s} {s.name:12s} {'usable' if s.usable else 'unusable':9s} {s.reason}")
    return 0


def _serve(args) -> int:
    from app.cli import main as app_main  # the service lives in app/, outside the library

    argv = ["serve", "--host", args.host, "--port", str(args.port)] + (["--dev-key"] if args.dev_key else [])
    return app_main(argv)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="zeropose", description="CAD-prompted zero-shot 6D pose estimation")
    sub = p.add_subparsers(dest="command", required=True)

    o = sub.add_parser("onboard", help="render templates of a CAD model and store them (npz)")
    o.add_argument("mesh")
    o.add_argument("--units", default="auto", choices=["auto", "mm", "cm", "m", "in"])
    o.add_argument("--templates", type=int, default=42)
    o.add_argument("--visual", default="handcrafted")
    o.add_argument("--id", default=None)
    o.add_argument("--decimate", action="store_true")
    o.add_argument("-o", "--output", default=None)
    o.set_defaults(fn=_onboard)

    e = sub.add_parser("estimate", help="find the objects in one RGB-D frame and print poses as JSON")
    e.add_argument("--rgb", required=True)
    e.add_argument("--depth", required=True)
    e.add_argument("--K", required=True, help="fx,fy,cx,cy | 9 values | a JSON file")
    e.add_argument("--depth-scale", type=float, default=1.0, help="mm per depth unit (BOP: 1.0; 0.1 mm PNG: 0.1)")
    e.add_argument("--objects", nargs="+", required=True, help="template .npz files or meshes (onboarded on the fly)")
    e.add_argument("--units", default="auto")
    e.add_argument("--templates", type=int, default=42)
    e.add_argument("--visual", default="handcrafted")
    e.add_argument("--proposals", default="rgbd")
    e.add_argument("--top-k", type=int, default=5)
    e.add_argument("--score-threshold", type=float, default=None)
    e.add_argument("--grey-cad-colour", default="ignore", choices=["ignore", "match"],
                   help="objects whose CAD has no colour: compare shape only (ignore) or the grey too (match)")
    e.add_argument("--masks", action="store_true", help="include RLE masks in the JSON")
    e.add_argument("--overlay", default=None, help="write an overlay PNG here")
    e.add_argument("--workers", type=int, default=0, help="worker processes for the pose searches (0: in this process)")
    e.set_defaults(fn=_estimate)

    b = sub.add_parser("backends", help="list the backends and whether each is usable here")
    b.set_defaults(fn=_backends)

    s = sub.add_parser("serve", help="migrate the DB and run the HTTP service (embedded defaults)")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--dev-key", action="store_true")
    s.set_defaults(fn=_serve)

    for name, module in (("synth", "zeropose.synth.cli"), ("eval", "zeropose.bop.eval_cli")):
        try:
            mod = __import__(module, fromlist=["add_parser"])
        except ImportError:
            continue
        mod.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.fn(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"zeropose {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
