"""Derived facts of a model (BOP ``models_info.json`` entry plus the circumscribed radius r_O)."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from zeropose.geometry.checks import check_finite, check_shape
from zeropose.mesh.diameter import max_pairwise_distance


def _frozen(a, shape: tuple) -> np.ndarray:
    arr = np.array(a, dtype=np.float64).reshape(shape)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ModelInfo:
    """Size and symmetry facts of a model in millimetres, in the CAD file's own frame.

    diameter: largest distance between two vertices (mm), exact (over convex-hull vertices).
    center: (3,) float64 bounding-box centre (mm).
    radius: r_O, the largest vertex distance from ``center`` (mm); a sphere of this radius
      about ``center`` encloses the model.
    min: (3,) float64 bounding-box minimum corner (mm).
    size: (3,) float64 bounding-box extents (mm).
    symmetries_discrete: tuple of (4, 4) float64 ``model_from_model`` transforms (t in mm)
      that map the model onto itself; identity excluded.
    symmetries_continuous: tuple of ``{"axis": (3,) unit float64, "offset": (3,) float64 mm}``,
      rotation axes (through ``offset``) about which every angle is a symmetry.
    """

    diameter: float
    center: np.ndarray
    radius: float
    min: np.ndarray
    size: np.ndarray
    symmetries_discrete: tuple = field(default=())
    symmetries_continuous: tuple = field(default=())

    def __post_init__(self) -> None:
        object.__setattr__(self, "diameter", float(self.diameter))
        object.__setattr__(self, "radius", float(self.radius))
        object.__setattr__(self, "center", _frozen(check_shape("center", self.center, (3,)), (3,)))
        object.__setattr__(self, "min", _frozen(check_shape("min", self.min, (3,)), (3,)))
        object.__setattr__(self, "size", _frozen(check_shape("size", self.size, (3,)), (3,)))
        disc = tuple(
            _frozen(check_shape("symmetry", T, (4, 4)), (4, 4)) for T in self.symmetries_discrete
        )
        cont = []
        for s in self.symmetries_continuous:
            axis = check_shape("axis", s["axis"], (3,)).astype(np.float64)
            n = float(np.linalg.norm(axis))
            if n == 0.0:
                raise ValueError("a continuous symmetry axis must be non-zero")
            offset = _frozen(check_shape("offset", s["offset"], (3,)), (3,))
            cont.append({"axis": _frozen(axis / n, (3,)), "offset": offset})
        object.__setattr__(self, "symmetries_discrete", disc)
        object.__setattr__(self, "symmetries_continuous", tuple(cont))

    @property
    def max(self) -> np.ndarray:
        """(3,) float64 bounding-box maximum corner (mm)."""
        return self.min + self.size

    def with_symmetries(self, discrete: tuple = (), continuous: tuple = ()) -> "ModelInfo":
        """A copy with the given symmetries (same types as the fields)."""
        return ModelInfo(
            self.diameter, self.center, self.radius, self.min, self.size, tuple(discrete), tuple(continuous)
        )

    def to_bop(self) -> dict:
        """A BOP ``models_info.json`` entry: diameter, min_*, size_*, and symmetries_* when present.

        Discrete symmetries are 16 floats (row-major 4x4, mm); continuous ones are
        ``{"axis": [3 floats], "offset": [3 floats, mm]}``.
        """
        d = {
            "diameter": self.diameter,
            "min_x": float(self.min[0]),
            "min_y": float(self.min[1]),
            "min_z": float(self.min[2]),
            "size_x": float(self.size[0]),
            "size_y": float(self.size[1]),
            "size_z": float(self.size[2]),
        }
        if self.symmetries_discrete:
            d["symmetries_discrete"] = [[float(x) for x in T.reshape(-1)] for T in self.symmetries_discrete]
        if self.symmetries_continuous:
            d["symmetries_continuous"] = [
                {"axis": [float(x) for x in s["axis"]], "offset": [float(x) for x in s["offset"]]}
                for s in self.symmetries_continuous
            ]
        return d

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ModelInfo):
            return NotImplemented
        same_cont = len(self.symmetries_continuous) == len(other.symmetries_continuous) and all(
            np.array_equal(a["axis"], b["axis"]) and np.array_equal(a["offset"], b["offset"])
            for a, b in zip(self.symmetries_continuous, other.symmetries_continuous)
        )
        return (
            self.diameter == other.diameter
            and self.radius == other.radius
            and np.array_equal(self.center, other.center)
            and np.array_equal(self.min, other.min)
            and np.array_equal(self.size, other.size)
            and len(self.symmetries_discrete) == len(other.symmetries_discrete)
            and all(np.array_equal(a, b) for a, b in zip(self.symmetries_discrete, other.symmetries_discrete))
            and same_cont
        )

    __hash__ = None  # type: ignore[assignment]


def compute_model_info(
    vertices: np.ndarray, *, discrete: tuple = (), continuous: tuple = (), diameter: float | None = None
) -> ModelInfo:
    """ModelInfo of a vertex set.

    vertices: (N, 3) float, mm, finite, N >= 1.
    discrete, continuous: symmetries to attach (see ``ModelInfo``).
    diameter: the exact diameter of ``vertices`` if already computed (else it is computed).
    """
    v = check_finite("vertices", check_shape("vertices", vertices, (None, 3))).astype(np.float64)
    if len(v) == 0:
        raise ValueError("vertices must have at least one row, got shape (0, 3)")
    lo, hi = v.min(0), v.max(0)
    center = 0.5 * (lo + hi)
    radius = float(np.sqrt(np.max(np.einsum("ij,ij->i", v - center, v - center))))
    return ModelInfo(
        diameter=max_pairwise_distance(v) if diameter is None else float(diameter),
        center=center,
        radius=radius,
        min=lo,
        size=hi - lo,
        symmetries_discrete=tuple(discrete),
        symmetries_continuous=tuple(continuous),
    )


def write_models_info(infos: dict[int, ModelInfo], path: str | Path) -> Path:
    """Write a BOP ``models_info.json`` (keys are object ids as strings, sorted), atomically."""
    path = Path(path)
    data = {str(int(k)): infos[k].to_bop() for k in sorted(infos, key=int)}
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    os.chmod(tmp, 0o644)  # mkstemp makes 0600; a models_info.json is meant to be shared
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


__all__ = ["ModelInfo", "compute_model_info", "write_models_info"]
