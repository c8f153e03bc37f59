"""Command line: parse options, call a job (:mod:`enginehealth.jobs`), print, map errors.

No engineering logic lives here: every command is one call of a documented job function.
Exit codes: 0 success, 1 data / configuration / solver error, 2 usage error (click's own
machinery: an unknown option, a malformed or out-of-range option value, a missing
``--config`` file, an unknown scenario name), 130 interrupted by SIGINT (Ctrl-C), 143
terminated by SIGTERM; an interrupted run prints "interrupted; no output was written"
and leaves no output and no worker behind.

Streams: data (result tables, listings) go to stdout, status lines (where the output
went, notes, warnings, the first-run compile notice) to stderr; ``-q`` silences the
status lines, the progress bar and the compile notice, never a warning or an error.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import io
import json
import logging
import math
import os
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import click

from enginehealth import COMPONENTS, __version__
from enginehealth.errors import EngineHealthError
from enginehealth.model.parameters import ParameterSet

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}

#: Sanity range of an engine speed given on the command line [rev/min]: measured engines
#: may run outside the model's range (``RPM_RANGE``); the model baseline says when it
#: cannot help.
RPM_OPTION_RANGE = (1.0, 20_000.0)
#: Sanity range of a sample rate given on the command line [Hz].
FS_OPTION_RANGE = (1.0, 10e6)
#: Message of an interrupted run.
INTERRUPTED = "interrupted; no output was written"


class FiniteFloat(click.ParamType):
    """A float option that must be finite and within [``lo``, ``hi``] (a usage error
    naming the option otherwise, exit code 2).

    Parameters
    ----------
    lo, hi : float
        Allowed range, in the option's unit.
    unit : str
        Unit for the message, e.g. ``"rpm"``.
    """

    name = "number"

    def __init__(self, lo: float, hi: float, unit: str = "") -> None:
        self.lo, self.hi, self.unit = float(lo), float(hi), unit

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> float:
        if isinstance(value, float) and math.isfinite(value) and self.lo <= value <= self.hi:
            return value
        unit = f" {self.unit}" if self.unit else ""
        try:
            number = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number (give a value from {self.lo:g} to "
                      f"{self.hi:g}{unit})", param, ctx)
        if not self.lo <= number <= self.hi:
            self.fail(f"{value!r} is outside the allowed range {self.lo:g} to "
                      f"{self.hi:g}{unit}", param, ctx)
        return number

    def __repr__(self) -> str:
        return f"FiniteFloat({self.lo:g}, {self.hi:g})"


class GridValues(click.ParamType):
    """Values of a sweep axis, ``START:STOP:COUNT`` (evenly spaced) or a comma list
    (:func:`enginehealth.jobs.sweep.parse_values`); anything else is a usage error naming
    the option (exit code 2). More values than ``--max-runs`` allows are refused too."""

    name = "START:STOP:COUNT|A,B,..."

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> tuple[float, ...]:
        if isinstance(value, tuple):
            return value
        from enginehealth.jobs.sweep import MAX_SWEEP_RUNS, parse_values
        max_runs = (ctx.params.get("max_runs") if ctx is not None else None) or MAX_SWEEP_RUNS
        option = param.opts[0] if param is not None and param.opts else "value"
        try:
            return parse_values(str(value), option, max_runs)
        except EngineHealthError as exc:
            self.fail(str(exc).removeprefix(option).removeprefix(":").strip(), param, ctx)

    def __repr__(self) -> str:
        return "GridValues()"


def _config_option(f: Callable[..., Any]) -> Callable[..., Any]:
    return click.option(
        "--config", "config_path",
        type=click.Path(exists=True, dir_okay=False, path_type=Path),
        help="TOML file with [parameters.*], [scenarios.*] and [inference] tables.")(f)


def _scenario_args(f: Callable[..., Any]) -> Callable[..., Any]:
    f = click.option("--all", "all_", is_flag=True,
                     help="Run the five study presets and every scenario of --config "
                          "(the fault-type presets run by name).")(f)
    f = click.argument("scenario_names", metavar="[SCENARIO]...", nargs=-1)(f)
    return f


def _life_options(f: Callable[..., Any]) -> Callable[..., Any]:
    f = click.option("--history", "history", type=click.Path(dir_okay=False, path_type=Path),
                     default=None,
                     help="Maintenance history CSV (component, event = failure|repair|"
                          "replacement|inspection, running_hours): fits the components' "
                          "Weibull life models.")(f)
    return click.option("--hours", "hours", type=FiniteFloat(0.0, 1e6, "h"), default=None,
                        help="Engine running hours now [h] (replaces [engine] "
                             "running_hours): the likelihood then comes from the life "
                             "models and the vibration evidence.")(f)


def _scheduler_option(f: Callable[..., Any]) -> Callable[..., Any]:
    return click.option(
        "--scheduler", "scheduler", metavar="ADDRESS", default=None,
        help="Run the tasks on a Dask cluster: a scheduler address (tcp://host:8786) or "
             "'local' (a LocalCluster on this machine) [default: local processes]; needs "
             "pip install 'enginehealth[dask]'.")(f)


def _check_scheduler(scheduler: str | None) -> None:
    """A ``--scheduler`` that cannot be used (dask missing, not an address) is a usage
    error (exit 2) saying how to install dask."""
    if scheduler is None:
        return
    from enginehealth.distributed import check_scheduler
    try:
        check_scheduler(scheduler)
    except EngineHealthError as exc:
        raise click.UsageError(str(exc)) from None


def _quiet_option(f: Callable[..., Any]) -> Callable[..., Any]:
    return click.option("-q", "--quiet", is_flag=True,
                        help="No progress bar, status lines, summary or compile notice "
                             "(warnings and errors are still shown).")(f)


def _format_option(f: Callable[..., Any]) -> Callable[..., Any]:
    return click.option("--format", "fmt", type=click.Choice(FORMATS), default="table",
                        show_default=True,
                        help="table: markdown for reading; csv or json for scripts.")(f)


#: Output formats of the listing commands.
FORMATS = ("table", "csv", "json")
#: The logger of the library's informational notes (the first-run compile).
NOTICE_LOGGER = "enginehealth.model.compiled"


@contextlib.contextmanager
def _notices(quiet: bool) -> Iterator[None]:
    """Informational notes of the library (INFO) shown unless ``quiet``; warnings always."""
    log = logging.getLogger(NOTICE_LOGGER)
    level = log.level
    if quiet:
        log.setLevel(logging.WARNING)
    try:
        yield
    finally:
        log.setLevel(level)


def _status(text: str, quiet: bool) -> None:
    """A status line (not data): stderr, silenced by ``-q``."""
    if not quiet:
        click.echo(text, err=True)


def _listing(rows: Sequence[dict[str, Any]], columns: Sequence[str], fmt: str,
             table_cells: Callable[[dict[str, Any]], Sequence[Any]]) -> str:
    """``rows`` as a markdown table, CSV (header row) or JSON (a list of objects)."""
    if fmt == "json":
        return json.dumps([{c: r[c] for c in columns} for r in rows], indent=1)
    if fmt == "csv":
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(columns)
        writer.writerows([[r[c] for c in columns] for r in rows])
        return buffer.getvalue().rstrip("\n")
    from tabulate import tabulate
    return tabulate([table_cells(r) for r in rows], headers=list(columns), tablefmt="github")


def _check_names(project: Any, names: Sequence[str]) -> None:
    """An unknown scenario name is a usage error (exit 2), with the closest name."""
    unknown = [n for n in names if n not in project.scenarios]
    if unknown:
        try:
            project.select(unknown)
        except EngineHealthError as exc:
            raise click.BadParameter(str(exc), param_hint="'[SCENARIO]...'") from None


def _errors(f: Callable[..., Any]) -> Callable[..., Any]:
    """Turn the package's errors into clean messages with exit code 1."""
    @functools.wraps(f)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return f(*args, **kwargs)
        except EngineHealthError as exc:
            raise click.ClickException(str(exc)) from None
    return wrapper


def _project(config_path: Path | None) -> Any:
    from enginehealth.jobs.project import Project
    return Project.load(config_path)


def _names(names: Sequence[str], all_: bool) -> list[str]:
    if all_ and names:
        raise click.UsageError("give scenario names or --all, not both")
    return list(names)


def _progress(total: int, quiet: bool, label: str) -> Any:
    """A progress bar on an interactive terminal, silent otherwise."""
    show = not quiet and sys.stderr.isatty()
    return click.progressbar(length=total, label=label, file=sys.stderr,
                             hidden=not show, show_pos=True)


@click.group(context_settings=CONTEXT)
@click.version_option(__version__, "-V", "--version", prog_name="enginehealth")
def cli() -> None:
    """Early, explained vibration warnings for the Yanmar TF85 auxiliary diesel engine.

    \b
    Examples:
      enginehealth report                      # all presets -> ./enginehealth-report
      enginehealth report piston-fault --out out/
      enginehealth simulate medium-rpm --out sim/
      enginehealth scenarios
      enginehealth parameters --group valve_train
      enginehealth sweep --rpm 1000:2200:7 --piston-damping 0.3,0.6,1
    """


@cli.command(context_settings=CONTEXT)
@_scenario_args
@_config_option
@click.option("--out", "out", type=click.Path(path_type=Path), default=Path("enginehealth-out"),
              show_default=True, help="Output directory.")
@_quiet_option
@_errors
def simulate(scenario_names: tuple[str, ...], all_: bool, config_path: Path | None, out: Path,
             quiet: bool) -> None:
    """Simulate scenarios and write OUT/<scenario>/timeseries.csv and performance.csv.

    Without SCENARIO names every preset (and every scenario in --config) is run.

    \b
    Columns: t_s, crank_deg (0-720, 0 = firing TDC), <component>_velocity_mm_s for
    piston, crankshaft, camshaft, timing_gear, valve_train, then displacements [m],
    accelerations [m/s^2] and cylinder_pressure_bar.

    \b
    Examples:
      enginehealth simulate --all --out sim/
      enginehealth simulate medium-rpm piston-fault
    """
    from enginehealth.jobs.simulate import simulate_scenarios

    project = _project(config_path)
    wanted = _names(scenario_names, all_)
    _check_names(project, wanted)
    with _notices(quiet), \
            _progress(len(wanted) or len(project.scenarios), quiet, "simulating") as bar:
        done = simulate_scenarios(wanted, project=project, out=out,
                                  progress=lambda _r: bar.update(1))
    for r, path in zip(done.results, done.paths, strict=True):
        _status(f"{r.scenario}: {r.n_cycles:.0f} cycles at {r.fs_hz:.0f} Hz, "
                f"{r.info['steps']} CVODES steps, {r.info['wall_s']:.2f} s -> {path}", quiet)


@cli.command(context_settings=CONTEXT)
@_scenario_args
@_config_option
@click.option("--out", "out", type=click.Path(path_type=Path),
              default=Path("enginehealth-report"), show_default=True, help="Output directory.")
@_life_options
@click.option("--severity/--no-severity", "severity", default=True, show_default=True,
              help="Size each flagged fault in the model's terms (summary.csv fault_* "
                   "columns; a few short simulations per flagged component).")
@_quiet_option
@_errors
def report(scenario_names: tuple[str, ...], all_: bool, config_path: Path | None, out: Path,
           hours: float | None, history: Path | None, severity: bool, quiet: bool) -> None:
    """Simulate, score and write the FMEA report (the main job).

    Without SCENARIO names every preset (and every scenario in --config) is run.
    Faulty scenarios are compared with their healthy baseline at the same speed,
    which is simulated too when not asked for.

    \b
    Writes: OUT/summary.csv, OUT/fmea.md, and per scenario OUT/<scenario>/ with
    sectors.csv, timeseries.csv, performance.csv, report.md and PNG figures.

    \b
    Examples:
      enginehealth report
      enginehealth report medium-rpm piston-fault --out report/
      enginehealth report --config my-engine.toml --all
      enginehealth report piston-fault --hours 9000
    """
    from enginehealth.jobs.report import baseline_plan
    from enginehealth.jobs.report import report as run_report

    project = _project(config_path)
    wanted = _names(scenario_names, all_)
    _check_names(project, wanted)
    total = len(project.select(wanted))
    total += len(baseline_plan(project.select(wanted), project))
    announce = not quiet and sys.stderr.isatty()
    with _notices(quiet), _progress(total, quiet, "simulating") as bar:
        done = run_report(
            wanted, project=project, out=out, progress=lambda _r: bar.update(1),
            severity=severity,
            on_scoring=(lambda: click.echo("scoring and writing the report ...", err=True))
            if announce else None, hours=hours, history=history)
    if not quiet:
        from enginehealth.reports.tables import console_summary, likelihood_section
        click.echo(console_summary(done.assessment))
        click.echo(likelihood_section(done.assessment, console=True), nl=False)
    if done.removed:
        _status(f"removed from {out}/ what an earlier run wrote and this report does not: "
                f"{', '.join(done.removed)}", quiet)
    _status(f"report written to {out}/ (summary.csv, fmea.md, one folder per scenario)", quiet)


@cli.command(context_settings=CONTEXT)
@click.argument("records", metavar="RECORD...", nargs=-1)
@click.option("--rpm", type=FiniteFloat(*RPM_OPTION_RANGE, "rpm"), default=None,
              help="Engine speed [rev/min] for records without an rpm or pulse column.")
@click.option("--fs", "fs_hz", type=FiniteFloat(*FS_OPTION_RANGE, "Hz"), default=None,
              help="Sample rate [Hz] of records without a time base; overrides a time_s "
                   "column or a file's sample interval (with a warning).")
@click.option("--baseline", "baseline", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Earlier record, or a fingerprint made with "
                                 "--save-baseline, of the same engine to compare with "
                                 "(default: the model's healthy engine at the same speed).")
@click.option("--load", "load", type=click.FloatRange(0.0, 1.0), default=None,
              help="Engine load during the records, fraction of full load, for the model "
                   "baseline [default: 0.75].")
@click.option("--save-baseline", "save_baseline", type=click.Path(dir_okay=False,
              path_type=Path), default=None,
              help="Store the fingerprint of this (one, known-healthy) record in FILE, for "
                   "later --baseline FILE.")
@click.option("--channel-map", "channel_map",
              type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="TOML channel map of CSV (header names), WAV, TDMS, UFF, MAT or HDF5 "
                   "records (default for all but CSV: RECORD.toml beside each).")
@click.option("--interpolate-gaps", is_flag=True,
              help="Fill short gaps (missing samples, empty cells) by linear interpolation "
                   "instead of refusing the record.")
@click.option("--ignore-unknown-columns", is_flag=True,
              help="CSV: leave out (with a note naming them) header columns that are not "
                   "record columns, instead of refusing the file.")
@_config_option
@click.option("--out", "out", type=click.Path(path_type=Path),
              default=Path("enginehealth-assessment"), show_default=True,
              help="Output directory.")
@_life_options
@click.option("--severity/--no-severity", "severity", default=True, show_default=True,
              help="Size each flagged fault in the model's terms (summary.csv fault_* "
                   "columns; a few short simulations per flagged component).")
@click.option("--manifest", "manifest", type=click.Path(dir_okay=False, path_type=Path),
              default=None,
              help="Fleet manifest CSV (engine_id, record, date, running_hours): assess "
                   "every engine; OUT gets fleet.md / fleet.csv ranked by risk, one "
                   "summary.csv and one folder per engine.")
@click.option("--records-anywhere", is_flag=True, default=False,
              help="With --manifest: allow records outside the manifest's folder "
                   "(absolute paths, '..', symbolic links out of it); by default a "
                   "record must be in that folder or below it.")
@_scheduler_option
@_quiet_option
@_errors
def assess(records: tuple[str, ...], rpm: float | None, fs_hz: float | None,
           baseline: Path | None, load: float | None, save_baseline: Path | None,
           channel_map: Path | None,
           interpolate_gaps: bool, ignore_unknown_columns: bool,
           config_path: Path | None, out: Path, hours: float | None, history: Path | None,
           severity: bool, manifest: Path | None, records_anywhere: bool,
           scheduler: str | None, quiet: bool) -> None:
    """Score measured vibration records and write the same report as `report`.

    RECORD is a CSV, WAV, TDMS, UFF 58, MAT or HDF5 file, a directory of them, or a
    quoted glob. Columns (CSV header, channel or dataset names, or a channel map):
    time_s (or --fs), <component>_accel_m_s2 / _accel_g / _velocity_mm_s for any of
    piston, crankshaft, camshaft, timing_gear, valve_train, and optionally rpm and a
    reference pulse (tdc_pulse: once per cycle at firing TDC; rev_pulse: once per
    revolution). Each record is compared with the model's healthy engine at its speed,
    or with --baseline.

    \b
    Writes: OUT/summary.csv (one row per record and measured component), OUT/fmea.md,
    and per record OUT/<record>/ with sectors.csv, timeseries.csv, report.md, figures.

    \b
    Examples:
      enginehealth assess run1.csv --rpm 1600
      enginehealth assess logs/ --baseline logs/commissioning.csv --out trend/
      enginehealth assess 'logs/*.wav' --channel-map logger.toml
      enginehealth assess commissioning.csv --save-baseline engine1.json
      enginehealth assess today.csv --baseline engine1.json
      enginehealth assess --manifest fleet.csv --scheduler tcp://head:8786 --out fleet/
    """
    from enginehealth.jobs.assess import assess as run_assess
    from enginehealth.jobs.assess import record_sources

    _check_scheduler(scheduler)
    if manifest is not None:
        _assess_fleet(records, manifest, rpm, fs_hz, baseline, save_baseline, channel_map,
                      interpolate_gaps, hours, history, load, config_path, out, scheduler,
                      quiet, records_anywhere)
        return
    if records_anywhere:
        raise click.UsageError("--records-anywhere is for --manifest")
    if not records:
        raise click.UsageError("give the records to assess (RECORD...) or --manifest")
    project = _project(config_path)
    paths = record_sources(records)
    with _notices(quiet), _progress(len(paths), quiet, "assessing") as bar:
        assessed = run_assess(
            paths, project=project, out=out, rpm=rpm, fs_hz=fs_hz, baseline=baseline,
            channel_map=channel_map, interpolate_gaps=interpolate_gaps,
            ignore_unknown_columns=ignore_unknown_columns, save_baseline_to=save_baseline,
            load=load, progress=lambda _p: bar.update(1),
            hours=hours, history=history, severity=severity, scheduler=scheduler)
    for text in assessed.warnings:
        click.echo(f"warning: {text}", err=True)
    for text in assessed.failed.values():
        click.echo(f"error: not judged: {text}", err=True)
    if not quiet:
        from enginehealth.reports.tables import console_summary
        for text in assessed.notes:
            click.echo(f"note: {text}", err=True)
        if baseline is None:
            click.echo(f"judged against {project.judged_against}", err=True)
        from enginehealth.reports.tables import likelihood_section
        click.echo(console_summary(assessed.assessment))
        click.echo(likelihood_section(assessed.assessment, console=True), nl=False)
    _status(f"report written to {out}/ (summary.csv, fmea.md, one folder per record)", quiet)
    if assessed.failed:  # a partial result is not a success: exit 1, saying which and why
        total = len(assessed.records) + len(assessed.failed)
        raise click.ClickException(
            f"{len(assessed.failed)} of {total} record(s) could not be judged "
            f"({', '.join(assessed.failed)}); the others are in the report")


@cli.command(context_settings=CONTEXT)
@click.argument("records", metavar="RECORD...", nargs=-1, required=True)
@click.option("--rpm", type=FiniteFloat(*RPM_OPTION_RANGE, "rpm"), default=None,
              help="Engine speed [rev/min] for records without an rpm or pulse column.")
@click.option("--load", "load", type=click.FloatRange(0.0, 1.0), default=None,
              help="Engine load during the records, fraction of full load [default: 0.75].")
@click.option("--fs", "fs_hz", type=FiniteFloat(*FS_OPTION_RANGE, "Hz"), default=None,
              help="Sample rate [Hz] of records without a time base.")
@click.option("--channel-map", "channel_map",
              type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="TOML channel map of WAV, TDMS, UFF, MAT or HDF5 records.")
@click.option("--engine", "engine", default=None,
              help="The engine's identity, written to engine.toml [default: the first "
                   "record's name].")
@click.option("--date", "date", default=None,
              help="Calibration date, YYYY-MM-DD [default: today, UTC].")
@click.option("--held-out/--no-held-out", "held_out", default=True, show_default=True,
              help="With records at more than one operating point, calibrate on all but "
                   "one and predict the one left out, for each (one more fit per record).")
@_config_option
@click.option("--out", "out", type=click.Path(path_type=Path),
              default=Path("enginehealth-calibration"), show_default=True,
              help="Output directory.")
@_quiet_option
@_errors
def calibrate(records: tuple[str, ...], rpm: float | None, load: float | None,
              fs_hz: float | None, channel_map: Path | None, engine: str | None,
              date: str | None, held_out: bool, config_path: Path | None, out: Path,
              quiet: bool) -> None:
    """Calibrate the model to this engine from records of it running healthy.

    Fits the parameters the records identify (with their priors: `enginehealth
    parameters`) and each channel's gain, by least squares on what the diagnosis
    compares (synchronous levels overall, per sector and per order band) with CVODES
    sensitivities. Records at several speeds or loads identify more. Then judge the
    engine against its calibrated twin with --config OUT/engine.toml.

    \b
    Writes: OUT/engine.toml (use as --config), OUT/calibration.md, OUT/calibration.csv,
    OUT/fit.csv, OUT/levels.png.

    \b
    Examples:
      enginehealth calibrate healthy-1600.csv healthy-2000.csv --engine "MV Example AE1"
      enginehealth assess today.csv --config enginehealth-calibration/engine.toml
      enginehealth assess healthy-1600.csv --config enginehealth-calibration/engine.toml \\
          --save-baseline engine1.json
    """
    from enginehealth.jobs.assess import record_sources
    from enginehealth.jobs.calibrate import calibrate as run_calibrate

    project = _project(config_path)
    paths = record_sources(records)
    with _notices(quiet):
        outcome = run_calibrate(
            paths, project=project, out=out, rpm=rpm, load=load, fs_hz=fs_hz,
            channel_map=channel_map, engine=engine, date=date, held_out=held_out,
            progress=lambda text: _status(text, quiet))
    for text in outcome.notes:
        _status(f"note: {text}", quiet)
    if not quiet:
        r = outcome.result
        fitted = r.fitted()
        click.echo(f"engine {outcome.engine}: {len(fitted)} parameter(s) fitted, "
                   f"{sum(p.identified for p in fitted)} identified; misfit "
                   f"{r.cost_before:.4g} -> {r.cost_after:.4g} over "
                   f"{int(sum(s.size for s in r.sigma))} features")
        for h in outcome.held_out:
            click.echo(f"held out {h.point}: rms z {h.rms_standardised:.2f}")
    _status(f"calibration written to {out}/ (engine.toml: use as --config)", quiet)


@cli.command(context_settings=CONTEXT)
@click.argument("manifest", metavar="MANIFEST.csv",
                type=click.Path(dir_okay=False, path_type=Path))
@click.option("--baseline", "baseline", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="The engine's baseline record or fingerprint (default: the "
                                 "first record the model finds healthy).")
@click.option("--rpm", type=FiniteFloat(*RPM_OPTION_RANGE, "rpm"), default=None,
              help="Engine speed [rev/min] for records without an rpm or pulse column.")
@click.option("--fs", "fs_hz", type=FiniteFloat(*FS_OPTION_RANGE, "Hz"), default=None,
              help="Sample rate [Hz] of CSV records without a time_s column.")
@click.option("--load", "load", type=click.FloatRange(0.0, 1.0), default=None,
              help="Engine load during the records, fraction of full load [default: 0.75].")
@click.option("--channel-map", "channel_map",
              type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="TOML channel map of WAV records (default: RECORD.toml beside each).")
@_config_option
@click.option("--out", "out", type=click.Path(path_type=Path),
              default=Path("enginehealth-trend"), show_default=True, help="Output directory.")
@_quiet_option
@_errors
def trend(manifest: Path, baseline: Path | None, rpm: float | None, fs_hz: float | None,
          load: float | None, channel_map: Path | None, config_path: Path | None, out: Path,
          quiet: bool) -> None:
    """Trend a sequence of records over running hours; hours left until zone C, D, act.

    MANIFEST.csv has the header record,date,running_hours and one row per record (path
    relative to the manifest, ISO 8601 date strictly increasing, running hours).

    \b
    Writes: OUT/trend.csv (component, metric, slope, hours to each limit, low, high),
    OUT/records.csv (level and fault size of every record) and OUT/<component>_trend.png.

    \b
    Examples:
      enginehealth trend logs/manifest.csv --rpm 1600
      enginehealth trend logs/manifest.csv --baseline engine1.json --out trend/
    """
    from enginehealth.jobs.trend import trend as run_trend

    project = _project(config_path)
    done = run_trend(manifest, project=project, out=out, baseline=baseline, rpm=rpm,
                     fs_hz=fs_hz, channel_map=channel_map, load=load)
    if not quiet:
        for r in done.trend.itertuples():
            click.echo(f"{r.component} {r.metric} {r.fault_parameter} -> {r.limit} "
                       f"({r.limit_value:g}): {r.hours_to_limit:.0f} h "
                       f"({r.low:.0f}-{r.high:.0f} h) after {r.last_running_hours:g} h")
        click.echo(f"trend written to {out}/ (trend.csv, records.csv, one figure per "
                   "component)")


def _assess_fleet(records: tuple[str, ...], manifest: Path, *options: Any) -> None:
    """``assess --manifest``: the fleet job (:func:`enginehealth.jobs.fleet.assess_fleet`)."""
    from enginehealth.jobs.fleet import assess_fleet

    (rpm, fs_hz, baseline, save_baseline, channel_map, interpolate_gaps, hours, history,
     load, config_path, out, scheduler, quiet, records_anywhere) = options
    given = [name for name, value in (("RECORD", records), ("--rpm", rpm), ("--fs", fs_hz),
                                      ("--baseline", baseline),
                                      ("--save-baseline", save_baseline),
                                      ("--channel-map", channel_map),
                                      ("--interpolate-gaps", interpolate_gaps),
                                      ("--hours", hours), ("--history", history))
             if value not in (None, False, ())]
    if given:
        raise click.UsageError(f"--manifest names the records and running hours; do not give "
                               f"{', '.join(given)} with it")
    project = _project(config_path)
    with _notices(quiet):
        result = assess_fleet(manifest, out, project=project, load=load, scheduler=scheduler,
                              records_anywhere=records_anywhere)
    if not quiet:
        for row in result.table:
            state = (f"risk {row['risk_score']} ({row['risk_label']}), {row['worst_component']}"
                     if row["status"] == "ok" else f"error: {row['error']}")
            click.echo(f"{row['rank'] or '-':>3} {row['engine_id']}: {state}")
    n, failed = len(result.table), len(result.errors)
    if failed:
        click.echo(f"warning: {failed} of {n} engine(s) could not be assessed: "
                   f"{', '.join(result.errors)} (the reasons are in {out}/fleet.md)", err=True)
    _status(f"fleet report written to {out}/ (fleet.md, fleet.csv, summary.csv, one folder "
            "per engine)", quiet)
    if failed == n:  # nothing was judged: not a success
        raise click.ClickException(f"no engine was assessed: all {n} engine(s) failed "
                                   f"(see {out}/fleet.md)")


#: Defaults and help of the sweep's axes (the axes themselves are the scenario fields
#: marked as sweep axes: a new fault factor there is a new option here).
_SWEEP_DEFAULTS = {"rpm": "1000:2200:5", "load": "0.75"}
_SWEEP_HELP = {"rpm": "Speeds [rev/min]: START:STOP:COUNT or a comma list.",
               "load": "Load fractions 0..1."}


def _sweep_axes(f: Callable[..., Any]) -> Callable[..., Any]:
    # from the scenario's fields, not jobs.sweep: importing a job loads every job (and
    # scipy.signal), 2.3 s before --help or a usage error could answer
    from enginehealth.model.scenarios import field_range, healthy_value, sweep_fields
    from enginehealth.model.scenarios import sweep_option as option_name
    for axis in reversed([f.name for f in sweep_fields()]):
        lo, hi = field_range(axis)
        healthy = "" if axis in _SWEEP_DEFAULTS else f"{healthy_value(axis):g}"
        f = click.option(
            option_name(axis), axis, type=GridValues(),
            default=_SWEEP_DEFAULTS.get(axis, healthy), show_default=True,
            help=_SWEEP_HELP.get(axis, f"{axis.replace('_', ' ').capitalize()}s "
                                       f"({lo:g}..{hi:g}, {healthy} = healthy).")
        )(f)
    return f


@cli.command(context_settings=CONTEXT)
@_sweep_axes
@click.option("--cycles", type=click.IntRange(1, 1000), default=4, show_default=True,
              help="Steady-state cycles kept per run.")
@click.option("--warmup", type=click.IntRange(0, 1000), default=2, show_default=True,
              help="Warm-up cycles discarded per run.")
@click.option("--jobs", type=click.IntRange(1, 256), default=None,
              help="Worker processes [default: the machine's cores].")
@click.option("--max-runs", "max_runs", type=click.IntRange(1, None), default=None,
              is_eager=True,
              help="Largest grid to run [default: 100000, about 3 h on two cores]; a "
                   "larger grid is refused before anything runs.")
@_config_option
@click.option("--out", "out", type=click.Path(path_type=Path), default=Path("sweep.csv"),
              show_default=True, help="Output CSV file.")
@_scheduler_option
@_quiet_option
@_errors
def sweep(cycles: int, warmup: int, jobs: int | None, max_runs: int | None,
          config_path: Path | None, out: Path, scheduler: str | None, quiet: bool,
          **axes: tuple[float, ...]) -> None:
    """Sweep speed, load and fault factors; write one summary row per run.

    Every combination of the given values is one run. Each row holds, per component,
    the ISO-band velocity RMS [mm/s], zone, impact, risk level and the deviation from
    the healthy engine at the same speed and load (simulated too), then the worst
    component and the components the diagnosis flags (as `report` would).

    \b
    Examples:
      enginehealth sweep --rpm 1000:2200:7 --piston-damping 0.3,0.6,1
      enginehealth sweep --rpm 1600 --bearing-clearance 1:4:7 --out bearing.csv
    """
    from enginehealth.jobs.sweep import MAX_SWEEP_RUNS, SweepSpec, check_size
    from enginehealth.jobs.sweep import sweep as run_sweep
    from enginehealth.model.settings import SimulationSettings

    max_runs = max_runs or MAX_SWEEP_RUNS
    _check_scheduler(scheduler)
    try:
        spec = SweepSpec(**axes)
        check_size(spec, max_runs)
    except EngineHealthError as exc:
        raise click.UsageError(str(exc)) from None
    project = _project(config_path)
    settings = SimulationSettings(cycles=cycles, warmup_cycles=warmup)
    with _notices(quiet), _progress(spec.size(), quiet, "sweeping") as bar:
        last = [0]

        def step(done: int) -> None:
            bar.update(done - last[0])
            last[0] = done
        n = run_sweep(spec, out, project=project, settings=settings, jobs=jobs,
                      progress=step, max_runs=max_runs, scheduler=scheduler)
    _status(f"{n} runs -> {out}", quiet)


class RpmGrid(click.ParamType):
    """``START:STOP:COUNT`` (COUNT >= 2 evenly spaced speeds) within the model's speed
    range [rev/min]; a usage error (exit code 2) otherwise."""

    name = "START:STOP:COUNT"

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> tuple[float, ...]:
        if isinstance(value, tuple):
            return value
        from enginehealth.model.scenarios import RPM_RANGE
        try:
            start, stop, count = (v.strip() for v in str(value).split(":"))
            a, b, n = float(start), float(stop), int(count)
        except ValueError:
            self.fail(f"{value!r} is not START:STOP:COUNT (e.g. 800:2400:17)", param, ctx)
        if not (math.isfinite(a) and math.isfinite(b)) or not 2 <= n <= 1000 or a >= b:
            self.fail(f"{value!r}: need START < STOP, finite, and COUNT in 2..1000", param, ctx)
        if a < RPM_RANGE[0] or b > RPM_RANGE[1]:
            self.fail(f"{value!r}: speeds must lie in {RPM_RANGE[0]:g}..{RPM_RANGE[1]:g} rpm",
                      param, ctx)
        return tuple(a + (b - a) * k / (n - 1) for k in range(n))


@cli.command(context_settings=CONTEXT)
@click.option("--rpm", "rpm", type=RpmGrid(), default="800:2400:17", show_default=True,
              help="Speeds [rev/min]: START:STOP:COUNT, within 300..2600.")
@_config_option
@click.option("--out", "out", type=click.Path(path_type=Path),
              default=Path("enginehealth-modes"), show_default=True, help="Output directory.")
@_quiet_option
@_errors
def modes(rpm: tuple[float, ...], config_path: Path | None, out: Path, quiet: bool) -> None:
    """Linearised modes over a speed range and the Campbell diagram.

    The healthy engine is linearised (CasADi Jacobian) about its cycle-mean running
    state at frozen crank angles at each speed; rigid-body modes are separated out.

    \b
    Writes: OUT/modes.csv (rpm, mode, frequency_hz, damping_ratio, dominant_component,
    participation_<component>...), OUT/crossings.csv (mode, order, rpm, frequency_hz:
    each crossing of a mode with an engine order 0.5, 1, 1.5, ... inside the range),
    OUT/rigid_modes.csv and OUT/campbell.png.

    \b
    Examples:
      enginehealth modes
      enginehealth modes --rpm 1000:2200:13 --out modes/
    """
    from enginehealth.jobs.modes import modes as run_modes

    done = run_modes(rpm, project=_project(config_path), out=out)
    if not quiet:
        click.echo(f"{done.modes['mode'].nunique()} modes at {len(rpm)} speeds, "
                   f"{len(done.crossings)} order crossings, {len(done.rigid)} rigid-body "
                   f"eigenvalues separated -> {out}/")


@cli.command(context_settings=CONTEXT)
@click.argument("source", metavar="SOURCE")
@click.option("--rpm", type=FiniteFloat(*RPM_OPTION_RANGE, "rpm"),
              help="Engine speed [rev/min] for a stream without a pulse or rpm column.")
@click.option("--fs", "fs_hz", type=FiniteFloat(*FS_OPTION_RANGE, "Hz"),
              help="Sample rate [Hz]: raw frames, or CSV lines without time_s (with "
                   "time_s it must agree with the stamps within 1 %).")
@click.option("--channel-map", type=click.Path(dir_okay=False, path_type=Path),
              help="Channel map of raw interleaved float32 frames (without it: CSV lines).")
@click.option("--baseline", type=click.Path(dir_okay=False, path_type=Path),
              help="Fingerprint or earlier record of this engine instead of the model.")
@click.option("--window", "window", type=click.IntRange(10, 10_000), default=12,
              show_default=True, help="Complete engine cycles per window.")
@click.option("--hop", "hop", type=click.IntRange(1, 10_000), default=None,
              help="Cycles between updates  [default: half the window].")
@click.option("--idle-timeout", type=FiniteFloat(0.0, 1e6, "s"), default=None,
              help="End the stream after this many seconds without new data (any "
                   "source: a file, stdin, TCP): a stall event, then the stop.")
@_config_option
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path),
              help="Directory for the rolling record (updates-*.jsonl) and events.jsonl.")
@click.option("--json", "force_json", is_flag=True,
              help="JSON lines on stdout even on a terminal (instead of the live table).")
@_quiet_option
@_errors
def monitor(source: str, rpm: float | None, fs_hz: float | None, channel_map: Path | None,
            baseline: Path | None, window: int, hop: int | None, idle_timeout: float | None,
            config_path: Path | None, out: Path | None, force_json: bool,
            quiet: bool) -> None:
    """Judge a live vibration stream window by window, like `assess`.

    SOURCE is - (stdin), a file still being written (followed like tail -f) or
    tcp://HOST:PORT. The stream is CSV lines with the column grammar of `assess`
    (header first), or raw interleaved float32 frames described by --channel-map.
    Every update is one JSON line on stdout (schema: docs/outputs.md); a change of zone,
    risk level, anomaly or sensor state is an event line with its reason. On a
    terminal a compact live table is shown instead (--json for the lines). A run that
    ends without judging a single window exits 1 and says why.

    \b
    Examples:
      logger | enginehealth monitor - --out watch/
      enginehealth monitor /data/live.csv --rpm 1600
      enginehealth monitor tcp://logger.local:5000 --channel-map logger.toml --fs 51200
    """
    import json

    from enginehealth.jobs.monitor import MonitorSettings, live_table
    from enginehealth.jobs.monitor import monitor as run_monitor

    settings = MonitorSettings(window_cycles=window,
                               hop_cycles=hop if hop is not None else max(1, window // 2))
    table = sys.stdout.isatty() and not force_json
    shown: dict[str, Any] = {}

    def emit(line: dict[str, Any]) -> None:
        if not table:
            sys.stdout.write(json.dumps(line, separators=(",", ":"), allow_nan=False) + "\n")
            sys.stdout.flush()
            return
        if line["type"] == "event":
            shown["events"] = [*shown.get("events", []), line][-8:]
        else:
            shown["update"] = line
        click.echo("\x1b[H\x1b[J" + live_table(shown.get("update"), shown.get("events", [])),
                   nl=False)

    project = _project(config_path)
    if not quiet:
        click.echo(f"monitoring {source} (window {settings.window_cycles} cycles, update "
                   f"every {settings.hop_cycles}); Ctrl-C stops", err=True)
    try:
        summary = run_monitor(source, project=project, rpm=rpm, fs_hz=fs_hz,
                              channel_map=channel_map, baseline=baseline, settings=settings,
                              out=out, idle_timeout_s=idle_timeout, emit=emit)
    except Interrupted as exc:
        click.echo(f"interrupted; the event log is complete{f' in {out}/' if out else ''}",
                   err=True)
        sys.exit(128 + exc.signum)
    if not quiet:
        how = "stalled" if summary.stalled_s is not None else "ended"
        click.echo(f"stream {how}: {summary.updates} updates, {summary.events} events, "
                   f"{summary.malformed_lines} malformed lines, {summary.dropped_samples} "
                   "dropped samples", err=True)
    if summary.not_judged:
        name = "stdin" if source == "-" else source
        raise click.ClickException(f"{name}: nothing was judged: {summary.not_judged}")


@cli.command(context_settings=CONTEXT)
@_config_option
@_format_option
@_errors
def scenarios(config_path: Path | None, fmt: str) -> None:
    """List the preset scenarios (and those of --config).

    \b
    Examples:
      enginehealth scenarios
      enginehealth scenarios --config my-engine.toml --format csv > scenarios.csv
      enginehealth scenarios --format json
    """
    project = _project(config_path)
    rows = [{"name": s.name, "rpm": s.rpm, "load": s.load, "healthy": s.healthy,
             "baseline": s.baseline_name, "seed": s.seed, "description": s.description}
            for s in project.scenarios.values()]
    columns = ("name", "rpm", "load", "healthy", "baseline", "seed", "description")
    click.echo(_listing(rows, columns, fmt, lambda r: (
        r["name"], f"{r['rpm']:g}", f"{r['load']:g}", "yes" if r["healthy"] else "no",
        r["baseline"], r["seed"], r["description"])))


#: The engine parameter groups (``--group`` of ``parameters``).
PARAMETER_GROUPS: tuple[str, ...] = tuple(ParameterSet.default().groups)


@cli.command(context_settings=CONTEXT)
@_config_option
@click.option("--group", type=click.Choice(PARAMETER_GROUPS), default=None,
              help="Only this parameter group.")
@_format_option
@_errors
def parameters(config_path: Path | None, group: str | None, fmt: str) -> None:
    """List the engine parameters with unit-bearing names, values, sources and priors.

    The prior is what is known of the value on a particular engine before it is
    calibrated (``enginehealth calibrate``): log-normal (x/÷ factor at one standard
    deviation) for positive quantities, normal (± in the unit) for angles, none for
    datasheet values and numerical settings; csv and json add its 95 % interval.

    \b
    Examples:
      enginehealth parameters --group valve_train
      enginehealth parameters --config my-engine.toml --format json
    """
    project = _project(config_path)
    rows = [r for r in project.params.table(priors=True) if group is None or r["group"] == group]
    columns = ("group", "name", "value", "source", "prior", "prior_sd", "prior_lo", "prior_hi",
               "note", "prior_note")

    def cells(r: dict[str, Any]) -> tuple[Any, ...]:
        prior = project.params.param(r["name"]).prior
        interval = ("" if prior.kind == "none" else f"{r['prior_lo']:.4g} .. {r['prior_hi']:.4g}")
        return (r["group"], r["name"], f"{r['value']:.6g}", r["source"], prior.describe(),
                interval, r["note"])

    text = _listing(rows, columns, fmt, cells)
    if fmt == "table":  # the table's own headers: one interval column, the note last
        text = _listing(rows, ("group", "name", "value", "source", "prior",
                               "95 % interval", "note"), fmt, cells)
    click.echo(text)


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: Any = None, line: str | None = None) -> None:
    """Warnings as one plain line on stderr (no source path and line for the crew)."""
    text = str(message).removeprefix("enginehealth: ")
    click.echo(f"warning: {text}", err=True)


class _EchoHandler(logging.Handler):
    """Informational notes of the library (e.g. a first-run compile) on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        click.echo(f"enginehealth: {record.getMessage()}", err=True)


def _console_output() -> None:
    warnings.showwarning = _show_warning
    log = logging.getLogger("enginehealth.model.compiled")
    if not any(isinstance(h, _EchoHandler) for h in log.handlers):
        log.addHandler(_EchoHandler(logging.INFO))
        log.setLevel(logging.INFO)


class Interrupted(BaseException):
    """Raised in the main thread by SIGINT or SIGTERM (:func:`main`): a BaseException,
    so that no ``except Exception`` on the way swallows it, and not a KeyboardInterrupt,
    which click would turn into "Aborted!"."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _exit_interrupted(signum: int) -> None:
    click.echo(INTERRUPTED, err=True)
    sys.exit(128 + signum)


def main(argv: Sequence[str] | None = None) -> None:
    """Console-script entry point; never shows a traceback for a known error.

    Exit codes: 0, 1 (bad data, configuration, solver; or an internal error), 2 (usage),
    130 after SIGINT (Ctrl-C), 143 after SIGTERM, each with the one line
    "interrupted; no output was written": the signal raises :class:`Interrupted` in the
    running job, whose staging output is removed and whose workers are stopped on the
    way out. Further signals during that clean-up are ignored.
    """
    _console_output()
    received: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        if received:  # clean-up after the first one is under way
            return
        received.append(signum)
        raise Interrupted(signum)

    handled = (signal.SIGINT, signal.SIGTERM)
    previous = ({s: signal.signal(s, on_signal) for s in handled}
                if threading.current_thread() is threading.main_thread() else {})
    try:
        try:
            code = cli.main(args=list(argv) if argv is not None else None,
                            prog_name="enginehealth", standalone_mode=False)
        except Interrupted as exc:
            _exit_interrupted(exc.signum)
        except click.exceptions.Abort:  # EOF at a prompt, or a KeyboardInterrupt
            if received:
                _exit_interrupted(received[0])
            click.echo("Aborted!", err=True)
            sys.exit(1)
        except click.ClickException as exc:
            if received:  # an error on the way out of an interrupted run is not the news
                _exit_interrupted(received[0])
            exc.show()
            sys.exit(exc.exit_code)
        except Exception as exc:  # a bug, not bad input: still no traceback for the crew
            if received:  # an extension module turned the signal into its own error
                _exit_interrupted(received[0])
            if os.environ.get("ENGINEHEALTH_DEBUG"):
                raise
            click.echo(f"enginehealth: internal error: {type(exc).__name__}: {exc}\n"
                       "No output was written. Please report this; set ENGINEHEALTH_DEBUG=1 "
                       "to see the traceback.", err=True)
            sys.exit(1)
        if received:  # the signal came when the work was done, or was lost on the way
            click.echo("interrupted; the run had finished and its output is complete",
                       err=True)
            sys.exit(128 + received[0])
        sys.exit(code if isinstance(code, int) else 0)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


__all__ = ["cli", "main", "COMPONENTS"]
