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
from enginehealth.parallel import fork_map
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
        # Every file is one task, the slowest first, so that the cores stay evenly busy; the
        # tasks are small keys into _REPORT, which forked workers inherit (nothing large is
        # pickled to them).
        tasks: list[tuple[str, ...]] = [("figure", s, f) for f in figures.FIGURE_NAMES
                                        for s in assessment.scenarios]
        tasks += [("timeseries", s) for s in assessment.scenarios] + [("texts",)]
        _REPORT.update(stage=stage, assessment=assessment, results=results, by_name=by_name,
                       baselines=baselines, meta=meta,
                       limits=tables.zone_limits(assessment.settings.zone_table))
        try:
            figures.prepare()  # once here rather than in every worker
            for _ in fork_map(_write_task, tasks):
                pass
        finally:
            _REPORT.clear()


#: What the tasks of the running :func:`write_report` read (set and cleared there).
_REPORT: dict[str, Any] = {}


def _write_task(task: tuple[str, ...]) -> None:
    """Write the file(s) of one task of :func:`write_report` (in a worker process)."""
    kind, *keys = task
    r = _REPORT
    stage: Path = r["stage"]
    assessment: Assessment = r["assessment"]
    if kind == "figure":
        s, view = keys
        base = r["baselines"][s]
        figures.write_figures(stage / s, r["by_name"][s], base, assessment.traces[s],
                              assessment.traces[base.scenario], r["limits"], views=[view])
    elif kind == "timeseries":
        (s,) = keys
        (stage / s / "timeseries.csv").write_text(timeseries_csv(r["by_name"][s]),
                                                  encoding="utf-8", newline="\n")
    else:
        _write_texts(stage, assessment, r["results"], r["by_name"], r["meta"])


def _write_texts(stage: Path, assessment: Assessment, results: Sequence[SimulationResult],
                 by_name: Mapping[str, SimulationResult], meta: Mapping[str, Any]) -> None:
    """summary.csv, fmea.md and each scenario's sectors.csv and report.md."""
    _csv(assessment.summary, stage / "summary.csv", SUMMARY_FLOAT_FORMAT)
    (stage / "fmea.md").write_text(tables.fmea_markdown(assessment, results, meta),
                                   encoding="utf-8", newline="\n")
    for s in assessment.scenarios:
        _csv(assessment.sectors[s], stage / s / "sectors.csv", SUMMARY_FLOAT_FORMAT)
        (stage / s / "report.md").write_text(
            tables.scenario_markdown(assessment, by_name[s], meta, list(figures.FIGURE_NAMES)),
            encoding="utf-8", newline="\n")
