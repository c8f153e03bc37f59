"""Write a report directory atomically: every file appears, or none does.

Layout (a contract with downstream scripts and the golden regression)::

    DIR/summary.csv               one row per scenario and component (assessment.SUMMARY_COLUMNS)
    DIR/fmea.md                   FMEA report: findings, worksheet, scenarios, appendix
    DIR/<scenario>/sectors.csv    assessment.sector_columns(): sector, start_deg, end_deg, per
                                  component <c>_vrms_mm_s, <c>_baseline_vrms_mm_s, <c>_ratio
    DIR/<scenario>/performance.csv torques, power, efficiency, peak pressure (reports.performance)
    DIR/<scenario>/timeseries.csv SimulationResult.to_frame()
    DIR/<scenario>/report.md      the scenario's report
    DIR/<scenario>/*.png          vibration.png, sectors.png, orders.png, zones.png
                                  (and trend.png for a measured record)

Everything is written into a staging directory beside ``DIR``
(:func:`enginehealth.fileio.staged_directory`) and moved into place only when all of it
has been written; on an exception nothing is left behind and an existing ``DIR`` is
untouched. CSV floats use fixed formats (:data:`SUMMARY_FLOAT_FORMAT`, and
``enginehealth.reports.timeseries.FLOAT_FORMAT``), so identical inputs give identical bytes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from enginehealth.errors import InputError
from enginehealth.fileio import staged_directory
from enginehealth.model.result import SimulationResult
from enginehealth.parallel import fork_call, fork_map
from enginehealth.reports import figures, tables
from enginehealth.reports.assessment import Assessment
from enginehealth.reports.performance import write_performance
from enginehealth.reports.timeseries import timeseries_csv

#: Floats of summary.csv and sectors.csv: :func:`enginehealth.reports.tables.csv_number`
#: (at most ``tables.CSV_DECIMALS`` = 6 decimals, trailing zeros dropped: ``2200.0``,
#: ``1.516723``); the tables are already rounded (4 or 6 decimals), so this loses nothing.
#: timeseries.csv uses the format of ``enginehealth.reports.timeseries`` (7 significant
#: digits), the same as ``simulate``.
SUMMARY_FLOAT_FORMAT = tables.csv_number


def _csv(frame: pd.DataFrame, path: Path) -> None:
    path.write_text(tables.csv_text(frame), encoding="utf-8", newline="\n")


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
        # otherwise; the two take about as long); the other scenarios' time series and
        # figures, one task per scenario with everything it draws passed to it, then run
        # in worker processes.
        first, others = assessment.scenarios[:2], assessment.scenarios[2:]
        finish = fork_call(_write_texts, stage, assessment, results, meta, first)
        try:
            figures.prepare()  # imported once here rather than in every worker
            tasks = []
            for s in assessment.scenarios:
                base = baselines[s]
                data = figure_data(assessment, by_name[s], base, meta)
                tasks.append(_ScenarioFiles(directory=stage / s, data=data,
                                            timeseries=s in others))
            for _ in fork_map(_write_scenario_files, tasks):
                pass
        except BaseException:
            finish(check=False)
            raise
        finish()


TIMESERIES = "timeseries.csv"


def figure_data(assessment: Assessment, result: SimulationResult, baseline: SimulationResult,
                meta: Mapping[str, Any]) -> figures.FigureData:
    """What one scenario's (or record's) figures show, from its assessment.

    Parameters
    ----------
    assessment : Assessment
        Holds the judgements, thresholds, zone table and level traces.
    result, baseline : SimulationResult
        The scenario (or a record's report view) and its healthy baseline.
    meta : mapping
        Run information; ``meta["parameters"]`` (rows of name and value) gives the valve
        timing, the model's defaults otherwise.
    """
    from enginehealth.inference.risk.zones import get_zone_table

    table = get_zone_table(assessment.settings.zone_table)
    s = result.scenario
    return figures.FigureData(
        result=result, baseline=baseline,
        verdicts={c: figures.ComponentVerdict.of(j)
                  for c, j in assessment.judgements.get(s, {}).items()},
        thresholds=assessment.thresholds,
        zone_limits_mm_s=tables.zone_limits(table), zone_top_mm_s=table.next_grade_mm_s,
        trace=assessment.traces.get(s), baseline_trace=assessment.traces.get(baseline.scenario),
        valves=figures.ValveEvents.from_rows(meta.get("parameters")),
        record=_is_record(result))


@dataclass(frozen=True)
class _ScenarioFiles:
    """One scenario's figures (and time series) to write, with all they show."""

    directory: Path
    data: figures.FigureData
    timeseries: bool


def _is_record(result: SimulationResult) -> bool:
    """The report view of a measured record (``assess``), not a simulation."""
    return bool(result.info.get("record", False))


def _write_scenario_files(task: _ScenarioFiles) -> None:
    """The figures and, if asked, the time series of one scenario (in a worker)."""
    if task.timeseries:
        _write_timeseries(task.directory / TIMESERIES, task.data.result)
    figures.write_figures(task.directory, task.data)


def _write_timeseries(path: Path, result: SimulationResult) -> None:
    path.write_text(timeseries_csv(result), encoding="utf-8", newline="\n")


def _write_texts(stage: Path, assessment: Assessment, results: Sequence[SimulationResult],
                 meta: Mapping[str, Any], timeseries: Sequence[str] = ()) -> None:
    """summary.csv, fmea.md, each scenario's sectors.csv and report.md, and the
    timeseries.csv of the scenarios in ``timeseries``."""
    by_name = {r.scenario: r for r in results}
    _csv(assessment.summary, stage / "summary.csv")
    (stage / "fmea.md").write_text(tables.fmea_markdown(assessment, results, meta),
                                   encoding="utf-8", newline="\n")
    for s in assessment.scenarios:
        _csv(assessment.sectors[s], stage / s / "sectors.csv")
        write_performance(stage / s, by_name[s])  # performance.csv
        (stage / s / "report.md").write_text(
            tables.scenario_markdown(assessment, by_name[s], meta, list(
                figures.RECORD_FIGURES if _is_record(by_name[s]) else figures.SCENARIO_FIGURES)),
            encoding="utf-8", newline="\n")
    for s in timeseries:
        _write_timeseries(stage / s / TIMESERIES, by_name[s])
