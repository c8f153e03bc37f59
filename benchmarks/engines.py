"""Section 7: engines that are not the model, judged against the nominal model, their
calibrated twin and an earlier record (issue 24).

``python -m benchmarks.engines [--engines N] [--quick] [--jobs J]``

Each engine is a TF85 whose parameters are drawn from their priors
(:data:`enginehealth.model.parameters.PRIORS`: every parameter with a prior, log-normal
or normal about its value, clipped to its allowed range; seeded per engine), with a
healthy level of combustion scatter, at a load drawn from 0.6-0.9. Its records pass a
logger chain (:func:`benchmarks.diagnosis.log_record`): a sample rate of 20, 25.6 or
51.2 kHz (one per engine), each sensor's own gain (its calibration, x/÷1.03 at one sd,
fixed per engine), white sensor noise of 2-8 % of each channel's RMS, ship background
(three non-synchronous tones and broadband noise), a speed drift of +-0.3 %, a random
start and a TDC pulse; 20 cycles each.

Per engine:

* **calibration**: two healthy records at the calibration speed ``rpm_c`` (1500, 1600
  or 1800 rpm) and at ``rpm_c + 400`` (:func:`enginehealth.jobs.calibrate.calibrate`,
  the load given as the true load +- 0.05, as a crew would read it);
* **judged**: a second healthy record at ``rpm_c`` (new seed), a healthy record 300 rpm
  below ``rpm_c``, and the five fault types of the detection benchmark
  (:data:`benchmarks.diagnosis.FAULTS`) at ``rpm_c`` at half and full preset size;
* **arms**, on the same records in one run: the nominal model (no config), the
  calibrated twin (``--config engine.toml``) and the earlier record (``--baseline``
  the calibration record at ``rpm_c``; it refuses the record 300 rpm away, counted
  apart).

Scores (as section 5): a healthy record is a false alarm when any part is flagged; a
faulty one is detected when any part is; the source is right when the faulted part is
the only part flagged as a source. Also reported: the calibration's wall time, its
misfit before and after, and how often the 95 % interval of a parameter it calls
identified holds the engine's true value.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import diagnosis as bd
from benchmarks.machine import Section, Table, private_compile_cache, run_section, say

TITLE = "7. Engines that are not the model: nominal model, calibrated twin, earlier record"

SEED = 20261225
#: Calibration speeds drawn from [rev/min]; the second record is this + SECOND_RPM_OFFSET.
CALIBRATION_RPMS = (1500.0, 1600.0, 1800.0)
SECOND_RPM_OFFSET = 400.0
#: The healthy record away from the calibration point: this many rpm below it.
AWAY_RPM_OFFSET = -300.0
LOGGER_RATES_HZ = (20_000.0, 25_600.0, 51_200.0)
SENSOR_GAIN_SD = 0.03
NOISE_RANGE = (0.02, 0.08)
DRIFT = 0.003
LOAD_RANGE = (0.6, 0.9)
LOAD_READING_ERROR = 0.05
CYCLES = 20
SEVERITIES = (0.5, 1.0)
ARMS = ("nominal model", "calibrated twin", "earlier record")

__all__ = ["ARMS", "Engine", "Outcome", "draw_engine", "healthy_record", "main", "run"]


@dataclass(frozen=True)
class Engine:
    """One engine of the benchmark: its true parameters and its installation."""

    index: int
    params: Any
    rpm: float
    load: float
    fs_hz: float
    sensor_gains: dict[str, float]
    noise: float
    seed: int


@dataclass
class Outcome:
    """One judged record in one arm."""

    engine: int
    record: str
    kind: str
    severity: float
    arm: str
    flagged: frozenset[str] = frozenset()
    sources: frozenset[str] = frozenset()
    refused: str = ""
    fault_component: str | None = None


def draw_engine(index: int, rng: np.random.Generator) -> Any:
    """An engine's parameters: every parameter with a prior drawn from it (clipped to its
    allowed range); drawn again if the set breaks a cross-parameter rule."""
    from enginehealth.errors import ConfigError
    from enginehealth.model.parameters import ParameterSet

    base = ParameterSet.default()
    for _ in range(20):
        table: dict[str, dict[str, float]] = {}
        for g, t in base.groups.items():
            for n, p in t.items():
                if p.prior.kind == "none":
                    continue
                z = rng.standard_normal()
                v = p.value * math.exp(p.prior.sd * z) if p.prior.kind == "lognormal" \
                    else p.value + p.prior.sd * z
                table.setdefault(g, {})[n] = min(max(v, p.lo), p.hi)
        try:
            return base.with_overrides(table, f"engine {index}")
        except ConfigError:
            continue
    raise RuntimeError(f"engine {index}: no valid parameter draw in 20 tries")


def _engine(index: int) -> Engine:
    from enginehealth import COMPONENTS

    rng = np.random.default_rng([SEED, index])
    params = draw_engine(index, rng)
    return Engine(index, params, float(rng.choice(CALIBRATION_RPMS)),
                  float(rng.uniform(*LOAD_RANGE)), float(rng.choice(LOGGER_RATES_HZ)),
                  {c: float(math.exp(SENSOR_GAIN_SD * rng.standard_normal()))
                   for c in COMPONENTS},
                  float(rng.uniform(*NOISE_RANGE)), int(rng.integers(2 ** 31)))


def healthy_record(engine: Engine, rpm: float, seed: int, path: Path, runtime: Any,
                   kind: str = "healthy", severity: float = 0.0) -> Path:
    """A record of ``engine`` at ``rpm`` (healthy, or fault ``kind`` of size
    ``severity``) through the logger chain, written as CSV to ``path``."""
    from enginehealth import COMPONENTS
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate

    rng = np.random.default_rng([engine.seed, seed])
    case = bd.Case(kind, severity, rpm, engine.load, seed=seed,
                   combustion_cov=float(rng.uniform(0.01, 0.03)),
                   combustion_timing_sd_deg=float(rng.uniform(0.2, 0.5)))
    cond = bd.Condition(cycles=CYCLES, start_fraction=float(rng.uniform()), pulse=True,
                        drift=float(rng.uniform(-DRIFT, DRIFT)), noise=engine.noise,
                        tones=True, seed=int(rng.integers(2 ** 31)))
    n = bd.simulated_cycles_needed(cond, case, engine.fs_hz)
    sim = simulate(case.scenario(), engine.params,
                   SimulationSettings(cycles=n, warmup_cycles=3), runtime)
    cols = bd.log_record(sim, case, replace(cond, noise=0.0), engine.fs_hz)
    for c in COMPONENTS:  # each sensor its own gain, then its own noise
        x = cols[f"{c}_accel_m_s2"] * engine.sensor_gains[c]
        cols[f"{c}_accel_m_s2"] = x + engine.noise * float(np.sqrt(np.mean(x * x))) * \
            rng.standard_normal(x.size)
    return bd.write_csv(path, cols)


def _judge(arm: str, engine: Engine, records: Sequence[tuple[str, str, float, Path]],
           runtime: Any, params: Any = None, **kw: Any) -> list[Outcome]:
    """Judge the records in one ``assess_records`` call (one at a time if the call
    refuses one, so that each refusal is counted), sharing the model baselines and the
    fault signatures of this arm's model between them, as a monitoring loop would."""
    from enginehealth.errors import InputError
    from enginehealth.inference.diagnosis.signatures import SignatureLibrary
    from enginehealth.jobs.assess import BaselineCache, assess_records

    load = kw.get("load")
    hooks = {"baseline_cache": BaselineCache(),
             "signatures": SignatureLibrary(params=params, runtime=runtime,
                                            load=0.75 if load is None else load)}

    def outcome(name: str, kind: str, severity: float, rows: Any) -> Outcome:
        fault = bd.FAULTS[kind]["component"] if kind in bd.FAULTS else None
        o = Outcome(engine.index, name, kind, severity, arm, fault_component=fault)
        o.flagged = frozenset(r.component for r in rows.itertuples() if bool(r.anomaly))
        o.sources = frozenset(r.component for r in rows.itertuples()
                              if bool(r.anomaly)
                              and not str(r.failure_mode).startswith("transmitted"))
        return o

    def judged(batch: Sequence[tuple[str, str, float, Path]]) -> list[Outcome]:
        assessed = assess_records([p for *_, p in batch], runtime=runtime, severity=False,
                                  params=params, **hooks, **kw)
        groups = dict(tuple(assessed.assessment.summary.groupby("scenario", sort=False)))
        out = []
        for n, k, s, p in batch:
            if Path(p).stem in groups:
                out.append(outcome(n, k, s, groups[Path(p).stem]))
            else:  # its baseline refused it (another speed): not judged
                fault = bd.FAULTS[k]["component"] if k in bd.FAULTS else None
                out.append(Outcome(engine.index, n, k, s, arm, fault_component=fault,
                                   refused=assessed.failed.get(Path(p).stem, "not judged")))
        return out

    try:
        return judged(records)
    except InputError:
        out = []
        for rec in records:
            try:
                out += judged([rec])
            except InputError as exc:
                fault = bd.FAULTS[rec[1]]["component"] if rec[1] in bd.FAULTS else None
                out.append(Outcome(engine.index, rec[0], rec[1], rec[2], arm,
                                   refused=str(exc), fault_component=fault))
        return out


@dataclass
class EngineRun:
    """One engine's calibration and outcomes."""

    engine: Engine
    outcomes: list[Outcome] = field(default_factory=list)
    calibrate_s: float = 0.0
    cost: tuple[float, float] = (0.0, 0.0)
    intervals: tuple[int, int] = (0, 0)
    fitted: int = 0
    error: str = ""


def run_engine(index: int, work: Path, runtime: Any) -> EngineRun:
    """Calibrate one engine and judge its records in every arm."""
    from enginehealth.jobs.calibrate import calibrate
    from enginehealth.jobs.project import Project

    engine = _engine(index)
    run = EngineRun(engine)
    d = work / f"engine{index}"
    d.mkdir(parents=True, exist_ok=True)
    rpm = engine.rpm
    load_read = float(np.clip(engine.load + np.random.default_rng([SEED, index, 1]).uniform(
        -LOAD_READING_ERROR, LOAD_READING_ERROR), 0.0, 1.0))
    cal = [healthy_record(engine, rpm, 1, d / f"cal-{rpm:g}.csv", runtime),
           healthy_record(engine, rpm + SECOND_RPM_OFFSET, 2,
                          d / f"cal-{rpm + SECOND_RPM_OFFSET:g}.csv", runtime)]
    start = time.perf_counter()
    try:
        outcome = calibrate(cal, out=d / "calibration", load=load_read, engine=f"e{index}",
                            date="2026-12-25", held_out=False, runtime=runtime)
    except Exception as exc:  # noqa: BLE001 - reported as the engine's result
        run.error = f"calibration failed: {type(exc).__name__}: {exc}"
        return run
    run.calibrate_s = time.perf_counter() - start
    r = outcome.result
    run.cost = (r.cost_before, r.cost_after)
    ident = [p for p in r.fitted() if p.identified]
    run.fitted = len(r.fitted())
    run.intervals = (sum(p.lo95 <= engine.params[p.name] <= p.hi95 for p in ident),
                     len(ident))
    judged = [("healthy-again", "healthy", 0.0,
               healthy_record(engine, rpm, 3, d / "healthy-again.csv", runtime)),
              ("healthy-away", "healthy", 0.0,
               healthy_record(engine, rpm + AWAY_RPM_OFFSET, 4, d / "healthy-away.csv",
                              runtime))]
    for k, kind in enumerate(bd.FAULTS):
        for s in SEVERITIES:
            name = f"{kind}-s{s:g}"
            judged.append((name, kind, s, healthy_record(engine, rpm, 10 + 2 * k + int(s == 1),
                                                         d / f"{name}.csv", runtime, kind, s)))
    project = Project.load(d / "calibration" / "engine.toml")
    run.outcomes += _judge(ARMS[0], engine, judged, runtime, load=load_read)
    run.outcomes += _judge(ARMS[1], engine, judged, runtime, project.measured_params,
                           load=load_read,
                           twin_spread=project.calibration.spread_at if project.calibration
                           else None)
    run.outcomes += _judge(ARMS[2], engine, judged, runtime, baseline=cal[0])
    return run


def _rate(hit: int, n: int) -> str:
    return f"{hit}/{n} ({100.0 * hit / n:.0f} %)" if n else "-"


def tables(runs: Sequence[EngineRun], section: Section) -> None:
    """Rates per arm, the calibration's own figures, and the targets."""
    outcomes = [o for r in runs for o in r.outcomes]
    rows = []
    stats: dict[str, dict[str, tuple[int, int]]] = {}
    for arm in ARMS:
        mine = [o for o in outcomes if o.arm == arm]

        def count(sel: list[Outcome], test: Any) -> tuple[int, int]:
            judged = [o for o in sel if not o.refused]
            return sum(bool(test(o)) for o in judged), len(judged)

        again = count([o for o in mine if o.record == "healthy-again"], lambda o: o.flagged)
        away = count([o for o in mine if o.record == "healthy-away"], lambda o: o.flagged)
        faulty = [o for o in mine if o.kind != "healthy"]
        full = count([o for o in faulty if o.severity == 1.0], lambda o: o.flagged)
        half = count([o for o in faulty if o.severity == 0.5], lambda o: o.flagged)
        detected = [o for o in faulty if o.flagged and not o.refused]
        source = (sum(o.sources == {o.fault_component} for o in detected), len(detected))
        refused = sum(bool(o.refused) for o in mine)
        stats[arm] = {"again": again, "away": away, "full": full, "half": half,
                      "source": source}
        rows.append([arm, _rate(*again), _rate(*away), _rate(*full), _rate(*half),
                     _rate(*source), refused])
    section.tables.append(Table(
        f"Judgements on {len(runs)} engines drawn from the priors",
        ["arm", "false alarms at the calibration speed", "false alarms 300 rpm away",
         "detected, preset size", "detected, half size", "source right", "refused"], rows))
    by_kind = []
    for kind in bd.FAULTS:
        cells = [kind]
        for arm in ARMS:
            sel = [o for o in outcomes if o.arm == arm and o.kind == kind and not o.refused]
            cells.append(_rate(sum(bool(o.flagged) for o in sel), len(sel)))
        by_kind.append(cells)
    section.tables.append(Table("Detection by fault type (both sizes)",
                                ["fault", *ARMS], by_kind))
    cal_rows = [[r.engine.index, f"{r.engine.rpm:g}", f"{r.engine.load:.2f}",
                 f"{r.engine.fs_hz:g}", f"{r.calibrate_s:.0f}",
                 f"{r.cost[0]:.0f} -> {r.cost[1]:.1f}", r.fitted,
                 f"{r.intervals[0]}/{r.intervals[1]}", r.error or "ok"] for r in runs]
    section.tables.append(Table("Calibrations", [
        "engine", "rpm", "load", "logger Hz", "calibrate s", "misfit", "fitted",
        "identified holding the truth", "status"], cal_rows))
    cal = stats["calibrated twin"]
    held = (sum(r.intervals[0] for r in runs), sum(r.intervals[1] for r in runs))
    walls = [r.calibrate_s for r in runs if not r.error]

    def frac(t: tuple[int, int]) -> float:
        return t[0] / t[1] if t[1] else math.nan

    section.target("calibrated: false alarms at the calibration point <= 2 %",
                   _rate(*cal["again"]), frac(cal["again"]) <= 0.02)
    section.target("calibrated: false alarms 300+ rpm away <= 5 %", _rate(*cal["away"]),
                   frac(cal["away"]) <= 0.05)
    section.target("calibrated: detection at the preset size >= 95 %", _rate(*cal["full"]),
                   frac(cal["full"]) >= 0.95)
    section.target("calibrated: detection at half size >= 80 %", _rate(*cal["half"]),
                   frac(cal["half"]) >= 0.80)
    section.target("calibrated: source right >= 90 %", _rate(*cal["source"]),
                   frac(cal["source"]) >= 0.90)
    section.target("95 % intervals of identified parameters hold the truth >= 90 %",
                   _rate(*held), frac(held) >= 0.90)
    section.target("calibrate on two 20-cycle records within 60 s (median)",
                   f"{np.median(walls):.0f} s" if walls else "-",
                   bool(walls) and float(np.median(walls)) <= 60.0)
    section.notes.append("the fault-size interval target is not measured here (assess "
                         "runs with --no-severity to keep the section within an hour)")


def run(quick: bool = False, engines: int | None = None, jobs: int = 1,
        keep: str | None = None, first: int = 0) -> Section:
    """The section: engines ``first`` .. ``engines - 1`` (20; 2 with ``quick``), ``jobs``
    at a time; ``keep``: a folder that receives each engine's result as it is done (the
    engines are seeded one by one: a run of 10-19 completes one of 0-9)."""
    n = engines if engines is not None else (2 if quick else 20)

    def body(section: Section) -> None:
        work = Path(tempfile.mkdtemp(prefix="bench_engines_"))
        items = [(i, str(work), keep) for i in range(first, n)]
        try:
            with private_compile_cache():
                if jobs > 1:
                    from concurrent.futures import ProcessPoolExecutor

                    with ProcessPoolExecutor(jobs) as pool:
                        runs = list(pool.map(_run_one, items))
                else:
                    runs = [_run_one(item) for item in items]
            tables(runs, section)
        finally:
            shutil.rmtree(work, ignore_errors=True)

    return run_section(TITLE, body)


def from_kept(keep: str) -> Section:
    """The section's tables from the engine results a run kept so far."""
    import pickle

    runs = [pickle.loads(p.read_bytes()) for p in sorted(
        Path(keep).glob("engine*.pickle"), key=lambda p: int(p.stem[6:]))]
    return run_section(TITLE, lambda section: tables(runs, section))


def _run_one(item: tuple[int, str, str | None]) -> EngineRun:
    import pickle

    from enginehealth.model.runtime import Runtime

    index, work, keep = item
    say(f"engine {index}")
    try:
        run = run_engine(index, Path(work), Runtime())
    except Exception as exc:  # noqa: BLE001 - one engine's failure is its result
        run = EngineRun(_engine(index))
        run.error = f"{type(exc).__name__}: {exc}"
    if keep:  # each engine's result as it comes: a long run can be read before its end
        Path(keep).mkdir(parents=True, exist_ok=True)
        (Path(keep) / f"engine{index}.pickle").write_bytes(pickle.dumps(run))
    say(f"engine {index} done")
    return run


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m benchmarks.engines``."""
    ap = argparse.ArgumentParser(description=TITLE)
    ap.add_argument("--quick", action="store_true", help="2 engines")
    ap.add_argument("--engines", type=int, default=None, help="engines (20)")
    ap.add_argument("--jobs", type=int, default=1, help="engines in parallel processes")
    ap.add_argument("--keep", metavar="DIR", default=None,
                    help="write each engine's result to DIR as it is done")
    ap.add_argument("--first", type=int, default=0, help="first engine (0)")
    ap.add_argument("--from-kept", metavar="DIR", default=None,
                    help="only print the tables of the results kept in DIR so far")
    args = ap.parse_args(argv)
    if args.from_kept:
        print(from_kept(args.from_kept).to_markdown())
        return
    print(run(args.quick, args.engines, args.jobs, args.keep, args.first).to_markdown())


if __name__ == "__main__":
    main()
