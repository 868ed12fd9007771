import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("YOLO_OFFLINE", "1")

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
REAL = SHARED / "data" / "real"


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(scope="module")
def renderer():
    """One offscreen renderer (its own GL thread) per test module, closed after it."""
    from zeropose.render import Renderer

    r = Renderer()
    yield r
    r.close()


@pytest.fixture(scope="session")
def real_data() -> Path:
    if not REAL.is_dir():
        pytest.skip(f"shared real data not found at {REAL}")
    return REAL


@pytest.fixture(autouse=True)
def _undo_ultralytics_pil_patch():
    """Test modules that import ultralytics at collection patch PIL.Image.open process-wide."""
    import sys

    if "ultralytics.utils.patches" in sys.modules:
        from zeropose.discovery.fastsam import undo_pil_patch

        undo_pil_patch()
    yield
