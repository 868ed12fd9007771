"""DINOv2 backend: loads official-layout checkpoints (random weights made here), matches an
independent re-implementation of the official forward pass, batches, and refuses bad files."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("timm")

import torch.nn.functional as F  # noqa: E402

from zeropose.errors import BackendLoadError  # noqa: E402
from zeropose.visual import VisualBackend, create_visual_backend  # noqa: E402
from zeropose.visual.dinov2 import (  # noqa: E402
    ARCHS,
    DINOv2Backend,
    build_dinov2_model,
    convert_checkpoint,
    official_key_to_timm,
)

MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


from neural_checkpoints import official_shapes, random_official_state  # noqa: E402


def official_forward(sd: dict, x: torch.Tensor, num_heads: int) -> tuple[torch.Tensor, torch.Tensor]:
    """DINOv2 forward_features (official semantics) on normalised x (B, 3, H, W) -> (cls, patches)."""
    dim = sd["cls_token"].shape[-1]
    B, _, w, h = x.shape
    t = F.conv2d(x, sd["patch_embed.proj.weight"], sd["patch_embed.proj.bias"], stride=14).flatten(2).transpose(1, 2)
    t = torch.cat([sd["cls_token"].expand(B, -1, -1), t], dim=1)
    # interpolate_pos_encoding as in the official model
    N = sd["pos_embed"].shape[1] - 1
    M = int(math.sqrt(N))
    w0, h0 = w // 14 + 0.1, h // 14 + 0.1
    pp = F.interpolate(sd["pos_embed"][:, 1:].reshape(1, M, M, dim).permute(0, 3, 1, 2),
                       scale_factor=(w0 / M, h0 / M), mode="bicubic")
    pos = torch.cat([sd["pos_embed"][:, :1], pp.permute(0, 2, 3, 1).reshape(1, -1, dim)], dim=1)
    t = t + pos
    depth = len({k.split(".")[1] for k in sd if k.startswith("blocks.")})
    hd = dim // num_heads
    for i in range(depth):
        p = f"blocks.{i}."
        y = F.layer_norm(t, (dim,), sd[p + "norm1.weight"], sd[p + "norm1.bias"], eps=1e-6)
        qkv = F.linear(y, sd[p + "attn.qkv.weight"], sd[p + "attn.qkv.bias"])
        q, k, v = qkv.reshape(B, -1, 3, num_heads, hd).permute(2, 0, 3, 1, 4)
        a = torch.softmax((q * hd**-0.5) @ k.transpose(-2, -1), dim=-1) @ v
        a = F.linear(a.transpose(1, 2).reshape(B, -1, dim), sd[p + "attn.proj.weight"], sd[p + "attn.proj.bias"])
        t = t + sd[p + "ls1.gamma"] * a
        y = F.layer_norm(t, (dim,), sd[p + "norm2.weight"], sd[p + "norm2.bias"], eps=1e-6)
        y = F.linear(F.gelu(F.linear(y, sd[p + "mlp.fc1.weight"], sd[p + "mlp.fc1.bias"])),
                     sd[p + "mlp.fc2.weight"], sd[p + "mlp.fc2.bias"])
        t = t + sd[p + "ls2.gamma"] * y
    t = F.layer_norm(t, (dim,), sd["norm.weight"], sd["norm.bias"], eps=1e-6)
    return t[:, 0], t[:, 1:]


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def vits(tmp_path_factory):
    sd = random_official_state(384, 12, seed=1)
    path = tmp_path_factory.mktemp("dinov2") / "dinov2_vits14_pretrain.pth"
    torch.save(sd, path)
    return sd, path


@pytest.fixture(scope="module")
def vits_backend(vits):
    return DINOv2Backend(vits[1], arch="vits14")


@pytest.fixture(scope="module")
def vits_emb(vits_backend, crops):
    """Embeddings of the first two crops, one batch."""
    c, m = crops
    return vits_backend.embed(c[:2], m[:2])


def assert_same_weights(a: DINOv2Backend, b: DINOv2Backend) -> None:
    sa, sb = a._model.state_dict(), b._model.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], atol=0, rtol=0, msg=k)


@pytest.fixture(scope="module")
def vitb_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("dinov2b") / "dinov2_vitb14_pretrain.pth"
    # official key layout; fp16 tensors to halve the file (the loader casts to fp32)
    torch.save({k: v.half() for k, v in random_official_state(768, 12, seed=2).items()}, path)
    return path


@pytest.fixture(scope="module")
def crops():
    rng = np.random.default_rng(0)
    c = rng.integers(0, 256, (3, 224, 224, 3), dtype=np.uint8)
    yy, xx = np.mgrid[:224, :224]
    m = np.stack([(yy - 112) ** 2 + (xx - 112) ** 2 < r**2 for r in (60, 90, 200)])
    return c, m


def _normalise(x: np.ndarray) -> torch.Tensor:
    t = torch.from_numpy(x).permute(0, 3, 1, 2).float() / 255.0
    return (t - MEAN) / STD


# --------------------------------------------------------------------------- tests


def test_matches_official_forward_and_shapes(vits, vits_emb, crops):
    sd, _ = vits
    c, m = crops
    emb = vits_emb
    assert emb.image.shape == (2, 384) and emb.image.dtype == np.float32
    assert emb.patches.shape == (2, 256, 384) and emb.patches.dtype == np.float32
    assert emb.patch_valid.shape == (2, 256) and emb.patch_valid.dtype == bool
    np.testing.assert_allclose(np.linalg.norm(emb.image, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(emb.patches, axis=2), 1.0, atol=1e-5)
    with torch.no_grad():
        cls, pat = official_forward(sd, _normalise(c[:2]), num_heads=6)
    np.testing.assert_allclose(emb.image, F.normalize(cls, dim=-1).numpy(), atol=1e-4)
    np.testing.assert_allclose(emb.patches, F.normalize(pat, dim=-1).numpy(), atol=1e-4)


def test_deterministic_and_batch_equals_single(vits, vits_emb, crops):
    c, m = crops
    chunked = DINOv2Backend(vits[1], batch_size=1)  # two chunks of one crop
    a = chunked.embed(c[:2], m[:2])
    np.testing.assert_allclose(a.image, vits_emb.image, atol=1e-5)
    np.testing.assert_allclose(a.patches, vits_emb.patches, atol=1e-5)
    np.testing.assert_array_equal(a.patch_valid, vits_emb.patch_valid)
    again = chunked.embed(c[:1], m[:1])
    np.testing.assert_array_equal(again.image[0], a.image[0])
    np.testing.assert_array_equal(again.patches[0], a.patches[0])


def test_patch_valid_is_30_percent_cell_coverage(vits_backend):
    rng = np.random.default_rng(3)
    rows = rng.integers(0, 15, (16, 16))  # covered rows (of 14) in each 14 x 14 cell
    mask = np.zeros((224, 224), bool)
    for r in range(16):
        for c in range(16):
            mask[r * 14 : r * 14 + rows[r, c], c * 14 : (c + 1) * 14] = True
    crop = np.zeros((1, 224, 224, 3), np.uint8)
    emb = vits_backend.embed(crop, mask[None])
    np.testing.assert_array_equal(emb.patch_valid[0], (rows / 14.0 >= 0.3).ravel())
    assert 0 < emb.patch_valid.sum() < 256


def test_empty_batch(vits_backend):
    emb = vits_backend.embed(np.zeros((0, 224, 224, 3), np.uint8), np.zeros((0, 224, 224), bool))
    assert emb.image.shape == (0, 384) and emb.patches.shape == (0, 256, 384) and emb.patch_valid.shape == (0, 256)


def test_bad_inputs(vits_backend):
    with pytest.raises(ValueError, match=r"\(1, 200, 200, 3\)"):
        vits_backend.embed(np.zeros((1, 200, 200, 3), np.uint8), np.zeros((1, 200, 200), bool))
    with pytest.raises(ValueError, match="uint8"):
        vits_backend.embed(np.zeros((1, 224, 224, 3), np.float32), np.zeros((1, 224, 224), bool))
    with pytest.raises(ValueError, match="masks"):
        vits_backend.embed(np.zeros((1, 224, 224, 3), np.uint8), np.zeros((2, 224, 224), bool))


def test_version_follows_weight_bytes(vits, vits_backend, tmp_path):
    sd, path = vits
    assert vits_backend.version.startswith("vits14-") and len(vits_backend.version) == len("vits14-") + 12
    same = tmp_path / "copy.pth"
    shutil.copy(path, same)
    copy = DINOv2Backend(same)
    assert copy.version == vits_backend.version
    assert_same_weights(copy, vits_backend)
    changed = dict(sd)
    changed["norm.bias"] = sd["norm.bias"] + 1e-3
    other = tmp_path / "changed.pth"
    torch.save(changed, other)
    assert DINOv2Backend(other).version != vits_backend.version


def test_timm_layout_safetensors_gives_same_network(vits, vits_backend, tmp_path):
    st = pytest.importorskip("safetensors.torch")
    sd, _ = vits
    timm_sd = {official_key_to_timm(k): v for k, v in sd.items() if official_key_to_timm(k)}
    assert "mask_token" not in timm_sd and timm_sd["pos_embed"].shape == (1, 1 + 37 * 37, 384)
    path = tmp_path / "model.safetensors"
    st.save_file({k: v.contiguous() for k, v in timm_sd.items()}, str(path))
    assert_same_weights(DINOv2Backend(path), vits_backend)


def test_nested_and_prefixed_checkpoint(vits, vits_backend, tmp_path):
    sd, _ = vits
    path = tmp_path / "train_ckpt.pth"
    torch.save({"teacher": {f"backbone.{k}": v for k, v in sd.items()}, "iteration": 3}, path)
    assert_same_weights(DINOv2Backend(path), vits_backend)


def test_vitb14_official_checkpoint(vitb_path, crops):
    backend = create_visual_backend("dinov2", weights=str(vitb_path), arch="vitb14")
    assert isinstance(backend, VisualBackend)
    assert backend.name == "dinov2" and backend.crop_size == 224 and backend.version.startswith("vitb14-")
    c, m = crops
    emb = backend.embed(c[:1], m[:1])
    assert emb.image.shape == (1, 768) and emb.patches.shape == (1, 256, 768)
    np.testing.assert_allclose(np.linalg.norm(emb.patches, axis=2), 1.0, atol=1e-5)


def test_wrong_architecture_is_refused(vitb_path):
    with pytest.raises(BackendLoadError) as info:
        DINOv2Backend(vitb_path, arch="vits14", setting_name="MY_DINO")
    msg = str(info.value)
    assert "MY_DINO" in msg and str(vitb_path) in msg and "vitb14" in msg and "vits14" in msg
    assert info.value.setting == "MY_DINO" and "384" in info.value.expected


@pytest.mark.parametrize("kind", ["missing", "garbage", "empty", "random_dict", "list", "text_safetensors",
                                  "registers", "bad_shapes"])
def test_bad_files_raise_backend_load_error(kind, vits, tmp_path):
    sd, _ = vits
    path = tmp_path / ("w.safetensors" if kind == "text_safetensors" else "w.pth")
    if kind == "garbage":
        path.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "random_dict":
        torch.save({"foo": torch.zeros(3), "bar": torch.ones(2)}, path)
    elif kind == "list":
        torch.save([torch.zeros(3)], path)
    elif kind == "text_safetensors":
        path.write_text("not a safetensors file")
    elif kind == "registers":
        torch.save({**sd, "register_tokens": torch.zeros(1, 4, 384)}, path)
    elif kind == "bad_shapes":
        torch.save({**sd, "blocks.3.attn.qkv.weight": torch.zeros(10, 384)}, path)
    with pytest.raises(BackendLoadError) as info:
        DINOv2Backend(path)
    assert "ZEROPOSE_DINOV2_WEIGHTS" in str(info.value) and str(path) in str(info.value)
    assert isinstance(info.value, RuntimeError)


def test_bad_settings(vits):
    with pytest.raises(ValueError, match="arch"):
        DINOv2Backend(vits[1], arch="vitx99")
    with pytest.raises(ValueError, match="CUDA"):
        DINOv2Backend(vits[1], precision="fp16", device="cpu")
    with pytest.raises(ValueError, match="precision"):
        DINOv2Backend(vits[1], precision="int8")
    with pytest.raises(BackendLoadError, match="no weights file"):
        DINOv2Backend("")
    with pytest.raises(ValueError, match="device"):
        DINOv2Backend(vits[1], device="warp-drive")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA device"):
            DINOv2Backend(vits[1], device="cuda:0")


@pytest.mark.parametrize("arch", sorted(ARCHS))
def test_every_arch_accepts_its_official_layout(arch):
    """Shapes only, on the meta device: no memory, so ViT-L and ViT-g are checked too."""
    spec = ARCHS[arch]
    shapes = official_shapes(spec.embed_dim, spec.depth, swiglu=spec.swiglu)
    state = {k: torch.empty(s, device="meta") for k, s in shapes.items()}
    converted = convert_checkpoint(state, arch)
    model = build_dinov2_model(arch, meta=True)
    model.load_state_dict(converted, strict=True, assign=True)
    assert model.pos_embed.shape == (1, 257, spec.embed_dim)
    assert model.patch_embed.grid_size == (16, 16)
    others = [a for a in ARCHS if ARCHS[a].embed_dim != spec.embed_dim]
    with pytest.raises(BackendLoadError, match=arch):
        convert_checkpoint(state, others[0])


def test_vitg_swiglu_keys_keep_official_semantics():
    """w12 / w3 renamed to fc1 / fc2 compute silu(x1) * x2 as the official SwiGLUFFNFused does."""
    timm = pytest.importorskip("timm")
    tiny = timm.create_model("vit_giant_patch14_dinov2", pretrained=False, depth=1, embed_dim=48, num_heads=2,
                             img_size=28, num_classes=0)
    mlp = tiny.blocks[0].mlp
    h = (int(4 * 48 * 2 / 3) + 7) // 8 * 8
    gen = torch.Generator().manual_seed(5)
    official = {"blocks.0.mlp.w12.weight": torch.randn(2 * h, 48, generator=gen),
                "blocks.0.mlp.w12.bias": torch.randn(2 * h, generator=gen),
                "blocks.0.mlp.w3.weight": torch.randn(48, h, generator=gen),
                "blocks.0.mlp.w3.bias": torch.randn(48, generator=gen)}
    mlp.load_state_dict({official_key_to_timm(k).removeprefix("blocks.0.mlp."): v for k, v in official.items()})
    x = torch.randn(5, 48, generator=gen)
    x1, x2 = F.linear(x, official["blocks.0.mlp.w12.weight"], official["blocks.0.mlp.w12.bias"]).chunk(2, dim=-1)
    want = F.linear(F.silu(x1) * x2, official["blocks.0.mlp.w3.weight"], official["blocks.0.mlp.w3.bias"])
    with torch.no_grad():
        torch.testing.assert_close(mlp(x), want, atol=1e-5, rtol=1e-5)
