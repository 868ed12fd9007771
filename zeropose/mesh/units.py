"""Length units of CAD files: scales to millimetres, and inference from a model's extent.

The canonical unit of the library is the millimetre. A file's unit is declared by the caller
(``"mm"``, ``"cm"``, ``"m"``, ``"in"``) or inferred (``"auto"``). Inference only decides
between millimetres and metres, the two units CAD exports use in practice; centimetres and
inches cannot be told apart from millimetres by size and must be declared.
"""

from __future__ import annotations

from dataclasses import dataclass

UNIT_TO_MM: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
"""Millimetres per unit."""

UNITS = tuple(UNIT_TO_MM) + ("auto",)

# Supported parts are about 5 mm .. 3 m in largest extent. Read in millimetres such a part
# has a largest extent of 5 .. 3000; read in metres 0.005 .. 3. The two ranges do not overlap,
# and any threshold between 3 and 5 separates them; 4 sits at their geometric middle.
AUTO_METRES_BELOW = 4.0
# Extents within this factor of the threshold are called out as ambiguous in the reason.
_AMBIGUITY_FACTOR = 1.5

# Diameter range (mm) below/above which a converted model is rejected as absurd.
MIN_DIAMETER_MM = 1.0
MAX_DIAMETER_MM = 10_000.0
# Range (mm) a unit suggestion aims for (the supported part sizes).
PLAUSIBLE_DIAMETER_MM = (5.0, 3000.0)


@dataclass(frozen=True)
class UnitDecision:
    """Which unit a file is read in, and why.

    unit: one of ``"mm"``, ``"cm"``, ``"m"``, ``"in"``.
    inferred: True when ``unit`` was inferred (``units="auto"``), False when declared or
      fixed by the format (STEP through cascadio is always metres).
    reason: one human sentence explaining the choice.
    """

    unit: str
    inferred: bool
    reason: str

    @property
    def scale_to_mm(self) -> float:
        return UNIT_TO_MM[self.unit]


def normalize_units(units: str) -> str:
    """Lower-case and validate a units argument; raises ``ValueError`` listing the valid ones."""
    if not isinstance(units, str) or units.strip().lower() not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}; got {units!r}")
    return units.strip().lower()


def infer_units(max_extent: float) -> UnitDecision:
    """Infer mm vs m from the largest bounding-box extent ``max_extent`` (in file units).

    Rule: ``max_extent < 4`` -> metres, else millimetres (see ``AUTO_METRES_BELOW``).
    """
    e = float(max_extent)
    if e < AUTO_METRES_BELOW:
        unit = "m"
        reason = (
            f"largest extent is {e:.4g} file units (< {AUTO_METRES_BELOW:g}); read as mm the part "
            f"would be under {AUTO_METRES_BELOW:g} mm, so it is taken as metres ({e * 1000.0:.4g} mm)"
        )
    else:
        unit = "mm"
        reason = (
            f"largest extent is {e:.4g} file units (>= {AUTO_METRES_BELOW:g}); read as metres the part "
            f"would be at least {AUTO_METRES_BELOW:g} m, so it is taken as millimetres"
        )
    if AUTO_METRES_BELOW / _AMBIGUITY_FACTOR <= e <= AUTO_METRES_BELOW * _AMBIGUITY_FACTOR:
        reason += "; this is close to the mm/m threshold, pass units explicitly to be sure"
    return UnitDecision(unit, True, reason + " (cm and in are never inferred; declare them)")


def decide_units(units: str, max_extent: float, source_format: str) -> UnitDecision:
    """The unit to read a file in from the ``units`` argument, its extent and its format.

    units: the caller's argument (validated by ``normalize_units``).
    max_extent: largest bbox extent of the file's vertices, in file units.
    source_format: normalised file type (e.g. ``"ply"``, ``"step"``).
    """
    units = normalize_units(units)
    if source_format == "step":
        reason = "STEP files declare their own length unit and cascadio always returns metres"
        if units not in ("auto", "m"):
            reason += f"; the requested units={units!r} do not apply to STEP and were ignored"
        return UnitDecision("m", False, reason)
    if units == "auto":
        return infer_units(max_extent)
    return UnitDecision(units, False, f"declared by the caller (units={units!r})")


def suggest_units(diameter_file_units: float) -> list[str]:
    """Units under which a diameter given in file units is a plausible part size (5 mm .. 3 m)."""
    lo, hi = PLAUSIBLE_DIAMETER_MM
    return [u for u, s in UNIT_TO_MM.items() if lo <= diameter_file_units * s <= hi]


__all__ = [
    "UNIT_TO_MM",
    "UNITS",
    "AUTO_METRES_BELOW",
    "MIN_DIAMETER_MM",
    "MAX_DIAMETER_MM",
    "UnitDecision",
    "normalize_units",
    "infer_units",
    "decide_units",
    "suggest_units",
]
