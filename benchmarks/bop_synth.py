"""BOP19 evaluation on a fixed synthetic dataset: the DOR pipeline vs the global-registration
baseline, and DOR ablations (no viewpoint filtering, no normalisation, top-1 vs top-5, GT masks
instead of discovery), and DOR with grey CAD: every model onboarded with its colours removed
while the scenes keep theirs (``EvalConfig.grey_cad``), what untextured plant CAD meets on
coloured parts (the HOPE and TYO-L models are coloured; the shared YCB-V ones are grey both ways).

The dataset (made once with ``zeropose.synth`` from the shared real meshes, then reused from
``benchmarks/.data/``) interleaves tabletop scenes (light occlusion) and piled bin scenes
(heavy occlusion, visible fractions down to a few percent): 4 objects, 1-2 instances each,
distractors, sensor-like depth and colour noise. Symmetries in ``models_info.json`` are the
detected geometric ones, kept only for plain (untextured, one-colour) models (here the grey
YCB-V can; none is detected on the grey cracker box). DOR and the baseline run on all frames;
the ablations on the first ``--ablation-frames`` frames (alternating tabletop and bin scenes),
next to DOR and the baseline re-scored on the same frames. Reports of every run land in
``benchmarks/.data/reports/``.

The defaults of the pipeline were tuned on the seed-2024 set; ``--seed 7`` gives a held-out set of the
same kind, for figures nobody tuned on.

Usage: python benchmarks/bop_synth.py [--frames 30] [--ablation-frames 4] [--templates 42] [--seed 2024] [--seeds 1] [--regen]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

from _common import REAL, ROOT, table

DATA = ROOT / "benchmarks" / ".data"
MESHES = {
    1: REAL / "meshes/ycbv/obj_000001.ply",
    2: REAL / "meshes/ycbv/obj_000002.ply",
    3: REAL / "meshes/hope/hope_000002.ply",
    4: REAL / "tyol-scene19-frame10/models/obj_000019.ply",
}
IMAGES_PER_SCENE = 2
SEED = 2024


def _synth_configs(frames: int, seed: int = SEED):
    """(tabletop config, bin config) whose scenes interleave into ``frames`` images."""
    from zeropose.synth import SceneConfig, SynthConfig

    n_scenes = math.ceil(frames / IMAGES_PER_SCENE)
    n_table, n_bin = (n_scenes + 1) // 2, n_scenes // 2
    table_cfg = SynthConfig(num_scenes=n_table, images_per_scene=IMAGES_PER_SCENE, seed=seed, detect_symmetry=True,
                            scene=SceneConfig(mode="tabletop", instances_per_object=(1, 2), density=0.5))
    bin_cfg = SynthConfig(num_scenes=max(1, n_bin), images_per_scene=IMAGES_PER_SCENE, seed=seed + 1, detect_symmetry=True,
                          scene=SceneConfig(mode="bin", instances_per_object=(1, 2), density=1.2))
    return table_cfg, bin_cfg, n_bin


def _merge(parts: list[tuple[Path, int]], out: Path) -> None:
    """Interleave the scenes of BOP folders into ``out`` (scene ids 1..), one part after the other per round."""
    (out / "test").mkdir(parents=True)
    shutil.copytree(parts[0][0] / "models", out / "models")
    targets, next_id = [], 1
    rounds = max(n for _, n in parts)
    for r in range(1, rounds + 1):
        for src, n in parts:
            if r > n:
                continue
            shutil.copytree(src / "test" / f"{r:06d}", out / "test" / f"{next_id:06d}")
            for t in json.loads((src / "test_targets_bop19.json").read_text()):
                if t["scene_id"] == r:
                    targets.append({**t, "scene_id": next_id})
            next_id += 1
    (out / "test_targets_bop19.json").write_text(json.dumps(targets, indent=1))


def _plain_symmetries_only(folder: Path) -> dict[int, bool]:
    """Keep the detected (geometric) symmetries in models_info.json only for models without
    texture or colour variation: as in BOP, a texture breaks a shape symmetry."""
    import numpy as np

    from zeropose.mesh import load_mesh

    path = folder / "models" / "models_info.json"
    info = json.loads(path.read_text())
    kept = {}
    for k, entry in info.items():
        visual = load_mesh(folder / "models" / f"obj_{int(k):06d}.ply", units="mm").mesh.visual
        plain = visual.kind is None or (visual.kind == "vertex" and len(np.unique(np.asarray(visual.vertex_colors), axis=0)) <= 1)
        if not plain:
            entry.pop("symmetries_discrete", None)
            entry.pop("symmetries_continuous", None)
        kept[int(k)] = bool(entry.get("symmetries_discrete") or entry.get("symmetries_continuous"))
    path.write_text(json.dumps(info, indent=2))
    return kept


def _trim(folder: Path, frames: int) -> None:
    """Keep only the first ``frames`` target images (by scene, image id) in the targets file."""
    targets = json.loads((folder / "test_targets_bop19.json").read_text())
    keys = sorted({(t["scene_id"], t["im_id"]) for t in targets})[:frames]
    keep = set(keys)
    (folder / "test_targets_bop19.json").write_text(json.dumps([t for t in targets if (t["scene_id"], t["im_id"]) in keep], indent=1))


def dataset(frames: int, regen: bool = False, renderer=None, seed: int = SEED) -> Path:
    """The benchmark dataset folder (generated on first use, keyed by its settings)."""
    from zeropose.synth import generate_dataset

    table_cfg, bin_cfg, n_bin = _synth_configs(frames, seed)
    key_src = json.dumps({"table": table_cfg.to_dict(), "bin": bin_cfg.to_dict(), "frames": frames, "symmetries": "plain-only",
                          "meshes": {k: [p.name, p.stat().st_size] for k, p in MESHES.items()}}, sort_keys=True)
    folder = DATA / f"bop_synth-{hashlib.sha256(key_src.encode()).hexdigest()[:10]}"
    if (folder / "complete.json").is_file() and not regen:
        return folder
    shutil.rmtree(folder, ignore_errors=True)
    tmp = DATA / "tmp-parts"
    shutil.rmtree(tmp, ignore_errors=True)
    t0 = time.perf_counter()
    parts = [(generate_dataset(MESHES, tmp / "tabletop", table_cfg, renderer=renderer), table_cfg.num_scenes)]
    if n_bin:
        parts.append((generate_dataset(MESHES, tmp / "bin", bin_cfg, renderer=renderer), bin_cfg.num_scenes))
    _merge(parts, folder)
    _trim(folder, frames)
    symmetric = _plain_symmetries_only(folder)
    shutil.rmtree(tmp, ignore_errors=True)
    (folder / "complete.json").write_text(json.dumps({"settings": json.loads(key_src), "generated_s": time.perf_counter() - t0,
                                                      "symmetric_objects": [k for k, v in symmetric.items() if v]}))
    return folder


def _row(name: str, frames: int, scores, seg_map: float, sec: float, base=None) -> dict:
    r = dict(method=name, frames=frames, AR=scores.ar, AR_VSD=scores.ar_vsd, AR_MSSD=scores.ar_mssd, AR_MSPD=scores.ar_mspd,
             mAP=seg_map, s_per_img=sec)
    if base is not None:
        r["AR_x_base"] = scores.ar / base["AR"] if base["AR"] > 0 else float("inf")
        r["s_x_base"] = sec / base["s_per_img"] if base["s_per_img"] > 0 else float("nan")
    return r


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--ablation-frames", type=int, default=4)
    ap.add_argument("--templates", type=int, default=42)
    ap.add_argument("--regen", action="store_true", help="regenerate the dataset")
    ap.add_argument("--seed", type=int, default=SEED, help=f"scene seed (default {SEED}: the development set "
                    "every default was tuned on; any other seed gives a held-out set)")
    ap.add_argument("--seeds", type=int, default=1, help="also run DOR and DOR with grey CAD with registration seeds "
                    "1..N-1 and print each row's AR per seed, mean and range (RANSAC's draws move AR by a few hundredths)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args()
    if args.seeds < 1:
        sys.exit("--seeds must be >= 1")
    if args.ablation_frames > args.frames:
        sys.exit("--ablation-frames must be <= --frames")

    from zeropose.bop.evaluate import EvalConfig, evaluate_dataset, score_subset
    from zeropose.render import Renderer

    t_start = time.perf_counter()
    renderer = Renderer(mesh_cache=32)
    try:
        folder = dataset(args.frames, args.regen, renderer, args.seed)
        t_data = time.perf_counter() - t_start
        base_cfg = EvalConfig(num_templates=args.templates, cache_dir=DATA / "cache", progress=not args.no_progress, gallery_frames=2)
        runs, wall = {}, {}

        def run(name: str, cfg: EvalConfig):
            t0 = time.perf_counter()
            runs[name] = evaluate_dataset(folder, replace(cfg, out_dir=DATA / "reports" / cfg.method_label), renderer=renderer)
            wall[name] = time.perf_counter() - t0
            r = runs[name]
            print(f"[{time.perf_counter() - t_start:6.0f} s] {name}: AR {r.scores.ar:.3f}, {r.seconds_per_image:.2f} s/img "
                  f"({wall[name]:.0f} s wall, onboarding {r.onboarding_s:.0f} s)", file=sys.stderr)

        run("DOR (top-5)", base_cfg)
        run("baseline", replace(base_cfg, method="baseline"))
        run("DOR, grey CAD", replace(base_cfg, grey_cad=True))
        n = args.ablation_frames
        sub = replace(base_cfg, max_images=n)
        run("no viewpoint filtering", replace(sub, viewpoint_filtering=False))
        run("no normalisation", replace(sub, normalization=False))
        run("top-1", replace(sub, top_k=1))
        run("GT masks", replace(sub, gt_masks=True))

        dor, bl = runs["DOR (top-5)"], runs["baseline"]
        b_row = _row("baseline", len(bl.images), bl.scores, bl.map, bl.seconds_per_image)
        grey = runs["DOR, grey CAD"]
        rows = [b_row, _row("DOR (top-5)", len(dor.images), dor.scores, dor.map, dor.seconds_per_image, b_row),
                _row("DOR, grey CAD", len(grey.images), grey.scores, grey.map, grey.seconds_per_image, b_row)]
        bs = score_subset(folder, bl, n, renderer=renderer)
        ds_ = score_subset(folder, dor, n, renderer=renderer)
        bs_row = _row(f"baseline [first {n}]", n, bs.scores, bs.map, bs.seconds_per_image)
        rows += [bs_row, _row(f"DOR (top-5) [first {n}]", n, ds_.scores, ds_.map, ds_.seconds_per_image, bs_row)]
        for name in ("no viewpoint filtering", "no normalisation", "top-1", "GT masks"):
            r = runs[name]
            rows.append(_row(f"{name} [first {n}]", len(r.images), r.scores, r.map, r.seconds_per_image, bs_row))
        for seed in range(1, args.seeds):
            run(f"DOR (top-5) rs{seed}", replace(base_cfg, registration_seed=seed))
            run(f"DOR, grey CAD rs{seed}", replace(base_cfg, grey_cad=True, registration_seed=seed))
    finally:
        renderer.close()

    info = json.loads((folder / "complete.json").read_text())
    n_targets = dor.scores.n_targets
    vis = {k: v.n_targets for k, v in dor.scores.per_visibility.items()}
    print(f"BOP19 on {folder.name}: {args.frames} frames, {len(MESHES)} objects (symmetric in models_info: "
          f"{info.get('symmetric_objects')}), {n_targets} valid GT instances (by visib_fract: {vis}), {args.templates} "
          "templates, handcrafted visual backend, rgbd proposals")
    print(table(rows, ["method", "frames", "AR", "AR_VSD", "AR_MSSD", "AR_MSPD", "mAP", "s_per_img", "AR_x_base", "s_x_base"]))
    e = dor.errors
    print(f"DOR matched {e.n_matched}/{e.n_valid_gt}: MSSD median {e.mssd_mm_median:.1f} mm, viewpoint error of the chosen "
          f"template median {e.viewpoint_template_deg_median:.1f} deg (mean {e.viewpoint_template_deg_mean:.1f})")
    print("per object AR, DOR / DOR with grey CAD: " + ", ".join(
        f"obj {k} {v.ar:.3f} / {grey.scores.per_object[k].ar:.3f}" for k, v in dor.scores.per_object.items()))
    print("DOR per visibility bucket: " + ", ".join(f"{k} AR {v.ar:.3f} (n={v.n_targets})" for k, v in dor.scores.per_visibility.items()))
    print("ratios (x_base) are against the baseline on the same frames; s_per_img is wall-clock per image on this machine")
    if args.seeds > 1:
        spread = []
        for name in ("DOR (top-5)", "DOR, grey CAD"):
            ars = [runs[name].scores.ar] + [runs[f"{name} rs{k}"].scores.ar for k in range(1, args.seeds)]
            spread.append({"method": name, **{f"AR_seed{k}": a for k, a in enumerate(ars)}, "mean": sum(ars) / len(ars),
                           "range": max(ars) - min(ars)})
        print(f"registration seeds 0..{args.seeds - 1} (RANSAC's draws), all {args.frames} frames:")
        print(table(spread, list(spread[0])))
    print(f"dataset {'generated' if t_data > 5 else 'reused'} ({info['generated_s']:.0f} s when generated); "
          f"total wall {time.perf_counter() - t_start:.0f} s; reports in {DATA / 'reports'}")


if __name__ == "__main__":
    main()
