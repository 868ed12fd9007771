"""Service CLI: ``python -m app.cli migrate | serve | worker | keys create/list/revoke``.

Settings come from the environment (``ZEROPOSE_*``) and ``.env``, as for the app.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from app.settings import Settings


def _auth(settings: Settings):
    from app.db.engine import make_engine, make_sessionmaker
    from app.db.migrate import check_at_head
    from app.services.auth import AuthService

    engine = make_engine(settings.resolved_database_url)
    check_at_head(engine)
    return AuthService(make_sessionmaker(engine)), engine


def cmd_migrate(settings: Settings, args: argparse.Namespace) -> int:
    from app.db.migrate import upgrade

    upgrade(settings.resolved_database_url)
    print(f"database migrated to head: {settings.resolved_database_url}")
    return 0


def cmd_keys_create(settings: Settings, args: argparse.Namespace) -> int:
    auth, engine = _auth(settings)
    try:
        created = auth.create_key(args.name, args.roles)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        engine.dispose()
    print(f"created key {created.key_id} ({args.name}; roles {','.join(created.roles)}). It is shown only once:")
    print(created.secret_key)
    return 0


def cmd_keys_list(settings: Settings, args: argparse.Namespace) -> int:
    auth, engine = _auth(settings)
    keys = auth.list_keys()
    engine.dispose()
    print(f"{'id':<14}{'name':<24}{'roles':<26}{'created':<22}{'last used':<22}status")
    for k in keys:
        status = "revoked" if k.revoked_at else "active"
        used = k.last_used_at.strftime("%Y-%m-%d %H:%M:%S") if k.last_used_at else "-"
        print(f"{k.id:<14}{k.name[:23]:<24}{k.roles:<26}{k.created_at.strftime('%Y-%m-%d %H:%M:%S'):<22}{used:<22}{status}")
    return 0


def cmd_keys_revoke(settings: Settings, args: argparse.Namespace) -> int:
    auth, engine = _auth(settings)
    ok = auth.revoke(args.id)
    engine.dispose()
    if not ok:
        print(f"error: no active key {args.id!r}", file=sys.stderr)
        return 1
    print(f"revoked key {args.id}")
    return 0


def cmd_serve(settings: Settings, args: argparse.Namespace) -> int:
    import uvicorn

    from app.db.migrate import upgrade
    from app.main import create_app

    upgrade(settings.resolved_database_url)
    auth, engine = _auth(settings)
    if args.dev_key or auth.count_active() == 0:
        created = auth.create_key("dev-admin" if args.dev_key else "first-admin", ["admin"])
        print(f"admin API key (shown once): {created.secret_key}", flush=True)
    engine.dispose()
    app = create_app(settings)
    uvicorn.run(app, host=args.host, port=args.port, log_config=None, access_log=False,
                timeout_graceful_shutdown=10)
    return 0


def cmd_worker(settings: Settings, args: argparse.Namespace) -> int:
    """Run onboarding jobs without serving HTTP (for API replicas started with job_workers=0)."""
    from app.jobs.deps import JobDeps
    from app.jobs.inprocess import InProcessJobRunner
    from app.logging import configure_logging

    configure_logging(settings.log_level, settings.log_json)
    deps = JobDeps.from_settings(settings)
    runner = InProcessJobRunner(deps, max(1, settings.job_workers))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    runner.start()
    print(f"worker running ({runner.workers} threads); Ctrl-C to stop", flush=True)
    stop.wait()
    runner.stop()
    deps.close()
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m app.cli", description="ZeroPose service administration")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("migrate", help="migrate the database to the latest schema").set_defaults(func=cmd_migrate)
    s = sub.add_parser("serve", help="migrate, then serve HTTP with uvicorn")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--dev-key", action="store_true", help="print a fresh admin key even if keys exist")
    s.set_defaults(func=cmd_serve)
    sub.add_parser("worker", help="run onboarding jobs only (no HTTP)").set_defaults(func=cmd_worker)
    k = sub.add_parser("keys", help="manage API keys").add_subparsers(dest="keys_command", required=True)
    c = k.add_parser("create", help="create a key and print it once")
    c.add_argument("--roles", required=True, help="comma separated: onboard, estimate, admin")
    c.add_argument("--name", required=True)
    c.set_defaults(func=cmd_keys_create)
    k.add_parser("list", help="list keys (never their secrets)").set_defaults(func=cmd_keys_list)
    r = k.add_parser("revoke", help="revoke a key by id")
    r.add_argument("id")
    r.set_defaults(func=cmd_keys_revoke)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(Settings(), args) or 0)
    except RuntimeError as exc:  # e.g. database not migrated
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
