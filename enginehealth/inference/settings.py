"""Inference settings: the zone table and the component likelihoods, from defaults or config.

The ``[inference]`` table of a user config file (see :mod:`enginehealth.config`)::

    [inference]
    zone_table = "iso10816-3-group2-rigid"          # a preset name, or an inline table:
    # zone_table = { name = "site", limits_mm_s = [2.0, 4.0, 6.5], description = "..." }

    [inference.likelihood]                          # 1 (Rare) .. 5 (Almost Certain)
    piston = 2
    crankshaft = 1.5

Components not listed keep their default likelihood
(:data:`enginehealth.inference.risk.likelihood_scale.DEFAULT_LIKELIHOOD`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from enginehealth import COMPONENTS
from enginehealth.config import check_keys, closest, number
from enginehealth.errors import ConfigError
from enginehealth.inference.risk.likelihood_scale import DEFAULT_LIKELIHOOD, LIKELIHOOD_RANGE
from enginehealth.inference.risk.zones import DEFAULT_ZONE_TABLE, ZONE_TABLES, ZoneTable

#: Keys allowed in ``[inference]`` and in an inline zone table.
INFERENCE_KEYS: tuple[str, ...] = ("zone_table", "likelihood")
ZONE_TABLE_KEYS: tuple[str, ...] = ("name", "limits_mm_s", "description")

__all__ = ["INFERENCE_KEYS", "ZONE_TABLE_KEYS", "InferenceSettings"]


def _zone_table(value: Any, where: str) -> ZoneTable:
    """A zone table from a preset name or an inline table (``where`` names the key)."""
    if isinstance(value, str):
        if value not in ZONE_TABLES:
            raise ConfigError(f"{where}: unknown zone table {value!r}{closest(value, ZONE_TABLES)}"
                              f"; presets: {', '.join(ZONE_TABLES)}, or an inline table "
                              "{name = ..., limits_mm_s = [A/B, B/C, C/D]}")
        return ZONE_TABLES[value]
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a preset name or an inline table, got "
                          f"{type(value).__name__} {value!r}")
    check_keys(value, ZONE_TABLE_KEYS, where)
    if "limits_mm_s" not in value:
        raise ConfigError(f"{where}: missing key 'limits_mm_s' (three limits A/B, B/C, C/D "
                          "in mm/s)")
    name = value.get("name", "custom")
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"{where}.name: expected a non-empty string, got {name!r}")
    description = value.get("description", "custom zone table from config")
    if not isinstance(description, str):
        raise ConfigError(f"{where}.description: expected a string, got {description!r}")
    raw = value["limits_mm_s"]
    if not isinstance(raw, list | tuple) or len(raw) != 3:
        raise ConfigError(f"{where}.limits_mm_s: expected a list of 3 limits (A/B, B/C, C/D) "
                          f"in mm/s, got {raw!r}")
    limits = tuple(number(v, f"{where}.limits_mm_s[{i}]", lo=0.0, lo_open=True)
                   for i, v in enumerate(raw))
    labels = ("A/B", "B/C", "C/D")
    for i in range(2):
        if not limits[i + 1] > limits[i]:
            raise ConfigError(f"{where}.limits_mm_s: limits must be strictly increasing, "
                              f"got {list(limits)} ({labels[i + 1]} limit {limits[i + 1]:g} is "
                              f"not above {labels[i]} limit {limits[i]:g})")
    try:
        return ZoneTable(name, limits, description)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class InferenceSettings:
    """What the fuzzy scoring is configured with.

    Attributes
    ----------
    zone_table : ZoneTable
        ISO zone table for the impact system.
    likelihood : dict[str, float]
        Failure likelihood 1..5 of every component of ``enginehealth.COMPONENTS``.
    """

    zone_table: ZoneTable
    likelihood: dict[str, float]

    @classmethod
    def default(cls) -> InferenceSettings:
        """The default zone table and the default (estimated) likelihoods."""
        return cls(ZONE_TABLES[DEFAULT_ZONE_TABLE],
                   {c: DEFAULT_LIKELIHOOD[c].value for c in COMPONENTS})

    @classmethod
    def from_config(cls, table: Mapping[str, Any] | None, where: str) -> InferenceSettings:
        """Settings from the ``[inference]`` table of a config file.

        Parameters
        ----------
        table : mapping or None
            The parsed ``[inference]`` table (None or empty: the defaults).
        where : str
            Location for error messages, e.g. ``"site.toml [inference]"``.

        Raises
        ------
        ConfigError
            For unknown keys, wrong types, limits that are not finite, positive and
            strictly increasing, unknown components or likelihoods outside 1..5; the
            message names ``where``, the key, the value and the allowed range.
        """
        settings = cls.default()
        if table is None:
            return settings
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where}: expected a table, got {type(table).__name__} {table!r}")
        check_keys(table, INFERENCE_KEYS, where)
        zone_table = settings.zone_table
        if "zone_table" in table:
            zone_table = _zone_table(table["zone_table"], f"{where}.zone_table")
        likelihood = dict(settings.likelihood)
        if "likelihood" in table:
            lk = table["likelihood"]
            lk_where = f"{where}.likelihood"
            if not isinstance(lk, Mapping):
                raise ConfigError(f"{lk_where}: expected a table of component = likelihood "
                                  f"(1..5), got {type(lk).__name__} {lk!r}")
            check_keys(lk, COMPONENTS, lk_where)
            lo, hi = LIKELIHOOD_RANGE
            for component, value in lk.items():
                likelihood[component] = number(value, f"{lk_where}.{component}", lo=lo, hi=hi)
        return cls(zone_table, likelihood)
