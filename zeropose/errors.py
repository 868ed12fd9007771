"""Errors raised when an optional neural backend cannot be built.

* :class:`BackendLoadError` -- a weight file is missing, unreadable or of the wrong kind. It
  names the setting that points at the file, the path, and what was expected. Backends never
  fall back silently to something else and never download anything.
* :class:`NeuralDependencyError` -- an optional package (torch, timm, ultralytics, ...) is not
  installed; the message says what to install.
"""

from __future__ import annotations

from pathlib import Path

NEURAL_INSTALL_HINT = 'pip install -e ".[neural]"'


class BackendLoadError(RuntimeError):
    """A backend's weights could not be loaded.

    Attributes: ``setting`` (the setting / environment variable that names the file), ``path``
    (the file, as given), ``expected`` (what a valid file looks like), ``problem`` (what went wrong).
    """

    def __init__(self, *, setting: str, path: str | Path | None, expected: str, problem: str) -> None:
        self.setting = setting
        self.path = None if path is None else str(path)
        self.expected = expected
        self.problem = problem
        super().__init__(f"{setting}={self.path!r}: {problem}. Expected {expected}.")


class NeuralDependencyError(ImportError):
    """An optional package needed by a neural backend is missing."""

    def __init__(self, backend: str, package: str, cause: BaseException | None = None) -> None:
        detail = f" ({type(cause).__name__}: {cause})" if cause is not None else ""
        super().__init__(
            f"the {backend!r} backend needs the package {package!r}, which could not be imported{detail}; "
            f"install the neural extra: {NEURAL_INSTALL_HINT}",
            name=package,
        )
        self.backend = backend
        self.package = package
