"""Closed-form checks of the engine model: each expected value comes from a textbook formula
or from domain.md, never from the model's own output.

* the piston DOF cut loose (rpm = 0, no gas or inertia force, every ``couple_* = 0``) is
  the damped oscillator ``m x'' + c x' + k x = F``: free decay and the response to a sine
  force, compared with the exact solution;
* cylinder pressure: polytropic compression, peak firing pressure and its angle
  (domain.md §2: about 75 bar at about 8 deg aTDC), intake pressure during gas exchange,
  one firing per two revolutions;
* crank-slider kinematics: geometry of the piston position, torque arm = d(position)/d(phi),
  reciprocating inertia force at the dead centres;
* valve events at the domain.md timing, C2 cam lift, maximum valve lift;
* the smooth contact and backlash laws tend to their exact limits, and their potentials
  are their integrals.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from enginehealth.model import cylinder, smooth, valvetrain
from enginehealth.model.engine import EngineModel
from enginehealth.model.parameters import (
    ParameterSet,
    crank_radius_m,
    crank_ratio,
    max_cam_lift_m,
    piston_area_m2,
)
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import integrate_time

PS = ParameterSet.default()
M_P = PS["piston_mass_kg"]
K_P = PS["piston_stiffness_n_m"]
C_P = PS["piston_damping_n_s_m"]
W_N = math.sqrt(K_P / M_P)                     # undamped natural frequency [rad/s]
ZETA = C_P / (2.0 * math.sqrt(K_P * M_P))      # damping ratio [-]
W_D = W_N * math.sqrt(1.0 - ZETA ** 2)         # damped natural frequency [rad/s]

#: Piston cut loose from everything: the textbook single-DOF oscillator.
ISOLATED = {"rpm": 0.0, "gas_force_scale": 0.0, "inertia_force_scale": 0.0,
            "couple_piston_crank": 0.0, "couple_crank_cam": 0.0, "couple_cam_valves": 0.0}
#: Tight CVODES tolerances for the analytic comparisons (abstol on scaled states: 1e-14 m).
TIGHT = SimulationSettings(reltol=1e-10, abstol=1e-8)


@pytest.fixture(scope="module")
def model():
    return EngineModel()


@pytest.fixture(scope="module")
def knob_model():
    """The model with the test-only switches (cut loose, force scales, sine force)."""
    return EngineModel(test_knobs=True)


def _outputs(model, t, x, p):
    """Outputs over a time grid; ``x`` scaled states (n_states, n)."""
    return np.array(model.outputs.map(len(t))(t, x, p))


def _num(value) -> np.ndarray:
    """CasADi DM / float -> flat float array."""
    return np.asarray(value, dtype=float).ravel()


# ----------------------------------------------------------------------------------------
# Piston: damped single-DOF oscillator
# ----------------------------------------------------------------------------------------
def test_piston_free_decay_matches_closed_form(knob_model):
    """x(t) = x0 e^{-zeta wn t} (cos wd t + zeta wn / wd sin wd t), v = -x0 wn^2/wd e^.. sin."""
    model = knob_model
    u0 = 10e-6  # 10 um initial deflection, zero initial velocity
    x0 = model.state_vector(piston_u_m=u0)
    t = np.linspace(0.0, 3e-3, 3001)  # about 7 periods, 6.7 decay time constants
    X = integrate_time(model.parameter_vector(PS, **ISOLATED), t, TIGHT, x0, model=model)
    states = model.state_values(X)
    u, v = states["piston_u_m"], states["piston_v_m_s"]
    decay = np.exp(-ZETA * W_N * t)
    u_exact = u0 * decay * (np.cos(W_D * t) + ZETA * W_N / W_D * np.sin(W_D * t))
    v_exact = -u0 * W_N ** 2 / W_D * decay * np.sin(W_D * t)
    # reltol 1e-10 over ~7 periods: the global error stays below ~1e3 x reltol = 1e-7 of
    # the amplitude (observed 1.6e-9). A 0.1 % error in m, k or c gives > 1e-4.
    assert np.max(np.abs(u - u_exact)) < 1e-7 * u0
    assert np.max(np.abs(v - v_exact)) < 1e-7 * u0 * W_N
    # the test is not vacuous: the piston really decays by e^-6.7 over the window
    assert abs(u[-1]) < 2e-3 * u0


@pytest.mark.parametrize("freq_hz", [300.0, W_N / (2 * math.pi) * math.sqrt(1 - 2 * ZETA ** 2)],
                         ids=["300Hz", "resonance"])
def test_piston_sine_response_matches_closed_form(knob_model, freq_hz):
    """Response from rest to F0 sin(w t): steady state Im(F0 H e^{jwt}) with
    H = 1 / (k - m w^2 + j c w), plus the homogeneous solution that meets x(0) = x'(0) = 0;
    after the transient has decayed the amplitude is F0 |H(jw)|."""
    f0 = 1000.0  # N; static deflection F0 / k = 5 um
    w = 2.0 * math.pi * freq_hz
    model = knob_model
    p = model.parameter_vector(PS, **ISOLATED, test_force_amplitude_n=f0,
                               test_force_frequency_hz=freq_hz)
    t_end = 12e-3  # 26.7 decay time constants: the transient is below 3e-12 at the end
    t = np.linspace(0.0, t_end, 24001)
    u = model.state_values(integrate_time(p, t, TIGHT, model=model))["piston_u_m"]

    H = 1.0 / (K_P - M_P * w ** 2 + 1j * C_P * w)
    amplitude = f0 * abs(H)
    assert amplitude == pytest.approx(f0 / math.sqrt((K_P - M_P * w ** 2) ** 2 + (C_P * w) ** 2))
    x_p = np.imag(f0 * H * np.exp(1j * w * t))
    v_p0 = np.imag(1j * w * f0 * H)
    a = -x_p[0]
    b = (ZETA * W_N * a - v_p0) / W_D
    exact = x_p + np.exp(-ZETA * W_N * t) * (a * np.cos(W_D * t) + b * np.sin(W_D * t))
    # reltol 1e-10 over ~30 forcing periods: global error < 1e-6 of the amplitude
    # (observed 6e-9 at 300 Hz, 1.7e-7 at resonance, where the phase is most sensitive)
    assert np.max(np.abs(u - exact)) < 1e-6 * amplitude

    # steady-state amplitude by least squares over the last 4 ms (whole periods not needed)
    last = t > t_end - 4e-3
    basis = np.column_stack([np.sin(w * t[last]), np.cos(w * t[last])])
    coef = np.linalg.lstsq(basis, u[last], rcond=None)[0]
    assert np.hypot(*coef) == pytest.approx(amplitude, rel=1e-6)


def test_piston_resonance_amplification_is_one_over_two_zeta():
    """Independent sanity of the parameters used above: peak |H| k = 1/(2 zeta sqrt(1-zeta^2))."""
    w_r = W_N * math.sqrt(1 - 2 * ZETA ** 2)
    peak = K_P / abs(K_P - M_P * w_r ** 2 + 1j * C_P * w_r)
    assert peak == pytest.approx(1.0 / (2 * ZETA * math.sqrt(1 - ZETA ** 2)), rel=1e-12)
    # domain: piston damping "about 15 % critical"
    assert 0.10 < ZETA < 0.20


# ----------------------------------------------------------------------------------------
# Cylinder pressure over the 720-degree cycle
# ----------------------------------------------------------------------------------------
def _pressure(model, rpm: float, load: float, deg: np.ndarray) -> np.ndarray:
    p = model.parameter_vector(PS, rpm=rpm, load=load)
    t = deg / (6.0 * rpm)  # crank degrees -> seconds
    y = _outputs(model, t, np.zeros((len(model.state_names), len(t))), p)
    return y[model.output_index["cylinder_pressure_pa"]]


def test_motored_peak_is_polytropic_compression_from_ivc(model):
    """No fuel: p(TDC) = p_in (V(IVC) / V_c)^n with V from the crank-slider geometry."""
    r = PS["stroke_m"] / 2
    l_rod = PS["conrod_length_m"]
    area = math.pi / 4 * PS["bore_m"] ** 2
    v_c = area * PS["stroke_m"] / (PS["compression_ratio"] - 1)
    ivc = math.radians(PS["ivc_deg"])
    # piston distance from TDC by the law of cosines (independent of cylinder.py)
    x_ivc = r + l_rod - (r * math.cos(ivc) + math.sqrt(l_rod ** 2 - (r * math.sin(ivc)) ** 2))
    expected = PS["intake_pressure_pa"] * ((v_c + area * x_ivc) / v_c) ** PS["polytropic_exponent"]
    p_tdc = _pressure(model, 1600.0, 0.0, np.array([0.0]))[0]
    # the smooth valve-event blend differs from 1 by < e^-16 at TDC
    assert p_tdc == pytest.approx(expected, rel=1e-6)
    assert 40e5 < p_tdc < 60e5  # sanity: a CR-19 diesel motors to about 45-55 bar


def _peak(model, rpm: float) -> tuple[float, float]:
    deg = np.arange(-30.0, 60.0, 0.05)
    p = _pressure(model, rpm, 1.0, np.mod(deg, 720.0))
    i = int(np.argmax(p))
    return float(p[i]), float(deg[i])


def test_full_load_peak_pressure_and_angle(model):
    """domain.md §2: peak firing pressure about 75 bar at about 8 deg after firing TDC
    (given for the engine's torque speed, 1600 rpm)."""
    peak, angle = _peak(model, 1600.0)
    assert 70e5 <= peak <= 80e5
    assert 5.0 <= angle <= 12.0


def test_peak_pressure_falls_with_speed(model):
    """The ignition delay is about constant in milliseconds, so at a fixed injection
    timing combustion starts later in crank degrees as speed rises and the peak falls
    (and rises at low speed); it stays a plausible DI-diesel peak (55-95 bar) after TDC."""
    peaks = [_peak(model, rpm) for rpm in (1000.0, 1600.0, 2200.0)]
    assert peaks[0][0] > peaks[1][0] > peaks[2][0]
    for peak, angle in peaks:
        assert 55e5 <= peak <= 95e5 and 3.0 <= angle <= 15.0


def test_peak_pressure_grows_with_load(model):
    deg = np.arange(-30.0, 60.0, 0.1) % 720.0
    peaks = [_pressure(model, 1600.0, load, deg).max() for load in (0.0, 0.5, 0.75, 1.0)]
    assert all(b > a for a, b in zip(peaks, peaks[1:], strict=False))


def test_pressure_is_intake_pressure_during_gas_exchange(model):
    """Between EVO and IVC the cylinder is open to the manifolds (the model has no
    exhaust back-pressure): p = p_in. 75 deg away from the valve events the smooth
    blend (width gas_exchange_width_deg = 8 deg) leaves < e^-9 of the closed-cycle excess,
    i.e. < 100 Pa = 0.1 % of p_in."""
    deg = np.arange(PS["evo_deg"] + 75.0, PS["ivc_deg"] - 75.0, 0.25)
    p = _pressure(model, 1600.0, 1.0, deg)
    assert np.max(np.abs(p - PS["intake_pressure_pa"])) < 1e-3 * PS["intake_pressure_pa"]


def test_one_firing_per_two_revolutions(model):
    """Four-stroke: firing frequency rpm / 120 Hz; the pressure has one peak per 720 deg."""
    rpm = 1600.0
    p = model.parameter_vector(PS, rpm=rpm, load=0.75)
    fs = 48_000.0
    t = np.arange(int(4 * 120.0 / rpm * fs)) / fs  # four cycles = eight revolutions
    pres = _outputs(model, t, np.zeros((len(model.state_names), len(t))), p)[
        model.output_index["cylinder_pressure_pa"]]
    inner = pres[1:-1]
    peaks = np.flatnonzero((inner > pres[:-2]) & (inner >= pres[2:])
                           & (inner > 0.5 * pres.max())) + 1
    assert len(peaks) == 4  # one per cycle, none in between
    # spaced by exactly one cycle, 120 / rpm s, to one sample (0.3 deg)
    assert np.allclose(np.diff(peaks) / fs, 120.0 / rpm, atol=1.01 / fs)
    spectrum = np.abs(np.fft.rfft(pres - pres.mean()))
    freqs = np.fft.rfftfreq(len(pres), 1 / fs)
    lowest = freqs[np.flatnonzero(spectrum > 0.05 * spectrum.max())[0]]
    assert lowest == pytest.approx(rpm / 120.0, rel=1e-9)


def test_indicated_torque_at_full_load_exceeds_the_datasheet_brake_torque(knob_model):
    """The cycle-mean gas torque is the indicated torque; the engine delivers 33.8 N m
    brake torque at 1600 rpm (domain.md §2), so indicated >= brake, and a mechanical
    efficiency above 0.75 bounds it by 33.8 / 0.75 = 45 N m."""
    rpm = 1600.0
    model = knob_model
    p = model.parameter_vector(PS, rpm=rpm, load=1.0, inertia_force_scale=0.0)
    deg = np.arange(0.0, 720.0, 0.02)
    t = deg / (6.0 * rpm)
    y = _outputs(model, t, np.zeros((len(model.state_names), len(t))), p)
    torque = y[model.output_index["gas_torque_n_m"]].mean()
    assert 33.8 <= torque <= 45.0


# ----------------------------------------------------------------------------------------
# Crank-slider kinematics
# ----------------------------------------------------------------------------------------
R_CRANK = crank_radius_m(PS)
L_ROD = PS["conrod_length_m"]
LAM = crank_ratio(PS)


def test_derived_geometry_matches_datasheet():
    """domain.md §2: r = 43.5 mm, A_p = 5.675e-3 m^2, lambda about 0.30."""
    assert R_CRANK == pytest.approx(0.0435)
    assert piston_area_m2(PS) == pytest.approx(5.675e-3, rel=1e-3)
    assert LAM == pytest.approx(0.30, abs=0.01)


def test_piston_position_is_the_crank_slider_geometry():
    phi = np.linspace(-2 * np.pi, 2 * np.pi, 2001)
    x = _num(cylinder.piston_position(phi, R_CRANK, L_ROD))
    # distance of the pin from TDC by the law of cosines
    exact = R_CRANK + L_ROD - (R_CRANK * np.cos(phi) + np.sqrt(L_ROD ** 2
                                                              - (R_CRANK * np.sin(phi)) ** 2))
    assert np.max(np.abs(x - exact)) < 1e-15
    assert _num(cylinder.piston_position(math.pi, R_CRANK, L_ROD))[0] == pytest.approx(
        PS["stroke_m"], rel=1e-12)


def test_torque_arm_is_derivative_of_piston_position():
    phi = np.linspace(-2 * np.pi, 2 * np.pi, 1001)
    h = 1e-5
    fd = (_num(cylinder.piston_position(phi + h, R_CRANK, L_ROD))
          - _num(cylinder.piston_position(phi - h, R_CRANK, L_ROD))) / (2 * h)
    g = _num(cylinder.torque_arm(phi, R_CRANK, L_ROD))
    # central difference: truncation r h^2 / 6 * |x'''| ~ 1e-12 m, rounding 1e-16 / h ~ 1e-11
    assert np.max(np.abs(g - fd)) < 1e-9
    # the source paper's T_c = F_p r keeps only the amplitude r: the exact arm peaks about
    # lambda^2 / 2 higher (4.4 % for lambda = 0.3)
    assert np.max(np.abs(g)) > 1.03 * R_CRANK


def test_reciprocating_inertia_force_at_dead_centres():
    """TDC: -m r w^2 (1 + lambda); BDC: +m r w^2 (1 - lambda) (towards BDC positive)."""
    m_rec = PS["reciprocating_mass_kg"]
    omega = 2 * math.pi * 1600.0 / 60.0
    f_tdc = float(_num(cylinder.reciprocating_inertia_force(0.0, omega, m_rec, R_CRANK, L_ROD))[0])
    f_bdc = float(_num(cylinder.reciprocating_inertia_force(math.pi, omega, m_rec, R_CRANK,
                                                            L_ROD))[0])
    assert f_tdc == pytest.approx(-m_rec * R_CRANK * omega ** 2 * (1 + LAM), rel=1e-12)
    assert f_bdc == pytest.approx(m_rec * R_CRANK * omega ** 2 * (1 - LAM), rel=1e-12)


def test_inertia_force_is_mass_times_kinematic_acceleration():
    """-m x''(t) of the exact crank-slider (finite differences) agrees to the neglected
    fourth-order term: |error| <= m r w^2 lambda^3 (exact at the dead centres)."""
    m_rec = PS["reciprocating_mass_kg"]
    omega = 2 * math.pi * 2200.0 / 60.0
    phi = np.linspace(0.0, 2 * np.pi, 721)
    h = 1e-3
    pos = [_num(cylinder.piston_position(phi + k * h, R_CRANK, L_ROD)) for k in (-1, 0, 1)]
    accel = (pos[0] - 2 * pos[1] + pos[2]) / h ** 2 * omega ** 2
    f = _num(cylinder.reciprocating_inertia_force(phi, omega, m_rec, R_CRANK, L_ROD))
    scale = m_rec * R_CRANK * omega ** 2
    assert np.max(np.abs(f + m_rec * accel)) <= scale * LAM ** 3
    assert abs(f[0] + m_rec * accel[0]) < 1e-5 * scale  # TDC: FD error only


# ----------------------------------------------------------------------------------------
# Valve events and cam lift
# ----------------------------------------------------------------------------------------
#: domain.md §2 timing on the 0..720 scale (0 = firing TDC, 360 = gas-exchange TDC)
TIMING = {"intake": (360.0 - 15.0, 540.0 + 40.0), "exhaust": (180.0 - 45.0, 360.0 + 12.0)}


@pytest.mark.parametrize("valve", ["intake", "exhaust"])
def test_valve_opens_and_closes_at_domain_timing(model, valve):
    rpm = 1000.0
    p = model.parameter_vector(PS, rpm=rpm)
    deg = np.arange(0.0, 720.0, 0.05)
    t = deg / (6.0 * rpm)
    lift = _outputs(model, t, np.zeros((len(model.state_names), len(t))), p)[
        model.output_index[f"{valve}_valve_lift_m"]]
    opens, closes = TIMING[valve]
    inside = (deg > opens + 0.1) & (deg < closes - 0.1)
    outside = (deg < opens - 0.1) | (deg > closes + 0.1)
    assert np.all(lift[inside] > 0.0)
    assert np.all(lift[outside] == 0.0)
    # maximum lift = max_valve_lift_m, half-way through the event (symmetric profile)
    assert lift.max() == pytest.approx(PS["max_valve_lift_m"], rel=1e-6)
    assert deg[np.argmax(lift)] == pytest.approx(0.5 * (opens + closes), abs=0.1)


@pytest.mark.parametrize("valve", ["intake", "exhaust"])
def test_cam_lift_is_c2(valve):
    """Finite-difference lift, velocity and acceleration are continuous: between
    neighbouring samples the FD acceleration changes by at most jerk_max * step, with the
    cycloidal jerk bound h_max 32 pi^2 / D^3 (D = rise-and-return duration in cam rad).
    A profile with an acceleration jump (a bare sine) changes by a finite amount."""
    opens, closes = TIMING[valve]
    q = ca.SX.sym("q")
    lift_max = max_cam_lift_m(PS)
    f = ca.Function("lift", [q], [valvetrain.cam_lift(q, opens, closes, lift_max)])
    step = math.radians(0.01)
    psi = np.arange(0.0, 2 * math.pi, step)
    h = _num(f.map(len(psi))(psi))
    vel = (h[2:] - h[:-2]) / (2 * step)
    acc = (h[2:] - 2 * h[1:-1] + h[:-2]) / step ** 2
    duration = math.radians(closes - opens) / 2.0
    jerk_max = lift_max * 32 * math.pi ** 2 / duration ** 3
    acc_max = lift_max * 8 * math.pi / duration ** 2
    vel_max = lift_max * 4 / duration
    assert np.max(np.abs(np.diff(h))) <= 1.001 * vel_max * step
    assert np.max(np.abs(np.diff(vel))) <= 1.001 * acc_max * step
    assert np.max(np.abs(np.diff(acc))) <= 1.02 * jerk_max * step
    assert np.max(np.abs(acc)) == pytest.approx(acc_max, rel=1e-3)  # the bound is attained
    assert h.max() == pytest.approx(lift_max, rel=1e-9)
    assert h.min() == 0.0


# ----------------------------------------------------------------------------------------
# Smooth contact and backlash laws
# ----------------------------------------------------------------------------------------
def test_ramp_tends_to_max_with_error_at_most_half_eps():
    z = np.linspace(-1e-3, 1e-3, 20001)
    for eps in (1e-4, 1e-5, 1e-6):
        err = _num(smooth.ramp(z, eps)) - np.maximum(z, 0.0)
        assert np.all(err >= 0.0)
        assert np.max(err) <= eps / 2 * (1 + 1e-12)


def test_dead_zone_tends_to_exact_dead_zone():
    """The backlash law is the exact dead zone except within eps of a wall, where it is at
    most 3 eps / 16 off (at the wall itself); odd in z."""
    half = 5e-5
    z = np.linspace(-3e-4, 3e-4, 60001)
    exact = np.sign(z) * np.maximum(np.abs(z) - half, 0.0)
    for eps in (3e-6, 3e-7, 3e-8):
        err = np.abs(_num(smooth.dead_zone(z, half, eps)) - exact)
        assert np.max(err) <= 3 * eps / 16 * (1 + 1e-9)
        far = np.abs(np.abs(z) - half) >= eps * (1 + 1e-9)
        assert np.max(err[far]) <= 1e-12 * half  # exact away from the rounded edges
    odd = _num(smooth.dead_zone(-z, half, 3e-6)) + _num(smooth.dead_zone(z, half, 3e-6))
    assert np.max(np.abs(odd)) < 1e-18


def test_contact_ramp_is_exactly_zero_apart_and_exact_in_contact():
    """contact_ramp: 0 for z <= -eps, z for z >= eps, 3 eps / 16 at z = 0; slope 0 / 1
    outside the blend and 1/2 at its centre."""
    eps = 2e-7
    z = np.linspace(-1e-5, 1e-5, 20001)
    f = _num(smooth.contact_ramp(z, eps))
    assert np.all(f[z <= -eps] == 0.0)
    np.testing.assert_allclose(f[z >= eps], z[z >= eps], rtol=1e-12)
    assert _num(smooth.contact_ramp(0.0, eps))[0] == pytest.approx(3 * eps / 16, rel=1e-12)
    slope = _num(smooth.contact_ramp_slope(z, eps))
    assert np.all(slope[z <= -eps] == 0.0) and np.all(slope[z >= eps] == 1.0)
    assert _num(smooth.contact_ramp_slope(0.0, eps))[0] == pytest.approx(0.5, rel=1e-12)


def test_potentials_are_integrals_of_their_laws():
    """d/dz potential = law (central differences), slope = d law/dz, potential(0) = 0."""
    half, eps = 5e-5, 3e-6
    z = np.linspace(-2e-4, 2e-4, 4001)
    h = 1e-9
    pairs = [
        (lambda s: smooth.dead_zone_potential(s, half, eps), lambda s: smooth.dead_zone(s, half,
                                                                                         eps)),
        (lambda s: smooth.ramp_potential(s, eps), lambda s: smooth.ramp(s, eps)),
        (lambda s: smooth.dead_zone(s, half, eps), lambda s: smooth.dead_zone_slope(s, half,
                                                                                     eps)),
        (lambda s: smooth.ramp(s, eps), lambda s: smooth.ramp_slope(s, eps)),
        (lambda s: smooth.contact_ramp_potential(s, eps), lambda s: smooth.contact_ramp(s, eps)),
        (lambda s: smooth.contact_ramp(s, eps), lambda s: smooth.contact_ramp_slope(s, eps)),
    ]
    for integral, law in pairs:
        fd = (_num(integral(z + h)) - _num(integral(z - h))) / (2 * h)
        value = _num(law(z))
        assert np.max(np.abs(fd - value)) <= 1e-6 * max(np.max(np.abs(value)), 1e-4)
    assert _num(smooth.dead_zone_potential(0.0, half, eps))[0] == 0.0
    assert _num(smooth.ramp_potential(0.0, eps))[0] == 0.0
    # inside the gap the teeth are apart: no force and no stored energy at all
    assert abs(_num(smooth.dead_zone(0.0, half, eps))[0]) == 0.0
    assert _num(smooth.dead_zone(0.5 * half, half, eps))[0] == 0.0
    assert _num(smooth.dead_zone_potential(0.5 * half, half, eps))[0] == 0.0


def test_mean_gas_torque_is_the_indicated_work_per_cycle(knob_model):
    """Energy: the cycle-mean torque times the 4 pi of one cycle is the indicated work
    W = closed integral of (p - p_in) dV. V is taken here from the crank-slider geometry
    written independently (law of cosines: pin-to-crank distance r cos phi + sqrt(l^2 -
    r^2 sin^2 phi)), so the torque arm, the piston area and the force all enter the check.
    Trapezoid rule on a 0.02 deg grid of a periodic integrand: error far below 1e-6."""
    rpm = 1600.0
    model = knob_model
    p = model.parameter_vector(PS, rpm=rpm, load=1.0, inertia_force_scale=0.0)
    deg = np.arange(0.0, 720.0, 0.02)
    t = deg / (6.0 * rpm)
    y = _outputs(model, t, np.zeros((len(model.state_names), len(t))), p)
    torque = y[model.output_index["gas_torque_n_m"]]
    pressure = y[model.output_index["cylinder_pressure_pa"]]
    r, rod = PS["stroke_m"] / 2.0, PS["conrod_length_m"]
    phi = np.deg2rad(deg)
    pin = r * np.cos(phi) + np.sqrt(rod ** 2 - (r * np.sin(phi)) ** 2)
    volume = math.pi / 4.0 * PS["bore_m"] ** 2 * (r + rod - pin)
    gauge = pressure - PS["intake_pressure_pa"]
    # periodic closed loop: append the first point to close the cycle
    work = np.sum(0.5 * (gauge[1:] + gauge[:-1]) * np.diff(volume))
    work += 0.5 * (gauge[-1] + gauge[0]) * (volume[0] - volume[-1])
    assert torque.mean() * 4.0 * math.pi == pytest.approx(work, rel=1e-6)
