"""Parameter sweeps: speed x load x fault factors, one summary row per run, streamed.

Each run is simulated, scored and reduced to one row in the worker process, so memory
does not grow with the number of runs; rows are written as they arrive to a temporary
file that is renamed into place at the end (nothing half written on failure). The
healthy engine at each (speed, load) of the grid is simulated first and every row
carries its components' deviation from it.
"""

from __future__ import annotations

import csv
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from enginehealth import COMPONENTS
from enginehealth.errors import ConfigError
from enginehealth.fileio import atomic_file
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.scenarios import _RANGES, Scenario
from enginehealth.model.simulate import SimulationSettings, prepare_workers
from enginehealth.parallel import fork_map

#: A component whose level departs this much from the healthy run is listed as flagged
#: (the overall threshold of :mod:`enginehealth.inference.anomaly`).
FLAG_RATIO = 1.25


@dataclass(frozen=True)
class SweepSpec:
    """The grid of a sweep: every combination of the values is one run."""

    rpm: tuple[float, ...]
    load: tuple[float, ...] = (0.75,)
    piston_damping_factor: tuple[float, ...] = (1.0,)
    crankshaft_damping_factor: tuple[float, ...] = (1.0,)
    piston_clearance_factor: tuple[float, ...] = (1.0,)
    bearing_clearance_factor: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        for f in fields(self):
            values = getattr(self, f.name)
            if not values:
                raise ConfigError(f"sweep --{f.name.replace('_', '-')}: give at least one value")
            lo, hi = _RANGES[f.name]
            for v in values:
                if not lo <= v <= hi:
                    raise ConfigError(f"sweep --{f.name.replace('_', '-')}: value {v:g} is "
                                      f"outside the allowed range [{lo:g}, {hi:g}]")

    def scenarios(self) -> list[Scenario]:
        """One scenario per grid point, in a fixed order (rpm slowest-varying)."""
        names = [f.name for f in fields(self)]
        out = []
        for i, combo in enumerate(itertools.product(*(getattr(self, n) for n in names))):
            kw = dict(zip(names, combo, strict=True))
            out.append(Scenario(name=f"run-{i + 1:04d}", description="sweep run", **kw))
        return out


    def baselines(self) -> list[Scenario]:
        """The healthy engine at each (speed, load) of the grid, simulated first."""
        keys = sorted({(rpm, load) for rpm in self.rpm for load in self.load})
        return [Scenario(f"healthy-{rpm:g}rpm-{load:g}", "healthy baseline", rpm=rpm,
                         load=load) for rpm, load in keys]


def parse_values(text: str, option: str) -> tuple[float, ...]:
    """``"1000:2200:7"`` (start:stop:count, evenly spaced) or ``"0.3,0.6,1"``."""
    try:
        if ":" in text:
            start, stop, count = text.split(":")
            n = int(count)
            if n < 1:
                raise ValueError
            a, b = float(start), float(stop)
            return tuple(a + (b - a) * k / (n - 1) for k in range(n)) if n > 1 else (a,)
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ConfigError(f"{option} {text!r}: expected START:STOP:COUNT or a comma list of "
                          "numbers") from None


HEADER: tuple[str, ...] = (
    ("run",) + tuple(f.name for f in fields(SweepSpec))
    + tuple(f"{c}_{q}" for c in COMPONENTS
            for q in ("vrms_mm_s", "zone", "impact", "risk_level", "deviation_ratio"))
    + ("worst_component", "worst_risk_level", "flagged")
)


def _score(args: tuple[Scenario, ParameterSet | None, SimulationSettings, Any]
           ) -> tuple[str, dict[str, Any]]:
    """Simulate one run and reduce it to its per-component scores (in the worker)."""
    import numpy as np

    from enginehealth.inference.impact import impact
    from enginehealth.inference.metrics import velocity_rms
    from enginehealth.inference.risk import risk
    from enginehealth.inference.zones import zone_of
    from enginehealth.model.simulate import simulate

    scenario, params, settings, inference = args
    result = simulate(scenario, params, settings)
    row: dict[str, Any] = {}
    for c in COMPONENTS:
        v = velocity_rms(result.velocity_mm_s[c], result.fs_hz, result.rpm)
        imp = float(np.asarray(impact(np.array([v]), zones=inference.zone_table))[0])
        _, level = risk(np.array([imp]), np.array([inference.likelihood[c]]))
        row[c] = {"vrms_mm_s": v, "zone": zone_of(v, inference.zone_table), "impact": imp,
                  "risk_level": int(np.asarray(level)[0])}
    return scenario.name, row


def _row(scenario: Scenario, scores: dict[str, Any], base: dict[str, Any]) -> list[Any]:
    out: list[Any] = [scenario.name] + [getattr(scenario, f.name) for f in fields(SweepSpec)]
    flagged = []
    for c in COMPONENTS:
        s = scores[c]
        ratio = s["vrms_mm_s"] / base[c]["vrms_mm_s"] if base[c]["vrms_mm_s"] > 0 else 1.0
        if ratio >= FLAG_RATIO:
            flagged.append(c)
        out += [f"{s['vrms_mm_s']:.6f}", s["zone"], f"{s['impact']:.4f}", s["risk_level"],
                f"{ratio:.4f}"]
    worst = max(COMPONENTS, key=lambda c: (scores[c]["risk_level"], scores[c]["vrms_mm_s"]))
    out += [worst, scores[worst]["risk_level"], ";".join(flagged)]
    return out


def run_sweep(spec: SweepSpec, out_csv: str | Path, inference: Any,
              params: ParameterSet | None = None,
              settings: SimulationSettings | None = None, jobs: int | None = None,
              progress: Callable[[int], None] | None = None) -> int:
    """Run the grid, write ``out_csv`` (one row per run, ``HEADER`` columns); return runs.

    ``progress`` is called with the number of runs finished so far (baselines included).
    """
    settings = settings or SimulationSettings()
    out_csv = Path(out_csv)
    if out_csv.is_dir():
        raise ConfigError(f"--out {out_csv}: is a directory; give a CSV file name")
    if not out_csv.resolve().parent.is_dir():
        raise ConfigError(f"--out {out_csv}: directory {out_csv.resolve().parent} does not exist")
    runs = spec.scenarios()
    baselines = spec.baselines()
    done = 0
    prepare_workers(settings)  # built once, inherited by the workers

    def _map(items: Sequence[Scenario]) -> Any:
        return fork_map(_score, [(s, params, settings, inference) for s in items], jobs)

    base_scores: dict[tuple[float, float], dict[str, Any]] = {}
    for s, (_, scores) in zip(baselines, _map(baselines), strict=True):
        base_scores[(s.rpm, s.load)] = scores
        done += 1
        if progress:
            progress(done)
    with atomic_file(out_csv) as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(HEADER)
        for s, (_, scores) in zip(runs, _map(runs), strict=True):
            writer.writerow(_row(s, scores, base_scores[(s.rpm, s.load)]))
            fh.flush()
            done += 1
            if progress:
                progress(done)
    return len(runs)
