"""An RGB-D frame, validated once on the way in."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from zeropose.geometry.camera import Intrinsics

# Plausible working range of a depth camera, mm. Depth outside it after applying
# ``depth_scale`` usually means the scale is wrong (m vs mm vs 0.1 mm).
MIN_PLAUSIBLE_MEDIAN_DEPTH_MM = 50.0
MAX_PLAUSIBLE_MEDIAN_DEPTH_MM = 20000.0


class FrameError(ValueError):
    """A frame that cannot be used; ``field`` names the offending input."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


@dataclass(frozen=True)
class Frame:
    """One RGB-D frame.

    rgb: (H, W, 3) uint8. depth_mm: (H, W) float32 mm, 0 = missing. intrinsics: pinhole K.
    object_ids: which onboarded objects to look for (None = all given templates).
    """

    rgb: np.ndarray
    depth_mm: np.ndarray
    intrinsics: Intrinsics
    object_ids: tuple[str, ...] | None = None
    frame_id: str = field(default="")

    @property
    def K(self) -> np.ndarray:
        return self.intrinsics.K

    @classmethod
    def create(
        cls,
        rgb: np.ndarray,
        depth: np.ndarray,
        K: np.ndarray,
        depth_scale: float = 1.0,
        object_ids: list[str] | tuple[str, ...] | None = None,
        frame_id: str = "",
    ) -> "Frame":
        """Validate and build a frame.

        rgb (H, W, 3) uint8 (a (H, W, 4) RGBA or (H, W) grey image is converted);
        depth (H, W) any numeric dtype, multiplied by ``depth_scale`` to get mm (BOP
        convention); K (3, 3) or 9 values. Raises :class:`FrameError` naming the field.
        """
        rgb = np.asarray(rgb)
        if rgb.ndim == 2:
            rgb = np.repeat(rgb[:, :, None], 3, axis=2)
        if rgb.ndim != 3 or rgb.shape[2] not in (3, 4):
            raise FrameError("rgb", f"must be an (H, W, 3) colour image, got shape {rgb.shape}")
        rgb = rgb[:, :, :3]
        if rgb.dtype == np.uint16:
            rgb = (rgb // 257).astype(np.uint8)
        if rgb.dtype != np.uint8:
            raise FrameError("rgb", f"must be uint8, got {rgb.dtype}")
        depth = np.asarray(depth)
        if depth.ndim == 3 and depth.shape[2] == 1:
            depth = depth[:, :, 0]
        if depth.ndim != 2:
            raise FrameError("depth", f"must be a single-channel (H, W) image, got shape {depth.shape}")
        if depth.shape != rgb.shape[:2]:
            raise FrameError("depth", f"size {depth.shape[::-1]} differs from rgb size {rgb.shape[1::-1]} (W, H)")
        if not (np.issubdtype(depth.dtype, np.integer) or np.issubdtype(depth.dtype, np.floating)):
            raise FrameError("depth", f"must be numeric, got {depth.dtype}")
        if not np.isfinite(depth_scale) or depth_scale <= 0:
            raise FrameError("depth_scale", f"must be a positive number (mm per depth unit), got {depth_scale}")
        depth_mm = depth.astype(np.float32) * np.float32(depth_scale)
        depth_mm[~np.isfinite(depth_mm) | (depth_mm < 0)] = 0.0
        valid = depth_mm > 0
        if valid.sum() < 128:
            raise FrameError("depth", "has no valid depth (all zero or missing)")
        median = float(np.median(depth_mm[valid]))
        if median < MIN_PLAUSIBLE_MEDIAN_DEPTH_MM or median > MAX_PLAUSIBLE_MEDIAN_DEPTH_MM:
            raise FrameError(
                "depth_scale",
                f"median depth is {median:.4g} mm after depth_scale={depth_scale}; expected "
                f"{MIN_PLAUSIBLE_MEDIAN_DEPTH_MM:.0f}..{MAX_PLAUSIBLE_MEDIAN_DEPTH_MM:.0f} mm. "
                "depth_scale converts depth units to mm (1.0 for mm, 0.1 for 0.1 mm, 1000 for m)",
            )
        H, W = depth.shape
        try:
            K = np.asarray(K, dtype=np.float64)
            intr = Intrinsics.from_matrix(K, W, H)
        except (ValueError, TypeError) as exc:
            raise FrameError("K", str(exc)) from None
        if not (0 <= intr.cx <= W and 0 <= intr.cy <= H):
            raise FrameError("K", f"principal point ({intr.cx:.1f}, {intr.cy:.1f}) lies outside the {W}x{H} image")
        if not (0.2 * max(W, H) <= intr.fx <= 20 * max(W, H) and 0.2 * max(W, H) <= intr.fy <= 20 * max(W, H)):
            raise FrameError("K", f"focal lengths fx={intr.fx:.1f}, fy={intr.fy:.1f} px are implausible for a {W}x{H} image")
        ids = tuple(str(i) for i in object_ids) if object_ids is not None else None
        return cls(np.ascontiguousarray(rgb), depth_mm, intr, ids, frame_id)
