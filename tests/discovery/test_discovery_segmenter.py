import numpy as np
import pytest

from discovery_scenes import Box, Cylinder, random_scene, render
from zeropose.discovery import Proposal, ProposalBackend, create_proposal_backend
from zeropose.discovery.nms import mask_iou
from zeropose.discovery.rgbd_segmenter import (
    RGBDSegmenter,
    RGBDSegmenterConfig,
    SegmentationScale,
    _point_map,
    fit_parallel_supports,
    fit_support_plane,
)

MIN_VISIBLE = 400  # objects with fewer visible pixels are not required to be found


def _masks(props: list[Proposal]) -> np.ndarray:
    return np.stack([p.mask for p in props])


@pytest.fixture(scope="module")
def segmenter() -> RGBDSegmenter:
    return RGBDSegmenter()


@pytest.fixture(scope="module")
def hard_scenes():
    return [random_scene(seed, n_objects=6, hard=True) for seed in range(4)]


@pytest.fixture(scope="module")
def hard_results(segmenter, hard_scenes):
    return [segmenter.propose(f.rgb, f.depth, f.K) for f in hard_scenes]


def test_registry_builds_the_segmenter():
    seg = create_proposal_backend("rgbd", min_area=200)
    assert isinstance(seg, RGBDSegmenter)
    assert isinstance(seg, ProposalBackend)
    assert (seg.name, seg.version) == ("rgbd", "1")
    assert seg.config.min_area == 200


@pytest.mark.parametrize("seed", range(3))
def test_recall_on_easy_scenes(segmenter, seed):
    f = random_scene(seed, n_objects=4)
    masks = _masks(segmenter.propose(f.rgb, f.depth, f.K))
    for k in range(1, int(f.labels.max()) + 1):
        gt = f.object_mask(k)
        if gt.sum() >= MIN_VISIBLE:
            assert mask_iou(masks, gt[None]).max() >= 0.5, f"object {k} missed"


def test_recall_on_hard_scenes(hard_scenes, hard_results):
    """Packed objects (touching, occluding), two-tone colours, noise, damaged depth edges."""
    checked = 0
    for f, props in zip(hard_scenes, hard_results):
        masks = _masks(props)
        for k in range(1, int(f.labels.max()) + 1):
            gt = f.object_mask(k)
            if gt.sum() >= MIN_VISIBLE:
                checked += 1
                assert mask_iou(masks, gt[None]).max() >= 0.5, f"object {k} missed"
    assert checked >= 16


def _touching_pair(seed: int):
    rng = np.random.default_rng(seed)
    size = (float(rng.uniform(60, 100)), float(rng.uniform(60, 100)), float(rng.uniform(60, 150)))
    yaw = float(rng.uniform(-20, 20))
    c, s = np.cos(np.deg2rad(yaw)), np.sin(np.deg2rad(yaw))
    dx = size[0] / 2  # the boxes share a face, so their front faces are one plane
    objects = [Box((-dx * c, -dx * s), size, yaw, (220, 40, 40)), Box((dx * c, dx * s), size, yaw, (40, 90, 220))]
    elevation, azimuth = float(rng.uniform(25, 50)), -90 + float(rng.uniform(-10, 10))
    return render(objects, seed, elevation_deg=elevation, azimuth_deg=azimuth, distance=700.0, noise_mm=2.0,
                  edge_artifacts=True)


@pytest.mark.parametrize("seed", range(3))
def test_touching_objects_of_different_colour_are_separated(segmenter, seed):
    f = _touching_pair(seed)
    masks = _masks(segmenter.propose(f.rgb, f.depth, f.K))
    area = masks.reshape(len(masks), -1).sum(axis=1)
    for k, other in ((1, 2), (2, 1)):
        own, rival = f.object_mask(k), f.object_mask(other)
        iou = mask_iou(masks, own[None])[:, 0]
        leak = (masks & rival).reshape(len(masks), -1).sum(axis=1) / area
        assert np.any((iou >= 0.5) & (leak < 0.1)), f"box {k} not separated from box {other}"


def test_plane_is_not_proposed(hard_scenes, hard_results):
    for f, props in zip(hard_scenes, hard_results):
        ground = f.labels == 0
        for p in props:
            assert (p.mask & ground).sum() / p.area < 0.5


def test_empty_table_gives_nothing(segmenter):
    f = render([], seed=3, elevation_deg=50.0, noise_mm=2.0, edge_artifacts=True)
    assert segmenter.propose(f.rgb, f.depth, f.K) == []


def test_support_plane_matches_the_ground(hard_scenes):
    cfg = RGBDSegmenterConfig()
    for f in hard_scenes:
        valid = f.depth > 0
        plane, mask = fit_support_plane(_point_map(f.depth, f.K), valid, cfg)
        assert plane is not None
        assert abs(plane.normal @ f.ground_normal_cam) > np.cos(np.deg2rad(1.0))
        ground = (f.labels == 0) & valid
        assert (mask & ground).sum() / ground.sum() > 0.95  # ground pixels found
        assert (mask & ~ground).sum() / mask.sum() < 0.02  # few object pixels taken


TABLE_HEIGHT = 250.0


def _table_scene(seed: int):
    """Objects on a table top, the floor around it: two parallel supports."""
    rng = np.random.default_rng(seed)
    t = TABLE_HEIGHT
    objects = [
        Box((0.0, 0.0), (420.0, 320.0, t), 0.0, (120, 120, 130)),
        Box((-80.0, 30.0), (70.0, 50.0, 110.0), float(rng.uniform(0, 90)), (220, 40, 40), base_z=t),
        Cylinder((60.0, -40.0), 35.0, 100.0, (40, 90, 220), base_z=t),
        Box((90.0, 80.0), (60.0, 60.0, 60.0), float(rng.uniform(0, 90)), (40, 180, 70), base_z=t),
    ]
    return render(objects, seed, elevation_deg=float(rng.uniform(35, 55)), azimuth_deg=float(rng.uniform(0, 360)),
                  distance=1000.0, noise_mm=2.0, edge_artifacts=True, target_z=t)


@pytest.mark.parametrize("seed", range(4))
def test_objects_on_a_table_above_the_floor(segmenter, seed):
    f = _table_scene(seed)
    masks = _masks(segmenter.propose(f.rgb, f.depth, f.K))
    for k in (2, 3, 4):
        assert mask_iou(masks, f.object_mask(k)[None]).max() >= 0.5, f"object {k} missed"


@pytest.mark.parametrize("seed", range(2))
def test_parallel_support_is_the_table_top(seed):
    f = _table_scene(seed)
    cfg = RGBDSegmenterConfig()
    pts, valid = _point_map(f.depth, f.K), f.depth > 0
    dominant, taken = fit_support_plane(pts, valid, cfg)
    assert dominant is not None
    more = fit_parallel_supports(pts, valid, dominant, taken, cfg)
    assert len(more) >= 1
    plane, mask = more[0]
    assert not (mask & taken).any()
    assert abs(plane.normal @ dominant.normal) > np.cos(np.deg2rad(cfg.support_max_tilt_deg))
    # the two planes are the floor and the table top: TABLE_HEIGHT apart
    assert abs(abs(plane.offset - dominant.offset) - TABLE_HEIGHT) < 10.0
    table = f.labels == 1
    assert (mask & table).sum() / mask.sum() > 0.95


def test_no_plane_removal_without_a_large_plane(segmenter):
    # a close-up of one box's face: no plane fills enough of the view to be a support
    f = render([Box((0.0, 0.0), (120.0, 120.0, 120.0), 0.0, (200, 60, 60))], seed=0,
               elevation_deg=30.0, azimuth_deg=-90.0, distance=750.0)
    cfg = RGBDSegmenterConfig(plane_min_fraction=0.99)
    plane, mask = fit_support_plane(_point_map(f.depth, f.K), f.depth > 0, cfg)
    assert plane is None and not mask.any()


def test_every_proposal_respects_the_area_bounds(hard_scenes, hard_results):
    f = hard_scenes[0]
    h, w = f.depth.shape
    for props in hard_results:
        assert props
        for p in props:
            assert p.mask.shape == (h, w) and p.mask.dtype == np.bool_
            assert 128 <= p.area <= 0.5 * h * w
            assert 0.0 <= p.score <= 1.0
    big = RGBDSegmenter(min_area=3000).propose(f.rgb, f.depth, f.K)
    assert big and all(p.area >= 3000 for p in big)


def test_proposals_come_best_first(hard_results):
    for props in hard_results:
        keys = [(-p.score, -p.area) for p in props]
        assert keys == sorted(keys)


def test_regions_under_min_area_are_dropped(segmenter):
    # a tiny cylinder (about 100 px in the image) next to a normal box
    f = render([Box((60.0, 0.0), (80.0, 80.0, 80.0), 10.0, (40, 90, 220)),
                Cylinder((-120.0, 0.0), 6.0, 12.0, (230, 210, 40))], seed=5, elevation_deg=45.0)
    tiny = f.object_mask(2)
    assert 0 < tiny.sum() < 128
    props = segmenter.propose(f.rgb, f.depth, f.K)
    assert all(p.area >= 128 for p in props)
    masks = _masks(props)
    # no proposal is (mostly) the tiny object
    inside = (masks & tiny).reshape(len(masks), -1).sum(axis=1) / masks.reshape(len(masks), -1).sum(axis=1)
    assert np.all(inside < 0.5)
    assert mask_iou(masks, f.object_mask(1)[None]).max() >= 0.5


def test_deterministic(hard_scenes, hard_results):
    f = hard_scenes[1]
    again = RGBDSegmenter().propose(f.rgb.copy(), f.depth.copy(), f.K.copy())
    first = hard_results[1]
    assert len(again) == len(first)
    for a, b in zip(first, again):
        assert np.array_equal(a.mask, b.mask) and a.score == b.score


def test_depth_dtype_and_layout_do_not_matter(segmenter, hard_scenes, hard_results):
    f = hard_scenes[2]
    bgr = np.ascontiguousarray(f.rgb[..., ::-1])
    props = segmenter.propose(bgr[..., ::-1], f.depth.astype(np.float64), f.K)  # non-contiguous rgb
    assert len(props) == len(hard_results[2])
    assert all(np.array_equal(a.mask, b.mask) for a, b in zip(props, hard_results[2]))


def test_missing_depth_everywhere_gives_nothing(segmenter):
    f = random_scene(0)
    assert segmenter.propose(f.rgb, np.zeros_like(f.depth), f.K) == []
    nan = np.full_like(f.depth, np.nan)
    assert segmenter.propose(f.rgb, nan, f.K) == []


def test_a_depth_only_scale_separates_free_standing_objects():
    f = random_scene(2, n_objects=3)
    seg = RGBDSegmenter(scales=(SegmentationScale(8.0, 0.02),), merge_max_colour_dist=0.0)
    masks = _masks(seg.propose(f.rgb, f.depth, f.K))
    for k in range(1, 4):
        assert mask_iou(masks, f.object_mask(k)[None]).max() >= 0.5


def test_rejects_bad_inputs(segmenter):
    f = random_scene(0)
    with pytest.raises(ValueError, match=r"\(480, 640, 4\)"):
        segmenter.propose(np.zeros((480, 640, 4), np.uint8), f.depth, f.K)
    with pytest.raises(ValueError, match="uint8"):
        segmenter.propose(f.rgb.astype(np.float32), f.depth, f.K)
    with pytest.raises(ValueError, match=r"\(480, 640, 3\)"):
        segmenter.propose(f.rgb, f.depth[:100], f.K)
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        segmenter.propose(f.rgb, f.depth, f.K[:2])
    with pytest.raises(ValueError, match="fx"):
        segmenter.propose(f.rgb, f.depth, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="unknown"):
        RGBDSegmenter(min_aera=5)
    with pytest.raises(ValueError, match="min_area"):
        RGBDSegmenterConfig(min_area=0)
    with pytest.raises(ValueError, match="scales"):
        RGBDSegmenterConfig(scales=())
