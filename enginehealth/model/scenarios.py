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
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from enginehealth.config import check_keys, closest, number
from enginehealth.errors import ConfigError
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


@dataclass(frozen=True)
class Scenario:
    """One operating case.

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
    """

    name: str
    description: str
    rpm: float
    load: float = 0.75
    piston_damping_factor: float = 1.0
    crankshaft_damping_factor: float = 1.0
    piston_clearance_factor: float = 1.0
    bearing_clearance_factor: float = 1.0
    piston_noise_rms_n: float = 0.0
    piston_noise_start_deg: float = 135.0
    piston_noise_end_deg: float = 360.0
    piston_slap_force_n: float = 0.0
    piston_slap_deg: tuple[float, ...] = ()
    crank_spike_torque_n_m: float = 0.0
    crank_spike_deg: tuple[float, ...] = ()
    seed: int = 0
    baseline: str = ""

    @property
    def healthy(self) -> bool:
        """True when no damping is degraded and no fault excitation is present."""
        return (self.piston_damping_factor == 1.0 and self.crankshaft_damping_factor == 1.0
                and self.piston_clearance_factor == 1.0
                and self.bearing_clearance_factor == 1.0
                and self.piston_noise_rms_n == 0.0 and self.piston_slap_force_n == 0.0
                and self.crank_spike_torque_n_m == 0.0)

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
        return Scenario(f"{self.name}.healthy",
                        f"healthy engine at {self.rpm:g} rpm and load {self.load:g} "
                        f"(baseline of {self.name})", rpm=self.rpm, load=self.load)

    def parameters(self, base: ParameterSet) -> ParameterSet:
        """``base`` with this scenario's damping degradation and wear applied."""
        pf, cf = self.piston_damping_factor, self.crankshaft_damping_factor
        return base.with_overrides({
            "piston": {
                "piston_damping_n_s_m": base["piston_damping_n_s_m"] * pf,
                "skirt_damping_n_s_m": base["skirt_damping_n_s_m"] * pf,
                "skirt_clearance_m": base["skirt_clearance_m"] * self.piston_clearance_factor,
            },
            "crankshaft": {
                "crank_damping_n_m_s_rad": base["crank_damping_n_m_s_rad"] * cf,
                "bearing_damping_n_s_m": base["bearing_damping_n_s_m"] * cf,
                "bearing_clearance_m": (base["bearing_clearance_m"]
                                        * self.bearing_clearance_factor),
            },
        }, where=f"scenario {self.name}")

    def operating(self) -> dict[str, float]:
        """Operating and fault-excitation entries of ``p`` (seeded, deterministic)."""
        rng = np.random.default_rng(self.seed)
        lo, hi = NOISE_BAND_HZ
        freqs = np.exp(rng.uniform(math.log(lo), math.log(hi), N_NOISE_TONES))
        phases = rng.uniform(0.0, 2.0 * math.pi, N_NOISE_TONES)
        op: dict[str, float] = {
            "rpm": self.rpm, "load": self.load,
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

    def to_dict(self) -> dict[str, Any]:
        """Plain fields, for reports."""
        d = asdict(self)
        d["piston_slap_deg"] = list(self.piston_slap_deg)
        d["crank_spike_deg"] = list(self.crank_spike_deg)
        return d


def _slots_even(angles: tuple[float, ...], slots: int, where: str) -> None:
    if angles and slots % len(angles) != 0:
        raise ConfigError(f"{where}: {len(angles)} angles given; the model has {slots} slots, "
                          f"so give a number of angles that divides {slots}")


# Ranges of every numeric field: (lo, hi, lo_open).
_RANGES: dict[str, tuple[float, float]] = {
    "rpm": RPM_RANGE,
    "load": (0.0, 1.0),
    "piston_damping_factor": (0.01, 2.0),
    "crankshaft_damping_factor": (0.01, 2.0),
    "piston_clearance_factor": (0.5, 5.0),
    "bearing_clearance_factor": (0.5, 5.0),
    "piston_noise_rms_n": (0.0, 5000.0),
    "piston_noise_start_deg": (0.0, 360.0),
    "piston_noise_end_deg": (0.0, 360.0),
    "piston_slap_force_n": (0.0, 20000.0),
    "crank_spike_torque_n_m": (0.0, 500.0),
}


def scenario_from_table(name: str, table: Mapping[str, Any], where: str) -> Scenario:
    """Build and validate a :class:`Scenario` from a TOML table (``where`` names its origin)."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: expected a table of scenario fields, got "
                          f"{type(table).__name__} {table!r}")
    if not SAFE_NAME.fullmatch(name):
        raise ConfigError(f"{where}: scenario name {name!r} must be a plain folder name: "
                          "letters, digits, '-', '_' or '.', not starting with '.'")
    allowed = [f.name for f in fields(Scenario) if f.name != "name"]
    check_keys(table, allowed, where)
    if "rpm" not in table:
        raise ConfigError(f"{where}: missing required key 'rpm' (allowed range "
                          f"[{RPM_RANGE[0]:g}, {RPM_RANGE[1]:g}] rev/min)")
    kw: dict[str, Any] = {"name": name}
    for key, value in table.items():
        k_where = f"{where}.{key}"
        if key in _RANGES:
            lo, hi = _RANGES[key]
            kw[key] = number(value, k_where, lo, hi)
        elif key in ("piston_slap_deg", "crank_spike_deg"):
            if not isinstance(value, list):
                raise ConfigError(f"{k_where}: expected a list of crank angles in degrees, "
                                  f"got {type(value).__name__} {value!r}")
            kw[key] = tuple(number(v, f"{k_where}[{i}]", 0.0, 720.0)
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
    start = kw.get("piston_noise_start_deg", 135.0)
    end = kw.get("piston_noise_end_deg", 360.0)
    if not start < end:
        raise ConfigError(f"{where}: piston_noise_start_deg ({start:g}) must be below "
                          f"piston_noise_end_deg ({end:g})")
    for force, angles in (("piston_slap_force_n", "piston_slap_deg"),
                          ("crank_spike_torque_n_m", "crank_spike_deg")):
        if kw.get(force, 0.0) > 0.0 and not kw.get(angles):
            raise ConfigError(f"{where}: {force} = {kw[force]:g} needs the crank angles to "
                              f"apply it at: give {angles} = [deg, ...] (0..720)")
    _slots_even(kw.get("piston_slap_deg", ()), N_PISTON_SLAPS, f"{where}.piston_slap_deg")
    _slots_even(kw.get("crank_spike_deg", ()), N_CRANK_SPIKES, f"{where}.crank_spike_deg")
    return Scenario(**kw)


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
    )
}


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
