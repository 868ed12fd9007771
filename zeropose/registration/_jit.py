"""The one place that imports numba: ``njit`` compiles a kernel on its first call and caches
the machine code on disk (next to the module, or in numba's user cache folder when that is not
writable), so later processes -- worker processes included -- load it in milliseconds.

numba is a core dependency (pyproject.toml); without it, the kernels' modules fail at import
with the install line.
"""

from __future__ import annotations

try:
    import numba
except ImportError as exc:  # pragma: no cover - numba is a core dependency
    raise ImportError("zeropose's registration kernels need numba: pip install numba==0.68.1") from exc


def njit(fn):
    """``numba.njit(cache=True, error_model="numpy")``: compiled, cached, no Python objects
    inside (deterministic); float division by zero gives inf / nan as in numpy, not an error."""
    return numba.njit(cache=True, error_model="numpy")(fn)
