"""Scenarios as data: the five presets of the source study (domain.md §6), what a scenario
does to the parameters and the excitation, user scenarios from TOML, and every table
error (a ConfigError naming the file, the key and the bad value or the allowed range)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from enginehealth.config import load_toml
from enginehealth.errors import ConfigError
from enginehealth.model.engine import STATE_NAMES, EngineModel
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.scenarios import (
    NOISE_BAND_HZ,
    PRESETS,
    STUDY_PRESETS,
    Scenario,
    load_scenarios,
    resolve,
    scenario_from_table,
)

PS = ParameterSet.default()
WHERE = "cfg.toml"


# ----------------------------------------------------------------------------------------
# Presets (domain.md §2 operating points, §6 scenarios)
# ----------------------------------------------------------------------------------------
def test_presets_are_the_five_scenarios_of_the_study():
    assert list(STUDY_PRESETS) == ["high-rpm", "medium-rpm", "low-rpm", "piston-fault",
                                   "crankshaft-fault"]
    assert list(PRESETS)[:5] == list(STUDY_PRESETS)
    # rated speed 2200, maximum-torque speed 1600, low 1000 rpm; faults at medium speed
    assert [PRESETS[n].rpm for n in STUDY_PRESETS] == [2200.0, 1600.0, 1000.0, 1600.0,
                                                       1600.0]
    for name in ("high-rpm", "medium-rpm", "low-rpm"):
        assert PRESETS[name].healthy and PRESETS[name].baseline_name == name
    for name in ("piston-fault", "crankshaft-fault"):
        s = PRESETS[name]
        assert not s.healthy
        assert s.baseline == "medium-rpm"  # healthy reference at the same speed
        assert s.seed != 0  # seeded, and the seed is part of the scenario's record
        assert s.to_dict()["seed"] == s.seed


def test_piston_fault_degrades_the_piston_and_crank_fault_the_crankshaft():
    """A damping fault is a lower c_p (piston) or c_c (crankshaft) (domain.md §1)."""
    pf = PRESETS["piston-fault"].parameters(PS)
    cf = PRESETS["crankshaft-fault"].parameters(PS)
    assert pf["piston_damping_n_s_m"] < PS["piston_damping_n_s_m"]
    assert pf["crank_damping_n_m_s_rad"] == PS["crank_damping_n_m_s_rad"]
    assert cf["crank_damping_n_m_s_rad"] < PS["crank_damping_n_m_s_rad"]
    assert cf["piston_damping_n_s_m"] == PS["piston_damping_n_s_m"]
    for name in ("high-rpm", "medium-rpm", "low-rpm"):
        healthy = PRESETS[name].parameters(PS)
        assert [healthy[n] for n in PS.names()] == [PS[n] for n in PS.names()]


@pytest.mark.parametrize(("field", "targets"), [
    ("piston_damping_factor", ("piston_damping_n_s_m", "skirt_damping_n_s_m")),
    ("crankshaft_damping_factor", ("crank_damping_n_m_s_rad", "bearing_damping_n_s_m")),
    ("piston_clearance_factor", ("skirt_clearance_m",)),
    ("bearing_clearance_factor", ("bearing_clearance_m",)),
])
def test_factors_multiply_the_documented_parameters(field, targets):
    s = dataclasses.replace(PRESETS["medium-rpm"], name="x", **{field: 0.5})
    ps = s.parameters(PS)
    for n in PS.names():
        expected = PS[n] * 0.5 if n in targets else PS[n]
        assert ps[n] == pytest.approx(expected, rel=1e-15), n


def test_operating_point_and_seeded_noise_tones():
    s = PRESETS["piston-fault"]
    op = s.operating()
    assert op["rpm"] == s.rpm and op["load"] == s.load
    assert op == s.operating()  # deterministic
    freqs = [v for k, v in op.items() if k.startswith("noise_tone") and k.endswith("_hz")]
    phases = [v for k, v in op.items() if k.endswith("_phase_rad")]
    assert len(freqs) == len(phases) > 0
    assert all(NOISE_BAND_HZ[0] <= f <= NOISE_BAND_HZ[1] for f in freqs)
    assert all(0.0 <= ph < 2 * math.pi for ph in phases)
    assert len(set(freqs)) == len(freqs)  # distinct tones
    unknown = set(op) - set(EngineModel().parameter_names)
    assert not unknown


# ----------------------------------------------------------------------------------------
# The fault excitation lands where the scenario declares it
# ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def knob_model():
    """The model with the test switches (gas and inertia forces off, parts cut loose)."""
    return EngineModel(test_knobs=True)


def _excitation(model: EngineModel, scenario: Scenario, crank_deg: np.ndarray
                ) -> dict[str, np.ndarray]:
    """Lateral piston force and crank torque of the fault excitation alone [N, N m]:
    everything at rest, gas and inertia forces off, piston and gear cut loose, so the
    lateral acceleration is F_fault / m_p and the crank's T_fault / J_c."""
    p = model.parameter_vector(scenario.parameters(PS), **{
        **scenario.operating(), "gas_force_scale": 0.0, "inertia_force_scale": 0.0,
        "couple_piston_crank": 0.0, "couple_crank_cam": 0.0})
    t = crank_deg / (6.0 * scenario.rpm)
    chunk = 4000  # casadi's map grows superlinearly in build time with its size
    f = model.rhs.map(chunk)
    zeros = np.zeros((len(STATE_NAMES), chunk))
    padded = np.concatenate([t, np.full(-len(t) % chunk, t[-1])])
    xdot = np.hstack([np.array(f(padded[i:i + chunk], zeros, p))
                      for i in range(0, len(padded), chunk)])[:, :len(t)]
    rates = model.state_values(xdot)  # d(scaled x)/dt times the scales: physical rates
    return {"force": rates["piston_lateral_m_s"] * PS["piston_mass_kg"],
            "torque": rates["crank_rate_rad_s"] * PS["crank_inertia_kg_m2"]}


@pytest.mark.parametrize("angles", [(30.0,), (30.0, 400.0)])
def test_slap_pulses_peak_at_the_declared_angles_with_the_declared_force(knob_model, angles):
    s = scenario_from_table("slap", {"rpm": 1200, "piston_slap_force_n": 1000.0,
                                     "piston_slap_deg": list(angles)}, WHERE)
    step = 0.1
    deg = np.arange(0.0, 1440.0, step)  # two cycles
    f = _excitation(knob_model, s, deg)["force"]
    for a in angles:
        for cycle in (0.0, 720.0):
            i = int(round((a + cycle) / step))
            assert f[i] == pytest.approx(1000.0, rel=1e-6)
            # standard deviation piston_slap_width_deg (1.5 deg): e^-1/2 one width away
            j = int(round((a + cycle + 1.5) / step))
            assert f[j] == pytest.approx(1000.0 * math.exp(-0.5), rel=1e-3)
    far = np.min([np.abs((deg - a + 360.0) % 720.0 - 360.0) for a in angles], axis=0) > 15.0
    assert np.max(np.abs(f[far])) < 1e-6 * 1000.0  # nothing elsewhere (720-deg period)


def test_knock_spikes_peak_at_the_declared_angles(knob_model):
    s = scenario_from_table("knock", {"rpm": 1600, "crank_spike_torque_n_m": 40.0,
                                      "crank_spike_deg": [15.0, 200.0]}, WHERE)
    deg = np.arange(0.0, 720.0, 0.1)
    torque = _excitation(knob_model, s, deg)["torque"]
    for a in (15.0, 200.0):
        assert torque[int(round(a / 0.1))] == pytest.approx(40.0, rel=1e-6)
    assert np.max(np.abs(torque)) == pytest.approx(40.0, rel=1e-6)


def test_rough_contact_noise_has_its_rms_inside_its_window_only(knob_model):
    """Noise of piston_noise_rms_n RMS from piston_noise_start_deg to _end_deg of every
    revolution (domain.md §1: about 135-360 deg), nothing elsewhere. 24 incommensurate
    tones over 40 revolutions: the sample RMS is within a few % of the nominal one
    (observed within 0.6 % for four seeds); the logistic window edges (about 3 deg wide)
    leave < 1e-2 of it 15 deg outside."""
    s = PRESETS["piston-fault"]
    deg = np.arange(0.0, 40 * 360.0, 0.5)
    f = _excitation(knob_model, s, deg)["force"]
    within = deg % 360.0
    inside = (within > s.piston_noise_start_deg + 15) & (within < s.piston_noise_end_deg - 15)
    outside = (within > 15.0) & (within < s.piston_noise_start_deg - 15)
    assert np.sqrt(np.mean(f[inside] ** 2)) == pytest.approx(s.piston_noise_rms_n, rel=0.05)
    assert np.sqrt(np.mean(f[outside] ** 2)) < 0.02 * s.piston_noise_rms_n


# ----------------------------------------------------------------------------------------
# User scenarios from TOML
# ----------------------------------------------------------------------------------------
def test_user_scenario_from_toml(tmp_path):
    cfg = tmp_path / "scenarios.toml"
    cfg.write_text('[scenarios.worn-piston-idle]\ndescription = "piston damping at 40 %"\n'
                   "rpm = 900\nload = 0.3\npiston_damping_factor = 0.4\n"
                   "piston_noise_rms_n = 150\nseed = 7\nbaseline = 'low-rpm'\n")
    scenarios = load_scenarios(load_toml(cfg), str(cfg))
    assert list(scenarios)[:len(PRESETS)] == list(PRESETS)
    s = scenarios["worn-piston-idle"]
    assert (s.rpm, s.load, s.piston_damping_factor, s.piston_noise_rms_n, s.seed) == (
        900.0, 0.3, 0.4, 150.0, 7)
    assert s.baseline_name == "low-rpm" and not s.healthy
    assert resolve(["worn-piston-idle", "low-rpm"], scenarios)[0] is s


def test_minimal_user_scenario_takes_the_defaults():
    s = scenario_from_table("plain", {"rpm": 1200}, WHERE)
    assert s.healthy and s.load == Scenario("d", "", rpm=1600.0).load
    assert s.description  # a generated description for reports


def test_resolve_unknown_name_suggests():
    with pytest.raises(ConfigError, match=r"'medum-rpm'.*did you mean 'medium-rpm'"):
        resolve(["medum-rpm"], PRESETS)


# ----------------------------------------------------------------------------------------
# Table errors
# ----------------------------------------------------------------------------------------
def _error(body, name: str = "x") -> str:
    with pytest.raises(ConfigError) as info:
        load_scenarios({"scenarios": {name: body}}, WHERE)
    return str(info.value)


def test_unknown_key_is_named_with_a_suggestion():
    msg = _error({"rpm": 1000, "rmp": 1000})
    assert "cfg.toml: scenarios.x" in msg and "'rmp'" in msg and "did you mean 'rpm'" in msg


@pytest.mark.parametrize(("key", "value", "expected"), [
    ("rpm", "fast", "expected a number, got str 'fast'"),
    ("load", True, "expected a number, got bool True"),
    ("seed", -1, "expected a non-negative integer, got -1"),
    ("seed", 1.5, "expected a non-negative integer, got 1.5"),
    ("seed", True, "expected a non-negative integer, got True"),
    ("description", 3, "expected a string, got 3"),
    ("baseline", ["low-rpm"], "expected a string, got ['low-rpm']"),
])
def test_wrong_type_is_rejected_quoting_the_value(key, value, expected):
    body = {"rpm": 1000, key: value}
    msg = _error(body)
    assert f"cfg.toml: scenarios.x.{key}" in msg and expected in msg


def test_angle_list_element_of_the_wrong_type():
    msg = _error({"rpm": 1000, "piston_slap_deg": [12.0, "TDC"]})
    assert "scenarios.x.piston_slap_deg[1]" in msg and "str 'TDC'" in msg


@pytest.mark.parametrize(("key", "value", "range_text"), [
    ("rpm", 5000, "[300, 2600]"),
    ("rpm", 100, "[300, 2600]"),
    ("load", 1.5, "[0, 1]"),
    ("piston_damping_factor", 0, "[0.01, 2]"),
    ("bearing_clearance_factor", 10, "[0.5, 5]"),
    ("piston_noise_rms_n", -1, "[0, 5000]"),
])
def test_out_of_range_quotes_value_and_range(key, value, range_text):
    msg = _error({"rpm": 1000, key: value} if key != "rpm" else {key: value})
    assert f"cfg.toml: scenarios.x.{key}" in msg
    assert f"value {value:g}" in msg and range_text in msg


def test_angle_out_of_the_cycle():
    msg = _error({"rpm": 1000, "crank_spike_deg": [15, 800, 1, 2]})
    assert "scenarios.x.crank_spike_deg[1]" in msg and "800" in msg and "[0, 720]" in msg


def test_missing_rpm():
    msg = _error({"load": 0.5})
    assert "cfg.toml: scenarios.x" in msg and "'rpm'" in msg and "[300, 2600]" in msg


@pytest.mark.parametrize(("start", "end"), [(300, 200), (200, 200)])
def test_noise_window_must_start_before_it_ends(start, end):
    msg = _error({"rpm": 1000, "piston_noise_start_deg": start, "piston_noise_end_deg": end})
    assert "cfg.toml: scenarios.x" in msg and f"({start})" in msg and f"({end})" in msg


def test_number_of_angles_must_fit_the_model_slots():
    msg = _error({"rpm": 1000, "crank_spike_deg": [10, 20, 30]})
    assert "scenarios.x.crank_spike_deg" in msg and "3 angles" in msg


def test_unknown_baseline_is_named_with_a_suggestion():
    msg = _error({"rpm": 1000, "baseline": "medum-rpm"})
    assert "scenarios.x.baseline" in msg and "'medum-rpm'" in msg
    assert "did you mean 'medium-rpm'" in msg


def test_preset_name_cannot_be_reused():
    msg = _error({"rpm": 1000}, name="medium-rpm")
    assert "cfg.toml: scenarios.medium-rpm" in msg and "preset" in msg


@pytest.mark.parametrize(("config", "location", "shown"), [
    ({"scenarios": 5}, "cfg.toml", "5"),
    ({"scenarios": {"x": 5}}, "cfg.toml: scenarios.x", "5"),
    ({"scenarios": {"x": {"rpm": 1000, "piston_slap_deg": 12}}},
     "cfg.toml: scenarios.x.piston_slap_deg", "12"),
])
def test_value_of_the_wrong_shape_is_quoted(config, location, shown):
    """A table or list expected, something else given: the message names the location and
    shows what was given."""
    with pytest.raises(ConfigError) as info:
        load_scenarios(config, WHERE)
    msg = str(info.value)
    assert location in msg
    assert shown in msg.replace(location, ""), msg


@pytest.mark.parametrize("name", ["../escape", "a/b", "", "two words", ".hidden"])
def test_scenario_name_must_be_a_safe_folder_name(name):
    """The name becomes the output folder ``DIR/<scenario>/``: a path separator, '..',
    a leading dot, whitespace or an empty name would write outside DIR or hide the
    files. Such names are rejected, quoting the name."""
    msg = _error({"rpm": 1000}, name=name)
    assert repr(name) in msg


@pytest.mark.parametrize(("force_key", "angles_key"), [
    ("piston_slap_force_n", "piston_slap_deg"), ("crank_spike_torque_n_m", "crank_spike_deg")])
def test_pulse_amplitude_without_angles_is_rejected(force_key, angles_key):
    """A slap force or knock torque with no angles to apply it at would silently do
    nothing (and still mark the scenario as not healthy)."""
    msg = _error({"rpm": 1000, force_key: 500.0})
    assert force_key in msg and angles_key in msg


def test_fault_presets_are_the_documented_degradation():
    """docs/scenarios.md table: piston damping x0.3 and skirt clearance x2 (rough contact
    135-360 deg); crankshaft damping x0.3 and bearing clearance x2.5; both at 1600 rpm
    against medium-rpm."""
    base = ParameterSet.default()
    pf = PRESETS["piston-fault"].parameters(base)
    assert pf["piston_damping_n_s_m"] == pytest.approx(0.3 * base["piston_damping_n_s_m"])
    assert pf["skirt_damping_n_s_m"] == pytest.approx(0.3 * base["skirt_damping_n_s_m"])
    assert pf["skirt_clearance_m"] == pytest.approx(2.0 * base["skirt_clearance_m"])
    assert pf["bearing_clearance_m"] == base["bearing_clearance_m"]
    cf = PRESETS["crankshaft-fault"].parameters(base)
    assert cf["crank_damping_n_m_s_rad"] == pytest.approx(0.3 * base["crank_damping_n_m_s_rad"])
    assert cf["bearing_damping_n_s_m"] == pytest.approx(0.3 * base["bearing_damping_n_s_m"])
    assert cf["bearing_clearance_m"] == pytest.approx(2.5 * base["bearing_clearance_m"])
    assert cf["skirt_clearance_m"] == base["skirt_clearance_m"]
    for name in ("piston-fault", "crankshaft-fault"):
        assert PRESETS[name].rpm == 1600.0 and PRESETS[name].baseline == "medium-rpm"
    assert (PRESETS["piston-fault"].piston_noise_start_deg,
            PRESETS["piston-fault"].piston_noise_end_deg) == (135.0, 360.0)


def test_a_user_scenario_cannot_take_the_healthy_twins_name(tmp_path):
    """Issue: a scenario named ``x.healthy`` silently became faulty ``x``'s baseline (ratio
    1.00, no anomaly). The twin's name is reserved, so the collision cannot happen."""
    from enginehealth.model.scenarios import TWIN_SUFFIX, load_scenarios

    config = {"scenarios": {"x": {"rpm": 1600, "piston_damping_factor": 0.3},
                            "x.healthy": {"rpm": 1600, "piston_damping_factor": 0.3}}}
    with pytest.raises(ConfigError, match=r"x\.healthy.*may not end in '\.healthy'"):
        load_scenarios(config, "cfg.toml")
    twin = load_scenarios({"scenarios": {"x": config["scenarios"]["x"]}})["x"].healthy_twin()
    assert twin.name == "x" + TWIN_SUFFIX and twin.healthy
