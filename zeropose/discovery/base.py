"""The proposal backend interface: class-agnostic masks from one RGB-D frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.registry import Registry


@dataclass(frozen=True)
class Proposal:
    """One class-agnostic region: mask (H, W) bool at frame resolution, backend confidence."""

    mask: np.ndarray
    score: float = 1.0

    @property
    def area(self) -> int:
        return int(self.mask.sum())

    @property
    def bbox(self) -> tuple[int, int, int, int]:
        """(x, y, w, h) in pixels of the mask's bounding box."""
        ys, xs = np.nonzero(self.mask)
        if len(xs) == 0:
            return (0, 0, 0, 0)
        return (int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1))


@runtime_checkable
class ProposalBackend(Protocol):
    """Segments everything in a frame; over-segments rather than misses."""

    name: str
    version: str

    def propose(self, rgb: np.ndarray, depth_mm: np.ndarray, K: np.ndarray) -> list[Proposal]:
        """rgb (H, W, 3) uint8, depth_mm (H, W) float32 (0 = missing), K (3, 3) -> proposals.

        Proposals smaller than the backend's ``min_area`` (default 128 px) are dropped.
        """
        ...


def check_propose_inputs(rgb: np.ndarray, depth_mm: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Check a backend's ``propose`` arguments: rgb (H, W, 3) uint8, depth_mm (H, W), K (3, 3).

    Returns (rgb as an array, H, W); raises ``ValueError`` naming the argument and the shape got.
    """
    rgb = check_shape("rgb", rgb, (None, None, 3))
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
    H, W = rgb.shape[:2]
    check_shape("depth_mm", depth_mm, (H, W))
    check_shape("K", K, (3, 3))
    return rgb, H, W


PROPOSAL_BACKENDS: Registry[ProposalBackend] = Registry("proposal")


def create_proposal_backend(name: str, **kwargs) -> ProposalBackend:
    """Build a registered proposal backend by name (importing the built-in ones first)."""
    import zeropose.discovery.builtin  # noqa: F401  (registers the built-in backends)

    return PROPOSAL_BACKENDS.create(name, **kwargs)
