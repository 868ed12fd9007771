"""Where DOR loses each ground-truth instance: a per-GT funnel over a BOP dataset.

For every valid GT instance (a BOP19 target, visible >= 10%) it reports the furthest stage
that one of its *covering* proposals (mask IoU >= 0.5 with the GT ``mask_visib``) reached
with the GT's object id, and how good the final pose is:

  not proposed        no proposal covers it (or every covering one was too small to keep)
  under threshold     covered, but the object's best template cosine is under the threshold
  claimed by another  covered and given only other objects' ids
  no id (gate / nms)  covered, above the threshold, but gated (3D), ranked out or near-duplicate
  dropped (orient.)   given the id, not registered: revised-score NMS, visibility, the instance
                      budget, or the per-object miss rule (``max_misses_per_object``)
  rejected            registered, no pose or its quality under ``min_quality``
  lost after reg.     accepted, then another id of the proposal or a nearby pose won
  pose good           an output pose of the object within MSSD 0.1 x diameter of it (any mask:
                      as AR counts it; a merged proposal's pose can find it)
  pose wrong / coarse in the output with the id on a covering mask: MSSD > 0.3 / 0.1-0.3 x diameter

Usage: python benchmarks/funnel.py [--frames 30] [--held-out] [--grey-cad] [--seed 0]
(the bop_synth datasets, made by benchmarks/bop_synth.py; ``--dataset DIR`` for another).
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

STAGES = ("not proposed", "under threshold", "claimed by another", "no id (gate / nms)", "dropped (orient.)",
          "rejected", "lost after reg.", "pose wrong", "pose coarse", "pose good")


def _mssd_frac(cam_from_model: np.ndarray, g, ctx) -> float:
    """MSSD / diameter of a pose (4, 4) against GT instance ``g`` (the dataset's symmetries)."""
    from zeropose.bop.errors import mssd

    info = ctx.info[g.obj_id]
    return mssd(cam_from_model[:3, :3], cam_from_model[:3, 3], g.R, g.t, info["points"], ctx.syms[g.obj_id]) / info["diameter"]


def _flip_error(cam_from_model: np.ndarray, g, ctx) -> float:
    """The smallest MSSD / diameter of the pose turned 180 degrees about a model axis through
    the bounding-box centre (the turns verification tries): small when a wrong pose is a flip
    of a good one."""
    from zeropose.pipeline.verify import flips_about_center

    turns = flips_about_center(ctx.models[g.obj_id].info.center)
    return min(_mssd_frac(cam_from_model @ F, g, ctx) for F in turns)


def _traced_estimator(config):
    """An Estimator that records, per frame, the kept proposals, the candidates (proposal, id)
    and every registration (proposal, id, accepted)."""
    from zeropose.pipeline import Estimator
    from zeropose.pipeline.estimator import _max_visibility

    class Traced(Estimator):
        trace: dict

        def _discover(self, frame, sets, cfg, timing):
            backend, seen = self.proposal_backend, []

            class Recorder:  # the backend, keeping what it proposed (one thread: a diagnostic)
                name, version = backend.name, backend.version

                def propose(self, *args):
                    seen.append(backend.propose(*args))
                    return seen[-1]

            self.proposal_backend = Recorder()
            try:
                cands, emb, n = super()._discover(frame, sets, cfg, timing)
            finally:
                self.proposal_backend = backend
            raw = seen[0][: cfg.max_proposals]  # as _discover cuts and filters them: proposal_index is into these
            kept = [p for p in raw if _max_visibility(p.mask, frame, sets) >= cfg.min_visibility] if cfg.min_visibility > 0 else raw
            scores = None
            if emb is not None:  # each object's best template cosine per kept proposal
                scores = np.stack([(emb.image(j) @ emb.views[j].image.T).max(axis=1) for j in range(len(sets))], axis=1)
            thresholds = [cfg.colour_free_threshold if emb is not None and emb.free[j] else cfg.score_threshold
                          for j in range(len(sets))]
            self.trace = {"proposals": [p.mask for p in kept], "ids": [ts.object_id for ts in sets], "scores": scores,
                          "thresholds": thresholds, "cands": {(c.proposal_index, sets[c.object_pos].object_id) for c in cands},
                          "registered": {}}
            return cands, emb, n

        def _register(self, frame, c, ts, k_idx, cfg, *args, **kwargs):
            pose = super()._register(frame, c, ts, k_idx, cfg, *args, **kwargs)
            ok = pose is not None and pose.quality >= cfg.min_quality and pose.depth_fit >= cfg.min_depth_fit
            self.trace["registered"][(c.proposal_index, ts.object_id)] = ok
            return pose

    return Traced(config)


def funnel(dataset: Path, grey: bool, seed: int, cache: Path) -> tuple[Counter, dict[int, Counter], dict[int, int]]:
    """(stage counts, the same per object id, flips per object id) over the dataset's targets;
    templates from / into ``cache`` (bop_synth's template cache)."""
    from dataclasses import replace

    from zeropose.bop import dataset as ds
    from zeropose.bop.eval_context import load_context, load_frame
    from zeropose.bop.eval_types import EvalConfig
    from zeropose.bop.evaluate import registration_config_for
    from zeropose.bop.template_cache import onboard_all
    from zeropose.discovery.nms import mask_iou
    from zeropose.onboarding import OnboardingConfig
    from zeropose.pipeline import PipelineConfig
    from zeropose.render import Renderer

    cfg = EvalConfig(num_templates=42, grey_cad=grey, registration_seed=seed)
    ctx = load_context(dataset, cfg)
    ref = float(np.median([m.info.radius for m in ctx.models.values()]))
    reg = registration_config_for(True, ref)
    renderer = Renderer(mesh_cache=32)
    try:
        est = _traced_estimator(PipelineConfig(registration=replace(reg, seed=seed)))
        onb = OnboardingConfig(num_templates=42, visual_backend="handcrafted", seed=0, geometry=reg)
        sets, _, _ = onboard_all(ctx.models, ctx.mesh_files, onb, cache, renderer, est.visual_backend, grey)
    finally:
        renderer.close()
    counts: Counter = Counter()
    per_obj: dict[int, Counter] = {}
    flips: dict[int, int] = {}  # wrong poses that a 180 degree turn about a model axis makes good
    for key, objs in ctx.by_image.items():
        s, i = key
        frame = load_frame(ctx.split_dir, key, ctx.cams, objs)
        res = est.estimate(frame, [sets[o] for o in sorted(objs)])
        tr = est.trace
        props = np.stack(tr["proposals"]) if tr["proposals"] else None
        for k, g in enumerate(ctx.gts[key].instances):
            if g.obj_id not in objs or g.visib_fract < 0.1:
                continue
            oid = str(g.obj_id)
            gm = ds.load_mask(ds.mask_visib_path(ctx.split_dir, s, i, k))
            cover = np.flatnonzero(mask_iou(props, gm[None])[:, 0] >= 0.5).tolist() if props is not None else []
            stage = "not proposed"
            if cover:
                n = tr["ids"].index(oid)
                above = tr["scores"] is not None and any(tr["scores"][j, n] >= tr["thresholds"][n] for j in cover)
                mine = [j for j in cover if (j, oid) in tr["cands"]]
                others = any((j, o) in tr["cands"] for j in cover for o in tr["ids"] if o != oid)
                stage = "under threshold" if not above else ("claimed by another" if others else "no id (gate / nms)")
                if mine:
                    regd = [tr["registered"][(j, oid)] for j in mine if (j, oid) in tr["registered"]]
                    stage = "dropped (orient.)" if not regd else ("rejected" if not any(regd) else "lost after reg.")
            # found: an output pose of this object within 0.1 x diameter (as AR counts it, whatever
            # its mask); else the best pose among the output's instances on a covering mask
            errs = [(_mssd_frac(inst.pose.cam_from_model, g, ctx), inst) for inst in res.instances
                    if inst.object_id == oid and inst.pose is not None]
            good = [e for e, _ in errs if e < 0.1]
            near = [(e, inst) for e, inst in errs if mask_iou(inst.mask[None], gm[None])[0, 0] >= 0.5]
            if good:
                stage = "pose good"
            elif near:
                e, inst = min(near, key=lambda ei: ei[0])
                stage = "pose coarse" if e < 0.3 else "pose wrong"
                if stage == "pose wrong" and _flip_error(inst.pose.cam_from_model, g, ctx) < 0.1:
                    flips[g.obj_id] = flips.get(g.obj_id, 0) + 1
            counts[stage] += 1
            per_obj.setdefault(g.obj_id, Counter())[stage] += 1
    return counts, per_obj, flips


def main() -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    import bop_synth

    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--held-out", action="store_true", help="the held-out set (seed 7) instead of the development set")
    ap.add_argument("--dataset", type=Path, default=None, help="another BOP dataset folder (with mask_visib)")
    ap.add_argument("--grey-cad", action="store_true", help="onboard every model grey (as bop_synth's grey-CAD row)")
    ap.add_argument("--seed", type=int, default=0, help="registration seed")
    args = ap.parse_args()
    folder = args.dataset or bop_synth.dataset(args.frames, seed=7 if args.held_out else bop_synth.SEED)
    counts, per_obj, flips = funnel(folder, args.grey_cad, args.seed, bop_synth.DATA / "cache")
    total = sum(counts.values())
    print(f"{folder.name}: {total} valid GT instances{' (grey CAD)' if args.grey_cad else ''}, registration seed {args.seed}")
    objs = sorted(per_obj)
    print(f"{'stage':<22}{'all':>6}" + "".join(f"{'obj ' + str(o):>8}" for o in objs))
    for st in STAGES:
        print(f"{st:<22}{counts[st]:>6}" + "".join(f"{per_obj[o][st]:>8}" for o in objs))
        if st == "pose wrong":
            print(f"{'  of which flips':<22}{sum(flips.values()):>6}" + "".join(f"{flips.get(o, 0):>8}" for o in objs)
                  + "   (a 180 degree turn about a model axis makes them < 0.1 x diameter)")


if __name__ == "__main__":
    main()
