"""End to end on a rendered tabletop: two objects, five instances, a distractor."""

import numpy as np
import pytest

from scenes import add_depth_noise

from zeropose.geometry import rotation_angle_deg
from zeropose.pipeline import BackendMismatchError, Estimator, Frame, PipelineConfig, draw_overlay


@pytest.fixture(scope="module")
def estimator():
    return Estimator(PipelineConfig())


def _match(result, truth, sets):
    """For each GT instance, the found instance of the same id closest in position."""
    diam = {ts.object_id: ts.diameter for ts in sets}
    out = []
    for oid, T in truth:
        best = None
        for inst in result.instances:
            if inst.object_id != oid or inst.pose is None:
                continue
            et = float(np.linalg.norm(inst.pose.t - T[:3, 3]))
            if best is None or et < best[0]:
                best = (et, rotation_angle_deg(inst.pose.R, T[:3, :3]), inst)
        out.append((oid, T, best, diam[oid]))
    return out


def _mssd(T_est, T_gt, pts):
    a = pts @ T_est[:3, :3].T + T_est[:3, 3]
    b = pts @ T_gt[:3, :3].T + T_gt[:3, 3]
    return float(np.linalg.norm(a - b, axis=1).max())


def test_every_instance_found_with_exact_depth(world, estimator):
    sets, scene, truth, K = world
    result = estimator.estimate(Frame.create(scene.rgb, scene.depth, K, 1.0), sets)
    for oid, T, best, _ in _match(result, truth, sets):
        assert best is not None, f"instance of {oid} at {T[:3, 3].round()} not found"
        et, er, _ = best
        assert et < 5.0 and er < 5.0, f"{oid} at {T[:3, 3].round()}: {et:.1f} mm, {er:.1f} deg"
    found = {(i.object_id) for i in result.instances}
    assert found == {"A", "B"}
    assert len(result.instances) == len(truth), [(i.object_id, i.bbox, round(i.score, 3)) for i in result.instances]
    t = result.timings
    assert t.total >= t.discovery + t.orientation + t.registration - 1e-6 > 0


def test_noisy_depth_within_bop_mssd_bound(world, estimator):
    sets, scene, truth, K = world
    depth = add_depth_noise(scene.depth, np.random.default_rng(0))
    result = estimator.estimate(Frame.create(scene.rgb, depth, K, 1.0), sets)
    pts = {ts.object_id: ts.model_points.astype(np.float64) for ts in sets}
    for oid, T, best, d in _match(result, truth, sets):
        assert best is not None, f"instance of {oid} not found"
        err = _mssd(best[2].pose.cam_from_model, T, pts[oid])
        assert err < 0.1 * d, f"{oid}: MSSD {err:.1f} mm > 0.1 x {d:.0f}"


def test_result_types_and_overlay(world, estimator):
    sets, scene, truth, K = world
    frame = Frame.create(scene.rgb, scene.depth, K, 1.0, object_ids=["B"])
    result = estimator.estimate(frame, sets)
    assert result.instances and all(i.object_id == "B" for i in result.instances)
    inst = result.instances[0]
    assert inst.mask.shape == (480, 640) and inst.mask.dtype == bool
    assert 0 <= inst.score <= 1 and 0 <= inst.pose.depth_fit <= 1 and inst.pose.chamfer_mm >= 0
    rle = inst.rle()
    assert rle["size"] == [480, 640] and isinstance(rle["counts"], str)
    overlay = draw_overlay(frame, result, sets)
    assert overlay.shape == (480, 640, 3) and (overlay != frame.rgb).any()
    # a name replaces the id in the labels and changes nothing else: the pixels that differ lie in
    # the label rows (a band above or at the top of each instance's box)
    named = draw_overlay(frame, result, sets, names={"B": "bracket"})
    ys = np.nonzero((named != overlay).any(axis=2))[0]
    assert len(ys) and all(any(i.bbox[1] - 20 <= y <= i.bbox[1] + 20 for i in result.instances) for y in ys)
    with pytest.raises(AttributeError):
        inst.score = 0.0  # frozen


def test_gt_masks_bypass_discovery(world, estimator):
    sets, scene, truth, K = world
    masks = [(oid, scene.instance == i + 1) for i, (oid, _) in enumerate(truth)]
    result = estimator.estimate(Frame.create(scene.rgb, scene.depth, K, 1.0), sets, masks=masks)
    assert len(result.instances) == len(truth)


def test_unknown_object_and_backend_mismatch(world):
    sets, scene, truth, K = world
    est = Estimator(PipelineConfig())
    with pytest.raises(ValueError, match="no templates"):
        est.estimate(Frame.create(scene.rgb, scene.depth, K, 1.0, object_ids=["nope"]), sets)

    class OtherVisual:
        name, version, crop_size = "other", "9", 224

        def embed(self, crops, masks):  # pragma: no cover - never reached
            raise AssertionError

    with pytest.raises(BackendMismatchError, match="other"):
        Estimator(PipelineConfig(), visual=OtherVisual()).estimate(Frame.create(scene.rgb, scene.depth, K, 1.0), sets)


def test_deterministic(world, estimator):
    sets, scene, truth, K = world
    frame = Frame.create(scene.rgb, scene.depth, K, 1.0)
    a, b = estimator.estimate(frame, sets), estimator.estimate(frame, sets)
    assert [i.object_id for i in a.instances] == [i.object_id for i in b.instances]
    for x, y in zip(a.instances, b.instances):
        assert np.array_equal(x.pose.cam_from_model, y.pose.cam_from_model)


def test_slivers_are_too_small_to_be_instances(world):
    from zeropose.pipeline.estimator import _max_visibility

    sets, scene, truth, K = world
    frame = Frame.create(scene.rgb, scene.depth, K, 1.0)
    whole = scene.instance == 1
    ys, xs = np.nonzero(whole)
    sliver = np.zeros_like(whole)
    sliver[ys[0], xs[0] : xs[0] + 8] = True  # an 8 px strip of the same instance
    sliver &= whole
    cfg = PipelineConfig()
    assert _max_visibility(whole, frame, sets) >= cfg.min_visibility * 5
    assert 0 < _max_visibility(sliver, frame, sets) < cfg.min_visibility
    no_depth = Frame.create(scene.rgb, np.where(whole, 0.0, scene.depth).astype(np.float32), K, 1.0)
    assert _max_visibility(whole, no_depth, sets) == 0.0


class _Proposals:
    """Proposal backend returning fixed masks (to watch what reaches the visual backend)."""

    name, version = "fixed", "1"

    def __init__(self, masks):
        self.masks = masks

    def propose(self, rgb, depth_mm, K):
        from zeropose.discovery.base import Proposal

        return [Proposal(m) for m in self.masks]


def test_slivers_never_reach_embedding_or_registration(world):
    from zeropose.visual import create_visual_backend

    sets, scene, truth, K = world
    whole = scene.instance == 1
    ys, xs = np.nonzero(whole)
    sliver = np.zeros_like(whole)
    sliver[ys[0] : ys[0] + 2, xs[0] : xs[0] + 6] = True
    sliver &= whole
    visual = create_visual_backend("handcrafted")
    seen = []

    class Watch:
        name, version, crop_size = visual.name, visual.version, visual.crop_size

        def embed(self, crops, masks):
            seen.append(len(crops))
            return visual.embed(crops, masks)

    est = Estimator(PipelineConfig(), visual=Watch(), proposals=_Proposals([whole, sliver]))
    result = est.estimate(Frame.create(scene.rgb, scene.depth, K, 1.0), sets)
    assert seen == [1]  # the sliver was not embedded
    assert [i.object_id for i in result.instances] == [truth[0][0]]
    off = Estimator(PipelineConfig(min_visibility=0.0), visual=Watch(), proposals=_Proposals([whole, sliver]))
    seen.clear()
    off.estimate(Frame.create(scene.rgb, scene.depth, K, 1.0), sets)
    assert seen == [2]


def test_estimator_caches_do_not_keep_template_sets_alive(world):
    import gc
    import weakref

    from zeropose.onboarding import template_set_from_bytes, template_set_to_bytes

    sets, scene, truth, K = world
    copy = template_set_from_bytes(template_set_to_bytes(sets[0]))  # a set only this test holds
    est = Estimator(PipelineConfig(viewpoint_filtering=False))  # fills both caches
    result = est.estimate(Frame.create(scene.rgb, scene.depth, K, 1.0), [copy])
    assert result.instances and len(est._patch_cache) == len(est._full_cache) == len(est._width_cache) == 1
    ref = weakref.ref(copy)
    del copy
    gc.collect()
    assert ref() is None  # evicted by its owner (e.g. the service's LRU): gone, with its cache entries
    assert len(est._patch_cache) == 0 and len(est._full_cache) == 0 and len(est._width_cache) == 0


@pytest.fixture(scope="module")
def grey_sets():
    """Objects A and B onboarded from their CAD with the colours removed (the scene keeps them)."""
    from scenes import object_a, object_b

    from zeropose.mesh import load_mesh
    from zeropose.onboarding import OnboardingConfig, onboard
    from zeropose.render import Renderer

    ren = Renderer()
    try:
        return [onboard(load_mesh(m.export(file_type="ply"), units="mm", file_type="ply").without_colour(),
                        OnboardingConfig(num_templates=42), object_id=oid, renderer=ren)
                for oid, m in (("A", object_a()), ("B", object_b()))]
    finally:
        ren.close()


def _correct(result, truth, sets) -> int:
    return sum(1 for _, _, best, _ in _match(result, truth, sets) if best is not None and best[0] < 5.0 and best[1] < 5.0)


def test_grey_cad_is_compared_without_colour(world, grey_sets):
    """Grey CAD of coloured parts: comparing without colour ("ignore", the default) finds every
    instance with its id and pose; comparing the grey ("match") finds fewer."""
    _, scene, truth, K = world
    assert not any(ts.has_colors for ts in grey_sets)
    frame = Frame.create(scene.rgb, scene.depth, K, 1.0)
    ignore = Estimator(PipelineConfig()).estimate(frame, grey_sets)
    match = Estimator(PipelineConfig(grey_cad_colour="match")).estimate(frame, grey_sets)
    assert _correct(ignore, truth, grey_sets) == len(truth), [(i.object_id, i.bbox) for i in ignore.instances]
    assert _correct(match, truth, grey_sets) < len(truth)


def test_coloured_cad_is_compared_with_colour(world, estimator):
    """The setting changes nothing for objects whose CAD has colour."""
    sets, scene, truth, K = world
    assert all(ts.has_colors for ts in sets)
    frame = Frame.create(scene.rgb, scene.depth, K, 1.0)
    a = estimator.estimate(frame, sets)
    b = Estimator(PipelineConfig(grey_cad_colour="match")).estimate(frame, sets)
    assert [(i.object_id, i.score, i.bbox) for i in a.instances] == [(i.object_id, i.score, i.bbox) for i in b.instances]
    with pytest.raises(ValueError, match="grey_cad_colour"):
        PipelineConfig(grey_cad_colour="maybe")


def test_min_depth_fit_drops_the_poses_that_fit_worse(world, estimator):
    sets, scene, truth, K = world
    depth = add_depth_noise(scene.depth, np.random.default_rng(1))
    frame = Frame.create(scene.rgb, depth, K, 1.0)
    every = estimator.estimate(frame, sets)
    fits = sorted(i.pose.depth_fit for i in every.instances if i.pose is not None)
    cut = fits[len(fits) // 2]  # the median: some poses fall under it
    kept = estimator.estimate(frame, sets, {"min_depth_fit": cut})
    assert kept.instances and all(i.pose.depth_fit >= cut for i in kept.instances)
    assert {(i.object_id, i.bbox) for i in kept.instances} == {
        (i.object_id, i.bbox) for i in every.instances if i.pose is not None and i.pose.depth_fit >= cut}
    with pytest.raises(ValueError, match="min_depth_fit"):
        PipelineConfig(min_depth_fit=1.5)


def test_every_instance_meets_the_quality_floor(world, estimator):
    sets, scene, truth, K = world
    frame = Frame.create(scene.rgb, add_depth_noise(scene.depth, np.random.default_rng(1)), K, 1.0)
    floor = PipelineConfig().min_quality
    every = estimator.estimate(frame, sets)
    assert every.instances and all(i.pose is not None and i.pose.quality >= floor for i in every.instances)
    qualities = sorted(i.pose.quality for i in every.instances)
    cut = qualities[len(qualities) // 2]  # the median: some instances fall under it
    strict = estimator.estimate(frame, sets, {"min_quality": cut})
    assert 0 < len(strict.instances) < len(every.instances)
    assert all(i.pose.quality >= cut for i in strict.instances)


def test_width_gate_keeps_a_wide_patch_from_a_slim_object(world):
    """A flat 100 x 100 mm patch fits the diameter of A and B (~108 mm, +25 %) but is wider
    than either seen from any side (~73 mm, +25 %): with the width gate it gets no id."""
    sets, _, _, K = world
    H, W = 480, 640
    depth = np.full((H, W), 600.0, np.float32)
    rgb = np.random.default_rng(0).integers(0, 255, size=(H, W, 3), dtype=np.uint8)
    side = int(round(100.0 * K[0, 0] / 600.0))
    mask = np.zeros((H, W), bool)
    mask[240 - side // 2 : 240 - side // 2 + side, 320 - side // 2 : 320 - side // 2 + side] = True
    frame = Frame.create(rgb, depth, K, 1.0)
    let_through = dict(score_threshold=-1.0, colour_free_threshold=-1.0, id_ranking="raw", min_visibility=0.0)
    found = {}
    for gate in (False, True):
        cfg = PipelineConfig(gate_width=gate, **let_through)
        est = Estimator(cfg, proposals=_Proposals([mask]))
        cands, _, _ = est._discover(frame, sets, cfg, {})
        found[gate] = [sets[c.object_pos].object_id for c in cands]
    assert found[False] != [] and found[True] == []


def test_a_close_runner_up_id_is_registered_and_the_id_that_fits_is_kept(world):
    """Every crop's image vector is the *other* object's first template's (its patches are its
    own), so association alone gives instance A the other id; with a runner-up id kept
    (``id_alternatives``), both are registered and the one whose pose fits wins: A, at its
    true pose."""
    from zeropose.visual import create_visual_backend
    from zeropose.visual.base import VisualEmbeddings

    sets, scene, truth, K = world
    oid, T = truth[0]
    whole = scene.instance == 1  # that instance
    other = next(ts for ts in sets if ts.object_id != oid)
    visual = create_visual_backend("handcrafted")

    class LooksLikeTheOther:
        name, version, crop_size = visual.name, visual.version, visual.crop_size

        def embed(self, crops, masks):
            own = visual.embed(crops, masks)
            return VisualEmbeddings(np.repeat(other.image_emb[:1], len(crops), 0), own.patches, own.patch_valid)

    frame = Frame.create(scene.rgb, scene.depth, K, 1.0)
    found = {}
    for alternatives in (0, 1):
        cfg = PipelineConfig(id_alternatives=alternatives, id_margin=1.0, score_threshold=-1.0)
        est = Estimator(cfg, visual=LooksLikeTheOther(), proposals=_Proposals([whole]))
        found[alternatives] = est.estimate(frame, sets).instances
    assert all(i.object_id != oid for i in found[0])
    assert [i.object_id for i in found[1]] == [oid]
    pose = found[1][0].pose
    assert np.linalg.norm(pose.t - T[:3, 3]) < 5.0 and rotation_angle_deg(pose.R, T[:3, :3]) < 5.0


def test_an_instance_that_explains_part_of_its_mask_releases_what_it_suppressed(world):
    """A proposal spans an A and a B instance and looks exactly like B (its image vector is B's
    first template's); the single-instance proposals look less sure (every template cosine
    x 0.78, same ranking). The spanning one ranks first, suppresses both (NMS, parts) and is
    registered as B, explaining only B's part of its mask. Without release A is lost; with
    ``release_coverage`` above that coverage A's proposal is registered too (B's lies inside
    the posed B: it is not): A at its true pose, B once. (No 3D gate: these two instances lie
    further apart than B's diameter, which the gate would refuse on its own.)"""
    from zeropose.visual import create_visual_backend
    from zeropose.visual.base import VisualEmbeddings

    sets, scene, truth, K = world
    a_mask, b_mask = scene.instance == 5, scene.instance == 3  # A at (150, 60), B at (120, -90)
    T_a = truth[4][1]
    b_set = next(ts for ts in sets if ts.object_id == "B")
    span = np.concatenate([ts.image_emb for ts in sets]).astype(np.float64)
    visual = create_visual_backend("handcrafted")
    rng = np.random.default_rng(0)

    def less_sure(v, c=0.78):
        """v (C,) unit -> a unit vector whose cosine with every template is c x v's."""
        q, _ = np.linalg.qr(np.concatenate([span, v[None]]).T)
        u = rng.standard_normal(len(v))
        u -= q @ (q.T @ u)
        return (c * v + np.sqrt(1 - c * c) * u / np.linalg.norm(u)).astype(np.float32)

    class SpanLooksLikeB:
        name, version, crop_size = visual.name, visual.version, visual.crop_size

        def embed(self, crops, masks):  # crops in proposal order: the spanning one first
            own = visual.embed(crops, masks)
            image = np.stack([b_set.image_emb[0]] + [less_sure(v.astype(np.float64)) for v in own.image[1:]])
            return VisualEmbeddings(image, own.patches, own.patch_valid)

    class Counted(Estimator):
        registered: list

        def _register(self, frame, c, *args, **kwargs):
            self.registered.append(c.proposal_index)
            return super()._register(frame, c, *args, **kwargs)

    frame = Frame.create(scene.rgb, scene.depth, K, 1.0)
    on = PipelineConfig().release_coverage  # the default
    found, registered = {}, {}
    for release in (0.0, on):
        est = Counted(PipelineConfig(release_coverage=release, gate_3d=False), visual=SpanLooksLikeB(),
                      proposals=_Proposals([a_mask | b_mask, b_mask, a_mask]))
        est.registered = []
        found[release] = est.estimate(frame, sets).instances
        registered[release] = sorted(set(est.registered))
    # B's own proposal lies inside the posed B silhouette: a part of the object found, not released
    assert registered == {0.0: [0], on: [0, 2]}
    assert [(i.object_id, int(i.mask.sum())) for i in found[0.0]] == [("B", int((a_mask | b_mask).sum()))]
    assert found[0.0][0].pose.mask_coverage < on
    assert sorted(i.object_id for i in found[on]) == ["A", "B"]
    pose = next(i for i in found[on] if i.object_id == "A").pose
    assert np.linalg.norm(pose.t - T_a[:3, 3]) < 5.0 and rotation_angle_deg(pose.R, T_a[:3, :3]) < 5.0


def _rank_worst_ten_first(monkeypatch) -> None:
    """Turn the estimator's patch-score ranking around: the ten templates it scores worst (views
    from the far side) come first, so the first search ends on a wrong view."""
    import zeropose.pipeline.estimator as estimator_module

    true_top_k = estimator_module.top_k

    def worst_first(scores, k):
        order = true_top_k(scores, k)
        return np.concatenate([order[-10:], order[:-10]])

    monkeypatch.setattr(estimator_module, "top_k", worst_first)


def test_a_pose_that_explains_the_depth_poorly_is_searched_again_wider(world, monkeypatch):
    """The patch-score ranking is turned around: the templates the estimator searches first are
    the ten it scores worst (views from the far side). The first search ends on a pose whose
    model is not where the depth is. With ``retry_fit`` the next ``retry_templates`` templates
    (the truly best-ranked among them) are searched and their verified pose wins: the instance
    at its true pose. Off, with the poor pose's fit under ``retry_min_fit`` (no object there to
    find a better view of), or with its outline not matching the mask (``retry_outline``), the
    poor pose stays."""
    sets, scene, truth, K = world
    oid, T = truth[0]
    _rank_worst_ten_first(monkeypatch)
    frame = Frame.create(scene.rgb, scene.depth, K, 1.0)

    def pose(**options):
        cfg = PipelineConfig(max_candidates=10, min_quality=0.0, **options)
        est = Estimator(cfg, proposals=_Proposals([scene.instance == 1]))
        found = [i for i in est.estimate(frame, sets).instances if i.object_id == oid]
        return found[0].pose

    default = PipelineConfig()
    off = pose(retry_fit=0.0)
    # a far-side pose of this scene misses the mask's outline as well: the outline gate is off
    # here and tested on its own below
    on = pose(retry_outline=0.0)
    assert default.retry_min_fit <= off.depth_fit < default.retry_fit
    assert on.depth_fit >= default.retry_fit
    assert np.linalg.norm(on.t - T[:3, 3]) < 5.0 and rotation_angle_deg(on.R, T[:3, :3]) < 5.0
    for options in ({"retry_min_fit": off.depth_fit + 1e-3, "retry_outline": 0.0},
                    {"retry_outline": min(off.silhouette_fit, off.mask_coverage) + 1e-3}):
        assert np.array_equal(pose(**options).cam_from_model, off.cam_from_model)


def test_the_wider_search_runs_in_the_workers_with_the_in_process_bits(world, monkeypatch):
    """The same worst-first ranking with two proposals, so the candidates go to worker processes:
    the first search ends on a wrong view and its retry (a second task, sent while the stream
    keeps its window full) finds the true pose, as in-process, to the bit."""
    from zeropose.pipeline.workers import WorkerPool

    sets, scene, truth, K = world
    oid, T = truth[0]
    _rank_worst_ten_first(monkeypatch)
    frame = Frame.create(scene.rgb, scene.depth, K, 1.0)
    cfg = PipelineConfig(max_candidates=10, min_quality=0.0, retry_outline=0.0)
    masks = [scene.instance == 1, scene.instance == 2]

    def found(workers):
        return Estimator(cfg, proposals=_Proposals(masks), workers=workers).estimate(frame, sets).instances

    here = found(None)
    with WorkerPool(2) as pool:
        there = found(pool)
    assert [(i.object_id, i.score, i.pose.cam_from_model.tobytes()) for i in here] == \
        [(i.object_id, i.score, i.pose.cam_from_model.tobytes()) for i in there]
    pose = next(i for i in there if i.object_id == oid and np.array_equal(i.mask, masks[0])).pose
    assert pose.depth_fit >= PipelineConfig().retry_fit  # the retry's pose, not the wrong view
    assert np.linalg.norm(pose.t - T[:3, 3]) < 5.0 and rotation_angle_deg(pose.R, T[:3, :3]) < 5.0
