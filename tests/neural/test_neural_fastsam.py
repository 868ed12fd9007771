"""FastSAM backend: a FastSAM-s network (YOLOv8s-seg, 1 class) built from ultralytics' yaml with
random weights and saved as ultralytics saves checkpoints, loaded and run like a user would."""

from __future__ import annotations


import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")
from zeropose.backends_report import set_offline_env  # noqa: E402

set_offline_env()  # before ultralytics is imported
ultralytics = pytest.importorskip("ultralytics")

from zeropose.discovery import Proposal, ProposalBackend, create_proposal_backend  # noqa: E402
from zeropose.discovery.fastsam import FastSAMBackend, point_grid  # noqa: E402
from zeropose.errors import BackendLoadError  # noqa: E402
from neural_checkpoints import build_ultralytics as build  # noqa: E402
from neural_checkpoints import save_ultralytics_checkpoint  # noqa: E402

H, W = 480, 640


@pytest.fixture(scope="module")
def fastsam_s(tmp_path_factory):
    path = tmp_path_factory.mktemp("fastsam") / "FastSAM-s.pt"
    save_ultralytics_checkpoint(build("yolov8s-seg.yaml", nc=1, seed=1), path)
    return path


@pytest.fixture(scope="module")
def scene():
    rgb = np.full((H, W, 3), 40, np.uint8)
    rgb[100:250, 120:300] = (200, 30, 30)
    rgb[260:420, 350:560] = (30, 200, 60)
    rgb[50:150, 420:600] = (240, 240, 240)
    K = np.array([[600.0, 0, W / 2], [0, 600.0, H / 2], [0, 0, 1]])
    return rgb, np.full((H, W), 800.0, np.float32), K


@pytest.fixture(scope="module")
def everything(fastsam_s, scene):
    """Random weights give near-uniform scores: a very low conf makes them produce masks."""
    backend = FastSAMBackend(fastsam_s, imgsz=320, conf=0.001, min_area=0)
    return backend, backend.propose(*scene)


def test_everything_mode_gives_frame_sized_bool_masks(everything, scene):
    backend, props = everything
    assert isinstance(backend, ProposalBackend) and backend.name == "fastsam" and len(backend.version) == 12
    assert len(props) > 0
    for p in props:
        assert isinstance(p, Proposal)
        assert p.mask.shape == (H, W) and p.mask.dtype == bool
        assert 0.0 <= p.score <= 1.0
    scores = [p.score for p in props]
    assert scores == sorted(scores, reverse=True)
    again = backend.propose(*scene)
    assert len(again) == len(props)
    assert all(np.array_equal(a.mask, b.mask) and a.score == b.score for a, b in zip(again, props))


def test_min_area_drops_small_masks(fastsam_s, everything, scene):
    _, props = everything
    areas = sorted(p.area for p in props)
    cut = areas[len(areas) // 2] + 1
    kept = FastSAMBackend(fastsam_s, imgsz=320, conf=0.001, min_area=cut).propose(*scene)
    assert all(p.area >= cut for p in kept)
    assert len(kept) == sum(p.area >= cut for p in props)


def test_grid_mode_keeps_masks_containing_a_grid_point(fastsam_s, everything, scene):
    _, props = everything
    n = 1  # one centre point: with this seeded random network it selects some masks, not all
    pts = point_grid(H, W, n)
    grid = create_proposal_backend("fastsam", weights=str(fastsam_s), imgsz=320, conf=0.001, min_area=0, mode="grid",
                                   grid_points=n).propose(*scene)
    want = [p for p in props if p.mask[pts[:, 1], pts[:, 0]].any()]
    assert 0 < len(want) < len(props)
    assert len(grid) == len(want)
    assert all(np.array_equal(a.mask, b.mask) for a, b in zip(grid, want))


def test_point_grid_is_uniform_cell_centres():
    pts = point_grid(480, 640, 4)
    assert pts.shape == (16, 2) and pts.dtype == np.int64
    assert sorted(set(pts[:, 0])) == [80, 240, 400, 560] and sorted(set(pts[:, 1])) == [60, 180, 300, 420]
    with pytest.raises(ValueError):
        point_grid(0, 640, 4)


def test_bad_inputs(everything):
    backend, _ = everything
    K = np.eye(3)
    with pytest.raises(ValueError, match="uint8"):
        backend.propose(np.zeros((H, W, 3), np.float32), np.zeros((H, W), np.float32), K)
    with pytest.raises(ValueError, match="depth_mm"):
        backend.propose(np.zeros((H, W, 3), np.uint8), np.zeros((H, W + 1), np.float32), K)
    with pytest.raises(ValueError, match="K"):
        backend.propose(np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.float32), np.eye(4))


def test_bad_settings(fastsam_s):
    with pytest.raises(ValueError, match="mode"):
        FastSAMBackend(fastsam_s, mode="boxes")
    with pytest.raises(ValueError, match="imgsz"):
        FastSAMBackend(fastsam_s, imgsz=100)
    with pytest.raises(ValueError, match="conf"):
        FastSAMBackend(fastsam_s, conf=1.5)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA device"):
            FastSAMBackend(fastsam_s, device="cuda")


@pytest.mark.parametrize("kind", ["missing", "garbage", "empty", "plain_dict", "detector", "coco_seg", "directory"])
def test_bad_files_raise_backend_load_error(kind, tmp_path):
    path = tmp_path / "FastSAM-s.pt"
    if kind == "garbage":
        path.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "plain_dict":
        torch.save({"model": {"weight": torch.zeros(3)}}, path)
    elif kind == "detector":
        save_ultralytics_checkpoint(build("yolov8n.yaml", nc=1, seed=0), path)
    elif kind == "coco_seg":
        save_ultralytics_checkpoint(build("yolov8n-seg.yaml", nc=80, seed=0), path)
    elif kind == "directory":
        path.mkdir()
    with pytest.raises(BackendLoadError) as info:
        FastSAMBackend(path, setting_name="MY_FASTSAM")
    assert "MY_FASTSAM" in str(info.value) and str(path) in str(info.value) and "FastSAM" in info.value.expected
    if kind == "detector":
        assert "DetectionModel" in str(info.value)
    if kind == "coco_seg":
        assert "80-class" in str(info.value)
