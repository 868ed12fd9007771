"""Structured JSON logs with the request id of the current request; API keys are never logged."""

from __future__ import annotations

import contextvars
import datetime as dt
import json
import logging
import re
import sys

_request_id: contextvars.ContextVar[str | None] = contextvars.ContextVar("zeropose_request_id", default=None)

# Anything that looks like one of our keys is redacted from log messages, whatever logged it.
_KEY_RE = re.compile(r"zp_[0-9a-f]{12}_[0-9a-f]{16,}")
_STD_ATTRS = set(vars(logging.makeLogRecord({}))) | {"message", "asctime", "taskName"}


def get_request_id() -> str | None:
    return _request_id.get()


def set_request_id(rid: str | None) -> contextvars.Token:
    return _request_id.set(rid)


def redact(text: str) -> str:
    return _KEY_RE.sub("zp_<redacted>", text)


class JsonFormatter(logging.Formatter):
    """One JSON object per line: ts, level, logger, msg, request_id and any ``extra=`` fields."""

    def format(self, record: logging.LogRecord) -> str:
        out = {
            "ts": dt.datetime.fromtimestamp(record.created, dt.timezone.utc).isoformat(timespec="milliseconds"),
            "level": record.levelname,
            "logger": record.name,
            "msg": redact(record.getMessage()),
        }
        rid = getattr(record, "request_id", None) or get_request_id()
        if rid:
            out["request_id"] = rid
        for k, v in vars(record).items():
            if k not in _STD_ATTRS and k not in out and not k.startswith("_"):
                out[k] = v if isinstance(v, (int, float, bool, type(None))) else redact(str(v))
        if record.exc_info:
            out["exc"] = redact(self.formatException(record.exc_info))
        return json.dumps(out, default=str)


class _PlainFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return redact(super().format(record))


def configure_logging(level: str = "INFO", json_logs: bool = True) -> None:
    """Route the root logger (and uvicorn's) to one stderr handler with the JSON formatter."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter() if json_logs else _PlainFormatter("%(levelname)s %(name)s %(message)s"))
    handler.set_name("zeropose")
    root = logging.getLogger()
    for h in list(root.handlers):
        if h.get_name() == "zeropose":
            root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(level.upper())
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        lg = logging.getLogger(name)
        lg.handlers = []
        lg.propagate = True
