"""Worker processes for the pose searches: same bits as in-process, robust to a dying worker."""

import os
import signal

import numpy as np
import pytest

from zeropose.pipeline.workers import WorkerPool


def _square(x: int) -> int:
    return x * x


def _pid(_: int) -> int:
    return os.getpid()


def _die(parent_pid: int) -> int:
    if os.getpid() != parent_pid:  # in a worker: killed mid-task (as by the OOM killer)
        os.kill(os.getpid(), signal.SIGKILL)
    return -1


@pytest.fixture(scope="module")
def pool():
    with WorkerPool(2) as p:
        p.start()
        yield p


def test_map_keeps_order_and_runs_in_other_processes(pool):
    assert pool.map(_square, range(7)) == [x * x for x in range(7)]
    assert list(pool.imap(_square, [3, 1])) == [9, 1]
    assert pool.map(_square, []) == []
    assert os.getpid() not in set(pool.map(_pid, range(4)))


def test_pids_name_the_processes_that_run_the_tasks():
    p = WorkerPool(2)
    assert p.pids() == ()  # not started
    p.start()
    pids = p.pids()
    assert 1 <= len(pids) <= 2 and set(p.map(_pid, range(8))) <= set(pids)
    p.close()
    assert p.pids() == ()


def test_a_dying_worker_does_not_fail_the_call_and_the_pool_recovers(caplog):
    with WorkerPool(1) as p:
        p.start()
        first = set(p.map(_pid, [0]))
        with caplog.at_level("WARNING", logger="zeropose.workers"):
            assert p.map(_die, [os.getpid()] * 2) == [-1, -1]  # the worker died; finished in-process
        assert "worker process died" in caplog.text
        assert p.map(_square, [4]) == [16]  # a fresh pool for the next call
        second = set(p.map(_pid, [0]))
        assert os.getpid() not in second and not (first & second)


def test_closed_pool_and_bad_size():
    p = WorkerPool(1)
    p.close()
    with pytest.raises(RuntimeError, match="closed"):
        p.map(_square, [1])
    with pytest.raises(ValueError, match="processes"):
        WorkerPool(0)


def test_estimator_with_workers_gives_the_in_process_bits(world, pool):
    from zeropose.pipeline import Estimator, Frame, PipelineConfig

    sets, scene, truth, K = world
    frame = Frame.create(scene.rgb, scene.depth, K, 1.0)
    serial = Estimator(PipelineConfig()).estimate(frame, sets)
    est = Estimator(PipelineConfig(), workers=pool)
    parallel = est.estimate(frame, sets)
    est.close()  # a shared pool stays open
    assert pool.map(_square, [2]) == [4]
    assert len(serial.instances) == len(parallel.instances) >= len(truth)
    for a, b in zip(serial.instances, parallel.instances):
        assert a.object_id == b.object_id and a.score == b.score
        assert np.array_equal(a.pose.cam_from_model, b.pose.cam_from_model)
        assert a.pose.depth_fit == b.pose.depth_fit and a.pose.template_index == b.pose.template_index


def test_estimators_sharing_a_pool_from_two_threads_each_get_their_frames_bits(world, pool):
    """As in the service: two estimators share one pool and estimate different frames at once;
    each frame's candidates read their own shared frame and give the in-process bits."""
    import threading

    from zeropose.pipeline import Estimator, Frame, PipelineConfig

    sets, scene, truth, K = world
    depth = scene.depth.copy()
    depth[:, : depth.shape[1] // 2] = 0  # the left half's instances are gone from this frame
    frames = [Frame.create(scene.rgb, scene.depth, K, 1.0), Frame.create(scene.rgb, depth, K, 1.0)]
    serial = [Estimator(PipelineConfig()).estimate(f, sets) for f in frames]
    got = [None, None]

    def run(i):
        got[i] = Estimator(PipelineConfig(), workers=pool).estimate(frames[i], sets)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(serial[0].instances) != len(serial[1].instances)
    for a, b in zip(serial, got):
        assert [(i.object_id, i.score, i.pose.cam_from_model.tobytes()) for i in a.instances] == \
            [(i.object_id, i.score, i.pose.cam_from_model.tobytes()) for i in b.instances]


def test_estimator_owns_a_pool_it_was_given_a_count_for():
    from zeropose.pipeline import Estimator

    with Estimator(workers=1) as est:
        assert est._workers is not None and est._workers.processes == 1
    with pytest.raises(RuntimeError, match="closed"):
        est._workers.map(_square, [1])
    assert Estimator(workers=0)._workers is None and Estimator(workers=None)._workers is None
    for bad in (-1, True, "2", 1.5):
        with pytest.raises(ValueError, match="workers"):
            Estimator(workers=bad)


_ORPHAN_SCRIPT = """
import sys, time
from zeropose.pipeline.workers import WorkerPool
if __name__ == "__main__":
    pool = WorkerPool(1)
    pool.start()
    print(pool._get()._processes and list(pool._get()._processes), flush=True)
    time.sleep(60)
"""


def test_workers_leave_when_their_parent_is_killed(tmp_path):
    import subprocess
    import sys
    import time

    script = tmp_path / "parent.py"
    script.write_text(_ORPHAN_SCRIPT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        worker_pids = [int(x) for x in parent.stdout.readline().strip().strip("[]").split(",")]
        assert len(worker_pids) == 1
        os.kill(worker_pids[0], 0)  # alive
    finally:
        parent.kill()  # SIGKILL: the pool gets no chance to stop its workers
        parent.wait()
    deadline = time.monotonic() + 10
    alive = True
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        try:
            os.kill(worker_pids[0], 0)
        except ProcessLookupError:
            alive = False
    assert not alive, "the worker outlived its killed parent"


class _Unpicklable:
    """A visual backend that cannot be sent to a worker (it holds a lock), like a neural one."""

    name, version, crop_size = "local", "1", 224

    def __init__(self):
        import threading

        from zeropose.visual.handcrafted import HandcraftedBackend

        self._lock = threading.Lock()
        self._inner = HandcraftedBackend()

    def embed(self, crops, masks):
        return self._inner.embed(crops, masks)


def test_proposal_embedding_in_the_workers_gives_the_in_process_bits(pool):
    from zeropose.pipeline import Estimator
    from zeropose.visual.handcrafted import HandcraftedBackend

    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 255, (96, 128, 3), dtype=np.uint8)
    masks = []
    for _ in range(21):  # enough for several worker batches
        m = np.zeros((96, 128), bool)
        y, x = rng.integers(0, 80), rng.integers(0, 110)
        m[y : y + rng.integers(4, 30), x : x + rng.integers(4, 30)] = True
        masks.append(m)
    backend = HandcraftedBackend()
    assert backend.process_safe
    want = Estimator(visual=backend)._embed_masks(rgb, masks)
    got = Estimator(visual=backend, workers=pool)._embed_masks(rgb, masks)
    for k in ("image", "patches", "patch_valid"):
        assert np.array_equal(getattr(got, k), getattr(want, k))
    # a backend that does not say it is process-safe stays in this process (it could not be sent)
    local = Estimator(visual=_Unpicklable(), workers=pool)._embed_masks(rgb, masks)
    assert np.array_equal(local.image, want.image)


def _touch(path: str) -> str:
    open(path, "w").close()
    return path


def test_imap_never_computes_what_is_not_kept_and_sends_a_bounded_window(pool, tmp_path):
    """Items ``keep`` refuses are neither computed nor awaited (they yield None). With
    ``ahead=0`` only the awaited item is in the workers: once the caller stops wanting items
    past 2 (after reading item 1), items 3-5 are never computed."""
    paths = [str(tmp_path / "a" / str(i)) for i in range(6)]
    os.mkdir(tmp_path / "a")
    assert list(pool.imap(_touch, paths, ahead=2, keep=lambda j: j % 2 == 0)) == [paths[0], None, paths[2], None, paths[4], None]
    assert sorted(os.listdir(tmp_path / "a")) == ["0", "2", "4"]
    paths = [str(tmp_path / "b" / str(i)) for i in range(6)]
    os.mkdir(tmp_path / "b")
    last = {"wanted": None}
    got = []
    for i, out in enumerate(pool.imap(_touch, paths, ahead=0, keep=lambda j: last["wanted"] is None or j <= last["wanted"])):
        got.append(out)
        if i == 1:
            last["wanted"] = 2
    assert got == paths[:3] + [None] * 3
    assert sorted(os.listdir(tmp_path / "b")) == ["0", "1", "2"]
    with pytest.raises(ValueError, match="ahead"):
        pool.imap(_square, [1], ahead=-1)


def test_a_stream_runs_one_more_task_between_its_items(pool):
    stream = pool.imap(_square, range(6), ahead=1)
    got = [next(stream), stream.run(_square, 10), next(stream)]
    assert got == [0, 100, 1] and list(stream) == [4, 9, 16, 25]
    assert pool.run(_square, 5) == 25
    stream = pool.imap(_square, range(6))
    assert next(stream) == 0
    stream.close()  # the rest are dropped
    assert list(stream) == []


def test_a_stream_finishes_in_process_when_a_worker_dies_in_its_extra_task(caplog):
    with WorkerPool(1) as p:
        stream = p.imap(_square, range(4), ahead=1)
        assert next(stream) == 0
        with caplog.at_level("WARNING", logger="zeropose.workers"):
            assert stream.run(_die, os.getpid()) == -1  # the worker died: run here
        assert "worker process died" in caplog.text
        assert list(stream) == [1, 4, 9]  # the rest in this process
        assert p.run(_square, 3) == 9  # a fresh pool for the next call
