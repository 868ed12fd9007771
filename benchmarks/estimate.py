"""Per-stage time per frame and peak memory at 640x480 with 1, 3 and 8 prompted objects,
next to the baseline "global registration of the full CAD model cloud against the scene"
(FPFH + RANSAC + ICP; no discovery, no viewpoint filtering) in the same run.

Frame: the real YCB-V frame 000001 (640x480, depth 0.1 mm). Objects: the shared real meshes,
topped up with procedural parts to reach 8. Accuracy of both methods: benchmarks/bop_synth.py.
Usage: python benchmarks/estimate.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import REAL, SHARED_MESHES, YCBV_K, peak_rss_mb, table


def _objects(renderer, n_max: int = 8):
    import trimesh

    from zeropose.mesh import load_mesh
    from zeropose.onboarding import OnboardingConfig, onboard

    order = ["ycbv_obj_000002", "ycbv_obj_000001", "ycbv_sugar_box_m", "hope_000002", "tyol_obj_000019"]
    models = [(k, load_mesh(SHARED_MESHES[k][0], units=SHARED_MESHES[k][1])) for k in order if SHARED_MESHES[k][0].exists()]
    rng = np.random.default_rng(0)
    while len(models) < n_max:
        parts = [trimesh.creation.box(rng.uniform(20, 90, 3)) for _ in range(3)]
        for p in parts:
            p.apply_translation(rng.uniform(-30, 30, 3))
            p.visual.vertex_colors = list(rng.integers(30, 230, 3)) + [255]
        mesh = trimesh.util.concatenate(parts)
        models.append((f"procedural_{len(models)}", load_mesh(mesh.export(file_type="ply"), units="mm", file_type="ply")))
    sets = [onboard(m, OnboardingConfig(), object_id=name, renderer=renderer) for name, m in models[:n_max]]
    return models[:n_max], sets


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    from zeropose.geometry import backproject
    from zeropose.io import read_depth, read_rgb
    from zeropose.pipeline import Estimator, Frame
    from zeropose.registration import RegistrationConfig, global_registration_baseline
    from zeropose.render import Renderer

    rgb = read_rgb(REAL / "ycbv-frames-no-gt/posecnn/000001-color.png")
    depth = read_depth(REAL / "ycbv-frames-no-gt/posecnn/000001-depth.png")
    frame = Frame.create(rgb, depth, np.array(YCBV_K), depth_scale=0.1)
    renderer = Renderer()
    t0 = time.perf_counter()
    models, sets = _objects(renderer)
    renderer.close()
    print(f"onboarded {len(sets)} objects in {time.perf_counter() - t0:.1f} s (not part of the per-frame figures)")
    est = Estimator()
    est.estimate(frame, sets[:1])  # warm: imports, caches
    scene = backproject(frame.depth_mm, frame.K)
    rows = []
    for n in (1, 3, 8):
        sub = sets[:n]
        stages = {k: [] for k in ("discovery", "orientation", "registration", "total")}
        inst = 0
        for _ in range(args.repeats):
            r = est.estimate(frame, sub)
            for k in stages:
                stages[k].append(getattr(r.timings, k))
            inst = len(r.instances)
        base = []
        for _ in range(args.repeats):
            tb = time.perf_counter()
            for (name, model), ts in zip(models[:n], sub):
                try:
                    global_registration_baseline(scene, ts.model_points, max(2.0, 0.05 * ts.diameter), RegistrationConfig())
                except ValueError:
                    pass
            base.append(time.perf_counter() - tb)
        med = {k: float(np.median(v)) for k, v in stages.items()}
        b = float(np.median(base))
        rows.append(dict(objects=n, instances=inst, discovery=med["discovery"], orientation=med["orientation"],
                         registration=med["registration"], total=med["total"], baseline_total=b, speedup_vs_baseline=b / med["total"]))
    print("seconds per 640x480 frame (median of repeats); baseline = global registration per prompted object")
    print(table(rows, ["objects", "instances", "discovery", "orientation", "registration", "total", "baseline_total", "speedup_vs_baseline"]))
    print(f"peak RSS: {peak_rss_mb():.0f} MB; target: <= 1.5 s per frame for 3 objects")


if __name__ == "__main__":
    main()
