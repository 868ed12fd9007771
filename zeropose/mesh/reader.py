"""Read a mesh file (path or bytes) into triangle meshes with scene transforms applied.

trimesh does the parsing (STEP through the installed ``cascadio``). Its log records emitted
while a file is read (e.g. a texture image that is missing) are captured as warnings instead
of being printed with tracebacks.
"""

from __future__ import annotations

import io
import logging
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from zeropose.mesh.errors import EmptyMeshError, MeshError, UnreadableMeshError

_capture = threading.local()
_filter_lock = threading.Lock()
_filter_installed = False


class _CaptureFilter(logging.Filter):
    """Diverts trimesh log records into the active thread's capture list (if any)."""

    def filter(self, record: logging.LogRecord) -> bool:
        sink = getattr(_capture, "records", None)
        if sink is None:
            return True
        if record.levelno >= logging.WARNING or record.exc_info:
            msg = record.getMessage()
            if record.exc_info and record.exc_info[1] is not None:
                exc = record.exc_info[1]
                msg = f"{msg} ({type(exc).__name__}: {exc})"
            sink.append(msg)
        return False


@contextmanager
def _capture_trimesh_logs() -> Iterator[list[str]]:
    global _filter_installed
    with _filter_lock:
        if not _filter_installed:
            f = _CaptureFilter()
            for name in ("trimesh", "trimesh.util"):
                logging.getLogger(name).addFilter(f)
            _filter_installed = True
    previous = getattr(_capture, "records", None)
    _capture.records = []
    try:
        yield _capture.records
    finally:
        _capture.records = previous


def read_geometries(source: str | Path | bytes, fmt: str) -> tuple[list, list[str]]:
    """Parse ``source`` as format ``fmt`` into a list of ``trimesh.Trimesh`` with faces.

    source: a path (str/Path) or the file's bytes. Textures and MTL files beside a path are
      found through trimesh's resolver; from bytes they cannot be found.
    fmt: a normalised format name (see ``zeropose.mesh.formats``).
    Returns (meshes, warnings): meshes are copies with their scene-graph transforms applied,
    in file units, vertices unmerged (``process=False``); warnings are human strings.
    Raises ``UnreadableMeshError`` (missing or unparsable file) or ``EmptyMeshError``.
    """
    import trimesh

    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
        if not data:
            raise EmptyMeshError("the mesh file is empty (0 bytes)")
        file_obj: object = io.BytesIO(data)
        where = f"{fmt} bytes"
    else:
        path = Path(source)
        if not path.is_file():
            raise UnreadableMeshError(f"mesh file not found: {str(path)!r}")
        if path.stat().st_size == 0:
            raise EmptyMeshError(f"the mesh file {path.name!r} is empty (0 bytes)")
        file_obj = str(path)
        where = repr(path.name)

    with _capture_trimesh_logs() as records:
        try:
            scene = trimesh.load_scene(file_obj, file_type=fmt, process=False)
            geometries = scene.dump(concatenate=False)
        except MeshError:
            raise
        except (MemoryError, KeyboardInterrupt):
            raise
        except Exception as exc:  # trimesh raises many types for malformed files
            raise UnreadableMeshError(
                f"could not read {where} as {fmt}: {type(exc).__name__}: {exc}"
            ) from exc
    warnings = list(dict.fromkeys(records))

    meshes = []
    ignored = 0
    for g in geometries:
        if isinstance(g, trimesh.Trimesh) and len(g.faces) > 0 and len(g.vertices) > 0:
            meshes.append(g)
        else:
            ignored += 1
    if ignored:
        warnings.append(f"ignored {ignored} geometries without triangles (points, lines or empty)")
    if not meshes:
        raise EmptyMeshError(f"{where} contains no triangles")
    return meshes, warnings


__all__ = ["read_geometries"]
