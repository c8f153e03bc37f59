"""Section 1: CVODES against scipy ``solve_ivp`` on the same CasADi right-hand side.

The problem is the project's: ``engine_model().rhs`` (one ``casadi.Function``), each
preset's parameter vector, integrated in *physical* time from rest (``x0 = 0``, the way
:func:`enginehealth.model.simulate.integrate_time` does it) over a short horizon with the
project's output grid (2400 samples per 720-degree cycle) and the project's tolerances
(``SimulationSettings``: reltol 1e-6, abstol 1e-3 on the scaled states).

Sides, run alternating, ``reps`` times each:

* CVODES, SX expression (``integrate_time``'s integrator, built once, call timed) -- the
  reference every ratio is taken against; ``integrate_time`` itself (build + call) too;
* CVODES variants that may be faster: the RHS behind an MX wrapper, the SX expression
  JIT-compiled with gcc -O2 (compile time reported separately), the Adams method instead
  of BDF, Adams + JIT;
* scipy ``solve_ivp`` with LSODA, BDF and Radau, each with finite-difference Jacobian
  and with the CasADi Jacobian ``ca.jacobian(model.rhs(t, x, p), x)`` as a
  ``casadi.Function``.

Deviation: per component velocity (``model.outputs``), the largest absolute difference
over the grid divided by the largest absolute CVODES value of that component; the
column is the largest over the five components. A tight CVODES run (reltol 1e-10,
abstol 1e-7) is the "truth" for the second deviation column, telling which side the
difference comes from. A tolerance study (full run only) integrates medium-rpm with
CVODES and the fastest scipy method at tighter tolerances.
"""

from __future__ import annotations

import contextlib
import gc
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.machine import (
    Section,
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

TITLE = "1. Integrator: CVODES vs scipy solve_ivp"
SPEED_TARGET = 50.0
AGREEMENT_TARGET = 1e-4
JIT_OPTIONS: dict[str, Any] = {"jit": True, "compiler": "shell",
                               "jit_options": {"flags": ["-O2"]}}
TIGHT = (1e-10, 1e-7)


@dataclass(frozen=True)
class Config:
    """What one run of the section integrates."""

    presets: tuple[str, ...]
    cycles: float             # horizon in 720-degree cycles from rest
    methods: tuple[str, ...]
    jacobians: tuple[bool, ...]   # False = finite differences, True = CasADi Jacobian
    reps: int
    jit: bool
    tolerance_study: tuple[tuple[float, float], ...]
    samples_per_cycle: int = 2400


FULL = Config(presets=("high-rpm", "medium-rpm", "low-rpm", "piston-fault", "crankshaft-fault"),
              cycles=1.0, methods=("LSODA", "BDF", "Radau"), jacobians=(False, True), reps=3,
              jit=True, tolerance_study=((1e-6, 1e-3), (1e-8, 1e-5), (1e-10, 1e-7)))
QUICK = Config(presets=("medium-rpm",), cycles=0.1, methods=("LSODA",), jacobians=(True,),
               reps=2, jit=False, tolerance_study=())


# --------------------------------------------------------------------------------------
# the problem
# --------------------------------------------------------------------------------------
@dataclass
class Problem:
    """One preset's integration problem and the functions shared by every side."""

    name: str
    p: np.ndarray
    t_grid: np.ndarray
    simulated_s: float
    velocity: Callable[[np.ndarray], np.ndarray]   # states (n_x, n) -> velocities (5, n)


def make_problem(name: str, cfg: Config) -> Problem:
    """Preset ``name``: parameter vector, output grid of ``cfg.cycles`` cycles."""
    from enginehealth import COMPONENTS
    from enginehealth.model.engine import engine_model
    from enginehealth.model.parameters import ParameterSet
    from enginehealth.model.scenarios import PRESETS

    model = engine_model()
    sc = PRESETS[name]
    p = model.parameter_vector(sc.parameters(ParameterSet.default()), **sc.operating())
    period = 120.0 / sc.rpm
    n = max(2, int(round(cfg.cycles * cfg.samples_per_cycle)))
    t_grid = np.arange(n + 1) * (period / cfg.samples_per_cycle)
    rows = [model.output_index[f"{c}_velocity_mm_s"] for c in COMPONENTS]
    outputs = model.outputs.map(t_grid.size, "serial")

    def velocity(x: np.ndarray) -> np.ndarray:
        return np.asarray(outputs(t_grid, x, p))[rows]

    return Problem(name, p, t_grid, float(t_grid[-1] - t_grid[0]), velocity)


def deviation(v: np.ndarray, ref: np.ndarray) -> float:
    """Largest over components of max |v - ref| / max |ref| (see the module docstring)."""
    scale = np.max(np.abs(ref), axis=1)
    scale[scale == 0.0] = 1.0
    return float(np.max(np.max(np.abs(v - ref), axis=1) / scale))


def rms_deviation(v: np.ndarray, ref: np.ndarray) -> float:
    """Largest over components of |rms(v) - rms(ref)| / rms(ref): what the scoring sees."""
    r = np.sqrt(np.mean(np.square(ref), axis=1))
    r[r == 0.0] = 1.0
    return float(np.max(np.abs(np.sqrt(np.mean(np.square(v), axis=1)) - r) / r))


# --------------------------------------------------------------------------------------
# CVODES
# --------------------------------------------------------------------------------------
def cvodes_integrator(prob: Problem, reltol: float = 1e-6, abstol: float = 1e-3,
                      wrapper: str = "SX", options: dict[str, Any] | None = None) -> Any:
    """The CVODES ``casadi.Function`` over ``prob.t_grid`` (as ``integrate_time`` builds
    it for ``wrapper="SX"``; ``"MX"`` calls ``model.rhs`` from an MX graph instead)."""
    import casadi as ca

    from enginehealth.model.engine import engine_model
    from enginehealth.model.simulate import SimulationSettings, _cvodes_options

    model = engine_model()
    if wrapper == "SX":
        t, x, p = model.rhs.sx_in()
    else:
        t, x, p = model.rhs.mx_in()
    opts = _cvodes_options(SimulationSettings(reltol=reltol, abstol=abstol))
    opts.update(options or {})
    return ca.integrator("bench_cvodes", "cvodes",
                         {"t": t, "x": x, "p": p, "ode": model.rhs(t, x, p)},
                         float(prob.t_grid[0]), prob.t_grid[1:], opts)


def cvodes_runner(integrator: Any, prob: Problem) -> Callable[[], tuple[np.ndarray, dict]]:
    """A callable integrating ``prob`` once: ``(states incl. x0, stats)``."""
    x0 = np.zeros(integrator.size1_in("x0"))

    def run() -> tuple[np.ndarray, dict]:
        xf = np.asarray(integrator(x0=x0, p=prob.p)["xf"])
        st = integrator.stats()
        return np.hstack([x0[:, None], xf]), {
            "steps": int(st["nsteps"]), "rhs": int(st["nfevals"]),
            "jac": int(st.get("n_call_jacF", -1)),
            "t_rhs": float(st.get("t_wall_daeF", float("nan"))),
            "t_jac": float(st.get("t_wall_jacF", float("nan")))}

    return run


def cycle_integrator(settings: Any, options: dict[str, Any] | None = None) -> Any:
    """The project's cycle-time integrator (``simulate._build_cycle_integrator``), built
    afresh (not from the cache) with extra CVODES/CasADi ``options`` (e.g. jit) merged
    into the settings; for measuring proposed options."""
    import dataclasses

    from enginehealth.model.simulate import _build_cycle_integrator

    merged = {**settings.cvodes_options, **(options or {})}
    return _build_cycle_integrator(dataclasses.replace(settings, cvodes_options=merged))


def jit_options(directory: str) -> dict[str, Any]:
    """:data:`JIT_OPTIONS` with the compiled objects kept in ``directory``."""
    return {**JIT_OPTIONS, "jit_options": {**JIT_OPTIONS["jit_options"],
                                           "directory": directory}}


@contextlib.contextmanager
def jit_workdir() -> Iterator[str]:
    """A temporary working directory for JIT builds, removed afterwards: CasADi writes
    the generated ``jit_tmp*.c`` of an integrator's functions to the *current*
    directory, which must not be the checkout."""
    old = os.getcwd()
    path = tempfile.mkdtemp(prefix="bench_jit_")
    os.chdir(path)
    try:
        yield path
    finally:
        os.chdir(old)
        gc.collect()  # let CasADi delete its own files before the directory goes
        shutil.rmtree(path, ignore_errors=True)


# --------------------------------------------------------------------------------------
# scipy
# --------------------------------------------------------------------------------------
def scipy_runner(prob: Problem, method: str, use_jac: bool, reltol: float = 1e-6,
                 abstol: float = 1e-3) -> Callable[[], tuple[np.ndarray, dict]]:
    """``solve_ivp`` on ``model.rhs`` (and its CasADi Jacobian) with step counting."""
    import casadi as ca
    from scipy.integrate._ivp.ivp import METHODS, solve_ivp

    from enginehealth.model.engine import engine_model

    model = engine_model()
    rhs = model.rhs
    t, x, p = model.rhs.sx_in()
    jac_f = ca.Function("engine_jac", [t, x, p], [ca.jacobian(model.rhs(t, x, p), x)])
    pv = prob.p
    calls = [0, 0]

    def fun(tt: float, xx: np.ndarray) -> np.ndarray:
        calls[0] += 1
        return rhs(tt, xx, pv).full().ravel()

    def jac(tt: float, xx: np.ndarray) -> np.ndarray:
        calls[1] += 1
        return jac_f(tt, xx, pv).full()

    steps = [0]
    x0 = np.zeros(len(model.state_names))
    base = METHODS[method]

    class Counting(base):  # type: ignore[misc, valid-type]
        def _step_impl(self) -> Any:
            steps[0] += 1
            return super()._step_impl()

    Counting.__name__ = f"Counting{method}"

    def run() -> tuple[np.ndarray, dict]:
        calls[:] = [0, 0]
        steps[0] = 0
        sol = solve_ivp(fun, (float(prob.t_grid[0]), float(prob.t_grid[-1])), x0,
                        method=Counting, t_eval=prob.t_grid, rtol=reltol, atol=abstol,
                        jac=jac if use_jac else None)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp {method} failed: {sol.message}")
        njev = calls[1] if use_jac else int(sol.njev)
        return sol.y, {"steps": steps[0], "rhs": calls[0], "jac": njev}

    return run


# --------------------------------------------------------------------------------------
# the section
# --------------------------------------------------------------------------------------
def _body(section: Section, cfg: Config) -> None:
    from enginehealth.model.engine import engine_model

    engine_model()
    table = Table(
        f"Integrator wall time per preset ({cfg.cycles:g} cycle from rest, "
        f"{cfg.samples_per_cycle} samples/cycle, reltol 1e-6, abstol 1e-3, median of "
        f"{cfg.reps})",
        ["preset", "side", "build", "wall", "vs CVODES", "steps", "RHS evals", "Jac evals",
         "dev vs CVODES", "RMS dev vs CVODES", "dev vs tight ref"])
    profile = Table("CVODES per-step cost (SX reference, from CVODES stats)",
                    ["preset", "simulated", "steps", "steps per simulated s", "wall per step",
                     "RHS (t_wall_daeF)", "Jacobian (t_wall_jacF)", "rest (CVODES, output)",
                     "real-time factor"])
    speed_ratios: list[float] = []
    best_variant_ratios: dict[str, list[float]] = {}
    deviations: list[float] = []
    rms_devs: list[float] = []
    with jit_workdir() as jit_dir:
        _measure(section, cfg, jit_opts=jit_options(jit_dir), table=table, profile=profile,
                 speed_ratios=speed_ratios, best_variant_ratios=best_variant_ratios,
                 deviations=deviations, rms_devs=rms_devs)
    _verdicts(section, speed_ratios, best_variant_ratios, deviations, rms_devs)


def _measure(section: Section, cfg: Config, jit_opts: dict[str, Any], table: Table,
             profile: Table, speed_ratios: list[float],
             best_variant_ratios: dict[str, list[float]], deviations: list[float],
             rms_devs: list[float]) -> None:
    """Every preset, alternating all sides; fills the tables and the lists."""
    from enginehealth.model.simulate import SimulationSettings, integrate_time

    for name in cfg.presets:
        say(f"integrators: {name}")
        prob = make_problem(name, cfg)
        ref_x = cvodes_runner(cvodes_integrator(prob, *TIGHT), prob)()[0]
        ref_v = prob.velocity(ref_x)
        variants: dict[str, tuple[dict[str, Any], str]] = {
            "CVODES SX (reference)": ({}, "SX"),
            "CVODES MX wrapper": ({}, "MX"),
            "CVODES Adams": ({"linear_multistep_method": "adams"}, "SX"),
        }
        if cfg.jit and shutil.which("gcc"):
            variants["CVODES SX + jit -O2"] = (jit_opts, "SX")
            variants["CVODES Adams + jit -O2"] = (
                {**jit_opts, "linear_multistep_method": "adams"}, "SX")
        funcs: dict[str, Callable[[], Any]] = {}
        build: dict[str, float] = {}
        for label, (opts, wrapper) in variants.items():
            build[label], integ = timed(
                lambda o=opts, w=wrapper, pr=prob: cvodes_integrator(pr, wrapper=w,
                                                                      options=o))
            funcs[label] = cvodes_runner(integ, prob)
        settings = SimulationSettings()
        funcs["integrate_time (build + call)"] = lambda pr=prob, st=settings: (
            integrate_time(pr.p, pr.t_grid, st), {})
        for method in cfg.methods:
            for use_jac in cfg.jacobians:
                label = f"scipy {method}, {'CasADi' if use_jac else 'FD'} Jacobian"
                funcs[label] = scipy_runner(prob, method, use_jac)
        times, last = alternate(funcs, cfg.reps)
        ref_label = "CVODES SX (reference)"
        t_ref = median(times[ref_label])
        v_cv = prob.velocity(last[ref_label][0])
        scipy_best = min((median(times[k]) for k in times if k.startswith("scipy")),
                         default=float("nan"))
        speed_ratios.append(scipy_best / t_ref)
        for label, samples in times.items():
            x, stats = last[label]
            t_med = median(samples)
            v = prob.velocity(x)
            dev_cv = deviation(v, v_cv)
            if label.startswith("scipy"):
                deviations.append(dev_cv)
                rms_devs.append(rms_deviation(v, v_cv))
            if label.startswith("CVODES") and label != ref_label:
                best_variant_ratios.setdefault(label, []).append(scipy_best / t_med)
            table.rows.append([
                name, label, fmt_s(build[label]) if label in build else "-",
                fmt_s(t_med), fmt_x(t_med / t_ref), stats.get("steps", "-"),
                stats.get("rhs", "-"), stats.get("jac", "-"),
                "-" if label == ref_label else fmt_e(dev_cv),
                "-" if label == ref_label else fmt_e(rms_deviation(v, v_cv)),
                fmt_e(deviation(v, ref_v))])
        st = last[ref_label][1]
        t_last = times[ref_label][-1]  # the call the stats belong to
        rest = t_last - st["t_rhs"] - st["t_jac"]
        profile.rows.append([
            name, f"{prob.simulated_s * 1e3:.1f} ms", st["steps"],
            f"{st['steps'] / prob.simulated_s:,.0f}", fmt_s(t_last / st["steps"]),
            f"{fmt_s(st['t_rhs'])} ({st['t_rhs'] / t_last:.0%}; "
            f"{fmt_s(st['t_rhs'] / st['rhs'])}/eval)",
            f"{fmt_s(st['t_jac'])} ({st['t_jac'] / t_last:.0%})",
            f"{fmt_s(rest)} ({rest / t_last:.0%})",
            f"{prob.simulated_s / t_ref:.2f}"])
    section.tables += [table, profile]
    if cfg.tolerance_study:
        section.tables.append(_tolerance_study(cfg))


def _verdicts(section: Section, speed_ratios: list[float],
              best_variant_ratios: dict[str, list[float]], deviations: list[float],
              rms_devs: list[float]) -> None:
    worst = min(speed_ratios)
    section.target(f"CVODES >= {SPEED_TARGET:g}x faster than the fastest scipy method "
                   "(worst preset)", fmt_x(worst), worst >= SPEED_TARGET)
    for label, ratios in best_variant_ratios.items():
        r = min(ratios)
        section.target(f"same, with {label.removeprefix('CVODES ')}", fmt_x(r),
                       r >= SPEED_TARGET)
    dev = max(deviations)
    section.target(f"scipy agrees with CVODES within {AGREEMENT_TARGET:g} relative "
                   "(worst method and preset)", fmt_e(dev), dev <= AGREEMENT_TARGET)
    section.notes.append(f"velocity RMS (what the scoring uses) of every scipy run is "
                         f"within {fmt_e(max(rms_devs))} relative of CVODES's.")
    section.notes += [
        "`wall` is the integration call only; `build` is the integrator's construction "
        "(for jit: code generation + gcc), paid once per process and grid. "
        "`integrate_time (build + call)` is the project function as it stands.",
        "`dev` = max over the five component velocities of max|v - v_ref| / max|v_ref| on "
        "the output grid; `RMS dev` = max over components of |rms(v) - rms(v_ref)| / "
        f"rms(v_ref); tight ref = CVODES at reltol {TIGHT[0]:g}, abstol {TIGHT[1]:g}.",
        "scipy RHS evals count every call of the CasADi RHS (including finite-difference "
        "Jacobian columns); steps are accepted steps counted in `_step_impl`.",
    ]


def _tolerance_study(cfg: Config) -> Table:
    """medium-rpm at tighter tolerances: CVODES vs LSODA with the CasADi Jacobian."""
    say("integrators: tolerance study")
    prob = make_problem("medium-rpm", cfg)
    ref_v = prob.velocity(cvodes_runner(cvodes_integrator(prob, 1e-12, 1e-9), prob)()[0])
    table = Table("Tolerance study, medium-rpm (CVODES SX vs scipy LSODA + CasADi Jacobian, "
                  "median of 2; ref = CVODES at reltol 1e-12, abstol 1e-9)",
                  ["reltol / abstol", "CVODES wall", "CVODES steps", "LSODA wall",
                   "LSODA / CVODES", "CVODES dev vs ref", "LSODA dev vs ref",
                   "LSODA vs CVODES dev"])
    for rtol, atol in cfg.tolerance_study:
        funcs = {"cv": cvodes_runner(cvodes_integrator(prob, rtol, atol), prob),
                 "ls": scipy_runner(prob, "LSODA", True, rtol, atol)}
        times, last = alternate(funcs, 2)
        v_cv, v_ls = prob.velocity(last["cv"][0]), prob.velocity(last["ls"][0])
        t_cv, t_ls = median(times["cv"]), median(times["ls"])
        table.rows.append([f"{rtol:g} / {atol:g}", fmt_s(t_cv), last["cv"][1]["steps"],
                           fmt_s(t_ls), fmt_x(t_ls / t_cv), fmt_e(deviation(v_cv, ref_v)),
                           fmt_e(deviation(v_ls, ref_v)), fmt_e(deviation(v_ls, v_cv))])
    return table


def run(quick: bool = False) -> Section:
    """Run the section (``quick``: one preset, 0.1 cycle, LSODA only, 2 repetitions)."""
    cfg = QUICK if quick else FULL
    return run_section(TITLE, lambda s: _body(s, cfg))


def main(argv: list[str] | None = None) -> None:
    """``python -m benchmarks.integrators [--quick]``."""
    section_main(__doc__, run, argv)


if __name__ == "__main__":
    main()
