"""Offline checks of a data folder (SQLite DB + blobs) while no server runs on it."""

from __future__ import annotations

import contextlib
import sqlite3
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class ObjRow:
    id: str
    name: str | None
    status: str
    source_blob: str
    templates_blob: str | None
    num_templates: int | None
    version: int


@dataclass(frozen=True)
class JobRow:
    id: str
    object_id: str
    status: str
    attempts: int
    error_code: str | None
    error_message: str | None


def read_db(data_dir: Path) -> tuple[dict[str, ObjRow], dict[str, JobRow]]:
    """Objects and jobs as committed (what a restart will see)."""
    with contextlib.closing(sqlite3.connect(Path(data_dir) / "zeropose.db")) as con:
        objs = {r[0]: ObjRow(*r) for r in con.execute(
            "SELECT id, name, status, source_blob, templates_blob, num_templates, version FROM objects")}
        jobs = {r[0]: JobRow(*r) for r in con.execute(
            "SELECT id, object_id, status, attempts, error_code, error_message FROM jobs")}
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    return objs, jobs


def blob_files(data_dir: Path) -> dict[str, Path]:
    """Every file in the blob folder, keyed ``kind/name`` (temporaries included)."""
    root = Path(data_dir) / "blobs"
    return {f"{p.parent.name}/{p.name}": p for p in root.glob("*/*") if p.is_file()}


def temporaries(data_dir: Path) -> list[str]:
    return sorted(k for k in blob_files(data_dir) if k.split("/")[1].startswith(".tmp-"))


def loads_as_templates(path: Path) -> int:
    """Number of templates in a stored template blob (raises if it is not a complete one)."""
    from zeropose.onboarding import template_set_from_bytes

    return template_set_from_bytes(path.read_bytes()).num_templates


def check_invariants(data_dir: Path) -> dict[str, ObjRow]:
    """No object is ready without a complete, loadable template blob; every object keeps its
    uploaded file. Returns the objects."""
    objs, jobs = read_db(data_dir)
    files = blob_files(data_dir)
    for o in objs.values():
        assert o.source_blob in files, f"{o.id}: uploaded file {o.source_blob} is gone"
        if o.status == "ready":
            assert o.templates_blob and o.templates_blob in files, f"{o.id} is ready without its template blob"
            assert loads_as_templates(files[o.templates_blob]) == o.num_templates
    for j in jobs.values():
        assert j.object_id in objs
    return objs
