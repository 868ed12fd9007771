"""The DOR pipeline: frames in, instances with poses out."""

from zeropose.pipeline.config import PipelineConfig
from zeropose.pipeline.frame import Frame, FrameError
from zeropose.pipeline.results import FrameResult, Instance, PoseEstimate, StageTimings


def __getattr__(name):  # heavy parts load on first use
    if name in ("Estimator", "BackendMismatchError"):
        from zeropose.pipeline import estimator

        return getattr(estimator, name)
    if name == "draw_overlay":
        from zeropose.pipeline.overlay import draw_overlay

        return draw_overlay
    raise AttributeError(name)


__all__ = [
    "BackendMismatchError",
    "Estimator",
    "Frame",
    "FrameError",
    "FrameResult",
    "Instance",
    "PipelineConfig",
    "PoseEstimate",
    "StageTimings",
    "draw_overlay",
]
