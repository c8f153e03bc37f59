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
        _csv(assessment.summary, stage / "summary.csv", SUMMARY_FLOAT_FORMAT)
        (stage / "fmea.md").write_text(tables.fmea_markdown(assessment, results, meta),
                                       encoding="utf-8", newline="\n")
        limits = tables.zone_limits(assessment.settings.zone_table)
        jobs = [(stage / s, by_name[s], baselines[s], assessment.traces[s],
                 assessment.traces[baselines[s].scenario], limits)
                for s in assessment.scenarios]
        for s in assessment.scenarios:
            (stage / s).mkdir()
            _csv(assessment.sectors[s], stage / s / "sectors.csv", SUMMARY_FLOAT_FORMAT)
        for s, names_png in zip(assessment.scenarios, _map_scenarios(jobs), strict=True):
            (stage / s / "report.md").write_text(
                tables.scenario_markdown(assessment, by_name[s], meta, names_png),
                encoding="utf-8", newline="\n")


def _scenario_files(job: tuple[Any, ...]) -> list[str]:
    """The heavy files of one scenario: timeseries.csv and the figures (in a worker)."""
    d, result, base, traces, base_traces, limits = job
    (d / "timeseries.csv").write_text(timeseries_csv(result), encoding="utf-8", newline="\n")
    return figures.write_figures(d, result, base, traces, base_traces, limits)


def _map_scenarios(jobs: list[tuple[Any, ...]]) -> list[list[str]]:
    """Run :func:`_scenario_files` for every scenario, across the cores when there are
    several (figures are most of a report's time); results in input order."""
    return list(fork_map(_scenario_files, jobs))
