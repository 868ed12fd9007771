"""``zeropose eval DATASET_DIR``: a thin argparse wrapper around :func:`zeropose.bop.evaluate.evaluate_dataset`."""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path


def _fmt(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.3f}"


def _handler(args: argparse.Namespace) -> int:
    from zeropose.bop.evaluate import EvalConfig, evaluate_dataset

    cfg = EvalConfig(
        split=args.split, targets_file=args.targets, cache_dir=args.cache, method=args.method,
        num_templates=args.templates, gt_masks=args.gt_masks, grey_cad=args.grey_cad, viewpoint_filtering=not args.no_viewpoint_filtering,
        normalization=not args.no_normalization, top_k=args.top_k, max_images=args.max_images,
        visual_backend=args.visual, proposal_backend=args.proposals, reference_radius_mm=args.reference_radius,
        vsd=not args.no_vsd, label=args.label, progress=not args.no_progress,
        registration_seed=args.registration_seed,
    )
    dataset = Path(args.dataset_dir)
    out = Path(args.out) if args.out else Path("eval_reports") / f"{dataset.resolve().name}-{cfg.method_label}"
    cfg = replace(cfg, out_dir=out)
    res = evaluate_dataset(dataset, cfg)
    s, e = res.scores, res.errors
    print(f"{res.label} on {res.dataset}: AR {_fmt(s.ar)} (VSD {_fmt(s.ar_vsd)}, MSSD {_fmt(s.ar_mssd)}, "
          f"MSPD {_fmt(s.ar_mspd)}), mAP {_fmt(res.map)}, {_fmt(res.seconds_per_image)} s/image over {len(res.images)} images")
    print(f"matched {e.n_matched}/{e.n_valid_gt} GT instances; MSSD median {_fmt(e.mssd_mm_median)} mm "
          f"({_fmt(e.mssd_frac_median)} x diameter); viewpoint error template median {_fmt(e.viewpoint_template_deg_median)} deg")
    for n in res.notes:
        print(f"note: {n}", file=sys.stderr)
    print(f"report: {res.files.get('report', '')}")
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``eval`` subcommand on an ``argparse`` subparsers object."""
    p = subparsers.add_parser("eval", help="evaluate on a BOP dataset: BOP19 CSV, COCO json, AR / mAP report",
                              description="Onboard the dataset's models (cached), run the method over every BOP19 target "
                                          "image, write the results files and a report folder.")
    p.add_argument("dataset_dir", help="BOP dataset folder (models/, <split>/, test_targets_bop19.json); only read")
    p.add_argument("--split", default="test")
    p.add_argument("--targets", default="test_targets_bop19.json", help="targets file, relative to DATASET_DIR or absolute")
    p.add_argument("--out", default=None, help="report folder (default: eval_reports/<dataset>-<method>)")
    p.add_argument("--templates", type=int, default=42, help="templates per object (6, 12, 42, 162, 642)")
    p.add_argument("--method", default="dor", choices=["dor", "baseline"],
                   help="dor: the ZeroPose pipeline; baseline: FPFH + RANSAC + ICP of the whole model against the whole scene")
    p.add_argument("--gt-masks", action="store_true", help="feed GT mask_visib masks instead of discovery")
    p.add_argument("--grey-cad", action="store_true",
                   help="onboard the models with their colours removed (the scenes keep theirs): untextured CAD")
    p.add_argument("--no-viewpoint-filtering", action="store_true", help="ablation: register against the whole model cloud")
    p.add_argument("--no-normalization", action="store_true",
                   help="ablation: registration lengths in mm for a fixed reference radius (see --reference-radius)")
    p.add_argument("--reference-radius", type=float, default=None,
                   help="mm; with --no-normalization (default: the median r_O of the dataset's target models)")
    p.add_argument("--top-k", type=int, default=5, help="candidate viewpoints per instance")
    p.add_argument("--max-images", type=int, default=None, help="evaluate only the first N target images")
    p.add_argument("--cache", default=None, help="template cache folder (default: REPORT_DIR/../.cache)")
    p.add_argument("--visual", default="handcrafted")
    p.add_argument("--proposals", default="rgbd")
    p.add_argument("--label", default=None, help="method name in file names (default from the options)")
    p.add_argument("--no-vsd", action="store_true", help="skip AR_VSD (no rendering)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--registration-seed", type=int, default=0,
                   help="seed of the registration's RANSAC (AR moves with it: compare changes over several)")
    p.set_defaults(fn=_handler)
    return p
