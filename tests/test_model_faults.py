"""The fault types the physics produces (issue 13): timing-gear backlash wear, excessive
valve clearance and valve-spring fatigue.

None of them is scripted: each is a changed parameter (gap, lash, spring) and its
signature emerges from the contact laws. Each is checked against a reason independent
of the model's code:

* backlash: the teeth are apart (zero contact force) for a share of the cycle that grows
  with the gap; the backlash oil keeps the Reynolds squeeze law ``mu b L^3 / h^3``;
* valve clearance: the valve opens where the cycloidal cam lift (closed form, written
  here in numpy) has risen by the lash over the rocker ratio more than without lash,
  closes correspondingly earlier, and lands on its seat at the cam's speed there;
* spring fatigue: the tappet leaves the cam (float) above the speed where the spring
  force falls below the valve train's inertia force at the cam's deceleration (a hand
  formula from the parameters), and not below it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from enginehealth.cycle import cycle_period_s
from enginehealth.errors import ConfigError
from enginehealth.model.engine import EngineModel
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.scenarios import (
    FAULT_TYPE_PRESETS,
    PRESETS,
    STUDY_PRESETS,
    Scenario,
    default_selection,
    fault_fields,
    sweep_fields,
)
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import integrate_time, scenario_vector

PS = ParameterSet.default()
NEW_FIELDS = ("backlash_factor", "valve_clearance_excess_mm",
              "valve_spring_stiffness_factor", "valve_spring_preload_factor")
#: Output samples per 720-degree cycle of the time-domain runs (0.1 crank deg).
N_CYCLE = 7200


@pytest.fixture(scope="module")
def model() -> EngineModel:
    return EngineModel()


def _run(model: EngineModel, scenario: Scenario, cycles: int = 2, warmup: int = 3
         ) -> dict[str, np.ndarray]:
    """Every model output over ``cycles`` steady cycles after ``warmup``, 0.1 deg apart."""
    p = scenario_vector(model, scenario, PS)
    period = cycle_period_s(scenario.rpm)
    n = (warmup + cycles) * N_CYCLE
    t = np.linspace(0.0, (warmup + cycles) * period, n + 1)
    x = integrate_time(p, t, SimulationSettings(), model=model)
    y = np.array(model.outputs.map(len(t))(t, x, p))
    keep = slice(warmup * N_CYCLE, n)
    out = {name: y[i][keep] for name, i in model.output_index.items()}
    out["t_s"] = t[keep]
    return out


def _scenario(**fields: float) -> Scenario:
    rpm = fields.pop("rpm", 1600.0)
    return Scenario("fault-test", "fault test", rpm=rpm, **fields)


# ----------------------------------------------------------------------------------------
# Scenario fields and presets
# ----------------------------------------------------------------------------------------
def test_new_faults_are_fault_fields_and_sweep_axes_with_ranges_and_units():
    faults = {f.name: f for f in fault_fields()}
    sweeps = {f.name for f in sweep_fields()}
    for name in NEW_FIELDS:
        f = faults[name]
        assert name in sweeps
        lo, hi = f.metadata["range"]
        assert lo <= f.metadata["healthy"] <= hi and f.metadata["unit"]
        assert f.default == f.metadata["healthy"]


def test_fault_type_presets_are_faulty_with_a_healthy_baseline_and_not_run_by_default():
    assert set(FAULT_TYPE_PRESETS) == {"gear-backlash-wear", "valve-clearance",
                                       "spring-fatigue"}
    assert default_selection(PRESETS) == list(STUDY_PRESETS)
    for name in FAULT_TYPE_PRESETS:
        s = PRESETS[name]
        assert not s.healthy
        base = PRESETS[s.baseline]
        assert base.healthy and base.rpm == s.rpm and base.load == s.load
    assert PRESETS["spring-fatigue"].rpm == 2200.0  # float shows at rated speed
    assert PRESETS["gear-backlash-wear"].rpm == PRESETS["valve-clearance"].rpm == 1600.0
    # backlash worn to the service limit (0.14-0.3 mm; new 0.05-0.15 mm, domain.md §2)
    worn = PRESETS["gear-backlash-wear"].parameters(PS)["backlash_m"]
    assert worn == pytest.approx(0.3e-3, rel=1e-12)


def test_fields_change_exactly_their_documented_parameters():
    s = _scenario(valve_spring_stiffness_factor=0.5, valve_spring_preload_factor=0.25,
                  valve_clearance_excess_mm=0.3)
    ps = s.parameters(PS)
    changed = {n for n in PS.names() if ps[n] != PS[n]}
    assert changed == {"valve_spring_stiffness_n_m", "valve_spring_preload_n", "valve_lash_m"}
    assert ps["valve_spring_stiffness_n_m"] == pytest.approx(0.5 * PS["valve_spring_stiffness_n_m"])
    assert ps["valve_spring_preload_n"] == pytest.approx(0.25 * PS["valve_spring_preload_n"])
    assert ps["valve_lash_m"] == pytest.approx(PS["valve_lash_m"] + 0.3e-3, rel=1e-15)


def test_backlash_wear_keeps_the_reynolds_squeeze_law_of_the_oil():
    """The squeeze force of the oil between the flanks is ``mu b L^3 h' / h^3``: wear widens
    the film ``h`` (centre: half the backlash plus the film at contact), not the oil or
    the land, so the centre damping falls as the cube of the film ratio."""
    ps = _scenario(backlash_factor=3.0).parameters(PS)
    changed = {n for n in PS.names() if ps[n] != PS[n]}
    assert changed == {"backlash_m", "oil_squeeze_damping_n_s_m"}
    h_new = 0.5 * 3.0 * PS["backlash_m"] + PS["mesh_film_min_m"]
    h_old = 0.5 * PS["backlash_m"] + PS["mesh_film_min_m"]
    assert ps["backlash_m"] == pytest.approx(3.0 * PS["backlash_m"])
    assert ps["oil_squeeze_damping_n_s_m"] * h_new ** 3 == pytest.approx(
        PS["oil_squeeze_damping_n_s_m"] * h_old ** 3, rel=1e-12)


@pytest.mark.parametrize(("field", "value"), [
    ("backlash_factor", 6.0), ("valve_clearance_excess_mm", -0.1),
    ("valve_clearance_excess_mm", 1.5), ("valve_spring_stiffness_factor", 0.0),
    ("valve_spring_preload_factor", float("nan")),
])
def test_out_of_range_fault_values_are_refused_with_the_range(field, value):
    with pytest.raises(ConfigError, match=rf"{field} = .* outside the allowed range"):
        _scenario(**{field: value})


def test_a_lash_beyond_the_parameter_range_names_field_and_parameter():
    ps = PS.with_overrides({"valve_train": {"valve_lash_m": 1.8e-3}})
    with pytest.raises(ConfigError, match=r"valve_clearance_excess_mm = 0.5 makes "
                                          r"valve_train.valve_lash_m"):
        _scenario(valve_clearance_excess_mm=0.5).parameters(ps)


# ----------------------------------------------------------------------------------------
# Backlash wear: gear rattle
# ----------------------------------------------------------------------------------------
def test_the_teeth_fly_across_the_gap_for_longer_the_wider_the_backlash(model):
    """Rattle: with the teeth inside the backlash the contact force is exactly zero (the
    contact law) and they cross the gap twice per cycle under the cam's torque
    reversals. The share of the cycle spent in flight, clear of both flanks by more than
    1 um, grows with the gap (x1, x2, x4: the path is longer), and the gear-case
    vibration with it. (The share with zero contact force at all stays near 2/3 at every
    gap: between the flights the teeth ride the squeeze film within a micrometre of a
    flank.)"""
    flight, level = [], []
    for factor in (1.0, 2.0, 4.0):
        s = _scenario(backlash_factor=factor)
        ps = s.parameters(PS)
        y = _run(model, s, cycles=1, warmup=2)
        delta = y["timing_gear_displacement_m"] / PS["timing_gear_path_gain"]
        eps = ps["backlash_smoothing"] * ps["backlash_m"]
        apart = np.abs(delta) <= 0.5 * ps["backlash_m"] - eps
        assert 0.5 < apart.mean() < 0.9
        assert np.sum(np.diff(np.sign(delta)) != 0) >= 2  # crosses the gap's centre
        flight.append(np.mean(np.abs(delta) <= 0.5 * ps["backlash_m"] - 1e-6))
        level.append(np.std(y["timing_gear_velocity_mm_s"]))
    assert 0.2 < flight[0] < flight[1] < flight[2] < 0.9
    assert level[0] < level[1] < level[2]
    assert level[2] > 2.0 * level[0]


# ----------------------------------------------------------------------------------------
# Valve clearance: timing and impacts
# ----------------------------------------------------------------------------------------
def _cam_lift_m(crank_deg: np.ndarray, open_deg: float, close_deg: float) -> np.ndarray:
    """Tappet lift of the cycloidal cam (rise to the maximum over the first half of the
    event, mirrored fall), written out here independently of ``valvetrain.cam_lift``."""
    u = (np.asarray(crank_deg) - open_deg) / (close_deg - open_deg)
    s = np.where(u < 0.5, 2.0 * u, 2.0 - 2.0 * u)
    h = PS["max_valve_lift_m"] / PS["rocker_ratio"]
    return np.where((u > 0.0) & (u < 1.0), h * (s - np.sin(2 * np.pi * s) / (2 * np.pi)), 0.0)


def _event_angle(lift_m: float, open_deg: float, close_deg: float, rising: bool) -> float:
    """Crank angle where the cam lift reaches ``lift_m`` on the rise (or the fall)."""
    mid = 0.5 * (open_deg + close_deg)
    grid = (np.linspace(open_deg, mid, 200_001) if rising
            else np.linspace(mid, close_deg, 200_001))
    h = _cam_lift_m(grid, open_deg, close_deg)
    return float(grid[np.argmin(np.abs(h - lift_m))])


def _valve_events(y: dict[str, np.ndarray], train: str) -> tuple[float, float, float]:
    """Opening and closing crank angle [deg] of the valve in the first kept cycle (lift
    above its seat) and the seating speed [m/s] at the closing (the first landing)."""
    lift = y[f"{train}_valve_lift_m"][:N_CYCLE]
    deg = y["crank_deg"][:N_CYCLE]
    dt = y["t_s"][1] - y["t_s"][0]
    up = np.flatnonzero(lift > 0.0)
    i_open = up[0]
    top = int(np.argmax(lift))
    i_close = top + int(np.flatnonzero(lift[top:] <= 0.0)[0])  # first landing on the seat
    speed = -(lift[i_close - 1] - lift[i_close - 2]) / dt
    return float(deg[i_open]), float(deg[i_close]), float(speed)


@pytest.fixture(scope="module")
def lash_runs(model):
    return {lash: _run(model, _scenario(valve_clearance_excess_mm=lash), cycles=1)
            for lash in (0.0, 0.1, 0.2, 0.4)}


@pytest.mark.parametrize(("train", "opens", "closes"),
                         [("intake", "ivo_deg", "ivc_deg"), ("exhaust", "evo_deg", "evc_deg")])
def test_valve_opens_later_and_closes_earlier_by_the_lash_over_the_cam_lift(
        lash_runs, train, opens, closes):
    """Closed form: without lash the valve opens at the cam lift ``h_0`` where the train's
    compression reaches the preload; with a lash ``L`` at the valve stem the cam must
    first rise ``L / R`` more, so the opening moves to ``h(phi) = h_0 + L / R`` on the
    cycloid (the linear estimate ``(L / R) / h'`` fails: the cycloid starts with zero
    slope), and the closing by the same on the fall."""
    a, b = PS[opens], PS[closes]
    r = PS["rocker_ratio"]
    open0, close0, _ = _valve_events(lash_runs[0.0], train)
    h_open0 = _cam_lift_m(np.array([open0]), a, b)[0]
    h_close0 = _cam_lift_m(np.array([close0]), a, b)[0]
    for lash_mm in (0.1, 0.2, 0.4):
        opened, closed, _ = _valve_events(lash_runs[lash_mm], train)
        want_open = _event_angle(h_open0 + lash_mm * 1e-3 / r, a, b, rising=True)
        want_close = _event_angle(h_close0 + lash_mm * 1e-3 / r, a, b, rising=False)
        assert opened > open0 and closed < close0
        assert opened == pytest.approx(want_open, abs=1.0), lash_mm
        assert closed == pytest.approx(want_close, abs=1.0), lash_mm


@pytest.mark.parametrize(("train", "opens", "closes"),
                         [("intake", "ivo_deg", "ivc_deg"), ("exhaust", "evo_deg", "evc_deg")])
def test_closing_impact_speed_is_the_cam_speed_at_closing_and_grows_with_the_lash(
        lash_runs, train, opens, closes):
    """The valve follows the rocker down until it meets its seat, so it lands at ``R dh/dt``
    of the cam where it closes (closed form: the cycloid's slope there at the cam speed
    ``omega / 2``); a larger lash closes it higher on the flank, at a higher speed."""
    a, b = PS[opens], PS[closes]
    r = PS["rocker_ratio"]
    omega = 2 * math.pi * 1600.0 / 60.0
    speeds = []
    for lash_mm in (0.1, 0.2, 0.4):
        _, closed, speed = _valve_events(lash_runs[lash_mm], train)
        d = 1e-3
        slope = (_cam_lift_m(np.array([closed - d]), a, b)[0]
                 - _cam_lift_m(np.array([closed + d]), a, b)[0]) / (2 * d * math.pi / 180)
        want = r * slope * omega  # dh/dt = dh/dphi * omega (crank angle)
        assert speed == pytest.approx(want, rel=0.2), lash_mm
        speeds.append(speed)
    _, _, healthy = _valve_events(lash_runs[0.0], train)
    assert healthy < speeds[0] < speeds[1] < speeds[2]


# ----------------------------------------------------------------------------------------
# Spring fatigue: valve float
# ----------------------------------------------------------------------------------------
def _float_rpm(ps: ParameterSet, opens: str, closes: str) -> float:
    """Hand formula: the lowest speed at which the spring force ``F_0 + k R h`` falls below
    the inertia force of the train reflected to the valve, ``(m_v R + (m_t + m_r) / R)
    h''``, anywhere on the cam's deceleration (``h''`` of the cycloid at the crank speed)."""
    r = ps["rocker_ratio"]
    h_max = ps["max_valve_lift_m"] / r
    event = (ps[closes] - ps[opens]) * math.pi / 180.0        # crank angle of the event
    s = np.linspace(0.5, 1.0, 100_001)[1:-1]                   # decelerating half of the rise
    lift = h_max * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    decel_per_omega2 = h_max * 2 * np.pi * np.abs(np.sin(2 * np.pi * s)) * (2 / event) ** 2
    mass = ps["valve_mass_kg"] * r + (ps["tappet_mass_kg"] + ps["rocker_mass_kg"]) / r
    spring = ps["valve_spring_preload_n"] + ps["valve_spring_stiffness_n_m"] * r * lift
    omega = math.sqrt(float(np.min(spring / (mass * decel_per_omega2))))
    return omega * 60.0 / (2 * math.pi)


def _floats(y: dict[str, np.ndarray]) -> bool:
    """The tappet leaves the cam (contact force exactly zero) while a valve is open."""
    out = False
    for train in ("intake", "exhaust"):
        lift = y[f"{train}_valve_lift_m"]
        out |= bool(np.any(y[f"{train}_cam_force_n"][lift > 0.5e-3] <= 0.0))
    return out


def test_healthy_springs_hold_the_valves_far_beyond_rated_speed(model):
    assert _float_rpm(PS, "ivo_deg", "ivc_deg") > 2.0 * 2200.0
    assert not _floats(_run(model, _scenario(rpm=2600.0), cycles=1, warmup=2))


def test_fatigued_springs_float_above_the_hand_formula_speed_and_not_below(model):
    """Springs at 15 % preload and 20 % rate: the hand formula puts float near 1960 rpm;
    the model must not float at 0.9 x and must float at 1.1 x that speed (the formula
    ignores the compliance of pushrod and contacts and the camshaft twist)."""
    fatigue = {"valve_spring_preload_factor": 0.15, "valve_spring_stiffness_factor": 0.2}
    ps = _scenario(**fatigue).parameters(PS)
    onset = min(_float_rpm(ps, "ivo_deg", "ivc_deg"), _float_rpm(ps, "evo_deg", "evc_deg"))
    assert 1500.0 < onset < 2400.0
    below = _run(model, _scenario(rpm=0.9 * onset, **fatigue), cycles=1, warmup=2)
    above = _run(model, _scenario(rpm=1.1 * onset, **fatigue), cycles=1, warmup=2)
    assert not _floats(below)
    assert _floats(above)


def test_the_spring_fatigue_preset_floats_at_rated_speed_and_not_at_medium_speed(model):
    preset = PRESETS["spring-fatigue"]
    assert _floats(_run(model, preset, cycles=1, warmup=2))
    assert not _floats(_run(model, dataclasses.replace(preset, rpm=1600.0), cycles=1,
                            warmup=2))
