"""Section 6: the same tasks on local processes and on a Dask ``LocalCluster``.

Two workloads, each run three ways on this machine:

* **sweep**: ``N`` runs (speeds x piston damping, ``cycles=1, warmup_cycles=1``) through
  :func:`enginehealth.jobs.sweep.sweep`: in this process (``jobs=1``), in the local fork
  pool (``jobs=W``) and on a ``LocalCluster`` of ``W`` single-threaded worker processes
  (``scheduler=client``);
* **assess**: ``N`` short records (10 cycles of a simulated 1600 rpm engine, a CSV each,
  with its own seeded sensor noise) read, processed and sensor-checked by the task
  ``assess`` runs per record (:func:`enginehealth.jobs.assess.read_task`) the same three
  ways (the diagnosis after it runs in the client in every mode and is not timed).

Per-task cost ``c = T1 / N``; scaling efficiency ``T1 / (W * TW)``; overhead per task
``(W * TW - T1) / N`` (what a worker spends per task beyond the serial cost). The cluster
is started before the timed window (its start-up is reported apart). Network volume per
task: the pickled size of what a task receives and returns (a sweep run: its scenario,
baseline record, parameters and settings; a record: its path in, the processed record
out). Outputs of the three modes are compared byte for byte.
"""

from __future__ import annotations

import pickle
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.machine import Section, SkipSectionError, Table, fmt_s, run_section, say

TITLE = "6. Cluster: local processes vs a Dask LocalCluster"
WORKERS = 2
FULL = {"sweep": 200, "assess": 200}
QUICK = {"sweep": 8, "assess": 6}


def _records(directory: Path, n: int) -> list[Path]:
    """``n`` CSV records of the medium-rpm preset, 10 cycles, each with its own noise."""
    import pandas as pd

    from enginehealth import COMPONENTS
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate

    res = simulate(PRESETS["medium-rpm"], settings=SimulationSettings(cycles=10))
    step = 4  # 2400 -> 600 samples per cycle (8 kHz at 1600 rpm): short files
    base = {"time_s": res.t_s[::step], "rpm": np.full(res.t_s[::step].size, res.rpm)}
    out = []
    for k in range(n):
        rng = np.random.default_rng(k)
        cols = dict(base)
        for c in COMPONENTS:
            x = res.acceleration_m_s2[c][::step]
            cols[f"{c}_accel_m_s2"] = x + 0.01 * np.sqrt(np.mean(x ** 2)) * rng.standard_normal(
                x.size)
        path = directory / f"rec-{k:04d}.csv"
        pd.DataFrame(cols).to_csv(path, index=False, float_format="%.8g", lineterminator="\n")
        out.append(path)
    return out


def _sweep_spec(n: int) -> Any:
    from enginehealth.jobs.sweep import SweepSpec

    speeds = max(1, n // 10) if n >= 10 else 1
    factors = n // speeds
    return SweepSpec(rpm=tuple(np.linspace(1000.0, 2200.0, speeds)),
                     piston_damping_factor=tuple(np.linspace(0.3, 1.0, factors)))


def _timed(func: Any) -> tuple[float, Any]:
    t = time.perf_counter()
    out = func()
    return time.perf_counter() - t, out


def _row(name: str, n: int, t1: float, tw: float, label: str) -> list[str]:
    eff = t1 / (WORKERS * tw)
    over = (WORKERS * tw - t1) / n
    return [name, label, str(n), fmt_s(tw), fmt_s(tw / n), f"{t1 / tw:.2f}", f"{eff:.2f}",
            f"{over * 1e3:.1f} ms"]


def _body(section: Section, sizes: dict[str, int]) -> None:
    try:
        import distributed
    except ImportError:
        raise SkipSectionError("dask is not installed (pip install 'enginehealth[dask]')"
                               ) from None
    import logging

    from enginehealth.jobs.assess import read_task
    from enginehealth.jobs.sweep import sweep
    from enginehealth.model.runtime import Runtime
    from enginehealth.model.scenarios import Scenario
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate
    from enginehealth.parallel import map_with_runtime

    settings = SimulationSettings(cycles=1, warmup_cycles=1)
    runtime = Runtime().prepare(settings)
    rows: list[list[str]] = []
    volume: list[list[str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        say("cluster: writing records")
        paths = _records(d, sizes["assess"])
        spec = _sweep_spec(sizes["sweep"])
        start, cluster = _timed(lambda: distributed.LocalCluster(
            n_workers=WORKERS, threads_per_worker=1, processes=True, dashboard_address=":0",
            silence_logs=logging.CRITICAL))
        try:
            with distributed.Client(cluster) as client:
                client.run(lambda: None)  # connected
                n = spec.size()
                say(f"cluster: sweep of {n} runs")
                runs = {"serial": {"jobs": 1}, "local": {"jobs": WORKERS},
                        "dask": {"scheduler": client}}
                t: dict[str, float] = {}
                for mode, kw in runs.items():
                    t[mode], _ = _timed(lambda kw=kw, mode=mode: sweep(
                        spec, d / f"sweep-{mode}.csv", settings=settings, runtime=runtime,
                        **kw))
                same = len({(d / f"sweep-{m}.csv").read_bytes() for m in runs}) == 1
                rows.append(_row("sweep", n, t["serial"], t["local"], f"{WORKERS} processes"))
                rows.append(_row("sweep", n, t["serial"], t["dask"], f"LocalCluster {WORKERS}"))
                section.target("sweep: same bytes in every mode", str(same), same)
                base = simulate(Scenario("b", "", rpm=1600.0), settings=settings,
                                runtime=runtime).record
                sent = len(pickle.dumps((Scenario("run", "", rpm=1600.0), base, None,
                                         settings, None)))
                volume.append(["sweep run", f"{sent / 1e3:.1f} kB", "~0.4 kB (one CSV row)",
                               fmt_s(t["serial"] / n)])

                m = len(paths)
                say(f"cluster: assess of {m} records")
                items = [(p, None, {}) for p in paths]
                ta: dict[str, Any] = {}
                for mode, kw in runs.items():
                    ta[mode] = _timed(lambda kw=kw: list(map_with_runtime(
                        read_task, items, runtime, kw.get("jobs"), scheduler=kw.get(
                            "scheduler"))))
                ref = ta["serial"][1]
                same_a = all(
                    a.path == b.path and ca == cb and a.velocity_mm_s.keys()
                    == b.velocity_mm_s.keys() and all(np.array_equal(
                        a.velocity_mm_s[c], b.velocity_mm_s[c]) for c in a.velocity_mm_s)
                    for _t, out in ta.values() for (a, ca), (b, cb) in zip(out, ref,
                                                                            strict=True))
                rows.append(_row("assess", m, ta["serial"][0], ta["local"][0],
                                 f"{WORKERS} processes"))
                rows.append(_row("assess", m, ta["serial"][0], ta["dask"][0],
                                 f"LocalCluster {WORKERS}"))
                section.target("assess: same processed records in every mode", str(same_a),
                               same_a)
                back = len(pickle.dumps(ta["serial"][1][0]))
                volume.append(["assess record", f"{len(pickle.dumps(items[0])) / 1e3:.2f} kB"
                               " (its path; the worker reads the file)",
                               f"{back / 1e3:.0f} kB (processed record)",
                               fmt_s(ta["serial"][0] / m)])
        finally:
            cluster.close()
    section.tables.append(Table(
        f"Wall time on {WORKERS} workers (serial = this process; LocalCluster start-up "
        f"{start:.1f} s, not included)",
        ["workload", "mode", "tasks", "wall", "per task", "speed-up", "efficiency",
         "overhead / task"], rows))
    section.tables.append(Table("Network volume per task", ["task", "sent", "returned",
                                                            "serial cost / task"], volume))
    section.notes.append("efficiency = T1 / (W * TW); overhead / task = (W * TW - T1) / N; "
                         "the machine is shared, so both are upper bounds on the cost.")


def run(quick: bool = False) -> Section:
    """Run the section (``quick``: 8 sweep runs, 6 records)."""
    sizes = QUICK if quick else FULL
    return run_section(TITLE, lambda s: _body(s, sizes))


if __name__ == "__main__":
    import sys

    print(run("--quick" in sys.argv).to_markdown())
