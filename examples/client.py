"""A small ZeroPose HTTP client: upload a mesh, wait for onboarding, estimate a frame, save the overlay.

    python -m app.cli serve --dev-key            # prints an admin key
    python examples/client.py --key zp_... \\
        --mesh /work/shared/data/real/meshes/ycbv/obj_000002.ply \\
        --rgb /work/shared/data/real/ycbv-frames-no-gt/posecnn/000001-color.png \\
        --depth /work/shared/data/real/ycbv-frames-no-gt/posecnn/000001-depth.png \\
        --K 1066.778,0,312.9869,0,1067.487,241.3109,0,0,1 --depth-scale 0.1 --out overlay.png

Needs only httpx. The key needs the roles onboard and estimate (or admin).
"""

from __future__ import annotations

import argparse
import base64
import json
import sys
import time
from pathlib import Path

import httpx


class ZeroPoseClient:
    def __init__(self, base_url: str, key: str, timeout: float = 120.0) -> None:
        self.http = httpx.Client(base_url=base_url, headers={"Authorization": f"Bearer {key}"}, timeout=timeout)

    def _check(self, r: httpx.Response) -> dict:
        if r.status_code >= 400:
            try:
                p = r.json()
                msg = f"{p.get('status')} {p.get('code')}: {p.get('detail')} (field={p.get('field')}, request_id={p.get('request_id')})"
            except ValueError:
                msg = f"{r.status_code} {r.text[:200]}"
            raise RuntimeError(msg)
        return r.json()

    def upload(self, mesh: Path, name: str | None = None, units: str = "auto", num_templates: int = 42) -> dict:
        with mesh.open("rb") as fh:
            r = self.http.post(
                "/v1/objects",
                files={"file": (mesh.name, fh)},
                data={"name": name or mesh.stem, "units": units, "options": json.dumps({"num_templates": num_templates})},
            )
        return self._check(r)

    def wait_job(self, job_id: str, timeout: float = 600.0, poll_s: float = 0.5) -> dict:
        t0 = time.monotonic()
        while True:
            job = self._check(self.http.get(f"/v1/jobs/{job_id}"))
            done, total = job["progress"]["done"], job["progress"]["total"]
            print(f"\rjob {job_id}: {job['status']} {done}/{total}", end="", file=sys.stderr, flush=True)
            if job["status"] in ("succeeded", "failed", "cancelled"):
                print(file=sys.stderr)
                return job
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"job {job_id} not finished after {timeout} s")
            time.sleep(poll_s)

    def estimate(self, rgb: Path, depth: Path, K: list[float], depth_scale: float, object_ids: list[str] | None = None,
                 overlay: bool = True, **options) -> dict:
        params = {"K": K, "depth_scale": depth_scale, "options": options}
        if object_ids:
            params["object_ids"] = object_ids
        files = {"rgb": (rgb.name, rgb.read_bytes()), "depth": (depth.name, depth.read_bytes())}
        r = self.http.post("/v1/estimate", params={"overlay": str(overlay).lower()}, files=files,
                           data={"params": json.dumps(params)})
        return self._check(r)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--url", default="http://127.0.0.1:8000")
    p.add_argument("--key", required=True)
    p.add_argument("--mesh", type=Path, required=True)
    p.add_argument("--units", default="auto")
    p.add_argument("--num-templates", type=int, default=42)
    p.add_argument("--rgb", type=Path, required=True)
    p.add_argument("--depth", type=Path, required=True)
    p.add_argument("--K", required=True, help="9 comma-separated values, row-major")
    p.add_argument("--depth-scale", type=float, default=1.0, help="mm per depth unit")
    p.add_argument("--max-instances", type=int, default=5)
    p.add_argument("--out", type=Path, default=Path("overlay.png"))
    args = p.parse_args(argv)

    client = ZeroPoseClient(args.url, args.key)
    created = client.upload(args.mesh, units=args.units, num_templates=args.num_templates)
    obj = created["object"]
    print(f"object {obj['id']} ({'new' if created['created'] else 'existing'}), diameter {obj['diameter_mm']:.1f} mm")
    job = client.wait_job(created["job"]["id"])
    if job["status"] != "succeeded":
        print(f"onboarding {job['status']}: {job['error']}", file=sys.stderr)
        return 1
    K = [float(x) for x in args.K.split(",")]
    result = client.estimate(args.rgb, args.depth, K, args.depth_scale, [obj["id"]], max_instances=args.max_instances)
    for inst in result["instances"]:
        pose = inst.get("pose")
        t = ", ".join(f"{v:.1f}" for v in pose["t_mm"]) if pose else "-"
        fit = f"depth_fit {pose['depth_fit']:.2f}, chamfer {pose['chamfer_mm']:.1f} mm" if pose else "no pose"
        print(f"{inst['object_id']}: score {inst['score']:.3f}, bbox {inst['bbox']}, t_mm [{t}], {fit}")
    print("timings:", json.dumps({k: round(v, 3) for k, v in result["timings"].items()}))
    if result.get("overlay_png_base64"):
        args.out.write_bytes(base64.b64decode(result["overlay_png_base64"]))
        print(f"overlay written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
