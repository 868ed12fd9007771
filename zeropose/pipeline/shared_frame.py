"""A frame's arrays for the worker processes: one shared-memory block per frame, not a copy per task.

Verification reads the whole frame (the model is z-buffered at full image size and compared
with the observed depth and colour), so every candidate task of a frame needs it: pickled into
each task, a 640x480 frame is 2.1 MB, 70 MB for the 34 tasks of a 3-object YCB-V frame. Instead
the estimator puts the arrays in one :class:`SharedFrame` and the tasks carry its small
:class:`FrameRef`; a worker copies the arrays out once per frame (:func:`resolve`, which keeps
the last two frames it read) and closes the block at once.

Where shared memory cannot be had (a container's /dev/shm is small, 64 MB by default in
Docker, and full; a very large frame) :class:`SharedFrame` falls back to :class:`FrameArrays`
inline: the tasks then carry the arrays, slower, same bits.

The block lives from :class:`SharedFrame` to its ``close()`` (the estimator closes it when the
frame's registration ends, also on an exception); a worker still reading it then keeps its own
mapping until it is done. Python's resource tracker unlinks a block whose owner died without
closing it (even by SIGKILL).
"""

from __future__ import annotations

import os
import uuid
from collections import OrderedDict
from dataclasses import dataclass
from multiprocessing import shared_memory
from threading import Lock

import numpy as np

from zeropose.geometry.checks import check_shape

_ALIGN = 64  # byte alignment of each array in the block


@dataclass(frozen=True, eq=False)
class FrameArrays:
    """What a candidate task reads of a frame: rgb (H, W, 3) uint8, depth_mm (H, W) float32
    (0 = missing), K (3, 3) float64."""

    rgb: np.ndarray
    depth_mm: np.ndarray
    K: np.ndarray

    def __post_init__(self) -> None:
        depth = check_shape("depth_mm", self.depth_mm, (None, None))
        check_shape("rgb", self.rgb, (depth.shape[0], depth.shape[1], 3))
        check_shape("K", self.K, (3, 3))

    @classmethod
    def of(cls, frame) -> "FrameArrays":
        """The arrays of a :class:`~zeropose.pipeline.frame.Frame` (not copied)."""
        return cls(frame.rgb, frame.depth_mm, np.asarray(frame.K, np.float64))

    def resolve(self) -> "FrameArrays":
        return self


@dataclass(frozen=True)
class FrameRef:
    """A :class:`SharedFrame`'s block, by name: what a task carries (picklable, ~100 bytes)."""

    name: str
    height: int
    width: int
    K: tuple[float, ...]  # 9 values, row-major
    token: str = ""  # unique per SharedFrame: a block name the system reuses never hits a stale copy

    def layout(self) -> tuple[tuple[int, int], tuple[int, int]]:
        """((offset, bytes) of depth_mm, (offset, bytes) of rgb) in the block."""
        n_depth = self.height * self.width * 4
        rgb_at = -(-n_depth // _ALIGN) * _ALIGN
        return (0, n_depth), (rgb_at, self.height * self.width * 3)

    def size(self) -> int:
        (_, _), (rgb_at, n_rgb) = self.layout()
        return rgb_at + n_rgb

    def resolve(self) -> FrameArrays:
        """The frame's arrays (a private copy, read once per frame per process)."""
        return _attached(self)


class SharedFrame:
    """A frame's arrays placed in one shared-memory block (or kept inline where none can be
    made). ``ref``: what tasks carry, a :class:`FrameRef` or the :class:`FrameArrays`
    themselves. ``close()`` (also on ``with`` exit) frees the block; idempotent."""

    def __init__(self, arrays: FrameArrays) -> None:
        H, W = arrays.depth_mm.shape
        ref = FrameRef("", int(H), int(W), tuple(float(v) for v in np.asarray(arrays.K, np.float64).ravel()))
        self._shm: shared_memory.SharedMemory | None = None
        self.ref: FrameArrays | FrameRef = arrays  # the fallback: the tasks carry the arrays
        if not _room_for(ref.size()):
            return
        try:
            shm = shared_memory.SharedMemory(create=True, size=ref.size())
        except OSError:  # no /dev/shm, or no block to be had
            return
        self._shm = shm
        ref = FrameRef(shm.name, ref.height, ref.width, ref.K, uuid.uuid4().hex)
        (d_at, n_d), (c_at, n_c) = ref.layout()
        buf = shm.buf
        buf[d_at:d_at + n_d] = np.ascontiguousarray(arrays.depth_mm, dtype=np.float32).reshape(-1).view(np.uint8)
        buf[c_at:c_at + n_c] = np.ascontiguousarray(arrays.rgb, dtype=np.uint8).reshape(-1)
        del buf
        self.ref = ref

    @property
    def shared(self) -> bool:
        """Whether the arrays are in shared memory (False: inline in each task)."""
        return self._shm is not None

    def close(self) -> None:
        shm, self._shm = self._shm, None
        if shm is not None:
            shm.close()
            shm.unlink()

    def __enter__(self) -> "SharedFrame":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _room_for(size: int, path: str = "/dev/shm") -> bool:
    """Whether the shared-memory file system has room for a block of ``size`` bytes, twice over.
    Asked first because making the block does not fail when it is full (the file is sparse):
    writing it does, by SIGBUS, which kills the process."""
    try:
        st = os.statvfs(path)
    except (OSError, AttributeError):  # no such file system here: let SharedMemory decide
        return True
    return st.f_bavail * st.f_frsize >= 2 * size


_CACHE: "OrderedDict[tuple[str, str], FrameArrays]" = OrderedDict()  # per process: the last frames read
_CACHE_SIZE = 2
_CACHE_LOCK = Lock()


def _attached(ref: FrameRef) -> FrameArrays:
    key = (ref.name, ref.token)
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return hit
    shm = shared_memory.SharedMemory(name=ref.name)  # FileNotFoundError once the owner closed it
    try:
        (d_at, n_d), (c_at, n_c) = ref.layout()
        depth = np.frombuffer(shm.buf, np.uint8, n_d, d_at).view(np.float32).reshape(ref.height, ref.width).copy()
        rgb = np.frombuffer(shm.buf, np.uint8, n_c, c_at).reshape(ref.height, ref.width, 3).copy()
    finally:
        shm.close()
    arrays = FrameArrays(rgb, depth, np.asarray(ref.K, np.float64).reshape(3, 3))
    with _CACHE_LOCK:
        _CACHE[key] = arrays
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return arrays


def resolve(frame: FrameArrays | FrameRef) -> FrameArrays:
    """The arrays a task's ``frame`` stands for."""
    if not isinstance(frame, (FrameArrays, FrameRef)):
        raise ValueError(f"frame must be FrameArrays or a FrameRef, got {type(frame).__name__}")
    return frame.resolve()
