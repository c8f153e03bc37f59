"""Section 2: vectorised fuzzy scoring against ``skfuzzy.control``, one sample at a time.

Systems (``enginehealth.inference``; both evaluated by the public engine
``enginehealth.inference.risk.mamdani.MamdaniSystem``, whose ``control_system()`` builds the
skfuzzy side from the same arrays):

* impact: ``impact(vrms_mm_s)`` vs ``FuzzyImpact().control_system()``;
* risk: ``risk(impact, likelihood)`` (score) vs ``FuzzyRisk().control_system()``.

Inputs are seeded uniform draws over each antecedent's universe (10,000; ``--quick``
200). The vectorised side scores all of them in one call. ``ControlSystemSimulation``
costs milliseconds per sample, so it runs on a subset (first ``n_ctrl`` inputs) and its
time is scaled per sample; the table says so. One simulation object is built outside the
timing and reused (``cache=False``: inputs do not repeat). A third row (full run) feeds
the subset to ``ControlSystemSimulation`` as one array, skfuzzy's own vectorised path.
Agreement: the largest absolute difference on the subset.
"""

from __future__ import annotations

import cProfile
import importlib
import pstats
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.machine import (
    Section,
    SkipSectionError,
    Table,
    alternate,
    fmt_e,
    fmt_s,
    fmt_x,
    median,
    run_section,
    say,
    section_main,
    timed,
)

TITLE = "2. Fuzzy scoring: vectorised vs skfuzzy.control"
SPEED_TARGET = 1000.0
EQUAL_TARGET = 1e-9


@dataclass(frozen=True)
class Config:
    """Sizes of one run."""

    n: int
    n_ctrl: dict[str, int]
    reps: int
    array_row: bool


FULL = Config(n=10_000, n_ctrl={"impact": 1000, "risk": 200}, reps=3, array_row=True)
QUICK = Config(n=200, n_ctrl={"impact": 30, "risk": 5}, reps=2, array_row=False)


@dataclass
class System:
    """One fuzzy system: how to build it and call both sides."""

    name: str
    vectorised: Callable[..., np.ndarray]     # arrays -> scores
    control_system: Callable[[], Any]         # -> skfuzzy ControlSystem
    inputs: tuple[str, ...]                   # antecedent labels, in call order
    output: str                               # consequent label


def _systems() -> tuple[list[System], list[str]]:
    """The systems that have landed, and a skip message for each that has not."""
    found: list[System] = []
    missing: list[str] = []
    try:
        imp = importlib.import_module("enginehealth.inference.risk.impact")
        fi = imp.FuzzyImpact()
        found.append(System("impact", lambda v: imp.impact(v), fi.control_system,
                            ("vrms_mm_s",), "impact"))
    except (ImportError, AttributeError) as exc:
        missing.append(f"impact: enginehealth.inference.risk.impact (impact, FuzzyImpact) "
                       f"not available yet ({exc})")
    try:
        rk = importlib.import_module("enginehealth.inference.risk.matrix")
        fr = rk.FuzzyRisk()
        found.append(System("risk", lambda i, li: rk.risk(i, li)[0], fr.control_system,
                            ("impact", "likelihood"), "risk_score"))
    except (ImportError, AttributeError) as exc:
        missing.append(f"risk: enginehealth.inference.risk.matrix (risk, FuzzyRisk) not "
                       f"available yet ({exc})")
    return found, missing


def _draw(cs: Any, labels: tuple[str, ...], n: int, seed: int) -> list[np.ndarray]:
    """Seeded uniform inputs over each antecedent's universe."""
    universes = {a.label: np.asarray(a.universe, dtype=float) for a in cs.antecedents}
    unknown = [lab for lab in labels if lab not in universes]
    if unknown:
        raise SkipSectionError(f"control system has antecedents {sorted(universes)}, expected "
                          f"{list(labels)}")
    rng = np.random.default_rng(seed)
    return [rng.uniform(universes[lab].min(), universes[lab].max(), n) for lab in labels]


def _profile(func: Callable[[], Any], top: int = 3) -> str:
    """The ``top`` functions by own time in one call, as ``name share``."""
    prof = cProfile.Profile()
    prof.enable()
    func()
    prof.disable()
    st = pstats.Stats(prof)
    total = st.total_tt or 1.0
    rows = sorted(st.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]  # type: ignore[attr-defined]
    return ", ".join(f"`{fn[2]}` ({fn[0].rsplit('/', 1)[-1]}:{fn[1]}) {v[2] / total:.0%}"
                     for fn, v in rows)


def _body(section: Section, cfg: Config) -> None:
    from skfuzzy import control as ctrl

    systems, missing = _systems()
    for m in missing:
        section.notes.append(f"SKIPPED {m}")
    if not systems:
        raise SkipSectionError("; ".join(missing))
    table = Table(
        f"Fuzzy scoring, {cfg.n:,} seeded uniform inputs (median of {cfg.reps})",
        ["system", "side", "samples timed", "wall (timed samples)", "per sample",
         "speed-up vs skfuzzy loop", "max abs diff vs vectorised"])
    for sys_ in systems:
        say(f"fuzzy: {sys_.name}")
        cs = sys_.control_system()
        inputs = _draw(cs, sys_.inputs, cfg.n, seed=20240601)
        n_ctrl = min(cfg.n, cfg.n_ctrl[sys_.name])
        subset = [x[:n_ctrl] for x in inputs]
        build_s, _ = timed(lambda s=sys_, i=inputs: s.vectorised(*[x[:1] for x in i]))
        sim = ctrl.ControlSystemSimulation(cs, cache=False)

        def loop(sim: Any = sim, s: System = sys_, sub: list[np.ndarray] = subset,
                 n_c: int = n_ctrl) -> np.ndarray:
            out = np.empty(n_c)
            for k in range(n_c):
                for lab, x in zip(s.inputs, sub, strict=True):
                    sim.input[lab] = float(x[k])
                sim.compute()
                out[k] = sim.output[s.output]
            return out

        funcs: dict[str, Callable[[], Any]] = {
            "vectorised": lambda s=sys_, i=inputs: s.vectorised(*i),
            "skfuzzy.control loop": loop,
        }
        if cfg.array_row:
            sim_a = ctrl.ControlSystemSimulation(cs, cache=False)

            def array_call(sim: Any = sim_a, s: System = sys_,
                           sub: list[np.ndarray] = subset) -> np.ndarray:
                for lab, x in zip(s.inputs, sub, strict=True):
                    sim.input[lab] = x
                sim.compute()
                return np.asarray(sim.output[s.output], dtype=float)

            funcs["skfuzzy.control, array input"] = array_call
        times, last = alternate(funcs, cfg.reps)
        counts = {"vectorised": cfg.n, "skfuzzy.control loop": n_ctrl,
                  "skfuzzy.control, array input": n_ctrl}
        per = {k: median(v) / counts[k] for k, v in times.items()}
        vec = np.asarray(last["vectorised"], dtype=float)
        for label in times:
            diff = ("-" if label == "vectorised"
                    else fmt_e(float(np.max(np.abs(np.asarray(last[label]) - vec[:n_ctrl])))))
            note = " (subset, scaled per sample)" if label != "vectorised" else ""
            table.rows.append([sys_.name, label, f"{counts[label]:,}{note}",
                               fmt_s(median(times[label])), fmt_s(per[label]),
                               fmt_x(per["skfuzzy.control loop"] / per[label]), diff])
        ratio = per["skfuzzy.control loop"] / per["vectorised"]
        diff_loop = float(np.max(np.abs(last["skfuzzy.control loop"] - vec[:n_ctrl])))
        section.target(f"{sys_.name}: vectorised >= {SPEED_TARGET:g}x faster per sample",
                       fmt_x(ratio), ratio >= SPEED_TARGET)
        section.target(f"{sys_.name}: equal to {EQUAL_TARGET:g} (max abs diff, "
                       f"{n_ctrl} samples)", fmt_e(diff_loop), diff_loop <= EQUAL_TARGET)
        section.notes.append(
            f"{sys_.name}: first call (builds and caches the system) {fmt_s(build_s)}; "
            f"profile of the vectorised call on {cfg.n:,} inputs, own time: "
            f"{_profile(lambda s=sys_, i=inputs: s.vectorised(*i))}")
    section.tables.append(table)


def run(quick: bool = False) -> Section:
    """Run the section (``quick``: 200 inputs, small control subsets, 2 repetitions)."""
    cfg = QUICK if quick else FULL
    return run_section(TITLE, lambda s: _body(s, cfg))


def main(argv: list[str] | None = None) -> None:
    """``python -m benchmarks.fuzzy [--quick]``."""
    section_main(__doc__, run, argv)


if __name__ == "__main__":
    main()
