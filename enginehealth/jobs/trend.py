"""The ``trend`` job: a sequence of records of one engine, their trend over running hours,
and the hours left until zone C, zone D and the fault size at which to act.

Manifest
--------
A CSV file with the header ``record,date,running_hours`` and one row per record: the
record's path (any format ``assess`` reads; relative to the manifest's folder), its date
(ISO 8601, ``2026-03-01`` or ``2026-03-01T08:30``) and the engine's running hours when it
was taken [h]. Dates must increase strictly and running hours must not decrease; at
least :data:`MIN_RECORDS` rows. Anything else is refused with the file and line.

Method
------
Every record is assessed (:func:`enginehealth.jobs.assess.assess_records`) against the
engine's own baseline: ``baseline`` when given (a record or a fingerprint), else the
first record of the manifest the model's healthy engine finds healthy (no anomaly, every
sensor ok). For each measured component the fault size is fitted at every record
(:mod:`enginehealth.calibration.severity`; the field of the failure mode matched last, or
the component's best-fitting field). Two metrics are then fitted over running hours by
ordinary least squares (``scipy.stats.linregress``): the ISO-band level [mm/s] and the
fault size (its scatter at least the points' own interval, :func:`fit_line`). The hours
left after the last record until each limit are where the fitted line crosses it; the
interval is where the 95 % confidence band of the line (Student t, ``n - 2`` degrees of
freedom) crosses it: the earliest crossing of the band's
near edge and the latest of its far edge (infinite when that edge never reaches the limit
within :data:`HORIZON_H`). Limits: zone C and zone D boundaries of the zone table, and
:data:`~enginehealth.calibration.severity.ACT_THRESHOLDS` with their sources.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from enginehealth.calibration.severity import (
    ACT_THRESHOLDS,
    MODE_FIELDS,
    Libraries,
    Severity,
    candidate_fields,
    estimate,
    estimate_diagnosis,
)
from enginehealth.errors import InputError
from enginehealth.fileio import check_output_dir, read_limited, staged_directory
from enginehealth.jobs.history import HistoryRow, check_history
from enginehealth.jobs.project import Project
from enginehealth.model.runtime import Runtime
from enginehealth.reports.assessment import DECIMALS, Assessment

#: Header of a manifest.
MANIFEST_COLUMNS: tuple[str, ...] = ("record", "date", "running_hours")
#: Largest manifest [bytes] and most rows.
MAX_MANIFEST_BYTES = 1 << 20
MAX_RECORDS = 10_000
#: Fewest records a trend with an interval needs (a line through n points has n - 2
#: degrees of freedom left for its scatter).
MIN_RECORDS = 3
#: Largest running hours accepted [h] (about 114 years of continuous running).
MAX_HOURS = 1e6
#: How far ahead a crossing is searched [running hours after the last record].
HORIZON_H = 100_000.0
#: Confidence of the trend intervals.
TREND_CONFIDENCE = 0.95
#: Columns of ``trend.csv``.
TREND_COLUMNS: tuple[str, ...] = (
    "component", "metric", "fault_parameter", "slope_per_h", "slope_low", "slope_high",
    "limit", "limit_value", "hours_to_limit", "low", "high", "last_running_hours",
    "limit_source")


@dataclass(frozen=True)
class ManifestRow:
    """One record of a manifest: ``path``, ``date``, ``running_hours`` [h] and the
    manifest ``line`` it is on."""

    path: Path
    date: dt.datetime
    running_hours: float
    line: int


def read_manifest(path: str | Path) -> list[ManifestRow]:
    """Read and check a trend manifest (module docstring).

    Raises
    ------
    InputError
        A missing or unreadable file, a wrong header, a row with a wrong number of
        fields, an empty path, a date that is not ISO 8601, running hours that are not a
        finite number in [0, 1e6], dates not strictly increasing, running hours that
        decrease, fewer than :data:`MIN_RECORDS` or more than :data:`MAX_RECORDS` rows;
        each naming the file and line.
    """
    data = read_limited(path, MAX_MANIFEST_BYTES, "trend manifest", InputError)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: trend manifest is not UTF-8 text (byte {exc.start})") from None
    if "\x00" in text:
        raise InputError(f"{path}: trend manifest holds a NUL byte; it must be CSV text")
    reader = csv.reader(io.StringIO(text, newline=""))
    rows: list[ManifestRow] = []
    header: list[str] | None = None
    base = Path(path).parent
    try:
        for fields_ in reader:
            line = reader.line_num
            if not fields_ or all(not f.strip() for f in fields_):
                continue
            if header is None:
                header = [f.strip() for f in fields_]
                if tuple(header) != MANIFEST_COLUMNS:
                    raise InputError(f"{path}: line {line}: header must be "
                                     f"{','.join(MANIFEST_COLUMNS)}, got {','.join(header)!r}")
                continue
            if len(fields_) != len(MANIFEST_COLUMNS):
                raise InputError(f"{path}: line {line}: expected {len(MANIFEST_COLUMNS)} fields "
                                 f"({','.join(MANIFEST_COLUMNS)}), got {len(fields_)}")
            rec, date_text, hours_text = (f.strip() for f in fields_)
            if not rec:
                raise InputError(f"{path}: line {line}: column record is empty")
            try:
                date = dt.datetime.fromisoformat(date_text)
            except ValueError:
                raise InputError(f"{path}: line {line}: column date = {date_text[:40]!r} is not "
                                 "an ISO 8601 date (e.g. 2026-03-01)") from None
            if date.tzinfo is not None:
                date = date.replace(tzinfo=None) - (date.utcoffset() or dt.timedelta())
            try:
                hours = float(hours_text)
            except ValueError:
                hours = math.nan
            if not 0.0 <= hours <= MAX_HOURS:  # NaN fails too
                raise InputError(f"{path}: line {line}: column running_hours = "
                                 f"{hours_text[:40]!r} is not a number in [0, {MAX_HOURS:g}] h")
            if rows and not date > rows[-1].date:
                what = "repeats" if date == rows[-1].date else "is before"
                raise InputError(f"{path}: line {line}: date {date_text} {what} the date of "
                                 f"line {rows[-1].line} ({rows[-1].date.isoformat()}); "
                                 "dates must increase strictly")
            if rows and hours < rows[-1].running_hours:
                raise InputError(f"{path}: line {line}: running_hours {hours:g} is below "
                                 f"{rows[-1].running_hours:g} of line {rows[-1].line}; "
                                 "running hours cannot decrease")
            p = Path(rec)
            rows.append(ManifestRow(p if p.is_absolute() else base / p, date, hours, line))
            if len(rows) > MAX_RECORDS:
                raise InputError(f"{path}: more than {MAX_RECORDS} records")
    except csv.Error as exc:
        raise InputError(f"{path}: line {reader.line_num}: not valid CSV ({exc})") from None
    if header is None:
        raise InputError(f"{path}: trend manifest is empty; expected the header "
                         f"{','.join(MANIFEST_COLUMNS)} and one row per record")
    if len(rows) < MIN_RECORDS:
        raise InputError(f"{path}: {len(rows)} record(s); a trend with an interval needs at "
                         f"least {MIN_RECORDS}")
    check_history([HistoryRow(r.line, str(r.path), r.date, r.running_hours) for r in rows],
                  str(path))  # the fleet manifest's rules too (issue 26 item 13)
    if rows[-1].running_hours <= rows[0].running_hours:
        raise InputError(f"{path}: running hours do not advance between the first and the "
                         "last record; a trend over running hours needs them to")
    return rows


def assess_with_severity(results: Sequence[Any], baselines: Mapping[str, Any],
                         inference: Any, *, params: Any = None, settings: Any = None,
                         runtime: Runtime | None = None, jobs: int | None = None,
                         load: float | Mapping[str, float] = 0.75,
                         life: Any = None) -> Assessment:
    """:func:`enginehealth.jobs.scoring.assess_results` with the flagged faults sized
    (:func:`enginehealth.calibration.severity.estimate_diagnosis`) into the summary's
    ``fault_*`` columns."""
    from enginehealth.inference.diagnosis.pipeline import diagnose
    from enginehealth.jobs.scoring import as_record
    from enginehealth.reports.assessment import tabulate
    from enginehealth.reports.trend import with_severity

    records = [as_record(r) for r in results]
    base = {name: as_record(b) for name, b in baselines.items()}
    diagnosis = diagnose(records, base, inference)
    libraries = Libraries(params=params, settings=settings,
                          runtime=runtime if runtime is not None else Runtime(),
                          jobs=1 if jobs is None else jobs)
    if life is None:
        table = tabulate(diagnosis)
    else:  # the likelihood from hours and evidence (inference.risk.likelihood)
        from enginehealth.inference.risk.likelihood import assess_likelihood

        rescored = assess_likelihood(diagnosis, life)
        table = tabulate(rescored.diagnosis, rescored)
    return with_severity(table, estimate_diagnosis(diagnosis, base, libraries, load))


@dataclass(frozen=True)
class Crossing:
    """Hours left until a fitted trend reaches a limit: ``hours`` (the line), ``low``,
    ``high`` (its confidence band) [running hours after the last record; inf: not
    within :data:`HORIZON_H`]."""

    hours: float
    low: float
    high: float


@dataclass(frozen=True)
class LineFit:
    """An ordinary least-squares line ``y = intercept + slope h`` and its confidence band.

    Attributes
    ----------
    slope, intercept : float
        Per running hour, and at 0 h.
    slope_low, slope_high : float
        Confidence interval of the slope.
    hours : ndarray
        Running hours of the points.
    residual_sd : float
        Residual standard deviation (``n - 2`` degrees of freedom).
    t : float
        Student-t quantile of the band.
    """

    slope: float
    intercept: float
    slope_low: float
    slope_high: float
    hours: np.ndarray
    residual_sd: float
    t: float

    def band(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fitted line, lower and upper confidence band at hours ``h``."""
        n, hbar = self.hours.size, float(self.hours.mean())
        sxx = float(np.sum((self.hours - hbar) ** 2))
        fit = self.intercept + self.slope * h
        half = self.t * self.residual_sd * np.sqrt(1.0 / n + (h - hbar) ** 2 / sxx)
        return fit, fit - half, fit + half

    def crossing(self, limit: float, rising: bool, start_h: float,
                 horizon_h: float = HORIZON_H) -> Crossing:
        """When the line and its band reach ``limit`` after ``start_h`` (module docstring)."""
        h = start_h + np.linspace(0.0, horizon_h, 200_001)
        fit, lo, hi = self.band(h)
        sign = 1.0 if rising else -1.0

        def first(curve: np.ndarray) -> float:
            reached = np.flatnonzero(sign * (curve - limit) >= 0.0)
            return float(h[reached[0]] - start_h) if reached.size else math.inf

        near, far = (hi, lo) if rising else (lo, hi)
        return Crossing(first(fit), first(near), first(far))


def fit_line(hours: np.ndarray, y: np.ndarray, sigma: np.ndarray | None = None) -> LineFit:
    """Least-squares line through (hours, y) with ``scipy.stats.linregress``.

    ``sigma`` is each point's own standard uncertainty (a fitted fault size's interval);
    the scatter about the line is then taken as the larger of the residual standard
    deviation and the points' RMS uncertainty, so a line through a few very regular
    points does not claim more than each point knows.
    """
    from scipy.stats import linregress, t

    res = linregress(hours, y)
    n = hours.size
    resid = y - (res.intercept + res.slope * hours)
    sd = float(np.sqrt(np.sum(resid ** 2) / (n - 2))) if n > 2 else math.inf
    slope_se = float(res.stderr)
    if sigma is not None and np.isfinite(sigma).all():
        own = float(np.sqrt(np.mean(np.asarray(sigma, float) ** 2)))
        if own > sd:
            slope_se *= own / sd if sd > 0 else math.inf
            sd = own
    q = float(t.ppf(0.5 + TREND_CONFIDENCE / 2.0, max(n - 2, 1)))
    return LineFit(float(res.slope), float(res.intercept), float(res.slope - q * slope_se),
                   float(res.slope + q * slope_se), np.asarray(hours, float), sd, q)


@dataclass(frozen=True)
class TrendOutcome:
    """What :func:`trend` found and wrote.

    Attributes
    ----------
    points : DataFrame
        Per record and component: ``record, date, running_hours, component, vrms_mm_s,
        zone, anomaly, failure_mode, fault_parameter, fault_factor, fault_factor_low,
        fault_factor_high``.
    trend : DataFrame
        Columns :data:`TREND_COLUMNS`: per component and metric, the slope and the hours
        left until each limit.
    baseline : str
        The baseline used (path).
    out : Path or None
        Where it was written.
    """

    points: pd.DataFrame
    trend: pd.DataFrame
    baseline: str
    out: Path | None


def _first_healthy(rows: Sequence[ManifestRow], kw: Mapping[str, Any]) -> Path:
    from enginehealth.jobs.assess import assess_records

    for row in rows:
        a = assess_records([row.path], severity=False, **kw)
        judged = a.assessment.judgements[next(iter(a.assessment.judgements))]
        if all(j.sensor_check == "ok" and not j.anomaly.flag for j in judged.values()):
            return row.path
    raise InputError("trend: no record of the manifest is healthy against the model (every "
                     "one has an anomaly or a failed sensor); give the engine's baseline "
                     "with --baseline RECORD|FINGERPRINT")


def trend(manifest: str | Path, *, project: Project | None = None,
          out: str | Path | None = "enginehealth-trend", baseline: str | Path | None = None,
          rpm: float | None = None, fs_hz: float | None = None,
          channel_map: str | Path | None = None, load: float | None = None,
          settings: Any = None, runtime: Runtime | None = None) -> TrendOutcome:
    """The ``trend`` job (module docstring): assess every record of ``manifest`` against
    the engine's baseline, fit level and fault size over running hours, project the hours
    left until zone C, zone D and the action threshold; write ``out/trend.csv``,
    ``out/records.csv`` and ``out/<component>_trend.png`` (atomically; ``out=None``
    writes nothing).

    Raises
    ------
    InputError, ConfigError
        A bad manifest (file and line), bad records, no healthy baseline, bad ``out``.
    """
    from enginehealth.inference.risk.zones import get_zone_table
    from enginehealth.jobs.assess import assess_records

    project = project or Project.load()
    rows = read_manifest(manifest)
    if out is not None:
        check_output_dir(out, ["trend.csv", "records.csv"])
    runtime = runtime if runtime is not None else Runtime()
    kw: dict[str, Any] = {"rpm": rpm, "fs_hz": fs_hz, "channel_map": channel_map,
                          "params": project.measured_params, "inference": project.inference,
                          "settings": settings, "runtime": runtime, "load": load}
    base_path = Path(baseline) if baseline is not None else _first_healthy(rows, kw)
    assessed = assess_records([r.path for r in rows], baseline=base_path, severity=False, **kw)
    if assessed.failed:  # a trend needs every record of the manifest
        raise InputError("; ".join(assessed.failed.values()))
    names = list(assessed.aligned)
    libraries = Libraries(params=project.measured_params, settings=settings, runtime=runtime)
    summary = assessed.assessment.summary
    at_load = 0.75 if load is None else load
    points: list[dict[str, Any]] = []
    comps = list(dict.fromkeys(summary["component"]))
    chosen: dict[str, tuple[str, ...]] = {}
    for c in comps:
        modes = [j.match.mode.id for n in names
                 for k, j in assessed.assessment.judgements[n].items()
                 if k == c and j.match is not None and j.match.mode.id in MODE_FIELDS]
        chosen[c] = candidate_fields(c, modes[-1] if modes else None)
    sev: dict[tuple[str, str], Severity] = {}
    for c in comps:
        if len(chosen[c]) > 1:  # pick by the fit at the last record
            last = names[-1]
            best = estimate(assessed.aligned[last], assessed.baselines[last].record, c,
                            libraries, fields_=chosen[c], load=at_load)
            chosen[c] = (best.field,) if best is not None else ()
        for n in names:
            if not chosen[c]:
                continue
            s = estimate(assessed.aligned[n], assessed.baselines[n].record, c, libraries,
                         fields_=chosen[c], load=at_load)
            if s is not None:
                sev[(n, c)] = s
    for n, row in zip(names, rows, strict=True):
        for c, j in assessed.assessment.judgements[n].items():
            s = sev.get((n, c))
            points.append({
                "record": n, "date": row.date.isoformat(), "running_hours": row.running_hours,
                "component": c, "vrms_mm_s": round(j.vrms_mm_s, 6), "zone": j.zone,
                "anomaly": bool(j.anomaly.flag), "failure_mode": j.failure_mode,
                "fault_parameter": s.field if s else "",
                "fault_factor": round(s.factor, DECIMALS) if s else math.nan,
                "fault_factor_low": round(s.low, DECIMALS) if s else math.nan,
                "fault_factor_high": round(s.high, DECIMALS) if s else math.nan})
    frame = pd.DataFrame(points)
    table = get_zone_table(project.inference.zone_table)
    zone_limits = {"zone C": (table.limits_mm_s[1], f"ISO 10816-3 zone table {table.name}: "
                              "B/C boundary (Unsatisfactory)"),
                   "zone D": (table.limits_mm_s[2], f"ISO 10816-3 zone table {table.name}: "
                              "C/D boundary (Unacceptable)")}
    last_h = rows[-1].running_hours
    trend_rows: list[dict[str, Any]] = []
    fits: dict[str, dict[str, dict[str, Any]]] = {}
    for c in comps:
        pts = frame[frame["component"] == c]
        fits[c] = {}
        metrics: list[tuple[str, np.ndarray, str, dict[str, tuple[float, str]], bool | None,
                            np.ndarray | None]] = [
            ("vrms_mm_s", pts["vrms_mm_s"].to_numpy(float), "", zone_limits, True, None)]
        fld = chosen[c][0] if chosen[c] else ""
        if fld and np.isfinite(pts["fault_factor"].to_numpy(float)).all():
            value, source = ACT_THRESHOLDS.get(fld, (math.nan, ""))
            healthy = sev[(names[0], c)].healthy
            lim = {"act": (value, source)} if math.isfinite(value) else {}
            # each point's interval (95 %) as a standard uncertainty
            sigma = (pts["fault_factor_high"].to_numpy(float)
                     - pts["fault_factor_low"].to_numpy(float)) / (2.0 * 1.96)
            metrics.append(("fault_factor", pts["fault_factor"].to_numpy(float), fld, lim,
                            value > healthy if math.isfinite(value) else None, sigma))
        h = pts["running_hours"].to_numpy(float)
        for metric, y, fld_name, limits, rising, sigma_ in metrics:
            line = fit_line(h, y, sigma_)
            grid = np.linspace(h[0], last_h + max(last_h - h[0], 1.0), 200)
            f, lo, hi = line.band(grid)
            fits[c][metric] = {"hours": grid, "fit": f, "low": lo, "high": hi}
            for name, (value, source) in limits.items():
                cross = line.crossing(value, bool(rising), last_h)
                trend_rows.append({
                    "component": c, "metric": metric, "fault_parameter": fld_name,
                    "slope_per_h": line.slope, "slope_low": line.slope_low,
                    "slope_high": line.slope_high, "limit": name, "limit_value": value,
                    "hours_to_limit": cross.hours, "low": cross.low, "high": cross.high,
                    "last_running_hours": last_h, "limit_source": source})
    result = pd.DataFrame(trend_rows, columns=list(TREND_COLUMNS))
    if out is not None:
        _write(out, frame, result, fits, {k: v for k, (v, _) in zone_limits.items()}, chosen)
    return TrendOutcome(frame, result, str(base_path), Path(out) if out is not None else None)


def _write(out: str | Path, points: pd.DataFrame, result: pd.DataFrame,
           fits: Mapping[str, Mapping[str, Any]], zone_limits: Mapping[str, float],
           chosen: Mapping[str, tuple[str, ...]]) -> None:
    from enginehealth.reports.trend import trend_figure

    with staged_directory(out) as stage:
        rounded = result.copy()
        for col in ("slope_per_h", "slope_low", "slope_high"):
            rounded[col] = rounded[col].map(lambda v: float(f"{v:.6g}"))
        for col in ("hours_to_limit", "low", "high"):
            rounded[col] = rounded[col].round(1)
        rounded.to_csv(stage / "trend.csv", index=False)
        points.to_csv(stage / "records.csv", index=False)
        for c, metric_fits in fits.items():
            fld = chosen[c][0] if chosen[c] else ""
            act = ACT_THRESHOLDS.get(fld, (None, ""))[0] if fld else None
            trend_figure(stage / f"{c}_trend.png", c, points[points["component"] == c],
                         metric_fits, zone_limits, act, fld)


__all__ = [
    "HORIZON_H",
    "MANIFEST_COLUMNS",
    "MIN_RECORDS",
    "TREND_COLUMNS",
    "Crossing",
    "LineFit",
    "ManifestRow",
    "TrendOutcome",
    "assess_with_severity",
    "fit_line",
    "read_manifest",
    "trend",
]
