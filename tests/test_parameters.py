"""The TF85 parameter set: defaults against the datasheet (domain.md §2), immutability,
overrides, and every validation error (a ConfigError naming the location and quoting the
bad value, and the allowed range where there is one)."""

from __future__ import annotations

import math
import pickle
from dataclasses import replace

import pytest

from enginehealth.config import load_toml
from enginehealth.errors import ConfigError
from enginehealth.model.parameters import (
    SOURCES,
    ParameterSet,
    cam_gear_base_radius_m,
    clearance_volume_m3,
    crank_radius_m,
    crank_ratio,
    displacement_m3,
    max_cam_lift_m,
    mesh_stiffness_n_m,
    piston_area_m2,
)

PS = ParameterSet.default()


# ----------------------------------------------------------------------------------------
# Defaults and derived quantities (domain.md §2)
# ----------------------------------------------------------------------------------------
def test_defaults_are_in_range_with_a_known_source_and_unit():
    for group, table in PS.groups.items():
        for name, p in table.items():
            assert p.lo <= p.value <= p.hi, (group, name)
            assert p.source in SOURCES, (group, name)
            assert p.note, (group, name)
            # the unit is part of the key (SI suffix) or the quantity is dimensionless
            assert "_" in name, name
    assert len(PS.names()) == len(set(PS.names()))


def test_datasheet_values_and_derived_quantities():
    assert PS["bore_m"] == 0.085 and PS["stroke_m"] == 0.087
    assert crank_radius_m(PS) == pytest.approx(0.0435)
    assert piston_area_m2(PS) == pytest.approx(5.675e-3, rel=1e-3)
    assert displacement_m3(PS) == pytest.approx(493e-6, rel=2e-3)  # 493 cm^3
    cr = PS["compression_ratio"]
    assert 17.5 <= cr <= 20.0
    # CR = (V_d + V_c) / V_c
    assert (displacement_m3(PS) + clearance_volume_m3(PS)) / clearance_volume_m3(PS) == (
        pytest.approx(cr))
    assert crank_ratio(PS) == pytest.approx(0.30, abs=0.01)
    # ISO 6336-1: 17.5 N/(mm um) = 1.75e10 N/m^2 per unit face width, 15 mm face
    assert mesh_stiffness_n_m(PS) == pytest.approx(17.5e9 * 0.015)
    assert cam_gear_base_radius_m(PS) == 2 * PS["crank_gear_base_radius_m"]  # 2:1 timing
    assert max_cam_lift_m(PS) * PS["rocker_ratio"] == pytest.approx(8.5e-3)
    # Yanmar service manuals: backlash 0.05-0.15 mm new
    assert 0.05e-3 <= PS["backlash_m"] <= 0.15e-3


def test_domain_valve_timing():
    """IVO 15 deg bTDC, IVC 40 deg aBDC, EVO 45 deg bBDC, EVC 12 deg aTDC (0 = firing TDC,
    360 = gas-exchange TDC)."""
    assert PS["ivo_deg"] == 360 - 15 and PS["ivc_deg"] == 540 + 40
    assert PS["evo_deg"] == 180 - 45 and PS["evc_deg"] == 360 + 12


def test_lookup_by_unknown_name_suggests():
    with pytest.raises(KeyError, match="piston_mass_kg"):
        PS["piston_mas_kg"]
    with pytest.raises(KeyError, match="piston_mass_kg"):
        PS.param("piston_mas_kg")


# ----------------------------------------------------------------------------------------
# Immutability and overrides
# ----------------------------------------------------------------------------------------
def test_parameter_set_is_immutable():
    with pytest.raises(TypeError):
        PS.groups["piston"]["piston_mass_kg"] = None  # type: ignore[index]
    with pytest.raises(TypeError):
        PS.groups["new"] = {}  # type: ignore[index]


def test_override_returns_a_new_validated_set_and_records_the_source():
    new = PS.with_overrides({"piston": {"piston_mass_kg": 1.2}, "valve_train": {"ivo_deg": 340}})
    assert new["piston_mass_kg"] == 1.2 and new["ivo_deg"] == 340.0
    assert new.param("piston_mass_kg").source == "user"
    assert PS["piston_mass_kg"] == 0.9  # the original is untouched
    assert new["piston_stiffness_n_m"] == PS["piston_stiffness_n_m"]
    # range bounds are inclusive
    p = PS.param("piston_mass_kg")
    assert PS.with_overrides({"piston": {"piston_mass_kg": p.hi}})["piston_mass_kg"] == p.hi


def test_toml_overrides(tmp_path):
    cfg = tmp_path / "engine.toml"
    cfg.write_text("[parameters.piston]\npiston_mass_kg = 1.1\n"
                   "[parameters.crankshaft]\ncrank_damping_n_m_s_rad = 3\n")
    data = load_toml(cfg)
    ps = ParameterSet.from_toml_table(data["parameters"], f"{cfg}: parameters")
    assert ps["piston_mass_kg"] == 1.1 and ps["crank_damping_n_m_s_rad"] == 3.0


def test_pickle_roundtrip():
    new = PS.with_overrides({"piston": {"piston_mass_kg": 1.2}})
    back = pickle.loads(pickle.dumps(new))
    assert back.names() == new.names()
    assert [back[n] for n in back.names()] == [new[n] for n in new.names()]


# ----------------------------------------------------------------------------------------
# Validation errors
# ----------------------------------------------------------------------------------------
def _error(overrides, where: str = "cfg.toml: parameters") -> str:
    with pytest.raises(ConfigError) as info:
        PS.with_overrides(overrides, where)
    return str(info.value)


def test_unknown_group_is_named_with_a_suggestion():
    msg = _error({"pistn": {"piston_mass_kg": 1.0}})
    assert "cfg.toml: parameters" in msg and "'pistn'" in msg
    assert "did you mean 'piston'" in msg


def test_unknown_parameter_is_named_with_a_suggestion_and_the_allowed_keys():
    msg = _error({"piston": {"piston_mas_kg": 1.0}})
    assert "cfg.toml: parameters.piston" in msg and "'piston_mas_kg'" in msg
    assert "did you mean 'piston_mass_kg'" in msg
    assert "piston_stiffness_n_m" in msg  # allowed keys listed


def test_parameter_in_the_wrong_group_is_rejected():
    msg = _error({"crankshaft": {"piston_mass_kg": 1.0}})
    assert "parameters.crankshaft" in msg and "'piston_mass_kg'" in msg


@pytest.mark.parametrize(("value", "shown"), [
    ("0.9", "str '0.9'"), (True, "bool True"), ([1.0], "list [1.0]"), (None, "None")])
def test_non_number_is_rejected_quoting_it(value, shown):
    msg = _error({"piston": {"piston_mass_kg": value}})
    assert "cfg.toml: parameters.piston.piston_mass_kg" in msg
    assert "expected a number" in msg and shown in msg


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_is_rejected(value):
    msg = _error({"piston": {"piston_mass_kg": value}})
    assert "parameters.piston.piston_mass_kg" in msg and "finite" in msg
    assert repr(value) in msg


@pytest.mark.parametrize(("group", "name", "value", "range_text"), [
    ("piston", "piston_mass_kg", 50, "[0.1, 20]"),
    ("piston", "piston_mass_kg", 0.05, "[0.1, 20]"),
    ("piston", "piston_damping_n_s_m", -1.0, "[0, 1e+06]"),
    ("timing_gear", "backlash_m", 0.01, "[1e-06, 0.001]"),
    ("valve_train", "ivo_deg", 400, "[300, 380]"),
])
def test_out_of_range_quotes_value_and_range(group, name, value, range_text):
    msg = _error({group: {name: value}})
    assert f"cfg.toml: parameters.{group}.{name}" in msg
    assert f"value {value:g}" in msg and range_text in msg


def test_crank_ratio_of_half_or_more_is_rejected():
    """lambda = r / l must stay below 0.5 (a con-rod shorter than the stroke)."""
    msg = _error({"crank_slider": {"stroke_m": 0.2, "conrod_length_m": 0.19}})
    assert "crank_slider" in msg and "0.526" in msg and "0.5" in msg
    # each value is within its own range; the pair just below the limit is accepted
    assert crank_ratio(PS.with_overrides({"crank_slider": {"stroke_m": 0.2,
                                                            "conrod_length_m": 0.21}})) < 0.5


def test_construction_validates_ranges():
    groups = {g: dict(t) for g, t in PS.groups.items()}
    groups["piston"]["piston_mass_kg"] = replace(groups["piston"]["piston_mass_kg"], value=50.0)
    with pytest.raises(ConfigError, match=r"piston\.piston_mass_kg = 50 .*\[0\.1, 20\]"):
        ParameterSet(groups)
    groups["piston"]["piston_mass_kg"] = replace(groups["piston"]["piston_mass_kg"],
                                                 value=math.nan)
    with pytest.raises(ConfigError, match="piston_mass_kg = nan"):
        ParameterSet(groups)


def test_duplicate_names_across_groups_are_rejected():
    groups = {g: dict(t) for g, t in PS.groups.items()}
    groups["crankshaft"]["piston_mass_kg"] = PS.param("piston_mass_kg")
    with pytest.raises(ConfigError, match="unique.*piston_mass_kg"):
        ParameterSet(groups)


def test_group_that_is_not_a_table_is_rejected_quoting_it():
    """``[parameters] piston = 5`` in a TOML file: the message names the location and the
    value that was given instead of a table."""
    msg = _error({"piston": 5})
    assert "cfg.toml: parameters.piston" in msg and "table" in msg
    assert "5" in msg.replace("cfg.toml", "")


@pytest.mark.parametrize("table", [5, "piston", [1, 2]])
def test_parameters_that_are_not_a_table_raise_config_error(table):
    """``parameters = 5`` in a TOML file must be a ConfigError (the CLI turns only those
    into a clean exit), naming the location and the value."""
    with pytest.raises(ConfigError) as info:
        ParameterSet.from_toml_table(table, "cfg.toml: parameters")
    msg = str(info.value)
    assert "cfg.toml: parameters" in msg and "table" in msg and repr(table) in msg


# -- priors (issue 24): what is known of each value on a particular engine ---------------

def test_every_uncertain_parameter_has_a_prior_and_the_exceptions_say_why():
    from enginehealth.model.parameters import PRIORS
    ps = ParameterSet.default()
    for g, t in ps.groups.items():
        for n, p in t.items():
            if p.source in ("datasheet", "derived"):
                assert p.prior.kind == "none", n  # a datasheet value is not calibrated
                continue
            assert n in PRIORS, f"{g}.{n} ({p.source}) has no prior"
            if p.prior.kind == "none":  # numerical settings and fault fields: a reason
                assert p.prior.note, n
            else:
                assert p.prior.sd > 0 and p.prior.note, n
                lo, hi = p.prior.interval(p.value)
                assert lo < p.value < hi, n
    # the spreads of domain.md section 8
    assert ps.param("piston_mass_kg").prior.sd == pytest.approx(0.10)      # masses 10 %
    assert ps.param("crank_damping_n_m_s_rad").prior.sd >= 0.3             # oil: a factor
    assert ps.param("injection_timing_deg").prior.kind == "normal"         # within a degree
    assert ps.param("injection_timing_deg").prior.sd == 1.0
    lo, hi = ps.param("skirt_clearance_m").prior.interval(6e-5, z=1.5)     # 0.045-0.08 mm
    assert 0.040e-3 < lo < 0.050e-3 and 0.075e-3 < hi < 0.085e-3


def test_a_prior_follows_its_parameter_through_overrides_and_a_lognormal_interval_is_a_factor():
    ps = ParameterSet.default().with_overrides({"piston": {"piston_mass_kg": 1.2}})
    p = ps.param("piston_mass_kg")
    assert p.source == "user" and p.prior.kind == "lognormal"
    lo, hi = p.prior.interval(p.value)
    assert hi / p.value == pytest.approx(p.value / lo)  # symmetric in log
    assert hi / p.value == pytest.approx(math.exp(1.96 * 0.10))


def test_bad_priors_are_refused():
    from enginehealth.model.parameters import Prior
    with pytest.raises(ConfigError, match="kind"):
        Prior("uniform", 0.1)
    with pytest.raises(ConfigError, match="sd"):
        Prior("lognormal", 0.0)
    with pytest.raises(ConfigError, match="sd"):
        Prior("none", 0.1)
