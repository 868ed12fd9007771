"""Importing pyrender headless, without multisampling.

``PYOPENGL_PLATFORM`` must be set before PyOpenGL is imported: ``osmesa`` (CPU, exact depth;
apt ``libosmesa6``) is the default here; set ``egl`` for a GPU. pyrender's main framebuffer
is 4x multisampled, which blends depth across object edges on some drivers (EGL); depth must
be exact for lifting templates to points, so multisampled storage is forced to 0 samples.
"""

from __future__ import annotations

import os

_patched = False


def import_pyrender():
    """Return the ``pyrender`` module, configured for headless, single-sample rendering."""
    global _patched
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    try:
        import pyrender
        import pyrender.renderer as _r
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "rendering needs pyrender: pip install pyrender-maintained==1.0.1 PyOpenGL==3.1.10 "
            "(and apt libosmesa6 for PYOPENGL_PLATFORM=osmesa)"
        ) from exc
    if not _patched:
        original = _r.glRenderbufferStorageMultisample

        def single_sample(target, samples, internalformat, width, height):
            return original(target, 0, internalformat, width, height)

        _r.glRenderbufferStorageMultisample = single_sample
        _patched = True
    return pyrender
