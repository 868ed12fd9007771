"""Geometry conventions, stated once for the whole library.

* **Units**: millimetres everywhere (BOP). Depth maps are ``float32`` mm, 0 = missing.
* **Vectors**: column vectors. A rigid transform is a ``(4, 4)`` float64 matrix ``T`` with
  ``p_b = T[:3, :3] @ p_a + T[:3, 3]``; arrays of points are ``(N, 3)`` rows, so in code
  ``pts_b = pts_a @ R.T + t``.
* **Naming**: transforms are named by frame, ``b_from_a``: ``cam_from_model`` maps model
  (CAD) coordinates to camera coordinates; ``model_from_cam = invert(cam_from_model)``.
  Composition reads right to left: ``cam_from_model = cam_from_template @ template_from_model``.
* **Camera**: OpenCV pinhole. x right, y down, z forward (optical axis). Pixel ``(u, v)``
  = ``(fx * x / z + cx, fy * y / z + cy)``; pixel centres are at integer coordinates.
  Intrinsics are the ``(3, 3)`` matrix ``K``.
* **Model frame**: the CAD file's own frame; the library never recentres or reorients a model.
"""

from zeropose.geometry.camera import Intrinsics, backproject, project
from zeropose.geometry.transforms import apply_transform, invert_transform, make_transform
from zeropose.geometry.rotations import look_at, random_rotation, rotation_angle_deg

__all__ = [
    "Intrinsics",
    "backproject",
    "project",
    "apply_transform",
    "invert_transform",
    "make_transform",
    "look_at",
    "random_rotation",
    "rotation_angle_deg",
]
