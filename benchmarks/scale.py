"""Section 4: a parameter sweep at N = 1, 10, 100 runs, serial against parallel.

The sweep is speed x piston damping factor (N = 1: 1600 rpm healthy; N = 10: 5 speeds
x 2 factors; N = 100: 10 speeds x 10 factors; speeds 1000-2200 rpm, factors 0.3-1.0),
with short :class:`SimulationSettings` (``cycles=2, warmup_cycles=1``, 2400 samples per
cycle) so that N = 100 fits the budget; the settings are printed with the table.

Four ways to run it, each configuration in a fresh child process (``python -m
benchmarks.scale --child ...``) so that its memory (``VmRSS``/``VmHWM`` of the child,
``ru_maxrss`` of its pool workers) is its own:

* ``simulate_many(..., jobs=1)`` and ``jobs=2``: the project's API, which returns every
  :class:`SimulationResult` (all kept in memory); summary rows are written afterwards;
* streamed, ``jobs=1`` / ``jobs=2``: one ``simulate()`` per scenario (in a 2-worker fork
  pool for jobs=2, the workers returning only the summary row), each summary row
  written to a CSV as it arrives and the result dropped.

The children run alternating (configurations rotate within each repetition). Timing is
inside the child (after imports and the model build), per run = wall / N. Every child
loads the compiled model from one private cache, filled by an untimed child first; both
modes build (load) the integrator and the output map in the parent before forking
(``Runtime.prepare``), inside the timed window.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.machine import (
    Section,
    Table,
    fmt_s,
    median,
    private_compile_cache,
    run_section,
    say,
)

TITLE = "4. Scale: sweep over speed x piston damping, serial vs parallel"
SPEEDUP_TARGET = 1.6
LINEAR_TOLERANCE = 0.25   # per-run time at the largest N within 25 % of the middle N
MEMORY_BOUND_MB = 5.0     # streamed peak RSS grows < 5 MB from the smallest to largest N
ROOT = Path(__file__).resolve().parent.parent
MODES = ("simulate_many", "streamed")


@dataclass(frozen=True)
class Config:
    """Sweep sizes and settings of one run."""

    sizes: tuple[int, ...]
    reps: dict[int, int]
    settings: dict[str, int]
    jobs: int = 2


FULL = Config(sizes=(1, 10, 100), reps={1: 2, 10: 2, 100: 2},
              settings={"cycles": 2, "warmup_cycles": 1, "samples_per_cycle": 2400})
QUICK = Config(sizes=(1, 4), reps={1: 1, 4: 1},
               settings={"cycles": 1, "warmup_cycles": 0, "samples_per_cycle": 360})


def sweep(n: int) -> list[Any]:
    """``n`` scenarios over speed x piston damping factor (see the module docstring)."""
    from enginehealth.model.scenarios import Scenario

    grids = {1: ([1600.0], [1.0]), 4: ([1200.0, 2000.0], [1.0, 0.3]),
             10: (list(np.linspace(1000.0, 2200.0, 5)), [1.0, 0.3]),
             100: (list(np.linspace(1000.0, 2200.0, 10)), list(np.linspace(0.3, 1.0, 10)))}
    if n not in grids:
        raise ValueError(f"sweep size {n} not defined; choose one of {sorted(grids)}")
    speeds, factors = grids[n]
    return [Scenario(f"sweep-{rpm:.0f}rpm-d{f:.2f}", "benchmark sweep", rpm=float(rpm),
                     piston_damping_factor=float(f))
            for rpm in speeds for f in factors]


SUMMARY_FIELDS = ("scenario", "rpm", "piston_damping_factor", "steps", "wall_s",
                  "piston_rms_mm_s", "crankshaft_rms_mm_s", "camshaft_rms_mm_s",
                  "timing_gear_rms_mm_s", "valve_train_rms_mm_s")


def summary_row(scenario: Any, result: Any) -> dict[str, Any]:
    """The one row a sweep keeps per run."""
    row: dict[str, Any] = {"scenario": scenario.name, "rpm": scenario.rpm,
                           "piston_damping_factor": scenario.piston_damping_factor,
                           "steps": result.info.get("steps"),
                           "wall_s": result.info.get("wall_s")}
    for comp, v in result.velocity_mm_s.items():
        row[f"{comp}_rms_mm_s"] = float(np.sqrt(np.mean(np.square(v))))
    return row


def _summary_worker(runtime: Any, args: tuple[Any, Any]) -> dict[str, Any]:
    from enginehealth.model.simulate import simulate

    scenario, settings = args
    return summary_row(scenario, simulate(scenario, settings=settings, runtime=runtime))


def _status_mb(field: str) -> float:
    """``VmRSS`` / ``VmHWM`` of this process [MB] from /proc (NaN where missing)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _cpu_s() -> float:
    """User + system CPU seconds of this process and its reaped children."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        ru = resource.getrusage(who)
        total += ru.ru_utime + ru.ru_stime
    return total


def _reset_peak() -> bool:
    """Reset this process's peak RSS (``VmHWM``) to its current RSS (Linux >= 4.0).

    Needed because ``ru_maxrss`` survives ``exec``: a child started by a large parent
    reports the parent's size. Workers forked afterwards inherit the reset value."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _result_bytes(result: Any) -> int:
    total = 0
    for value in vars(result).values():
        if isinstance(value, np.ndarray):
            total += value.nbytes
        elif isinstance(value, dict):
            total += sum(v.nbytes for v in value.values() if isinstance(v, np.ndarray))
    return total


# --------------------------------------------------------------------------------------
# the child: one configuration
# --------------------------------------------------------------------------------------
def child(n: int, jobs: int, mode: str, settings_kw: dict[str, int]) -> dict[str, Any]:
    """Run one configuration and return its measurements (called in a fresh process)."""
    from enginehealth.model.runtime import Runtime
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate_many
    from enginehealth.parallel import map_with_runtime

    settings = SimulationSettings(**settings_kw)
    runtime = Runtime().prepare(settings)  # the compile cache is warm before timing
    scenarios = sweep(n)
    out_dir = tempfile.mkdtemp(prefix="bench_sweep_")
    path = os.path.join(out_dir, "summary.csv")
    retained = 0
    base = _status_mb("VmRSS")
    reset = _reset_peak()
    cpu0 = _cpu_s()
    start = time.perf_counter()
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=SUMMARY_FIELDS)
        writer.writeheader()
        if mode == "simulate_many":
            results = simulate_many(scenarios, settings=settings, jobs=jobs, runtime=runtime)
            for s, r in zip(scenarios, results, strict=True):
                writer.writerow(summary_row(s, r))
            retained = sum(_result_bytes(r) for r in results)
        else:  # streamed: one row per run, nothing kept
            items = [(s, settings) for s in scenarios]  # as `enginehealth sweep` streams
            for row in map_with_runtime(_summary_worker, items, runtime, jobs):
                writer.writerow(row)
                fh.flush()
        wall = time.perf_counter() - start
        end = _status_mb("VmRSS")  # results of simulate_many still referenced here
    cpu = _cpu_s() - cpu0  # after the pool is joined, so its workers are counted
    rows = sum(1 for _ in open(path, encoding="utf-8")) - 1
    os.remove(path)
    os.rmdir(out_dir)
    return {
        "n": n, "jobs": jobs, "mode": mode, "wall": wall, "cpu": cpu, "rows": rows,
        "retained_mb": retained / 2**20, "rss_start_mb": base, "rss_end_mb": end,
        "peak_reset": reset,
        "rss_self_mb": (_status_mb("VmHWM") if reset
                        else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0),
        "rss_children_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0,
    }


def _peak(m: dict[str, Any]) -> float:
    """Peak RSS of the process that simulated: the child itself (serial, or
    simulate_many with one scenario, which never forks) or its largest worker."""
    return max(m["rss_self_mb"], m["rss_children_mb"])


def _spawn(n: int, jobs: int, mode: str, settings: dict[str, int]) -> dict[str, Any]:
    spec = json.dumps({"n": n, "jobs": jobs, "mode": mode, "settings": settings})
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    r = subprocess.run([sys.executable, "-m", "benchmarks.scale", "--child", spec],
                       cwd=ROOT, capture_output=True, text=True, env=env, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"sweep child {mode} jobs={jobs} N={n} failed: "
                           f"{r.stderr.strip().splitlines()[-1:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------------------
# the section
# --------------------------------------------------------------------------------------
def _body(section: Section, cfg: Config) -> None:
    # every child loads the compiled model from one private cache, filled by an untimed
    # run first, as any run after a user's first one does (and the user's cache is left
    # alone); otherwise each parallel worker would compile it in the timed window
    with private_compile_cache("bench_scale_cache_"):
        _spawn(cfg.sizes[0], 1, "simulate_many", cfg.settings)
        _measure(section, cfg)


def _measure(section: Section, cfg: Config) -> None:
    configs = [(mode, jobs) for mode in MODES for jobs in (1, cfg.jobs)]
    meas: dict[tuple[int, str, int], list[dict[str, Any]]] = {}
    for n in cfg.sizes:
        reps = cfg.reps.get(n, 1)
        say(f"scale: N={n}, {reps} rep(s) x {len(configs)} configurations")
        for rep in range(reps):
            shift = rep % len(configs)
            for mode, jobs in configs[shift:] + configs[:shift]:
                meas.setdefault((n, mode, jobs), []).append(_spawn(n, jobs, mode, cfg.settings))
    st = cfg.settings
    table = Table(
        f"Sweep (cycles={st['cycles']}, warmup_cycles={st['warmup_cycles']}, "
        f"samples_per_cycle={st['samples_per_cycle']}; median over repetitions "
        f"{', '.join(f'N={n}: {cfg.reps.get(n, 1)}' for n in cfg.sizes)})",
        ["N", "mode", "jobs", "wall", "CPU / wall", "per run", "per run vs N=1",
         "parallel speed-up",
         "RSS at start", "RSS at end", "peak RSS parent", "peak RSS largest worker",
         "peak above start", "results held", "rows written"])
    per_run: dict[tuple[int, str, int], float] = {}
    for (n, mode, jobs), ms in meas.items():
        per_run[(n, mode, jobs)] = median([m["wall"] for m in ms]) / n
    for n in cfg.sizes:
        for mode, jobs in configs:
            ms = meas[(n, mode, jobs)]
            pr = per_run[(n, mode, jobs)]
            speedup = per_run[(n, mode, 1)] / pr if jobs > 1 else float("nan")
            table.rows.append([
                n, mode, jobs, fmt_s(median([m["wall"] for m in ms])),
                f"{median([m['cpu'] / m['wall'] for m in ms]):.2f}", fmt_s(pr),
                f"{pr / per_run[(cfg.sizes[0], mode, jobs)]:.2f}",
                "-" if jobs == 1 else f"{speedup:.2f}x",
                f"{median([m['rss_start_mb'] for m in ms]):.0f} MB",
                f"{max(m['rss_end_mb'] for m in ms):.0f} MB",
                f"{max(m['rss_self_mb'] for m in ms):.0f} MB",
                "-" if jobs == 1 or not max(m["rss_children_mb"] for m in ms)
                else f"{max(m['rss_children_mb'] for m in ms):.0f} MB",
                f"{max(_peak(m) - m['rss_start_mb'] for m in ms):.1f} MB",
                f"{max(m['retained_mb'] for m in ms):.1f} MB" if mode == "simulate_many"
                else "1 row at a time",
                ms[-1]["rows"]])
    section.tables.append(table)

    big, mid, small = cfg.sizes[-1], cfg.sizes[-2] if len(cfg.sizes) > 2 else cfg.sizes[0], \
        cfg.sizes[0]
    lin = per_run[(big, "simulate_many", 1)] / per_run[(mid, "simulate_many", 1)]
    section.target(f"cost linear in N: per-run time N={big} / N={mid}, serial "
                   f"(within {LINEAR_TOLERANCE:.0%})", f"{lin:.2f}",
                   abs(lin - 1.0) <= LINEAR_TOLERANCE)
    for mode in MODES:
        sp = per_run[(big, mode, 1)] / per_run[(big, mode, cfg.jobs)]
        section.target(f"parallel speed-up >= {SPEEDUP_TARGET:g}x on {cfg.jobs} cores "
                       f"(N={big}, {mode})", f"{sp:.2f}x", sp >= SPEEDUP_TARGET)

    def peak(n: int, mode: str, jobs: int) -> float:
        return max(_peak(m) for m in meas[(n, mode, jobs)])

    for mode in MODES:
        for jobs in (1, cfg.jobs):
            p0, p1 = peak(small, mode, jobs), peak(big, mode, jobs)
            per_scn = (p1 - p0) / (big - small)
            label = f"peak RSS growth N={small} -> {big}, {mode}, jobs={jobs}"
            text = (f"{p0:.0f} -> {p1:.0f} MB ({p1 - p0:+.1f} MB, "
                    f"{per_scn * 1024:+.0f} kB/scenario)")
            if mode == "streamed":
                section.target(f"{label} (bounded: < {MEMORY_BOUND_MB:g} MB)", text,
                               p1 - p0 < MEMORY_BOUND_MB)
            else:
                e0 = max(m["rss_end_mb"] for m in meas[(small, mode, jobs)])
                e1 = max(m["rss_end_mb"] for m in meas[(big, mode, jobs)])
                section.notes.append(
                    f"{label}: {text}; RSS at the end {e0:.0f} -> {e1:.0f} MB "
                    f"({(e1 - e0) / (big - small) * 1024:+.0f} kB/scenario): simulate_many "
                    "returns every result, so what it holds grows with N (`results held`)")
    section.notes += [
        "CPU / wall = CPU seconds of the child and its workers per wall second: the cores "
        "this configuration actually got. Below ~1.9 for jobs=2, other work on the shared "
        "machine took a core, and the speed-up shows that rather than the code.",
        "per run = child-measured wall / N (imports and the model build excluded; pool "
        "start-up and loading the compiled integrator from the (warm, private) cache "
        "included).",
        "RSS at start / end: `VmRSS` of the child after imports and the model build / right "
        "after the sweep, while simulate_many's results are still referenced. Peak RSS: "
        "`VmHWM` of the child, reset (`/proc/self/clear_refs`) at the start of the sweep, "
        "and `ru_maxrss` of its largest pool worker (RUSAGE_CHILDREN; the workers are "
        "forked after the reset). Peak RSS per scenario = the peak of the process that "
        "simulated.",
    ]


def run(quick: bool = False) -> Section:
    """Run the section (``quick``: N = 1, 4 with 1-cycle, 360-sample settings)."""
    cfg = QUICK if quick else FULL
    return run_section(TITLE, lambda s: _body(s, cfg))


def main(argv: list[str] | None = None) -> None:
    """``python -m benchmarks.scale [--quick]`` (``--child SPEC`` is internal)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        spec = json.loads(args.child)
        print(json.dumps(child(spec["n"], spec["jobs"], spec["mode"], spec["settings"])))
        return
    print(run(args.quick).to_markdown())


if __name__ == "__main__":
    main()
