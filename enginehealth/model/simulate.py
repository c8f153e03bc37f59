"""CVODES simulation of scenarios: one integrator for all, one cycle per call.

The engine equations are integrated in *cycle time* ``s = t / T_cycle`` (``T_cycle =
120 / rpm``), so one CVODES integrator with one output grid of ``samples_per_cycle``
points per 720-degree cycle serves every speed: a scenario changes ``p`` only. The
samples are uniform in time for each scenario, at ``fs = samples_per_cycle * rpm / 120``
(32 kHz at 1600 rpm with the default 2400 samples per cycle, i.e. 0.3 deg).

The integrator covers one cycle and takes the cycle index as a parameter
(:func:`enginehealth.model.runtime.build_cycle_integrator`); :func:`integrate_cycles`
chains ``warmup_cycles + cycles`` calls, each from the state the previous one ended
in. The compiled integrator therefore does not depend on the run's length: one
cache entry serves every ``cycles`` / ``warmup_cycles`` (issue 14). Chaining instead of
one whole-grid call restarts CVODES at each cycle start; measured
(``python -m benchmarks.integrators cycles``), that changes the step count by under
1 % and the results at the integrator-tolerance level only (docs/integration.md).

The integrator and the output function are compiled to C and cached on disk when a C
compiler is available (:mod:`enginehealth.model.compiled`: same bits as CasADi's
interpreter, about 2x faster), and evaluated straight into numpy arrays.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import casadi as ca
import numpy as np

from enginehealth import COMPONENTS
from enginehealth.cycle import cycle_period_s
from enginehealth.errors import SolverError
from enginehealth.model import trajectories
from enginehealth.model.engine import EngineModel
from enginehealth.model.friction import cycle_performance, operating_friction
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.result import SimulationResult
from enginehealth.model.runtime import RESULT_OUTPUTS, Runtime, cvodes_options
from enginehealth.model.scenarios import Scenario
from enginehealth.model.settings import SimulationSettings
from enginehealth.parallel import interrupts_held, map_with_runtime

#: CVODES statistics :func:`integrate_cycles` sums over its calls.
CVODES_COUNTERS = ("nsteps", "nfevals", "nlinsetups")


def integrate_cycles(runtime: Runtime, settings: SimulationSettings, p: np.ndarray,
                     x0: np.ndarray | None = None, *, keep: bool = False
                     ) -> tuple[np.ndarray, dict[str, int]]:
    """States at every sample of ``warmup_cycles + cycles`` cycles from ``x0``.

    One call of the one-cycle integrator per cycle ``k = 0, 1, ...`` with parameters
    ``(p, k)``, each from the last state of the cycle before. With ``keep`` the result
    is read from the trajectory cache when it holds it, and kept there when not
    (:mod:`enginehealth.model.trajectories`; the same bits either way): for runs that
    recur (baselines, signature and fault-size libraries, presets, sweep points), not
    for one-off trial points of a fit.

    Parameters
    ----------
    runtime : Runtime
        Holds the integrator (:meth:`Runtime.integrator`).
    settings : SimulationSettings
        Grid, run length and tolerances.
    p : numpy.ndarray
        The model's parameter vector (:func:`scenario_vector`).
    x0 : numpy.ndarray, optional
        Scaled initial state at ``t = 0`` (zeros: rest deviations).

    Returns
    -------
    xf : numpy.ndarray
        Scaled states, shape ``(n_states, (warmup_cycles + cycles) * samples_per_cycle)``:
        column ``j`` at ``t = (j + 1) / fs`` (the initial state is not included).
    stats : dict
        CVODES counters summed over the cycles: ``nsteps``, ``nfevals``, ``nlinsetups``.

    Raises
    ------
    RuntimeError
        CasADi's, when CVODES fails (callers add what failed and a hint).
    """
    integrator = runtime.integrator(settings)
    model = runtime.model()
    n_states = len(model.state_names)
    x = np.zeros(n_states) if x0 is None else np.asarray(x0, dtype=float)
    n = settings.samples_per_cycle
    n_cycles = settings.warmup_cycles + settings.cycles
    key = None
    if keep:
        key = trajectories.trajectory_key(runtime.model_id(), settings.integrator_key(),
                                          n_cycles, p, x)
        found = trajectories.load(key, (n_states, n_cycles * n), CVODES_COUNTERS)
        if found is not None:
            return found
    xf = np.empty((n_states, n_cycles * n))
    totals = dict.fromkeys(CVODES_COUNTERS, 0)
    pk = np.append(np.asarray(p, dtype=float), 0.0)
    for k in range(n_cycles):
        pk[-1] = float(k)
        block, stats = evaluate(integrator, {"x0": x, "p": pk}, "xf")
        xf[:, k * n:(k + 1) * n] = block
        x = block[:, -1]
        for name in CVODES_COUNTERS:
            totals[name] += int(stats.get(name, 0))
    if key is not None:
        trajectories.save(key, xf, totals)
    return xf, totals


def integrate_time(p: np.ndarray, t_grid: np.ndarray,
                   settings: SimulationSettings | None = None,
                   x0: np.ndarray | None = None, *,
                   model: EngineModel | None = None) -> np.ndarray:
    """Integrate the model in physical time over ``t_grid`` [s] (first entry = start).

    For analytic tests and speed zero (``rpm = 0``), where cycle time is undefined.
    ``model`` defaults to a new production :class:`EngineModel`; tests pass
    ``EngineModel(test_knobs=True)`` (``p`` must then come from that model). Returns
    scaled states, shape (n_states, len(t_grid)).
    """
    settings = settings or SimulationSettings()
    model = model if model is not None else EngineModel()
    t, x, pp = model.rhs.sx_in()
    t_grid = np.asarray(t_grid, dtype=float)
    x0 = np.zeros(len(model.state_names)) if x0 is None else np.asarray(x0, dtype=float)
    f = ca.integrator("engine_time", "cvodes", {"t": t, "x": x, "p": pp,
                                                "ode": model.rhs(t, x, pp)},
                      float(t_grid[0]), t_grid[1:], cvodes_options(settings))
    try:
        with interrupts_held():  # a signal is raised after the call, not inside CVODES
            xf = np.array(f(x0=x0, p=p)["xf"])
    except RuntimeError as exc:
        raise SolverError(f"CVODES failed in a time-domain run: {_short(exc)}; hint: loosen "
                          "reltol/abstol or raise max_num_steps") from None
    return np.hstack([x0[:, None], xf])


def evaluate(function: ca.Function, args: dict[str, np.ndarray], output: str
              ) -> tuple[np.ndarray, dict[str, Any]]:
    """Evaluate ``function`` with numpy arrays in and out, through CasADi's buffer API.

    The usual call converts every entry to and from DM (~0.03 s per million entries,
    a fifth of a simulation); here CasADi reads and writes the arrays' memory directly.
    Arguments not given are zero. Returns ``output`` as a (rows, columns) array and the
    evaluation's statistics (``Function.stats``). SIGINT and SIGTERM are held during the
    call (:func:`~enginehealth.parallel.interrupts_held`): their handler raises when it
    returns, never inside CVODES, whose failure it would otherwise become.
    """
    buffer, run = function.buffer()
    held = []  # the buffer only points at the arrays: keep them alive until run()
    for name, value in args.items():
        data = np.asfortranarray(value, dtype=float)  # CasADi stores column by column
        if data.size != function.nnz_in(name):
            raise ValueError(f"{function.name()}: input {name!r} has {data.size} entries, "
                             f"expected {function.nnz_in(name)}")
        held.append(data)
        buffer.set_arg(function.index_in(name), memoryview(data.T.reshape(-1)))
    rows, columns = function.size_out(output)
    result = np.empty((columns, rows))  # C order of the transpose = column-major matrix
    buffer.set_res(function.index_out(output), memoryview(result.reshape(-1)))
    with interrupts_held():  # SIGINT / SIGTERM raise after the call, not inside CVODES
        run()
    return result.T, buffer.stats()


def _short(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[-1] if text else type(exc).__name__


def scenario_vector(model: EngineModel, scenario: Scenario,
                    params: ParameterSet | None = None) -> np.ndarray:
    """Numeric ``p`` of ``scenario``: its engine parameters (``params`` with its factors),
    its operating point and fault excitation, and the friction torque on the crank at its
    speed and load (:func:`friction.operating_friction`: Chen-Flynn FMEP less the camshaft
    drag, which acts on the camshaft)."""
    engine = scenario.parameters(params or ParameterSet.default())
    losses = operating_friction(engine, scenario.rpm, scenario.load)
    return model.parameter_vector(engine, **scenario.operating(),
                                  friction_torque_n_m=losses.crank_torque_n_m)


def simulate(scenario: Scenario, params: ParameterSet | None = None,
             settings: SimulationSettings | None = None,
             runtime: Runtime | None = None) -> SimulationResult:
    """Simulate one scenario and return its steady-state cycles.

    Parameters
    ----------
    scenario : Scenario
        Operating point and faults.
    params : ParameterSet, optional
        Engine parameters (the defaults).
    settings : SimulationSettings, optional
        Integrator and output settings (the defaults).
    runtime : Runtime, optional
        Built model and compiled functions to reuse; a new one (which builds or loads
        them, ~0.15 s with a warm compile cache) by default.

    Raises
    ------
    SolverError
        When CVODES fails; the message names the scenario and suggests a fix.
    """
    settings = settings or SimulationSettings()
    runtime = runtime if runtime is not None else Runtime()
    model = runtime.model()
    p = scenario_vector(model, scenario, params)
    x0 = np.zeros(len(model.state_names))
    runtime.integrator(settings)  # built or loaded outside the timed integration
    start = time.perf_counter()
    try:
        xf, stats = integrate_cycles(runtime, settings, p, x0, keep=True)
    except RuntimeError as exc:
        raise SolverError(
            f"scenario {scenario.name!r}: CVODES failed ({_short(exc)}); hint: raise "
            "max_num_steps, loosen reltol/abstol, or check the scenario's parameters "
            "(very stiff contacts or a tiny backlash smoothing make the problem harder)"
        ) from None
    wall = time.perf_counter() - start
    n_keep = settings.cycles * settings.samples_per_cycle
    first = settings.warmup_cycles * settings.samples_per_cycle
    # keep samples [first, first + n_keep) of (x0, xf): whole cycles from firing TDC
    xk = xf[:, first - 1:first - 1 + n_keep] if first else np.hstack(
        [x0[:, None], xf[:, :n_keep - 1]])
    period = cycle_period_s(scenario.rpm)
    fs = settings.samples_per_cycle / period
    # absolute time of the kept samples; reported time restarts at 0 at the first kept one
    t_abs = (first + np.arange(n_keep)) / fs
    n = settings.samples_per_cycle
    outputs = runtime.outputs_map(n)
    y = np.ascontiguousarray(np.hstack([
        evaluate(outputs, {"t": t_abs[k:k + n], "x": xk[:, k:k + n], "p": p}, "y")[0]
        for k in range(0, n_keep, n)]))
    row = {name: y[i] for i, name in enumerate(RESULT_OUTPUTS)}
    performance = cycle_performance(scenario.parameters(params or ParameterSet.default()),
                                    scenario.rpm, scenario.load, row["crank_deg"],
                                    row["cylinder_pressure_pa"], n)
    return SimulationResult(
        scenario=scenario.name, rpm=scenario.rpm, fs_hz=fs,
        t_s=np.arange(n_keep) / fs,
        crank_deg=row["crank_deg"],
        velocity_mm_s={c: row[f"{c}_velocity_mm_s"] for c in COMPONENTS},
        displacement_m={c: row[f"{c}_displacement_m"] for c in COMPONENTS},
        acceleration_m_s2={c: sensor_acceleration(row[f"{c}_velocity_mm_s"], fs)
                           for c in COMPONENTS},
        pressure_pa=row["cylinder_pressure_pa"],
        seed=scenario.seed,
        info={"wall_s": wall, "steps": int(stats.get("nsteps", -1)),
              "rhs_evals": int(stats.get("nfevals", -1)),
              # CVODES's own per-call count (CasADi's n_call_jacF accumulates over
              # buffer evaluations); one Jacobian per linear-solver setup
              "jacobian_evals": int(stats.get("nlinsetups", -1)),
              "simulated_s": (settings.warmup_cycles + settings.cycles) * period,
              "method": settings.method, "reltol": settings.reltol,
              "abstol": settings.abstol,
              "samples_per_cycle": settings.samples_per_cycle,
              "warmup_cycles": settings.warmup_cycles, "cycles": settings.cycles,
              # whole steady-state cycles: windowed metrics may wrap around the record
              "periodic": True,
              # friction.PERFORMANCE_COLUMNS, cycle means over the kept cycles
              "performance": performance},
    )


def sensor_acceleration(velocity_mm_s: np.ndarray, fs_hz: float) -> np.ndarray:
    """Acceleration [m/s^2] as an anti-aliased acquisition would record it.

    The model's instantaneous acceleration holds contact impacts (valve seating, slap,
    knock) far shorter than a sample; sampled point by point they alias into the ISO
    band. The derivative of the sampled velocity, taken in the frequency domain over the
    whole steady-state cycles (periodic), is band-limited to the Nyquist frequency like a
    data logger's signal behind its anti-alias filter, and integrates back to the
    velocity exactly.
    """
    n = velocity_mm_s.size
    spectrum = np.fft.rfft(velocity_mm_s * 1e-3)
    omega = 2.0 * np.pi * np.fft.rfftfreq(n, 1.0 / fs_hz)
    spectrum *= 1j * omega
    if n % 2 == 0:
        spectrum[-1] = 0.0  # the Nyquist bin has no defined derivative
    return np.fft.irfft(spectrum, n)


def _simulate_task(runtime: Runtime,
                   item: tuple[Scenario, ParameterSet | None, SimulationSettings]
                   ) -> SimulationResult:
    scenario, params, settings = item
    return simulate(scenario, params, settings, runtime)


def simulate_many(scenarios: Sequence[Scenario], params: ParameterSet | None = None,
                  settings: SimulationSettings | None = None, jobs: int | None = None,
                  progress: Callable[[SimulationResult], None] | None = None,
                  runtime: Runtime | None = None) -> list[SimulationResult]:
    """Simulate several scenarios in parallel across the cores.

    Results come back in the order of ``scenarios``; ``progress`` is called as each
    one is returned, in that order. ``jobs=1`` runs serially in this process. The
    runtime is prepared here first (the compile cache on disk is warm before workers
    load from it); workers receive it as an argument.
    """
    out = []
    for result in iter_simulations(scenarios, params, settings, jobs, runtime):
        out.append(result)
        if progress:
            progress(result)
    return out


def iter_simulations(scenarios: Sequence[Scenario], params: ParameterSet | None = None,
                     settings: SimulationSettings | None = None, jobs: int | None = None,
                     runtime: Runtime | None = None) -> Iterator[SimulationResult]:
    """:func:`simulate_many` as a stream: each result as soon as it is its turn."""
    settings = settings or SimulationSettings()
    runtime = (runtime if runtime is not None else Runtime()).prepare(settings)
    items = [(s, params, settings) for s in scenarios]
    yield from map_with_runtime(_simulate_task, items, runtime, jobs)
