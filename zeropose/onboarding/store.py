"""npz blobs of template sets: schema-versioned, deterministic bytes, atomic writes.

One blob per object. ``template_set_to_bytes`` is deterministic for equal inputs (fixed zip
timestamps, sorted members), and ``template_set_from_bytes(template_set_to_bytes(x))``
equals ``x`` exactly. ``save_template_set`` writes a temp file in the target folder, fsyncs
it and renames it over the target, so a reader never sees a half-written blob.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np

from zeropose.onboarding.template_set import SCHEMA_VERSION, TemplateSet
from zeropose.registration.embedding import ARRAY_KEYS as GEO_KEYS
from zeropose.registration.embedding import GeometricEmbedding


class TemplateStoreError(ValueError):
    """A blob that is not a readable template set of a supported schema."""


_ARRAY_FIELDS = ("cam_from_model", "K", "crops_rgb", "crops_mask", "mask_area", "image_emb", "patch_emb", "patch_valid", "model_points", "model_colors")
_INFO_ARRAYS = ("center", "min", "size")


def _info_to_json(info) -> dict:
    out = {
        "diameter": float(info.diameter),
        "radius": float(info.radius),
        "center": np.asarray(info.center, dtype=np.float64).tolist(),
        "min": np.asarray(info.min, dtype=np.float64).tolist(),
        "size": np.asarray(info.size, dtype=np.float64).tolist(),
        "symmetries_discrete": [np.asarray(s, dtype=np.float64).reshape(-1).tolist() for s in info.symmetries_discrete],
        "symmetries_continuous": [
            {k: (np.asarray(v, dtype=np.float64).tolist() if not isinstance(v, (int, float)) else v) for k, v in s.items()}
            for s in info.symmetries_continuous
        ],
    }
    return out


def _info_from_json(d: dict):
    from zeropose.mesh import ModelInfo

    return ModelInfo(
        diameter=float(d["diameter"]),
        radius=float(d["radius"]),
        center=np.asarray(d["center"], dtype=np.float64),
        min=np.asarray(d["min"], dtype=np.float64),
        size=np.asarray(d["size"], dtype=np.float64),
        symmetries_discrete=tuple(np.asarray(s, dtype=np.float64).reshape(4, 4) for s in d["symmetries_discrete"]),
        symmetries_continuous=tuple(
            {k: (np.asarray(v, dtype=np.float64) if isinstance(v, list) else v) for k, v in s.items()}
            for s in d["symmetries_continuous"]
        ),
    )


def template_set_to_arrays(ts: TemplateSet) -> dict[str, np.ndarray]:
    """Flatten a template set into named arrays (geometric embeddings concatenated + offsets)."""
    out: dict[str, np.ndarray] = {k: np.ascontiguousarray(getattr(ts, k)) for k in _ARRAY_FIELDS}
    geo = [g.to_arrays() for g in ts.geometric]
    for key in GEO_KEYS:
        parts = [g[key] for g in geo]
        if key == "meta":
            out[f"geo_{key}"] = np.stack(parts).astype(np.float32) if parts else np.zeros((0, 3), np.float32)
            continue
        lengths = np.array([len(p) for p in parts], dtype=np.int64)
        out[f"geo_{key}_offsets"] = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        out[f"geo_{key}"] = np.concatenate(parts).astype(np.float32) if parts else np.zeros((0,), np.float32)
    header = {
        "schema_version": ts.schema_version,
        "object_id": ts.object_id,
        "render_size": int(ts.render_size),
        "visual_backend": ts.visual_backend,
        "visual_version": ts.visual_version,
        "info": _info_to_json(ts.info),
        "meta": ts.meta,
    }
    out["header"] = np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    return out


def template_set_from_arrays(arrays: dict[str, np.ndarray]) -> TemplateSet:
    """Inverse of :func:`template_set_to_arrays`."""
    if "header" not in arrays:
        raise TemplateStoreError("not a template set blob: no header")
    header = json.loads(bytes(arrays["header"]).decode("utf-8"))
    version = header.get("schema_version")
    if version != SCHEMA_VERSION:
        raise TemplateStoreError(f"template set schema version {version} is not supported (this build reads {SCHEMA_VERSION}); re-onboard the object")
    R = len(arrays["cam_from_model"])
    geometric = []
    for i in range(R):
        d = {}
        for key in GEO_KEYS:
            if key == "meta":
                d[key] = arrays["geo_meta"][i]
            else:
                off = arrays[f"geo_{key}_offsets"]
                d[key] = arrays[f"geo_{key}"][off[i] : off[i + 1]]
        geometric.append(GeometricEmbedding.from_arrays(d))
    return TemplateSet(
        object_id=header["object_id"],
        info=_info_from_json(header["info"]),
        render_size=int(header["render_size"]),
        visual_backend=header["visual_backend"],
        visual_version=header["visual_version"],
        meta=header["meta"],
        geometric=tuple(geometric),
        schema_version=version,
        **{k: arrays[k] for k in _ARRAY_FIELDS},
    )


def template_set_to_bytes(ts: TemplateSet) -> bytes:
    """Deterministic compressed npz bytes of a template set."""
    arrays = template_set_to_arrays(ts)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asanyarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue())
    return buf.getvalue()


def template_set_from_bytes(data: bytes) -> TemplateSet:
    """Read a template set from npz bytes; raises :class:`TemplateStoreError` on a bad blob."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise TemplateStoreError(f"unreadable template set blob: {exc}") from None
    try:
        return template_set_from_arrays(arrays)
    except TemplateStoreError:
        raise
    except (KeyError, ValueError, IndexError) as exc:
        raise TemplateStoreError(f"incomplete template set blob: {exc}") from None


def atomic_write_bytes(
    path: str | os.PathLike,
    data: bytes,
    *,
    tmp_prefix: str | None = None,
    before_write: Callable[[BinaryIO, bytes], None] | None = None,
) -> None:
    """Write ``data`` to ``path`` via a temp file in the same folder + fsync + rename.

    ``tmp_prefix``: name prefix of the temp file (default ``.<name>.``), so that a caller can
    find leftovers of a crash. ``before_write(file, data)``: called on the open temp file just
    before the bytes go in (a test hook: a fault injector writes part of them and dies there).
    The temp file is removed on any error; the folder is fsynced after the rename.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    prefix = tmp_prefix if tmp_prefix is not None else f".{path.name}."
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            if before_write is not None:
                before_write(f, data)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def save_template_set(ts: TemplateSet, path: str | os.PathLike) -> None:
    """Atomically write ``ts`` as an npz blob at ``path``."""
    atomic_write_bytes(path, template_set_to_bytes(ts))


def load_template_set(path: str | os.PathLike) -> TemplateSet:
    """Read a template set blob written by :func:`save_template_set`."""
    return template_set_from_bytes(Path(path).read_bytes())
