"""The fleet job: ``assess --manifest FLEET.csv``, every record of every engine.

The manifest is a CSV file with the header ``engine_id,record,date,running_hours`` (in
any order; other columns are ignored) and one row per record:

* ``engine_id``: the engine, also its report folder's name (letters, digits, ``.``,
  ``_``, ``-``; at most :data:`~enginehealth.model.scenarios.MAX_NAME_LENGTH`
  characters; two ids that differ only in case are refused: one folder on macOS);
* ``record``: the record file (relative to the manifest's folder) or an fsspec URL
  (``s3://bucket/ship1/2026-12-14.csv``); a file must lie in the manifest's folder or
  below it, symbolic links resolved, unless ``--records-anywhere`` allows any path;
* ``date``: the day the record was taken, ISO 8601 (``2026-12-14``);
* ``running_hours``: the engine's hour meter then [h], 0 .. 1e6; an engine's records
  follow :func:`~enginehealth.jobs.history.check_history` (no row twice, hours that
  never fall on a later date), as ``trend``'s do;
* ``rpm`` (optional column; a cell may be empty): the engine speed [rev/min] of a record
  without a pulse or ``rpm`` column of its own, as ``--rpm`` is for ``assess`` (told,
  so the record's vibration must show it).

Each engine is one task, run in local processes by default or on a Dask cluster
(``scheduler``): its records (in date order) are assessed together by
:func:`~enginehealth.jobs.assess.assess_records`, with the running hours of its latest
record feeding the likelihood (:meth:`LifeSettings.with_inputs
<enginehealth.inference.risk.likelihood.LifeSettings.with_inputs>`). Results stream back in
manifest order and are written as they arrive into ``OUT``:

* ``OUT/fleet.md`` and ``OUT/fleet.csv``: the fleet table, one row per engine ranked by
  risk (highest risk score first; its worst record and component, zone, failure mode);
  an engine that could not be assessed has an ``error`` row with the reason, after the
  ranked ones;
* ``OUT/summary.csv``: the summary rows of every engine, with ``engine_id`` first;
* ``OUT/<engine_id>/``: the engine's report, exactly as ``assess`` writes it.

A bad record (unreadable, too short, a failed speed) fails its engine only: the other
engines are assessed and written. The whole folder appears at once at the end
(:func:`~enginehealth.fileio.staged_directory`).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import io
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from enginehealth.errors import EngineHealthError, InputError
from enginehealth.fileio import atomic_file, read_limited, staged_directory
from enginehealth.jobs.assess import AssessedRecords, assess_records, write_assessment
from enginehealth.jobs.history import HistoryRow, check_history
from enginehealth.jobs.project import Project
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import MAX_NAME_LENGTH
from enginehealth.parallel import map_with_runtime, session

#: Columns a manifest must have.
MANIFEST_COLUMNS: tuple[str, ...] = ("engine_id", "record", "date", "running_hours")
#: Largest manifest read [bytes] (about 100,000 rows).
MAX_MANIFEST_BYTES = 16 * 1024 * 1024
#: Range of ``running_hours`` [h] (the range ``--hours`` accepts).
HOURS_RANGE = (0.0, 1e6)
#: Files of the fleet folder (no engine may be named like them).
FLEET_FILES: frozenset[str] = frozenset({"fleet.md", "fleet.csv", "summary.csv"})
#: Columns of ``fleet.csv``.
FLEET_COLUMNS: tuple[str, ...] = (
    "rank", "engine_id", "status", "records", "last_date", "running_hours",
    "worst_record", "worst_component", "risk_score", "risk_level", "risk_label", "zone",
    "vrms_mm_s", "failure_mode", "anomalies", "error")
_ENGINE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass(frozen=True)
class FleetEntry:
    """One manifest row: a record of an engine."""

    engine_id: str
    record: str | Path
    date: dt.date
    running_hours: float
    line: int
    rpm: float | None = None


@dataclass(frozen=True)
class EngineJob:
    """What a worker needs to assess one engine (everything as arguments)."""

    engine_id: str
    entries: tuple[FleetEntry, ...]
    params: Any
    inference: Any
    life: Any
    settings: Any = None
    load: float | None = None
    twin_spread: Any = None


@dataclass(frozen=True)
class EngineOutcome:
    """One engine's assessment, or the reason it has none."""

    engine_id: str
    entries: tuple[FleetEntry, ...]
    assessed: AssessedRecords | None = None
    error: str = ""


@dataclass(frozen=True)
class FleetResult:
    """The fleet table (rows of :data:`FLEET_COLUMNS`, ranked) and each engine's error."""

    table: list[dict[str, Any]]
    errors: dict[str, str] = field(default_factory=dict)


def _check_id(value: str, where: str) -> str:
    if not _ENGINE_ID.match(value) or len(value) > MAX_NAME_LENGTH:
        raise InputError(f"{where}: engine_id {value!r} is not a folder name: use letters, "
                         f"digits, '.', '_' and '-' (at most {MAX_NAME_LENGTH} characters, "
                         "starting with a letter or digit)")
    if value.lower() in FLEET_FILES:
        raise InputError(f"{where}: engine_id {value!r} is the name of a fleet report file "
                         f"({', '.join(sorted(FLEET_FILES))}); rename the engine")
    return value


#: Range of the optional ``rpm`` column [rev/min] (the range ``--rpm`` accepts).
RPM_RANGE = (1.0, 20_000.0)


def _rpm_cell(text: str, at: str) -> float | None:
    """The ``rpm`` cell of a manifest row: empty (None) or a speed in :data:`RPM_RANGE`."""
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    lo, hi = RPM_RANGE
    if not lo <= value <= hi:
        raise InputError(f"{at}: column rpm: {text!r} is not an engine speed in "
                         f"[{lo:g}, {hi:g}] rpm (leave it empty for a record with a pulse "
                         "or an rpm column)")
    return value


def parse_manifest(text: str, where: str = "manifest", base: Path | None = None,
                   anywhere: bool = False) -> list[FleetEntry]:
    """The rows of a manifest's text (module docstring), in file order.

    Parameters
    ----------
    text : str
        The CSV text.
    where : str
        The file, for messages.
    base : Path, optional
        Folder relative record paths are taken from (the manifest's). A local record
        must lie in it or below it, its symbolic links resolved (no ``..`` out of it, no
        absolute path elsewhere, no link to ``/etc/shadow``), unless ``anywhere``.
    anywhere : bool
        Allow local records outside ``base`` (``--records-anywhere``).

    Raises
    ------
    InputError
        A missing column, an empty or unsafe engine id, an empty record, a date that is
        not ISO 8601, running hours that are not a number in 0 .. 1e6, or no row; the
        message names the file, line, column and value.
    """
    from enginehealth.distributed import is_url

    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise InputError(f"{where}: empty manifest; expected the header "
                         f"{','.join(MANIFEST_COLUMNS)}") from None
    except csv.Error as exc:
        raise InputError(f"{where}: line 1: not CSV ({exc})") from None
    missing = [c for c in MANIFEST_COLUMNS if c not in header]
    if missing:
        raise InputError(f"{where}: line 1: no column {', '.join(missing)}; the header must "
                         f"name {', '.join(MANIFEST_COLUMNS)}")
    col = {c: header.index(c) for c in MANIFEST_COLUMNS}
    rpm_col = header.index("rpm") if "rpm" in header else None
    out: list[FleetEntry] = []
    try:
        for row in reader:
            line = reader.line_num
            if not any(cell.strip() for cell in row):
                continue
            at = f"{where}: line {line}"
            if len(row) < len(header):
                raise InputError(f"{at}: {len(row)} fields, the header has {len(header)}")
            engine = _check_id(row[col["engine_id"]].strip(), at)
            record = row[col["record"]].strip()
            if not record:
                raise InputError(f"{at}: column record is empty")
            text_date = row[col["date"]].strip()
            try:
                date = dt.date.fromisoformat(text_date)
            except ValueError:
                raise InputError(f"{at}: column date: {text_date!r} is not a date "
                                 "YYYY-MM-DD") from None
            text_hours = row[col["running_hours"]].strip()
            try:
                hours = float(text_hours)
            except ValueError:
                hours = math.nan
            lo, hi = HOURS_RANGE
            if not lo <= hours <= hi:
                raise InputError(f"{at}: column running_hours: {text_hours!r} is not a "
                                 f"number of hours in [{lo:g}, {hi:g}]")
            rpm = _rpm_cell(row[rpm_col].strip(), at) if rpm_col is not None else None
            source: str | Path = record if is_url(record) else (
                Path(record) if base is None or Path(record).is_absolute()
                else base / record)
            if base is not None and not anywhere and isinstance(source, Path):
                _check_inside(source, base, f"{at}: column record")
            out.append(FleetEntry(engine, source, date, hours, line, rpm))
    except csv.Error as exc:
        raise InputError(f"{where}: line {reader.line_num}: not CSV ({exc})") from None
    if not out:
        raise InputError(f"{where}: the manifest lists no record")
    spelled: dict[str, FleetEntry] = {}
    for e in out:  # one folder each, also where case does not count (macOS, Windows)
        first = spelled.setdefault(e.engine_id.casefold(), e)
        if first.engine_id != e.engine_id:
            raise InputError(f"{where}: line {e.line}: engine_id {e.engine_id!r} differs "
                             f"from {first.engine_id!r} (line {first.line}) only in case; "
                             "their report folders would be one on a case-insensitive file "
                             "system: spell each engine one way")
    by_engine: dict[str, list[HistoryRow]] = {}
    for e in out:  # the rules trend's manifest follows too (issue 26 item 13)
        by_engine.setdefault(e.engine_id, []).append(
            HistoryRow(e.line, str(e.record), e.date, e.running_hours))
    for engine, rows in by_engine.items():
        check_history(rows, f"{where}: engine {engine}")
    return out


def _check_inside(source: Path, base: Path, at: str) -> None:
    """Refuse a record path that leads out of the manifest's folder ``base``."""
    folder = os.path.realpath(base)
    real = os.path.realpath(source)
    if os.path.commonpath([folder, real]) != folder:
        raise InputError(f"{at}: {str(source)!r} lies outside the manifest's folder "
                         f"{base} (an absolute path, '..' or a symbolic link out of it); "
                         "records must be in that folder or below it, or pass "
                         "--records-anywhere")


def read_manifest(path: str | Path, anywhere: bool = False) -> list[FleetEntry]:
    """The rows of the manifest file ``path`` (:func:`parse_manifest`; record paths
    relative to its folder).

    Raises
    ------
    InputError
        Not a readable file, larger than :data:`MAX_MANIFEST_BYTES`, not UTF-8, or a bad
        row (:func:`parse_manifest`).
    """
    data = read_limited(path, MAX_MANIFEST_BYTES, "the fleet manifest", InputError)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: the fleet manifest is not UTF-8 text (byte "
                         f"{exc.start})") from None
    return parse_manifest(text, str(path), Path(path).parent, anywhere)


def engine_jobs(entries: list[FleetEntry], project: Project, settings: Any = None,
                load: float | None = None) -> list[EngineJob]:
    """One job per engine, in order of first appearance; its records in date order, the
    running hours of its latest record for the likelihood."""
    by_engine: dict[str, list[FleetEntry]] = {}
    for e in entries:
        by_engine.setdefault(e.engine_id, []).append(e)
    jobs = []
    for engine, rows in by_engine.items():
        rows = sorted(rows, key=lambda e: (e.date, e.line))
        life = project.life.with_inputs(rows[-1].running_hours)
        jobs.append(EngineJob(engine, tuple(rows), project.measured_params, project.inference,
                              life, settings, load,
                              project.calibration.spread_at if project.calibration
                              else None))
    return jobs


def engine_task(runtime: Runtime, job: EngineJob) -> EngineOutcome:
    """Assess one engine (a task: here, in a local process or on a Dask worker). A
    package error (a bad record) becomes the engine's error, naming the record."""
    try:
        speeds = {e.record: e.rpm for e in job.entries if e.rpm is not None}
        assessed = assess_records([e.record for e in job.entries], rpm=speeds or None,
                                  params=job.params,
                                  inference=job.inference, settings=job.settings,
                                  runtime=runtime, load=job.load, life=job.life,
                                  twin_spread=job.twin_spread)
    except EngineHealthError as exc:
        return EngineOutcome(job.engine_id, job.entries, error=str(exc))
    # the judged records are not needed for the report: keep them off the network
    return EngineOutcome(job.engine_id, job.entries, dataclasses.replace(assessed, aligned={}))


def fleet_row(outcome: EngineOutcome) -> dict[str, Any]:
    """The fleet-table row of one engine (rank filled in by :func:`rank`)."""
    last = outcome.entries[-1]
    row: dict[str, Any] = {c: "" for c in FLEET_COLUMNS}
    row.update(engine_id=outcome.engine_id, records=len(outcome.entries),
               last_date=last.date.isoformat(), running_hours=f"{last.running_hours:g}")
    if outcome.assessed is None:
        row.update(status="error", error=outcome.error)
        return row
    summary = outcome.assessed.assessment.summary
    worst = summary.sort_values(["risk_score", "vrms_mm_s"], ascending=False,
                                kind="stable").iloc[0]
    row.update(status="ok", worst_record=worst["scenario"], worst_component=worst["component"],
               risk_score=f"{float(worst['risk_score']):.4f}",
               risk_level=int(worst["risk_level"]), risk_label=worst["risk_label"],
               zone=worst["zone"], vrms_mm_s=f"{float(worst['vrms_mm_s']):.6f}",
               failure_mode=worst["failure_mode"], anomalies=int(summary["anomaly"].sum()))
    return row


def rank(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Engines by risk score (highest first, then by engine id), ranks 1, 2, ...; the
    engines with an error after them, unranked."""
    ok = sorted((r for r in rows if r["status"] == "ok"),
                key=lambda r: (-float(r["risk_score"]), r["engine_id"]))
    for k, r in enumerate(ok, 1):
        r["rank"] = k
    return ok + [r for r in rows if r["status"] != "ok"]


def fleet_markdown(table: list[dict[str, Any]]) -> str:
    """``fleet.md``: the ranked fleet table first, then the engines not assessed."""
    from tabulate import tabulate

    shown = ("rank", "engine_id", "status", "risk_score", "risk_label", "worst_component",
             "zone", "vrms_mm_s", "failure_mode", "anomalies", "records", "last_date",
             "running_hours")
    lines = ["# Fleet assessment", "",
             "Engines ranked by risk (the highest risk score of any record and component "
             "of the engine); each engine's report is in its folder.", "",
             tabulate([[r[c] for c in shown] for r in table], headers=list(shown),
                      tablefmt="github", disable_numparse=True), ""]
    failed = [r for r in table if r["status"] != "ok"]
    if failed:
        lines += ["## Engines not assessed", ""]
        lines += [f"- {r['engine_id']}: {r['error']}" for r in failed]
        lines.append("")
    return "\n".join(lines)


def assess_fleet(manifest: str | Path, out: str | Path = "enginehealth-fleet", *,
                 project: Project | None = None, settings: Any = None,
                 runtime: Runtime | None = None, load: float | None = None,
                 scheduler: Any = None, jobs: int | None = None,
                 progress: Callable[[str], None] | None = None,
                 records_anywhere: bool = False) -> FleetResult:
    """The fleet job (module docstring): assess every engine of ``manifest``, write
    ``out``; return the fleet table.

    Parameters
    ----------
    manifest : path
        The fleet manifest CSV.
    out : path
        Output folder (written whole at the end).
    project : Project, optional
        Parameters, inference and life settings (the default project).
    settings : SimulationSettings, optional
        Simulation settings of the model baselines.
    runtime : Runtime, optional
        Built model (used here; workers build or load their own).
    load : float, optional
        Engine load of the model baselines, fraction of full load.
    scheduler : str or distributed.Client, optional
        Run the engines on a Dask cluster (:func:`enginehealth.parallel.session`).
    jobs : int, optional
        Local worker processes without ``scheduler`` (one per core by default).
    progress : callable, optional
        Called with each engine id once it is written.
    records_anywhere : bool
        Allow local records outside the manifest's folder (:func:`parse_manifest`).

    Raises
    ------
    InputError, ConfigError
        A bad manifest, an unusable ``out`` or scheduler. A bad record is not raised: its
        engine's row says what is wrong.
    """
    from enginehealth.reports.assessment import SUMMARY_COLUMNS
    from enginehealth.reports.tables import csv_text

    project = project or Project.load()
    entries = read_manifest(manifest, records_anywhere)
    todo = engine_jobs(entries, project, settings, load)
    runtime = runtime if runtime is not None else Runtime()
    rows: list[dict[str, Any]] = []
    errors: dict[str, str] = {}
    with staged_directory(out) as stage:
        # every engine first, the reports after the pool or the cluster client has closed:
        # the report writer forks (parallel.fork_call), and a child forked while the pool's
        # or the client's threads hold a lock can hang on it. The cost: the engines'
        # assessments are held until then (one AssessedRecords per engine).
        with session(scheduler) as client:
            outcomes = list(map_with_runtime(engine_task, todo, runtime, jobs,
                                             scheduler=client))
        with atomic_file(stage / "summary.csv") as summary:
            first = True
            for outcome in outcomes:
                rows.append(fleet_row(outcome))
                if outcome.assessed is None:
                    errors[outcome.engine_id] = outcome.error
                else:
                    frame = outcome.assessed.assessment.summary.copy()
                    frame.insert(0, "engine_id", outcome.engine_id)
                    text = csv_text(frame)
                    summary.write(text if first else text.split("\n", 1)[1])
                    first = False
                    write_assessment(stage / outcome.engine_id, outcome.assessed,
                                     project.meta(outcome.assessed.scenarios))
                if progress:
                    progress(outcome.engine_id)
            if first:  # no engine assessed: the header alone
                summary.write(",".join(("engine_id", *SUMMARY_COLUMNS)) + "\n")
        table = rank(rows)
        with atomic_file(stage / "fleet.csv") as fh:
            writer = csv.DictWriter(fh, FLEET_COLUMNS, lineterminator="\n")
            writer.writeheader()
            writer.writerows(table)
        with atomic_file(stage / "fleet.md") as fh:
            fh.write(fleet_markdown(table))
    return FleetResult(table, errors)


__all__ = ["FLEET_COLUMNS", "MANIFEST_COLUMNS", "EngineJob", "EngineOutcome", "FleetEntry",
           "FleetResult", "assess_fleet", "engine_jobs", "engine_task", "fleet_markdown",
           "fleet_row", "parse_manifest", "rank", "read_manifest"]
