"""The ``simulate`` job: run scenarios and write their time series."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from enginehealth.fileio import check_output_dir
from enginehealth.jobs.project import Project
from enginehealth.model.result import SimulationResult
from enginehealth.model.runtime import Runtime
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate_many


@dataclass(frozen=True)
class SimulateOutcome:
    """What :func:`simulate_scenarios` made: the results and the files written."""

    results: list[SimulationResult]
    paths: list[Path]


def simulate_scenarios(names: Sequence[str] = (), *, project: Project | None = None,
                       out: str | Path = "enginehealth-out",
                       settings: SimulationSettings | None = None,
                       runtime: Runtime | None = None, jobs: int | None = None,
                       progress: Callable[[SimulationResult], None] | None = None
                       ) -> SimulateOutcome:
    """Simulate scenarios (every one when ``names`` is empty) and write
    ``out/<scenario>/timeseries.csv`` for each, atomically.

    Raises
    ------
    ConfigError
        Unknown scenario, a name given twice, a scenario that takes a parameter out of
        its range, an unusable ``out`` (all before the first simulation).
    SolverError
        CVODES failed (the message names the scenario).
    """
    from enginehealth.reports.timeseries import write_simulations

    project = project or Project.load()
    scenarios = project.select(names)
    check_output_dir(out, [s.name for s in scenarios])  # fail before the long run
    results = simulate_many(scenarios, project.params, settings, jobs, progress, runtime)
    return SimulateOutcome(results, write_simulations(out, results))


__all__ = ["SimulateOutcome", "simulate_scenarios"]
