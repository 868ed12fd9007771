"""Shared fixtures: a synthetic non-symmetric object and its viewpoint-filtered candidates."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from registration_synth import OCTANTS, camera_on_direction, partial_view_model, sample_object  # noqa: E402

from zeropose.geometry import invert_transform  # noqa: E402
from zeropose.registration import RegistrationConfig, compute_geometric_embedding  # noqa: E402


@pytest.fixture(scope="session")
def obj():
    return sample_object(n=60000, seed=0)


@pytest.fixture(scope="session")
def config():
    return RegistrationConfig()


@pytest.fixture(scope="session")
def octant_candidates(obj, config):
    """(template cam_from_model list, embeddings list): one template per octant direction."""
    poses, embs = [], []
    for i, d in enumerate(OCTANTS):
        T = camera_on_direction(obj, d, distance=600.0)
        pts = partial_view_model(obj, T, max_points=3000, seed=100 + i)
        poses.append(T)
        embs.append(compute_geometric_embedding(pts, obj.radius, config, viewpoint_model_mm=invert_transform(T)[:3, 3]))
    return poses, embs
