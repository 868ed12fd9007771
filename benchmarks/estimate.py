"""Per-stage time per frame and peak memory at 640x480 with 1, 3 and 8 prompted objects,
next to the baseline "global registration of the full CAD model cloud against the scene"
(FPFH + RANSAC + ICP; no discovery, no viewpoint filtering) in the same run.

Frame: the real YCB-V frame 000001 (640x480, depth 0.1 mm). Objects: the shared real meshes,
topped up with procedural parts to reach 8. Accuracy of both methods: benchmarks/bop_synth.py.
Each object count is timed in-process and, with ``--workers N`` (default 2, 0 = skip), with the
per-candidate poses (search, verification) in N worker processes (same instances, same bits). ``cpu`` columns:
CPU seconds per frame of this process and the workers, ``cpu_est`` of this process alone (the serial
part: discovery, orientation, sending the tasks), next to the wall-clock ones.
Usage: python benchmarks/estimate.py [--repeats 3] [--workers 2] [--grey-cad-colour ignore|match]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import REAL, SHARED_MESHES, YCBV_K, cpu_seconds, peak_rss_mb, table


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
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the second DOR column (0: skip it)")
    ap.add_argument("--grey-cad-colour", default="ignore", choices=["ignore", "match"],
                    help="PipelineConfig.grey_cad_colour (the YCB-V cracker box and can are grey CAD)")
    args = ap.parse_args()
    from zeropose.geometry import backproject
    from zeropose.io import read_depth, read_rgb
    from zeropose.pipeline import Estimator, Frame, PipelineConfig
    from zeropose.pipeline.workers import WorkerPool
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
    cfg = PipelineConfig(grey_cad_colour=args.grey_cad_colour)
    est = Estimator(cfg)
    est.estimate(frame, sets)  # warm: imports, per-object caches (template views, widths)
    pool = WorkerPool(args.workers) if args.workers > 0 else None
    par = None
    if pool is not None:
        pool.start()
        par = Estimator(cfg, visual=est.visual_backend, proposals=est.proposal_backend, workers=pool)
        par.estimate(frame, sets)
    scene = backproject(frame.depth_mm, frame.K)
    rows = []

    def timed(estimator, sub, pids=()):
        stages = {k: [] for k in ("discovery", "orientation", "registration", "total", "cpu", "cpu_est")}
        r = None
        for _ in range(args.repeats):
            c0, e0 = cpu_seconds(pids), time.process_time()
            r = estimator.estimate(frame, sub)
            stages["cpu"].append(cpu_seconds(pids) - c0)
            stages["cpu_est"].append(time.process_time() - e0)
            for k in ("discovery", "orientation", "registration", "total"):
                stages[k].append(getattr(r.timings, k))
        return {k: float(np.median(v)) for k, v in stages.items()}, r

    for n in (1, 3, 8):
        sub = sets[:n]
        med, r = timed(est, sub)
        base = []
        for _ in range(args.repeats):
            tb = time.perf_counter()
            for (name, model), ts in zip(models[:n], sub):
                try:
                    global_registration_baseline(scene, ts.model_points, max(2.0, 0.05 * ts.diameter), RegistrationConfig())
                except ValueError:
                    pass
            base.append(time.perf_counter() - tb)
        b = float(np.median(base))
        row = dict(objects=n, instances=len(r.instances), discovery=med["discovery"], orientation=med["orientation"],
                   registration=med["registration"], total=med["total"], cpu=med["cpu"], baseline_total=b,
                   speedup_vs_baseline=b / med["total"])
        if par is not None:
            pmed, pr = timed(par, sub, pool.pids())
            same = len(pr.instances) == len(r.instances) and all(
                a.object_id == b_.object_id and a.score == b_.score and np.array_equal(a.mask, b_.mask)
                and (a.pose is None) == (b_.pose is None)
                and (a.pose is None or np.array_equal(a.pose.cam_from_model, b_.pose.cam_from_model))
                for a, b_ in zip(r.instances, pr.instances))
            row.update({f"registration_w{args.workers}": pmed["registration"], f"total_w{args.workers}": pmed["total"],
                        f"cpu_w{args.workers}": pmed["cpu"], f"cpu_est_w{args.workers}": pmed["cpu_est"],
                        "x_in_process": med["total"] / pmed["total"], "same_poses": same})
        rows.append(row)
    if pool is not None:
        pool.close()
    cols = ["objects", "instances", "discovery", "orientation", "registration", "total", "cpu", "baseline_total",
            "speedup_vs_baseline"]
    if par is not None:
        cols += [f"registration_w{args.workers}", f"total_w{args.workers}", f"cpu_w{args.workers}", f"cpu_est_w{args.workers}",
                 "x_in_process", "same_poses"]
    print("seconds per 640x480 frame (median of repeats); cpu = CPU seconds of the frame (workers included),"
          " cpu_est = of the estimator's process alone (what the workers cannot take over);"
          " baseline = global registration per prompted object"
          + (f"; _w{args.workers}: candidate poses in {args.workers} worker processes" if par is not None else ""))
    print(table(rows, cols))
    print(f"peak RSS: {peak_rss_mb():.0f} MB; target: <= 1.5 s per frame for 3 objects")


if __name__ == "__main__":
    main()
