"""Silhouettes and BOP gt_info entries."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from zeropose.synth.gt import bop_bbox, gt_info, silhouette

W, H = 160, 120
K = np.array([[150.0, 0.0, 79.5], [0.0, 150.0, 59.5], [0.0, 0.0, 1.0]])
BOX = trimesh.creation.box((60.0, 40.0, 30.0))
HULL = np.asarray(BOX.vertices)


def _pose(x: float, y: float, z: float = 400.0, angle: float = 0.5) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.rotation_matrix(angle, [1, 1, 0])[:3, :3]
    T[:3, 3] = (x, y, z)
    return T


def _alone(renderer, T):
    sr = renderer.render_scene([BOX], [T], K, (W, H))
    return sr.instance, sr.depth


def test_truncated_silhouette_counts_pixels_outside_the_image(renderer):
    T = _pose(-200.0, 30.0)  # sticks out on the left (and a bit at the bottom)
    inst, depth = _alone(renderer, T)
    sil = silhouette(renderer, BOX, HULL, T, K, inst, depth, 0)
    big = K.copy()
    big[0, 2] += W
    big[1, 2] += H
    ref = renderer.render(BOX, T, big, (3 * W, 3 * H), shading="flat").mask
    assert sil.rendered
    assert sil.px_count_all == int(ref.sum()) > int(sil.mask.sum()) > 0
    np.testing.assert_array_equal(sil.mask, ref[H : 2 * H, W : 2 * W])
    ys, xs = np.nonzero(ref)
    assert sil.bbox == bop_bbox(ys - H, xs - W) and sil.bbox[0] < 0


def test_unoccluded_instance_is_read_off_the_instance_map_exactly(renderer):
    T = _pose(5.0, -4.0)
    inst, depth = _alone(renderer, T)
    quick = silhouette(renderer, BOX, HULL, T, K, inst, depth, 0)
    slow = silhouette(renderer, BOX, HULL, T, K, inst, depth, 0, allow_shortcut=False)
    assert not quick.rendered and slow.rendered
    np.testing.assert_array_equal(quick.mask, slow.mask)
    assert quick.px_count_all == int(quick.mask.sum())


def test_occluded_instance_is_rendered_and_its_hidden_part_counted(renderer):
    T = _pose(0.0, 0.0, 450.0)
    blocker = trimesh.creation.box((30.0, 200.0, 5.0))
    Tb = np.eye(4)
    Tb[:3, 3] = (0.0, 0.0, 300.0)
    sr = renderer.render_scene([BOX, blocker], [T, Tb], K, (W, H))
    sil = silhouette(renderer, BOX, HULL, T, K, sr.instance, sr.depth, 0)
    visib = (sr.instance == 0) & sil.mask
    assert sil.rendered
    info = gt_info(sil, visib, sr.depth)
    assert 0.2 < info["visib_fract"] < 0.9
    assert info["px_count_visib"] == int(visib.sum()) < info["px_count_all"]
    assert info["px_count_valid"] == int(sil.mask.sum())  # exact depth: the whole silhouette has depth


def test_gt_info_of_a_hidden_instance_has_no_boxes():
    from zeropose.synth.gt import Silhouette

    m = np.zeros((H, W), bool)
    m[10:20, 30:50] = True
    info = gt_info(Silhouette(m, (30, 10, 19, 9), int(m.sum()), True), np.zeros_like(m), np.ones((H, W)))
    assert info["bbox_obj"] == [-1, -1, -1, -1] and info["bbox_visib"] == [-1, -1, -1, -1]
    assert info["visib_fract"] == 0.0 and info["px_count_all"] == 200 and info["px_count_valid"] == 200
    with pytest.raises(ValueError, match=r"got \(3, 3\)"):
        gt_info(Silhouette(m, None, 0, True), np.zeros((3, 3), bool), np.ones((H, W)))


def test_bop_bbox_width_is_max_minus_min():
    assert bop_bbox(np.array([4, 9]), np.array([2, 7])) == (2, 4, 5, 5)
    assert bop_bbox(np.array([], int), np.array([], int)) is None


@pytest.mark.parametrize("tile", [(40, 30), (57, 33)])
def test_rendering_in_small_tiles_gives_the_same_silhouette(tile):
    from zeropose.render import Renderer

    T = _pose(-190.0, 60.0)  # truncated on two sides
    with Renderer() as whole, Renderer() as tiled:
        inst, depth = _alone(whole, T)
        ref = silhouette(whole, BOX, HULL, T, K, inst, depth, 0)
        got = silhouette(tiled, BOX, HULL, T, K, inst, depth, 0, tile=tile)
    np.testing.assert_array_equal(got.mask, ref.mask)
    assert got.px_count_all == ref.px_count_all and got.bbox == ref.bbox
