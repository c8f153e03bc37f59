"""The ``sweep`` job: speed x load x fault factors, one summary row per run, streamed.

Every combination of the grid's values is one run. The grid is streamed: runs are
generated lazily, in chunks of at most :data:`CHUNK_RUNS`; the healthy engine at each
(speed, load) of a chunk is simulated first, then each run of the chunk is simulated,
judged against it by the same diagnosis as ``report`` and ``assess``
(:func:`enginehealth.inference.diagnosis.pipeline.diagnose`) and reduced to one row in the worker,
so memory does not grow with the number of runs. A healthy run *is* its grid point's
baseline simulation (same parameters, same bits) and is not simulated again. Rows are
written as they arrive to a temporary file that is renamed into place at the end (nothing
half written on failure).

A grid of more than :data:`MAX_SWEEP_RUNS` runs (100,000: about 3 hours on two cores at
0.2 s per run) is refused before anything is simulated unless a larger ``max_runs``
(``--max-runs``) is given; one axis holds at most ``max_runs`` values.

The grid's axes are the scenario fields marked as sweep axes
(:func:`enginehealth.model.scenarios.sweep_fields`): a new fault factor there is a new
axis here and a new ``--<name>`` option of ``enginehealth sweep``.
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from enginehealth import COMPONENTS
from enginehealth.batching import stream_batches
from enginehealth.errors import ConfigError
from enginehealth.fileio import atomic_file, check_output_file
from enginehealth.inference.diagnosis.judgement import Judgement
from enginehealth.inference.diagnosis.pipeline import diagnose
from enginehealth.jobs.project import Project
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import (
    ADDED_PARAMETERS,
    SCALED_PARAMETERS,
    Scenario,
    sweep_fields,
    sweep_option,
)
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate
from enginehealth.parallel import map_with_runtime, session
from enginehealth.signals.record import VibrationRecord

#: The grid's axes, in the order of the CSV columns and of the grid's nesting.
AXES: tuple[str, ...] = tuple(f.name for f in sweep_fields())
#: Largest grid run without an explicit ``max_runs`` (``--max-runs``).
MAX_SWEEP_RUNS = 100_000
#: Runs generated, and baselines held, at a time.
CHUNK_RUNS = 4096


def option_name(axis: str) -> str:
    """The command-line option of a sweep axis: ``piston_damping_factor`` ->
    ``--piston-damping`` (:func:`~enginehealth.model.scenarios.sweep_option`)."""
    return sweep_option(axis)


class SweepSpec:
    """The grid of a sweep: the values of each axis (:data:`AXES`).

    Parameters
    ----------
    **values : tuple of float
        Axis name -> its values, e.g. ``SweepSpec(rpm=(1000.0, 1600.0),
        piston_damping_factor=(0.3, 1.0))``; an axis not given keeps the scenario field's
        default (the healthy value for a fault factor). ``rpm`` is required.

    Raises
    ------
    ConfigError
        An unknown axis, an axis without values, or a value outside its field's range.
    """

    def __init__(self, **values: tuple[float, ...]) -> None:
        self.values: dict[str, tuple[float, ...]] = {k: tuple(v) for k, v in values.items()}
        unknown = sorted(set(self.values) - set(AXES))
        if unknown:
            raise ConfigError(f"sweep: unknown axis {', '.join(unknown)}; axes: "
                              f"{', '.join(AXES)}")
        if "rpm" not in self.values:
            raise ConfigError("sweep: give the speeds (--rpm)")
        for f in sweep_fields():
            values = self.values.get(f.name)
            if values is None:
                continue
            if not values:
                raise ConfigError(f"sweep {option_name(f.name)}: give at least one value")
            lo, hi = f.metadata["range"]
            for v in values:
                if not lo <= v <= hi:
                    raise ConfigError(f"sweep {option_name(f.name)}: value {v:g} is outside "
                                      f"the allowed range [{lo:g}, {hi:g}]")

    def axis(self, name: str) -> tuple[float, ...]:
        """The values of one axis (its field's default when not given)."""
        if name in self.values:
            return tuple(self.values[name])
        return (next(f.default for f in sweep_fields() if f.name == name),)

    def size(self) -> int:
        """Number of runs."""
        n = 1
        for a in AXES:
            n *= len(self.axis(a))
        return n

    def scenarios(self) -> Iterator[Scenario]:
        """One scenario per grid point, in a fixed order (rpm slowest-varying), lazily."""
        grid = itertools.product(*(self.axis(a) for a in AXES))
        for i, combo in enumerate(grid):
            yield Scenario(name=f"run-{i + 1:04d}", description="sweep run",
                           **dict(zip(AXES, combo, strict=True)))

    def baselines(self) -> list[Scenario]:
        """The healthy engine at each (speed, load) of the grid, simulated first."""
        keys = sorted({(rpm, load) for rpm in self.axis("rpm") for load in self.axis("load")})
        return [Scenario(f"healthy-{rpm:g}rpm-{load:g}", "healthy baseline", rpm=rpm,
                         load=load) for rpm, load in keys]


def parse_values(text: str, option: str,
                 max_count: int = MAX_SWEEP_RUNS) -> tuple[float, ...]:
    """``"1000:2200:7"`` (start:stop:count, evenly spaced) or ``"0.3,0.6,1"``.

    Raises
    ------
    ConfigError
        Neither form, a value that is not a finite number, or more than ``max_count``
        values.
    """
    try:
        if ":" in text:
            start, stop, count = text.split(":")
            n = int(count)
            if n < 1:
                raise ValueError
            a, b = float(start), float(stop)
            if n > max_count:
                raise ConfigError(f"{option} {text!r}: {n} values, more than the {max_count} "
                                  "one axis may hold (--max-runs raises the limit)")
            values = tuple(a + (b - a) * k / (n - 1) for k in range(n)) if n > 1 else (a,)
        else:
            if text.count(",") >= max_count:
                raise ConfigError(f"{option}: more than the {max_count} values one axis may "
                                  "hold (--max-runs raises the limit)")
            values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ConfigError(f"{option} {text!r}: expected START:STOP:COUNT or a comma list of "
                          "numbers") from None
    bad = [v for v in values if not math.isfinite(v)]
    if bad:
        raise ConfigError(f"{option} {text!r}: {bad[0]!r} is not a finite number")
    return values


def check_size(spec: SweepSpec, max_runs: int = MAX_SWEEP_RUNS) -> int:
    """The number of runs of ``spec``; refuse a grid of more than ``max_runs``.

    Raises
    ------
    ConfigError
        The grid is larger than ``max_runs`` (the message gives its size, the axes'
        lengths and the option that raises the limit).
    """
    n = spec.size()
    if n > max_runs:
        dims = " x ".join(f"{len(spec.axis(a))} {option_name(a)}" for a in AXES
                          if len(spec.axis(a)) > 1)
        raise ConfigError(f"sweep: the grid has {n:,} runs ({dims}), more than the limit of "
                          f"{max_runs:,}; give fewer values, or --max-runs {n} to run it "
                          "anyway")
    return n


HEADER: tuple[str, ...] = (
    ("run",) + AXES
    + tuple(f"{c}_{q}" for c in COMPONENTS
            for q in ("vrms_mm_s", "zone", "impact", "risk_level", "deviation_ratio"))
    + ("worst_component", "worst_risk_level", "flagged")
)


@dataclass(frozen=True)
class _Run:
    """What a worker needs for one run: the scenario, its baseline, the settings."""

    scenario: Scenario
    baseline: VibrationRecord
    params: ParameterSet | None
    settings: SimulationSettings
    inference: Any


def check_parameters(spec: SweepSpec, project: Project) -> None:
    """Refuse, before any simulation, a grid value that takes an engine parameter out of
    its range with ``project``'s parameters (:meth:`Project.check
    <enginehealth.jobs.project.Project.check>` for every run, without generating the
    grid): each scaled parameter is its base value times one axis, so the axes' extremes
    decide. Here, not on the project, because it is about the sweep's grid and options.

    Raises
    ------
    ConfigError
        Naming the option, its value, the parameter and its range (and the config file).
    """
    rpm = spec.axis("rpm")[0]
    where = "" if project.source == "defaults" else f" (parameters of {project.source})"
    for axis in dict.fromkeys([f for _, _, f in SCALED_PARAMETERS]
                              + [f for _, _, f, _ in ADDED_PARAMETERS]):
        for value in sorted({min(spec.axis(axis)), max(spec.axis(axis))}):
            try:
                Scenario("sweep", "sweep run", rpm=rpm, **{axis: value}).parameters(
                    project.params)
            except ConfigError as exc:
                why = str(exc).split(": ", 1)[-1]
                raise ConfigError(f"sweep {option_name(axis)} {value:g}: {why}{where}") from None


def _baseline_task(runtime: Runtime, item: tuple[Scenario, ParameterSet | None,
                                                 SimulationSettings]) -> VibrationRecord:
    scenario, params, settings = item
    return simulate(scenario, params, settings, runtime).record


def _run_task(runtime: Runtime, run: _Run) -> list[Any]:
    """Simulate one run, judge it against its baseline, reduce it to its CSV row."""
    s = run.scenario
    if s.healthy:  # the same parameters as the baseline: the same simulation
        record = VibrationRecord(s.name, run.baseline.rpm, run.baseline.fs_hz,
                                 run.baseline.crank_deg, run.baseline.velocity_mm_s,
                                 run.baseline.periodic, run.baseline.provenance)
    else:
        record = simulate(s, run.params, run.settings, runtime).record
    diagnosis = diagnose([record], {s.name: run.baseline}, run.inference)
    return row(s, diagnosis.of(s.name))


def row(scenario: Scenario, judged: dict[str, Judgement]) -> list[Any]:
    """The CSV row of one run (columns :data:`HEADER`)."""
    out: list[Any] = [scenario.name] + [getattr(scenario, a) for a in AXES]
    for c in COMPONENTS:
        j = judged[c]
        out += [f"{j.vrms_mm_s:.6f}", j.zone, f"{j.impact:.4f}", j.risk_level,
                f"{j.anomaly.deviation_ratio:.4f}"]
    worst = max(COMPONENTS, key=lambda c: (judged[c].risk_level, judged[c].vrms_mm_s))
    flagged = [c for c in COMPONENTS if judged[c].anomaly.flag]
    out += [worst, judged[worst].risk_level, ";".join(flagged)]
    return out


def sweep(spec: SweepSpec, out: str | Path = "sweep.csv", *, project: Project | None = None,
          settings: SimulationSettings | None = None, runtime: Runtime | None = None,
          jobs: int | None = None, progress: Callable[[int], None] | None = None,
          max_runs: int = MAX_SWEEP_RUNS, scheduler: Any = None) -> int:
    """Run the grid, write ``out`` (one row per run, :data:`HEADER` columns); return the
    number of runs.

    ``scheduler`` (``"local"``, a Dask scheduler address or a ``distributed.Client``)
    runs the same tasks on a Dask cluster instead of ``jobs`` local processes
    (:func:`enginehealth.parallel.session`); the file is the same, byte for byte.

    ``progress`` is called with the number of runs finished so far. Everything is
    checked before the first simulation: the grid's size against ``max_runs``, ``out``,
    and the engine parameters every grid value makes
    (:func:`check_parameters`).

    Raises
    ------
    ConfigError
        The grid has more than ``max_runs`` runs; ``out`` is a directory or its
        directory does not exist; a grid value makes a parameter leave its range; the
        scheduler cannot be used (dask missing, unreachable).
    SolverError
        CVODES failed in a run (the message names it).
    """
    project = project or Project.load()
    settings = settings or SimulationSettings()
    check_size(spec, max_runs)
    out_csv = check_output_file(out)  # before any simulation
    check_parameters(spec, project)
    runtime = (runtime if runtime is not None else Runtime()).prepare(settings)
    params, inference = project.params, project.inference
    done = 0
    with session(scheduler) as client, atomic_file(out_csv) as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(HEADER)
        known: dict[tuple[float, float], VibrationRecord] = {}
        for chunk in stream_batches(spec.scenarios(), CHUNK_RUNS):
            keys = list(dict.fromkeys((s.rpm, s.load) for s in chunk))
            known = {k: known[k] for k in keys if k in known}  # hold only this chunk's
            missing = [Scenario(f"healthy-{rpm:g}rpm-{load:g}", "healthy baseline", rpm=rpm,
                                load=load) for rpm, load in keys if (rpm, load) not in known]
            items = [(s, params, settings) for s in missing]
            for s, rec in zip(missing, map_with_runtime(_baseline_task, items, runtime, jobs,
                                                           scheduler=client),
                              strict=True):
                known[(s.rpm, s.load)] = rec
            runs = (_Run(s, known[(s.rpm, s.load)], params, settings, inference)
                    for s in chunk)
            for values in map_with_runtime(_run_task, runs, runtime, jobs, total=len(chunk),
                                           scheduler=client):
                writer.writerow(values)
                fh.flush()
                done += 1
                if progress:
                    progress(done)
    return done


__all__ = ["AXES", "CHUNK_RUNS", "HEADER", "MAX_SWEEP_RUNS", "SweepSpec", "check_parameters",
           "check_size", "option_name", "parse_values", "row", "sweep"]
