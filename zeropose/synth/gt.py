"""Per-instance ground truth of a rendered scene image, computed as the BOP toolkit does.

* ``mask``: the full silhouette of the instance rendered alone (in the image).
* ``mask_visib``: its pixels in the scene's instance map (and inside ``mask``).
* ``px_count_all``: silhouette pixels, counting the part truncated by the image border (the
  silhouette is rendered on a canvas enlarged by up to one image size on each side, as
  ``bop_toolkit``'s ``calc_gt_info`` does); ``px_count_valid``: silhouette pixels (in the
  image) with a non-zero value in the written depth image; ``px_count_visib``: visible pixels;
  ``visib_fract = px_count_visib / px_count_all`` (0 when nothing projects).
* ``bbox_obj`` / ``bbox_visib``: ``[x, y, w, h]`` with ``w = x_max - x_min`` (BOP's
  ``calc_2d_bbox``), from the untruncated silhouette / the visible mask; ``[-1, -1, -1, -1]``
  when no pixel is visible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_shape

NO_BBOX = (-1, -1, -1, -1)


@dataclass(frozen=True)
class Silhouette:
    """Full silhouette of one instance. mask: (H, W) bool in the image; bbox: BOP ``[x, y, w, h]``
    of the untruncated silhouette (None if empty); px_count_all: its untruncated pixel count;
    rendered: False when it was read off the instance map (provably unoccluded)."""

    mask: np.ndarray
    bbox: tuple[int, int, int, int] | None
    px_count_all: int
    rendered: bool


def bop_bbox(ys: np.ndarray, xs: np.ndarray) -> tuple[int, int, int, int] | None:
    """BOP ``calc_2d_bbox`` of pixel coordinates ``ys``, ``xs`` (N,) int: ``[x, y, x_max - x, y_max - y]``."""
    if len(xs) == 0:
        return None
    x0, y0 = int(xs.min()), int(ys.min())
    return (x0, y0, int(xs.max()) - x0, int(ys.max()) - y0)


def _mask_bbox(mask: np.ndarray, dx: int = 0, dy: int = 0):
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return None
    return bop_bbox(rows[[0, -1]] - dy, cols[[0, -1]] - dx)


def _unoccluded(hull_uv: np.ndarray, zmax: float, idx: int, instance: np.ndarray, depth: np.ndarray) -> bool:
    """True when no other surface in front of depth ``zmax`` lies inside the (1 px dilated) projected
    convex hull: then the instance's visible pixels are its whole silhouette."""
    import cv2

    H, W = instance.shape
    x0, y0 = max(int(np.floor(hull_uv[:, 0].min())) - 2, 0), max(int(np.floor(hull_uv[:, 1].min())) - 2, 0)
    x1, y1 = min(int(np.ceil(hull_uv[:, 0].max())) + 3, W), min(int(np.ceil(hull_uv[:, 1].max())) + 3, H)
    if x1 <= x0 or y1 <= y0:
        return True
    region = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
    pts = np.round((hull_uv - [x0, y0]) * 16).astype(np.int32)  # 4 fractional bits
    cv2.fillConvexPoly(region, cv2.convexHull(pts), 1, lineType=cv2.LINE_8, shift=4)
    region = cv2.dilate(region, np.ones((3, 3), np.uint8)).astype(bool)
    inst = instance[y0:y1, x0:x1]
    d = depth[y0:y1, x0:x1]
    front = region & (inst != idx) & (d > 0) & (d < zmax)
    return not bool(front.any())


def silhouette(
    renderer,
    model,
    hull_model: np.ndarray,
    cam_from_model: np.ndarray,
    K: np.ndarray,
    instance: np.ndarray,
    depth: np.ndarray,
    idx: int,
    allow_shortcut: bool = True,
    tile: tuple[int, int] | None = None,
) -> Silhouette:
    """Full silhouette of scene instance ``idx``.

    hull_model: (M, 3) float mm convex-hull vertices of the model (their projections bound the
    silhouette exactly). cam_from_model: (4, 4). K: (3, 3). instance: (H, W) int32 scene
    instance map; depth: (H, W) float32 exact scene depth (mm). With ``allow_shortcut`` an
    instance fully inside the image with nothing in front of it is read off the instance map
    instead of being rendered. Otherwise the silhouette's bounding box, clipped to BOP's canvas
    (one image size beyond each border), is rendered in ``tile`` (W, H) sized pieces (default
    the image size): keep one tile size per renderer, a GL viewport resize is slow.
    """
    hull = check_shape("hull_model", hull_model, (None, 3)).astype(np.float64)
    T = check_shape("cam_from_model", cam_from_model, (4, 4)).astype(np.float64)
    K = check_shape("K", np.asarray(K, dtype=np.float64), (3, 3))
    inst = check_shape("instance", instance, (None, None))
    H, W = inst.shape
    TW, TH = (W, H) if tile is None else (int(tile[0]), int(tile[1]))
    if TW < 1 or TH < 1:
        raise ValueError(f"tile must be positive (W, H), got {tile!r}")
    pc = hull @ T[:3, :3].T + T[:3, 3]
    if np.all(pc[:, 2] > 1.0):
        uv = np.stack([K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2], K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]], axis=1)
        lo = np.floor(uv.min(0)).astype(int) - 1
        hi = np.ceil(uv.max(0)).astype(int) + 1
        inside = lo[0] >= 0 and lo[1] >= 0 and hi[0] < W and hi[1] < H
        if allow_shortcut and inside and _unoccluded(uv, float(pc[:, 2].max()), idx, inst, depth):
            mask = inst == idx
            return Silhouette(mask, _mask_bbox(mask), int(mask.sum()), rendered=False)
        x0, y0 = max(int(lo[0]), -W), max(int(lo[1]), -H)
        x1, y1 = min(int(hi[0]) + 1, 2 * W), min(int(hi[1]) + 1, 2 * H)
    else:  # part of the model is behind the camera: BOP's whole 3x canvas
        x0, y0, x1, y1 = -W, -H, 2 * W, 2 * H
    mask = np.zeros((H, W), dtype=bool)
    count, box = 0, None
    for oy in range(y0, max(y1, y0 + 1), TH):
        for ox in range(x0, max(x1, x0 + 1), TW):
            Kt = K.copy()
            Kt[0, 2] -= ox
            Kt[1, 2] -= oy
            m = renderer.render(model, T, Kt, (TW, TH), shading="flat").mask
            # keep the part inside BOP's canvas [-W, 2W) x [-H, 2H)
            m = m[max(-H - oy, 0) : max(2 * H - oy, 0), max(-W - ox, 0) : max(2 * W - ox, 0)]
            cy0, cx0 = oy + max(-H - oy, 0), ox + max(-W - ox, 0)
            if not m.any():
                continue
            count += int(m.sum())
            b = _mask_bbox(m, -cx0, -cy0)  # canvas coordinates of this piece
            box = b if box is None else _union(box, b)
            iy0, ix0 = max(cy0, 0), max(cx0, 0)
            iy1, ix1 = min(cy0 + m.shape[0], H), min(cx0 + m.shape[1], W)
            if iy1 > iy0 and ix1 > ix0:
                mask[iy0:iy1, ix0:ix1] |= m[iy0 - cy0 : iy1 - cy0, ix0 - cx0 : ix1 - cx0]
    return Silhouette(mask, box, count, rendered=True)


def _union(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    x0, y0 = min(a[0], b[0]), min(a[1], b[1])
    x1, y1 = max(a[0] + a[2], b[0] + b[2]), max(a[1] + a[3], b[1] + b[3])
    return (x0, y0, x1 - x0, y1 - y0)


def gt_info(sil: Silhouette, mask_visib: np.ndarray, depth_written: np.ndarray) -> dict:
    """BOP ``scene_gt_info`` entry from a silhouette, the visible mask (H, W) bool and the
    written depth (H, W) (0 = missing)."""
    vis = check_shape("mask_visib", mask_visib, sil.mask.shape)
    dw = check_shape("depth_written", depth_written, sil.mask.shape)
    n_vis = int(vis.sum())
    bbox_visib = _mask_bbox(vis) if n_vis else None
    return {
        "bbox_obj": list(sil.bbox if (n_vis and sil.bbox is not None) else NO_BBOX),
        "bbox_visib": list(bbox_visib if bbox_visib is not None else NO_BBOX),
        "px_count_all": int(sil.px_count_all),
        "px_count_valid": int(np.count_nonzero(dw[sil.mask])),
        "px_count_visib": n_vis,
        "visib_fract": float(n_vis / sil.px_count_all) if sil.px_count_all > 0 else 0.0,
    }


__all__ = ["NO_BBOX", "Silhouette", "bop_bbox", "silhouette", "gt_info"]
