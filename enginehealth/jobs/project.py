"""The project a job runs in: configuration, engine parameters, scenarios, inference settings.

Every job takes a :class:`Project` (the defaults when none is given), so that a script, a
notebook and the command line read a configuration file the same way and with the same
error messages (file, table, key, value, allowed range).
"""

from __future__ import annotations

import importlib.metadata as md
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from enginehealth import COMPONENTS, __version__
from enginehealth.config import check_keys, load_toml, number
from enginehealth.errors import ConfigError
from enginehealth.inference.risk.likelihood import LifeSettings
from enginehealth.inference.settings import InferenceSettings
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.scenarios import Scenario, default_selection, load_scenarios, resolve

#: Packages whose versions every report records.
RECORDED_PACKAGES: tuple[str, ...] = ("casadi", "numpy", "scipy", "pandas", "scikit-fuzzy",
                                      "tabulate", "click", "matplotlib")


@dataclass(frozen=True)
class Project:
    """A loaded, validated configuration.

    Attributes
    ----------
    params : ParameterSet
        Engine parameters (defaults with the ``[parameters.*]`` overrides).
    scenarios : dict[str, Scenario]
        The presets plus the ``[scenarios.*]`` of the config, by name.
    inference : InferenceSettings
        Zone table and likelihoods (``[inference]``).
    source : str
        The config file, or ``"defaults"``.
    config : dict
        The raw TOML tables (for the report's record of the run).
    life : LifeSettings
        Running hours, life models, horizon and Monte Carlo of the likelihood
        (``[engine]``, ``[reliability]``).
    sensor_gains : dict[str, float]
        Component -> gain of its sensor and mount [-] (``[sensors]``; 1 when not given):
        a measured channel reads the model's sensor-equivalent velocity times this.
    calibration : Calibration or None
        Which engine the parameters were calibrated to (``[calibration]``), or None:
        the nominal TF85 model.
    """

    params: ParameterSet
    scenarios: dict[str, Scenario]
    inference: InferenceSettings
    source: str = "defaults"
    config: Mapping[str, Any] = field(default_factory=dict, repr=False)
    life: LifeSettings = field(default_factory=LifeSettings)
    sensor_gains: Mapping[str, float] = field(default_factory=dict)
    calibration: Calibration | None = None

    @property
    def measured_params(self) -> ParameterSet:
        """The parameters a measured record is judged with: :attr:`params` with each
        channel's sensor gain folded into its transmission path's gain, so that every
        use of the model (baseline, fault signatures, fault size) predicts what that
        sensor reads."""
        if not self.sensor_gains:
            return self.params
        return self.params.with_overrides({"sensors": {
            f"{c}_path_gain": self.params[f"{c}_path_gain"] * g
            for c, g in self.sensor_gains.items()}}, "sensors")

    @property
    def judged_against(self) -> str:
        """One line: which model measured records are judged against."""
        if self.calibration is None:
            return ("the nominal TF85 model, not calibrated to this engine "
                    "(enginehealth calibrate)")
        return (f"the model calibrated to engine {self.calibration.engine} on "
                f"{self.calibration.date} ({self.source})")

    @classmethod
    def load(cls, config_path: str | Path | None = None) -> Project:
        """The defaults, or the defaults with a TOML config file's tables applied.

        Raises
        ------
        ConfigError
            The file cannot be read, or a table, key or value is not allowed.
        """
        where = str(config_path) if config_path else "defaults"
        config: dict[str, Any] = load_toml(config_path) if config_path else {}
        params = ParameterSet.from_toml_table(config.get("parameters", {}),
                                              f"{where}: parameters")
        scenarios = load_scenarios(config, where)
        table = config.get("inference")
        inference = (InferenceSettings.default() if table is None
                     else InferenceSettings.from_config(table, f"{where}: inference"))
        set_in_config = (table or {}).get("likelihood", {}) if isinstance(table, Mapping) else {}
        life = LifeSettings.from_config(config, where, {c: inference.likelihood[c]
                                                        for c in set_in_config})
        gains = _sensor_gains(config.get("sensors", {}), f"{where}: sensors")
        calibration = (Calibration.from_table(config["calibration"], f"{where}: calibration")
                       if "calibration" in config else None)
        if calibration is not None:
            params = params.with_sources({n: f"calibrated from {', '.join(calibration.records)}"
                                          for n in calibration.parameters
                                          if n in params.names()})
        return cls(params, scenarios, inference, where, config, life, gains, calibration)

    def select(self, names: Sequence[str] = ()) -> list[Scenario]:
        """Scenarios by name in the given order; when ``names`` is empty every scenario
        but the fault-type presets (``scenarios.default_selection``); each checked
        against the engine parameters (:meth:`check`).

        Raises
        ------
        ConfigError
            An unknown name, a name given twice, or a scenario that takes a parameter
            out of its range.
        """
        no_duplicates(list(names), "scenario")
        chosen = resolve(list(names) if names else default_selection(self.scenarios),
                         self.scenarios)
        self.check(chosen)
        return chosen

    def check(self, scenarios: Sequence[Scenario]) -> None:
        """Refuse, before any simulation, a scenario whose fault factors take an engine
        parameter out of its range with these parameters (the message names the
        scenario, its field, the parameter, its range and the config file).

        Raises
        ------
        ConfigError
            As :meth:`Scenario.parameters`, naming :attr:`source`.
        """
        for s in scenarios:
            try:
                s.parameters(self.params)
            except ConfigError as exc:
                origin = self._origin(s)
                text = str(exc).split(": ", 1)[-1] if "scenarios." in origin else str(exc)
                raise ConfigError(f"{origin}{text}") from None

    def _origin(self, scenario: Scenario) -> str:
        if self.source == "defaults" or scenario.name not in self.config.get("scenarios", {}):
            return "" if self.source == "defaults" else f"{self.source} (parameters): "
        return f"{self.source}: scenarios.{scenario.name}: "

    def meta(self, scenarios: Sequence[Scenario]) -> dict[str, Any]:
        """The provenance a report records: versions, seeds, scenarios, parameters."""
        versions = {}
        for pkg in RECORDED_PACKAGES:
            try:
                versions[pkg] = md.version(pkg)
            except md.PackageNotFoundError:  # pragma: no cover - all are dependencies
                versions[pkg] = "not installed"
        return {
            "version": __version__,
            "package_versions": versions,
            "seeds": {s.name: s.seed for s in scenarios},
            "scenarios": [s.to_dict() for s in scenarios],
            "parameters": self.params.table(),
            "zone_table": self.inference.zone_table,
            "likelihood": dict(self.inference.likelihood),
        }


#: Allowed range of a sensor gain [-].
SENSOR_GAIN_RANGE = (0.05, 20.0)


def _sensor_gains(table: Any, where: str) -> dict[str, float]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: expected a table of component = gain, got "
                          f"{type(table).__name__}")
    check_keys(table, COMPONENTS, where)
    return {c: number(table[c], f"{where}.{c}", *SENSOR_GAIN_RANGE)
            for c in COMPONENTS if c in table}


@dataclass(frozen=True)
class Calibration:
    """The ``[calibration]`` table ``enginehealth calibrate`` writes.

    Attributes
    ----------
    engine : str
        The engine's identity.
    date : str
        Calibration date (ISO 8601).
    records : tuple[str, ...]
        The records calibrated on (path, speed, load).
    parameters : tuple[str, ...]
        The parameters fitted (their source reads "calibrated from ...").
    spread : dict[str, tuple[float, ...]]
        Component -> the twin's level spread [log units], overall then the 16 sectors
        (``calibration.fit.twin_spread``): the level tests against the twin allow for it.
    """

    engine: str
    date: str
    records: tuple[str, ...] = ()
    parameters: tuple[str, ...] = ()
    spread: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    near: tuple[tuple[float, Mapping[str, tuple[float, ...]]], ...] = ()

    def spread_at(self, rpm: float) -> Mapping[str, tuple[float, ...]]:
        """The twin's level spread for a record at ``rpm``: the one measured at a
        calibration speed within :data:`NEAR_FRACTION` of it (the closest), else
        :attr:`spread` (what the parameters left at their prior may move)."""
        close = [(abs(r - rpm), sd) for r, sd in self.near if abs(r - rpm) <= NEAR_FRACTION * r]
        return min(close, key=lambda t: t[0])[1] if close else self.spread

    @classmethod
    def from_table(cls, table: Any, where: str) -> Calibration:
        """Read and check the table.

        Raises
        ------
        ConfigError
            A missing or unknown key, or a value of the wrong type.
        """
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where}: expected a table, got {type(table).__name__}")
        check_keys(table, ("engine", "date", "records", "parameters", "spread",
                           "near_spread"), where)
        for key in ("engine", "date"):
            if not isinstance(table.get(key), str) or not table[key].strip():
                raise ConfigError(f"{where}.{key}: expected a text, got {table.get(key)!r}")
        lists = {}
        for key in ("records", "parameters"):
            value = table.get(key, [])
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise ConfigError(f"{where}.{key}: expected a list of texts")
            lists[key] = tuple(value)
        spread = table.get("spread", {})
        if not isinstance(spread, Mapping):
            raise ConfigError(f"{where}.spread: expected a table of component = [17 numbers]")
        check_keys(spread, COMPONENTS, f"{where}.spread")
        levels = {}
        for c, values in spread.items():
            if not isinstance(values, list) or len(values) != 17:
                raise ConfigError(f"{where}.spread.{c}: expected 17 numbers (overall, then "
                                  "the 16 sectors)")
            levels[c] = tuple(number(v, f"{where}.spread.{c}", 0.0, 10.0) for v in values)
        return cls(table["engine"], table["date"], lists["records"], lists["parameters"],
                   levels, _near_spread(table.get("near_spread", {}), f"{where}.near_spread"))


#: A record within this fraction of a calibration speed is judged with the twin's spread
#: measured there (the speed tolerance of a record baseline, ``assess``).
NEAR_FRACTION = 0.05


def _near_spread(table: Any, where: str
                 ) -> tuple[tuple[float, Mapping[str, tuple[float, ...]]], ...]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: expected a table with rpm = [...] and component = "
                          "[[17 numbers], ...]")
    check_keys(table, ("rpm", *COMPONENTS), where)
    rpms = table.get("rpm", [])
    if not isinstance(rpms, list):
        raise ConfigError(f"{where}.rpm: expected a list of speeds")
    speeds = [number(r, f"{where}.rpm", 1.0, 20_000.0) for r in rpms]
    out = []
    for k, rpm in enumerate(speeds):
        levels = {}
        for c in COMPONENTS:
            rows = table.get(c)
            if rows is None:
                continue
            if not isinstance(rows, list) or len(rows) != len(speeds) or not isinstance(
                    rows[k], list) or len(rows[k]) != 17:
                raise ConfigError(f"{where}.{c}: expected one list of 17 numbers per speed")
            levels[c] = tuple(number(v, f"{where}.{c}", 0.0, 10.0) for v in rows[k])
        out.append((rpm, levels))
    return tuple(out)


def no_duplicates(names: Sequence[str], what: str) -> None:
    """Refuse a name given twice (``report medium-rpm medium-rpm``)."""
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise ConfigError(f"{what} {n!r} is given more than once")
        seen.add(n)


__all__ = ["RECORDED_PACKAGES", "SENSOR_GAIN_RANGE", "Calibration", "Project",
           "no_duplicates"]
