"""Template caching of onboarded models: the cache key of a mesh file (its bytes' sha256 plus
a hash of everything that shapes the templates) and onboarding every target model, loading
the npz template set from the cache when present and saving it there otherwise."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import Any


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def template_cache_key(mesh_file: str | Path, onboarding_config: Any, visual_name: str, visual_version: str,
                       grey: bool = False) -> str:
    """``<mesh sha256[:16]>-<config sha256[:12]>``: the file bytes and everything that shapes
    the templates (onboarding config incl. geometry, visual backend + version, schema, and
    ``grey``: the model onboarded with its colours removed)."""
    from zeropose.onboarding import SCHEMA_VERSION

    what = {"config": onboarding_config.to_dict(), "visual": [visual_name, str(visual_version)], "schema": SCHEMA_VERSION}
    if grey:  # only then, so that the keys of existing caches stay valid
        what["grey"] = True
    blob = json.dumps(what, sort_keys=True, default=str)
    return f"{_file_sha256(Path(mesh_file))[:16]}-{hashlib.sha256(blob.encode()).hexdigest()[:12]}"


def onboard_all(models: dict, mesh_files: dict, onb_cfg, cache_dir: Path | None, renderer, visual,
                grey: bool = False) -> tuple[dict, float, int]:
    """Template sets of every model ({obj_id: CadModel}), from the cache or onboarded (and
    cached); ``grey``: onboard each model with its colours removed. Returns (sets, seconds,
    cache hits)."""
    from zeropose.onboarding import TemplateStoreError, load_template_set, onboard, save_template_set

    t0 = time.perf_counter()
    sets, hits = {}, 0
    for obj, model in models.items():
        path = None
        if cache_dir is not None:
            key = template_cache_key(mesh_files[obj], onb_cfg, visual.name, visual.version, grey)
            path = cache_dir / f"obj_{obj:06d}_{key}.npz"
            if path.is_file():
                try:
                    sets[obj] = load_template_set(path)
                    hits += 1
                    continue
                except TemplateStoreError:
                    pass
        ts = onboard(model.without_colour() if grey else model, onb_cfg, object_id=str(obj), visual=visual, renderer=renderer)
        if path is not None:
            save_template_set(ts, path)
        sets[obj] = ts
    return sets, time.perf_counter() - t0, hits
