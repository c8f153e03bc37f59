"""The ``assess`` job: judge measured records with the same diagnosis and reports as the
model's scenarios.

Each record becomes a :class:`~enginehealth.signals.record.VibrationRecord` on its
crank-angle grid (:mod:`enginehealth.measurement.processing`) holding only the components
it measures, is judged by :func:`enginehealth.inference.diagnosis.pipeline.diagnose` against its
baseline and written by :func:`enginehealth.reports.writer.write_report`, so
``enginehealth assess`` writes exactly the files and columns of ``enginehealth report``,
one summary row per record and measured component.

How a file becomes a record
---------------------------
* ``name`` is the file's stem (made safe as a folder name, and unique); ``rpm`` the
  speed found for it; ``fs_hz = S * rpm / 120`` with ``S`` samples per 720-degree cycle
  (:func:`~enginehealth.measurement.processing.analysis_samples_per_cycle`); time
  restarts at 0 at the first firing TDC; ``crank_deg`` is the grid's angle.
* ``velocity_mm_s`` holds the ISO-band velocity of each measured component;
  ``provenance`` the record's path, rate, speed source and columns.

Baseline
--------
Without ``--baseline`` each record is compared with the **model's healthy prediction at
its speed**: ``Scenario("model-healthy-<rpm>rpm", rpm=rpm)`` simulated by
:func:`~enginehealth.model.simulate.simulate`, then resampled from its 2400 samples per
cycle to the record's ``S`` by truncating the spectrum of its whole, periodic cycles
(exact for the ISO band) with the same smooth band as the record. Both start at firing
TDC, so their crank angles align sample by sample and their sample rates are equal by
construction. With ``--baseline EARLIER`` another record of the same engine is read and
processed the same way on the same ``S`` samples per cycle, and compared on the crank
angle: its time axis is rescaled to the record's speed (order normalisation), which is
allowed for speeds at most :data:`BASELINE_SPEED_TOLERANCE` (5 %) apart.

Components a record does not measure
------------------------------------
are absent from its record, so nothing about them is judged: they have no rows in the
summary and the fired rules, the report says "not measured", their sector columns and
traces are NaN (empty cells in CSV), and in the report's time series and vibration
figure their record trace is empty, so that only the model's prediction shows.

Long records
------------
The whole record is scored. The report's ``<record>/timeseries.csv`` and
``vibration.png`` show its first :data:`REPORT_CYCLES` cycles (the running-RMS, impact
and risk figures show the whole record), so that a 10-minute record does not become a
gigabyte of text; ``fmea.md`` says how many cycles were scored.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from enginehealth import COMPONENTS, cycle
from enginehealth.errors import InputError
from enginehealth.fileio import check_output_dir, check_output_file
from enginehealth.inference.diagnosis.evidence import SPEED_NOT_CONFIRMED
from enginehealth.inference.diagnosis.fingerprint import is_fingerprint, load_fingerprint
from enginehealth.inference.diagnosis.pipeline import diagnose
from enginehealth.inference.diagnosis.signatures import SignatureLibrary
from enginehealth.jobs.project import NEAR_FRACTION, Calibration, Project
from enginehealth.measurement.processing import (
    RPM_STEP,
    Analysed,
    Speed,
    analyse_record,
    band_transform,
    measure_speed,
    resample_periodic,
)
from enginehealth.measurement.records import read_record
from enginehealth.model.result import SimulationResult
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import MAX_NAME_LENGTH, RESERVED_NAMES
from enginehealth.parallel import map_with_runtime, session
from enginehealth.reports.assessment import Assessment, tabulate
from enginehealth.signals.record import VibrationRecord

#: Cycles of each record written to the report's time series and vibration figure.
REPORT_CYCLES = 100
#: Largest relative speed difference between a record and its ``--baseline`` record.
BASELINE_SPEED_TOLERANCE = 0.05
#: Name of the model baseline at a speed.
MODEL_BASELINE_NAME = "model-healthy-{rpm:g}rpm"

__all__ = [
    "BASELINE_SPEED_TOLERANCE",
    "REPORT_CYCLES",
    "AssessedRecords",
    "BaselineCache",
    "assess",
    "assess_records",
    "extrapolation_warnings",
    "model_baseline",
    "read_task",
    "record_of",
    "record_sources",
    "report_excerpt",
    "safe_name",
    "save_baseline",
    "unique_name",
    "with_twin_spread",
    "write_assessment",
]


def safe_name(stem: str) -> str:
    """A file stem as a report folder name: safe characters, at most
    :data:`~enginehealth.model.scenarios.MAX_NAME_LENGTH` of them."""
    name = re.sub(r"[^A-Za-z0-9._-]+", "-", stem).strip("-.")[:MAX_NAME_LENGTH - 8]
    return name.strip("-.") or "record"


def unique_name(name: str, taken: set[str]) -> str:
    """``name``, or ``name-2``, ``name-3``, ... the first not in ``taken`` (added to it)."""
    out, k = name, 2
    while out in taken:
        out, k = f"{name}-{k}", k + 1
    taken.add(out)
    return out


#: Samples the quantisation step of a CSV channel is estimated from (sorting a whole
#: 10-minute record would cost seconds; a few seconds of signal show its step).
STEP_SAMPLES = 100_000


def raw_sensor_checks(record: Any, analysed: Analysed) -> dict[str, str]:
    """The sensor checks that need the raw channels (dead, flat, clipped against the
    channel's full scale where the file states it, mains pickup), per component:
    ``"ok"`` or the reasons
    (:func:`enginehealth.inference.diagnosis.sensor_check.check_channel`)."""
    from enginehealth.inference.diagnosis.sensor_check import check_channel, quantisation_step

    out: dict[str, str] = {}
    for ch in record.vibration:
        c = ch.spec.component or ""
        step = ch.step if ch.step is not None else quantisation_step(ch.values[:STEP_SAMPLES])
        out[c] = check_channel(ch.values, what=f"{record.path}: {ch.spec.column}",
                               full_scale=ch.full_scale, step=step or None,
                               fs_hz=record.fs_hz, rpm=analysed.rpm)
    return out


def phase_source(analysed: Analysed) -> str:
    """How the crank angle of an analysed record is known: ``"tdc_pulse"``,
    ``"rev_pulse"`` or ``"assumed"``
    (:data:`enginehealth.inference.diagnosis.evidence.PHASE_SOURCES`)."""
    if analysed.speed.tracked:      # cycles timed by order tracking: phase still unknown
        return "assumed"
    return {1: "tdc_pulse", 2: "rev_pulse"}.get(analysed.speed.pulses_per_cycle, "assumed")


def record_of(name: str, analysed: Analysed,
              sensor_checks: Mapping[str, str] | None = None) -> VibrationRecord:
    """A processed file as the record the diagnosis reads (module docstring).

    Parameters
    ----------
    name : str
        Record name for the report.
    analysed : Analysed
        From :func:`~enginehealth.measurement.processing.analyse_record`.
    sensor_checks : mapping of str to str, optional
        :func:`raw_sensor_checks` of the file (every channel ``"ok"`` by default).
    """
    return VibrationRecord(
        name=name, rpm=float(analysed.rpm), fs_hz=float(analysed.fs_hz),
        crank_deg=analysed.crank_deg,
        velocity_mm_s={c: analysed.velocity_mm_s[c] for c in COMPONENTS
                       if c in analysed.velocity_mm_s},
        periodic=False,
        provenance={"source": "measurement", "path": analysed.path,
                    "source_fs_hz": analysed.source_fs_hz,
                    "samples_per_cycle": analysed.samples_per_cycle,
                    "cycles": analysed.n_cycles, "speed_source": analysed.speed.source,
                    "start_s": analysed.start_s, "columns": dict(analysed.columns),
                    "phase_source": phase_source(analysed),
                    "speed_confirmed": bool(analysed.speed.confirmed),
                    "sensor_checks": dict(sensor_checks or {})},
    )


def record_sources(args: Sequence[str | Path]) -> list[str | Path]:
    """Record files named by files, directories, globs
    (:func:`~enginehealth.measurement.records.expand_record_paths`) or fsspec URLs
    (``s3://bucket/a.csv``, kept as they are, read where they are), in the order given."""
    from enginehealth.distributed import is_url
    from enginehealth.measurement.records import expand_record_paths

    if not any(is_url(a) for a in args):
        return list(expand_record_paths(args))
    out: list[str | Path] = []
    seen: set[str] = set()
    for arg in args:
        found: list[str | Path] = [str(arg)] if is_url(arg) else list(
            expand_record_paths([arg]))
        for q in found:
            key = str(q) if is_url(q) else os.path.realpath(q)
            if key not in seen:
                seen.add(key)
                out.append(q)
    return out


def source_stem(source: str | Path) -> str:
    """The stem a record's name is made from: a file's, or the last part of a URL's."""
    from enginehealth.distributed import is_url, url_name

    return Path(url_name(str(source))).stem if is_url(source) else Path(source).stem


def read_task(runtime: Any, item: tuple[str | Path, float | None, dict[str, Any]]
              ) -> tuple[Analysed, dict[str, str]]:
    """Read, process and check one record: the task ``assess`` runs per record, here or
    on a Dask worker (``item``: the record's path or URL, ``--rpm``, the reader's keyword
    arguments, with ``"rpm_told_by"`` when the speed is not ``--rpm`` but another
    source's, :func:`_told_speed`; ``runtime`` is not used). A URL is fetched with
    fsspec by the process that reads it and reported under its URL."""
    from enginehealth.distributed import fetch_url, is_url

    source, rpm, read_kw = item
    read_kw = dict(read_kw)
    told_by = read_kw.pop("rpm_told_by", None)
    if not is_url(source):
        rec = read_record(source, **read_kw)
        a = analyse_record(rec, rpm=None if told_by else rpm,
                           speed=_told_speed(rec, rpm, told_by))
        return a, raw_sensor_checks(rec, a)
    with fetch_url(str(source)) as local:
        rec = read_record(local, **read_kw)
        a = analyse_record(rec, rpm=None if told_by else rpm,
                           speed=_told_speed(rec, rpm, told_by))
        checks = raw_sensor_checks(rec, a)

    def named(text: str) -> str:
        return text.replace(str(local), str(source))

    a = dataclasses.replace(a, path=str(source), notes=tuple(map(named, a.notes)),
                            warnings=tuple(map(named, a.warnings)))
    return a, {c: named(v) for c, v in checks.items()}


def _told_speed(rec: Any, rpm: float | None, told_by: str | None) -> Speed | None:
    """The speed of a record without a pulse or an ``rpm`` column of its own, ``told_by``
    another source than ``--rpm`` (a fingerprint's speed): only told, so order tracking
    must find it in the record. None otherwise (``--rpm``, or the record's own)."""
    if told_by is None or rpm is None or rec.find("pulse") is not None \
            or rec.find("rpm") is not None:
        return None
    return Speed(float(rpm), told_by, told=True)


def _view_of(record: VibrationRecord) -> SimulationResult:
    """A record in the shape the report writer draws and tabulates (zeros for what a
    measurement has no counterpart of: pressure; NaN for unmeasured components)."""
    n = record.n_samples
    zeros = np.zeros(n)
    zeros.setflags(write=False)
    nan = np.full(n, np.nan)
    return SimulationResult(
        scenario=record.name, rpm=record.rpm, fs_hz=record.fs_hz, t_s=record.t_s,
        crank_deg=record.crank_deg,
        velocity_mm_s={c: record.velocity_mm_s.get(c, nan) for c in COMPONENTS},
        displacement_m={c: zeros for c in COMPONENTS},
        acceleration_m_s2={c: zeros for c in COMPONENTS},
        pressure_pa=zeros, seed=0, info={**record.provenance, "record": True})


# --------------------------------------------------------------------------------------
# baselines
# --------------------------------------------------------------------------------------

def model_baseline(rpm: float, samples_per_cycle: int, params: Any = None,
                   settings: Any = None, where: str = "record",
                   runtime: Runtime | None = None,
                   load: float | None = None) -> tuple[Any, SimulationResult]:
    """The model's healthy engine at ``rpm``, on ``samples_per_cycle`` samples per cycle.

    Parameters
    ----------
    rpm : float
        Crank speed [rev/min], within the model's range (300..2600).
    samples_per_cycle : int
        Grid of the records it is compared with.
    params : ParameterSet, optional
        Engine parameters (defaults).
    settings : SimulationSettings, optional
        Simulation settings (defaults).
    where : str
        The record, for the error message.
    runtime : Runtime, optional
        Built model to reuse.
    load : float, optional
        Engine load, fraction of full load [-] (the scenario default, 0.75, when not
        given): a healthy engine at full load vibrates more than the model at 0.75.

    Returns
    -------
    (Scenario, SimulationResult)
        The healthy scenario (for the report's scenario table) and its result.

    Raises
    ------
    InputError
        A speed outside the model's range.
    """
    from enginehealth.model.parameters import ParameterSet
    from enginehealth.model.scenarios import RPM_RANGE, Scenario
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate

    lo, hi = RPM_RANGE
    if not lo <= rpm <= hi:
        raise InputError(f"{where}: speed {rpm:g} rpm is outside the model's range "
                         f"[{lo:g}, {hi:g}] rpm, so the model has no healthy baseline for it; "
                         "compare with an earlier record of the engine instead "
                         "(--baseline EARLIER.csv)")
    params = params or ParameterSet.default()
    settings = settings or SimulationSettings()
    extra = {} if load is None else {"load": float(load)}
    scenario = Scenario(name=MODEL_BASELINE_NAME.format(rpm=rpm)
                        + ("" if load is None else f"-load{load:g}"),
                        description=f"the model's healthy engine at the measured speed, "
                                    f"{rpm:g} rpm"
                                    + ("" if load is None else f", load {load:g}")
                                    + " (baseline of measured records)", rpm=rpm, **extra)
    sim = simulate(scenario, params, settings, runtime)
    n_out = settings.cycles * int(samples_per_cycle)
    fs = samples_per_cycle * rpm / cycle.CYCLE_SECONDS_RPM

    def rs(x: np.ndarray, band: bool = True) -> np.ndarray:
        return resample_periodic(x, n_out, sim.fs_hz, rpm if band else None)

    k = np.arange(n_out)
    result = SimulationResult(
        scenario=scenario.name, rpm=float(rpm), fs_hz=fs, t_s=k / fs,
        crank_deg=(k % samples_per_cycle) * (cycle.CYCLE_DEG / samples_per_cycle),
        velocity_mm_s={c: rs(sim.velocity_mm_s[c]) for c in COMPONENTS},
        displacement_m={c: rs(sim.displacement_m[c]) for c in COMPONENTS},
        acceleration_m_s2={c: rs(sim.acceleration_m_s2[c]) for c in COMPONENTS},
        pressure_pa=rs(sim.pressure_pa, band=False), seed=scenario.seed,
        info={**sim.info, "resampled_to_samples_per_cycle": int(samples_per_cycle)},
    )
    return scenario, result


#: Cycles the twin's level spread is taken to rest on (its degrees of freedom in the
#: level tests' Welch-Satterthwaite sum): many, a spread from sensitivities, not scatter.
TWIN_SPREAD_CYCLES = 1000


def with_twin_spread(record: VibrationRecord, spread: Mapping[str, Sequence[float]]
                     ) -> VibrationRecord:
    """A model baseline whose synchronous levels carry the calibrated twin's spread as
    their standard errors (``provenance["sync_levels"]``, which the level tests read
    instead of the scatter-free model's own), component by component: ``se = level x
    (exp(spread) - 1)``, overall and per sector."""
    from enginehealth.inference.diagnosis.synchronous import sync_levels, synchronous_average
    from enginehealth.signals.metrics import band_limited

    band = band_limited(record)
    s = record.samples_per_cycle
    levels = {}
    for c in record.components:
        lv = sync_levels(synchronous_average(band[c], s, f"{record.name}: {c}"))
        sd = np.expm1(np.asarray(spread.get(c, np.zeros(17)), dtype=float))
        levels[c] = dataclasses.replace(lv, overall_se=float(lv.overall * sd[0]),
                                        sectors_se=lv.sectors * sd[1:],
                                        n_cycles=TWIN_SPREAD_CYCLES)
    return dataclasses.replace(record, provenance={**record.provenance, "sync_levels": levels})


def _params_key(params: Any) -> tuple[Any, ...]:
    """Every value, bound and source of a parameter set (defaults when None), hashable."""
    from enginehealth.model.parameters import ParameterSet

    params = params or ParameterSet.default()
    return tuple((g, n, repr(p)) for g, table in sorted(params.groups.items())
                 for n, p in sorted(table.items()))


class BaselineCache:
    """Model baselines (:func:`model_baseline`) kept between ``assess`` calls.

    The model's healthy engine at a speed is a deterministic simulation (its seed is the
    scenario's), so a caller that assesses many records at the same speeds - a monitor
    loop, a benchmark, a notebook - simulates each once. The object is explicit: the
    caller creates it and passes it to :func:`assess` / :func:`assess_records`; nothing
    is kept at module level. Entries are keyed on everything that determines the
    result: speed [rev/min], samples per cycle, load, every parameter (value, bounds,
    source) and every simulation setting (:meth:`SimulationSettings.key
    <enginehealth.model.settings.SimulationSettings.key>`). At most ``size`` entries
    are kept, the least recently used dropped first.

    Parameters
    ----------
    size : int
        Most baselines kept (each about 5 x 4 arrays of ``cycles x samples_per_cycle``
        floats: 0.3 MB at 8 cycles of 768 samples).
    """

    def __init__(self, size: int = 16) -> None:
        if not isinstance(size, int) or size < 1:
            raise InputError(f"BaselineCache: size must be an integer >= 1, got {size!r}")
        self.size = size
        self._entries: OrderedDict[tuple[Any, ...], tuple[Any, SimulationResult]] = \
            OrderedDict()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, rpm: float, samples_per_cycle: int, params: Any = None, settings: Any = None,
            where: str = "record", runtime: Runtime | None = None,
            load: float | None = None) -> tuple[Any, SimulationResult]:
        """:func:`model_baseline` with these arguments, simulated only on a miss."""
        from enginehealth.model.settings import SimulationSettings

        key = (float(rpm), int(samples_per_cycle), None if load is None else float(load),
               _params_key(params), (settings or SimulationSettings()).key())
        if key in self._entries:
            self.hits += 1
            self._entries.move_to_end(key)
            return self._entries[key]
        self.misses += 1
        value = model_baseline(rpm, samples_per_cycle, params, settings, where, runtime, load)
        res = value[1]
        for arr in (res.t_s, res.crank_deg, res.pressure_pa, *res.velocity_mm_s.values(),
                    *res.displacement_m.values(), *res.acceleration_m_s2.values()):
            arr.setflags(write=False)   # shared by later calls: nobody may change it
        self._entries[key] = value
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)
        return value


def _baseline_speed(rec: Any, rpm: float | None, records_rpm: float) -> Speed:
    """The first guess at a baseline record's speed: its own pulse; else its ``rpm``
    column, the typed ``--rpm`` or the records' speed, each only *told* (order tracking
    must find it in the baseline's vibration, :func:`_analyse_baseline`): the typed speed
    is the records', not necessarily the baseline's."""
    if rec.find("pulse") is not None:
        return measure_speed(rec, None)
    if rec.find("rpm") is not None:
        return dataclasses.replace(measure_speed(rec, None), told=True)
    if rpm is not None:
        return Speed(float(rpm), "--rpm", told=True)
    return Speed(float(records_rpm), "the records' speed", told=True)


def _analyse_baseline(rec: Any, samples_per_cycle: int, speed: Speed,
                      records: Any) -> Analysed:
    """A baseline record analysed at its own speed: from its pulse, or found by order
    tracking from ``speed``; when the vibration shows a comb at another speed, tracked
    from that one. Refused when its vibration confirms no speed (module docstring)."""
    b = analyse_record(rec, samples_per_cycle=samples_per_cycle, speed=speed)
    if not b.speed.confirmed and b.speed.shown_rpm is not None:
        again = Speed(round(b.speed.shown_rpm / RPM_STEP) * RPM_STEP,
                      "the comb of its vibration", told=True)
        retry = analyse_record(rec, samples_per_cycle=samples_per_cycle, speed=again)
        if retry.speed.confirmed:
            return retry
    if not b.speed.confirmed:
        paths = ", ".join(dict.fromkeys(a.path for a in records))
        raise InputError(
            f"{rec.path}: the baseline record's own speed cannot be confirmed "
            f"({b.speed.doubt}), so it has no common speed with {paths} to compare on; a "
            "baseline record needs a tdc_pulse or rev_pulse column, or vibration whose "
            "engine cycles order tracking finds near the speed given (--rpm)")
    return b


def _record_baseline(name: str, analysed: Analysed, target: Analysed) -> VibrationRecord:
    """An earlier record, on the target's grid, re-timed to the target's speed."""
    _check_record_baseline(analysed, target)
    retimed = dataclasses.replace(analysed, rpm=target.rpm, fs_hz=target.fs_hz)
    return record_of(name, retimed)


def _check_record_baseline(analysed: Analysed, target: Analysed) -> None:
    """Refuse an earlier record as the target's baseline at another speed (beyond
    :data:`BASELINE_SPEED_TOLERANCE`) or without a component the target measures."""
    ratio = analysed.rpm / target.rpm
    if abs(ratio - 1.0) > BASELINE_SPEED_TOLERANCE:
        raise InputError(
            f"{analysed.path}: baseline record runs at {analysed.rpm:g} rpm, {target.path} at "
            f"{target.rpm:g} rpm ({abs(ratio - 1.0):.1%} apart, more than "
            f"{BASELINE_SPEED_TOLERANCE:.0%}); compare records taken at the same speed")
    missing = [c for c in target.velocity_mm_s if c not in analysed.velocity_mm_s]
    if missing:
        raise InputError(f"{analysed.path}: baseline record has no column for "
                         f"{', '.join(missing)}, which {target.path} measures; a baseline "
                         "record must measure the same components")


# --------------------------------------------------------------------------------------
# report views
# --------------------------------------------------------------------------------------

def report_excerpt(result: SimulationResult, present: Sequence[str],
                   cycles: int = REPORT_CYCLES) -> SimulationResult:
    """The first ``cycles`` cycles of a record's result, for the report's files.

    Measured components get their band-limited acceleration [m/s^2] and displacement [m]
    from the velocity (frequency domain, ISO band); unmeasured ones are NaN throughout,
    which the time series writes as empty cells and the figure leaves blank.
    """
    S = cycle.samples_per_cycle(result.fs_hz, result.rpm)
    n = min(result.t_s.size, max(1, cycles) * S)
    nan = np.full(n, np.nan)
    vel, acc, disp = {}, {}, {}
    for c in COMPONENTS:
        if c in present:
            v = np.array(result.velocity_mm_s[c][:n])
            vel[c] = v
            acc[c] = band_transform(v, result.fs_hz, result.rpm, 1) / 1000.0
            disp[c] = band_transform(v, result.fs_hz, result.rpm, -1) / 1000.0
        else:
            vel[c] = acc[c] = disp[c] = nan
    return dataclasses.replace(
        result, t_s=result.t_s[:n], crank_deg=result.crank_deg[:n], velocity_mm_s=vel,
        displacement_m=disp, acceleration_m_s2=acc, pressure_pa=result.pressure_pa[:n])


# --------------------------------------------------------------------------------------
# the whole job
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class AssessedRecords:
    """Everything ``write_report`` needs for a set of records, and what to tell the user.

    Attributes
    ----------
    assessment : Assessment
        Scores of every record and measured component.
    results : list of SimulationResult
        The report view of each record (:func:`report_excerpt`).
    baselines : dict[str, SimulationResult]
        Record name -> report view of its baseline.
    scenarios : list of Scenario
        The model baselines' scenarios (empty with ``--baseline``).
    records : dict[str, str]
        Record name -> one line on the record (file, length, speed, grid, components).
    notes, warnings : list of str
        What was assumed or done, and doubts about the data.
    aligned : dict[str, VibrationRecord]
        Record name -> the record as judged (trimmed to start at firing TDC).
    failed : dict[str, str]
        Record name -> why it could not be judged (its baseline refused it: another
        speed, another sensor set, no common speed); it has no rows, the others are
        judged.
    """

    assessment: Assessment
    results: list[SimulationResult]
    baselines: dict[str, SimulationResult]
    scenarios: list[Any]
    records: dict[str, str]
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    aligned: dict[str, VibrationRecord] = field(default_factory=dict, repr=False)
    failed: dict[str, str] = field(default_factory=dict)

    def meta(self) -> dict[str, Any]:
        """Entries for the report's ``meta`` (seeds, and one line per record)."""
        seeds = {name: 0 for name in self.records}
        seeds.update({s.name: s.seed for s in self.scenarios})
        out: dict[str, Any] = {"seeds": seeds}
        for name, text in self.records.items():
            out[f"record {name}"] = text
        for name, text in self.failed.items():
            out[f"record {name} not judged"] = text
        for k, text in enumerate(self.notes, 1):
            out[f"note {k}"] = text
        for k, text in enumerate(self.warnings, 1):
            out[f"warning {k}"] = text
        return out


def _describe(name: str, a: Analysed, baseline: str) -> str:
    comps = ", ".join(f"{c} ({a.columns[c]})" for c in a.velocity_mm_s)
    # the cycles scored are printed by the report from the judgement (Assessment.cycles)
    return (f"{a.path}: {a.rpm:g} rpm (speed from "
            f"{a.speed.source}), recorded at {a.source_fs_hz:g} Hz and analysed on "
            f"{a.samples_per_cycle} samples per 720° cycle ({a.fs_hz:.6g} Hz); report time "
            f"series and vibration figure show the first {min(a.n_cycles, REPORT_CYCLES)} "
            f"cycles; measured: {comps}; baseline: {baseline}")


def assess_records(paths: Sequence[str | Path], *,
                   rpm: float | Mapping[str | Path, float] | None = None,
                   fs_hz: float | None = None, baseline: str | Path | None = None,
                   channel_map: str | Path | None = None, interpolate_gaps: bool = False,
                   ignore_unknown_columns: bool = False, params: Any = None,
                   inference: Any = None, settings: Any = None,
                   knowledge: Any = None, runtime: Runtime | None = None,
                   load: float | None = None,
                   progress: Callable[[str], None] | None = None,
                   life: Any = None, severity: bool = True, scheduler: Any = None,
                   jobs: int = 1, baseline_cache: BaselineCache | None = None,
                   signatures: bool | SignatureLibrary = True,
                   twin_spread: Mapping[str, Sequence[float]]
                   | Callable[[float], Mapping[str, Sequence[float]]] | None = None
                   ) -> AssessedRecords:
    """Read, process and score measured records against their baselines.

    ``life`` (a :class:`~enginehealth.inference.risk.likelihood.LifeSettings`) re-scores the
    likelihood from running hours, life models and the vibration evidence and gives each
    risk its spread (:func:`~enginehealth.inference.risk.likelihood.assess_likelihood`);
    None keeps the constant likelihood.

    Parameters
    ----------
    paths : sequence of path
        Record files (see :func:`~enginehealth.measurement.records.expand_record_paths`).
    rpm : float or mapping of path to float, optional
        Engine speed [rev/min] for records without a pulse (and cross-check with one);
        a mapping gives it per record (keyed by the paths as given; a record it leaves
        out has none), as a fleet manifest's ``rpm`` column does.
    fs_hz : float, optional
        Sample rate [Hz] of CSV records without ``time_s``.
    baseline : path, optional
        An earlier record of the same engine to compare with instead of the model.
    channel_map : path, optional
        Channel map for every record (WAV and the named formats: by default the
        ``.toml`` beside each; CSV: header names -> columns, only when given).
    ignore_unknown_columns : bool
        CSV: leave out header names that are not columns (with a note) instead of
        refusing the file.
    interpolate_gaps : bool
        Fill short gaps by linear interpolation instead of refusing the record.
    params : ParameterSet, optional
        Engine parameters of the model baseline.
    inference : InferenceSettings, optional
        Zone table and likelihoods (defaults).
    settings : SimulationSettings, optional
        Simulation settings of the model baseline.
    knowledge : Knowledge, optional
        FMEA knowledge (packaged by default).
    runtime : Runtime, optional
        Built model to reuse for the model baselines.
    load : float, optional
        The engine's load during the records, fraction of full load, for the model
        baseline (the scenario default, 0.75, when not given).
    progress : callable, optional
        Called with each record's path once it is processed.
    severity : bool
        Size each flagged fault in the model's terms (the summary's ``fault_*``
        columns, :mod:`enginehealth.calibration.severity`).
    life : LifeSettings, optional
        Running hours and life models for the likelihood (above).
    scheduler : str or distributed.Client, optional
        Read and process the records on a Dask cluster (``"local"``, an address or a
        Client, :func:`enginehealth.parallel.session`) instead of here; the judgement
        is the same, bit for bit.
    jobs : int
        Local worker processes that read the records without ``scheduler`` (1: in
        this process).
    baseline_cache : BaselineCache, optional
        Model baselines kept from earlier calls (and filled by this one); without it
        each call simulates its own.
    signatures : bool or SignatureLibrary
        Name the source of a record's anomalies by the model's fault signatures where
        one fits (:mod:`enginehealth.inference.diagnosis.signatures`; short simulations at each
        record speed with a flag); False keeps the largest-change rule alone. A
        :class:`~enginehealth.inference.diagnosis.signatures.SignatureLibrary` (at the records'
        load) is used and filled instead of a new one, so that several calls share its
        runs.

    twin_spread : mapping of str to sequence of float, or callable, optional
        Component -> the calibrated twin's level spread [log units], overall then the
        16 sectors, or a function of the record's speed giving it
        (``Calibration.spread_at`` of a calibrated config: measured near a calibration
        speed, :func:`enginehealth.calibration.fit.twin_spread` elsewhere): the model
        baseline's levels carry it as their standard error, so that the level tests
        allow for what the calibration could not pin down (:func:`with_twin_spread`).

    Returns
    -------
    AssessedRecords

    Raises
    ------
    InputError, ConfigError
        Bad records, channel maps or speeds, naming file, column and row.
    """
    from enginehealth.inference.settings import InferenceSettings

    if not paths:
        raise InputError("no record to assess")
    inference = inference or InferenceSettings.default()
    runtime = runtime if runtime is not None else Runtime()
    read_kw = {"fs_hz": fs_hz, "channel_map": channel_map, "interpolate_gaps": interpolate_gaps,
               "ignore_unknown_columns": ignore_unknown_columns}
    fingerprint = load_fingerprint(baseline) if baseline is not None \
        and is_fingerprint(baseline) else None
    told: dict[str, Any] = {}
    if rpm is None and fingerprint is not None:  # the speed the fingerprint was made at
        told = {"rpm_told_by": f"the speed of the fingerprint {baseline}"}
    taken: set[str] = set(RESERVED_NAMES)  # the report's own files are not record names
    names = [unique_name(safe_name(source_stem(p)), taken) for p in paths]
    analysed: dict[str, Analysed] = {}
    notes: list[str] = []
    warns: list[str] = []
    checks: dict[str, dict[str, str]] = {}
    speeds = rpm if isinstance(rpm, Mapping) else None   # per record (a fleet manifest)
    if speeds is not None:
        rpm = None
    items = [(p, fingerprint.rpm if told else speeds.get(p) if speeds is not None else rpm,
              {**read_kw, **told}) for p in paths]
    with session(scheduler) as client:  # the raw records stay where they are read
        done = map_with_runtime(read_task, items, runtime, jobs=max(1, jobs),
                                scheduler=client)
        for name, path, (a, chk) in zip(names, paths, done, strict=True):
            checks[name] = chk
            analysed[name] = a
            notes += list(a.notes)
            warns += list(a.warnings)
            if progress:
                progress(str(path))

    records = {n: record_of(n, a, checks[n]) for n, a in analysed.items()}
    unjudged: dict[str, str] = {}  # record -> why it has no judgement (its baseline)
    baselines: dict[str, VibrationRecord] = {}
    base_views: dict[str, SimulationResult] = {}
    base_label: dict[str, str] = {}
    scenarios: list[Any] = []
    if baseline is None:
        simulated: dict[tuple[float, int], tuple[Any, SimulationResult]] = {}
        cache = baseline_cache if baseline_cache is not None else BaselineCache()
        for name, a in analysed.items():
            key = (a.rpm, a.samples_per_cycle)
            if key not in simulated:  # one simulation per speed and grid
                scen, res = cache.get(a.rpm, a.samples_per_cycle, params, settings, a.path,
                                      runtime, load)
                # a record's name, or another grid's baseline at the same speed (a pulse
                # record and a tracked one at 1020.2 rpm): each baseline its own name
                if res.scenario in taken:
                    res = dataclasses.replace(res, scenario=unique_name(res.scenario + "-model",
                                                                    taken))
                    scen = dataclasses.replace(scen, name=res.scenario)
                simulated[key] = scen, res
                scenarios.append(scen)
                taken.add(scen.name)
            scen, res = simulated[key]
            baselines[name], base_views[name] = res.record, res
            base_label[name] = f"{res.scenario} (the model's healthy engine at this speed)"
            spread = twin_spread(a.rpm) if callable(twin_spread) else twin_spread
            if spread:
                baselines[name] = with_twin_spread(res.record, spread)
                base_label[name] = (f"{res.scenario} (the model calibrated to this engine, "
                                    "at this speed)")
    elif fingerprint is not None:
        fp = fingerprint
        stem = safe_name(Path(baseline).stem)
        # the fingerprint resampled to each record's grid, length and sensor set: each
        # distinct one its own name (the diagnosis keeps bands by baseline name: two of
        # one name judged a tracked record on a pulse record's grid, every part anomalous)
        made: dict[tuple[float, float, int, tuple[str, ...]], VibrationRecord] = {}
        for name, a in analysed.items():
            comps = tuple(records[name].components)
            missing = [c for c in comps if c not in fp.components]
            if missing:  # this record only: the others are judged (issue 25 item 4)
                unjudged[name] = (f"{baseline}: the fingerprint has no {', '.join(missing)}, "
                                  f"which {a.path} measures; make one with the same sensors")
                continue
            key = (a.rpm, a.fs_hz, a.n_cycles, comps)
            if key not in made:
                try:
                    b = fp.to_record(a.rpm, a.fs_hz, a.n_cycles, name=f"baseline-{stem}")
                except InputError as exc:
                    unjudged[name] = f"{a.path}: {exc}"
                    continue
                b = dataclasses.replace(b, name=unique_name(b.name, taken))
                made[key] = dataclasses.replace(
                    b, velocity_mm_s={c: b.velocity_mm_s[c] for c in comps},
                    provenance={**b.provenance,
                                "sync_levels": {c: fp.sync_levels(c) for c in comps}})
            b = made[key]
            baselines[name] = b
            base_views[name] = report_excerpt(_view_of(b), list(comps))
            base_label[name] = (f"{b.name} (fingerprint {baseline} of this engine, made from "
                                f"{fp.n_cycles} cycles at {fp.rpm:g} rpm)")
    else:
        rec = read_record(baseline, **read_kw)
        speed = _baseline_speed(rec, rpm, next(iter(analysed.values())).rpm)
        base_checks: dict[str, str] | None = None
        stem = safe_name(Path(baseline).stem)
        by_grid: dict[tuple[float, int], VibrationRecord] = {}
        several = len({(a.rpm, a.samples_per_cycle) for a in analysed.values()}) > 1
        on_grid: dict[int, Analysed] = {}
        for name, a in analysed.items():
            key = (a.rpm, a.samples_per_cycle)
            if key not in by_grid:
                if a.samples_per_cycle not in on_grid:
                    b = _analyse_baseline(rec, a.samples_per_cycle, speed, analysed.values())
                    speed = b.speed  # the speed found: the next grid re-times the same cycles
                    if base_checks is None:
                        base_checks = raw_sensor_checks(rec, b)
                        failed = {c: v for c, v in base_checks.items() if v != "ok"}
                        if failed:
                            raise InputError(
                                f"{rec.path}: the baseline record fails its sensor checks, "
                                "so nothing can be compared with it: "
                                + "; ".join(failed.values()))
                        notes += list(b.notes)
                        warns += list(b.warnings)
                    on_grid[a.samples_per_cycle] = b
                b = on_grid[a.samples_per_cycle]
                try:  # another speed or sensor set: this record only (issue 25 item 4)
                    _check_record_baseline(b, a)
                except InputError as exc:
                    unjudged[name] = str(exc)
                    continue
                bname = f"baseline-{stem}" + (f"-at-{a.rpm:g}rpm" if several else "")
                by_grid[key] = _record_baseline(unique_name(bname, taken), b, a)
            baselines[name] = by_grid[key]
            base_label[name] = (f"{baselines[name].name} (record {rec.path}, re-timed to "
                                f"{a.rpm:g} rpm)")
        del rec

    names = [n for n in names if n not in unjudged]
    if not names:  # nothing left to judge: the reasons are the error
        raise InputError("; ".join(dict.fromkeys(unjudged.values())))
    if isinstance(signatures, SignatureLibrary):
        library: SignatureLibrary | None = signatures
    else:
        library = SignatureLibrary(params=params, settings=settings, runtime=runtime,
                                   load=0.75 if load is None else load) if signatures else None
    diagnosis = diagnose([records[n] for n in names], baselines, inference, knowledge,
                         signatures=library)
    calibrated = _calibration(diagnosis)
    if calibrated:  # judge against the baseline at the common gain: what is left is real
        for n, (factor, text) in calibrated.items():
            notes.append(f"{analysed[n].path}: {text}")
            b = baselines[n]
            scaled = unique_name(f"{b.name}-x{factor:.2f}", taken)  # one name, one baseline
            baselines[n] = dataclasses.replace(
                b, name=scaled,
                velocity_mm_s={c: v * factor for c, v in b.velocity_mm_s.items()})
            spread = twin_spread(b.rpm) if callable(twin_spread) else twin_spread
            if spread and baseline is None:  # the twin's levels scale alike
                baselines[n] = with_twin_spread(baselines[n], spread)
            base_label[n] += f", scaled by the calibration factor {factor:.3f}"
        diagnosis = diagnose([records[n] for n in names], baselines, inference, knowledge,
                             signatures=library)
    rescored = None
    if life is not None:
        from enginehealth.inference.risk.likelihood import assess_likelihood

        rescored = assess_likelihood(diagnosis, life)
        diagnosis = rescored.diagnosis
    assessment = tabulate(diagnosis, rescored)
    if severity:
        from enginehealth.calibration.severity import Libraries, estimate_diagnosis
        from enginehealth.reports.trend import with_severity
        assessment = with_severity(assessment, estimate_diagnosis(
            diagnosis, baselines, Libraries(params=params, settings=settings, runtime=runtime),
            0.75 if load is None else load))
    views = [report_excerpt(_view_of(diagnosis.aligned[n]), records[n].components)
             for n in names]
    if baseline is not None or calibrated:
        base_views.update({n: report_excerpt(_view_of(baselines[n]), records[n].components)
                           for n in names if baseline is not None or n in calibrated})
    for n in names:
        ph = diagnosis.phase[n]
        if ph.source not in ("pulse", "model", SPEED_NOT_CONFIRMED.source):  # that: a warning
            notes.append(f"{analysed[n].path}: crank phase {ph.source}: {ph.explanation}")
    lines = {n: _describe(n, analysed[n], base_label[n]) for n in names}
    return AssessedRecords(assessment, views, base_views, scenarios, lines,
                           list(dict.fromkeys(notes)), list(dict.fromkeys(warns)),
                           dict(diagnosis.aligned),
                           {n: unjudged[n] for n in unjudged})



def _calibration(diagnosis: Any) -> dict[str, tuple[float, str]]:
    """Records whose difference from their baseline is one uniform gain on every channel
    with unchanged shape (another sensor mount, another amplifier gain): record -> (gain,
    explanation), from :attr:`Diagnosis.gain
    <enginehealth.inference.diagnosis.judgement.Diagnosis.gain>`."""
    return {name: (factor, f"calibration difference, not a component fault: {text}; "
                   f"the record is judged against the baseline scaled by {factor:.3f} "
                   "(check the sensors' gains and mounting against the baseline's)")
            for name, (factor, uniform, text) in diagnosis.gain.items() if uniform}


def save_baseline(assessed: AssessedRecords, path: str | Path,
                  calibrated: bool = False) -> Path:
    """Store the fingerprint of a known-healthy engine from the one record ``assessed``
    judged (``assess RECORD --save-baseline FILE``): refused unless every channel passed
    its sensor checks, the crank phase is known and nothing departs from the baseline.
    ``calibrated``: the record was judged against the model calibrated to this engine
    (``--config DIR/engine.toml``); without it a departure is refused with a message
    that names ``enginehealth calibrate``: a real engine is never the nominal model.

    Raises
    ------
    InputError, ConfigError
        More than one record, a failed check, an anomaly, an unusable path.
    """
    from enginehealth.inference.diagnosis.fingerprint import (
        Provenance,
        fingerprint_from_record,
        save_fingerprint,
        sensors_from_columns,
    )

    names = list(assessed.aligned)
    if len(names) != 1:
        raise InputError(f"--save-baseline: give exactly one record of the healthy engine, "
                         f"got {len(names)}")
    name = names[0]
    judged = assessed.assessment.judgements[name]
    bad = [f"{c}: {j.sensor_check}" for c, j in judged.items() if j.sensor_check != "ok"]
    if bad:
        raise InputError(f"--save-baseline: {name}: a channel failed its checks ({'; '.join(bad)})")
    phase = assessed.assessment.phase[name]
    if not phase.reliable:
        raise InputError(f"--save-baseline: {name}: the crank phase is not known "
                         f"({phase.explanation}); record with a TDC pulse")
    flagged = [c for c, j in judged.items() if j.anomaly.flag]
    if flagged and not calibrated:
        raise InputError(
            f"--save-baseline: {name}: {', '.join(flagged)} depart(s) from the nominal TF85 "
            "model, to which this engine is not calibrated; if the engine is healthy, "
            "calibrate the model to it first (enginehealth calibrate RECORD..., then "
            "assess RECORD --config enginehealth-calibration/engine.toml --save-baseline "
            "FILE)")
    if flagged:
        raise InputError(f"--save-baseline: {name}: {', '.join(flagged)} depart(s) from the "
                         "model calibrated to this engine; a baseline must be a healthy "
                         "engine")
    rec = assessed.aligned[name]
    fp = fingerprint_from_record(
        rec, sensors=sensors_from_columns(dict(rec.provenance.get("columns", {}))),
        provenance=Provenance(source=str(rec.provenance.get("path", name)),
                              notes=(f"crank phase: {phase.source}",)))
    return save_fingerprint(fp, path)


def extrapolation_warnings(assessed: AssessedRecords, calibration: Calibration) -> list[str]:
    """One warning per record judged against the calibrated twin *outside* the speeds it
    was calibrated at (beyond :data:`~enginehealth.jobs.project.NEAR_FRACTION` of the
    lowest and highest) with a part flagged: there the twin extrapolates, and a twin
    fitted at 1600 and 2000 rpm can read a healthy engine's piston at 1300 rpm 1.6x too
    low (benchmarks/README.md, section 7), so the departure may be the model's."""
    speeds = sorted(r for r, _ in calibration.near)
    if not speeds:
        return []
    lo, hi = speeds[0] * (1.0 - NEAR_FRACTION), speeds[-1] * (1.0 + NEAR_FRACTION)
    summary = assessed.assessment.summary
    out = []
    for name, judged in assessed.assessment.judgements.items():
        flagged = sorted(c for c, j in judged.items() if j.anomaly.flag)
        rows = summary.loc[summary["scenario"] == name, "rpm"]
        if not flagged or rows.empty or lo <= float(rows.iloc[0]) <= hi:
            continue
        rpm = float(rows.iloc[0])
        at = (f"{speeds[0]:.0f} rpm" if round(speeds[0]) == round(speeds[-1])
              else f"{speeds[0]:.0f}-{speeds[-1]:.0f} rpm")
        out.append(
            f"{name}: judged at {rpm:.0f} rpm, outside the speeds the model was calibrated "
            f"at ({at}), where the calibrated twin "
            f"extrapolates: {', '.join(flagged)} may depart from the twin, not from this "
            "engine's health; calibrate with a healthy record at this speed too "
            "(enginehealth calibrate RECORD...)")
    return out


def assess(paths: Sequence[str | Path], *, project: Project | None = None,
           out: str | Path | None = "enginehealth-assessment", rpm: float | None = None,
           fs_hz: float | None = None, baseline: str | Path | None = None,
           channel_map: str | Path | None = None, interpolate_gaps: bool = False,
           ignore_unknown_columns: bool = False, settings: Any = None,
           runtime: Runtime | None = None,
           save_baseline_to: str | Path | None = None, load: float | None = None,
           progress: Callable[[str], None] | None = None, hours: float | None = None,
           history: str | Path | None = None, severity: bool = True,
           scheduler: Any = None, baseline_cache: BaselineCache | None = None,
           signatures: bool | SignatureLibrary = True) -> AssessedRecords:
    """The ``assess`` job: :func:`assess_records` with the project's parameters and
    inference settings, then its report written to ``out`` (atomically; ``out=None``
    writes nothing). ``paths`` are files, directories or quoted globs; ``baseline`` an
    earlier record or a fingerprint (:mod:`enginehealth.inference.diagnosis.fingerprint`);
    ``save_baseline_to`` stores the fingerprint of the (one, healthy) record there.
    ``hours`` (engine running hours [h]) and ``history`` (a maintenance-history CSV)
    replace the config's ``[engine] running_hours`` and feed the likelihood.
    ``scheduler`` reads and processes the records on a Dask cluster
    (:func:`assess_records`); ``paths`` may then also be fsspec URLs.
    ``baseline_cache`` (a :class:`BaselineCache`) keeps the model baselines for the
    caller's next call, ``signatures`` (a
    :class:`~enginehealth.inference.diagnosis.signatures.SignatureLibrary`) the fault signatures
    (:func:`assess_records`).

    Raises
    ------
    InputError, ConfigError
        Bad records, channel maps, speeds or ``out``, naming file, column and row.
    """
    from enginehealth.measurement.history import read_history

    project = project or Project.load()
    life = project.life.with_inputs(hours, read_history(history) if history else None)
    if out is not None:
        check_output_dir(out)  # fail before the long run
    if save_baseline_to is not None:
        check_output_file(save_baseline_to, "--save-baseline")
    assessed = assess_records(
        record_sources(paths), rpm=rpm, fs_hz=fs_hz, baseline=baseline,
        channel_map=channel_map, interpolate_gaps=interpolate_gaps,
        ignore_unknown_columns=ignore_unknown_columns, params=project.measured_params,
        inference=project.inference, settings=settings, runtime=runtime, load=load,
        progress=progress, life=life, severity=severity, scheduler=scheduler,
        baseline_cache=baseline_cache, signatures=signatures,
        twin_spread=project.calibration.spread_at if project.calibration else None)
    if baseline is None and project.calibration is None:
        flagged = sorted({c for judged in assessed.assessment.judgements.values()
                          for c, j in judged.items() if j.anomaly.flag})
        if flagged:  # a real engine is never the nominal model
            assessed = dataclasses.replace(assessed, warnings=[*assessed.warnings, (
                f"{', '.join(flagged)} depart(s) from the nominal TF85 model, to which this "
                "engine is not calibrated: a departure may be this engine's own build, not a "
                "fault; calibrate the model to it from records known to be healthy "
                "(enginehealth calibrate) and judge it with --config engine.toml")])
    if baseline is None and project.calibration is not None:
        assessed = dataclasses.replace(assessed, warnings=[
            *assessed.warnings, *extrapolation_warnings(assessed, project.calibration)])
    if save_baseline_to is not None:
        save_baseline(assessed, save_baseline_to, calibrated=project.calibration is not None)
    if out is not None:
        meta = project.meta(assessed.scenarios)
        if baseline is None:
            meta["judged_against"] = project.judged_against
        write_assessment(out, assessed, meta)
    return assessed


def write_assessment(out: str | Path, assessed: AssessedRecords,
                     meta: Mapping[str, Any]) -> None:
    """Write the report of :func:`assess_records` with ``write_report`` (atomically)."""
    from enginehealth.reports.writer import write_report

    write_report(out, assessed.assessment, assessed.results, assessed.baselines,
                 {**meta, **assessed.meta()})
