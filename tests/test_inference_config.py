"""Zone tables, default likelihoods and the [inference] config table."""

import math

import numpy as np
import pytest

from enginehealth import COMPONENTS
from enginehealth.config import load_toml
from enginehealth.errors import ConfigError, InputError
from enginehealth.inference.risk.impact import impact
from enginehealth.inference.risk.likelihood_scale import DEFAULT_LIKELIHOOD, likelihood_for
from enginehealth.inference.risk.matrix import risk
from enginehealth.inference.risk.zones import (
    DEFAULT_ZONE_TABLE,
    ZONE_TABLES,
    ZoneTable,
    get_zone_table,
    zone_letter_of,
    zone_of,
)
from enginehealth.inference.settings import InferenceSettings

# --- zone tables (domain.md section 3) ------------------------------------------------


def test_preset_zone_tables():
    assert DEFAULT_ZONE_TABLE == "iso10816-3-group2-flexible"
    assert {k: t.limits_mm_s for k, t in ZONE_TABLES.items()} == {
        "iso10816-3-group2-flexible": (2.3, 4.5, 7.1),
        "iso10816-3-group2-rigid": (1.4, 2.8, 4.5),
        "iso10816-3-group1-flexible": (3.5, 7.1, 11.0),
    }
    assert get_zone_table(None) is ZONE_TABLES[DEFAULT_ZONE_TABLE]


def test_next_severity_grade():
    assert ZONE_TABLES["iso10816-3-group2-flexible"].next_grade_mm_s == 11.2
    assert ZONE_TABLES["iso10816-3-group2-rigid"].next_grade_mm_s == 7.1  # on the series
    assert ZONE_TABLES["iso10816-3-group1-flexible"].next_grade_mm_s == pytest.approx(
        11.0 * 11.2 / 7.1)


@pytest.mark.parametrize(
    ("vrms", "zone", "letter"),
    [(0.0, "Good", "A"), (2.2999, "Good", "A"), (2.3, "Satisfactory", "B"),
     (4.4999, "Satisfactory", "B"), (4.5, "Unsatisfactory", "C"), (7.1, "Unacceptable", "D"),
     (50.0, "Unacceptable", "D")],
)
def test_zone_of_puts_a_limit_in_the_upper_zone(vrms, zone, letter):
    assert zone_of(vrms) == zone
    assert zone_letter_of(vrms) == letter


def test_zone_of_other_table():
    assert zone_of(2.0, "iso10816-3-group2-rigid") == "Satisfactory"
    assert zone_of(2.0, ZONE_TABLES["iso10816-3-group1-flexible"]) == "Good"


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -1.0, "x"])
def test_zone_of_bad_rms(bad):
    with pytest.raises(InputError, match="vrms_mm_s"):
        zone_of(bad)


@pytest.mark.parametrize(
    ("limits", "words"),
    [
        ((2.0, 2.0, 3.0), ["strictly increasing", "2"]),
        ((3.0, 2.0, 4.0), ["strictly increasing", "B/C limit 2"]),
        ((-1.0, 2.0, 3.0), ["A/B", "-1.0", "> 0"]),
        ((1.0, float("nan"), 3.0), ["B/C", "nan"]),
        ((1.0, 2.0, float("inf")), ["C/D", "inf"]),
        ((1.0, 2.0), ["exactly 3"]),
        ((1.0, "2", 3.0), ["B/C", "'2'"]),
    ],
)
def test_malformed_zone_table(limits, words):
    with pytest.raises(ConfigError) as err:
        ZoneTable("site", limits)
    msg = str(err.value)
    assert "'site'" in msg
    for w in words:
        assert w in msg


def test_zone_table_name_and_lookup():
    with pytest.raises(ConfigError, match="name"):
        ZoneTable("", (1.0, 2.0, 3.0))
    with pytest.raises(ConfigError, match="did you mean 'iso10816-3-group2-rigid'"):
        get_zone_table("iso10816-3-group2-rigi")
    assert ZoneTable("x", [1, 2, 3]).limits_mm_s == (1.0, 2.0, 3.0)


# --- likelihood -----------------------------------------------------------------------


def test_default_likelihoods_are_documented_estimates():
    assert tuple(DEFAULT_LIKELIHOOD) == COMPONENTS
    for c, lk in DEFAULT_LIKELIHOOD.items():
        assert 1.0 <= lk.value <= 5.0, c
        assert "estimate" in lk.reason and len(lk.reason) > 40
        assert likelihood_for(c) == lk.value


def test_defaults_keep_the_healthy_case_at_level_one():
    # the study: risk level 1 everywhere, impact about 1 with spikes to about 1.8;
    # impact up to 2 with the default likelihood must stay at level 1
    imp = np.linspace(1.0, 2.0, 51)
    for c in COMPONENTS:
        _, level = risk(imp, likelihood_for(c))
        assert np.all(level == 1), c
    # and a well-inside-Good velocity gives impact 1, risk rank 1
    score, level = risk(impact(1.0), likelihood_for("piston"))
    assert float(score) == pytest.approx(1.0) and int(level) == 1


def test_likelihood_overrides():
    assert likelihood_for("piston", {"piston": 3}) == 3.0
    assert likelihood_for("crankshaft", {"piston": 3}) == DEFAULT_LIKELIHOOD["crankshaft"].value
    assert likelihood_for("valve_train", {"valve_train": np.float64(2.5)}) == 2.5


@pytest.mark.parametrize(
    ("component", "overrides", "words"),
    [
        ("pistn", None, ["unknown component 'pistn'", "did you mean 'piston'"]),
        ("turbo", None, ["unknown component 'turbo'", "piston"]),
        ("piston", {"piston": 0}, ["overrides['piston']", "outside", "[1, 5]"]),
        ("piston", {"piston": 5.5}, ["5.5", "[1, 5]"]),
        ("piston", {"piston": float("nan")}, ["nan"]),
        ("piston", {"piston": "2"}, ["'2'", "number"]),
        ("piston", {"timing_gears": 2}, ["timing_gears", "did you mean 'timing_gear'"]),
    ],
)
def test_likelihood_bad_input(component, overrides, words):
    with pytest.raises(InputError) as err:
        likelihood_for(component, overrides)
    for w in words:
        assert w in str(err.value)


# --- [inference] config table ---------------------------------------------------------

WHERE = "site.toml [inference]"


def test_default_settings():
    s = InferenceSettings.default()
    assert s.zone_table is ZONE_TABLES[DEFAULT_ZONE_TABLE]
    assert s.likelihood == {c: DEFAULT_LIKELIHOOD[c].value for c in COMPONENTS}
    assert InferenceSettings.from_config(None, WHERE) == s
    assert InferenceSettings.from_config({}, WHERE) == s


def test_settings_from_a_toml_file(tmp_path):
    path = tmp_path / "site.toml"
    path.write_text(
        '[inference]\n'
        'zone_table = { name = "site", limits_mm_s = [2.0, 4.0, 6.5], description = "yard" }\n'
        '[inference.likelihood]\n'
        'piston = 2\n'
        'crankshaft = 1.5\n',
        encoding="utf-8",
    )
    s = InferenceSettings.from_config(load_toml(path)["inference"], f"{path} [inference]")
    assert s.zone_table == ZoneTable("site", (2.0, 4.0, 6.5), "yard")
    assert s.likelihood["piston"] == 2.0 and s.likelihood["crankshaft"] == 1.5
    assert s.likelihood["camshaft"] == DEFAULT_LIKELIHOOD["camshaft"].value
    # the custom table drives the impact: 6.5 mm/s is its C/D limit -> High
    assert impact(6.5, s.zone_table) == pytest.approx(4.0, abs=1e-9)


def test_settings_preset_by_name():
    s = InferenceSettings.from_config({"zone_table": "iso10816-3-group1-flexible"}, WHERE)
    assert s.zone_table is ZONE_TABLES["iso10816-3-group1-flexible"]


@pytest.mark.parametrize(
    ("table", "words"),
    [
        ({"zone_tabel": "x"}, ["unknown key 'zone_tabel'", "did you mean 'zone_table'"]),
        ({"zone_table": "iso-rigid"}, ["zone_table", "unknown zone table 'iso-rigid'"]),
        ({"zone_table": 3}, ["zone_table", "int"]),
        ({"zone_table": {"limits": [1, 2, 3]}}, ["unknown key 'limits'", "limits_mm_s"]),
        ({"zone_table": {"name": "a"}}, ["missing key 'limits_mm_s'"]),
        ({"zone_table": {"limits_mm_s": [1, 2]}}, ["limits_mm_s", "3 limits", "[1, 2]"]),
        ({"zone_table": {"limits_mm_s": [1, 3, 2]}}, ["limits_mm_s", "strictly increasing",
                                                      "[1.0, 3.0, 2.0]"]),
        ({"zone_table": {"limits_mm_s": [0, 3, 4]}}, ["limits_mm_s[0]", "allowed range",
                                                      "(0, inf]"]),
        ({"zone_table": {"limits_mm_s": [1, "2", 4]}}, ["limits_mm_s[1]", "expected a number"]),
        ({"zone_table": {"name": 5, "limits_mm_s": [1, 2, 4]}}, ["zone_table.name", "5"]),
        ({"likelihood": 2}, ["likelihood", "expected a table"]),
        ({"likelihood": {"pistons": 2}}, ["likelihood", "'pistons'", "did you mean 'piston'"]),
        ({"likelihood": {"piston": 7}}, ["likelihood.piston", "7", "[1, 5]"]),
        ({"likelihood": {"piston": 0.5}}, ["likelihood.piston", "0.5", "[1, 5]"]),
        ({"likelihood": {"piston": "low"}}, ["likelihood.piston", "expected a number"]),
        ({"likelihood": {"piston": True}}, ["likelihood.piston", "bool"]),
    ],
)
def test_bad_config_names_where_key_value_and_range(table, words):
    with pytest.raises(ConfigError) as err:
        InferenceSettings.from_config(table, WHERE)
    msg = str(err.value)
    assert msg.startswith(WHERE)
    for w in words:
        assert w in msg


def test_config_not_a_table():
    with pytest.raises(ConfigError, match="expected a table"):
        InferenceSettings.from_config(["zone_table"], WHERE)  # type: ignore[arg-type]


def test_settings_are_usable_by_the_scoring():
    s = InferenceSettings.from_config({"likelihood": {"piston": 4}}, WHERE)
    score, level = risk(impact(3.0, s.zone_table), likelihood_for("piston", s.likelihood))
    assert math.isclose(float(score), 9.0, abs_tol=1e-9)  # (L4, I2) -> rank 9
    assert int(level) == 2
