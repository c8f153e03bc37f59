"""The ``report`` job (the main one): simulate scenarios, judge them, write the FMEA report."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from enginehealth.fileio import check_output_dir, read_manifest
from enginehealth.jobs.project import Project
from enginehealth.jobs.scoring import assess_results
from enginehealth.measurement.history import read_history
from enginehealth.model.result import SimulationResult
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import Scenario, resolve
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate_many
from enginehealth.reports.assessment import Assessment


@dataclass(frozen=True)
class ReportOutcome:
    """What :func:`report` judged and wrote.

    Attributes
    ----------
    assessment : Assessment
        The judgement, as the report's tables.
    results : list of SimulationResult
        The reported scenarios' simulations, in order.
    baselines : dict[str, SimulationResult]
        Scenario -> its healthy baseline's simulation.
    out : Path or None
        The report directory (None when nothing was written).
    removed : tuple of str
        Entries of ``out`` an earlier run wrote (its manifest listed them) that this
        report does not write, removed with the old output (e.g. the folder of a
        scenario no longer run); nothing the manifest did not list is ever removed.
    """

    assessment: Assessment
    results: list[SimulationResult]
    baselines: dict[str, SimulationResult]
    out: Path | None
    removed: tuple[str, ...] = field(default=())


def baseline_plan(scenarios: Sequence[Scenario], project: Project) -> list[Scenario]:
    """The healthy baselines ``scenarios`` need that are not among them: a named
    ``baseline``, or the healthy twin of a faulty scenario without one."""
    wanted = {s.name for s in scenarios}
    known = dict(project.scenarios)
    known.update({s.healthy_twin().name: s.healthy_twin() for s in scenarios
                  if not s.baseline and not s.healthy})
    return resolve(sorted({s.baseline_name for s in scenarios} - wanted), known)


def report(names: Sequence[str] = (), *, project: Project | None = None,
           out: str | Path | None = "enginehealth-report",
           settings: SimulationSettings | None = None, runtime: Runtime | None = None,
           jobs: int | None = None,
           progress: Callable[[SimulationResult], None] | None = None,
           on_scoring: Callable[[], None] | None = None,
           hours: float | None = None, history: str | Path | None = None,
           severity: bool = True) -> ReportOutcome:
    """Simulate the scenarios (every one when ``names`` is empty) and their healthy
    baselines, judge every component, and write the report to ``out`` (atomically;
    ``out=None`` writes nothing).

    Writes ``out/summary.csv``, ``out/fmea.md`` and per scenario ``out/<scenario>/`` with
    ``sectors.csv``, ``timeseries.csv``, ``report.md`` and the figures
    (:mod:`enginehealth.reports.writer`). ``progress`` is called with each simulation
    as it finishes, ``on_scoring`` once the simulations are done. ``hours`` (the engine's
    running hours [h]) and ``history`` (a maintenance-history CSV,
    :mod:`enginehealth.measurement.history`) replace the config's ``[engine]
    running_hours`` and feed the likelihood
    (:func:`~enginehealth.inference.risk.likelihood.assess_likelihood`).
    ``severity`` sizes
    each flagged fault in the model's terms (:mod:`enginehealth.calibration.severity`:
    the summary's ``fault_*`` columns; empty with ``severity=False``).

    Raises
    ------
    ConfigError
        Unknown scenario, a name given twice, a scenario that takes a parameter out of
        its range, an unusable ``out`` (all before the first simulation).
    InputError
        ``hours`` out of range or a bad history file (before the first simulation).
    SolverError
        CVODES failed (the message names the scenario).
    """
    from enginehealth.reports.writer import write_report

    project = project or Project.load()
    life = project.life.with_inputs(hours, read_history(history) if history else None)
    scenarios = project.select(names)
    if out is not None:  # fail before the long run
        check_output_dir(out, ["summary.csv", "fmea.md", *(s.name for s in scenarios)])
    extra = baseline_plan(scenarios, project)
    project.check(extra)
    crossings = None
    if out is not None:
        # report.md's crossings (15 linearisations for the five presets) in a process of
        # their own while the simulations, the severity libraries and the figures run:
        # those leave a core idle between their stages (measured: 1.5 of 2 cores busy).
        # The model is built first, so the child starts with it
        from enginehealth.jobs.modes import scenario_crossings
        from enginehealth.parallel import fork_call

        runtime = runtime if runtime is not None else Runtime()
        runtime.model()
        crossings = fork_call(functools.partial(scenario_crossings, runtime=runtime, jobs=1),
                              scenarios, project)
    try:
        assessment, kept, baselines = _judged(scenarios, extra, project, settings, runtime,
                                              jobs, progress, on_scoring, severity, life)
    except BaseException:
        if crossings is not None:
            crossings(check=False, stop=True)
        raise
    removed: tuple[str, ...] = ()
    if crossings is not None:  # out is given
        before = read_manifest(out) if Path(out).is_dir() else None
        meta = {**project.meta(scenarios), "crossings": crossings()}
        meta["scripted model inputs"] = scripted_text(scenarios)
        write_report(out, assessment, kept, baselines, meta)
        now = read_manifest(out) or {}
        removed = tuple(sorted(n for n in (before or {}) if n not in now
                               and not (Path(out) / n).exists()))
    return ReportOutcome(assessment, kept, baselines, Path(out) if out is not None else None,
                         removed)


def _judged(scenarios: Sequence[Scenario], extra: Sequence[Scenario], project: Project,
            settings: SimulationSettings | None, runtime: Runtime | None, jobs: int | None,
            progress: Callable[[SimulationResult], None] | None,
            on_scoring: Callable[[], None] | None, severity: bool, life: object
            ) -> tuple[Assessment, list[SimulationResult], dict[str, SimulationResult]]:
    """Simulate the scenarios and their baselines and judge them (:func:`report`)."""
    results = simulate_many(list(scenarios) + list(extra), project.params, settings, jobs,
                            progress, runtime)
    by_name = {r.scenario: r for r in results}
    baselines = {s.name: by_name[s.baseline_name] for s in scenarios}
    kept = [by_name[s.name] for s in scenarios]
    if on_scoring:
        on_scoring()
    if severity:
        from enginehealth.jobs.trend import assess_with_severity
        assessment = assess_with_severity(
            kept, baselines, project.inference, params=project.params, settings=settings,
            runtime=runtime, jobs=jobs, load={s.name: s.load for s in scenarios}, life=life)
    else:
        assessment = assess_results(kept, baselines, project.inference, life=life)
    return assessment, kept, baselines


def scripted_text(scenarios: Sequence[Scenario]) -> str:
    """The assumptions line on what stays scripted (``engine.scripted_excitations``)."""
    from enginehealth.model.engine import scripted_excitations

    parts = [f"{s.name}: " + "; ".join(found) for s in scenarios
             if (found := scripted_excitations(s.operating()))]
    return ("; ".join(parts) if parts else "none in these scenarios") + (
        " (everything else, the piston slap at thrust reversal, the journal knock and the "
        "gear rattle included, emerges from the contact physics)")


__all__ = ["ReportOutcome", "baseline_plan", "report", "scripted_text"]
