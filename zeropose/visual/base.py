"""The visual backend interface.

A visual backend embeds square object crops (made by :func:`zeropose.render.crop.crop_square`,
the same function for templates and scene proposals) into

* an image-level embedding ``image`` (B, C) float32, L2-normalised, and
* patch-level embeddings ``patches`` (B, P, C) float32, each L2-normalised, on a fixed grid
  of P patches (row-major), with ``patch_valid`` (B, P) bool saying which patches lie on
  the object mask (only those take part in patch matching).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from zeropose.registry import Registry


@dataclass(frozen=True)
class VisualEmbeddings:
    """Embeddings of a batch of B crops (see module doc for shapes)."""

    image: np.ndarray  # (B, C) float32
    patches: np.ndarray  # (B, P, C) float32
    patch_valid: np.ndarray  # (B, P) bool

    def __post_init__(self) -> None:
        B, C = self.image.shape
        if self.patches.ndim != 3 or self.patches.shape[0] != B or self.patches.shape[2] != C:
            raise ValueError(f"patches must be (B={B}, P, C={C}), got {self.patches.shape}")
        if self.patch_valid.shape != self.patches.shape[:2]:
            raise ValueError(f"patch_valid must be {self.patches.shape[:2]}, got {self.patch_valid.shape}")


@runtime_checkable
class VisualBackend(Protocol):
    """Embeds crops. Implementations are deterministic and thread-safe for ``embed``.

    Optional: a class attribute ``process_safe = True`` says the backend is pure and small to
    pickle, so an estimator with worker processes may embed a frame's proposals there
    (:mod:`zeropose.pipeline.embed_task`); backends without it (neural ones, holding weights on
    a device) always embed in the estimator's process. A method ``colour_free(embeddings) ->
    VisualEmbeddings`` (the handcrafted backend has one) gives the same vectors without their
    colour part, unit norm again; the estimator then compares an object whose CAD has no colour
    on shape alone (``PipelineConfig.grey_cad_colour``). Backends without it compare as they are.
    """

    name: str
    version: str
    crop_size: int  # side of the square input crops, px (224)

    def embed(self, crops: np.ndarray, masks: np.ndarray) -> VisualEmbeddings:
        """crops (B, S, S, 3) uint8 RGB, masks (B, S, S) bool -> embeddings of the B crops."""
        ...


VISUAL_BACKENDS: Registry[VisualBackend] = Registry("visual")


def untextured_cad_warning(has_color: bool, visual_backend: str) -> str | None:
    """Why estimates of a CAD model will be poor, or None: a model without colours or texture
    (``has_color`` False) onboarded with the weight-free "handcrafted" backend. Callers add how
    to switch backends in their own terms (CLI flag, service setting)."""
    if has_color or visual_backend != "handcrafted":
        return None
    return ("the model has no colours or texture, so its templates are grey: the weight-free 'handcrafted' visual "
            "backend then compares it with the camera's view on shape alone and tells it from clutter poorly (synthetic "
            "scenes with every part onboarded grey: AR 0.45 / 0.50 against 0.61 / 0.64 with the colours the CAD has; on "
            "real YCB-V frames the grey cracker box was not found). Use a model with vertex colours or its texture "
            "image, or the 'dinov2' visual backend with its weights file")


def create_visual_backend(name: str, **kwargs) -> VisualBackend:
    """Build a registered visual backend by name (importing the built-in ones first)."""
    import zeropose.visual.builtin  # noqa: F401  (registers the built-in backends)

    return VISUAL_BACKENDS.create(name, **kwargs)
