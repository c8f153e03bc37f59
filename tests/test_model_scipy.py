"""A second integrator on the very same equations: scipy's LSODA on ``model.rhs`` (with the
CasADi Jacobian ``ca.jacobian(rhs, x)``) agrees with CVODES on every preset.

Both run in physical time from rest (all deviations zero) at firing TDC over one
720-degree cycle, which holds the firing, both valve events, the gear rattle and, for the
fault presets, the slap and knock; they are compared on the five sensor-equivalent
velocities (``model.outputs``) on a 2001-point grid.

Tolerances
----------
* CVODES (BDF, Newton with the dense Jacobian CasADi builds) at reltol 1e-12,
  abstol 1e-10 on the scaled states (1e-16 m, 1e-13 m/s).
* LSODA at rtol 1e-10, atol 1e-8 on the scaled states.
Each controls its *local* error; the global error after a cycle is larger because the
contacts and the backlash amplify perturbations at every impact. Halving both integrators'
tolerances by two decades moves the deviation by about two decades (the deviation is
integration error, not a model difference), and at these settings it is below 1e-5 of the
signal's peak. The test therefore requires

    max |v_lsoda - v_cvodes| < 1e-4 * max |v_cvodes|    for each component,

which leaves an order of magnitude for the impact amplification and is far below anything
the metrics resolve (ISO RMS reported to 0.01 mm/s of about 1 mm/s). A 1e-3 change of one
stiffness moves the velocities by about 1e-3 of their peak, ten times the tolerance
(negative control below). Both integrators call the same ``model.rhs`` and
``model.outputs``, so this pins the *integration* (CVODES settings, the cycle-time
transformation being equivalent to physical time, the output grid), not the equations;
the equations are pinned by the analytic, eigenvalue and energy tests.

Wall time: about 1 s per preset (CVODES 0.4 s, LSODA 0.5 s).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from enginehealth import COMPONENTS
from enginehealth.model.engine import EngineModel
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import integrate_time, scenario_vector

CVODES_TIGHT = SimulationSettings(reltol=1e-12, abstol=1e-10)
LSODA_RTOL, LSODA_ATOL = 1e-10, 1e-8
TOLERANCE = 1e-4  # of each component's peak |velocity|
N_GRID = 2001


class _Evaluator:
    """``f(t, x)`` for one fixed ``p``: CasADi's buffer interface (a few us per call instead
    of ~80 us through DM conversion). The buffers live as long as the evaluator."""

    def __init__(self, fun: ca.Function, p: np.ndarray) -> None:
        self.t = np.zeros(1)
        self.x = np.zeros(fun.size1_in(1))
        self.p = np.ascontiguousarray(p, dtype=float)
        rows, cols = fun.size_out(0)
        self.out = np.zeros(rows) if cols == 1 else np.zeros((rows, cols), order="F")
        self.fun = fun
        try:
            self.buf, self.trigger = fun.buffer()
        except AttributeError:  # casadi without the buffer interface: plain calls
            self.buf = None
            return
        self.flat = self.out.reshape(-1, order="F")
        self.buf.set_arg(0, memoryview(self.t))
        self.buf.set_arg(1, memoryview(self.x))
        self.buf.set_arg(2, memoryview(self.p))
        self.buf.set_res(0, memoryview(self.flat))

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        if self.buf is None:
            return np.array(self.fun(t, x, self.p)).reshape(self.out.shape)
        self.t[0] = t
        self.x[:] = x
        self.trigger()
        return self.out.copy()


@pytest.fixture(scope="module")
def model():
    return EngineModel()


@pytest.fixture(scope="module")
def rhs_jacobian(model):
    t, x, p = model.rhs.sx_in()
    return ca.Function("rhs_jacobian", [t, x, p],
                       [ca.densify(ca.jacobian(model.rhs(t, x, p), x))])


def _preset_p(model, name: str, params: ParameterSet | None = None) -> np.ndarray:
    return scenario_vector(model, PRESETS[name], params)  # with its friction torque


def _velocities(model, t: np.ndarray, x: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
    y = np.array(model.outputs.map(len(t))(t, x, p))
    return {c: y[model.output_index[f"{c}_velocity_mm_s"]] for c in COMPONENTS}


def _grid(name: str) -> np.ndarray:
    return np.linspace(0.0, 120.0 / PRESETS[name].rpm, N_GRID)  # one 720-degree cycle


@pytest.fixture(scope="module")
def cvodes_medium(model):
    t = _grid("medium-rpm")
    p = _preset_p(model, "medium-rpm")
    return _velocities(model, t, integrate_time(p, t, CVODES_TIGHT), p)


def test_evaluator_is_the_casadi_function(model, rhs_jacobian):
    p = _preset_p(model, "piston-fault")
    x = np.linspace(-3.0, 3.0, len(model.state_names))
    f, jac = _Evaluator(model.rhs, p), _Evaluator(rhs_jacobian, p)
    assert np.array_equal(f(0.01, x), np.array(model.rhs(0.01, x, p)).ravel())
    assert np.array_equal(jac(0.01, x), np.array(rhs_jacobian(0.01, x, p)))


@pytest.mark.parametrize("name", list(PRESETS))
def test_lsoda_agrees_with_cvodes(model, rhs_jacobian, name):
    t = _grid(name)
    p = _preset_p(model, name)
    x0 = np.zeros(len(model.state_names))
    sol = solve_ivp(_Evaluator(model.rhs, p), (t[0], t[-1]), x0, method="LSODA", t_eval=t,
                    rtol=LSODA_RTOL, atol=LSODA_ATOL, jac=_Evaluator(rhs_jacobian, p))
    assert sol.success, sol.message
    assert sol.njev > 0  # the CasADi Jacobian was used
    reference = _velocities(model, t, integrate_time(p, t, CVODES_TIGHT), p)
    second = _velocities(model, t, sol.y, p)
    for c in COMPONENTS:
        peak = np.max(np.abs(reference[c]))
        assert peak > 0.1  # mm/s: the cycle really excites every component
        deviation = np.max(np.abs(second[c] - reference[c]))
        assert deviation < TOLERANCE * peak, f"{name} {c}: {deviation / peak:.2e} of peak"


def test_negative_control_a_1e3_stiffness_change_is_detected(model, cvodes_medium):
    """The comparison resolves a model change far smaller than any plausible error: the
    piston stiffness 0.1 % higher moves the velocities by several times the tolerance."""
    ps = ParameterSet.default()
    k = ps["piston_stiffness_n_m"]
    changed = ps.with_overrides({"piston": {"piston_stiffness_n_m": k * (1 + 1e-3)}})
    t = _grid("medium-rpm")
    p = _preset_p(model, "medium-rpm", changed)
    other = _velocities(model, t, integrate_time(p, t, CVODES_TIGHT), p)
    worst = max(np.max(np.abs(other[c] - cvodes_medium[c])) / np.max(np.abs(cvodes_medium[c]))
                for c in COMPONENTS)
    assert worst > 3 * TOLERANCE


def test_cycle_time_integration_equals_physical_time():
    """simulate() integrates in cycle time s = t rpm / 120 (one grid for every speed);
    the same scenario integrated in physical time on the same instants must agree: the
    transformation ds = dt rpm / 120 is exact, so only the tolerances separate them
    (both at reltol 1e-12, abstol 1e-9: measured 1e-8 of the peak with Adams, 1.4e-8
    with BDF; at reltol 1e-10 it is 1.3e-6, so the limit 1e-7 keeps a 10x margin).
    Not for piston-fault: its
    slap in rough-contact noise amplifies round-off differences (1e-4 of the peak within
    one cycle even at 1e-10); the LSODA comparison above covers it at 1e-4."""
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.simulate import simulate

    tight = SimulationSettings(cycles=1, warmup_cycles=0, reltol=1e-12, abstol=1e-9)
    for name in ("high-rpm", "low-rpm", "crankshaft-fault"):
        scenario = PRESETS[name]
        res = simulate(scenario, settings=tight)
        model = EngineModel()
        p = scenario_vector(model, scenario)
        x = integrate_time(p, res.t_s, tight)
        y = np.array(model.outputs.map(res.t_s.size)(res.t_s, x, p))
        for c in res.velocity_mm_s:
            v = y[model.output_index[f"{c}_velocity_mm_s"]]
            ref = res.velocity_mm_s[c]
            assert np.max(np.abs(v - ref)) < 1e-7 * np.max(np.abs(ref)), (name, c)
