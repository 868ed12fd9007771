"""Same seed -> byte-identical dataset; another seed -> another dataset."""

from __future__ import annotations

from pathlib import Path

import pytest

from zeropose.synth import generate_dataset

from synth_test_helpers import tiny_config


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_gives_identical_bytes(model_paths, noisy_dataset, tmp_path):
    again = generate_dataset(model_paths, tmp_path / "again", tiny_config(noise=True))
    a, b = _files(noisy_dataset), _files(again)
    assert sorted(a) == sorted(b)
    different = [k for k in a if a[k] != b[k]]
    assert different == []


def test_other_seed_gives_other_scenes(model_paths, noisy_dataset, tmp_path):
    other = generate_dataset(model_paths, tmp_path / "other", tiny_config(seed=1, noise=True, images=1))
    name = "test/000001/scene_gt.json"
    assert (other / name).read_bytes() != (noisy_dataset / name).read_bytes()
    rgb = "test/000001/rgb/000000.png"
    assert (other / rgb).read_bytes() != (noisy_dataset / rgb).read_bytes()


def test_refuses_to_overwrite_scenes_unless_asked(model_paths, noisy_dataset):
    with pytest.raises(ValueError, match="already holds scenes"):
        generate_dataset(model_paths, noisy_dataset, tiny_config(noise=True))


def test_rejects_bad_inputs(model_paths, tmp_path):
    with pytest.raises(ValueError, match="at least one object"):
        generate_dataset({}, tmp_path / "x")
    with pytest.raises(ValueError, match="ids must be ints >= 1"):
        generate_dataset({0: model_paths[1]}, tmp_path / "x")
    with pytest.raises(FileNotFoundError):
        generate_dataset({1: tmp_path / "missing.ply"}, tmp_path / "x")
