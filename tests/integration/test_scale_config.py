"""The scale-out configuration without servers: the Celery app the CLI finds, its delivery
settings, and docker-compose.yml naming only real settings and the same queue and app."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from app.settings import Settings

ROOT = Path(__file__).resolve().parents[2]


def test_the_celery_cli_app_has_the_task_and_late_acks(monkeypatch):
    pytest.importorskip("celery", reason="the scale extra is not installed")
    from celery.app.utils import find_app  # what `celery -A app.jobs.celery_app` does

    import app.jobs.celery_app as mod

    monkeypatch.setenv("ZEROPOSE_REDIS_URL", "redis://127.0.0.1:1/3")
    monkeypatch.setenv("ZEROPOSE_CELERY_QUEUE", "q-test")
    monkeypatch.setenv("ZEROPOSE_CELERY_VISIBILITY_TIMEOUT_S", "77")
    monkeypatch.setattr(mod, "_cli_app", None)
    capp = find_app("app.jobs.celery_app")
    assert capp is mod.celery
    conf = capp.conf
    assert conf.task_acks_late is True and conf.task_reject_on_worker_lost is True
    assert conf.worker_prefetch_multiplier == 1 and conf.task_default_queue == "q-test"
    assert conf.broker_url == "redis://127.0.0.1:1/3" and conf.result_backend == "redis://127.0.0.1:1/3"
    assert conf.broker_transport_options["visibility_timeout"] == 77
    task = capp.tasks["zeropose.onboard_object"]
    assert task.acks_late and task.reject_on_worker_lost and task.max_retries is None
    monkeypatch.setattr(mod, "_cli_app", None)


def test_compose_names_only_real_settings_and_one_queue():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    fields = {name.upper() for name in Settings.model_fields}
    services = compose["services"]
    envs = [compose["x-zeropose-env"]] + [s.get("environment", {}) for s in services.values()]
    used = {k for env in envs for k in env if k.startswith("ZEROPOSE_")}
    assert used and not {k for k in used if k[len("ZEROPOSE_"):] not in fields}
    env = compose["x-zeropose-env"]
    Settings(_env_file=None, **{k[len("ZEROPOSE_"):].lower(): v for k, v in env.items()})  # valid values
    worker = services["worker"]["command"]
    assert worker[:4] == ["celery", "-A", "app.jobs.celery_app", "worker"]
    assert worker[worker.index("-Q") + 1] == env["ZEROPOSE_CELERY_QUEUE"]
    assert env["ZEROPOSE_JOB_RUNNER"] == "celery" and env["ZEROPOSE_DATABASE_URL"].startswith("postgresql+psycopg://")
    for role in ("api", "worker"):  # every api and worker sees the same blob folder
        assert any(v.endswith(":" + env["ZEROPOSE_BLOB_DIR"]) for v in services[role]["volumes"])
