"""The stored prompt of one object: templates, their poses, visual and geometric embeddings."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from zeropose.registration.embedding import GeometricEmbedding

SCHEMA_VERSION = 1


@dataclass(frozen=True, eq=False)
class TemplateSet:
    """Everything the DOR pipeline needs about one onboarded object (R templates).

    cam_from_model: (R, 4, 4) float64, the template cameras (mm). K: (3, 3) float64 template
      intrinsics at ``render_size`` px. crops_rgb: (R, S, S, 3) uint8 and crops_mask (R, S, S)
      bool, S = crop size (224). mask_area: (R,) int64 template mask pixels at render size.
    image_emb: (R, C) float32; patch_emb: (R, P, C) float16 (stored half precision);
      patch_valid: (R, P) bool. geometric: R geometric embeddings (viewpoint-filtered clouds
      in the model frame scaled by 1/r_O). model_points: (N, 3) float32 mm surface samples;
      model_colors: (N, 3) uint8 their colours, or (0, 3) when the model has none.
    info: the mesh's :class:`zeropose.mesh.ModelInfo`. meta: JSON-able provenance (config,
      backend names and versions, mesh hash, units).
    """

    object_id: str
    info: Any
    cam_from_model: np.ndarray
    K: np.ndarray
    render_size: int
    crops_rgb: np.ndarray
    crops_mask: np.ndarray
    mask_area: np.ndarray
    image_emb: np.ndarray
    patch_emb: np.ndarray
    patch_valid: np.ndarray
    geometric: tuple[GeometricEmbedding, ...]
    model_points: np.ndarray
    model_colors: np.ndarray
    visual_backend: str
    visual_version: str
    meta: dict
    schema_version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        R = len(self.cam_from_model)
        checks = {
            "cam_from_model": (self.cam_from_model, (R, 4, 4)),
            "crops_mask": (self.crops_mask, self.crops_rgb.shape[:3]),
            "mask_area": (self.mask_area, (R,)),
            "image_emb": (self.image_emb, (R, self.image_emb.shape[-1])),
            "patch_valid": (self.patch_valid, self.patch_emb.shape[:2]),
        }
        for name, (arr, shape) in checks.items():
            if tuple(arr.shape) != tuple(shape):
                raise ValueError(f"TemplateSet.{name} must have shape {tuple(shape)}, got {tuple(arr.shape)}")
        if len(self.crops_rgb) != R or len(self.patch_emb) != R or len(self.geometric) != R:
            raise ValueError(
                f"TemplateSet needs R={R} crops, patch embeddings and geometric embeddings, got "
                f"{len(self.crops_rgb)}, {len(self.patch_emb)}, {len(self.geometric)}"
            )

    @property
    def has_colors(self) -> bool:
        return len(self.model_colors) == len(self.model_points) and len(self.model_colors) > 0

    @property
    def num_templates(self) -> int:
        return len(self.cam_from_model)

    @property
    def diameter(self) -> float:
        return float(self.info.diameter)

    @property
    def radius(self) -> float:
        return float(self.info.radius)

    def equals(self, other: "TemplateSet") -> bool:
        """Exact equality of every field and array (dataclass ``==`` is ambiguous on arrays)."""
        from zeropose.onboarding.store import template_set_to_arrays

        a, b = template_set_to_arrays(self), template_set_to_arrays(other)
        if a.keys() != b.keys():
            return False
        return all(a[k].dtype == b[k].dtype and a[k].shape == b[k].shape and np.array_equal(a[k], b[k]) for k in a)


def field_names() -> list[str]:
    return [f.name for f in fields(TemplateSet)]
