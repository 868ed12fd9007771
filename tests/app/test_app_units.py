"""Units of the service: cache, auth, pool, images, settings, logging, migrations, CLI."""

from __future__ import annotations

import asyncio
import io
import json
import logging
import threading
import time
from dataclasses import dataclass

import numpy as np
import pytest
from sqlalchemy import inspect

from app.db.engine import make_engine, make_sessionmaker
from app.db.migrate import upgrade
from app.logging import JsonFormatter, set_request_id
from app.problems import ProblemError
from app.services.auth import AuthService, parse_roles
from app.services.cache import TemplateCache, approx_nbytes
from app.services.images import decode_depth, decode_rgb
from app.services.pool import EstimatorPool, PoolFull, PoolTimeout
from app.settings import Settings
from svc_helpers import png_bytes


# -- template cache ------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Fake:
    arr: np.ndarray


def test_cache_bounds_hold_for_any_access_sequence():
    rng = np.random.default_rng(0)
    cache = TemplateCache(max_items=3, max_bytes=10_000)
    loads = []
    for _ in range(300):
        oid = f"o{rng.integers(0, 6)}"
        version = int(rng.integers(0, 2))
        size = int(rng.integers(100, 4000))
        value = cache.get(oid, version, lambda: loads.append(oid) or _Fake(np.zeros(size, np.uint8)))
        assert isinstance(value, _Fake)
        assert len(cache) <= 3 and cache.nbytes <= 10_000
        assert cache.nbytes == sum(s for _, _, s in cache._items.values())
    assert cache.hits > 0 and cache.misses == len(loads)


def test_cache_reloads_on_new_version_and_after_invalidate():
    cache = TemplateCache(4, 1 << 20)
    n = {"loads": 0}

    def load():
        n["loads"] += 1
        return _Fake(np.zeros(10))

    a = cache.get("x", 1, load)
    assert cache.get("x", 1, load) is a and n["loads"] == 1
    assert cache.get("x", 2, load) is not a and n["loads"] == 2
    cache.invalidate("x")
    cache.get("x", 2, load)
    assert n["loads"] == 3
    assert approx_nbytes({"a": [np.zeros(3, np.float64)], "b": _Fake(np.zeros(2, np.uint8))}) == 26


# -- auth ----------------------------------------------------------------------------------------
@pytest.fixture
def auth_service(tmp_path):
    url = f"sqlite:///{tmp_path}/auth.db"
    upgrade(url)
    engine = make_engine(url)
    yield AuthService(make_sessionmaker(engine)), engine
    engine.dispose()


def test_keys_are_stored_hashed_and_checked(auth_service):
    auth, engine = auth_service
    created = auth.create_key("cam1", "estimate,onboard")
    secret = created.secret_key.split("_")[2]
    with engine.connect() as conn:
        rows = conn.exec_driver_sql("SELECT * FROM api_keys").fetchall()
    assert len(rows) == 1 and all(secret not in str(v) for v in rows[0])
    p = auth.authenticate(created.secret_key)
    assert p is not None and p.roles == {"estimate", "onboard"} and p.has("onboard") and not p.has("admin")
    assert auth.authenticate(created.secret_key[:-1] + ("1" if created.secret_key[-1] != "1" else "2")) is None
    assert auth.authenticate(None) is None and auth.authenticate("") is None
    other = auth.create_key("admin", ["admin"])
    assert auth.authenticate(other.secret_key).has("estimate")  # admin implies every role
    assert auth.revoke(created.key_id) and auth.authenticate(created.secret_key) is None
    assert not auth.revoke(created.key_id)
    assert [k.name for k in auth.list_keys()] == ["cam1", "admin"] and auth.count_active() == 1


def test_two_keys_never_collide_and_roles_are_validated(auth_service):
    auth, _ = auth_service
    keys = {auth.create_key(f"k{i}", ["estimate"]).secret_key for i in range(20)}
    assert len(keys) == 20
    with pytest.raises(ValueError):
        parse_roles("estimate,root")
    with pytest.raises(ValueError):
        parse_roles("")
    assert parse_roles(" onboard , estimate ,onboard") == ("estimate", "onboard")


# -- pool ----------------------------------------------------------------------------------------
class _SlowEstimator:
    def __init__(self, gate: threading.Event) -> None:
        self.gate = gate

    def run(self, x: int) -> int:
        self.gate.wait(5)
        return x * 2


def test_pool_admits_size_plus_queue_then_503_and_times_out():
    gate = threading.Event()
    pool = EstimatorPool([_SlowEstimator(gate)], visual=None, queue_size=1)

    async def scenario():
        t1 = asyncio.ensure_future(pool.run(lambda e: e.run(1), timeout=5))
        t2 = asyncio.ensure_future(pool.run(lambda e: e.run(2), timeout=5))
        await asyncio.sleep(0.1)
        assert pool.busy == 1 and pool.waiting == 1
        with pytest.raises(PoolFull):
            await pool.run(lambda e: e.run(3), timeout=5)
        gate.set()
        (r1, w1), (r2, w2) = await t1, await t2
        assert (r1, r2) == (2, 4) and w2 >= w1
        gate.clear()
        with pytest.raises(PoolTimeout):
            await pool.run(lambda e: e.run(4), timeout=0.2)
        gate.set()

    asyncio.run(scenario())
    deadline = time.monotonic() + 5
    while (pool.busy or pool.waiting) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert pool.busy == 0 and pool.waiting == 0
    pool.close()


def test_pool_shares_one_set_of_registration_workers_and_closes_it(tmp_path):
    settings = Settings(data_dir=tmp_path, registration_workers=1, pool_size=2)
    pool = EstimatorPool.build(settings)
    workers = pool.workers
    assert workers is not None and workers.processes == 1
    assert all(e._workers is workers for e in pool._estimators)
    pool.close()
    with pytest.raises(RuntimeError, match="closed"):
        workers.map(abs, [-1])
    plain = EstimatorPool.build(Settings(data_dir=tmp_path))
    assert plain.workers is None
    plain.close()


# -- images --------------------------------------------------------------------------------------
def test_depth_png_and_npy_round_trip_exactly():
    rng = np.random.default_rng(1)
    d16 = rng.integers(0, 65535, (37, 53), dtype=np.uint16)
    assert np.array_equal(decode_depth(png_bytes(d16), 10_000), d16)
    f32 = rng.random((37, 53), dtype=np.float32) * 1000
    buf = io.BytesIO()
    np.save(buf, f32)
    out = decode_depth(buf.getvalue(), 10_000)
    assert out.dtype == np.float32 and np.array_equal(out, f32)
    rgb = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    assert np.array_equal(decode_rgb(png_bytes(rgb), 10_000), rgb)
    grey = rng.integers(0, 256, (37, 53), dtype=np.uint8)
    assert decode_rgb(png_bytes(grey), 10_000).shape == (37, 53, 3)


def test_image_pixel_limit_applies_to_both_parts():
    img = png_bytes(np.zeros((40, 50, 3), np.uint8))
    with pytest.raises(ProblemError) as e:
        decode_rgb(img, 1999)
    assert e.value.status == 413 and e.value.field == "rgb"
    assert decode_rgb(img, 2000).shape == (40, 50, 3)


# -- settings, logging ---------------------------------------------------------------------------
def test_settings_env_prefix_and_defaults(monkeypatch, tmp_path):
    monkeypatch.setenv("ZEROPOSE_POOL_SIZE", "3")
    monkeypatch.setenv("ZEROPOSE_DATA_DIR", str(tmp_path))
    s = Settings(_env_file=None)
    assert s.pool_size == 3 and s.visual_backend == "handcrafted" and s.proposal_backend == "rgbd"
    assert s.resolved_database_url == f"sqlite:///{tmp_path}/zeropose.db" and s.resolved_blob_dir == tmp_path / "blobs"
    assert s.job_runner == "inprocess"
    with pytest.raises(ValueError):
        Settings(_env_file=None, default_num_templates=7)


def test_json_logs_carry_request_id_and_never_keys():
    record = logging.LogRecord("app.test", logging.INFO, __file__, 1, "got key %s", ("zp_0123456789ab_" + "f" * 48,), None)
    record.route = "/v1/estimate"
    set_request_id("rid-7")
    try:
        out = json.loads(JsonFormatter().format(record))
    finally:
        set_request_id(None)
    assert out["request_id"] == "rid-7" and out["route"] == "/v1/estimate" and out["level"] == "INFO"
    assert "f" * 48 not in out["msg"] and "redacted" in out["msg"]


# -- migrations ----------------------------------------------------------------------------------
def test_migrations_match_the_models_and_round_trip(tmp_path):
    from alembic import command
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from app.db.migrate import alembic_config, check_at_head
    from app.db.models import Base

    url = f"sqlite:///{tmp_path}/m.db"
    upgrade(url)
    engine = make_engine(url)
    check_at_head(engine)
    with engine.connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
    command.downgrade(alembic_config(url), "base")
    assert set(inspect(engine).get_table_names()) <= {"alembic_version"}
    with pytest.raises(RuntimeError, match="migrate"):
        check_at_head(engine)
    upgrade(url)
    assert {"objects", "jobs", "api_keys"} <= set(inspect(engine).get_table_names())
    engine.dispose()


# -- CLI -----------------------------------------------------------------------------------------
def test_cli_keys_create_list_revoke(monkeypatch, tmp_path, capsys):
    from app.cli import main

    monkeypatch.setenv("ZEROPOSE_DATA_DIR", str(tmp_path))
    assert main(["keys", "list"]) == 1  # not migrated yet
    assert "migrate" in capsys.readouterr().err
    assert main(["migrate"]) == 0
    assert main(["keys", "create", "--roles", "onboard,estimate", "--name", "cam1"]) == 0
    out = capsys.readouterr().out
    key = out.strip().splitlines()[-1]
    assert key.startswith("zp_")
    key_id = key.split("_")[1]
    assert main(["keys", "list"]) == 0
    listing = capsys.readouterr().out
    assert key_id in listing and "cam1" in listing and key.split("_")[2] not in listing and "active" in listing
    assert main(["keys", "revoke", key_id]) == 0 and main(["keys", "revoke", key_id]) == 1
    assert "revoked" in capsys.readouterr().out
    assert main(["keys", "create", "--roles", "superuser", "--name", "x"]) == 2


def test_app_refuses_to_start_on_an_unmigrated_database(tmp_path):
    from fastapi.testclient import TestClient

    from app.main import create_app

    app = create_app(Settings(_env_file=None, data_dir=tmp_path, log_level="WARNING"))
    with pytest.raises(RuntimeError, match="app.cli migrate"):
        with TestClient(app):
            pass
