"""Section 1: CVODES against scipy ``solve_ivp`` on the same CasADi right-hand side.

The problem is the same on every side: ``EngineModel().rhs`` (one SX
``casadi.Function``), each preset's parameter vector, integrated in *physical* time from
rest (``x0 = 0``) over ``cycles`` 720-degree cycles, with the project's output grid
(2400 samples per cycle, i.e. ``t_k = k * T_cycle / 2400``) and the project's tolerances
(``SimulationSettings``: reltol 1e-6, abstol 1e-3 on the scaled states). Only the
integrator and the way the equations are evaluated differ.

What is compared, exactly: the CVODES sides integrate ``xdot = rhs(t, x, p)`` with
``casadi.integrator(..., 0, t_grid[1:], opts)``, ``opts`` = ``runtime.cvodes_options``
of ``SimulationSettings(reltol, abstol)`` (so the project's method, step budget and any
future default); the scipy sides integrate the same ``rhs`` with
``solve_ivp(fun, (0, t_grid[-1]), 0, t_eval=t_grid, rtol=reltol, atol=abstol)``. Both
use the same scalar relative and absolute tolerance on the same scaled states, and
both return the states on the same grid; velocities are then evaluated from those
states by the same ``model.outputs``. (The error norms the tolerances enter differ by
integrator: weighted RMS in CVODES and scipy's BDF/Radau, weighted max norm in LSODA;
hence the tolerance study.)

The reference every ratio is taken against is **the project's default configuration**:
CVODES with the integrator compiled to C by :func:`enginehealth.model.compiled.compiled`
(the system C compiler, the project's flags ``-O2 -ffp-contract=off``, bit-identical to
the interpreter) and *loaded from the cache* -- built once (compile, timed), built again
(load from the on-disk cache, timed) and the loaded Function timed, called through
:func:`enginehealth.model.simulate.evaluate` (CasADi's buffer API) as ``simulate()``
calls it. It differs from ``simulate()``'s own integrator only by integrating in physical
rather than cycle time, so that scipy can integrate the very same ODE; the full run
also times the project's cycle-time integrator itself (``runtime.build_cycle_integrator``
with ``cycles=1, warmup_cycles=0``: the same output instants, one Function for every
speed; its ODE is the physical one with time scaled by the cycle period, so its step
sequence differs slightly) as a cross-check.

Sides, run alternating, ``reps`` times each:

* CVODES compiled (reference, the project's default method: ``SimulationSettings.method``,
  Adams since commit 50fd579); CVODES interpreted (the same integrator in CasADi's SX
  virtual machine, what ``ENGINEHEALTH_JIT=0`` or no compiler gives, bit-identical); the
  other method the project offers (BDF), compiled and interpreted (full run); the
  cycle-time integrator (full run);
* scipy ``solve_ivp`` with LSODA, BDF and Radau, each (full run) with a
  finite-difference Jacobian on the interpreted RHS, with the interpreted RHS and the
  CasADi Jacobian ``densify(jacobian(rhs, x))``, and with the RHS and that Jacobian
  **compiled** through the same ``compiled()`` (what a user who knows CasADi's JIT would
  do). Every scipy call goes through ``Function.buffer()`` (arguments copied into
  arrays the buffer points at, no DM conversion): a table states what one call costs
  each way, against the ``f(t, x, p).full()`` DM call.

The section's compiled functions live in a private temporary cache
(:func:`benchmarks.machine.private_compile_cache`), so the first build is a real
compile and the user's cache is left alone.

Deviation: per component velocity (``model.outputs``), the largest absolute difference
over the grid divided by the largest absolute reference value of that component; the
column is the largest over the five components. A tight CVODES run (reltol 1e-10,
abstol 1e-7) is the "truth" for the last column, telling which side a difference comes
from. The tolerance study integrates medium-rpm with compiled CVODES and every scipy
method (compiled RHS + Jacobian) at tighter tolerances, against CVODES at 1e-12 / 1e-9.
The issue's target -- CVODES at least 50x faster than the fastest scipy method, agreeing
within 1e-4 relative -- is judged at the default tolerance (every preset) and at
1e-10 / 1e-7 (medium-rpm, from the tolerance study).

Chaining study (issue 14; also alone: ``python -m benchmarks.integrators cycles``):
``simulate()`` integrates one cycle per CVODES call and chains the calls
(:func:`enginehealth.model.simulate.integrate_cycles`), so that its compiled integrator
and cache entry do not depend on the run's length. Against it, the arrangement it
replaced: one whole-grid call over all ``warmup + cycles`` cycles (the same cycle-time
ODE, compiled through the same cache), for the report's grid (3 + 8 cycles x 2400) and
the sweep's default (2 + 4). Per preset: build (compile / load), cache entry size, wall
of the integration (median of ``reps``, alternating), the ratio, CVODES steps, and the
ISO RMS deviation (largest over components, kept cycles) between the two and of each
from its own run at reltol 1e-11 / abstol 1e-8.

``--quick``: medium-rpm, 0.1 cycle, CVODES compiled and interpreted, LSODA with the
interpreted and the compiled RHS + Jacobian, 2 repetitions, tolerance study at
1e-10 / 1e-7 only; chaining on medium-rpm over 1 + 1 cycles of 600 samples.
"""

from __future__ import annotations

import dataclasses
import json
import time
import timeit
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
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
    private_compile_cache,
    run_section,
    say,
    section_main,
    timed,
)

TITLE = "1. Integrator: CVODES vs scipy solve_ivp"
SPEED_TARGET = 50.0
AGREEMENT_TARGET = 1e-4
DEFAULT_TOL = (1e-6, 1e-3)
TIGHT = (1e-10, 1e-7)
STUDY_REF = (1e-12, 1e-9)
REFERENCE = "CVODES compiled (project default; reference)"
INTERPRETED = "CVODES interpreted"
METHOD_NAMES = {"adams": "Adams", "bdf": "BDF"}
#: scipy sides: label suffix -> (compiled functions?, analytic Jacobian?)
SCIPY_SIDES: dict[str, tuple[str, bool, bool]] = {
    "fd": ("FD Jacobian, interpreted RHS", False, False),
    "interpreted": ("interpreted RHS + Jacobian", False, True),
    "compiled": ("compiled RHS + Jacobian", True, True),
}


@dataclass(frozen=True)
class Config:
    """What one run of the section integrates."""

    presets: tuple[str, ...]
    cycles: float             # horizon in 720-degree cycles from rest
    methods: tuple[str, ...]
    scipy_sides: tuple[str, ...]  # keys of SCIPY_SIDES
    reps: int
    other_methods: bool       # rows with the other CVODES method(s), compiled + interpreted
    cycle_time: bool          # the project's cycle-time integrator as a row
    tolerance_study: tuple[tuple[float, float], ...]
    call_number: int          # calls per timing of the per-call cost table
    samples_per_cycle: int = 2400
    #: chaining study: (label, warm-up cycles, kept cycles, samples per cycle) and presets
    chaining: tuple[tuple[str, int, int, int], ...] = ()
    chaining_presets: tuple[str, ...] = ()
    chaining_tight: bool = False  # also the reltol 1e-11 references
    chaining_reps: int = 2


FULL = Config(presets=("high-rpm", "medium-rpm", "low-rpm", "piston-fault", "crankshaft-fault"),
              cycles=1.0, methods=("LSODA", "BDF", "Radau"),
              scipy_sides=("fd", "interpreted", "compiled"), reps=3, other_methods=True,
              cycle_time=True, tolerance_study=(DEFAULT_TOL, (1e-8, 1e-5), TIGHT),
              call_number=5_000,
              chaining=(("report", 3, 8, 2400), ("sweep", 2, 4, 2400)),
              chaining_presets=("high-rpm", "medium-rpm", "low-rpm", "piston-fault",
                                "crankshaft-fault"), chaining_tight=True, chaining_reps=5)
QUICK = Config(presets=("medium-rpm",), cycles=0.1, methods=("LSODA",),
               scipy_sides=("interpreted", "compiled"), reps=2, other_methods=False,
               cycle_time=False, tolerance_study=(TIGHT,), call_number=1_000,
               chaining=(("short", 1, 1, 600),), chaining_presets=("medium-rpm",))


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
    from enginehealth.model.engine import EngineModel
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.simulate import scenario_vector

    model = EngineModel()
    sc = PRESETS[name]
    p = np.asarray(scenario_vector(model, sc), dtype=float).ravel()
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


def compile_status() -> str:
    """Empty when ``compiled()`` really compiles here, else why it interprets."""
    from enginehealth.model import compiled

    if not compiled.jit_enabled():
        return f"{compiled.ENV_JIT}=0"
    if compiled.find_compiler() is None:
        return "no C compiler found"
    return ""


def compiled_twice(name: str, key: str, build: Callable[[dict[str, Any]], Any]
                   ) -> tuple[Any, float, float]:
    """``compiled(name, key, build)`` twice: the first call compiles (the section's cache
    is private and starts empty), the second loads from the cache. Returns the loaded
    Function and both times."""
    from enginehealth.model.compiled import compiled

    t_first, _ = timed(lambda: compiled(name, key, build))
    t_load, function = timed(lambda: compiled(name, key, build))
    return function, t_first, t_load


def fmt_tol(value: float) -> str:
    """A tolerance as ``1e-6``."""
    mantissa, exponent = f"{value:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def tol_text(rtol: float, atol: float) -> str:
    """``reltol 1e-6 / abstol 1e-3``."""
    return f"reltol {fmt_tol(rtol)} / abstol {fmt_tol(atol)}"


def fmt_build(first: float, load: float) -> str:
    """Build column of a compiled side: first build (compile) / load from the cache."""
    return f"{fmt_s(first)} compile / {fmt_s(load)} load"


# --------------------------------------------------------------------------------------
# CVODES
# --------------------------------------------------------------------------------------
def default_method() -> str:
    """The project's CVODES linear multistep method (``SimulationSettings.method``)."""
    from enginehealth.model.settings import SimulationSettings

    return str(getattr(SimulationSettings(), "method", "bdf"))  # CVODES' own default: BDF


def other_methods() -> list[str]:
    """The CVODES methods the project offers besides its default."""
    from enginehealth.model import settings

    return [m for m in getattr(settings, "METHODS", ("adams", "bdf")) if m != default_method()]


def time_integrator(prob: Problem, reltol: float = DEFAULT_TOL[0],
                    abstol: float = DEFAULT_TOL[1], method: str | None = None,
                    compile_it: bool = True) -> tuple[Any, str]:
    """CVODES over ``prob.t_grid`` in physical time, with the project's CVODES options
    (``runtime.cvodes_options`` of ``SimulationSettings(reltol, abstol, method)``,
    ``method=None``: the project's default); compiled through
    ``enginehealth.model.compiled.compiled`` (then loaded from the cache) or interpreted.
    Returns the Function and the text of the build column."""
    import casadi as ca

    from enginehealth.model.compiled import fingerprint
    from enginehealth.model.engine import EngineModel
    from enginehealth.model.runtime import cvodes_options
    from enginehealth.model.settings import SimulationSettings

    model = EngineModel()
    t, x, p = model.rhs.sx_in()
    chosen = {"method": method} if method else {}
    opts = cvodes_options(SimulationSettings(reltol=reltol, abstol=abstol, **chosen))
    t0, grid = float(prob.t_grid[0]), prob.t_grid[1:]

    def build(extra: dict[str, Any]) -> Any:
        return ca.integrator("bench_time", "cvodes",
                             {"t": t, "x": x, "p": p, "ode": model.rhs(t, x, p)},
                             t0, grid, {**extra, **opts})

    if not compile_it:
        seconds, function = timed(lambda: build({}))
        return function, fmt_s(seconds)
    key = fingerprint("benchmarks-time-integrator-1", model.rhs.serialize(),
                      json.dumps(opts, sort_keys=True, default=repr), repr(t0),
                      grid.tobytes().hex())
    function, first, load = compiled_twice("bench_time_cvodes", key, build)
    return function, fmt_build(first, load)


def cycle_integrator(cfg: Config) -> tuple[Any, str]:
    """The project's own cycle-time integrator for ``cfg``'s horizon (``cycles`` whole
    cycles, no warm-up, same samples per cycle): ``build_cycle_integrator``, which
    compiles through the (private) cache; built twice (compile, then load)."""
    from enginehealth.model.engine import EngineModel
    from enginehealth.model.runtime import build_cycle_integrator
    from enginehealth.model.settings import SimulationSettings

    settings = SimulationSettings(cycles=int(cfg.cycles), warmup_cycles=0,
                                  samples_per_cycle=cfg.samples_per_cycle)
    model = EngineModel()
    first, _ = timed(lambda: build_cycle_integrator(model, settings))
    load, function = timed(lambda: build_cycle_integrator(model, settings))
    return function, fmt_build(first, load)


#: cumulative counters of a CVODES Function's sub-function statistics
_COUNTERS = ("n_call_daeF", "n_call_jacF", "t_wall_daeF", "t_wall_jacF")


def cvodes_runner(integrator: Any, prob: Problem) -> Callable[[], tuple[np.ndarray, dict]]:
    """A callable integrating ``prob`` once through ``simulate.evaluate`` (the buffer
    API, as ``simulate()`` calls its integrator): ``(states incl. x0, stats)``.

    Through the buffer API CasADi keeps adding the sub-function counters (``n_call_*``,
    ``t_wall_*``) of one call to the next (``nsteps`` and ``nfevals`` are per call);
    the per-call values are the differences to the previous call.
    """
    from enginehealth.model.simulate import evaluate

    x0 = np.zeros(integrator.nnz_in("x0"))
    previous = dict.fromkeys(_COUNTERS, 0.0)
    # simulate's one-cycle integrator takes the cycle index after p (cycle 0 here)
    p = prob.p if integrator.nnz_in("p") == prob.p.size else np.append(prob.p, 0.0)

    def run() -> tuple[np.ndarray, dict]:
        xf, st = evaluate(integrator, {"x0": x0, "p": p}, "xf")
        now = {k: float(st.get(k, float("nan"))) for k in _COUNTERS}
        accumulated = now["n_call_daeF"] > st["nfevals"]   # else reset by this call
        call = {k: now[k] - previous[k] if accumulated else now[k] for k in _COUNTERS}
        previous.update(now)
        return np.hstack([x0[:, None], xf]), {
            "steps": int(st["nsteps"]), "rhs": int(st["nfevals"]),
            "jac": int(call["n_call_jacF"]), "t_rhs": call["t_wall_daeF"],
            "t_jac": call["t_wall_jacF"]}

    return run


# --------------------------------------------------------------------------------------
# scipy
# --------------------------------------------------------------------------------------
class BufferCall:
    """``f(t, x) -> ndarray`` of a ``(t, x, p) -> (out)`` Function through
    ``Function.buffer()``: the buffer points at three arrays held here (``p`` set once),
    a call copies ``t`` and ``x`` into them, runs, and returns a copy of the output
    (``shape`` = the output's dense shape, column-major as CasADi stores it).

    The buffer must outlive every call of its runner (the runner holds a raw pointer):
    it is an attribute.
    """

    def __init__(self, function: Any, p: np.ndarray, shape: tuple[int, ...]) -> None:
        self.function = function
        self.buffer, self._run = function.buffer()
        self._t = np.zeros(1)
        self._x = np.zeros(function.nnz_in(1))
        self._p = np.array(p, dtype=float).ravel()
        self._out = np.zeros(function.nnz_out(0))
        if self._out.size != int(np.prod(shape)):
            raise ValueError(f"{function.name()}: output is not dense {shape}")
        self._shape = shape
        for i, arr in enumerate((self._t, self._x, self._p)):
            self.buffer.set_arg(i, memoryview(arr))
        self.buffer.set_res(0, memoryview(self._out))

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        self._t[0] = t
        self._x[:] = x
        self._run()
        return self._out.reshape(self._shape, order="F").copy()


@dataclass
class ScipyFunctions:
    """RHS and (dense) Jacobian Functions of one scipy side, and their build text."""

    rhs: Any
    jac: Any | None
    build: str


def scipy_functions(cfg: Config) -> dict[str, ScipyFunctions]:
    """The Functions every scipy side of ``cfg`` calls: ``model.rhs`` itself
    (interpreted), the interpreted dense Jacobian, and both compiled (first build, then
    loaded from the private cache)."""
    import casadi as ca

    from enginehealth.model.compiled import fingerprint
    from enginehealth.model.engine import EngineModel

    model = EngineModel()
    t, x, p = model.rhs.sx_in()
    rhs_expr = model.rhs(t, x, p)
    jac_expr = ca.densify(ca.jacobian(rhs_expr, x))

    def build_rhs(options: dict[str, Any]) -> Any:
        return ca.Function("bench_rhs", [t, x, p], [rhs_expr], ["t", "x", "p"], ["xdot"],
                           options)

    def build_jac(options: dict[str, Any]) -> Any:
        return ca.Function("bench_jac", [t, x, p], [jac_expr], ["t", "x", "p"], ["jac"],
                           options)

    out: dict[str, ScipyFunctions] = {}
    wanted = set(cfg.scipy_sides)
    if wanted & {"fd", "interpreted"}:
        t_jac, jac = timed(lambda: build_jac({}))
        out["fd"] = ScipyFunctions(model.rhs, None, "-")
        out["interpreted"] = ScipyFunctions(model.rhs, jac, fmt_s(t_jac))
    if "compiled" in wanted:
        key = fingerprint("benchmarks-rhs-1", model.rhs.serialize())
        rhs_c, f1, l1 = compiled_twice("bench_rhs", key, build_rhs)
        jac_c, f2, l2 = compiled_twice("bench_jac", key, build_jac)
        out["compiled"] = ScipyFunctions(rhs_c, jac_c, fmt_build(f1 + f2, l1 + l2))
    return out


def scipy_runner(prob: Problem, method: str, funcs: ScipyFunctions,
                 reltol: float = DEFAULT_TOL[0], abstol: float = DEFAULT_TOL[1]
                 ) -> Callable[[], tuple[np.ndarray, dict]]:
    """``solve_ivp`` on ``funcs`` (buffer calls) with step and call counting."""
    import scipy.integrate as si
    from scipy.integrate import solve_ivp

    METHODS = {name: getattr(si, name) for name in ("RK23", "RK45", "DOP853", "Radau", "BDF",
                                                     "LSODA")}  # scipy's public solvers

    n = funcs.rhs.nnz_in(1)
    rhs = BufferCall(funcs.rhs, prob.p, (n,))
    jac_call = BufferCall(funcs.jac, prob.p, (n, n)) if funcs.jac is not None else None
    calls = [0, 0]

    def fun(tt: float, xx: np.ndarray) -> np.ndarray:
        calls[0] += 1
        return rhs(tt, xx)

    def jac(tt: float, xx: np.ndarray) -> np.ndarray:
        calls[1] += 1
        return jac_call(tt, xx)  # type: ignore[misc]

    steps = [0]
    x0 = np.zeros(n)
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
                        jac=jac if jac_call is not None else None)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp {method} failed: {sol.message}")
        njev = calls[1] if jac_call is not None else int(sol.njev)
        return sol.y, {"steps": steps[0], "rhs": calls[0], "jac": njev}

    return run


def scipy_label(method: str, side: str) -> str:
    return f"scipy {method}, {SCIPY_SIDES[side][0]}"


def call_cost_table(cfg: Config, prob: Problem, x: np.ndarray,
                    funcs: dict[str, ScipyFunctions], cvodes_stats: dict[str, dict]
                    ) -> tuple[Table, dict[str, tuple[float, float]]]:
    """What one RHS / Jacobian evaluation costs from Python, each route, at state ``x``;
    next to the cost inside CVODES (its own statistics). Also returns the buffer route's
    ``(RHS, Jacobian)`` cost per scipy side."""
    t = float(prob.t_grid[-1])
    n = x.size
    table = Table(
        f"Cost of one evaluation ({prob.name}, state at the end of the horizon; from "
        f"Python: best of 5 x {cfg.call_number:,} calls)",
        ["route", "RHS", "Jacobian (dense 22x22)", "same values as the DM call"])
    costs: dict[str, tuple[float, float]] = {}
    routes: list[tuple[str, Any]] = []
    if "interpreted" in funcs:
        routes.append(("interpreted", funcs["interpreted"]))
    if "compiled" in funcs:
        routes.append(("compiled", funcs["compiled"]))

    def best(call: Callable[[], Any]) -> float:
        return min(timeit.repeat(call, number=cfg.call_number, repeat=5)) / cfg.call_number

    for label, sf in routes:
        dm_rhs = lambda f=sf.rhs: f(t, x, prob.p).full()  # noqa: E731
        dm_jac = lambda f=sf.jac: f(t, x, prob.p).full()  # noqa: E731
        buf_rhs = BufferCall(sf.rhs, prob.p, (n,))
        buf_jac = BufferCall(sf.jac, prob.p, (n, n))
        same = (np.array_equal(buf_rhs(t, x), dm_rhs().ravel())
                and np.array_equal(buf_jac(t, x), dm_jac()))
        table.rows.append([f"{label}, DM call `f(t, x, p).full()`", fmt_s(best(dm_rhs)),
                           fmt_s(best(dm_jac)), "-"])
        costs[label] = (best(lambda b=buf_rhs: b(t, x)), best(lambda b=buf_jac: b(t, x)))
        table.rows.append([f"{label}, `Function.buffer()` (used by every scipy side)",
                           fmt_s(costs[label][0]), fmt_s(costs[label][1]),
                           "bit-identical" if same else "DIFFERENT"])
    for label, st in cvodes_stats.items():
        short = label.removesuffix(" (project default; reference)")
        table.rows.append([f"inside {short} (`t_wall_*F` / evaluations)",
                           fmt_s(st["t_rhs"] / st["rhs"]) if st["rhs"] else "-",
                           fmt_s(st["t_jac"] / st["jac"]) if st["jac"] > 0 else "-", "-"])
    return table, costs


def scipy_call_share(cfg: Config, times: dict[str, list[float]], last: dict[str, Any],
                     costs: dict[str, tuple[float, float]]) -> str:
    """Note: per scipy method with the analytic Jacobian, the wall per step and the part
    of it spent in the CasADi calls (counted calls x the buffer cost of one call)."""
    parts = []
    for method in cfg.methods:
        for side in ("compiled", "interpreted"):
            label = scipy_label(method, side)
            if label not in times or side not in costs:
                continue
            stats = last[label][1]
            wall = median(times[label])
            in_calls = stats["rhs"] * costs[side][0] + stats["jac"] * costs[side][1]
            parts.append(f"{method} {side} {fmt_s(wall / stats['steps'])} per step, "
                         f"{fmt_s(in_calls / stats['steps'])} ({in_calls / wall:.0%}) of it "
                         "in the RHS/Jacobian calls")
    return "; ".join(parts)


# --------------------------------------------------------------------------------------
# the section
# --------------------------------------------------------------------------------------
@dataclass
class Findings:
    """What the verdicts are made of, per preset."""

    speed: dict[str, float]            # preset -> fastest scipy wall / reference wall
    fastest: dict[str, str]            # preset -> label of the fastest scipy side
    fastest_dev: dict[str, float]      # preset -> its dev vs the reference
    worst_dev: dict[str, float]        # preset -> worst dev of any scipy side
    worst_rms: dict[str, float]        # preset -> worst RMS dev of any scipy side
    variants: dict[str, list[float]]   # CVODES side -> fastest scipy / that side, per preset


def _body(section: Section, cfg: Config) -> None:
    from enginehealth.model.engine import EngineModel

    EngineModel()
    why = compile_status()
    if why:
        section.notes.append(f"compilation unavailable here ({why}): every 'compiled' row "
                             "ran in CasADi's interpreter")
    with private_compile_cache("bench_integrators_"):
        findings = _measure(section, cfg)
        study: dict[tuple[float, float], tuple] = {}
        if cfg.tolerance_study:
            study_table, study = _tolerance_study(cfg)
            section.tables.append(study_table)
    if cfg.chaining:
        _chaining_body(section, cfg)
    _verdicts(section, cfg, findings, study)


# --------------------------------------------------------------------------------------
# chaining one-cycle calls vs one whole-grid call (issue 14)
# --------------------------------------------------------------------------------------
CHAIN_TIGHT = (1e-11, 1e-8)


def whole_grid_integrator(model: Any, settings: Any, name: str) -> Any:
    """The arrangement ``simulate()`` used before issue 14: CVODES over the whole grid of
    ``warmup + cycles`` cycles in one call, the same cycle-time ODE (``t = s T``),
    compiled through :func:`enginehealth.model.compiled.compiled` (entry ``name``)."""
    import casadi as ca

    from enginehealth.cycle import cycle_period_s
    from enginehealth.model.compiled import compiled, fingerprint
    from enginehealth.model.runtime import cvodes_options

    _, x, p = model.rhs.sx_in()
    s = ca.SX.sym("s")
    period = cycle_period_s(p[model.index("rpm")])
    ode = period * model.rhs(s * period, x, p)
    n = (settings.warmup_cycles + settings.cycles) * settings.samples_per_cycle
    grid = np.arange(1, n + 1) / settings.samples_per_cycle

    def build(jit_options: dict[str, Any]) -> Any:
        return ca.integrator("bench_whole_grid", "cvodes", {"t": s, "x": x, "p": p, "ode": ode},
                             0.0, grid, {**jit_options, **cvodes_options(settings)})

    key = fingerprint("benchmarks-whole-grid-1",
                      ca.Function("f", [s, x, p], [ode]).serialize(), settings.key())
    return compiled(name, key, build)


def _entries(cache: str, prefix: str) -> set[Any]:
    from pathlib import Path

    return set(Path(cache).glob(f"{prefix}-*"))


def _entry_mb(entries: set[Any]) -> float:
    return sum(f.stat().st_size for d in entries for f in d.iterdir() if f.is_file()) / 1e6


class _CpuTimed:
    """A callable that records the CPU time of each call (``time.process_time``: this
    process only, so the other users of a shared machine disturb it less than wall)."""

    def __init__(self, func: Callable[[], Any]) -> None:
        self.func, self.cpu = func, []

    def __call__(self) -> Any:
        start = time.process_time()
        out = self.func()
        self.cpu.append(time.process_time() - start)
        return out


def iso_rms_of_states(model: Any, settings: Any, p: np.ndarray, xf: np.ndarray,
                      rpm: float) -> dict[str, float]:
    """ISO RMS [mm/s] per component over the kept cycles of states ``xf`` (no x0)."""
    from enginehealth import COMPONENTS
    from enginehealth.signals.metrics import velocity_rms

    n = settings.samples_per_cycle
    first = settings.warmup_cycles * n
    keep = xf[:, first - 1:first - 1 + settings.cycles * n] if first else np.hstack(
        [np.zeros((xf.shape[0], 1)), xf[:, :settings.cycles * n - 1]])
    fs = n * rpm / 120.0
    t = (first + np.arange(keep.shape[1])) / fs
    rows = [model.output_index[f"{c}_velocity_mm_s"] for c in COMPONENTS]
    v = np.asarray(model.outputs.map(keep.shape[1], "serial")(t, keep, p))[rows]
    return {c: velocity_rms(v[i], fs, rpm) for i, c in enumerate(COMPONENTS)}


def _rms_dev(a: dict[str, float], b: dict[str, float]) -> float:
    return max(abs(a[c] / b[c] - 1.0) for c in b)


def _chaining_body(section: Section, cfg: Config) -> None:
    """The chaining table, in its own private compile cache (entry sizes are read there)."""
    with private_compile_cache("bench_chaining_") as cache:
        section.tables.append(_chaining_table(cfg, cache, section))


def _chaining_table(cfg: Config, cache: str, section: Section) -> Table:
    from enginehealth.model.runtime import Runtime
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import evaluate, integrate_cycles, scenario_vector

    table = Table(
        f"Chaining one-cycle calls (simulate) vs one whole-grid call, compiled, median of "
        f"{cfg.chaining_reps} alternating; ISO RMS dev = max over components |rms / rms_ref - 1|, "
        f"tight = reltol {fmt_tol(CHAIN_TIGHT[0])} / abstol {fmt_tol(CHAIN_TIGHT[1])}",
        ["grid", "preset", "whole: build, entry", "chained: build, entry",
         "whole CPU / wall", "chained CPU / wall", "chained / whole (CPU / wall)",
         "steps whole / chained", "RMS dev chained vs whole",
         "whole vs its tight", "chained vs its tight"])
    ratios: dict[str, list[float]] = {}
    worst: dict[str, float] = {}
    for label, warmup, cycles, samples in cfg.chaining:
        settings = SimulationSettings(cycles=cycles, warmup_cycles=warmup,
                                      samples_per_cycle=samples)
        rt = Runtime()
        model = rt.model()
        name = f"bench_whole_{label}"
        build_whole = partial(whole_grid_integrator, model, settings, name)
        t_first, _ = timed(build_whole)
        t_load, whole = timed(build_whole)
        whole_mb = _entry_mb(_entries(cache, name))
        before = _entries(cache, "engine_cycles")
        c_first, _ = timed(partial(Runtime().integrator, settings))
        c_load, _ = timed(partial(rt.integrator, settings))
        new = _entries(cache, "engine_cycles") - before
        chained_entry = (f"new entry {_entry_mb(new):.1f} MB" if new else
                         "no new entry (an earlier grid's)")
        tight = SimulationSettings(cycles=cycles, warmup_cycles=warmup,
                                   samples_per_cycle=samples, reltol=CHAIN_TIGHT[0],
                                   abstol=CHAIN_TIGHT[1])
        whole_tight = (whole_grid_integrator(model, tight, f"{name}_tight")
                       if cfg.chaining_tight else None)
        for preset in cfg.chaining_presets:
            say(f"integrators: chaining, {label} grid, {preset}")
            sc = PRESETS[preset]
            p = scenario_vector(model, sc)
            x0 = np.zeros(len(model.state_names))
            funcs = {"whole": _CpuTimed(partial(evaluate, whole, {"x0": x0, "p": p}, "xf")),
                     "chained": _CpuTimed(partial(integrate_cycles, rt, settings, p, x0))}
            times, last = alternate(funcs, cfg.chaining_reps)
            t_w, t_c = median(times["whole"]), median(times["chained"])
            cpu_w, cpu_c = median(funcs["whole"].cpu), median(funcs["chained"].cpu)
            rms_w = iso_rms_of_states(model, settings, p, last["whole"][0], sc.rpm)
            rms_c = iso_rms_of_states(model, settings, p, last["chained"][0], sc.rpm)
            dev = _rms_dev(rms_c, rms_w)
            tight_w = tight_c = "-"
            if whole_tight is not None:
                ref_w = iso_rms_of_states(model, tight, p,
                                 evaluate(whole_tight, {"x0": x0, "p": p}, "xf")[0], sc.rpm)
                ref_c = iso_rms_of_states(model, tight, p, integrate_cycles(rt, tight, p, x0)[0],
                                 sc.rpm)
                tight_w, tight_c = fmt_e(_rms_dev(rms_w, ref_w)), fmt_e(_rms_dev(rms_c, ref_c))
                worst["tight references apart"] = max(worst.get("tight references apart", 0.0),
                                                      _rms_dev(ref_c, ref_w))
            ratios.setdefault(label, []).append(cpu_c / cpu_w)
            worst[label] = max(worst.get(label, 0.0), dev)
            table.rows.append([
                f"{label} ({warmup} + {cycles} x {samples})", preset,
                f"{fmt_build(t_first, t_load)}, {whole_mb:.1f} MB",
                f"{fmt_build(c_first, c_load)}, {chained_entry}",
                f"{fmt_s(cpu_w)} / {fmt_s(t_w)}", f"{fmt_s(cpu_c)} / {fmt_s(t_c)}",
                f"{fmt_x(cpu_c / cpu_w)} / {fmt_x(t_c / t_w)}",
                f"{last['whole'][1]['nsteps']} / {last['chained'][1]['nsteps']}", fmt_e(dev),
                tight_w, tight_c])
    for label, values in ratios.items():
        section.notes.append(
            f"chaining, {label} grid: chained / whole-grid CPU time {min(values):.2f}-"
            f"{max(values):.2f}x (median {median(values):.2f}x); largest ISO RMS deviation "
            f"between them {worst[label]:.1e}")
    if "tight references apart" in worst:
        section.notes.append(
            "chaining: the two arrangements' tight-tolerance runs agree to "
            f"{worst['tight references apart']:.1e} in ISO RMS (the same ODE solution)")
    return table


def run_chaining(quick: bool = False) -> Section:
    """Only the chaining study (``python -m benchmarks.integrators cycles [--quick]``)."""
    cfg = QUICK if quick else FULL
    return run_section("1b. Integrator: one-cycle calls chained vs one whole-grid call",
                       lambda s: _chaining_body(s, cfg))


def _measure(section: Section, cfg: Config) -> Findings:
    """Every preset, alternating all sides; fills the tables."""
    table = Table(
        f"Integrator wall time per preset ({cfg.cycles:g} cycle from rest, "
        f"{cfg.samples_per_cycle} samples/cycle, reltol {fmt_tol(DEFAULT_TOL[0])}, abstol "
        f"{fmt_tol(DEFAULT_TOL[1])}, CVODES method "
        f"{METHOD_NAMES.get(default_method(), default_method())} (the project's default) "
        f"unless named, median of {cfg.reps}; ratios against CVODES compiled, loaded from "
        "the cache)",
        ["preset", "side", "build", "wall", "vs CVODES", "steps", "wall per step",
         "RHS evals", "Jac evals",
         "dev vs CVODES", "RMS dev vs CVODES", "dev vs tight ref"])
    profile = Table("CVODES per-step cost (from CVODES stats, last timed call)",
                    ["preset", "side", "simulated", "steps", "steps per simulated s",
                     "wall per step", "RHS (t_wall_daeF)", "Jacobian (t_wall_jacF)",
                     "rest (CVODES, output)", "real-time factor"])
    say("integrators: building the scipy sides' functions")
    sfuncs = scipy_functions(cfg)
    cycle: tuple[Any, str] | None = None
    if cfg.cycle_time and float(cfg.cycles).is_integer() and cfg.cycles >= 1:
        say("integrators: the project's cycle-time integrator")
        cycle = cycle_integrator(cfg)
    found = Findings({}, {}, {}, {}, {}, {})
    call_table: Table | None = None
    for name in cfg.presets:
        say(f"integrators: {name}")
        prob = make_problem(name, cfg)
        ref_x = cvodes_runner(time_integrator(prob, *TIGHT, compile_it=False)[0], prob)()[0]
        ref_v = prob.velocity(ref_x)
        sides: dict[str, tuple[str | None, bool]] = {
            REFERENCE: (None, True), INTERPRETED: (None, False)}
        if cfg.other_methods:
            for method in other_methods():
                sides[f"CVODES {METHOD_NAMES.get(method, method)}, compiled"] = (method, True)
                sides[f"CVODES {METHOD_NAMES.get(method, method)}, interpreted"] = (
                    method, False)
        funcs: dict[str, Callable[[], Any]] = {}
        build: dict[str, str] = {}
        for label, (method, comp) in sides.items():
            integ, build[label] = time_integrator(prob, method=method, compile_it=comp)
            funcs[label] = cvodes_runner(integ, prob)
        if cycle is not None:
            label = "CVODES cycle time (simulate's integrator, compiled)"
            funcs[label], build[label] = cvodes_runner(cycle[0], prob), cycle[1]
        for method in cfg.methods:
            for side in cfg.scipy_sides:
                label = scipy_label(method, side)
                funcs[label] = scipy_runner(prob, method, sfuncs[side])
                build[label] = sfuncs[side].build
        times, last = alternate(funcs, cfg.reps)
        t_ref = median(times[REFERENCE])
        v_cv = prob.velocity(last[REFERENCE][0])
        scipy_t = {k: median(v) for k, v in times.items() if k.startswith("scipy")}
        fastest = min(scipy_t, key=scipy_t.__getitem__)
        found.speed[name] = scipy_t[fastest] / t_ref
        found.fastest[name] = fastest
        for label, samples in times.items():
            x, stats = last[label]
            t_med = median(samples)
            v = prob.velocity(x)
            dev_cv, rms_cv = deviation(v, v_cv), rms_deviation(v, v_cv)
            if label.startswith("scipy"):
                found.worst_dev[name] = max(found.worst_dev.get(name, 0.0), dev_cv)
                found.worst_rms[name] = max(found.worst_rms.get(name, 0.0), rms_cv)
                if label == fastest:
                    found.fastest_dev[name] = dev_cv
            elif label != REFERENCE:
                found.variants.setdefault(label, []).append(scipy_t[fastest] / t_med)
            table.rows.append([
                name, label, build[label], fmt_s(t_med), fmt_x(t_med / t_ref),
                stats["steps"], fmt_s(t_med / stats["steps"]), stats["rhs"], stats["jac"],
                "-" if label == REFERENCE else fmt_e(dev_cv),
                "-" if label == REFERENCE else fmt_e(rms_cv), fmt_e(deviation(v, ref_v))])
        cv_stats = {}
        for label in (REFERENCE, INTERPRETED):
            st = last[label][1]
            cv_stats[label] = st
            t_last = times[label][-1]  # the call the stats belong to
            rest = t_last - st["t_rhs"] - st["t_jac"]
            profile.rows.append([
                name, label.removesuffix(" (project default; reference)"),
                f"{prob.simulated_s * 1e3:.1f} ms", st["steps"],
                f"{st['steps'] / prob.simulated_s:,.0f}", fmt_s(t_last / st["steps"]),
                f"{fmt_s(st['t_rhs'])} ({st['t_rhs'] / t_last:.0%}; "
                f"{fmt_s(st['t_rhs'] / st['rhs'])}/eval)",
                f"{fmt_s(st['t_jac'])} ({st['t_jac'] / t_last:.0%})",
                f"{fmt_s(rest)} ({rest / t_last:.0%})",
                f"{prob.simulated_s / median(times[label]):.2f}"])
        if call_table is None:
            call_table, costs = call_cost_table(cfg, prob, last[REFERENCE][0][:, -1],
                                                sfuncs, cv_stats)
            section.notes.append(f"scipy's cost per step ({name}, wall / accepted steps): "
                                 + scipy_call_share(cfg, times, last, costs)
                                 + "; the rest is `solve_ivp`'s own per-step work "
                                   "(Python, and LSODA's Fortran).")
    section.tables += [table, profile]
    if call_table is not None:
        section.tables.append(call_table)
    return found


def _tolerance_study(cfg: Config) -> tuple[Table, dict[tuple[float, float], tuple]]:
    """medium-rpm at tighter tolerances: compiled CVODES vs every scipy method with the
    compiled RHS + Jacobian; returns the table and ``{(rtol, atol): (speed ratio of the
    fastest scipy method, its deviation from CVODES, its name)}``."""
    say("integrators: tolerance study")
    prob = make_problem("medium-rpm", cfg)
    sfuncs = scipy_functions(dataclasses.replace(cfg, scipy_sides=("compiled",)))
    ref = time_integrator(prob, *STUDY_REF, compile_it=False)[0]
    ref_v = prob.velocity(cvodes_runner(ref, prob)()[0])
    table = Table(
        f"Tolerance study, medium-rpm ({cfg.cycles:g} cycle; CVODES compiled vs scipy with "
        f"compiled RHS + Jacobian, every method, median of 2; ref = CVODES at reltol "
        f"{fmt_tol(STUDY_REF[0])}, abstol {fmt_tol(STUDY_REF[1])})",
        ["reltol / abstol", "CVODES wall", "CVODES steps", "scipy walls", "fastest scipy",
         "fastest / CVODES", "CVODES dev vs ref", "scipy dev vs ref", "scipy vs CVODES dev",
         f"verdict (>= {SPEED_TARGET:g}x, <= {fmt_tol(AGREEMENT_TARGET)})"])
    out: dict[tuple[float, float], tuple] = {}
    for rtol, atol in cfg.tolerance_study:
        say(f"integrators: tolerance study {fmt_tol(rtol)} / {fmt_tol(atol)}")
        integ, _build = time_integrator(prob, rtol, atol)
        funcs = {"CVODES": cvodes_runner(integ, prob)}
        for method in cfg.methods:
            funcs[method] = scipy_runner(prob, method, sfuncs["compiled"], rtol, atol)
        times, last = alternate(funcs, 2)
        t_cv = median(times["CVODES"])
        walls = {m: median(times[m]) for m in cfg.methods}
        best = min(walls, key=walls.__getitem__)
        v_cv, v_sp = prob.velocity(last["CVODES"][0]), prob.velocity(last[best][0])
        ratio, dev = walls[best] / t_cv, deviation(v_sp, v_cv)
        out[(rtol, atol)] = (ratio, dev, best)
        verdict = (f"{'met' if ratio >= SPEED_TARGET else 'MISSED'} / "
                   f"{'met' if dev <= AGREEMENT_TARGET else 'MISSED'}")
        table.rows.append([f"{fmt_tol(rtol)} / {fmt_tol(atol)}", fmt_s(t_cv),
                           last["CVODES"][1]["steps"],
                           ", ".join(f"{m} {fmt_s(w)}" for m, w in walls.items()), best,
                           fmt_x(ratio), fmt_e(deviation(v_cv, ref_v)),
                           fmt_e(deviation(v_sp, ref_v)), fmt_e(dev), verdict])
    return table, out


def _verdicts(section: Section, cfg: Config, found: Findings,
              study: dict[tuple[float, float], tuple]) -> None:
    tol = tol_text(*DEFAULT_TOL)
    worst_speed = min(found.speed, key=found.speed.__getitem__)
    speed = found.speed[worst_speed]
    worst_agree = max(found.fastest_dev, key=found.fastest_dev.__getitem__)
    dev = found.fastest_dev[worst_agree]
    fastest = sorted({found.fastest[p].removeprefix("scipy ") for p in found.fastest})
    section.target(f"{tol}: CVODES >= {SPEED_TARGET:g}x faster than the fastest scipy "
                   "method (worst preset)",
                   f"{fmt_x(speed)} ({worst_speed}; fastest: {'; '.join(fastest)})",
                   speed >= SPEED_TARGET)
    section.target(f"{tol}: the fastest scipy method agrees with CVODES within "
                   f"{fmt_tol(AGREEMENT_TARGET)} relative (worst preset)",
                   f"{fmt_e(dev)} ({worst_agree})", dev <= AGREEMENT_TARGET)
    section.target(f"{tol}: issue target (both)", f"{fmt_x(speed)}, {fmt_e(dev)}",
                   speed >= SPEED_TARGET and dev <= AGREEMENT_TARGET)
    if TIGHT in study:
        ratio, tdev, best = study[TIGHT]
        tight = f"{tol_text(*TIGHT)} (medium-rpm)"
        section.target(f"{tight}: CVODES >= {SPEED_TARGET:g}x faster than the fastest "
                       "scipy method", f"{fmt_x(ratio)} (fastest: {best}, compiled)",
                       ratio >= SPEED_TARGET)
        section.target(f"{tight}: the fastest scipy method agrees within "
                       f"{fmt_tol(AGREEMENT_TARGET)} relative", fmt_e(tdev),
                       tdev <= AGREEMENT_TARGET)
        section.target(f"{tight}: issue target (both)", f"{fmt_x(ratio)}, {fmt_e(tdev)}",
                       ratio >= SPEED_TARGET and tdev <= AGREEMENT_TARGET)
    else:
        section.target(f"{tol_text(*TIGHT)}: issue target (not run)", "-", None)
    for label, ratios in found.variants.items():
        r = min(ratios)
        section.target(f"{tol}: same speed target, CVODES side = "
                       f"{label.removeprefix('CVODES ')}", fmt_x(r), r >= SPEED_TARGET)
    section.notes += [
        f"{tol}: worst agreement of *any* scipy side with CVODES "
        f"{fmt_e(max(found.worst_dev.values()))}; velocity RMS (what the scoring uses) of "
        f"every scipy run within {fmt_e(max(found.worst_rms.values()))} relative.",
        "Every side integrates the same ODE (physical time, from rest) on the same output "
        "grid with the same tolerances"
        + ("; the cycle-time row is `simulate()`'s own integrator, whose ODE is the same "
           "one with time scaled by the cycle period." if cfg.cycle_time else "."),
        "`wall` is the integration call only. `build`: `compile / load` = first build "
        "through `enginehealth.model.compiled.compiled` into the section's empty private "
        "cache (code generation + gcc) / the same call again, loading the entry (what "
        "every later process pays); the timed Function is the loaded one. For scipy "
        "compiled sides it is the RHS and the Jacobian together, once for all presets.",
        "CVODES rows are called through `simulate.evaluate` (buffer API, as `simulate()` "
        "does); scipy rows call the CasADi functions through `Function.buffer()` (see the "
        "per-call cost table). scipy RHS evals count every RHS call (finite-difference "
        "Jacobian columns included); steps are accepted steps counted in `_step_impl`.",
        "`dev` = max over the five component velocities of max|v - v_ref| / max|v_ref| on "
        "the output grid; `RMS dev` = max over components of |rms(v) - rms(v_ref)| / "
        f"rms(v_ref); tight ref = CVODES at {tol_text(*TIGHT)}.",
    ]


def run(quick: bool = False) -> Section:
    """Run the section (``quick``: one preset, 0.1 cycle, LSODA only, 2 repetitions)."""
    cfg = QUICK if quick else FULL
    return run_section(TITLE, lambda s: _body(s, cfg))


def main(argv: list[str] | None = None) -> None:
    """``python -m benchmarks.integrators [cycles] [--quick]`` (``cycles``: only the
    chaining study)."""
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    if "cycles" in args:
        args.remove("cycles")
        section_main(__doc__, run_chaining, args)
    else:
        section_main(__doc__, run, args)


if __name__ == "__main__":
    main()
