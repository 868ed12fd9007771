import numpy as np
import pytest

from zeropose.pipeline import Frame, FrameError

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])


def _frame(**kw):
    args = dict(rgb=np.zeros((480, 640, 3), np.uint8), depth=np.full((480, 640), 800, np.uint16), K=K, depth_scale=1.0)
    args.update(kw)
    return Frame.create(**args)


def test_valid_frame_converts_depth_to_mm():
    f = _frame(depth=np.full((480, 640), 8000, np.uint16), depth_scale=0.1)
    assert f.depth_mm.dtype == np.float32 and np.allclose(f.depth_mm, 800.0)
    assert f.intrinsics.fx == 600.0


@pytest.mark.parametrize(
    "kw,field",
    [
        (dict(rgb=np.zeros((480, 640, 2), np.uint8)), "rgb"),
        (dict(rgb=np.zeros((480, 640, 3), np.float32)), "rgb"),
        (dict(depth=np.zeros((480, 641), np.uint16)), "depth"),
        (dict(depth=np.zeros((480, 640), np.uint16)), "depth"),
        (dict(depth=np.full((480, 640), 0.8, np.float32)), "depth_scale"),  # metres given as mm
        (dict(depth_scale=0.0), "depth_scale"),
        (dict(depth_scale=float("nan")), "depth_scale"),
        (dict(K=np.array([[0.0, 0, 320], [0, 600, 240], [0, 0, 1]])), "K"),
        (dict(K=np.array([[600.0, 0, 320], [0, np.inf, 240], [0, 0, 1]])), "K"),
        (dict(K=np.array([[600.0, 0, 3200], [0, 600, 240], [0, 0, 1]])), "K"),
        (dict(K=np.array([[1.0, 0, 320], [0, 1.0, 240], [0, 0, 1]])), "K"),
        (dict(K=np.zeros(5)), "K"),
    ],
)
def test_bad_frames_name_the_field(kw, field):
    with pytest.raises(FrameError) as info:
        _frame(**kw)
    assert info.value.field == field


def test_nan_depth_is_missing_not_error():
    d = np.full((480, 640), 800.0, np.float32)
    d[:10] = np.nan
    f = _frame(depth=d)
    assert (f.depth_mm[:10] == 0).all() and np.isfinite(f.depth_mm).all()
