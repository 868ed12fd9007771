"""Generated ids: ``<prefix>_<32 hex>`` (random; never derived from user input)."""

from __future__ import annotations

import re
import uuid

_ID_RE = re.compile(r"^[a-z]{2,4}_[0-9a-f]{32}$")


def new_id(prefix: str) -> str:
    return f"{prefix}_{uuid.uuid4().hex}"


def looks_like_id(value: str, prefix: str) -> bool:
    return bool(_ID_RE.match(value)) and value.startswith(prefix + "_")
