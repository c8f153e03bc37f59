"""Section 5: measured detection rates of the whole ``assess`` path on a perturbed corpus.

A labelled corpus is simulated with the model (one
:class:`~enginehealth.model.runtime.Runtime` for every simulation), turned into CSV records
as a data logger on a real installation would write them, perturbed the ways real
installations differ from the model, and judged by the public ``assess`` API
(:func:`enginehealth.jobs.assess.assess_records`, many records per call, each against the
model's healthy engine at its speed). The same records are also judged by two
conventional methods, from the same summary rows:

* **ISO zone**: flag a component when its ISO 10816-3 zone is worse than its baseline's
  zone (``zone > baseline``), or, the plainest reading of the standard, when it is not
  zone A (``zone not A``);
* **RMS ratio**: flag a component when its ISO-band velocity RMS is at least
  :data:`RMS_RATIO_THRESHOLD` (1.25) times the baseline's.

Corpus (seeded; the seed is printed with the results)
------------------------------------------------------
* healthy engine at 1000, 1300, 1600, 2000, 2200 rpm and loads 0.5, 0.75, 1.0 (the model
  baseline runs at 0.75: a load other than the baseline's is part of the healthy corpus,
  as the ``assess`` command has no load input);
* piston fault: severity ``s`` moves each factor of the ``piston-fault`` preset (damping
  0.3, skirt clearance 2.0, rough-contact noise 150 N) the fraction ``s`` of the way from
  healthy, ``s`` = 0.25, 0.5, 0.75, 1.0 (1 = the preset, 0.5 = "half severity": damping
  0.65, clearance 1.5, noise 75 N);
* bearing fault: the same for the ``crankshaft-fault`` preset (crankshaft damping 0.3,
  main-bearing clearance 2.5);
* faults at 1600 rpm (the presets' speed) and at 2200 rpm (rated speed, where a ship's
  auxiliary generator runs), load 0.75;
* every case, healthy or faulty, runs an engine with a healthy level of cycle-to-cycle
  combustion scatter (``Scenario.combustion_cov``, ``combustion_timing_sd_deg``): a CoV
  of the heat released per cycle drawn uniformly from 1-3 % (:data:`SCATTER_COV_RANGE`;
  the COV of IMEP of a healthy diesel, Heywood 2018 ch. 9) and a start-of-combustion
  spread from 0.2-0.5 deg (:data:`SCATTER_TIMING_SD_RANGE`, an estimate), one draw per
  case from ``default_rng([case seed, 2])`` (so every other draw of the corpus is the
  same with or without scatter; the two speed-off twins of a case share it), printed in
  the by-case table. The model baseline ``assess`` compares against has none, as a real
  installation's model has none. ``Config.scatter = False`` gives the scatter-free corpus
  (``run(cfg=replace(QUICK, scatter=False))``). The longest simulation (3 warm-up + 58
  cycles) stays within the model's 64 cycles of distinct scatter draws.

From simulation to record (:func:`log_record`)
----------------------------------------------
The simulated acceleration (``result.acceleration_m_s2``, the band-limited derivative of
the sampled velocity) passes the logger's anti-alias filter (brick wall at
:data:`ANTI_ALIAS_FRACTION` of the lower of the logger's and the simulation's rate) and
is sampled at :data:`LOGGER_FS_HZ` (12.8 kHz, a standard DAQ rate) at the logger's own
instants, which need not fall on the simulation's grid: a cubic spline
(:func:`scipy.interpolate.make_interp_spline`) of the filtered signal is evaluated at
each logger instant mapped to simulated time. All five components are written as
``<component>_accel_m_s2`` columns with ``time_s``; records with a pulse also get a
``tdc_pulse`` column (1 for the 10 crank degrees after each firing TDC, else 0).

Perturbations (each its own column, then all together)
------------------------------------------------------
``clean``: starts at firing TDC, nominal speed, 20 cycles, no noise. Each perturbation
alone changes one thing:

* ``phase``: the record starts at a random crank angle, no pulse (``--rpm`` given);
* ``speed``: simulated at nominal x (1 +- 2 %), assessed with ``--rpm`` nominal, no pulse;
* ``speed+pulse``: the same simulations, random start, with a ``tdc_pulse`` column;
* ``drift``: speed drifting linearly by +-1 % over the record (logger time warped onto
  the simulated time: ``tau = t + d (t^2 / D - t)``, mean speed unchanged);
* ``noise``: white sensor noise, 5-30 % of each channel's RMS (as recorded);
* ``background``: three non-synchronous tones near 37.3, 113 and 271 Hz (drawn within
  +-20 % of these, at least a quarter of the cycle frequency away from every cycle
  harmonic and 1 Hz from every mains harmonic), each of velocity amplitude 0.3-1.0 times
  the channel's ISO-band velocity RMS, plus broadband 10-1000 Hz velocity noise of
  10-30 % of it;
* ``gain``: a different mount: every channel x 0.7-1.4 (one factor per record);
* ``10 cycles`` / ``50 cycles``: record length;
* ``combined``: random start, speed off by +-2 %, drift, noise, background, gain and a
  cycle count drawn from 10 / 20 / 50, no pulse; ``combined+pulse``: the same with a
  ``tdc_pulse`` column.

Scores
------
Per record and method: a record is *flagged* when any component is. On healthy records
every flag is a false alarm (per record and per component). On faulty records a flag is a
detection; the **source is correct** when the faulted component (piston; crankshaft for
the bearing fault) is the only component flagged as a source (the diagnosis: anomaly
and failure mode not "transmitted from ..."; the conventional methods: the flagged
component with the largest RMS ratio); the **mode is correct** (diagnosis only) when the
faulted component's failure mode is one of that component's FMEA modes
(``enginehealth/reports/fmea_knowledge.toml``: a piston mode for the piston fault, a
crankshaft/bearing mode for the bearing fault). Source and mode are counted among the
detections. A record the ``assess`` path refuses (an ``InputError``) is counted apart.

Targets (judged on all records, and on the clean ones alone for the diagnosis): false
alarms <= 1 % of healthy records; detection >= 95 % at the preset severity and >= 80 % at
half of it; source correct >= 95 % of detections. ``--quick``: 1000 / 1600 / 2200 rpm at
load 0.75, faults at 1600 rpm at severity 0.5 and 1, one draw per perturbation, no
50-cycle records.
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.machine import Section, Table, private_compile_cache, run_section, say

TITLE = "5. Diagnosis: detection rates of assess on a perturbed model corpus"

#: Master seed of the corpus (every random draw derives from it).
SEED = 20261215
#: Sample rate of the simulated data logger [Hz].
LOGGER_FS_HZ = 12_800.0
#: Anti-alias brick wall, as a fraction of the lower of the logger's and the model's rate.
ANTI_ALIAS_FRACTION = 0.4
#: Significant digits written to the CSV records (a 24-bit logger resolves ~7).
CSV_DIGITS = 7
#: Width of the tdc_pulse after each firing TDC [crank deg].
PULSE_WIDTH_DEG = 10.0
#: Conventional method: RMS ratio threshold.
RMS_RATIO_THRESHOLD = 1.25
#: Perturbation ranges.
SPEED_OFFSET = 0.02
DRIFT = 0.01
NOISE_RANGE = (0.05, 0.30)
TONES_HZ = (37.3, 113.0, 271.0)
TONE_SPREAD = 0.2
TONE_AMPLITUDE_RANGE = (0.3, 1.0)
TONE_ORDER_CLEARANCE = 0.25     # of the cycle frequency, from every cycle harmonic
TONE_MAINS_CLEARANCE_HZ = 1.0
MAINS_HZ = (50.0, 60.0)
BROADBAND_RANGE = (0.1, 0.3)
BROADBAND_BAND_HZ = (10.0, 1000.0)
GAIN_RANGE = (0.7, 1.4)
#: Targets.
FALSE_ALARM_TARGET = 0.01
DETECTION_PRESET_TARGET = 0.95
DETECTION_HALF_TARGET = 0.80
SOURCE_TARGET = 0.95
#: Healthy-engine combustion scatter drawn per case: CoV of the heat released per cycle
#: (literature: COV of IMEP 1-3 %, Heywood 2018 ch. 9) and start-of-combustion standard
#: deviation [crank deg] (estimate).
SCATTER_COV_RANGE = (0.01, 0.03)
SCATTER_TIMING_SD_RANGE = (0.2, 0.5)
#: Second entropy word of a case's scatter draw: ``default_rng([case.seed, 2])``.
SCATTER_DRAW_STREAM = 2
#: Model baseline load (Scenario's default) and the fault cases' load.
FAULT_LOAD = 0.75
#: Records per assess_records call (memory stays bounded; one baseline per call and speed).
CHUNK = 60

#: Fault kinds: preset factors at severity 1 and the component the fault is in.
FAULTS: dict[str, dict[str, Any]] = {
    "piston": {"component": "piston",
               "factors": {"piston_damping_factor": 0.3, "piston_clearance_factor": 2.0,
                           "piston_noise_rms_n": 150.0}},
    "bearing": {"component": "crankshaft",
                "factors": {"crankshaft_damping_factor": 0.3,
                            "bearing_clearance_factor": 2.5}},
    # the fault types of the model's physics (presets gear-backlash-wear, valve-clearance,
    # spring-fatigue; spring fatigue shows as float above about 2100 rpm only)
    "backlash": {"component": "timing_gear", "factors": {"backlash_factor": 3.0}},
    "lash": {"component": "valve_train", "factors": {"valve_clearance_excess_mm": 0.2}},
    "spring": {"component": "valve_train",
               "factors": {"valve_spring_stiffness_factor": 0.2,
                           "valve_spring_preload_factor": 0.2}},
}
#: Healthy value of each fault factor.
HEALTHY_FACTORS = {"piston_damping_factor": 1.0, "piston_clearance_factor": 1.0,
                   "piston_noise_rms_n": 0.0, "crankshaft_damping_factor": 1.0,
                   "bearing_clearance_factor": 1.0, "backlash_factor": 1.0,
                   "valve_clearance_excess_mm": 0.0, "valve_spring_stiffness_factor": 1.0,
                   "valve_spring_preload_factor": 1.0}

#: Perturbation columns, in table order: key -> one-line description.
PERTURBATIONS: dict[str, str] = {
    "clean": "starts at firing TDC, nominal speed, default length, no noise, --rpm given",
    "phase": "random start angle, no pulse, --rpm given",
    "speed": "simulated at nominal x (1 +- 2 %), --rpm nominal, no pulse",
    "speed+pulse": "the same, random start, tdc_pulse column",
    "drift": "speed drifting by +-1 % over the record",
    "noise": "white sensor noise, 5-30 % of channel RMS",
    "background": "3 non-synchronous tones (0.3-1.0 x channel ISO RMS) + broadband "
                  "10-30 %",
    "gain": "mount gain x0.7-1.4 on every channel",
    "10 cycles": "record of 10 cycles",
    "50 cycles": "record of 50 cycles",
    "combined": "all of the above (cycles 10/20/50), no pulse",
    "combined+pulse": "all of the above, with tdc_pulse",
}
#: Perturbations applied to the speed-off simulations (the rest to the nominal ones).
SPEED_OFF_KEYS = ("speed", "speed+pulse", "combined", "combined+pulse")
#: Perturbations drawn afresh ``repeats`` times (the others are one record per case).
RANDOM_KEYS = ("phase", "drift", "noise", "background", "gain", "combined",
               "combined+pulse")
#: Methods, in column order.
METHODS = ("diagnosis", "ISO zone > baseline", "ISO zone not A", "RMS ratio >= 1.25")


@dataclass(frozen=True)
class Config:
    """Size of the corpus."""

    healthy_rpm: tuple[float, ...]
    healthy_loads: tuple[float, ...]
    fault_rpm: tuple[float, ...]
    severities: tuple[float, ...]
    fault_kinds: tuple[str, ...]
    repeats: int
    default_cycles: int
    combined_cycles: tuple[int, ...]
    perturbations: tuple[str, ...]
    seed: int = SEED
    scatter: bool = True


FULL = Config(healthy_rpm=(1000.0, 1300.0, 1600.0, 2000.0, 2200.0),
              healthy_loads=(0.5, 0.75, 1.0), fault_rpm=(1600.0, 2200.0),
              severities=(0.25, 0.5, 0.75, 1.0), fault_kinds=tuple(FAULTS),
              repeats=4, default_cycles=20, combined_cycles=(10, 20, 50),
              perturbations=tuple(PERTURBATIONS))
QUICK = Config(healthy_rpm=(1000.0, 1600.0, 2200.0), healthy_loads=(0.75,),
               fault_rpm=(1600.0,), severities=(0.5, 1.0), fault_kinds=tuple(FAULTS),
               repeats=1, default_cycles=20, combined_cycles=(10, 20),
               perturbations=tuple(k for k in PERTURBATIONS if k != "50 cycles"))


# --------------------------------------------------------------------------------------
# corpus
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One simulated engine state: healthy (``kind`` "healthy", severity 0) or a fault.

    ``rpm`` is the nominal speed (what the crew would type as ``--rpm``), ``speed_factor``
    the true speed over it; ``combustion_cov`` and ``combustion_timing_sd_deg`` the
    engine's cycle-to-cycle combustion scatter (the Scenario fields of the same names).
    """

    kind: str
    severity: float
    rpm: float
    load: float
    speed_factor: float = 1.0
    seed: int = 0
    combustion_cov: float = 0.0
    combustion_timing_sd_deg: float = 0.0

    @property
    def fault_component(self) -> str | None:
        """The component the fault is in (None for a healthy engine)."""
        return FAULTS[self.kind]["component"] if self.kind in FAULTS else None

    @property
    def label(self) -> str:
        """Short name used in record names and tables."""
        what = "healthy" if self.kind == "healthy" else f"{self.kind}-s{self.severity:g}"
        return f"{what}-{self.rpm:g}rpm-load{self.load:g}"

    def scenario(self) -> Any:
        """The model scenario of this case."""
        from enginehealth.model.scenarios import Scenario

        factors = dict(HEALTHY_FACTORS)
        if self.kind in FAULTS:
            for name, full in FAULTS[self.kind]["factors"].items():
                factors[name] = HEALTHY_FACTORS[name] + self.severity * (
                    full - HEALTHY_FACTORS[name])
        rpm = self.rpm * self.speed_factor
        return Scenario(name=f"bench-{self.label}-x{self.speed_factor:g}",
                        description=f"detection benchmark: {self.label} at {rpm:g} rpm",
                        rpm=rpm, load=self.load, seed=self.seed,
                        combustion_cov=self.combustion_cov,
                        combustion_timing_sd_deg=self.combustion_timing_sd_deg, **factors)


@dataclass(frozen=True)
class Condition:
    """How one record is made from a simulation (see the module docstring).

    Attributes
    ----------
    cycles : int
        Record length in nominal cycles.
    start_fraction : float
        Crank position of the first sample, as a fraction of the 720-degree cycle.
    pulse : bool
        Write a ``tdc_pulse`` column.
    drift : float
        Relative speed change from the start to the end of the record is ``2 drift``
        (speed ``1 - drift`` .. ``1 + drift`` times the simulated one).
    noise : float
        Sensor noise RMS over each channel's RMS.
    tones : bool
        Add the non-synchronous background (tones and broadband).
    gain : float
        Mount gain on every channel.
    seed : int
        Seed of the record's own random draws (noise, tone phases and levels).
    """

    cycles: int
    start_fraction: float = 0.0
    pulse: bool = False
    drift: float = 0.0
    noise: float = 0.0
    tones: bool = False
    gain: float = 1.0
    seed: int = 0


@dataclass(frozen=True)
class RecordSpec:
    """One record of the corpus: its case (simulation), perturbation and condition."""

    name: str
    case: Case
    perturbation: str
    condition: Condition


def _draw_condition(key: str, cfg: Config, rng: np.random.Generator) -> Condition:
    """The condition of one record of perturbation ``key`` (random draws from ``rng``)."""
    seed = int(rng.integers(2 ** 31))
    base = Condition(cycles=cfg.default_cycles, seed=seed)
    if key == "clean" or key == "speed":
        return base
    if key == "phase":
        return replace(base, start_fraction=float(rng.uniform()))
    if key == "speed+pulse":
        return replace(base, start_fraction=float(rng.uniform()), pulse=True)
    if key == "drift":
        return replace(base, drift=float(rng.choice([-DRIFT, DRIFT])))
    if key == "noise":
        return replace(base, noise=float(rng.uniform(*NOISE_RANGE)))
    if key == "background":
        return replace(base, tones=True)
    if key == "gain":
        return replace(base, gain=float(rng.uniform(*GAIN_RANGE)))
    if key.endswith(" cycles"):
        return replace(base, cycles=int(key.split()[0]))
    if key in ("combined", "combined+pulse"):
        return Condition(cycles=int(rng.choice(cfg.combined_cycles)),
                         start_fraction=float(rng.uniform()), pulse=key == "combined+pulse",
                         drift=float(rng.choice([-DRIFT, DRIFT])),
                         noise=float(rng.uniform(*NOISE_RANGE)), tones=True,
                         gain=float(rng.uniform(*GAIN_RANGE)), seed=seed)
    raise ValueError(f"unknown perturbation {key!r}")


def with_scatter(case: Case) -> Case:
    """``case`` with its healthy-engine combustion scatter: CoV and timing spread drawn
    uniformly from :data:`SCATTER_COV_RANGE` and :data:`SCATTER_TIMING_SD_RANGE` by
    ``default_rng([case.seed, SCATTER_DRAW_STREAM])``."""
    rng = np.random.default_rng([case.seed, SCATTER_DRAW_STREAM])
    return replace(case, combustion_cov=float(rng.uniform(*SCATTER_COV_RANGE)),
                   combustion_timing_sd_deg=float(rng.uniform(*SCATTER_TIMING_SD_RANGE)))


def base_cases(cfg: Config, rng: np.random.Generator) -> list[Case]:
    """The nominal-speed cases: healthy speeds x loads, then faults x severities x speeds,
    each with its combustion scatter when ``cfg.scatter`` (:func:`with_scatter`)."""
    cases = [Case("healthy", 0.0, rpm, load, seed=int(rng.integers(2 ** 31)))
             for rpm in cfg.healthy_rpm for load in cfg.healthy_loads]
    cases += [Case(kind, sev, rpm, FAULT_LOAD, seed=int(rng.integers(2 ** 31)))
              for kind in cfg.fault_kinds for sev in cfg.severities for rpm in cfg.fault_rpm]
    return [with_scatter(c) for c in cases] if cfg.scatter else cases


def build_corpus(cfg: Config) -> list[RecordSpec]:
    """Every record of the corpus, in a fixed order (deterministic in ``cfg.seed``).

    Each nominal case gets one ``clean`` record and one per fixed perturbation, and
    ``cfg.repeats`` records of each random one; its two speed-off twins (x0.98, x1.02)
    each get one ``speed`` and one ``speed+pulse`` record and share the ``combined`` /
    ``combined+pulse`` draws between them, alternately.
    """
    rng = np.random.default_rng(cfg.seed)
    specs: list[RecordSpec] = []
    unknown = set(cfg.perturbations) - set(PERTURBATIONS)
    if unknown:
        raise ValueError(f"unknown perturbation(s) {sorted(unknown)}; known: "
                         f"{', '.join(PERTURBATIONS)}")
    for case in base_cases(cfg, rng):
        twins = [replace(case, speed_factor=1.0 - SPEED_OFFSET),
                 replace(case, speed_factor=1.0 + SPEED_OFFSET)]
        for key in cfg.perturbations:
            n = cfg.repeats if key in RANDOM_KEYS else 1
            for i in range(n):
                if key in SPEED_OFF_KEYS:
                    if key in ("speed", "speed+pulse"):
                        targets = twins
                    else:
                        shift = 1 if key == "combined+pulse" else 0
                        targets = [twins[(i + shift) % 2]]
                else:
                    targets = [case]
                for c in targets:
                    cond = _draw_condition(key, cfg, rng)
                    tag = key.replace("+", "-").replace(" ", "")
                    name = f"{c.label}-x{c.speed_factor:g}-{tag}-{i}"
                    specs.append(RecordSpec(name, c, key, cond))
    return specs


# --------------------------------------------------------------------------------------
# from simulation to record
# --------------------------------------------------------------------------------------

def record_samples(cond: Condition, rpm_nominal: float, fs_hz: float = LOGGER_FS_HZ) -> int:
    """Samples the logger writes: ``cycles`` nominal cycles, and 2 more with a pulse (the
    cycles between pulses are still at least ``cycles`` minus a few percent), 1 more
    without (a record of an engine running 2 % slow still holds ``cycles`` whole cycles
    once order tracking finds the speed)."""
    period = 120.0 / rpm_nominal
    cycles = cond.cycles + (2 if cond.pulse else 1)
    return int(math.ceil(cycles * period * fs_hz)) + 2


def logger_to_sim_time(t: np.ndarray, duration_s: float, start_s: float, drift: float
                       ) -> np.ndarray:
    """Simulated time [s] read at each logger instant ``t`` [s].

    ``d tau / d t = 1 + drift (2 t / D - 1)``: the engine seen by the logger runs at
    ``1 - drift`` .. ``1 + drift`` times the simulated speed, linearly over the record
    of length ``D``, with the same mean.
    """
    return start_s + t + drift * (t * t / duration_s - t)


def simulated_cycles_needed(cond: Condition, case: Case, fs_hz: float = LOGGER_FS_HZ) -> int:
    """Whole simulated cycles the record reads from (with one cycle to spare)."""
    n = record_samples(cond, case.rpm, fs_hz)
    duration = (n - 1) / fs_hz
    period = 120.0 / (case.rpm * case.speed_factor)
    tau_max = cond.start_fraction * period + duration + abs(cond.drift) * duration / 4.0
    return int(math.ceil(tau_max / period)) + 1


def tone_frequencies(rpm: float, rng: np.random.Generator) -> list[float]:
    """Background tone frequencies [Hz] near :data:`TONES_HZ`, away from engine orders.

    Each is drawn uniformly within +-20 % of its nominal value until it is at least a
    quarter of the cycle frequency (``rpm / 120``) from every cycle harmonic and 1 Hz
    from every mains harmonic (so that the record's background is non-synchronous, and
    not mains pickup).
    """
    f_cycle = rpm / 120.0
    out = []
    for f0 in TONES_HZ:
        for _ in range(1000):
            f = f0 * rng.uniform(1.0 - TONE_SPREAD, 1.0 + TONE_SPREAD)
            q = f / f_cycle
            mains = min(abs(f - k * m) for m in MAINS_HZ for k in range(1, 40))
            if abs(q - round(q)) >= TONE_ORDER_CLEARANCE and mains >= TONE_MAINS_CLEARANCE_HZ:
                break
        else:
            raise RuntimeError(f"no tone frequency near {f0} Hz clear of the orders of "
                               f"{rpm:g} rpm")
        out.append(float(f))
    return out


def band_noise_accel(n: int, fs_hz: float, rms_mm_s: float, band_hz: tuple[float, float],
                     rng: np.random.Generator) -> np.ndarray:
    """Acceleration [m/s^2] of Gaussian velocity noise that is white within ``band_hz``
    and zero outside, with velocity RMS ``rms_mm_s`` [mm/s]."""
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1.0 / fs_hz)
    spec[(f < band_hz[0]) | (f > band_hz[1])] = 0.0
    v = np.fft.irfft(spec, n)
    v *= rms_mm_s / max(float(np.sqrt(np.mean(v * v))), 1e-300)
    return np.fft.irfft(np.fft.rfft(v * 1e-3) * (2j * np.pi * f), n)


def _anti_alias(x: np.ndarray, fs_sim: float, cutoff_hz: float) -> np.ndarray:
    spec = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(x.shape[0], 1.0 / fs_sim)
    spec[f > cutoff_hz] = 0.0
    return np.fft.irfft(spec, x.shape[0], axis=0)


@dataclass(frozen=True)
class Prepared:
    """What every record of one simulation reads: the anti-aliased acceleration as a
    spline over simulated time, and each component's ISO-band velocity RMS [mm/s]."""

    spline: Any
    levels_mm_s: dict[str, float]
    t_end_s: float
    rpm: float


def prepare(sim: Any, fs_hz: float = LOGGER_FS_HZ) -> Prepared:
    """Filter ``sim``'s acceleration by the logger's anti-alias brick wall and fit the
    cubic spline the logger's samples are read from (once per simulation)."""
    from scipy.interpolate import make_interp_spline

    from enginehealth import COMPONENTS
    from enginehealth.signals.metrics import velocity_rms

    acc = np.column_stack([sim.acceleration_m_s2[c] for c in COMPONENTS])
    acc = _anti_alias(acc, sim.fs_hz, ANTI_ALIAS_FRACTION * min(fs_hz, sim.fs_hz))
    return Prepared(make_interp_spline(sim.t_s, acc, k=3, axis=0),
                    {c: velocity_rms(sim.velocity_mm_s[c], sim.fs_hz, sim.rpm)
                     for c in COMPONENTS}, float(sim.t_s[-1]), float(sim.rpm))


def log_record(sim: Any, case: Case, cond: Condition, fs_hz: float = LOGGER_FS_HZ,
               prepared: Prepared | None = None) -> dict[str, np.ndarray]:
    """The CSV columns a logger writes of simulation ``sim`` under ``cond``.

    Parameters
    ----------
    sim : SimulationResult
        Simulation of ``case`` starting at firing TDC, long enough
        (:func:`simulated_cycles_needed`).
    case : Case
        Its case (nominal speed for the record length and the tone frequencies).
    cond : Condition
        Perturbations of this record.
    fs_hz : float
        Logger sample rate [Hz].
    prepared : Prepared, optional
        :func:`prepare` of ``sim`` at ``fs_hz`` (computed when not given).

    Returns
    -------
    dict of ndarray
        ``time_s`` [s], ``<component>_accel_m_s2`` [m/s^2] for every component and, with
        ``cond.pulse``, ``tdc_pulse`` (0/1).
    """
    from enginehealth import COMPONENTS

    prep = prepared if prepared is not None else prepare(sim, fs_hz)
    rng = np.random.default_rng(cond.seed)
    n = record_samples(cond, case.rpm, fs_hz)
    t = np.arange(n) / fs_hz
    period = 120.0 / prep.rpm
    duration = (n - 1) / fs_hz
    tau = logger_to_sim_time(t, duration, cond.start_fraction * period, cond.drift)
    if tau[-1] > prep.t_end_s:
        raise ValueError(f"{case.label}: simulation of {prep.t_end_s:.3f} s is shorter "
                         f"than the record needs ({tau[-1]:.3f} s)")
    y = prep.spline(tau)
    cols: dict[str, np.ndarray] = {"time_s": t}
    freqs = tone_frequencies(case.rpm, rng) if cond.tones else []
    for j, c in enumerate(COMPONENTS):
        x = y[:, j]
        if cond.tones:
            level = prep.levels_mm_s[c]
            for f in freqs:
                amp = rng.uniform(*TONE_AMPLITUDE_RANGE) * level  # velocity amplitude
                phi = rng.uniform(0.0, 2.0 * np.pi)
                x = x + amp * 1e-3 * 2.0 * np.pi * f * np.cos(2.0 * np.pi * f * t + phi)
            x = x + band_noise_accel(n, fs_hz, rng.uniform(*BROADBAND_RANGE) * level,
                                     BROADBAND_BAND_HZ, rng)
        x = x * cond.gain
        if cond.noise:
            x = x + cond.noise * float(np.sqrt(np.mean(x * x))) * rng.standard_normal(n)
        cols[f"{c}_accel_m_s2"] = x
    if cond.pulse:
        width = PULSE_WIDTH_DEG / 720.0 * period
        cols["tdc_pulse"] = (np.mod(tau, period) < width).astype(float)
    return cols


def write_csv(path: Path, cols: dict[str, np.ndarray]) -> Path:
    """Write the columns as an ``assess`` CSV record."""
    import pandas as pd

    pd.DataFrame(cols).to_csv(path, index=False, float_format=f"%.{CSV_DIGITS}g",
                              lineterminator="\n")
    return path


# --------------------------------------------------------------------------------------
# judging
# --------------------------------------------------------------------------------------

@dataclass
class Outcome:
    """What each method concluded about one record.

    ``flagged[m]``: components method ``m`` flags; ``sources[m]``: those it names as the
    source; ``modes``: the diagnosis' failure mode per component; ``ratios``: ISO-band
    velocity RMS over the baseline's per component; ``refused``: the error message when
    ``assess`` refused the record ("" otherwise).
    """

    spec: RecordSpec
    n_components: int = 0
    flagged: dict[str, frozenset[str]] = field(default_factory=dict)
    sources: dict[str, frozenset[str]] = field(default_factory=dict)
    modes: dict[str, str] = field(default_factory=dict)
    ratios: dict[str, float] = field(default_factory=dict)
    refused: str = ""


def judge_rows(spec: RecordSpec, rows: Any) -> Outcome:
    """An outcome from a record's summary rows (``SUMMARY_COLUMNS``)."""
    from enginehealth.inference.risk.zones import zone_index

    ratio = {r.component: r.vrms_mm_s / r.baseline_vrms_mm_s if r.baseline_vrms_mm_s > 0
             else math.inf for r in rows.itertuples()}
    out = Outcome(spec, n_components=len(rows), ratios=ratio)
    flags = {m: set() for m in METHODS}
    for r in rows.itertuples():
        c = r.component
        out.modes[c] = str(r.failure_mode)
        if bool(r.anomaly):
            flags["diagnosis"].add(c)
        if zone_index(r.vrms_mm_s) > zone_index(r.baseline_vrms_mm_s):
            flags["ISO zone > baseline"].add(c)
        if zone_index(r.vrms_mm_s) > 0:
            flags["ISO zone not A"].add(c)
        if ratio[c] >= RMS_RATIO_THRESHOLD:
            flags["RMS ratio >= 1.25"].add(c)
    for m, comps in flags.items():
        out.flagged[m] = frozenset(comps)
        if m == "diagnosis":
            out.sources[m] = frozenset(c for c in comps
                                       if not out.modes[c].startswith("transmitted"))
        else:
            out.sources[m] = frozenset([max(comps, key=lambda c: ratio[c])] if comps else [])
    return out


@dataclass
class SharedModel:
    """What every ``assess_records`` call of one load may share, as a monitoring loop
    would (the product's own hooks: ``signatures=`` and ``baseline_cache=``): the fault
    signatures and the model baselines are deterministic simulations, so sharing them
    changes no judgement, only how often they are simulated."""

    signatures: Any
    baselines: Any


def shared_model(runtime: Any, load: float, shared: dict[float, SharedModel]
                 ) -> SharedModel:
    """The :class:`SharedModel` of ``load`` in ``shared`` (created on first use)."""
    from enginehealth.inference.diagnosis.signatures import SignatureLibrary
    from enginehealth.jobs.assess import BaselineCache

    if load not in shared:
        shared[load] = SharedModel(SignatureLibrary(runtime=runtime, load=load),
                                   BaselineCache())
    return shared[load]


def assess_group(specs: Sequence[RecordSpec], paths: Sequence[Path], rpm: float,
                 runtime: Any, load: float | None = None,
                 shared: SharedModel | None = None) -> list[Outcome]:
    """Assess records of one nominal speed in one ``assess_records`` call (one record at
    a time if the call refuses one of them, so that each refusal is counted)."""
    from enginehealth.errors import InputError
    from enginehealth.jobs.assess import assess_records

    hooks: dict[str, Any] = {}
    if shared is not None:
        hooks = {"signatures": shared.signatures, "baseline_cache": shared.baselines}

    def outcomes(sp: Sequence[RecordSpec], ps: Sequence[Path]) -> list[Outcome]:
        summary = assess_records(list(ps), rpm=rpm, runtime=runtime,
                                 load=load, **hooks).assessment.summary
        groups = dict(tuple(summary.groupby("scenario", sort=False)))
        return [judge_rows(s, groups[Path(p).stem]) for s, p in zip(sp, ps, strict=True)]

    try:
        return outcomes(specs, paths)
    except InputError:
        out = []
        for s, p in zip(specs, paths, strict=True):
            try:
                out += outcomes([s], [p])
            except InputError as exc:
                out.append(Outcome(s, refused=str(exc)))
        return out


# --------------------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------------------

def simulation_lengths(specs: Sequence[RecordSpec]) -> dict[Case, int]:
    """Simulated cycles of each case: enough for its longest record, rounded up to a few
    standard lengths (each length is one compiled integrator)."""
    need: dict[Case, int] = {}
    for s in specs:
        need[s.case] = max(need.get(s.case, 0), simulated_cycles_needed(s.condition, s.case))
    steps = sorted({s.condition.cycles for s in specs})
    lengths = {}
    for case, k in need.items():
        lengths[case] = min((c + 8 for c in steps if c + 8 >= k), default=k)
    return lengths


def run_corpus(cfg: Config, work: Path, progress: Callable[[str], None] = say,
               timing: dict[str, float] | None = None,
               rpms: Collection[float] | None = None) -> list[Outcome]:
    """Simulate, log, perturb and assess the corpus of ``cfg`` in ``work``.

    ``timing``, when given, accumulates the wall time [s] of each stage; ``rpms``, when
    given, keeps only the cases of these nominal speeds (a part of the corpus, for
    :func:`measure` with several processes: every record is judged the same either way).
    """
    from enginehealth.model.runtime import Runtime
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate

    timing = timing if timing is not None else {}
    for stage in ("simulate", "log and perturb", "write CSV", "assess_records"):
        timing.setdefault(stage, 0.0)
    specs = build_corpus(cfg)
    lengths = simulation_lengths(specs)  # of the whole corpus: a part simulates the same
    if rpms is not None:
        specs = [s for s in specs if s.case.rpm in set(rpms)]
    runtime = Runtime()
    shared: dict[float, SharedModel] = {}
    by_case: dict[Case, list[RecordSpec]] = {}
    for s in specs:
        by_case.setdefault(s.case, []).append(s)
    outcomes: list[Outcome] = []
    for rpm in sorted({c.rpm for c in by_case}):
        cases = [c for c in by_case if c.rpm == rpm]
        todo: list[tuple[RecordSpec, Path]] = []
        for case in cases:
            start = time.perf_counter()
            sim = simulate(case.scenario(), settings=SimulationSettings(cycles=lengths[case]),
                           runtime=runtime)
            timing["simulate"] += time.perf_counter() - start
            start = time.perf_counter()
            prepared = prepare(sim)
            timing["log and perturb"] += time.perf_counter() - start
            for s in by_case[case]:
                start = time.perf_counter()
                cols = log_record(sim, case, s.condition, prepared=prepared)
                timing["log and perturb"] += time.perf_counter() - start
                start = time.perf_counter()
                todo.append((s, write_csv(work / f"{s.name}.csv", cols)))
                timing["write CSV"] += time.perf_counter() - start
            del sim
        progress(f"diagnosis: {rpm:g} rpm: {len(cases)} simulations, {len(todo)} records; "
                 "assessing")
        by_load: dict[float, list[tuple[Any, Path]]] = {}
        for item in todo:  # the operator states the load, as `assess --load` takes it
            by_load.setdefault(item[0].case.load, []).append(item)
        parts = [group[k:k + CHUNK] for group in by_load.values()
                 for k in range(0, len(group), CHUNK)]
        for part in parts:
            start = time.perf_counter()
            load = part[0][0].case.load
            outcomes += assess_group([s for s, _ in part], [p for _, p in part], rpm, runtime,
                                     load, shared_model(runtime, load, shared))
            timing["assess_records"] += time.perf_counter() - start
            for _, p in part:
                p.unlink()
    order = {s.name: i for i, s in enumerate(specs)}
    outcomes.sort(key=lambda o: order[o.spec.name])
    return outcomes


# --------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------

def _frac(k: int, n: int) -> str:
    return f"{k}/{n} ({100.0 * k / n:.1f} %)" if n else "-"


@dataclass(frozen=True)
class Rates:
    """Counts of one method on a set of outcomes."""

    fa_records: tuple[int, int]
    fa_components: tuple[int, int]
    detected: dict[tuple[str, float], tuple[int, int]]
    source: tuple[int, int]
    mode: tuple[int, int]
    refused: tuple[int, int]

    def detection_at(self, severity: float) -> tuple[int, int]:
        """Detections pooled over fault kinds at one severity."""
        ks = [v for (_, s), v in self.detected.items() if s == severity]
        return sum(k for k, _ in ks), sum(n for _, n in ks)


def mode_names() -> dict[str, frozenset[str]]:
    """Component -> names of its FMEA failure modes (the packaged knowledge)."""
    from enginehealth.inference.risk.knowledge import load_knowledge

    return {c: frozenset(m.name for m in ck.modes)
            for c, ck in load_knowledge().components.items()}


def rates(outcomes: Sequence[Outcome], method: str,
          names: dict[str, frozenset[str]] | None = None) -> Rates:
    """Count false alarms, detections, correct sources and modes of ``method``
    (``names``: :func:`mode_names`, read when not given)."""
    names = names if names is not None else mode_names()
    done = [o for o in outcomes if not o.refused]
    healthy = [o for o in done if o.spec.case.kind == "healthy"]
    faulty = [o for o in done if o.spec.case.kind != "healthy"]
    detected: dict[tuple[str, float], tuple[int, int]] = {}
    src = mode = hits = 0
    for o in faulty:
        key = (o.spec.case.kind, o.spec.case.severity)
        k, n = detected.get(key, (0, 0))
        hit = bool(o.flagged[method])
        detected[key] = (k + hit, n + 1)
        if hit:
            hits += 1
            comp = o.spec.case.fault_component
            src += o.sources[method] == frozenset([comp])
            mode += comp in o.sources[method] and o.modes.get(comp, "") in names[comp]
    return Rates(
        fa_records=(sum(bool(o.flagged[method]) for o in healthy), len(healthy)),
        fa_components=(sum(len(o.flagged[method]) for o in healthy),
                       sum(o.n_components for o in healthy)),
        detected=dict(sorted(detected.items())), source=(src, hits), mode=(mode, hits),
        refused=(len(outcomes) - len(done), len(outcomes)))


def perturbation_table(title: str, outcomes: Sequence[Outcome],
                       names: dict[str, frozenset[str]]) -> Table:
    """Rows: every count; columns: the methods side by side."""
    r = {m: rates(outcomes, m, names) for m in METHODS}
    rows = [["false alarms, records"] + [_frac(*r[m].fa_records) for m in METHODS],
            ["false alarms, components"] + [_frac(*r[m].fa_components) for m in METHODS]]
    for key in r["diagnosis"].detected:
        rows.append([f"detected, {key[0]} fault severity {key[1]:g}"]
                    + [_frac(*r[m].detected[key]) for m in METHODS])
    rows.append(["source correct (of detections)"] + [_frac(*r[m].source) for m in METHODS])
    rows.append(["failure mode correct (of detections)", _frac(*r["diagnosis"].mode)]
                + ["-"] * (len(METHODS) - 1))
    if r["diagnosis"].refused[0]:
        rows.append(["refused by assess"] + [_frac(*r["diagnosis"].refused)]
                    + ["-"] * (len(METHODS) - 1))
    return Table(title, ["count"] + list(METHODS), rows)


def _preset_half(cfg: Config) -> tuple[float, float]:
    return max(cfg.severities), 0.5 * max(cfg.severities)


def _ratio_text(outcomes: Sequence[Outcome]) -> str:
    """Median and largest RMS ratio over the healthy records' components: how large a
    perturbation is in what the tool measures."""
    values = [v for o in outcomes if o.spec.case.kind == "healthy" and not o.refused
              for v in o.ratios.values()]
    return f"{np.median(values):.2f} ({max(values):.2f})" if values else "-"


def overview_tables(cfg: Config, outcomes: Sequence[Outcome],
                    names: dict[str, frozenset[str]]) -> list[Table]:
    """The diagnosis per perturbation, and every method's headline numbers."""
    preset, half = _preset_half(cfg)
    groups = [(k, [o for o in outcomes if o.spec.perturbation == k]) for k in cfg.perturbations]
    groups.append(("all", list(outcomes)))
    diag = Table("Overview: the diagnosis (assess) per perturbation",
                 ["perturbation", "records", "false alarms, records", "false alarms, components",
                  f"detected at severity {preset:g} (preset)", f"detected at {half:g} (half)",
                  "source correct", "mode correct", "refused",
                  "healthy RMS ratio, median (max)"], [])
    conv = Table("Overview: every method per perturbation (false alarms, records / detected "
                 "at preset / at half)", ["perturbation"] + list(METHODS), [])
    for key, group in groups:
        r = rates(group, "diagnosis", names)
        diag.rows.append([key, len(group), _frac(*r.fa_records), _frac(*r.fa_components),
                          _frac(*r.detection_at(preset)), _frac(*r.detection_at(half)),
                          _frac(*r.source), _frac(*r.mode), r.refused[0],
                          _ratio_text(group)])
        row = [key]
        for m in METHODS:
            rm = rates(group, m, names)
            row.append(" / ".join(f"{100.0 * k / n:.0f} %" if n else "-" for k, n in
                                  (rm.fa_records, rm.detection_at(preset),
                                   rm.detection_at(half))))
        conv.rows.append(row)
    return [diag, conv]


def case_table(outcomes: Sequence[Outcome], names: dict[str, frozenset[str]]) -> Table:
    """The diagnosis by simulated case (all perturbations pooled)."""
    table = Table("The diagnosis by case (all perturbations pooled; flagged = false alarm "
                  "for healthy, detection for faults)",
                  ["case", "records", "combustion scatter: CoV, timing sd [deg]", "flagged",
                   "clean record flagged", "source correct",
                   "components flagged as source (count)"], [])
    keyed: dict[tuple[str, float, float, float], list[Outcome]] = {}
    for o in outcomes:
        c = o.spec.case
        keyed.setdefault((c.kind, c.severity, c.rpm, c.load), []).append(o)
    for (kind, sev, rpm, load), group in keyed.items():
        case = group[0].spec.case
        scatter = (f"{100.0 * case.combustion_cov:.2f} %, {case.combustion_timing_sd_deg:.2f}"
                   if case.combustion_cov or case.combustion_timing_sd_deg else "none")
        r = rates(group, "diagnosis", names)
        flagged = r.fa_records if kind == "healthy" else (
            sum(k for k, _ in r.detected.values()), sum(n for _, n in r.detected.values()))
        counts: dict[str, int] = {}
        for o in group:
            for c in o.sources.get("diagnosis", ()):
                counts[c] = counts.get(c, 0) + 1
        what = "healthy" if kind == "healthy" else f"{kind} fault, severity {sev:g}"
        clean = [o for o in group if o.spec.perturbation == "clean" and not o.refused]
        table.rows.append([f"{what}, {rpm:g} rpm, load {load:g}", len(group), scatter,
                           _frac(*flagged),
                           ", ".join("yes" if o.flagged["diagnosis"] else "no" for o in clean)
                           or "-",
                           _frac(*r.source) if kind != "healthy" else "-",
                           ", ".join(f"{c} {k}" for c, k in sorted(counts.items())) or "-"])
    return table


def add_targets(section: Section, cfg: Config, outcomes: Sequence[Outcome],
                names: dict[str, frozenset[str]]) -> None:
    """Judge the targets for every method on all records, and for the diagnosis on the
    clean records alone."""
    preset, half = _preset_half(cfg)
    sets = [("all records", list(outcomes), METHODS)]
    if "clean" in cfg.perturbations:
        sets.insert(0, ("clean records", [o for o in outcomes if o.spec.perturbation == "clean"],
                        ("diagnosis",)))
    for label, group, methods in sets:
        for m in methods:
            r = rates(group, m, names)
            checks = [(f"false alarms <= {FALSE_ALARM_TARGET:.0%} of healthy records",
                       r.fa_records, lambda k, n: k <= FALSE_ALARM_TARGET * n),
                      (f"detection >= {DETECTION_PRESET_TARGET:.0%} at the preset severity",
                       r.detection_at(preset), lambda k, n: k >= DETECTION_PRESET_TARGET * n),
                      (f"detection >= {DETECTION_HALF_TARGET:.0%} at half severity",
                       r.detection_at(half), lambda k, n: k >= DETECTION_HALF_TARGET * n),
                      (f"source correct >= {SOURCE_TARGET:.0%} of detections", r.source,
                       lambda k, n: k >= SOURCE_TARGET * n)]
            for name, (k, n), ok in checks:
                section.target(f"{m}, {label}: {name}", _frac(k, n), ok(k, n) if n else None)


def _measure_part(cfg: Config, rpms: Collection[float] | None,
                  progress: Callable[[str], None] = say
                  ) -> tuple[list[Outcome], dict[str, float]]:
    work = Path(tempfile.mkdtemp(prefix="bench_detect_"))
    timing: dict[str, float] = {}
    try:
        with private_compile_cache("bench_detect_cache_"):
            outcomes = run_corpus(cfg, work, progress, timing, rpms)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return outcomes, timing


def speed_parts(cfg: Config, jobs: int) -> list[tuple[float, ...]]:
    """The corpus' nominal speeds in at most ``jobs`` groups of about equal record counts
    (largest first onto the least loaded group)."""
    counts: dict[float, int] = {}
    for s in build_corpus(cfg):
        counts[s.case.rpm] = counts.get(s.case.rpm, 0) + 1
    groups: list[list[float]] = [[] for _ in range(max(1, min(jobs, len(counts))))]
    sizes = [0] * len(groups)
    for rpm in sorted(counts, key=lambda r: (-counts[r], r)):
        k = sizes.index(min(sizes))
        groups[k].append(rpm)
        sizes[k] += counts[rpm]
    return [tuple(sorted(g)) for g in groups]


def measure(cfg: Config, progress: Callable[[str], None] = say, jobs: int = 1
            ) -> tuple[list[Outcome], dict[str, float]]:
    """Run the corpus in a temporary directory with a private compile cache (the
    integrators of the corpus' lengths are the benchmark's own, and never enter the
    user's cache); returns the outcomes and the time of each stage [s].

    ``jobs`` > 1 runs groups of speeds (:func:`speed_parts`) in that many processes; each
    record is judged as in one process (a job's records share only what one speed and
    load share), and the stage times are then summed over the processes.
    """
    if jobs <= 1:
        return _measure_part(cfg, None, progress)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    parts = speed_parts(cfg, jobs)
    progress(f"diagnosis: {len(parts)} processes, speeds "
             + "; ".join(", ".join(f"{r:g}" for r in g) for g in parts))
    ctx = multiprocessing.get_context("spawn")  # no forked CasADi or thread state
    with ProcessPoolExecutor(len(parts), mp_context=ctx) as pool:
        results = list(pool.map(_measure_part, [cfg] * len(parts), parts))
    order = {s.name: i for i, s in enumerate(build_corpus(cfg))}
    outcomes = sorted((o for out, _ in results for o in out),
                      key=lambda o: order[o.spec.name])
    timing: dict[str, float] = {}
    for _, t in results:
        for k, v in t.items():
            timing[k] = timing.get(k, 0.0) + v
    return outcomes, timing


def report(section: Section, cfg: Config, outcomes: Sequence[Outcome],
           timing: dict[str, float]) -> None:
    """Fill ``section`` with the tables, targets and notes of a measured corpus."""
    n_h = sum(o.spec.case.kind == "healthy" for o in outcomes)
    names = mode_names()
    section.tables += overview_tables(cfg, outcomes, names)
    for key in cfg.perturbations:
        group = [o for o in outcomes if o.spec.perturbation == key]
        section.tables.append(perturbation_table(f"Perturbation `{key}`: "
                                                 f"{PERTURBATIONS[key]}", group, names))
    section.tables.append(perturbation_table("All records (every perturbation)", outcomes,
                                             names))
    section.tables.append(case_table(outcomes, names))
    add_targets(section, cfg, outcomes, names)
    section.notes += [
        f"corpus seed {cfg.seed}; {len(outcomes)} records ({n_h} healthy, "
        f"{len(outcomes) - n_h} faulty), {cfg.repeats} draw(s) per random perturbation; "
        f"healthy at {', '.join(f'{r:g}' for r in cfg.healthy_rpm)} rpm x load "
        f"{', '.join(f'{x:g}' for x in cfg.healthy_loads)}; faults "
        f"({', '.join(cfg.fault_kinds)}) at severities "
        f"{', '.join(f'{s:g}' for s in cfg.severities)} and "
        f"{', '.join(f'{r:g}' for r in cfg.fault_rpm)} rpm, load {FAULT_LOAD:g}",
        f"records: every component as `<component>_accel_m_s2` at {LOGGER_FS_HZ:g} Hz "
        f"(anti-alias brick wall at {ANTI_ALIAS_FRACTION:g} x the lower rate), "
        f"{cfg.default_cycles} cycles unless the perturbation says otherwise; judged by "
        "`enginehealth.jobs.assess.assess_records(paths, rpm=<nominal>, load=<the case's>)` "
        "against the "
        "model's healthy engine, up to "
        f"{CHUNK} records per call",
        "source correct: the faulted component (piston; crankshaft for the bearing fault) is "
        "the only source flagged (diagnosis: anomaly, failure mode not 'transmitted from'; "
        "conventional methods: the flagged component of largest RMS ratio); mode correct: its "
        "failure mode is one of that component's FMEA modes",
        (f"every case's engine has cycle-to-cycle combustion scatter (a healthy diesel's): "
         f"CoV of the heat released per cycle {SCATTER_COV_RANGE[0]:.0%}-"
         f"{SCATTER_COV_RANGE[1]:.0%} (~ CoV of IMEP), start-of-combustion sd "
         f"{SCATTER_TIMING_SD_RANGE[0]:g}-{SCATTER_TIMING_SD_RANGE[1]:g} deg, drawn per case "
         "(by-case table); the model baseline has none" if cfg.scatter else
         "no cycle-to-cycle combustion scatter (Config.scatter = False): every simulated "
         "cycle is the same; a real engine's records scatter more than these"),
        "time by stage (wall time of each process, summed over processes): "
        + ", ".join(f"{k} {v:.1f} s" for k, v in timing.items())
        + " (assess_records includes the model baselines it simulates; the first "
        "simulation of each length compiles its integrator into a private cache)",
    ]


def outcome_rows(outcomes: Sequence[Outcome]) -> Any:
    """One row per record (a pandas DataFrame): what it was (case, perturbation,
    condition) and what the diagnosis concluded, with whether it was right; the wrong
    judgements of a run are then a filter away (``--records-csv``)."""
    import pandas as pd

    rows = []
    for o in outcomes:
        c, k = o.spec.case, o.spec.condition
        flagged = o.flagged.get("diagnosis", frozenset())
        sources = o.sources.get("diagnosis", frozenset())
        want = c.fault_component
        rows.append({
            "record": o.spec.name, "perturbation": o.spec.perturbation, "kind": c.kind,
            "severity": c.severity, "rpm": c.rpm, "load": c.load,
            "speed_factor": c.speed_factor, "cycles": k.cycles, "pulse": k.pulse,
            "start_fraction": k.start_fraction, "drift": k.drift, "noise": k.noise,
            "tones": k.tones, "gain": k.gain, "refused": o.refused,
            "flagged": " ".join(sorted(flagged)), "sources": " ".join(sorted(sources)),
            "false_alarm": want is None and bool(flagged),
            "detected": want is not None and bool(flagged),
            "source_correct": (sources == frozenset([want])) if want and flagged else None,
            "modes": "; ".join(f"{p}: {m}" for p, m in o.modes.items() if p in flagged),
            **{f"ratio_{p}": r for p, r in o.ratios.items()}})
    return pd.DataFrame(rows)


def run(quick: bool = False, cfg: Config | None = None, jobs: int = 1,
        records_csv: Path | None = None) -> Section:
    """Run the section (``quick``: the small corpus of :data:`QUICK`; ``cfg`` overrides;
    ``jobs``: processes, see :func:`measure`; ``records_csv``: also write
    :func:`outcome_rows` there)."""
    cfg = cfg or (QUICK if quick else FULL)

    def fill(section: Section) -> None:
        outcomes, timing = measure(cfg, jobs=jobs)
        if records_csv is not None:
            from enginehealth.fileio import atomic_file

            with atomic_file(records_csv) as fh:
                fh.write(outcome_rows(outcomes).to_csv(index=False))
        report(section, cfg, outcomes, timing)

    return run_section(TITLE, fill)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m benchmarks.diagnosis [--quick] [--repeats N] [--jobs N]
    [--records-csv FILE]``."""
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the small corpus (QUICK)")
    ap.add_argument("--repeats", type=int, default=None, metavar="N",
                    help="draws per random perturbation (FULL: 4)")
    ap.add_argument("--jobs", type=int, default=1, metavar="N",
                    help="processes, each a group of speeds (default 1)")
    ap.add_argument("--records-csv", type=Path, default=None, metavar="FILE",
                    help="also write one row per record (what it was, what was concluded)")
    args = ap.parse_args(argv)
    if args.repeats is not None and args.repeats < 1:
        ap.error(f"--repeats must be at least 1, got {args.repeats}")
    if args.jobs < 1:
        ap.error(f"--jobs must be at least 1, got {args.jobs}")
    cfg = QUICK if args.quick else FULL
    if args.repeats is not None:
        cfg = replace(cfg, repeats=args.repeats)
    print(run(cfg=cfg, jobs=args.jobs, records_csv=args.records_csv).to_markdown())


if __name__ == "__main__":
    main()
