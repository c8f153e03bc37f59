"""Write a report directory atomically: every file appears, or none does.

Layout (a contract with downstream scripts and the golden regression)::

    DIR/summary.csv               one row per scenario and component (assessment.SUMMARY_COLUMNS)
    DIR/fmea.md                   FMEA report: per-scenario tables, worksheet, rules, assumptions
    DIR/<scenario>/sectors.csv    sector, start_deg, end_deg, <component>_vrms_mm_s ...
    DIR/<scenario>/timeseries.csv SimulationResult.to_frame()
    DIR/<scenario>/report.md      the scenario's report
    DIR/<scenario>/*.png          vibration.png, rms_trace.png, impact_trace.png, risk_trace.png

Everything is written into a staging directory beside ``DIR``
(:func:`enginehealth.fileio.staged_directory`) and moved into place only when all of it
has been written; on an exception nothing is left behind and an existing ``DIR`` is
untouched. CSV floats use fixed formats (:data:`SUMMARY_FLOAT_FORMAT`, and
``enginehealth.reports.timeseries.FLOAT_FORMAT``), so identical inputs give identical bytes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from enginehealth.errors import InputError
from enginehealth.fileio import staged_directory
from enginehealth.model.result import SimulationResult
from enginehealth.parallel import fork_call, fork_map
from enginehealth.reports import figures, tables
from enginehealth.reports.assessment import Assessment
from enginehealth.reports.timeseries import timeseries_csv

#: Float format of summary.csv and sectors.csv: the tables are already rounded (4 or 6
#: decimals), so fixed decimals lose nothing. timeseries.csv uses the format of
#: ``enginehealth.reports.timeseries`` (7 significant digits), the same as ``simulate``.
SUMMARY_FLOAT_FORMAT = "%.6f"


def _csv(frame: pd.DataFrame, path: Path, float_format: str) -> None:
    frame.to_csv(path, index=False, float_format=float_format, lineterminator="\n")


def write_report(out_dir: str | Path, assessment: Assessment,
                 results: Sequence[SimulationResult],
                 baselines: Mapping[str, SimulationResult], meta: Mapping[str, Any]) -> None:
    """Write the report of an assessment into ``out_dir``, atomically.

    Parameters
    ----------
    out_dir : path
        Output directory; created if missing, entries of the same name replaced, other
        entries kept.
    assessment : Assessment
        From :func:`~enginehealth.reports.assessment.assess_results` on ``results``.
    results : sequence of SimulationResult
        The assessed results (their time series and figures are written).
    baselines : mapping of str to SimulationResult
        Scenario name -> healthy baseline result, as given to ``assess_results``.
    meta : mapping
        Run information printed in the assumptions: ``version`` (str),
        ``package_versions`` (mapping name -> version), ``seeds`` (mapping scenario ->
        seed; the results' seeds by default), ``parameter_sources`` (list of dicts or a
        DataFrame); any other key is printed as ``- key: value``.

    Raises
    ------
    ConfigError
        ``out_dir`` is a file, or its parent is missing or not writable.
    InputError
        ``results`` do not match the assessment.
    """
    names = [r.scenario for r in results]
    if sorted(names) != sorted(assessment.scenarios):
        raise InputError(f"write_report: results {names} do not match the assessed scenarios "
                         f"{assessment.scenarios}")
    by_name = {r.scenario: r for r in results}
    with staged_directory(out_dir) as stage:
        for s in assessment.scenarios:
            (stage / s).mkdir()
        # The small text files and the first time series start in a process of their own
        # at once, while this one imports matplotlib for the figures (a core would idle
        # otherwise; the two take about as long); the other time series and the figures,
        # one task each and the slowest first, then run in forked workers that inherit
        # what the tasks read from _REPORT (so nothing large is pickled to them).
        first, others = assessment.scenarios[:2], assessment.scenarios[2:]
        finish = fork_call(_write_texts, stage, assessment, results, meta, first)
        try:
            _REPORT.update(stage=stage, assessment=assessment, by_name=by_name,
                           baselines=baselines,
                           limits=tables.zone_limits(assessment.settings.zone_table))
            figures.prepare()  # once here rather than in every worker
            tasks = [(s, TIMESERIES) for s in others]
            tasks += [(s, f) for f in figures.FIGURE_NAMES for s in assessment.scenarios]
            for _ in fork_map(_write_file, tasks):
                pass
        except BaseException:
            finish(check=False)
            raise
        finally:
            _REPORT.clear()
        finish()


#: What the tasks of the running :func:`write_report` read (set and cleared there).
_REPORT: dict[str, Any] = {}
TIMESERIES = "timeseries.csv"


def _write_file(task: tuple[str, str]) -> None:
    """One figure or time series of :func:`write_report` (in a worker process)."""
    s, name = task
    r = _REPORT
    if name == TIMESERIES:
        _write_timeseries(r["stage"] / s / name, r["by_name"][s])
        return
    base = r["baselines"][s]
    traces = r["assessment"].traces
    figures.write_figures(r["stage"] / s, r["by_name"][s], base, traces[s],
                          traces[base.scenario], r["limits"], views=[name])


def _write_timeseries(path: Path, result: SimulationResult) -> None:
    path.write_text(timeseries_csv(result), encoding="utf-8", newline="\n")


def _write_texts(stage: Path, assessment: Assessment, results: Sequence[SimulationResult],
                 meta: Mapping[str, Any], timeseries: Sequence[str] = ()) -> None:
    """summary.csv, fmea.md, each scenario's sectors.csv and report.md, and the
    timeseries.csv of the scenarios in ``timeseries``."""
    by_name = {r.scenario: r for r in results}
    _csv(assessment.summary, stage / "summary.csv", SUMMARY_FLOAT_FORMAT)
    (stage / "fmea.md").write_text(tables.fmea_markdown(assessment, results, meta),
                                   encoding="utf-8", newline="\n")
    for s in assessment.scenarios:
        _csv(assessment.sectors[s], stage / s / "sectors.csv", SUMMARY_FLOAT_FORMAT)
        (stage / s / "report.md").write_text(
            tables.scenario_markdown(assessment, by_name[s], meta, list(figures.FIGURE_NAMES)),
            encoding="utf-8", newline="\n")
    for s in timeseries:
        _write_timeseries(stage / s / TIMESERIES, by_name[s])
