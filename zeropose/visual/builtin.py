"""Registers the built-in visual backends. Heavy or optional ones import only when built."""

from __future__ import annotations

from zeropose.visual.base import VISUAL_BACKENDS


@VISUAL_BACKENDS.register("handcrafted")
def _handcrafted(**kwargs):
    from zeropose.visual.handcrafted import HandcraftedBackend

    return HandcraftedBackend(**kwargs)


@VISUAL_BACKENDS.register("dinov2")
def _dinov2(**kwargs):
    from zeropose.visual.dinov2 import DINOv2Backend

    return DINOv2Backend(**kwargs)
