"""Fuzzy ISO impact: design properties, and equality with skfuzzy.control sample by sample."""

import numpy as np
import pandas as pd
import pytest
from skfuzzy import control as ctrl

from enginehealth.errors import ConfigError, InputError
from enginehealth.inference.risk.impact import FuzzyImpact, impact
from enginehealth.inference.risk.mamdani import MamdaniSystem
from enginehealth.inference.risk.zones import ZONE_TABLES, ZoneTable

DEFAULT = "iso10816-3-group2-flexible"


@pytest.fixture(scope="module")
def fi():
    return FuzzyImpact()


def test_well_inside_good_the_impact_is_exactly_one():
    # only "Good -> Very Low" fires; Very Low is a symmetric triangle centred on 1
    np.testing.assert_allclose(impact([0.0, 0.3, 1.0, 1.8, 2.0]), 1.0, rtol=0, atol=1e-12)


def test_impact_at_each_limit_is_the_upper_zones_grade():
    # transitions lie below each limit, so at the limit only the upper term fires
    np.testing.assert_allclose(impact([2.3, 4.5, 7.1, 11.2]), [2.0, 3.0, 4.0, 5.0], atol=1e-9)
    # ... and in the cores of zones B and C
    np.testing.assert_allclose(impact([3.0, 4.0, 5.0, 6.3]), [2.0, 2.0, 3.0, 3.0], atol=1e-9)


def test_midpoint_of_a_transition_is_halfway():
    # two neighbouring terms at 0.5 each give mirror-image clipped outputs
    mids = [(0.9 * 2.3 + 2.3) / 2, (0.9 * 4.5 + 4.5) / 2, (0.9 * 7.1 + 7.1) / 2, (7.1 + 11.2) / 2]
    np.testing.assert_allclose(impact(mids), [1.5, 2.5, 3.5, 4.5], atol=1e-9)


def test_nine_mm_s_is_at_least_high():
    assert impact(9.0) >= 4.0


@pytest.mark.parametrize("name", list(ZONE_TABLES))
def test_impact_never_decreases_and_stays_on_the_scale(name):
    v = np.linspace(0.0, 25.0, 250_001)
    y = impact(v, name)
    assert np.all(np.diff(y) >= -1e-12)
    assert y.min() >= 1.0 and y.max() <= 5.0
    assert y[0] == pytest.approx(1.0, abs=1e-12) and y[-1] == pytest.approx(5.0, abs=1e-12)


def test_rms_beyond_the_universe_clips_to_the_end(fi):
    top = fi.universe_mm_s[-1]
    assert top == pytest.approx(1.25 * 11.2)
    np.testing.assert_allclose(impact([top, 20.0, 1e6]), 5.0, atol=1e-12)


def test_zone_table_is_selectable():
    rigid = ZONE_TABLES["iso10816-3-group2-rigid"]
    np.testing.assert_allclose(impact([1.4, 2.8, 4.5, 7.1], rigid), [2, 3, 4, 5], atol=1e-9)
    custom = ZoneTable("site", (1.0, 2.0, 3.0))
    np.testing.assert_allclose(impact([0.5, 1.0, 2.0, 3.0], custom), [1, 2, 3, 4], atol=1e-9)
    # 9 mm/s is still zone C for group 1 (C/D at 11 mm/s)
    assert impact(9.0, "iso10816-3-group1-flexible") == pytest.approx(3.0, abs=1e-9)
    with pytest.raises(ConfigError, match="did you mean"):
        impact(1.0, "iso10816-3-group2-rigd")


def test_output_shape_follows_input():
    assert impact(np.ones((3, 4))).shape == (3, 4)
    assert impact(2.0).shape == ()
    assert impact(np.array([])).shape == (0,)


def test_chunked_evaluation_equals_piecewise(fi):
    v = np.random.default_rng(11).uniform(0, 15, 20_011)
    whole = fi.evaluate(v)
    parts = np.concatenate([fi.evaluate(v[i:i + 997]) for i in range(0, v.size, 997)])
    np.testing.assert_allclose(whole, parts, rtol=0, atol=1e-12)  # BLAS may round per batch


def test_rule_strengths_table(fi):
    df = fi.rule_strengths([1.0, (0.9 * 2.3 + 2.3) / 2, 9.15, 30.0])
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns) == ["Good -> Very Low", "Satisfactory -> Low",
                                "Unsatisfactory -> Moderate", "Unacceptable -> High",
                                "Severe -> Very High"]
    assert df.index.name == "vrms_mm_s" and len(df) == 4
    np.testing.assert_allclose(df.iloc[0], [1, 0, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(df.iloc[1], [0.5, 0.5, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(df.iloc[2], [0, 0, 0, 0.5, 0.5], atol=1e-9)
    np.testing.assert_allclose(df.iloc[3], [0, 0, 0, 0, 1], atol=1e-12)
    # the input terms are a partition of unity
    rnd = fi.rule_strengths(np.random.default_rng(5).uniform(0, 20, 500))
    np.testing.assert_allclose(rnd.sum(axis=1), 1.0, atol=1e-12)
    assert (rnd.gt(0).sum(axis=1) <= 2).all()


@pytest.mark.parametrize("name", [DEFAULT, "iso10816-3-group2-rigid"])
def test_equals_skfuzzy_control_sample_by_sample(name):
    fi = FuzzyImpact(name)
    cs = fi.control_system()
    assert isinstance(cs, ctrl.ControlSystem)
    (ante,) = list(cs.antecedents)
    (cons,) = list(cs.consequents)
    np.testing.assert_array_equal(ante.universe, fi.universe_mm_s)
    np.testing.assert_array_equal(cons.universe, fi.output_universe)
    assert sorted(r.label for r in cs.rules) == sorted(fi.rule_names)
    rng = np.random.default_rng(20240601)
    n = 1000 if name == DEFAULT else 300
    v = np.concatenate([rng.uniform(0.0, fi.universe_mm_s[-1], n),
                        [bp for t in fi.breakpoints_mm_s.values() for bp in t], [0.0, 40.0]])
    sim = ctrl.ControlSystemSimulation(cs, cache=False)
    ref = np.empty(v.size)
    for i, x in enumerate(v):
        sim.input["vrms_mm_s"] = float(x)
        sim.compute()
        ref[i] = sim.output["impact"]
    # through the public engine, which is the same arithmetic as skfuzzy (round-off only)
    assert isinstance(fi.system, MamdaniSystem)
    np.testing.assert_allclose(fi.evaluate(v), ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.clip(fi.system.evaluate(v), 1.0, 5.0), fi.evaluate(v))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -0.1, [1.0, -np.inf], "fast"])
def test_bad_rms_raises_input_error(bad):
    with pytest.raises(InputError, match="vrms_mm_s"):
        impact(bad)


def test_bad_rms_message_says_what_and_where():
    with pytest.raises(InputError) as err:
        impact([1.0, 2.0, -3.0])
    msg = str(err.value)
    assert "-3.0" in msg and "index 2" in msg and ">= 0" in msg


@pytest.mark.parametrize("transition", [0.0, 1.0, -0.1, True])
def test_bad_transition(transition):
    with pytest.raises(InputError, match="transition"):
        FuzzyImpact(transition=transition)
