"""Linearised modes of the coupled engine at its running state, and their order crossings.

Operating point (the choice, and why)
-------------------------------------
The engine is a periodic system: its right-hand side depends on the crank angle through
the crank-slider lever ``g(phi)``, the con-rod angle and the cam lift, and on the state
through the contacts. Its modes are linearised about

* the **cycle-mean state** ``x_bar``: the mean of every state over the steady-state
  cycles of a simulation at that speed (the mean-state linearisation, the usual
  engineering approximation for the torsional and valve-train modes of a periodic
  machine: each contact is taken at its mean engagement, e.g. the gear mesh on its mean
  flank load, the valve train under its mean compression), and
* **frozen crank angles** ``phi_k`` on a uniform grid over the 720-degree cycle (the
  quasi-static points where the explicit angle dependence is evaluated). Every mode the
  model has lies far above the cycle frequency (rpm / 120 Hz, 7-22 Hz against 50 Hz and
  more), so the frozen-angle (adiabatic) eigenvalues are the right picture; averaging
  the Jacobian itself over the cycle would not be: the piston-crank coupling ``k_p g``
  averages to zero while ``k_p g^2`` does not, which would turn the piston's inertia
  on the crank into a spurious stiffness.

The Jacobian ``A = d rhs / d x`` comes from CasADi (``casadi.jacobian`` of
``EngineModel.rhs``, scaled states; ``S A S^-1`` in physical units has the same
eigenvalues). Its eigenvalues ``lambda`` give the natural frequency ``|lambda| / 2 pi``
[Hz] and the damping ratio ``-Re(lambda) / |lambda|``. Real eigenvalues (no oscillation:
a part free inside its clearance, e.g. the camshaft inside the gear backlash, has
``lambda = 0`` and ``-c / J``) are the rigid-body modes: they are separated out
(:attr:`RunningModes.rigid`).

Mode shape and participation: the physical eigenvector's rate entries ``v_i`` weighted
by the mass or inertia ``m_i`` of their degree of freedom give the modal kinetic energy
``m_i |v_i|^2``; its fraction per component (``State.subsystem``) is the participation,
and the position state with the largest share names the mode (``crank_twist``,
``intake_valve``, ...). A valve train's modes differ with its valve on the seat or open
(the seat contact is a spring only while closed): the name says ``(open)`` for the
angles where that valve is off its seat (lift above :data:`OPEN_LIFT_M`). A mode's frequency,
damping and participation are their means over the angles at which it exists
(``cycle_fraction`` of the cycle), with the spread (``frequency_min_hz``,
``frequency_max_hz``).

Orders are orders of the crank speed: order ``n`` is ``n`` events per crank revolution,
``f = n rpm / 60`` [Hz]; order 0.5 is once per 720-degree cycle (the firing frequency
of the single cylinder). A mode at ``f`` crosses order ``n`` at ``rpm = 60 f / n = f 120
/ (2 n)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
import pandas as pd

from enginehealth import COMPONENTS
from enginehealth.cycle import cycle_period_s
from enginehealth.errors import ConfigError, SolverError
from enginehealth.model.engine import STATES, EngineModel
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import RPM_RANGE, Scenario
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import integrate_cycles, scenario_vector
from enginehealth.parallel import map_with_runtime

#: Mass or inertia parameter of each position state's degree of freedom [kg or kg m^2].
MASS_PARAMETERS: dict[str, str] = {
    "piston_u_m": "piston_mass_kg", "crank_twist_rad": "crank_inertia_kg_m2",
    "cam_twist_rad": "cam_inertia_kg_m2", "piston_lateral_m": "piston_mass_kg",
    "journal_m": "journal_mass_kg",
    **{f"{train}_{part}_m": f"{part}_mass_kg" for train in ("intake", "exhaust")
       for part in ("tappet", "rocker", "valve")},
}
#: A valve whose lift is above this is off its seat (the seat carries no load) [m]:
#: zero, since a closed valve sits on the seat compressed (negative lift).
OPEN_LIFT_M = 0.0
#: An eigenvalue with |Im| below this fraction of |lambda| is not oscillatory (rigid-body
#: or overdamped) [-].
OSCILLATORY_MIN = 1e-6
#: Crank angles per 720-degree cycle at which the Jacobian is evaluated (every 20 deg).
DEFAULT_ANGLES = 36
#: Engine orders drawn and searched for crossings: 0.5, 1, ..., 24 (24 x 2600 / 60 =
#: 1040 Hz, past the ISO band's upper edge at every speed of the operating range).
DEFAULT_ORDERS: tuple[float, ...] = tuple(0.5 * k for k in range(1, 49))
#: Settings of the simulation that gives the cycle-mean state: 3 warm-up cycles from
#: rest, 2 kept, 720 samples per cycle (1 deg).
MODE_SETTINGS = SimulationSettings(cycles=2, warmup_cycles=3, samples_per_cycle=720)

MODE_COLUMNS: tuple[str, ...] = (
    "rpm", "mode", "frequency_hz", "damping_ratio", "dominant_component",
    *(f"participation_{c}" for c in COMPONENTS),
    "cycle_fraction", "frequency_min_hz", "frequency_max_hz")
RIGID_COLUMNS: tuple[str, ...] = ("rpm", "state", "dominant_component", "eigenvalue_1_s",
                                  "cycle_fraction")
CROSSING_COLUMNS: tuple[str, ...] = ("mode", "order", "rpm", "frequency_hz")


def _pairs() -> list[tuple[int, int]]:
    """(position, rate) state indices: each position state is followed by its rate."""
    pairs = []
    for i, s in enumerate(STATES):
        if s.unit in ("m", "rad"):
            rate = STATES[i + 1]
            if rate.unit != s.unit + "/s" or rate.subsystem != s.subsystem:
                raise RuntimeError(f"state {s.name}: not followed by its rate")
            pairs.append((i, i + 1))
    return pairs


def _base_name(state: str) -> str:
    for suffix in ("_rad", "_m"):
        if state.endswith(suffix):
            return state[: -len(suffix)]
    return state


@dataclass(frozen=True)
class RunningModes:
    """Modes at one speed.

    Attributes
    ----------
    rpm : float
        Crank speed [rev/min].
    modes : pandas.DataFrame
        :data:`MODE_COLUMNS`, one row per oscillatory mode, by frequency.
    rigid : pandas.DataFrame
        :data:`RIGID_COLUMNS`: the non-oscillatory eigenvalues (rigid-body modes of parts
        free in a clearance, overdamped modes), by state.
    mean_state : numpy.ndarray
        The cycle-mean state ``x_bar`` (scaled, as ``EngineModel.rhs`` takes it).
    """

    rpm: float
    modes: pd.DataFrame
    rigid: pd.DataFrame
    mean_state: np.ndarray


def jacobian_function(model: EngineModel) -> ca.Function:
    """``(t, x, p) -> d rhs / d x`` (dense, scaled states) by CasADi's ``jacobian``."""
    t, x, p = model.rhs.sx_in()
    return ca.Function("engine_rhs_jacobian", [t, x, p],
                       [ca.densify(ca.jacobian(model.rhs(t, x, p), x))])


def mean_state(runtime: Runtime, p: np.ndarray,
               settings: SimulationSettings = MODE_SETTINGS) -> np.ndarray:
    """Cycle-mean state (scaled) over the kept cycles of a simulation with ``p``.

    Raises
    ------
    SolverError
        CVODES failed.
    """
    model = runtime.model()
    x0 = np.zeros(len(model.state_names))
    try:
        xf, _ = integrate_cycles(runtime, settings, p, x0)
    except RuntimeError as exc:
        raise SolverError(f"modes: CVODES failed at rpm {p[model.index('rpm')]:g} "
                          f"({str(exc).strip().splitlines()[-1]}); hint: check the "
                          "parameters") from None
    n_keep = settings.cycles * settings.samples_per_cycle
    return xf[:, -n_keep:].mean(axis=1)


def running_modes(scenario: Scenario, params: ParameterSet | None = None, *,
                  runtime: Runtime | None = None, n_angles: int = DEFAULT_ANGLES,
                  settings: SimulationSettings = MODE_SETTINGS,
                  jacobian: ca.Function | None = None) -> RunningModes:
    """Modes of ``scenario``'s engine at its speed, linearised as the module describes.

    Parameters
    ----------
    scenario : Scenario
        Speed, load and the engine's factors (a healthy preset, or a fault).
    params : ParameterSet, optional
        Engine parameters (the defaults).
    runtime : Runtime, optional
        Built model and integrators to reuse.
    n_angles : int
        Frozen crank angles over the 720-degree cycle (>= 4).
    settings : SimulationSettings
        Simulation that gives the cycle-mean state.
    jacobian : casadi.Function, optional
        :func:`jacobian_function` of the runtime's model, to reuse across speeds.

    Raises
    ------
    ConfigError
        ``n_angles`` below 4.
    SolverError
        The simulation of the operating point failed.
    """
    if not isinstance(n_angles, int) or n_angles < 4:
        raise ConfigError(f"modes: n_angles = {n_angles!r} must be an integer >= 4")
    runtime = runtime if runtime is not None else Runtime()
    model = runtime.model()
    params = params or ParameterSet.default()
    engine = scenario.parameters(params)
    p = scenario_vector(model, scenario, params)
    xbar = mean_state(runtime, p, settings)
    jac = jacobian if jacobian is not None else jacobian_function(model)
    pairs = _pairs()
    masses = np.array([engine[MASS_PARAMETERS[STATES[i].name]] for i, _ in pairs])
    scales = model.state_scales
    period = cycle_period_s(scenario.rpm)
    lifts = [model.output_index[f"{train}_valve_lift_m"] for train in ("intake", "exhaust")]
    found: dict[str, list[tuple[float, float, np.ndarray, str]]] = {}
    rigid: dict[str, list[tuple[float, str]]] = {}
    for k in range(n_angles):
        t = period * k / n_angles
        A = np.array(jac(t, xbar, p))
        y = np.array(model.outputs(t, xbar, p)).ravel()
        open_ = {"intake": y[lifts[0]] > OPEN_LIFT_M, "exhaust": y[lifts[1]] > OPEN_LIFT_M}
        lam, vec = np.linalg.eig(A)
        ranks: dict[str, int] = {}
        for j in np.argsort(np.abs(lam)):
            ev = lam[j]
            v = vec[:, j] * scales  # physical eigenvector
            energy = masses * np.abs(v[[r for _, r in pairs]]) ** 2
            if not np.any(energy > 0):  # a rate-free eigenvector: use positions
                energy = masses * np.abs(v[[q for q, _ in pairs]]) ** 2
            share = energy / energy.sum()
            dom = STATES[pairs[int(np.argmax(share))][0]]
            if abs(ev.imag) <= OSCILLATORY_MIN * max(abs(ev), 1e-300):
                rigid.setdefault(dom.name, []).append((float(ev.real), dom.subsystem))
                continue
            if ev.imag < 0:
                continue  # the conjugate of a mode kept
            base = _base_name(dom.name)
            train = base.split("_")[0]
            tag = base + (" (open)" if train in open_ and open_[train] else "")
            rank = ranks.get(tag, 0)
            ranks[tag] = rank + 1
            name = tag if rank == 0 else f"{tag} #{rank + 1}"
            by_comp = np.array([share[[STATES[q].subsystem == c for q, _ in pairs]].sum()
                                for c in COMPONENTS])
            found.setdefault(name, []).append(
                (abs(ev) / (2 * math.pi), -ev.real / abs(ev), by_comp, dom.subsystem))
    rows = []
    for name, hits in found.items():
        f = np.array([h[0] for h in hits])
        part = np.mean([h[2] for h in hits], axis=0)
        rows.append([scenario.rpm, name, float(f.mean()), float(np.mean([h[1] for h in hits])),
                     COMPONENTS[int(np.argmax(part))], *part.tolist(),
                     len(hits) / n_angles, float(f.min()), float(f.max())])
    modes = pd.DataFrame(rows, columns=list(MODE_COLUMNS)).sort_values(
        ["frequency_hz", "mode"], ignore_index=True)
    rig = [[scenario.rpm, name, hits[0][1], float(np.mean([h[0] for h in hits])),
            len(hits) / n_angles] for name, hits in sorted(rigid.items())]
    return RunningModes(scenario.rpm, modes, pd.DataFrame(rig, columns=list(RIGID_COLUMNS)),
                        xbar)


def check_rpm_grid(rpm: Sequence[float]) -> tuple[float, ...]:
    """The speed grid, sorted; refused outside the model's range or with fewer than 2 speeds.

    Raises
    ------
    ConfigError
        A speed outside ``RPM_RANGE`` (300..2600 rev/min), not finite, or fewer than 2
        distinct speeds.
    """
    values = tuple(sorted({float(r) for r in rpm}))
    bad = [r for r in values if not (math.isfinite(r) and RPM_RANGE[0] <= r <= RPM_RANGE[1])]
    if bad:
        raise ConfigError(f"modes: rpm {bad[0]:g} is outside the model's range "
                          f"{RPM_RANGE[0]:g}..{RPM_RANGE[1]:g} rev/min")
    if len(values) < 2:
        raise ConfigError("modes: give at least 2 distinct speeds (START:STOP:COUNT with "
                          "COUNT >= 2)")
    return values


def _modes_task(runtime: Runtime, item: tuple[Scenario, ParameterSet | None, int,
                                              SimulationSettings]) -> RunningModes:
    scenario, params, n_angles, settings = item
    return running_modes(scenario, params, runtime=runtime, n_angles=n_angles,
                         settings=settings)


def modes_many(scenarios: Sequence[Scenario], params: ParameterSet | None = None, *,
               runtime: Runtime | None = None, n_angles: int = DEFAULT_ANGLES,
               settings: SimulationSettings = MODE_SETTINGS,
               jobs: int | None = None) -> list[RunningModes]:
    """:func:`running_modes` of each scenario, across ``jobs`` worker processes, in order."""
    runtime = runtime if runtime is not None else Runtime()
    runtime.integrator(settings)  # compiled (or loaded) once, before workers start
    items = [(s, params, n_angles, settings) for s in scenarios]
    return list(map_with_runtime(_modes_task, items, runtime, jobs))


def speed_sweep(scenario: Scenario, rpm: Sequence[float], params: ParameterSet | None = None,
                *, runtime: Runtime | None = None, n_angles: int = DEFAULT_ANGLES,
                settings: SimulationSettings = MODE_SETTINGS, jobs: int | None = None
                ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Modes and rigid-body modes of ``scenario``'s engine at each speed of ``rpm``.

    Returns the concatenated :attr:`RunningModes.modes` and :attr:`RunningModes.rigid`.

    Raises
    ------
    ConfigError
        As :func:`check_rpm_grid`.
    """
    done = modes_many([replace(scenario, rpm=float(r)) for r in check_rpm_grid(rpm)], params,
                      runtime=runtime, n_angles=n_angles, settings=settings, jobs=jobs)
    return (pd.concat([d.modes for d in done], ignore_index=True),
            pd.concat([d.rigid for d in done], ignore_index=True))


def crossings(modes: pd.DataFrame, orders: Sequence[float] = DEFAULT_ORDERS) -> pd.DataFrame:
    """Every crossing of a mode's frequency line with an engine-order line.

    Between two neighbouring speeds of the grid at which a mode exists, its frequency
    is interpolated linearly; where ``f(rpm) - n rpm / 60`` changes sign the crossing
    speed is the root of that line, and the frequency the order's there (``f = n rpm /
    60``, so ``rpm = f 120 / (2 n)`` holds exactly). Only crossings inside the grid's
    speed range are found.

    Returns
    -------
    pandas.DataFrame
        :data:`CROSSING_COLUMNS`, by mode, order and speed.
    """
    rows = []
    for name, grp in modes.groupby("mode", sort=True):
        grp = grp.sort_values("rpm")
        r = grp["rpm"].to_numpy()
        f = grp["frequency_hz"].to_numpy()
        for n in orders:
            d = f - n * r / 60.0
            for i in range(len(r) - 1):
                if d[i] == 0.0:
                    rows.append([name, n, r[i], n * r[i] / 60.0])
                elif d[i] * d[i + 1] < 0.0:
                    root = r[i] + (r[i + 1] - r[i]) * d[i] / (d[i] - d[i + 1])
                    rows.append([name, n, root, n * root / 60.0])
            if len(r) and d[-1] == 0.0:
                rows.append([name, n, r[-1], n * r[-1] / 60.0])
    return pd.DataFrame(rows, columns=list(CROSSING_COLUMNS)).sort_values(
        ["mode", "order", "rpm"], ignore_index=True)


def near(crossings_table: pd.DataFrame, rpm: float, fraction: float = 0.1) -> pd.DataFrame:
    """The crossings within ``rpm (1 +- fraction)``, by speed."""
    keep = (crossings_table["rpm"] - rpm).abs() <= fraction * rpm
    return crossings_table[keep].sort_values(["rpm", "mode"], ignore_index=True)


__all__ = [
    "CROSSING_COLUMNS", "DEFAULT_ANGLES", "DEFAULT_ORDERS", "MASS_PARAMETERS",
    "MODE_COLUMNS", "MODE_SETTINGS", "OPEN_LIFT_M", "RIGID_COLUMNS", "RunningModes",
    "check_rpm_grid", "crossings", "jacobian_function", "mean_state", "modes_many", "near",
    "running_modes", "speed_sweep",
]
