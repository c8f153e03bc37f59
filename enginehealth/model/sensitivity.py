"""Forward parameter sensitivities of the steady engine cycle, from CVODES.

Calibration fits the model's uncertain parameters to an engine's records by Gauss-Newton
steps, which need ``d y / d theta``: how each sensor-equivalent velocity ``y`` moves
along the cycle when a parameter ``theta`` moves. Finite differences would cost one
simulation per parameter and carry the integrator's error into the difference; CVODES
integrates the sensitivity equations ``S' = (df/dx) S + df/dp`` beside the states, with
the Newton matrix it already has (CasADi's forward derivative of its ``integrator``).

What is computed (:func:`cycle_sensitivities`)
----------------------------------------------
* the states are warmed up from rest with the plain one-cycle integrator
  (:func:`~enginehealth.model.simulate.integrate_cycles`, ``warmup_cycles`` cycles);
* then ``SENSITIVITY_CYCLES`` cycles are integrated with the sensitivities, which start
  at zero: like the states' start-up transient, theirs decays with the engine's
  damping, and the last cycle is kept (checked against central differences of whole
  simulations in ``tests/test_calibration.py``);
* the velocities of the five components and their sensitivities come from the outputs'
  directional derivative ``dy = (dy/dx) S + (dy/dp) E`` at every sample of that cycle.

The seeds ``E`` (one column per direction) say which parameters move and in what unit:
column ``j`` holds ``theta_j`` at parameter ``j`` for a derivative with respect to
``log theta_j`` (a relative change), or 1 for an absolute one (an angle in degrees).

The sensitivity integrator for a number of directions is compiled and cached on disk
like the plain one (:mod:`enginehealth.model.compiled`; ~20 s the first time on a 2-core
machine, then ~0.1 s to load); interpreted it is about 9x slower.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from enginehealth import COMPONENTS
from enginehealth.cycle import cycle_period_s
from enginehealth.errors import SolverError
from enginehealth.model.compiled import compiled, fingerprint
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.runtime import (
    BUILD_VERSION,
    JIT_KEYS,
    Runtime,
    cvodes_options,
    cycle_ode,
)
from enginehealth.model.scenarios import Scenario
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import evaluate, integrate_cycles, scenario_vector

#: Cycles integrated with sensitivities after the plain warm-up; the last one is kept.
SENSITIVITY_CYCLES = 2
#: Directions of one compiled sensitivity integrator: more parameters take several calls.
DIRECTIONS = 8
#: Velocity outputs whose sensitivities are computed, in COMPONENTS order.
VELOCITY_OUTPUTS: tuple[str, ...] = tuple(f"{c}_velocity_mm_s" for c in COMPONENTS)

__all__ = [
    "DIRECTIONS",
    "SENSITIVITY_CYCLES",
    "CycleSensitivity",
    "cycle_sensitivities",
    "steady_cycle",
]


@dataclass(frozen=True)
class CycleSensitivity:
    """One steady 720-degree cycle of the sensor velocities and their sensitivities.

    Attributes
    ----------
    rpm : float
        Crank speed [rev/min].
    samples_per_cycle : int
        Samples of the cycle (from firing TDC, uniform in time).
    velocity_mm_s : dict[str, ndarray]
        Component -> velocity over the cycle, shape ``(samples_per_cycle,)`` [mm/s].
    sensitivity_mm_s : dict[str, ndarray]
        Component -> ``d velocity / d direction``, shape ``(samples_per_cycle,
        n_directions)`` [mm/s per unit of the direction's seed].
    directions : tuple[str, ...]
        The parameter of each direction.
    stats : dict[str, int]
        CVODES counters of the whole run (``nsteps``, ``nfevals``).
    """

    rpm: float
    samples_per_cycle: int
    velocity_mm_s: Mapping[str, np.ndarray]
    sensitivity_mm_s: Mapping[str, np.ndarray]
    directions: tuple[str, ...]
    stats: Mapping[str, int]


def _sensitivity_integrator(runtime: Runtime, settings: SimulationSettings) -> ca.Function:
    """One cycle of the states and :data:`DIRECTIONS` forward sensitivities, as one
    CVODES integrator of the augmented system ``x_a = (x, vec S)``, ``p_a = (p, k, vec
    E)``, ``x_a' = (f, vec((df/dx) S + (df/dp) E))`` (compiled and cached when possible).

    Why augmented rather than CasADi's derivative of the plain integrator (CVODES's own
    staggered sensitivities): that derivative cannot be saved once compiled (CasADi
    3.7: ``Assertion "!is_null()" failed`` in ``Function.save``), so every process
    would compile it anew (20-30 s); the augmented integrator is an ordinary one and is
    cached like the plain integrator. Measured on this 2-core machine at 1600 rpm: 0.35-0.46 s
    per cycle for 8 directions against ~0.06 s for a plain cycle (CVODES's own, when
    compiled in the process: ~0.5 s for 10). The error control covers the sensitivities
    too (they are states), which makes them as accurate as the states.
    """
    s, x, p, k, ode = cycle_ode(runtime.model())
    sx = ca.SX.sym("S", x.numel(), DIRECTIONS)
    sp = ca.SX.sym("E", p.numel(), DIRECTIONS)
    dode = ca.jtimes(ode, ca.vertcat(x, p), ca.vertcat(sx, sp))
    dae = {"t": s, "x": ca.vertcat(x, ca.vec(sx)), "p": ca.vertcat(p, k, ca.vec(sp)),
           "ode": ca.vertcat(ode, ca.vec(dode))}
    n = settings.samples_per_cycle
    grid = np.arange(1, n + 1) / n

    def build(jit_options: dict[str, Any]) -> ca.Function:
        return ca.integrator("engine_cycle_sensitivity", "cvodes", dae, 0.0, grid,
                             {**jit_options, **cvodes_options(settings)})

    if JIT_KEYS & set(settings.cvodes_options):
        return build({})
    ode_function = ca.Function("engine_cycle_ode", [s, x, p, k], [ode])
    return compiled(f"engine_sensitivity{DIRECTIONS}",
                    fingerprint(BUILD_VERSION, "sensitivity-augmented-1",
                                ode_function.serialize(), settings.integrator_key(),
                                str(DIRECTIONS)), build)


def _output_derivative(runtime: Runtime, n: int) -> ca.Function:
    """``(t, x, p, S, E) -> (y, dy)`` for the velocity outputs over ``n`` samples (the
    outputs' directional derivative along the state and parameter seeds)."""
    model = runtime.model()
    t, x, p = model.outputs.sx_in()
    rows = [model.output_index[name] for name in VELOCITY_OUTPUTS]
    y = model.outputs(t, x, p)[rows]
    sx = ca.SX.sym("S", x.numel(), DIRECTIONS)
    sp = ca.SX.sym("E", p.numel(), DIRECTIONS)
    dy = ca.jtimes(y, ca.vertcat(x, p), ca.vertcat(sx, sp))

    def build(options: dict[str, Any]) -> ca.Function:
        one = ca.Function("engine_velocity_derivative", [t, x, p, sx, sp], [y, dy],
                          ["t", "x", "p", "S", "E"], ["y", "dy"], options)
        return one.map("engine_velocity_derivative_map", "serial", n, [2, 4], [])

    key = fingerprint(BUILD_VERSION, "velocity-derivative-1", str(n), str(DIRECTIONS),
                      ca.Function("f", [t, x, p, sx, sp], [y, dy]).serialize())
    return compiled("engine_velocity_derivative", key, build)


def steady_cycle(scenario: Scenario, params: ParameterSet,
                 settings: SimulationSettings, runtime: Runtime) -> dict[str, np.ndarray]:
    """The velocities of one steady cycle without sensitivities (for trial steps):
    component -> ``(samples_per_cycle,)`` [mm/s], the same cycle
    :func:`cycle_sensitivities` keeps."""
    return cycle_sensitivities(scenario, params, (), settings, runtime).velocity_mm_s


def cycle_sensitivities(scenario: Scenario, params: ParameterSet,
                        directions: Mapping[str, float] | tuple[()],
                        settings: SimulationSettings, runtime: Runtime) -> CycleSensitivity:
    """One steady cycle of the sensor velocities and their forward sensitivities.

    Parameters
    ----------
    scenario : Scenario
        Operating point (a healthy engine: no scripted excitation is differentiated).
    params : ParameterSet
        The engine's parameters at which the derivatives are taken.
    directions : mapping of str to float
        Parameter name -> seed: ``d / d direction`` moves that parameter by ``seed``
        per unit (its value for a relative, log derivative; 1 for an absolute one).
        Empty: the cycle only, without sensitivities (one plain integration).
    settings : SimulationSettings
        Grid and tolerances (``warmup_cycles`` plain cycles precede the
        :data:`SENSITIVITY_CYCLES` with sensitivities; ``cycles`` is not used).
    runtime : Runtime
        Built model and integrators.

    Raises
    ------
    SolverError
        When CVODES fails; names the scenario.
    """
    model = runtime.model()
    names = tuple(directions)
    p = scenario_vector(model, scenario, params)
    n = settings.samples_per_cycle
    n_cycles = max(settings.warmup_cycles, 1)  # plain cycles before the sensitivity ones
    kept = n_cycles + SENSITIVITY_CYCLES - 1   # the cycle kept
    # without sensitivities the same cycles in one chain, with them the warm-up only
    run = replace(settings, cycles=1, warmup_cycles=kept if not names else n_cycles - 1)
    try:
        xw, stats = integrate_cycles(runtime, run, p)
    except RuntimeError as exc:
        raise SolverError(f"scenario {scenario.name!r}: CVODES failed in the warm-up of a "
                          f"sensitivity run ({str(exc).strip().splitlines()[-1]})") from None
    stats = dict(stats)
    if not names:  # the kept cycle from its first sample: the last state of the one before
        xs = np.hstack([xw[:, kept * n - 1:kept * n], xw[:, kept * n:(kept + 1) * n - 1]])
        return _result(runtime, scenario, p, xs, None, names, kept, settings, stats)
    x = xw[:, -1]
    velocities: dict[str, list[np.ndarray]] = {}
    sens: list[dict[str, np.ndarray]] = []
    for start in range(0, len(names), DIRECTIONS):
        chunk = names[start:start + DIRECTIONS]
        seeds = np.zeros((p.size, DIRECTIONS))
        for j, name in enumerate(chunk):
            seeds[model.index(name), j] = float(directions[name])
        xs, ss, more = _sensitivity_cycles(runtime, settings, p, x, seeds, n_cycles,
                                           scenario.name)
        stats = {k: stats[k] + int(more.get(k, 0)) for k in stats}
        res = _result(runtime, scenario, p, xs, (ss, seeds, len(chunk)), chunk, kept,
                      settings, stats)
        velocities = {c: res.velocity_mm_s[c] for c in COMPONENTS}
        sens.append(dict(res.sensitivity_mm_s))
    return CycleSensitivity(
        rpm=float(scenario.rpm), samples_per_cycle=n, velocity_mm_s=velocities,
        sensitivity_mm_s={c: np.hstack([s[c] for s in sens]) for c in COMPONENTS},
        directions=names, stats=stats)


def _sensitivity_cycles(runtime: Runtime, settings: SimulationSettings, p: np.ndarray,
                        x: np.ndarray, seeds: np.ndarray, first: int, name: str
                        ) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """States and state sensitivities of the kept cycle, shape ``(nx, n)`` and ``(nx, n,
    DIRECTIONS)``, each column at the cycle's samples from firing TDC on; the
    sensitivities start at zero at cycle ``first``."""
    f = runtime.derived(f"sensitivity {settings.integrator_key()}",
                        lambda: _sensitivity_integrator(runtime, settings))
    n = settings.samples_per_cycle
    nx = x.size
    xa = np.concatenate([x, np.zeros(nx * DIRECTIONS)])
    pa = np.concatenate([p, [0.0], seeds.ravel(order="F")])
    totals: dict[str, int] = {}
    for k in range(first, first + SENSITIVITY_CYCLES):
        pa[p.size] = float(k)
        try:
            block, st = evaluate(f, {"x0": xa, "p": pa}, "xf")
        except RuntimeError as exc:
            raise SolverError(f"scenario {name!r}: CVODES failed in a sensitivity run "
                              f"({str(exc).strip().splitlines()[-1]})") from None
        for key in ("nsteps", "nfevals"):
            totals[key] = totals.get(key, 0) + int(st.get(key, 0))
        if k < first + SENSITIVITY_CYCLES - 1:
            xa = block[:, -1]
    kept = np.hstack([xa[:, None], block[:, :-1]])  # the kept cycle, from its first sample
    xs = kept[:nx]
    ss = kept[nx:].reshape(DIRECTIONS, nx, n).transpose(1, 2, 0)  # vec(S): column-major
    return xs, ss, totals


def _result(runtime: Runtime, scenario: Scenario, p: np.ndarray, xs: np.ndarray,
            sens: tuple[np.ndarray, np.ndarray, int] | None, names: tuple[str, ...],
            cycle_index: int, settings: SimulationSettings, stats: dict[str, int]
            ) -> CycleSensitivity:
    """Velocities (and their sensitivities) at the kept cycle's samples, which start at
    firing TDC of cycle ``cycle_index``."""
    n = settings.samples_per_cycle
    period = cycle_period_s(scenario.rpm)
    t = (cycle_index + np.arange(n) / n) * period
    f = runtime.derived(f"velocity derivative {n}", lambda: _output_derivative(runtime, n))
    nx = xs.shape[0]
    if sens is None:
        ss = np.zeros((nx, n, DIRECTIONS))
        seeds = np.zeros((p.size, DIRECTIONS))
        used = 0
    else:
        ss, seeds, used = sens
    # the map takes the seeds of sample i as columns i*d .. i*d+d-1 and returns dy alike
    out = f(t=t[None, :], x=xs, p=p, S=ss.reshape(nx, n * DIRECTIONS), E=seeds)
    y = np.asarray(out["y"])
    dy = np.asarray(out["dy"]).reshape(len(COMPONENTS), n, DIRECTIONS)
    return CycleSensitivity(
        rpm=float(scenario.rpm), samples_per_cycle=n,
        velocity_mm_s={c: y[i] for i, c in enumerate(COMPONENTS)},
        sensitivity_mm_s={c: dy[i, :, :used] for i, c in enumerate(COMPONENTS)},
        directions=names, stats=stats)

