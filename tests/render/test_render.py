import numpy as np
import pytest
import trimesh

from zeropose.geometry import apply_transform, invert_transform, make_transform
from zeropose.render import crop_square, template_poses, viewpoint_directions


def _sphere_depth(K, size, center, radius):
    W, H = size
    v, u = np.mgrid[0:H, 0:W]
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((H, W))], -1)
    a = (d * d).sum(-1)
    b = -2 * (d * center).sum(-1)
    c = center @ center - radius**2
    disc = b * b - 4 * a * c
    s = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
    return np.where(disc > 0, s, 0.0), disc


def test_depth_is_exact_on_a_sphere_at_500mm(renderer):
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=50.0)
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    center = np.array([20.0, -10.0, 500.0])
    out = renderer.render(mesh, make_transform(np.eye(3), center), K, (640, 480))
    truth, disc = _sphere_depth(K, (640, 480), center, 50.0)
    interior = disc > 0.3 * disc.max()  # away from the silhouette, where facets dominate
    assert out.mask[interior].all()
    err = np.abs(out.depth[interior] - truth[interior])
    assert err.max() < 0.1, err.max()
    assert out.depth.dtype == np.float32 and not out.mask[0, 0]


def test_rendered_points_land_on_the_mesh_surface(renderer):
    mesh = trimesh.creation.box((80.0, 50.0, 30.0))
    K = np.array([[400.0, 0, 127.5], [0, 400.0, 127.5], [0, 0, 1]])
    poses = template_poses(12, np.zeros(3), 400.0)
    from zeropose.geometry import backproject

    for T, out in zip(poses, renderer.render_views(mesh, poses, K, (256, 256))):
        pts = apply_transform(invert_transform(T), backproject(out.depth, K, out.mask).astype(np.float64))
        # every lifted point lies on the box surface: max |coord / half-extent| == 1
        rel = np.abs(pts) / np.array([40.0, 25.0, 15.0])
        assert np.abs(rel.max(axis=1) - 1.0).max() < 0.01


@pytest.mark.parametrize("count", [6, 12, 42, 162, 642])
def test_viewpoint_counts_and_unit_directions(count):
    d = viewpoint_directions(count)
    assert d.shape == (count, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert len(np.unique(np.round(d, 6), axis=0)) == count
    # spread evenly: the mean direction is ~0
    assert np.linalg.norm(d.mean(axis=0)) < 1e-6


def test_template_poses_look_at_the_centre():
    center = np.array([5.0, -3.0, 12.0])
    poses = template_poses(42, center, 250.0)
    dirs = viewpoint_directions(42)
    for T, d in zip(poses, dirs):
        p = apply_transform(T, center[None])[0]
        assert np.allclose(p, [0, 0, 250.0], atol=1e-9)
        cam_centre = invert_transform(T)[:3, 3]
        assert np.allclose(cam_centre, center + 250.0 * d)


def test_bad_viewpoint_count():
    with pytest.raises(ValueError, match="one of"):
        viewpoint_directions(40)


def test_scene_render_instances_and_occlusion(renderer):
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    front = trimesh.creation.box((60.0, 60.0, 10.0))
    back = trimesh.creation.box((200.0, 200.0, 10.0))
    s = renderer.render_scene([back, front], [make_transform(np.eye(3), [0, 0, 800]), make_transform(np.eye(3), [0, 0, 500])], K, (640, 480))
    assert s.instance[240, 320] == 1 and s.depth[240, 320] == pytest.approx(495.0, abs=0.05)
    assert s.instance[240, 370] == 0 and s.depth[240, 370] == pytest.approx(795.0, abs=0.1)
    assert s.instance[0, 0] == -1 and s.depth[0, 0] == 0


def test_renderer_is_usable_from_several_threads(renderer):
    from concurrent.futures import ThreadPoolExecutor

    mesh = trimesh.creation.box((50.0, 50.0, 50.0))
    K = np.array([[300.0, 0, 63.5], [0, 300.0, 63.5], [0, 0, 1]])
    T = make_transform(np.eye(3), [0, 0, 400])
    with ThreadPoolExecutor(4) as ex:
        outs = list(ex.map(lambda _: renderer.render(mesh, T, K, (128, 128)), range(8)))
    assert all(np.array_equal(o.depth, outs[0].depth) for o in outs)


def test_crop_square_centres_and_resizes(rng):
    rgb = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    mask = np.zeros((480, 640), bool)
    mask[100:200, 300:350] = True  # 100 tall, 50 wide
    c = crop_square(rgb, mask, 224, margin=0.1)
    assert c.rgb.shape == (224, 224, 3) and c.mask.shape == (224, 224)
    ys, xs = np.nonzero(c.mask)
    # long side spans 1 / 1.1 of the crop, centred
    assert (ys.max() - ys.min() + 1) == pytest.approx(224 / 1.1, abs=3)
    assert (xs.min() + xs.max()) / 2 == pytest.approx(111.5, abs=2)
    assert (c.rgb[~c.mask] == 0).all()


@pytest.mark.parametrize("background", [0, 7])
def test_crop_sets_off_mask_pixels_to_the_background(rng, background):
    """Both ways of blanking (a multiply for 0, an index otherwise) keep the resized pixels on
    the mask and put ``background`` everywhere else."""
    import cv2

    rgb = rng.integers(1, 255, (120, 160, 3), dtype=np.uint8)
    mask = np.zeros((120, 160), bool)
    mask[20:90, 40:80] = rng.random((70, 40)) < 0.8
    c = crop_square(rgb, mask, 64, background=background)
    x0, y0, side = (int(v) for v in c.window)
    win = rgb[y0 : y0 + side, x0 : x0 + side]  # inside the image here: no padding
    assert win.shape[:2] == (side, side)
    resized = cv2.resize(win, (64, 64), interpolation=cv2.INTER_AREA if side > 64 else cv2.INTER_LINEAR)
    assert np.array_equal(c.rgb[c.mask], resized[c.mask])
    assert (c.rgb[~c.mask] == background).all() and (~c.mask).any()


def test_crop_near_border_pads():
    rgb = np.full((100, 100, 3), 200, np.uint8)
    mask = np.zeros((100, 100), bool)
    mask[0:30, 0:10] = True
    c = crop_square(rgb, mask, 64)
    import cv2

    inner = cv2.erode(c.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert inner.sum() > 100 and (c.rgb[inner] == 200).all()
    assert c.window[0] < 0  # the window reaches past the border and was padded


def test_crop_rejects_empty_and_bad_shapes():
    with pytest.raises(ValueError, match="empty"):
        crop_square(np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10), bool))
    with pytest.raises(ValueError, match=r"\(10, 10\)"):
        crop_square(np.zeros((10, 10), np.uint8), np.zeros((10, 10), bool))


def test_mask_bounds_match_nonzero(rng):
    from zeropose.render import mask_bounds

    for _ in range(5):
        m = rng.random((48, 64)) < 0.02
        ys, xs = np.nonzero(m)
        assert mask_bounds(m) == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    assert mask_bounds(np.zeros((4, 4), bool)) is None


@pytest.mark.parametrize("seed", range(6))
def test_crop_square_box_is_the_crop_of_the_frame_mask(seed):
    from zeropose.render import crop_square_box, mask_bounds

    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, (90, 120, 3), dtype=np.uint8)
    mask = np.zeros((90, 120), bool)
    y, x = rng.integers(0, 85), rng.integers(0, 115)  # some boxes touch the border: padded windows
    mask[y : y + rng.integers(1, 30), x : x + rng.integers(1, 40)] = True
    mask[rng.integers(0, 90), rng.integers(0, 120)] = True
    x0, y0, x1, y1 = mask_bounds(mask)
    want = crop_square(rgb, mask, 64, margin=0.2)
    got = crop_square_box(rgb, mask[y0:y1, x0:x1], (x0, y0), 64, margin=0.2)
    assert np.array_equal(got.rgb, want.rgb) and np.array_equal(got.mask, want.mask) and got.window == want.window


def test_crop_square_box_refuses_loose_or_misplaced_boxes():
    from zeropose.render import crop_square_box

    rgb = np.zeros((20, 30, 3), np.uint8)
    box = np.zeros((5, 6), bool)
    box[1:4, 1:5] = True  # not tight: an empty first row
    with pytest.raises(ValueError, match="tight"):
        crop_square_box(rgb, box, (2, 2))
    with pytest.raises(ValueError, match="does not fit"):
        crop_square_box(rgb, np.ones((5, 6), bool), (27, 2))
