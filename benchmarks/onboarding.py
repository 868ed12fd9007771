"""Onboarding time per object (load / render / visual / geometric / store), peak memory, blob size.

Runs on the shared real meshes at 42 templates, and beside them a 20k-face reference mesh
(the issue's target: <= 3 s per object and <= 20 MB blob on this 2-core machine), plus the
baseline of rendering the 42 views alone. Usage: python benchmarks/onboarding.py [--templates N]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _common import SHARED_MESHES, peak_rss_mb, table, timer


def _reference_mesh_bytes() -> bytes:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=5, radius=60.0)  # 20,480 faces
    m.vertices[:, 0] *= 1.6
    import numpy as np

    v = np.asarray(m.vertices)
    m.visual.vertex_colors = ((v - v.min(0)) / np.ptp(v, axis=0) * 200 + 30).astype(np.uint8)
    return m.export(file_type="ply")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--templates", type=int, default=42)
    args = ap.parse_args()
    from zeropose.mesh import load_mesh
    from zeropose.onboarding import OnboardingConfig, onboard_timed, save_template_set
    from zeropose.render import Renderer

    renderer = Renderer()
    cfg = OnboardingConfig(num_templates=args.templates)
    sources = {"ref_20k_faces": (_reference_mesh_bytes(), "mm")}
    sources.update({k: v for k, v in SHARED_MESHES.items() if Path(v[0]).exists()})
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        # warm the GL context and open3d's import (a one-off per process, paid at service
        # start-up) so the first object does not pay for them
        from zeropose.registration._open3d import require_open3d

        require_open3d()
        warm = load_mesh(sources["ref_20k_faces"][0], units="mm", file_type="ply")
        renderer.render(warm, __import__("numpy").eye(4) @ _pose(), _K(), (64, 64))
        for name, (src, units) in sources.items():
            t = {}
            with timer(t, "load"):
                model = load_mesh(src, units=units, file_type="ply" if isinstance(src, bytes) else None)
            res = onboard_timed(model, cfg, object_id=name, renderer=renderer)
            path = Path(tmp) / f"{name}.npz"
            with timer(t, "store"):
                save_template_set(res.templates, path)
            # baseline: rendering the views alone (what any template method must pay)
            from zeropose.onboarding.onboard import template_intrinsics
            from zeropose.render import template_poses

            r = model.info.radius
            t0 = time.perf_counter()
            renderer.render_views(model, template_poses(args.templates, model.info.center, cfg.distance_factor * r),
                                  template_intrinsics(r, cfg.distance_factor * r, cfg.render_size, cfg.fill), (cfg.render_size,) * 2)
            render_only = time.perf_counter() - t0
            total = t["load"] + res.timings.total + t["store"]
            rows.append(dict(object=name, faces=model.num_faces, load=t["load"], render=res.timings.render, visual=res.timings.visual,
                             geometric=res.timings.geometric, store=t["store"], total=total, render_only_baseline=render_only,
                             x_baseline=total / render_only, blob_MB=path.stat().st_size / 1e6, diameter=model.info.diameter))
    renderer.close()
    print(f"onboarding, {args.templates} templates, seconds per object (baseline: rendering the views alone)")
    print(table(rows, ["object", "faces", "load", "render", "visual", "geometric", "store", "total", "render_only_baseline", "x_baseline", "blob_MB", "diameter"]))
    print(f"peak RSS: {peak_rss_mb():.0f} MB")
    ref = rows[0]
    print(f"target check (ref 20k faces): total {ref['total']:.2f} s (target <= 3 s), blob {ref['blob_MB']:.2f} MB (target <= 20 MB)")


def _pose():
    import numpy as np

    T = np.eye(4)
    T[2, 3] = 500
    return T


def _K():
    import numpy as np

    return np.array([[100.0, 0, 31.5], [0, 100.0, 31.5], [0, 0, 1]])


if __name__ == "__main__":
    main()
