"""Visual embedding backends (image-level and patch-level), picked by name from a registry."""

from zeropose.visual.base import (
    VISUAL_BACKENDS,
    VisualBackend,
    VisualEmbeddings,
    create_visual_backend,
    untextured_cad_warning,
)

__all__ = ["VISUAL_BACKENDS", "VisualBackend", "VisualEmbeddings", "create_visual_backend", "untextured_cad_warning"]
