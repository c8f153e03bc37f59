"""Operating scenarios declared as data: speed, load, damping degradation, fault excitation.

The five presets reproduce the source study (domain.md §6). A user scenario is a TOML
table with the same fields::

    [scenarios.worn-piston-idle]
    description = "piston damping at 40 %, near idle"
    rpm = 900
    load = 0.3
    piston_damping_factor = 0.4
    piston_noise_rms_n = 150
    seed = 7

A scenario changes numbers in ``p`` only: the expression graph, and so the integrator,
is shared by all of them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import MISSING, Field, asdict, dataclass, field, fields
from typing import Any

import numpy as np

from enginehealth.config import check_keys, closest, number
from enginehealth.cycle import CYCLE_DEG
from enginehealth.errors import ConfigError
from enginehealth.model.cylinder import N_SCATTER_CYCLES
from enginehealth.model.engine import (
    N_CRANK_SPIKES,
    N_NOISE_TONES,
    N_PISTON_SLAPS,
)
from enginehealth.model.parameters import ParameterSet

#: Frequency band of the seeded "rough contact" noise tones [Hz]: broadband over the
#: ISO band's upper part and into the piston's first structural mode.
NOISE_BAND_HZ = (150.0, 2500.0)
RPM_RANGE = (300.0, 2600.0)   # TF85: idle ~775 rpm on analogues, rated 2200 rpm; margin both ways
#: A scenario name becomes the folder DIR/<scenario>/: no separators, no leading dot.
SAFE_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")
#: Longest scenario (and record) name [characters]; the healthy twin the tool makes of a
#: faulty scenario adds ``.healthy`` to it, file systems allow 255 bytes.
MAX_NAME_LENGTH = 100
#: Names a report writes at the top of its directory: no scenario or record may take
#: them (its folder would collide with the report's own file). Names starting with a
#: dot (the manifest, staging) are refused by :data:`SAFE_NAME` already.
RESERVED_NAMES: frozenset[str] = frozenset({"summary.csv", "fmea.md"})


#: Crank-angle range of the scripted pulse angles [deg]: the 720-degree cycle.
ANGLE_RANGE_DEG = (0.0, CYCLE_DEG)
#: User scenario names may not end so: the healthy twin of scenario ``x`` is ``x.healthy``.
TWIN_SUFFIX = ".healthy"
#: Second entropy word of the seed of the combustion scatter draws: they come from
#: ``numpy.random.default_rng([seed, SCATTER_STREAM])``, a stream of their own, so the
#: noise tones drawn from ``default_rng(seed)`` are the same with or without scatter.
SCATTER_STREAM = 1


def _number(default: Any, lo: float, hi: float, unit: str, *, healthy: float | None = None,
            sweep: bool = False, source: str = "") -> Any:
    """A numeric scenario field with its allowed range [lo, hi] and unit (``default``
    MISSING: required); ``healthy`` is its value on a healthy engine (fault fields only);
    ``sweep`` makes it a sweep axis; ``source`` where its typical values come from
    (``literature: ...`` or ``estimate: ...``), where the field needs one."""
    return field(default=default, metadata={"range": (lo, hi), "unit": unit,
                                            "healthy": healthy, "sweep": sweep,
                                            "source": source})


@dataclass(frozen=True)
class Scenario:
    """One operating case; every field is validated on construction.

    The numeric fields carry their allowed range, unit and (for faults) healthy value as
    field metadata (:func:`numeric_fields`, :func:`fault_fields`, :func:`sweep_fields`):
    the TOML reader, ``healthy``, the sweep grid and the sweep's command-line options all
    derive from it, so a new fault factor is one field here plus its use in
    :meth:`parameters` or :meth:`operating`.

    Attributes
    ----------
    name : str
        Identifier used on the command line and as the output folder name.
    description : str
        One line for reports.
    rpm : float
        Governed crank speed [rev/min], within ``RPM_RANGE``.
    load : float
        Fuel fraction of full load [-], 0..1.
    piston_damping_factor, crankshaft_damping_factor : float
        Damping degradation, 0.01..2 (1 = healthy, 0.3 = 70 % of the damping lost). The
        piston factor multiplies the piston's axial and skirt oil-film damping
        (``piston_damping_n_s_m``, ``skirt_damping_n_s_m``), the crankshaft factor its
        torsional and main-bearing damping (``crank_damping_n_m_s_rad``,
        ``bearing_damping_n_s_m``).
    piston_clearance_factor, bearing_clearance_factor : float
        Wear: multiplies the skirt-to-liner / main-bearing clearance, 0.5..5.
    backlash_factor : float
        Timing-gear wear: multiplies the backlash (``backlash_m``), 0.5..5 (the service
        limit of small Yanmar marine diesels is 2-3 x the new backlash, domain.md §2).
        The oil film's squeeze law in the backlash is the wear's too: the centre damping
        ``oil_squeeze_damping_n_s_m`` follows ``(h_c / h_c')^3`` of the new half gap
        ``h_c'`` (:data:`SQUEEZE_FILM_PARAMETERS`), so the film at a flank is unchanged.
        Gear rattle is not scripted: the teeth cross the wider gap under the cam's
        torque reversals and strike the flanks.
    valve_clearance_excess_mm : float
        Valve clearance beyond the correct setting [mm], 0..1 (both valves): added to
        ``valve_lash_m``, the free gap between rocker tip and valve stem. The valve then
        opens later and closes earlier, by the cam angle over which the lift rises by the
        lash over the rocker ratio, and the rocker tip strikes the stem and the valve the
        seat at the cam's speed there (opening and closing impact).
    valve_spring_stiffness_factor, valve_spring_preload_factor : float
        Valve-spring fatigue (or a broken coil): multiply the spring rate
        (``valve_spring_stiffness_n_m``) and the installed preload
        (``valve_spring_preload_n``) of both valves, 0.1..1.5 and 0.05..1.5. Above the
        speed where the spring force falls below the valve train's inertia force at the
        cam's deceleration the valve leaves the cam (float) and returns with an impact.
    piston_noise_rms_n : float
        Rough piston/liner contact force noise [N RMS], lateral, applied from
        ``piston_noise_start_deg`` to ``piston_noise_end_deg`` of every revolution.
    piston_slap_force_n : float
        Peak [N] of a lateral slap pulse at each angle in ``piston_slap_deg`` (0..720), an
        optional scripted excitation on top of the slap the clearance produces itself.
    crank_spike_torque_n_m : float
        Peak [N m] of a bearing-knock torque spike at each angle in ``crank_spike_deg``.
    seed : int
        Seed of the noise tones' frequencies and phases; recorded in every report.
    baseline : str
        Healthy scenario at the same speed used as anomaly baseline; "" = itself when
        healthy, otherwise a healthy twin at the same speed and load.
    combustion_cov : float
        Cycle-to-cycle scatter of combustion: coefficient of variation of the heat
        released per cycle [-], 0..0.1 (0 = every cycle the same, the default). It
        multiplies the cycle's combustion pressure rise (``cylinder.cylinder_pressure``),
        so it is about the CoV of IMEP; the peak pressure scatters about half as much.
        A healthy four-stroke diesel: 0.01-0.03 (literature, Heywood 2018 ch. 9). Not a
        fault: a healthy engine scatters, and ``healthy`` ignores it; the healthy twin
        (:meth:`healthy_twin`, a default baseline) is the mean engine, without scatter.
    combustion_timing_sd_deg : float
        Standard deviation of the start of combustion from cycle to cycle [crank deg],
        0..3 (0 = none, the default); healthy diesel 0.2-0.5 deg (estimate). The draws
        of both are seeded by ``seed`` (:meth:`operating`) and independent.

    Raises
    ------
    ConfigError
        A value outside its range (the message quotes it and the range), an unsafe name,
        a noise window that ends before it starts, a force without angles, angles the
        model's slots cannot hold.
    """

    name: str
    description: str
    rpm: float = _number(MISSING, *RPM_RANGE, "rev/min", sweep=True)
    load: float = _number(0.75, 0.0, 1.0, "fraction of full load", sweep=True)
    piston_damping_factor: float = _number(1.0, 0.01, 2.0, "x healthy", healthy=1.0,
                                           sweep=True)
    crankshaft_damping_factor: float = _number(1.0, 0.01, 2.0, "x healthy", healthy=1.0,
                                               sweep=True)
    piston_clearance_factor: float = _number(1.0, 0.5, 5.0, "x healthy", healthy=1.0,
                                             sweep=True)
    bearing_clearance_factor: float = _number(1.0, 0.5, 5.0, "x healthy", healthy=1.0,
                                              sweep=True)
    backlash_factor: float = _number(1.0, 0.5, 5.0, "x healthy", healthy=1.0, sweep=True)
    valve_clearance_excess_mm: float = _number(0.0, 0.0, 1.0, "mm beyond the setting",
                                               healthy=0.0, sweep=True)
    valve_spring_stiffness_factor: float = _number(1.0, 0.1, 1.5, "x healthy", healthy=1.0,
                                                   sweep=True)
    valve_spring_preload_factor: float = _number(1.0, 0.05, 1.5, "x healthy", healthy=1.0,
                                                 sweep=True)
    piston_noise_rms_n: float = _number(0.0, 0.0, 5000.0, "N RMS", healthy=0.0)
    piston_noise_start_deg: float = _number(135.0, 0.0, 360.0, "deg of each revolution")
    piston_noise_end_deg: float = _number(360.0, 0.0, 360.0, "deg of each revolution")
    piston_slap_force_n: float = _number(0.0, 0.0, 20000.0, "N", healthy=0.0)
    piston_slap_deg: tuple[float, ...] = ()
    crank_spike_torque_n_m: float = _number(0.0, 0.0, 500.0, "N m", healthy=0.0)
    crank_spike_deg: tuple[float, ...] = ()
    seed: int = 0
    baseline: str = ""
    combustion_cov: float = _number(
        0.0, 0.0, 0.1, "CoV of the heat released per cycle",
        source="literature: COV of IMEP 1-3 % for a healthy four-stroke diesel (Heywood, "
               "Internal Combustion Engine Fundamentals, 2nd ed. 2018, ch. 9, cyclic "
               "variability; diesels vary less than spark-ignition engines); 0.1 is a "
               "misfiring engine")
    combustion_timing_sd_deg: float = _number(
        0.0, 0.0, 3.0, "crank deg (standard deviation of the start of combustion)",
        source="estimate: 0.2-0.5 deg for a healthy direct-injection diesel, whose "
               "ignition follows the injection timing closely")

    def __post_init__(self) -> None:
        where = f"scenario {self.name!r}"
        if not isinstance(self.name, str) or not SAFE_NAME.fullmatch(self.name):
            raise ConfigError(f"{where}: name must be a plain folder name: letters, digits, "
                              "'-', '_' or '.', not starting with '.'")
        check_name(self.name.removesuffix(TWIN_SUFFIX), "scenario")
        for f in numeric_fields():
            value = getattr(self, f.name)
            lo, hi = f.metadata["range"]
            if (isinstance(value, bool) or not isinstance(value, int | float)
                    or not lo <= value <= hi):  # NaN fails the comparison too
                raise ConfigError(f"{where}: {f.name} = {value!r} is outside the allowed "
                                  f"range [{lo:g}, {hi:g}] ({f.metadata['unit']})")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"{where}: seed = {self.seed!r} must be a non-negative integer")
        if not self.piston_noise_start_deg < self.piston_noise_end_deg:
            raise ConfigError(f"{where}: piston_noise_start_deg "
                              f"({self.piston_noise_start_deg:g}) must be below "
                              f"piston_noise_end_deg ({self.piston_noise_end_deg:g})")
        lo, hi = ANGLE_RANGE_DEG
        for force, angles, slots in (
                ("piston_slap_force_n", "piston_slap_deg", N_PISTON_SLAPS),
                ("crank_spike_torque_n_m", "crank_spike_deg", N_CRANK_SPIKES)):
            values = getattr(self, angles)
            for i, v in enumerate(values):
                if not lo <= v <= hi:
                    raise ConfigError(f"{where}: {angles}[{i}] = {v!r} is outside the allowed "
                                      f"range [{lo:g}, {hi:g}] (deg)")
            if getattr(self, force) > 0.0 and not values:
                raise ConfigError(f"{where}: {force} = {getattr(self, force):g} needs the "
                                  f"crank angles to apply it at: give {angles} = [deg, ...] "
                                  "(0..720)")
            _slots_even(values, slots, f"{where}: {angles}")

    @property
    def healthy(self) -> bool:
        """True when every fault field (:func:`fault_fields`) has its healthy value."""
        return all(getattr(self, f.name) == f.metadata["healthy"] for f in fault_fields())

    @property
    def baseline_name(self) -> str:
        """Name of the healthy reference scenario: ``baseline`` when set, else itself when
        healthy, else its healthy twin (:meth:`healthy_twin`)."""
        if self.baseline:
            return self.baseline
        return self.name if self.healthy else self.healthy_twin().name

    def healthy_twin(self) -> Scenario:
        """The healthy engine at this scenario's speed and load: the baseline a faulty
        scenario gets when none is named."""
        return Scenario(f"{self.name}{TWIN_SUFFIX}",
                        f"healthy engine at {self.rpm:g} rpm and load {self.load:g} "
                        f"(baseline of {self.name})", rpm=self.rpm, load=self.load)

    def parameters(self, base: ParameterSet) -> ParameterSet:
        """``base`` with this scenario's damping degradation and wear applied.

        Raises
        ------
        ConfigError
            A factor takes a parameter out of its range; the message names the
            scenario, the field and its value, the parameter, what it would become and
            its range.
        """
        overrides: dict[str, dict[str, float]] = {}
        for group, name, factor in SCALED_PARAMETERS:
            value = getattr(self, factor)
            old = base.param(name)
            new = old.value * value
            if not old.lo <= new <= old.hi:
                hint = ""
                if old.value > 0:
                    f_lo, f_hi = field_range(factor)
                    lo, hi = max(f_lo, old.lo / old.value), min(f_hi, old.hi / old.value)
                    hint = (f": give a {factor} from {lo:.3g} to {hi:.3g} with these "
                            "parameters" if lo <= hi else "")
                raise ConfigError(
                    f"scenario {self.name!r}: {factor} = {value:g} makes {group}.{name} = "
                    f"{old.value:g} x {value:g} = {new:g}, outside its allowed range "
                    f"[{old.lo:g}, {old.hi:g}]{hint}")
            overrides.setdefault(group, {})[name] = new
        for group, name, added, per_unit in ADDED_PARAMETERS:
            value = getattr(self, added)
            old = base.param(name)
            new = old.value + value * per_unit
            if not old.lo <= new <= old.hi:
                raise ConfigError(
                    f"scenario {self.name!r}: {added} = {value:g} makes {group}.{name} = "
                    f"{old.value:g} + {value * per_unit:g} = {new:g}, outside its allowed "
                    f"range [{old.lo:g}, {old.hi:g}]")
            if value != 0.0:
                overrides.setdefault(group, {})[name] = new
        for group, name, gap, film in SQUEEZE_FILM_PARAMETERS:
            new_gap = overrides.get(group, {}).get(gap, base[gap])
            if new_gap != base[gap]:
                ratio = (0.5 * base[gap] + base[film]) / (0.5 * new_gap + base[film])
                overrides.setdefault(group, {})[name] = base[name] * ratio ** 3
        return base.with_overrides(overrides, where=f"scenario {self.name}")

    def operating(self) -> dict[str, float]:
        """Operating and fault-excitation entries of ``p`` (seeded, deterministic)."""
        rng = np.random.default_rng(self.seed)
        lo, hi = NOISE_BAND_HZ
        freqs = np.exp(rng.uniform(math.log(lo), math.log(hi), N_NOISE_TONES))
        phases = rng.uniform(0.0, 2.0 * math.pi, N_NOISE_TONES)
        op: dict[str, float] = {
            "rpm": self.rpm, "load": self.load,
            **self.scatter_operating(),
            "piston_noise_rms_n": self.piston_noise_rms_n,
            "piston_noise_start_deg": self.piston_noise_start_deg,
            "piston_noise_end_deg": self.piston_noise_end_deg,
            "piston_slap_force_n": 0.0, "crank_spike_torque_n_m": 0.0,
        }
        for k in range(N_NOISE_TONES):
            op[f"noise_tone{k}_hz"] = float(freqs[k])
            op[f"noise_tone{k}_phase_rad"] = float(phases[k])
        # unused slots keep zero amplitude by pointing repeated pulses at the same angle
        # with the force split evenly, so the number of angles does not change the peak
        slaps = self.piston_slap_deg
        for k in range(N_PISTON_SLAPS):
            op[f"piston_slap{k}_deg"] = float(slaps[k % len(slaps)]) if slaps else 0.0
        if slaps:
            op["piston_slap_force_n"] = self.piston_slap_force_n * len(slaps) / N_PISTON_SLAPS
        spikes = self.crank_spike_deg
        for k in range(N_CRANK_SPIKES):
            op[f"crank_spike{k}_deg"] = float(spikes[k % len(spikes)]) if spikes else 0.0
        if spikes:
            op["crank_spike_torque_n_m"] = (self.crank_spike_torque_n_m * len(spikes)
                                            / N_CRANK_SPIKES)
        return op

    def scatter_draws(self) -> tuple[np.ndarray, np.ndarray]:
        """The standardised per-cycle draws of the combustion scatter (seeded).

        Returns
        -------
        dev, shift : ndarray
            ``N_SCATTER_CYCLES`` values each (cycle slot ``k``), from
            ``default_rng([seed, SCATTER_STREAM])``: Gaussian draws shifted and scaled to
            mean 0 and standard deviation 1 over the slots, so a run of all 64 cycles
            has exactly the set CoV and timing spread; a shorter record samples them.
            ``dev`` is the heat-release draw, ``shift`` the timing draw.
        """
        rng = np.random.default_rng([self.seed, SCATTER_STREAM])
        z = rng.standard_normal((2, N_SCATTER_CYCLES))
        z = (z - z.mean(axis=1, keepdims=True)) / z.std(axis=1, keepdims=True)
        return z[0], z[1]

    def scatter_operating(self) -> dict[str, float]:
        """The combustion-scatter entries of ``p`` (``cylinder.SCATTER_DEFAULTS``)."""
        dev, shift = self.scatter_draws()
        op = {"combustion_cov": float(self.combustion_cov),
              "combustion_timing_sd_deg": float(self.combustion_timing_sd_deg)}
        op.update({f"combustion_dev{k}": float(v) for k, v in enumerate(dev)})
        op.update({f"combustion_shift{k}": float(v) for k, v in enumerate(shift)})
        return op

    def to_dict(self) -> dict[str, Any]:
        """Plain fields, for reports."""
        d = asdict(self)
        d["piston_slap_deg"] = list(self.piston_slap_deg)
        d["crank_spike_deg"] = list(self.crank_spike_deg)
        return d


#: The engine parameters a scenario scales: (group, parameter, scenario field); each is
#: the base value times the field, so its extremes over a set of field values are
#: reached at the field's extremes.
SCALED_PARAMETERS: tuple[tuple[str, str, str], ...] = (
    ("piston", "piston_damping_n_s_m", "piston_damping_factor"),
    ("piston", "skirt_damping_n_s_m", "piston_damping_factor"),
    ("piston", "skirt_clearance_m", "piston_clearance_factor"),
    ("crankshaft", "crank_damping_n_m_s_rad", "crankshaft_damping_factor"),
    ("crankshaft", "bearing_damping_n_s_m", "crankshaft_damping_factor"),
    ("crankshaft", "bearing_clearance_m", "bearing_clearance_factor"),
    ("timing_gear", "backlash_m", "backlash_factor"),
    ("valve_train", "valve_spring_stiffness_n_m", "valve_spring_stiffness_factor"),
    ("valve_train", "valve_spring_preload_n", "valve_spring_preload_factor"),
)
#: Engine parameters a scenario adds to: (group, parameter, scenario field, parameter
#: units per field unit); the base value plus the field times the factor.
ADDED_PARAMETERS: tuple[tuple[str, str, str, float], ...] = (
    ("valve_train", "valve_lash_m", "valve_clearance_excess_mm", 1e-3),
)
#: Oil-film damping that follows a scaled clearance by the Reynolds squeeze law:
#: (group, damping parameter, clearance parameter, minimum-film parameter). The damping
#: is ``mu b L^3 / h^3`` at the centre film ``h = gap / 2 + film_min``; wear changes
#: ``h``, not the oil or the land (``smooth.squeeze_factor``).
SQUEEZE_FILM_PARAMETERS: tuple[tuple[str, str, str, str], ...] = (
    ("timing_gear", "oil_squeeze_damping_n_s_m", "backlash_m", "mesh_film_min_m"),
)


def check_name(name: str, what: str) -> None:
    """Refuse a scenario or record name longer than :data:`MAX_NAME_LENGTH` or equal
    to one of :data:`RESERVED_NAMES` (the report's own files).

    Raises
    ------
    ConfigError
        Naming ``what`` (``"scenario"``, ``"record"``), the name and the rule.
    """
    if len(name) > MAX_NAME_LENGTH:
        raise ConfigError(f"{what} name {name[:40]!r}... has {len(name)} characters; at most "
                          f"{MAX_NAME_LENGTH} are allowed (it names the output folder)")
    if name.lower() in RESERVED_NAMES:
        raise ConfigError(f"{what} name {name!r} is the name of a file the report writes "
                          f"itself ({', '.join(sorted(RESERVED_NAMES))}); choose another")


def _slots_even(angles: tuple[float, ...], slots: int, where: str) -> None:
    if angles and slots % len(angles) != 0:
        raise ConfigError(f"{where}: {len(angles)} angles given; the model has {slots} slots, "
                          f"so give a number of angles that divides {slots}")


def numeric_fields() -> tuple[Field[Any], ...]:
    """The numeric fields of :class:`Scenario` (metadata: ``range``, ``unit``, ...)."""
    return tuple(f for f in fields(Scenario) if "range" in f.metadata)


def fault_fields() -> tuple[Field[Any], ...]:
    """The fields that describe a fault (metadata ``healthy``: the healthy value)."""
    return tuple(f for f in numeric_fields() if f.metadata["healthy"] is not None)


def sweep_fields() -> tuple[Field[Any], ...]:
    """The fields a sweep can vary: speed, load and the fault factors."""
    return tuple(f for f in numeric_fields() if f.metadata["sweep"])


def sweep_option(axis: str) -> str:
    """The command-line option of a sweep axis: ``piston_damping_factor`` ->
    ``--piston-damping`` (here, beside the fields, so that the command line builds its
    options without importing a job)."""
    return "--" + axis.removesuffix("_factor").replace("_", "-")


def field_range(name: str) -> tuple[float, float]:
    """Allowed range [lo, hi] of the numeric field ``name``."""
    for f in numeric_fields():
        if f.name == name:
            return f.metadata["range"]
    raise KeyError(f"Scenario has no numeric field {name!r}")


def healthy_value(name: str) -> float:
    """Healthy value of the numeric field ``name`` (a fault field's ``healthy``
    metadata, else its default: the value a sweep axis keeps when not given)."""
    for f in numeric_fields():
        if f.name == name:
            return f.metadata["healthy"] if f.metadata["healthy"] is not None else f.default
    raise KeyError(f"Scenario has no numeric field {name!r}")


def scenario_from_table(name: str, table: Mapping[str, Any], where: str) -> Scenario:
    """Build and validate a :class:`Scenario` from a TOML table (``where`` names its origin)."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: expected a table of scenario fields, got "
                          f"{type(table).__name__} {table!r}")
    if not SAFE_NAME.fullmatch(name):
        raise ConfigError(f"{where}: scenario name {name!r} must be a plain folder name: "
                          "letters, digits, '-', '_' or '.', not starting with '.'")
    check_name(name, f"{where}: scenario")
    if name.endswith(TWIN_SUFFIX):
        raise ConfigError(f"{where}: scenario name {name!r} may not end in {TWIN_SUFFIX!r}: "
                          f"that names the healthy twin the tool makes for a faulty "
                          f"scenario {name.removesuffix(TWIN_SUFFIX)!r}")
    allowed = [f.name for f in fields(Scenario) if f.name != "name"]
    check_keys(table, allowed, where)
    if "rpm" not in table:
        raise ConfigError(f"{where}: missing required key 'rpm' (allowed range "
                          f"[{RPM_RANGE[0]:g}, {RPM_RANGE[1]:g}] rev/min)")
    ranges = {f.name: f.metadata["range"] for f in numeric_fields()}
    kw: dict[str, Any] = {"name": name}
    for key, value in table.items():
        k_where = f"{where}.{key}"
        if key in ranges:
            lo, hi = ranges[key]
            kw[key] = number(value, k_where, lo, hi)
        elif key in ("piston_slap_deg", "crank_spike_deg"):
            if not isinstance(value, list):
                raise ConfigError(f"{k_where}: expected a list of crank angles in degrees, "
                                  f"got {type(value).__name__} {value!r}")
            kw[key] = tuple(number(v, f"{k_where}[{i}]", *ANGLE_RANGE_DEG)
                            for i, v in enumerate(value))
        elif key == "seed":
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(f"{k_where}: expected a non-negative integer, got {value!r}")
            kw[key] = value
        elif key in ("description", "baseline"):
            if not isinstance(value, str):
                raise ConfigError(f"{k_where}: expected a string, got {value!r}")
            kw[key] = value
    kw.setdefault("description", f"user scenario {name}")
    try:
        return Scenario(**kw)
    except ConfigError as exc:  # "scenario 'x': key ..." -> "<file>: scenarios.x.key ..."
        raise ConfigError(f"{where}.{str(exc).split(': ', 1)[-1]}") from None


# --------------------------------------------------------------------------------------
# The five presets of the source study (domain.md §6).
# --------------------------------------------------------------------------------------
PRESETS: dict[str, Scenario] = {
    s.name: s for s in (
        Scenario("high-rpm", "healthy engine at rated speed, 2200 rpm", rpm=2200.0),
        Scenario("medium-rpm", "healthy engine at maximum-torque speed, 1600 rpm", rpm=1600.0),
        Scenario("low-rpm", "healthy engine at low speed, 1000 rpm", rpm=1000.0),
        Scenario(
            "piston-fault",
            "piston damping degraded to 30 % and skirt clearance doubled (worn skirt): "
            "rough piston/liner contact over 135-360 deg of each revolution and piston "
            "slap at thrust reversal, 1600 rpm",
            rpm=1600.0, piston_damping_factor=0.3, piston_clearance_factor=2.0,
            piston_noise_rms_n=150.0, seed=20240601, baseline="medium-rpm"),
        Scenario(
            "crankshaft-fault",
            "crankshaft damping degraded to 30 % and main-bearing clearance x2.5 "
            "(loosened bearing, poor lubrication): the journal knocks where the bearing "
            "load reverses, 1600 rpm",
            rpm=1600.0, crankshaft_damping_factor=0.3, bearing_clearance_factor=2.5,
            seed=20240602, baseline="medium-rpm"),
        # the fault types the physics adds (issue 13); none is scripted
        Scenario(
            "gear-backlash-wear",
            "timing-gear backlash worn to 3 x new (0.3 mm, the service limit of small "
            "Yanmar diesels): the teeth rattle across the gap under the cam's torque "
            "reversals, 1600 rpm",
            rpm=1600.0, backlash_factor=3.0, baseline="medium-rpm"),
        Scenario(
            "valve-clearance",
            "valve clearance 0.2 mm above its setting on both valves: later opening, "
            "earlier closing, the rocker striking the stem and the valve its seat, "
            "1600 rpm",
            rpm=1600.0, valve_clearance_excess_mm=0.2, baseline="medium-rpm"),
        Scenario(
            "spring-fatigue",
            "valve springs fatigued to 20 % of their rate and preload (a cracked or "
            "collapsed spring): the valves float over the cam nose at rated speed, "
            "2200 rpm",
            rpm=2200.0, valve_spring_stiffness_factor=0.2, valve_spring_preload_factor=0.2,
            baseline="high-rpm"),
    )
}
#: The five presets of the source study: what ``report`` runs when no name is given.
STUDY_PRESETS: tuple[str, ...] = (
    "high-rpm", "medium-rpm", "low-rpm", "piston-fault", "crankshaft-fault")
#: Presets of the fault types the model's physics adds (backlash wear, valve clearance,
#: spring fatigue): run by name (``enginehealth report gear-backlash-wear``), not by default.
FAULT_TYPE_PRESETS: tuple[str, ...] = tuple(n for n in PRESETS if n not in STUDY_PRESETS)


def default_selection(scenarios: Mapping[str, Scenario]) -> list[str]:
    """Names run when none is given: every scenario but :data:`FAULT_TYPE_PRESETS` (the
    five study presets and a config's own scenarios)."""
    return [n for n in scenarios if n not in FAULT_TYPE_PRESETS]


def load_scenarios(config: Mapping[str, Any] | None, where: str = "config") -> dict[str, Scenario]:
    """Presets plus the ``[scenarios.<name>]`` tables of a loaded config (users may not
    redefine a preset under its own name)."""
    scenarios = dict(PRESETS)
    table = (config or {}).get("scenarios", {})
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: 'scenarios' must be a table of [scenarios.<name>] tables, "
                          f"got {type(table).__name__} {table!r}")
    for name, body in table.items():
        if name in PRESETS:
            raise ConfigError(f"{where}: scenarios.{name}: a preset already has this name; "
                              "choose another")
        scenarios[name] = scenario_from_table(name, body, f"{where}: scenarios.{name}")
    for s in scenarios.values():
        if s.baseline and s.baseline not in scenarios:
            raise ConfigError(f"{where}: scenarios.{s.name}.baseline = {s.baseline!r} is not a "
                              f"known scenario{closest(s.baseline, scenarios)}")
    return scenarios


def resolve(names: list[str], scenarios: Mapping[str, Scenario]) -> list[Scenario]:
    """Scenarios by name, in the given order; unknown names raise with suggestions."""
    out = []
    for n in names:
        if n not in scenarios:
            raise ConfigError(f"unknown scenario {n!r}{closest(n, scenarios)}; known: "
                              f"{', '.join(scenarios)}")
        out.append(scenarios[n])
    return out
