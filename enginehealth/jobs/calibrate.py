"""The ``calibrate`` job: fit the model to one engine from its healthy records.

A real TF85 is never exactly the model: 58 of its parameters are estimates, and against
the nominal model a healthy engine reads as faulty. ``calibrate`` reads one or more
records of the engine known to be healthy (several speeds or loads where the crew has
them), fits the parameters the records identify and every channel's gains
(:mod:`enginehealth.calibration.fit`), and writes:

* ``DIR/engine.toml``: a configuration every command takes as ``--config``: the
  calibrated values in ``[parameters.<group>]``, the sensors' gains in ``[sensors]`` and
  the engine's identity, the date and the records in ``[calibration]``;
* ``DIR/calibration.csv`` / ``DIR/calibration.md``: per parameter its prior, the
  estimate, its 95 % interval, the posterior over prior spread (identified or not), the
  fit per record, component and feature before and after, the correlations that matter
  and, with records at more than one operating point, a held-out check (calibrate on all
  but one, predict the one left out);
* ``DIR/levels.png``: measured, nominal and calibrated sector and order-band levels.

Records without a TDC pulse are aligned by correlation with the nominal model (as
``assess`` does); a record whose crank phase cannot be found is refused: a calibration
on misaligned sectors would fit the wrong thing.
"""

from __future__ import annotations

import datetime as _dt
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from enginehealth import __version__
from enginehealth.calibration.features import MIN_CYCLES, record_features
from enginehealth.calibration.fit import (
    CalibrationResult,
    CalibrationSettings,
    OperatingPoint,
    calibrate_model,
    predict,
)
from enginehealth.errors import InputError
from enginehealth.fileio import check_output_dir, staged_directory
from enginehealth.jobs.assess import (
    BaselineCache,
    read_task,
    record_of,
    record_sources,
    safe_name,
    source_stem,
    unique_name,
)
from enginehealth.jobs.project import Project
from enginehealth.model.runtime import Runtime

#: Default output folder of ``calibrate``.
DEFAULT_OUT = "enginehealth-calibration"
#: Load assumed when none is given [fraction of full load] (the scenarios' default).
DEFAULT_LOAD = 0.75
#: Engine identities: what may stand in a file name and a TOML string.
ENGINE_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9 ._-]{0,63}")

__all__ = [
    "DEFAULT_OUT",
    "CalibrationOutcome",
    "HeldOut",
    "calibrate",
    "engine_toml",
    "operating_point",
]


@dataclass(frozen=True)
class HeldOut:
    """The model calibrated without one record, judged on that record.

    Attributes
    ----------
    point : str
        The record left out.
    rms_standardised : float
        RMS of its feature residuals in units of their sigma (1 = as good as the fit
        allows).
    overall_ratio : dict[str, float]
        Component -> predicted over measured overall synchronous level.
    """

    point: str
    rms_standardised: float
    overall_ratio: Mapping[str, float]


@dataclass(frozen=True)
class CalibrationOutcome:
    """What ``calibrate`` found and wrote."""

    result: CalibrationResult
    held_out: tuple[HeldOut, ...]
    engine: str
    date: str
    notes: tuple[str, ...]
    config_text: str


def operating_point(source: str | Path, *, rpm: float | None, load: float,
                    read_kw: Mapping[str, Any], params: Any, runtime: Runtime,
                    cache: BaselineCache, name: str | None = None
                    ) -> tuple[OperatingPoint, tuple[str, ...]]:
    """One healthy record as an operating point of the calibration, and notes on it.

    Raises
    ------
    InputError
        The record cannot be read, has too few cycles, no channel passes its checks, or
        its crank phase cannot be found.
    """
    from enginehealth.inference.diagnosis.evidence import align_phase, trimmed
    from enginehealth.signals.metrics import band_limited

    analysed, checks = read_task(runtime, (source, rpm, dict(read_kw)))
    record = record_of(name or safe_name(source_stem(source)), analysed, checks)
    notes = list(analysed.notes)
    failed = {c: v for c, v in checks.items() if v != "ok"}
    for c, why in failed.items():
        notes.append(f"{source}: {c} left out of the calibration: {why}")
    ok = [c for c in record.components if c not in failed]
    if not ok:
        raise InputError(f"{source}: no channel passed its sensor checks; nothing to "
                         "calibrate on")
    band = band_limited(record)
    _, base = cache.get(record.rpm, record.samples_per_cycle, params, None, str(source),
                        runtime, load)
    base_rec = base.record
    base_band = band_limited(base_rec)
    start, phase = align_phase(record, base_rec, band, base_band, ok)
    if not phase.reliable:
        raise InputError(f"{source}: {phase.explanation}; a calibration fits crank-angle "
                         "sectors and needs the crank phase: record with a TDC pulse")
    if start:
        record = trimmed(record, start)
        band = band_limited(record)
        notes.append(f"{source}: crank phase {phase.source} ({phase.explanation})")
    s = record.samples_per_cycle
    if record.n_samples // s < MIN_CYCLES:
        raise InputError(f"{source}: {record.n_samples // s} whole cycle(s); a calibration "
                         f"needs at least {MIN_CYCLES} to estimate the cycle-to-cycle "
                         "scatter")
    features = record_features({c: band[c] for c in ok}, s, str(source))
    return OperatingPoint(record.name, str(source), float(record.rpm), float(load), s,
                          features), tuple(notes)


def _held_out(points: Sequence[OperatingPoint], project: Project,
              settings: CalibrationSettings, runtime: Runtime,
              names: Sequence[str]) -> tuple[HeldOut, ...]:
    """Each record predicted by the model calibrated on the others (the same fitted
    parameters as the full calibration: the check is of the fit, not of the choice)."""
    out = []
    for i, left in enumerate(points):
        rest = [p for j, p in enumerate(points) if j != i]
        fit = calibrate_model(rest, project.params, settings, runtime, names=names)
        f = predict(fit.params, left, runtime, settings, fit.sensor_gains)
        sigma = np.sqrt(left.features.se ** 2 + settings.discrepancy(left.components) ** 2)
        r = (f.values - left.features.values) / sigma
        k = f.values.size // len(left.components)
        ratio = {c: float(f.levels[j * k] / max(left.features.levels[j * k], 1e-300))
                 for j, c in enumerate(left.components)}
        out.append(HeldOut(left.name, float(np.sqrt(np.mean(r * r))), ratio))
    return tuple(out)


def _toml_str(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def engine_toml(result: CalibrationResult, engine: str, date: str,
                base: Mapping[str, Any] | None = None) -> str:
    """``engine.toml``: the calibrated parameters, the sensors' gains, the calibration."""
    lines = [f"# enginehealth {__version__}: the model calibrated to engine {engine} on "
             f"{date}", "# (enginehealth calibrate; use with --config)", ""]
    lines += ["[calibration]", f"engine = {_toml_str(engine)}", f"date = {_toml_str(date)}",
              "records = [" + ", ".join(
                  _toml_str(f"{p.source} at {p.rpm:g} rpm, load {p.load:g}")
                  for p in result.points) + "]",
              "parameters = [" + ", ".join(
                  _toml_str(p.name) for p in result.fitted()) + "]", ""]
    if result.spread:
        lines += ["# the twin's level spread [log units], overall then the 16 sectors: what the",
                  "# parameters left at their prior may still move (level tests allow for it)",
                  "[calibration.spread]"]
        lines += [f"{c} = [" + ", ".join(f"{float(v):.4g}" for v in sd) + "]"
                  for c, sd in result.spread.items()]
        lines.append("")
    if result.near_spread:
        lines += ["# the same within 5 % of each calibration speed: how far the twin misses",
                  "# its record there beyond the record's own error",
                  "[calibration.near_spread]",
                  "rpm = [" + ", ".join(f"{float(r):.6g}" for r, _ in result.near_spread)
                  + "]"]
        for c in (g.component for g in result.gains):
            rows = [sd.get(c) for _, sd in result.near_spread]
            if all(r is not None for r in rows):
                lines.append(f"{c} = [" + ", ".join(
                    "[" + ", ".join(f"{float(v):.4g}" for v in r) + "]" for r in rows) + "]")
        lines.append("")
    values: dict[str, dict[str, float]] = {}
    for p in result.fitted():
        values.setdefault(p.group, {})[p.name] = p.estimate
    for g in result.gains:
        values.setdefault("sensors", {})[f"{g.component}_path_gain"] = g.path_estimate
    for table, body in (base or {}).items():
        if table == "parameters":
            for group, entries in body.items():
                for name, v in entries.items():
                    values.setdefault(group, {}).setdefault(name, float(v))
    for group in result.params.groups:
        if group in values:
            lines.append(f"[parameters.{group}]")
            lines += [f"{n} = {float(values[group][n])!r}" for n in result.params.groups[group]
                      if n in values[group]]
            lines.append("")
    lines.append("[sensors]")
    lines += [f"{c} = {float(g)!r}" for c, g in result.sensor_gains.items()]
    return "\n".join(lines) + "\n"


def calibrate(paths: Sequence[str | Path], *, project: Project | None = None,
              out: str | Path | None = DEFAULT_OUT, rpm: float | None = None,
              load: float | None = None, fs_hz: float | None = None,
              channel_map: str | Path | None = None, engine: str | None = None,
              date: str | None = None, settings: CalibrationSettings | None = None,
              held_out: bool = True, runtime: Runtime | None = None,
              progress: Callable[[str], None] | None = None) -> CalibrationOutcome:
    """The ``calibrate`` job (module docstring): records of a healthy engine -> a
    calibrated model, written to ``out`` (atomically; None writes nothing).

    Parameters
    ----------
    paths : sequence of path
        Records of the healthy engine (files, folders, globs).
    project : Project, optional
        The configuration whose parameters are the priors' centres (defaults).
    out : path, optional
        Output folder.
    rpm, fs_hz, channel_map :
        As for ``assess``.
    load : float, optional
        The engine's load during the records [fraction of full load] (0.75).
    engine : str, optional
        The engine's identity (the first record's stem).
    date : str, optional
        The calibration date, ISO 8601 (today, UTC).
    settings : CalibrationSettings, optional
        Weights, limits and simulation settings of the fit.
    held_out : bool
        With records at more than one operating point, calibrate on all but one and
        predict the one left out, for each.
    runtime : Runtime, optional
        Built model to reuse.
    progress : callable, optional
        Called with a line of text at each stage.

    Raises
    ------
    InputError, ConfigError
        Bad records, options or ``out``.
    """
    project = project or Project.load()
    settings = settings or CalibrationSettings()
    runtime = runtime if runtime is not None else Runtime()
    say = progress or (lambda text: None)
    if out is not None:
        check_output_dir(out)
    sources = record_sources(paths)
    if not sources:
        raise InputError("calibrate: no record given")
    load = DEFAULT_LOAD if load is None else float(load)
    engine = engine or source_stem(sources[0])
    if not ENGINE_ID.fullmatch(engine):
        raise InputError(f"--engine {engine!r}: use letters, digits, space, '.', '_' or '-' "
                         "(at most 64, starting with a letter or digit)")
    date = date or _dt.datetime.now(_dt.UTC).date().isoformat()
    try:
        _dt.date.fromisoformat(date)
    except ValueError:
        raise InputError(f"--date {date!r}: expected a date as YYYY-MM-DD") from None
    read_kw = {"fs_hz": fs_hz, "channel_map": channel_map}
    cache = BaselineCache()
    points, notes = [], []
    taken: set[str] = set()
    for src in sources:
        name = unique_name(safe_name(source_stem(src)), taken)
        say(f"reading {src}")
        point, more = operating_point(src, rpm=rpm, load=load, read_kw=read_kw,
                                      params=project.params, runtime=runtime, cache=cache,
                                      name=name)
        points.append(point)
        notes += list(more)
    result = calibrate_model(points, project.params, settings, runtime, say)
    distinct = {(round(p.rpm), p.load) for p in points}
    checks: tuple[HeldOut, ...] = ()
    if held_out and len(distinct) > 1:
        say("held-out check: calibrating without each record in turn")
        checks = _held_out(points, project, settings, runtime,
                           [p.name for p in result.fitted()])
    text = engine_toml(result, engine, date, project.config)
    dropped = [t for t in project.config if t not in ("parameters", "sensors", "calibration")]
    if dropped:  # engine.toml holds the engine; the rest of a config is the user's to keep
        notes.append(f"{project.source}: its [{'], ['.join(dropped)}] table(s) are not copied "
                     "to engine.toml; add them there by hand to use them with it")
    outcome = CalibrationOutcome(result, checks, engine, date, tuple(dict.fromkeys(notes)),
                                 text)
    if out is not None:
        from enginehealth.reports.calibration import write_calibration

        with staged_directory(out) as stage:
            write_calibration(stage, outcome)
    return outcome

