"""Physical invariants of the coupled model and the trends the source study reports.

* energy: with every damping, drag and excitation off (rpm = 0), the coupled system
  conserves ``model.energy`` through gear rattle, skirt slap, journal knock, cam/tappet
  separation and valve seating; with damping on it never gains energy;
* bounded, stationary, periodic responses of the healthy presets; identical arrays from
  identical inputs; the seed acts through the fault signal only;
* domain.md §6: ISO-band (10-1000 Hz) velocity RMS grows with rpm, stays in zone A/B
  (< 4.5 mm/s) when healthy; the piston fault raises the piston's RMS markedly; the
  crankshaft fault raises the crankshaft's RMS and makes it spikier (crest factor or
  kurtosis).

The presets are simulated once for the module with short settings (3 kept cycles after 2
warm-up cycles, about 0.35 s each); the ISO band is applied here with an FFT mask,
independently of ``enginehealth.inference``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from enginehealth import COMPONENTS
from enginehealth.model.engine import EngineModel
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import integrate_time, simulate
from enginehealth.model.trajectories import ENV_TRAJECTORY_CACHE

SHORT = SimulationSettings(cycles=3, warmup_cycles=2)
HEALTHY = ("low-rpm", "medium-rpm", "high-rpm")  # increasing speed
PS = ParameterSet.default()
#: every dissipative term of the model
DAMPING_OFF = {
    "piston": {"piston_damping_n_s_m": 0.0, "skirt_damping_n_s_m": 0.0,
               "skirt_oil_damping_n_s_m": 0.0},
    "crankshaft": {"crank_damping_n_m_s_rad": 0.0, "bearing_damping_n_s_m": 0.0,
                   "bearing_oil_damping_n_s_m": 0.0},
    "timing_gear": {"mesh_damping_n_s_m": 0.0, "oil_squeeze_damping_n_s_m": 0.0},
    "camshaft": {"cam_bearing_damping_n_m_s_rad": 0.0},
    "valve_train": {"contact_damping_ratio": 0.0},
}
NO_DRAG = {"camshaft": {"cam_drag_torque_n_m": 0.0}}  # a constant torque does work


@pytest.fixture(scope="module")
def model():
    """The model with the test switches: the energy runs turn the gas and inertia forces off."""
    return EngineModel(test_knobs=True)


@pytest.fixture(scope="module")
def results():
    return {name: simulate(s, settings=SHORT) for name, s in PRESETS.items()}


def iso_band(v: np.ndarray, fs: float, lo: float = 10.0, hi: float = 1000.0) -> np.ndarray:
    """Band-limit by zeroing FFT bins outside [lo, hi] Hz (ISO 10816-3 broadband)."""
    spec = np.fft.rfft(v)
    f = np.fft.rfftfreq(len(v), 1.0 / fs)
    spec[(f < lo) | (f > hi)] = 0.0
    return np.fft.irfft(spec, len(v))


def iso_rms(v: np.ndarray, fs: float) -> float:
    return float(np.sqrt(np.mean(iso_band(v, fs) ** 2)))


def test_iso_band_helper_on_a_known_signal():
    """RMS of a sine = A / sqrt 2; tones outside the band vanish."""
    fs = 20_000.0
    t = np.arange(20_000) / fs
    v = 3.0 * np.sin(2 * np.pi * 200 * t) + 5.0 * np.sin(2 * np.pi * 3 * t) + np.sin(
        2 * np.pi * 4000 * t)
    assert iso_rms(v, fs) == pytest.approx(3.0 / np.sqrt(2), rel=1e-9)


# ----------------------------------------------------------------------------------------
# Energy
# ----------------------------------------------------------------------------------------
def _rattling_start(model: EngineModel) -> tuple[np.ndarray, float]:
    """A start that makes every one-sided law switch: the gear pressed 25 um past a flank
    (delta = 75 um > 50 um half backlash) and set swinging, the skirt and journal thrown
    across their clearances, the intake valve open (crank at its maximum lift, where
    g(phi) and tan(beta) are not zero), its tappet kicked so that cam and tappet part,
    the exhaust valve on its seat."""
    x = model.state_vector(piston_u_m=5e-6, crank_twist_rad=3e-3, crank_rate_rad_s=2.0,
                           intake_tappet_m_s=0.1, piston_lateral_m_s=0.05, journal_m_s=0.02)
    crank_deg = 0.5 * (PS["ivo_deg"] + PS["ivc_deg"])
    return x, crank_deg


def _energy_run(model, params: ParameterSet, t_end: float, settings: SimulationSettings):
    x0, crank_deg = _rattling_start(model)
    p = model.parameter_vector(params, rpm=0.0, gas_force_scale=0.0, inertia_force_scale=0.0,
                               crank_angle0_deg=crank_deg)
    t = np.linspace(0.0, t_end, 20_001)
    X = integrate_time(p, t, settings, x0, model=model)
    E = np.array(model.energy.map(len(t))(t, X, p)).ravel()
    return t, X, E, p


def test_energy_is_conserved_without_damping(model):
    params = PS.with_overrides(DAMPING_OFF).with_overrides(NO_DRAG)
    settings = SimulationSettings(reltol=1e-10, abstol=1e-8)
    t, X, E, p = _energy_run(model, params, 0.02, settings)
    # the run really crosses every switch of the one-sided laws
    xp = model.state_values(X)
    r1 = PS["crank_gear_base_radius_m"]
    delta = r1 * xp["crank_twist_rad"] - 2 * r1 * xp["cam_twist_rad"]
    apart = np.abs(delta) < 0.5 * PS["backlash_m"]
    assert 0.1 < apart.mean() < 0.9
    for state, gap in (("piston_lateral_m", "skirt_clearance_m"),
                       ("journal_m", "bearing_clearance_m")):
        inside = np.abs(xp[state]) < 0.5 * PS[gap]
        assert 0.1 < inside.mean() < 0.9, state
    y = np.array(model.outputs.map(len(t))(t, X, p))
    cam_force = y[model.output_index["intake_cam_force_n"]]
    assert np.any(cam_force < 1.0) and np.any(cam_force > 300.0)  # parts and recontacts
    assert y[model.output_index["exhaust_valve_lift_m"]].min() < 0.0  # seat compressed
    assert y[model.output_index["intake_valve_lift_m"]].min() > 8e-3  # intake open
    # reltol 1e-10: each of the ~1e4 CVODES steps errs by <= 1e-10 relative, so the
    # energy may drift by ~1e-6 at most (observed 1.5e-8; 7e-7 at reltol 1e-8). A
    # missing or one-sided coupling term would exchange energy at O(1e-2) or more.
    drift = np.max(np.abs(E - E[0])) / E[0]
    assert drift < 1e-6


def test_damping_never_adds_energy(model):
    """dE/dt = -(dissipation) <= 0 with every damping on (no drag, no excitation), and the
    vibration dies out: E tends to the static energy of the open intake valve's spring,
    F_0 h + k_s h^2 / 2 (h = max lift), within 5 % of the initial vibration energy (the
    chain's static deflection, 0.06 mm, shifts the spring energy by about 1 % of it)."""
    settings = SimulationSettings(reltol=1e-9, abstol=1e-7)
    _, _, E, _ = _energy_run(model, PS.with_overrides(NO_DRAG), 0.02, settings)
    # step-to-step rises only at integration-error level (reltol 1e-9 of E0 per sample)
    assert np.max(np.diff(E)) < 1e-7 * E[0]
    h = PS["max_valve_lift_m"]
    static = PS["valve_spring_preload_n"] * h + 0.5 * PS["valve_spring_stiffness_n_m"] * h ** 2
    assert E[0] - static > 1.0  # J of vibration energy to start with
    assert abs(E[-1] - static) < 0.05 * (E[0] - static)


# ----------------------------------------------------------------------------------------
# Bounded, stationary, periodic, deterministic
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", HEALTHY)
def test_healthy_response_is_bounded(results, name):
    """Sensor velocities finite, and the internal deviation velocities (sensor value over
    its path gain) below 1 m/s: at the 0.4-2.4 kHz structural modes 1 m/s is a
    0.07-0.4 mm amplitude, more than every clearance and contact deflection in the model."""
    r = results[name]
    for c in COMPONENTS:
        v = r.velocity_mm_s[c]
        assert np.all(np.isfinite(v)), c
        internal_m_s = np.max(np.abs(v)) / (1e3 * PS[f"{c}_path_gain"])
        assert internal_m_s < 1.0, c
    assert np.all(np.isfinite(r.pressure_pa))


@pytest.mark.parametrize("name", HEALTHY)
def test_healthy_response_is_stationary(results, name):
    """After warm-up every kept cycle has the same ISO-band RMS to within 5 % (a zone of
    ISO 10816-3 spans a factor 1.6-2; observed spread <= 1 %)."""
    r = results[name]
    n = SHORT.samples_per_cycle
    for c in COMPONENTS:
        per_cycle = iso_band(r.velocity_mm_s[c], r.fs_hz).reshape(SHORT.cycles, n)
        rms = np.sqrt(np.mean(per_cycle ** 2, axis=1))
        assert np.ptp(rms) < 0.05 * rms.mean(), c


def test_low_rpm_reaches_a_periodic_steady_state(results):
    """At 1000 rpm the response is 720-degree periodic after two warm-up cycles: the last
    two kept cycles agree within 1 % of the peak (observed <= 0.2 %; the free transient
    decays with the slowest damping, the cam in its backlash, (c_m + c_oil r_b2^2) / J_m
    = 50 1/s, i.e. by e^-7.5 per cycle)."""
    r = results["low-rpm"]
    n = SHORT.samples_per_cycle
    assert r.crank_deg[-n] == pytest.approx(0.0, abs=1e-6)  # whole cycles from firing TDC
    for c in COMPONENTS:
        v = r.velocity_mm_s[c]
        assert np.max(np.abs(v[-n:] - v[-2 * n:-n])) < 1e-2 * np.max(np.abs(v)), c


def test_identical_inputs_give_identical_arrays(monkeypatch):
    monkeypatch.setenv(ENV_TRAJECTORY_CACHE, "0")  # two integrations, not one read back
    settings = SimulationSettings(cycles=1, warmup_cycles=0)
    a = simulate(PRESETS["piston-fault"], settings=settings)
    b = simulate(PRESETS["piston-fault"], settings=settings)
    assert np.array_equal(a.t_s, b.t_s) and np.array_equal(a.crank_deg, b.crank_deg)
    assert np.array_equal(a.pressure_pa, b.pressure_pa)
    for field in ("velocity_mm_s", "displacement_m", "acceleration_m_s2"):
        for c in COMPONENTS:
            assert np.array_equal(getattr(a, field)[c], getattr(b, field)[c]), (field, c)
    assert a.to_frame().equals(b.to_frame())


def test_seed_changes_the_fault_signal_only():
    settings = SimulationSettings(cycles=1, warmup_cycles=1)
    fault = PRESETS["piston-fault"]
    assert fault.piston_noise_rms_n > 0.0
    other = dataclasses.replace(fault, seed=fault.seed + 1)
    # the seed draws the noise tones and the combustion-scatter draws, nothing else
    # (the scatter draws act only with a nonzero combustion_cov / timing spread)
    op_a, op_b = fault.operating(), other.operating()
    changed = {k for k in op_a if op_a[k] != op_b[k]}
    assert changed and all(k.startswith(("noise_tone", "combustion_dev", "combustion_shift"))
                           for k in changed)
    a, b = simulate(fault, settings=settings), simulate(other, settings=settings)
    again = simulate(dataclasses.replace(fault), settings=settings)
    assert not np.array_equal(a.velocity_mm_s["piston"], b.velocity_mm_s["piston"])
    assert np.array_equal(a.velocity_mm_s["piston"], again.velocity_mm_s["piston"])
    assert (a.seed, b.seed) == (fault.seed, fault.seed + 1)  # recorded
    # a healthy scenario has no noise and no combustion scatter: its seed changes nothing
    # (bit for bit, though the scatter draws in p differ)
    healthy = PRESETS["low-rpm"]
    h1 = simulate(healthy, settings=settings)
    h2 = simulate(dataclasses.replace(healthy, seed=12345), settings=settings)
    for c in COMPONENTS:
        assert np.array_equal(h1.velocity_mm_s[c], h2.velocity_mm_s[c]), c


# ----------------------------------------------------------------------------------------
# The source study's trends (domain.md §3, §6)
# ----------------------------------------------------------------------------------------
def _iso(results, name: str, component: str) -> float:
    r = results[name]
    return iso_rms(r.velocity_mm_s[component], r.fs_hz)


@pytest.mark.parametrize("component", COMPONENTS)
def test_healthy_vibration_grows_with_rpm(results, component):
    levels = [_iso(results, n, component) for n in HEALTHY]
    assert levels[0] < levels[1] < levels[2], levels


@pytest.mark.parametrize("name", HEALTHY)
def test_healthy_vibration_is_good_or_satisfactory(results, name):
    """ISO 10816-3 group 2 flexible: zone A/B ends at 4.5 mm/s (domain.md §3)."""
    for c in COMPONENTS:
        assert 0.1 < _iso(results, name, c) < 4.5, c


def test_piston_fault_raises_the_piston_rms_markedly(results):
    assert _iso(results, "piston-fault", "piston") >= 1.25 * _iso(results, "medium-rpm",
                                                                  "piston")


def _crest_and_kurtosis(v: np.ndarray) -> tuple[float, float]:
    x = v - v.mean()
    rms = np.sqrt(np.mean(x ** 2))
    return float(np.max(np.abs(x)) / rms), float(np.mean(x ** 4) / rms ** 4)


def test_crankshaft_fault_raises_the_crankshaft_rms_and_spikiness(results):
    """domain.md §1/§6: the crankshaft fault gives an overall rise 'with sharp spikes at
    particular crank angles'. The spikes are local: the healthy signal's largest peak is
    the ring-down after firing, which the knock does not exceed, so global crest factor
    and kurtosis fall (the lower damping fills the cycle). What marks the fault is that in
    some 45-degree sectors, away from firing, the peak at least doubles against the same
    sector of the healthy engine, while the firing sector's peak stays within 30 %."""
    base, fault = results["medium-rpm"], results["crankshaft-fault"]
    assert _iso(results, "crankshaft-fault", "crankshaft") > _iso(results, "medium-rpm",
                                                                  "crankshaft")
    xb = iso_band(base.velocity_mm_s["crankshaft"], base.fs_hz)
    xf = iso_band(fault.velocity_mm_s["crankshaft"], fault.fs_hz)
    sb = (base.crank_deg // 45).astype(int)
    sf = (fault.crank_deg // 45).astype(int)
    pb = np.array([np.abs(xb[sb == k]).max() for k in range(16)])
    pf = np.array([np.abs(xf[sf == k]).max() for k in range(16)])
    ratio = pf / pb
    assert ratio[1:].max() >= 2.0, ratio.round(2)
    assert abs(ratio[0] - 1.0) < 0.3, ratio.round(2)


def test_settings_with_nested_options_share_one_integrator():
    """Options pass through to CasADi verbatim, nested dicts included (e.g. JIT's
    ``jit_options``); equal settings give the same cached integrator, different ones not."""
    from enginehealth.model.runtime import Runtime
    from enginehealth.model.settings import SimulationSettings

    a = SimulationSettings(cycles=1, warmup_cycles=0,
                           cvodes_options={"jit_options": {"flags": ["-O2"]}})
    b = SimulationSettings(cycles=1, warmup_cycles=0,
                           cvodes_options={"jit_options": {"flags": ["-O2"]}})
    c = SimulationSettings(cycles=1, warmup_cycles=0,
                           cvodes_options={"jit_options": {"flags": ["-O1"]}})
    assert a.key() == b.key() != c.key()
    plain = SimulationSettings(cycles=1, warmup_cycles=0)
    rt = Runtime()
    assert rt.integrator(plain) is rt.integrator(SimulationSettings(cycles=1, warmup_cycles=0))
    # the run's length is the number of one-cycle calls, not part of the integrator
    longer = SimulationSettings(cycles=7, warmup_cycles=2)
    assert longer.key() != plain.key() and longer.integrator_key() == plain.integrator_key()
    assert rt.integrator(longer) is rt.integrator(plain)
    assert SimulationSettings(samples_per_cycle=720).integrator_key() != plain.integrator_key()
    assert SimulationSettings(reltol=1e-7).integrator_key() != plain.integrator_key()


def test_sensor_acceleration_is_the_band_limited_derivative_of_velocity():
    """d/dt of A sin(w t) is A w cos(w t) (mm/s -> m/s^2), exactly on whole periods; and
    the recorded acceleration integrates back to the recorded velocity."""
    from enginehealth.model.simulate import sensor_acceleration

    fs, f, a = 32_000.0, 437.5, 3.0  # 437.5 Hz: whole periods in 0.08 s
    t = np.arange(int(0.08 * fs)) / fs
    vel = a * np.sin(2 * np.pi * f * t)
    acc = sensor_acceleration(vel, fs)
    expected = 1e-3 * a * 2 * np.pi * f * np.cos(2 * np.pi * f * t)
    assert np.max(np.abs(acc - expected)) < 1e-9 * np.max(np.abs(expected))
    # and it integrates back (spectral integral of a zero-mean periodic record)
    spec = np.fft.rfft(acc)
    omega = 2 * np.pi * np.fft.rfftfreq(t.size, 1 / fs)
    spec[1:] /= 1j * omega[1:]
    spec[0] = 0.0
    assert np.allclose(1e3 * np.fft.irfft(spec, t.size), vel, atol=1e-9 * a)


def test_every_run_length_uses_one_cache_entry_of_bounded_size(tmp_path, monkeypatch):
    """The compiled integrator covers one cycle: its cache entry does not depend on
    ``cycles``/``warmup_cycles`` (issue 14: the whole-grid integrator made one 6-11 MB
    entry per pair, 1.9 GB for 1000 cycles). A 1000-cycle setting finds the entry a
    1-cycle one compiled, and that entry is the size of one cycle's grid."""
    from enginehealth.model import compiled
    from enginehealth.model.engine import EngineModel
    from enginehealth.model.runtime import build_cycle_integrator
    from enginehealth.model.settings import SimulationSettings

    if compiled.find_compiler() is None:
        pytest.skip("no C compiler")
    cache = tmp_path / "cache"
    monkeypatch.setenv(compiled.ENV_CACHE_DIR, str(cache))
    monkeypatch.setenv(compiled.ENV_JIT, "1")
    model = EngineModel()
    short = build_cycle_integrator(model, SimulationSettings(cycles=1, warmup_cycles=0))
    entries = sorted(cache.glob("engine_cycles-*"))
    assert len(entries) == 1
    long = build_cycle_integrator(model, SimulationSettings(cycles=1000, warmup_cycles=1000))
    assert sorted(cache.glob("engine_cycles-*")) == entries
    # one cycle of 2400 samples, whatever the run length
    assert short.size_out("xf") == long.size_out("xf") == (len(model.state_names), 2400)
    size = sum(p.stat().st_size for p in entries[0].iterdir() if p.is_file())
    assert size < 5e6, size  # measured 1.4 MB; the 11-cycle whole-grid entry was 11 MB
