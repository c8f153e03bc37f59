"""ISO 10816-3 evaluation zones A-D as selectable tables of velocity-RMS limits.

Scope caveat (domain notes, section 3): ISO 10816-3 covers machines above 15 kW and
ISO 10816-6 reciprocating machines above 100 kW; the 6 kW TF85 is below both, so these
zones are a convention adopted from the source study, and reports should say so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from enginehealth.config import closest
from enginehealth.errors import ConfigError, InputError

#: Crisp zone names, zone A first.
ZONE_NAMES: tuple[str, ...] = ("Good", "Satisfactory", "Unsatisfactory", "Unacceptable")
#: ISO zone letters, in the order of :data:`ZONE_NAMES`.
ZONE_LETTERS: tuple[str, ...] = ("A", "B", "C", "D")
#: ISO preferred series of vibration severity grades [mm/s] (ISO 10816-1 / 20816-1).
SEVERITY_GRADES_MM_S: tuple[float, ...] = (
    0.28, 0.45, 0.71, 1.12, 1.8, 2.8, 4.5, 7.1, 11.2, 18.0, 28.0, 45.0, 71.0,
)
#: Ratio between successive severity grades used for limits off the series (11.2 / 7.1).
GRADE_RATIO = 11.2 / 7.1

__all__ = [
    "DEFAULT_ZONE_TABLE",
    "GRADE_RATIO",
    "SEVERITY_GRADES_MM_S",
    "ZONE_LETTERS",
    "ZONE_NAMES",
    "ZONE_TABLES",
    "ZoneTable",
    "get_zone_table",
    "next_severity_grade",
    "zone_index",
    "zone_letter_of",
    "zone_of",
]


def next_severity_grade(limit_mm_s: float) -> float:
    """The severity grade after ``limit_mm_s`` [mm/s].

    A limit on the ISO preferred series (..., 2.8, 4.5, 7.1, 11.2, 18, 28, ...) gives the
    next value of the series (7.1 -> 11.2); any other limit is multiplied by
    ``11.2 / 7.1`` (e.g. 11.0 -> 17.35).
    """
    for a, b in zip(SEVERITY_GRADES_MM_S, SEVERITY_GRADES_MM_S[1:], strict=False):
        if math.isclose(limit_mm_s, a, rel_tol=1e-9):
            return b
    return limit_mm_s * GRADE_RATIO


@dataclass(frozen=True)
class ZoneTable:
    """Boundaries of the ISO evaluation zones for one machine class.

    Attributes
    ----------
    name : str
        Identifier (a key of :data:`ZONE_TABLES` for the presets).
    limits_mm_s : tuple of 3 floats
        Velocity-RMS boundaries A/B, B/C and C/D [mm/s]; finite, > 0, strictly increasing.
    description : str
        What machines the table is for.

    Raises
    ------
    ConfigError
        For a malformed table, naming the table and the bad value.
    """

    name: str
    limits_mm_s: tuple[float, float, float]
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError(f"zone table: name must be a non-empty string, got {self.name!r}")
        where = f"zone table {self.name!r}: limits_mm_s"
        raw = self.limits_mm_s
        if isinstance(raw, str | bytes) or not hasattr(raw, "__len__") or len(raw) != 3:
            raise ConfigError(f"{where} must hold exactly 3 limits (A/B, B/C, C/D) [mm/s], "
                              f"got {raw!r}")
        limits = []
        for label, v in zip(("A/B", "B/C", "C/D"), raw, strict=True):
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ConfigError(f"{where}: {label} limit must be a number, got {v!r}")
            fv = float(v)
            if not math.isfinite(fv) or fv <= 0.0:
                raise ConfigError(f"{where}: {label} limit must be finite and > 0 mm/s, "
                                  f"got {v!r}")
            limits.append(fv)
        labels = ("A/B", "B/C", "C/D")
        for i in range(2):
            if not limits[i + 1] > limits[i]:
                raise ConfigError(
                    f"{where} must be strictly increasing: {labels[i + 1]} limit "
                    f"{limits[i + 1]:g} is not above {labels[i]} limit {limits[i]:g} "
                    f"(got {tuple(limits)})"
                )
        object.__setattr__(self, "limits_mm_s", tuple(limits))
        if not isinstance(self.description, str):
            raise ConfigError(f"zone table {self.name!r}: description must be a string, "
                              f"got {self.description!r}")

    @property
    def next_grade_mm_s(self) -> float:
        """The severity grade after the C/D limit [mm/s] (11.2 for C/D = 7.1); see
        :func:`next_severity_grade`. Impact reaches Very High there."""
        return next_severity_grade(self.limits_mm_s[2])


#: Preset zone tables (ISO 10816-3, velocity RMS 10-1000 Hz).
ZONE_TABLES: dict[str, ZoneTable] = {
    t.name: t
    for t in (
        ZoneTable("iso10816-3-group2-flexible", (2.3, 4.5, 7.1),
                  "ISO 10816-3 group 2 (15-300 kW), flexible foundation; the source "
                  "study's table and the default"),
        ZoneTable("iso10816-3-group2-rigid", (1.4, 2.8, 4.5),
                  "ISO 10816-3 group 2 (15-300 kW), rigid foundation"),
        ZoneTable("iso10816-3-group1-flexible", (3.5, 7.1, 11.0),
                  "ISO 10816-3 group 1 (300 kW-50 MW), flexible foundation"),
    )
}
DEFAULT_ZONE_TABLE = "iso10816-3-group2-flexible"


def get_zone_table(table: ZoneTable | str | None = None) -> ZoneTable:
    """Resolve a zone table: a :class:`ZoneTable`, a preset name, or None (the default).

    Raises
    ------
    ConfigError
        For an unknown preset name (with a close-name hint) or a wrong type.
    """
    if table is None:
        return ZONE_TABLES[DEFAULT_ZONE_TABLE]
    if isinstance(table, ZoneTable):
        return table
    if isinstance(table, str):
        try:
            return ZONE_TABLES[table]
        except KeyError:
            raise ConfigError(
                f"unknown zone table {table!r}{closest(table, ZONE_TABLES)}; "
                f"presets: {', '.join(ZONE_TABLES)}"
            ) from None
    raise ConfigError(f"zone table must be a ZoneTable or a preset name, got "
                      f"{type(table).__name__} {table!r}")


def _vrms_scalar(func: str, vrms_mm_s: Any) -> float:
    try:
        v = float(vrms_mm_s)
    except (TypeError, ValueError):
        raise InputError(f"{func}: vrms_mm_s must be a number, got {vrms_mm_s!r}") from None
    if isinstance(vrms_mm_s, bool) or not math.isfinite(v) or v < 0.0:
        raise InputError(f"{func}: vrms_mm_s must be a finite velocity RMS >= 0 mm/s, "
                         f"got {vrms_mm_s!r}")
    return v


def _zone_index(func: str, vrms_mm_s: float, table: ZoneTable | str | None) -> int:
    v = _vrms_scalar(func, vrms_mm_s)
    return sum(v >= lim for lim in get_zone_table(table).limits_mm_s)


def zone_index(vrms_mm_s: float, table: ZoneTable | str | None = None) -> int:
    """Crisp zone of a velocity RMS as an index 0..3 (A..D); see :func:`zone_of`."""
    return _zone_index("zone_index", vrms_mm_s, table)


def zone_of(vrms_mm_s: float, table: ZoneTable | str | None = None) -> str:
    """Crisp ISO zone name of a velocity RMS.

    Parameters
    ----------
    vrms_mm_s : float
        Velocity RMS [mm/s], finite, >= 0.
    table : ZoneTable or str or None
        Zone table or preset name; None selects :data:`DEFAULT_ZONE_TABLE`.

    Returns
    -------
    str
        One of :data:`ZONE_NAMES`. A value equal to a limit belongs to the upper zone
        (7.1 mm/s is Unacceptable in the default table); the fuzzy impact terms follow
        the same convention (the upper zone's term is fully true at its limit).

    Raises
    ------
    InputError
        For NaN, infinite or negative ``vrms_mm_s``.
    """
    return ZONE_NAMES[_zone_index("zone_of", vrms_mm_s, table)]


def zone_letter_of(vrms_mm_s: float, table: ZoneTable | str | None = None) -> str:
    """Crisp ISO zone letter (A..D) of a velocity RMS; see :func:`zone_of`."""
    return ZONE_LETTERS[_zone_index("zone_letter_of", vrms_mm_s, table)]
