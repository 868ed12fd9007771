"""SAM backend: official-layout checkpoint loading (ViT-B, random weights) and the proposal code
path on a tiny SAM built from segment-anything's modules (the real encoder is too slow on CPU)."""

from __future__ import annotations


import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("segment_anything")

from segment_anything.modeling import (  # noqa: E402
    ImageEncoderViT,
    MaskDecoder,
    PromptEncoder,
    Sam,
    TwoWayTransformer,
)

from zeropose.discovery import Proposal  # noqa: E402
from zeropose.discovery.sam import SAMBackend, load_sam_model  # noqa: E402
from zeropose.errors import BackendLoadError  # noqa: E402


def tiny_sam(seed: int = 0) -> Sam:
    torch.manual_seed(seed)
    dim, size = 32, 64
    return Sam(
        image_encoder=ImageEncoderViT(img_size=size, patch_size=16, embed_dim=dim, depth=1, num_heads=2,
                                      out_chans=dim, global_attn_indexes=()),
        prompt_encoder=PromptEncoder(embed_dim=dim, image_embedding_size=(size // 16, size // 16),
                                     input_image_size=(size, size), mask_in_chans=8),
        mask_decoder=MaskDecoder(num_multimask_outputs=3,
                                 transformer=TwoWayTransformer(depth=1, embedding_dim=dim, mlp_dim=64, num_heads=2),
                                 transformer_dim=dim, iou_head_depth=2, iou_head_hidden_dim=16),
    )


@pytest.fixture(scope="module")
def vit_b_path(tmp_path_factory):
    from segment_anything import sam_model_registry

    torch.manual_seed(0)
    sam = sam_model_registry["vit_b"](checkpoint=None)
    path = tmp_path_factory.mktemp("sam") / "sam_vit_b_01ec64.pth"
    torch.save({k: v.half() for k, v in sam.state_dict().items()}, path)  # fp16 halves the file
    return path, sam.state_dict()


def test_official_vit_b_checkpoint_loads_exactly(vit_b_path):
    path, state = vit_b_path
    sam = load_sam_model(path, "vit_b")
    loaded = sam.state_dict()
    assert loaded.keys() == state.keys()
    for k in state:
        torch.testing.assert_close(loaded[k], state[k].half().float(), atol=0, rtol=0, msg=k)
    torch.testing.assert_close(sam.pixel_mean.flatten(), torch.tensor([123.675, 116.28, 103.53]))
    assert not any(t.is_meta for t in list(sam.parameters()) + list(sam.buffers()))


def test_wrong_model_type_is_refused(vit_b_path):
    with pytest.raises(BackendLoadError) as info:
        SAMBackend(vit_b_path[0], model_type="vit_h", setting_name="MY_SAM")
    msg = str(info.value)
    assert "MY_SAM" in msg and str(vit_b_path[0]) in msg and "vit_b" in msg and "vit_h" in msg


@pytest.mark.parametrize("kind", ["missing", "garbage", "random_dict", "dinov2_like"])
def test_bad_files_raise_backend_load_error(kind, tmp_path):
    path = tmp_path / "sam.pth"
    if kind == "garbage":
        path.write_bytes(np.random.default_rng(0).integers(0, 256, 2048, dtype=np.uint8).tobytes())
    elif kind == "random_dict":
        torch.save({"a": torch.zeros(2)}, path)
    elif kind == "dinov2_like":
        torch.save({"cls_token": torch.zeros(1, 1, 384), "pos_embed": torch.zeros(1, 5, 384)}, path)
    with pytest.raises(BackendLoadError) as info:
        SAMBackend(path)
    assert "ZEROPOSE_SAM_WEIGHTS" in str(info.value) and str(path) in str(info.value)


def test_proposals_from_point_grid_on_tiny_sam():
    H, W = 120, 160
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    backend = SAMBackend.from_model(tiny_sam(), version="tiny", points_per_side=4, pred_iou_thresh=0.0,
                                    stability_score_thresh=0.0, box_nms_thresh=1.0, min_area=0)
    props = backend.propose(rgb, np.zeros((H, W), np.float32), np.eye(3))
    assert backend.name == "sam" and backend.version == "tiny"
    assert len(props) > 0
    for p in props:
        assert isinstance(p, Proposal) and p.mask.shape == (H, W) and p.mask.dtype == bool
    scores = [p.score for p in props]
    assert scores == sorted(scores, reverse=True)
    cut = sorted(p.area for p in props)[len(props) // 2] + 1
    backend.min_area = cut
    again = backend.propose(rgb, np.zeros((H, W), np.float32), np.eye(3))
    assert all(p.area >= cut for p in again)
    assert len(again) == sum(p.area >= cut for p in props) < len(props)
    with pytest.raises(ValueError, match="uint8"):
        backend.propose(rgb.astype(np.float32), np.zeros((H, W), np.float32), np.eye(3))
