"""Friction (Chen-Flynn FMEP), the calibrated combustion and the performance numbers.

Independent reasons, one per test:

* the cycle-mean friction torque is the closed form ``FMEP V_d / (4 pi)`` with the
  published Chen-Flynn coefficients (SAE 650733: 0.137 bar + p_max / 200 + 0.162 bar s/m
  x c_m), the swept volume from bore and stroke and the mean piston speed ``2 S n``
  written out here, not read from the code;
* brake = indicated - friction, where the indicated work is ``oint p dV`` and the brake
  torque is also *measured* in the dynamic model as the mean shaft torque the crank throw
  delivers to the flywheel (``k_c th_c + c_c th_c'``): the friction in the equations is the
  friction in the report;
* the datasheet (domain.md §2: 33.8 N m at 1600 rpm, 6.3 kW at 2200 rpm) within 5 %, a
  mechanical efficiency of 75-90 % (domain.md §7), the maximum torque at 1600 rpm;
* the energy balance of the crank throw over a cycle: work of gas - friction work =
  change of kinetic energy + load work (+ spring energy change and bearing damping work),
  closing to 1e-7 of the gas work (measured 4e-9 at 2400 samples per cycle; 4e-7 at 600,
  3.5e-8 at 1200, 1.2e-10 at 4800: the trapezoidal quadrature converges);
* the friction law is smooth and odd in speed, exactly ``T_f`` at any running speed.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.integrate import trapezoid

from enginehealth.cli import cli
from enginehealth.errors import ConfigError
from enginehealth.model import friction
from enginehealth.model.engine import EngineModel
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import integrate_time, scenario_vector, simulate

PS = ParameterSet.default()
BAR = 1e5
#: TF85 datasheet (domain.md §2): maximum torque 33.8 N m at 1600 rpm, 6.3 kW at 2200 rpm.
DATASHEET_TORQUE_N_M = 33.8
DATASHEET_POWER_KW = 6.3
SHORT = SimulationSettings(cycles=1, warmup_cycles=1)


def _swept_volume() -> float:
    return math.pi / 4.0 * 0.085 ** 2 * 0.087  # bore 85 mm, stroke 87 mm: 493.7 cm^3


@pytest.fixture(scope="module")
def full_load() -> dict[float, dict[str, float]]:
    out = {}
    for rpm in (1000.0, 1600.0, 2200.0):
        sc = replace(PRESETS["medium-rpm"], name=f"full-{rpm:g}", rpm=rpm, load=1.0)
        out[rpm] = simulate(sc, settings=SHORT).info["performance"]
    return out


@pytest.mark.parametrize("rpm", [1000.0, 1600.0, 2200.0])
def test_friction_torque_is_the_chen_flynn_closed_form(rpm):
    p_max, _ = friction.peak_pressure(PS, rpm, 1.0)
    c_m = 2.0 * 0.087 * rpm / 60.0
    fmep_bar = 0.137 + (p_max / BAR) / 200.0 + 0.162 * c_m
    expected = fmep_bar * BAR * _swept_volume() / (4.0 * math.pi)
    got = friction.operating_friction(PS, rpm, 1.0)
    assert got.fmep_pa == pytest.approx(fmep_bar * BAR, rel=1e-12)
    assert got.torque_n_m == pytest.approx(expected, rel=1e-12)
    # the crank carries the total less the camshaft drag, which acts through the 2:1 gear
    assert got.crank_torque_n_m == pytest.approx(expected - 0.5 * PS["cam_drag_torque_n_m"])
    assert 3.0 < expected < 8.0  # 1.0-1.5 bar FMEP: a small DI diesel (domain.md §7)


def test_friction_below_the_camshaft_drag_is_a_config_error():
    none = PS.with_overrides({"friction": {"fmep_constant_pa": 0.0,
                                           "fmep_peak_pressure_factor": 0.0,
                                           "fmep_piston_speed_pa_s_m": 0.0}})
    with pytest.raises(ConfigError, match="cam_drag_torque_n_m"):
        friction.operating_friction(none, 1600.0, 0.75)
    # without the camshaft drag, zero FMEP is a frictionless engine
    free = none.with_overrides({"camshaft": {"cam_drag_torque_n_m": 0.0}})
    assert friction.operating_friction(free, 1600.0, 0.75).crank_torque_n_m == 0.0


def test_friction_grows_with_speed_and_peak_pressure():
    lo, hi = (friction.operating_friction(PS, rpm, 1.0).fmep_pa for rpm in (1000.0, 2200.0))
    assert hi > lo
    part = friction.operating_friction(PS, 1600.0, 0.25)
    full = friction.operating_friction(PS, 1600.0, 1.0)
    assert part.peak_pressure_pa < full.peak_pressure_pa and part.fmep_pa < full.fmep_pa


def test_friction_law_is_smooth_odd_and_exact_at_running_speed():
    w_s = PS["friction_smoothing_speed_rad_s"]
    speeds = np.linspace(-5.0, 5.0, 2001) * w_s
    torque = np.array([float(friction.crank_friction_torque(4.0, w, w_s)) for w in speeds])
    assert np.allclose(torque, -torque[::-1], atol=1e-15)  # odd: opposes the motion
    assert np.all(np.abs(torque) <= 4.0) and np.all(np.diff(torque) > 0.0)
    # no jump at zero speed: the slope there is T_f / w_s, finite
    assert abs(torque[1001] - torque[1000]) < 4.0 / w_s * (speeds[1] - speeds[0]) * 1.0001
    omega_500rpm = 2.0 * math.pi * 500.0 / 60.0
    assert float(friction.crank_friction_torque(4.0, omega_500rpm, w_s)) == 4.0


def test_model_friction_output_is_the_crank_share_of_the_fmep_torque():
    model = EngineModel()
    sc = PRESETS["medium-rpm"]
    p = scenario_vector(model, sc)
    t = np.linspace(0.0, 120.0 / sc.rpm, 241)
    x = integrate_time(p, t, SimulationSettings(reltol=1e-8, abstol=1e-4), model=model)
    y = np.array(model.outputs.map(len(t))(t, x, p))
    tf = y[model.output_index["friction_torque_n_m"]]
    total = friction.operating_friction(PS, sc.rpm, sc.load).torque_n_m
    assert np.mean(tf) + 0.5 * PS["cam_drag_torque_n_m"] == pytest.approx(total, rel=1e-12)


@pytest.mark.parametrize("rpm", [1600.0, 2200.0])
def test_brake_is_indicated_minus_friction_and_the_shaft_delivers_it(rpm):
    """The mean torque the crank throw passes to the flywheel, from the states of the
    whole coupled model, equals indicated (oint p dV / 4 pi) minus friction within 0.5 %
    (measured 0.06 % at 1600 rpm and 0.12 % at 2200 rpm: the valve trains, the mesh and
    the piston's own motion take or give the rest)."""
    model = EngineModel()
    sc = replace(PRESETS["medium-rpm"], rpm=rpm, load=1.0)
    p = scenario_vector(model, sc)
    n = 1200
    t = np.linspace(0.0, 3 * 120.0 / rpm, 3 * n + 1)
    x = integrate_time(p, t, SimulationSettings(reltol=1e-8, abstol=1e-4), model=model)
    st = model.state_values(x)
    y = np.array(model.outputs.map(len(t))(t, x, p))
    last = slice(2 * n, 3 * n)
    shaft = (PS["crank_stiffness_n_m_rad"] * st["crank_twist_rad"][last]
             + PS["crank_damping_n_m_s_rad"] * st["crank_rate_rad_s"][last])
    deg = np.mod(t[last] * 6.0 * rpm, 720.0)
    pressure = y[model.output_index["cylinder_pressure_pa"]][last]
    perf = friction.cycle_performance(PS, rpm, 1.0, deg, pressure, n)
    assert perf["brake_torque_n_m"] == pytest.approx(
        perf["indicated_torque_n_m"] - perf["friction_torque_n_m"], rel=1e-12)
    assert np.mean(shaft) == pytest.approx(perf["brake_torque_n_m"], rel=5e-3)


def test_indicated_work_quadrature_converges():
    """oint p dV on 2400 samples per cycle (the simulation's grid) agrees with 72000 to
    1e-4: the indicated torque in performance.csv is not a quadrature artefact."""
    values = []
    for n in (2400, 72000):
        deg = np.arange(n) * 720.0 / n
        values.append(friction.indicated_work_j(
            PS, deg, friction.pressure_trace_pa(PS, 1600.0, 1.0, deg)))
    assert values[0] == pytest.approx(values[1], rel=1e-4)


def test_datasheet_torque_and_power_within_5_percent(full_load):
    torque = full_load[1600.0]["brake_torque_n_m"]
    power = full_load[2200.0]["brake_power_kw"]
    assert abs(torque / DATASHEET_TORQUE_N_M - 1.0) < 0.05, torque
    assert abs(power / DATASHEET_POWER_KW - 1.0) < 0.05, power
    # power is torque times speed
    assert power == pytest.approx(
        full_load[2200.0]["brake_torque_n_m"] * 2200.0 * math.pi / 30.0 / 1e3, rel=1e-12)


def test_mechanical_efficiency_and_maximum_torque_speed(full_load):
    for rpm in (1600.0, 2200.0):
        assert 0.75 <= full_load[rpm]["mechanical_efficiency"] <= 0.90, rpm
    # the datasheet's maximum torque is at 1600 rpm: less at 1000 and at 2200 rpm
    assert full_load[1000.0]["brake_torque_n_m"] < full_load[1600.0]["brake_torque_n_m"]
    assert full_load[2200.0]["brake_torque_n_m"] < full_load[1600.0]["brake_torque_n_m"]
    for row in full_load.values():
        assert 55.0 <= row["peak_pressure_bar"] <= 95.0 and 3.0 <= row["peak_pressure_deg"] <= 15.0


def test_energy_balance_of_the_crank_over_a_cycle():
    """Crank throw driven by the gas torque alone (piston and cam cut loose, no inertia
    force): over one steady cycle, with Omega = omega + th_c' the absolute throw speed,

        int g F_gas Omega dt - int T_f Omega dt
            = delta(1/2 J_c Omega^2) + delta(1/2 k_c th_c^2) + int k_c th_c omega dt
              + int c_c th_c' Omega dt,

    the last two the load work into the flywheel (turning at omega) and the bearing
    damping work. The gas work also equals the thermodynamic oint p dV (to the deviation
    speed, 3e-4)."""
    model = EngineModel(test_knobs=True)
    rpm, load, n = 1600.0, 1.0, 2400
    f = friction.operating_friction(PS, rpm, load)
    p = model.parameter_vector(PS, rpm=rpm, load=load, friction_torque_n_m=f.crank_torque_n_m,
                               couple_piston_crank=0.0, couple_crank_cam=0.0,
                               inertia_force_scale=0.0)
    period = 120.0 / rpm
    t = np.linspace(0.0, 3 * period, 3 * n + 1)
    x = integrate_time(p, t, SimulationSettings(reltol=1e-10, abstol=1e-6), model=model)
    st = model.state_values(x)
    y = np.array(model.outputs.map(len(t))(t, x, p))
    c = slice(2 * n, 3 * n + 1)
    tt = t[c]
    omega = 2.0 * math.pi * rpm / 60.0
    th, w = st["crank_twist_rad"][c], st["crank_rate_rad_s"][c]
    speed = omega + w
    k_c, c_c, j_c = (PS["crank_stiffness_n_m_rad"], PS["crank_damping_n_m_s_rad"],
                     PS["crank_inertia_kg_m2"])
    w_gas = trapezoid(y[model.output_index["gas_torque_n_m"]][c] * speed, tt)
    w_friction = trapezoid(y[model.output_index["friction_torque_n_m"]][c] * speed, tt)
    w_load = trapezoid(k_c * th * omega, tt)
    w_damping = trapezoid(c_c * w * speed, tt)
    d_kinetic = 0.5 * j_c * (speed[-1] ** 2 - speed[0] ** 2)
    d_spring = 0.5 * k_c * (th[-1] ** 2 - th[0] ** 2)
    residual = w_gas - w_friction - (d_kinetic + d_spring + w_load + w_damping)
    assert abs(residual) < 1e-7 * w_gas
    assert w_friction == pytest.approx(f.crank_torque_n_m * 4.0 * math.pi, rel=1e-4)
    deg = np.arange(n) * 720.0 / n
    work = friction.indicated_work_j(PS, deg, friction.pressure_trace_pa(PS, rpm, load, deg))
    assert w_gas == pytest.approx(work, rel=1e-3)


def test_simulate_writes_performance_csv(tmp_path):
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["simulate", "medium-rpm", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    lines = (out / "medium-rpm" / "performance.csv").read_text().splitlines()
    assert lines[0] == "scenario," + ",".join(friction.PERFORMANCE_COLUMNS)
    assert len(lines) == 2 and lines[1].startswith("medium-rpm,")
    row = dict(zip(friction.PERFORMANCE_COLUMNS, map(float, lines[1].split(",")[1:]),
                   strict=True))
    assert row["brake_torque_n_m"] == pytest.approx(
        row["indicated_torque_n_m"] - row["friction_torque_n_m"], abs=2e-6)
    assert row["mechanical_efficiency"] == pytest.approx(
        row["brake_torque_n_m"] / row["indicated_torque_n_m"], abs=1e-5)
