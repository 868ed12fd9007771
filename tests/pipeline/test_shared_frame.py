"""A frame's arrays in shared memory for the workers: the same arrays back, freed on close."""

import pickle
from multiprocessing import shared_memory

import numpy as np
import pytest

from zeropose.pipeline import shared_frame
from zeropose.pipeline.shared_frame import FrameArrays, FrameRef, SharedFrame, resolve
from zeropose.pipeline.workers import WorkerPool


def _arrays(seed: int = 0, h: int = 37, w: int = 53) -> FrameArrays:
    """Odd sizes: the rgb block starts at an aligned offset past the depth's 7844 bytes."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(300, 900, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.2] = 0.0
    K = np.array([[500.0, 0, w / 2], [0, 510.0, h / 2], [0, 0, 1]])
    return FrameArrays(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), depth, K)


def _read(ref) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = resolve(ref)
    return a.rgb, a.depth_mm, a.K


def _same(a: FrameArrays, got) -> bool:
    return all(np.array_equal(x, y) and x.dtype == y.dtype for x, y in zip((a.rgb, a.depth_mm, a.K), got))


def test_a_shared_frame_reads_back_the_same_arrays_here_and_in_a_worker():
    a = _arrays()
    with SharedFrame(a) as sf:
        assert sf.shared and isinstance(sf.ref, FrameRef)
        assert len(pickle.dumps(sf.ref)) < 1000  # what each task carries instead of the arrays
        with WorkerPool(1) as pool:
            assert _same(a, pool.run(_read, sf.ref))
            assert _same(a, pool.run(_read, sf.ref))  # the worker's copy of the frame
        assert _same(a, _read(sf.ref))


def test_closing_frees_the_block_and_a_reused_name_is_not_read_from_a_stale_copy():
    a, b = _arrays(0), _arrays(1)
    sf = SharedFrame(a)
    ref = sf.ref
    assert _same(a, _read(ref))  # now cached in this process
    sf.close()
    sf.close()  # idempotent
    with pytest.raises(FileNotFoundError):
        shared_memory.SharedMemory(name=ref.name)
    # another frame in a block of the same name (the system may reuse names) is read afresh
    with SharedFrame(b) as other:
        assert other.ref.token != ref.token
        assert _same(b, _read(other.ref))
    stale = FrameRef(ref.name, ref.height, ref.width, ref.K, token="another frame")
    with pytest.raises(FileNotFoundError):
        resolve(stale)


def test_without_shared_memory_the_tasks_carry_the_arrays(monkeypatch):
    def refuse(*args, **kwargs):
        raise OSError(38, "Function not implemented")

    a = _arrays()
    with monkeypatch.context() as m:
        m.setattr(shared_frame.shared_memory, "SharedMemory", refuse)
        with SharedFrame(a) as sf:
            assert not sf.shared and sf.ref is a
            assert resolve(sf.ref) is a


def test_a_full_shared_memory_file_system_is_not_written_to(monkeypatch):
    """Making a block on a full /dev/shm succeeds and writing it kills the process (SIGBUS), so
    the free room is asked first: with less than twice the frame free, the tasks carry it."""
    class Full:
        f_bavail, f_frsize = 1, 4096

    made = []
    monkeypatch.setattr(shared_frame.os, "statvfs", lambda path: Full())
    monkeypatch.setattr(shared_frame.shared_memory, "SharedMemory", lambda *a, **k: made.append(1))
    a = _arrays()
    with SharedFrame(a) as sf:
        assert not sf.shared and sf.ref is a and not made


def test_bad_frame_arrays_are_refused():
    a = _arrays()
    with pytest.raises(ValueError, match="rgb"):
        FrameArrays(a.rgb[:, :-1], a.depth_mm, a.K)
    with pytest.raises(ValueError, match="K"):
        FrameArrays(a.rgb, a.depth_mm, a.K[:2])
    with pytest.raises(ValueError, match="FrameRef"):
        resolve(a.depth_mm)
