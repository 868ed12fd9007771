"""Scene layouts: resting poses, stacking without interpenetration, bin containment."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from zeropose.synth import SceneConfig
from zeropose.synth.heightmap import HeightMap
from zeropose.synth.placement import Body, layout_scene
from zeropose.synth.stable import resting_poses, rotation_to_rest

EXT = np.array([60.0, 40.0, 20.0])


def _box_body(key, ext=EXT) -> Body:
    mesh = trimesh.creation.box(ext)
    pts = np.concatenate([np.asarray(mesh.vertices), np.asarray(mesh.sample(3000, seed=1))])
    return Body(key, pts, float(np.linalg.norm(ext)), resting_poses(np.asarray(mesh.vertices)))


def test_a_box_rests_on_its_six_faces_the_flat_ones_most_often():
    rp = resting_poses(np.asarray(trimesh.creation.box(EXT).vertices))
    assert len(rp.probs) == 6 and rp.probs.sum() == pytest.approx(1.0)
    big = np.abs(rp.normals[:, 2]) > 0.99  # the 60 x 40 faces (normal +-z)
    assert np.all(rp.probs[big] > 0.2) and np.all(rp.probs[~big] < 0.2)


def test_a_tall_thin_cone_cannot_rest_on_its_tip():
    cone = trimesh.creation.cone(radius=10.0, height=100.0, sections=32)
    rp = resting_poses(np.asarray(cone.vertices))
    assert np.all(rp.normals[:, 2] < 0.99)  # never standing on the apex (+z)


@pytest.mark.parametrize("seed", range(4))
def test_rotation_to_rest_turns_the_normal_down(seed):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    R = rotation_to_rest(n, float(rng.uniform(0, 6.3)))
    np.testing.assert_allclose(R @ n, [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_heightmap_stacks_a_body_on_another():
    hm = HeightMap(100, 100, cell_mm=2.0)
    pts = np.asarray(trimesh.creation.box(EXT).sample(4000, seed=0))
    first = pts + [0, 0, hm.rest_height(pts)]
    assert first[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    hm.add(first)
    z2 = hm.rest_height(pts)
    assert z2 == pytest.approx(EXT[2] + EXT[2] / 2, abs=0.5)  # lands on top of the first box


def _inside_box(points_world, T, ext, margin=1.0):
    local = (points_world - T[:3, 3]) @ T[:3, :3]
    return np.all(np.abs(local) < ext / 2 - margin, axis=1)


@pytest.mark.parametrize("mode", ["bin", "tabletop"])
def test_layouts_do_not_interpenetrate_and_stay_on_the_floor(mode):
    rng = np.random.default_rng(3)
    bodies = [_box_body(i) for i in range(7)]
    cfg = SceneConfig(mode=mode, density=0.9, random_pose_prob=0.0)
    lay = layout_scene(bodies, cfg, rng)
    assert len(lay.placements) >= (7 if mode == "bin" else 3)
    placed = []
    for p in lay.placements:
        world = bodies[p.key].points @ p.world_from_body[:3, :3].T + p.world_from_body[:3, 3]
        assert world[:, 2].min() >= -1e-6
        if mode == "bin":  # inside the walls
            assert np.all(np.abs(world[:, 0]) <= lay.half_x + 1e-6) and np.all(np.abs(world[:, 1]) <= lay.half_y + 1e-6)
        else:  # resting flat on the table, not floating
            assert world[:, 2].min() < 0.5
        placed.append((p.world_from_body, world))
    for i, (Ti, wi) in enumerate(placed):
        for j, (Tj, wj) in enumerate(placed):
            if i != j:
                assert not np.any(_inside_box(wi, Tj, EXT)), (i, j)


def test_bin_piles_get_higher_with_density():
    bodies = [_box_body(i) for i in range(12)]
    tops = []
    for density in (0.2, 2.5):
        lay = layout_scene(bodies, SceneConfig(mode="bin", density=density), np.random.default_rng(0))
        world_z = [(bodies[p.key].points @ p.world_from_body[:3, :3].T + p.world_from_body[:3, 3])[:, 2] for p in lay.placements]
        tops.append(max(float(z.max()) for z in world_z))
    assert tops[1] > tops[0] + 10.0
