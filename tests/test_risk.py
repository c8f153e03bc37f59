"""Fuzzy risk matrix against the published matrix (domain.md section 4) and skfuzzy.control."""

import numpy as np
import pandas as pd
import pytest
from skfuzzy import control as ctrl

from enginehealth.errors import InputError
from enginehealth.inference.risk.mamdani import MamdaniSystem
from enginehealth.inference.risk.matrix import RISK_LEVELS, RISK_MATRIX, FuzzyRisk, risk, risk_level

# The source study's matrix exactly as printed: rows likelihood 5 (Almost Certain) down to
# 1 (Rare), columns impact 1 (Very Low) .. 5 (Very High).
PUBLISHED = [
    [7, 12, 17, 22, 25],
    [4, 9, 14, 19, 24],
    [3, 8, 13, 18, 23],
    [2, 6, 11, 16, 21],
    [1, 5, 10, 15, 20],
]
# Level bands used with the matrix: level -> inclusive rank range.
BANDS = {1: (1, 5), 2: (6, 11), 3: (12, 15), 4: (16, 19), 5: (20, 25)}
CELLS = [(lik, imp) for lik in range(1, 6) for imp in range(1, 6)]


def published_rank(lik, imp):
    return PUBLISHED[5 - lik][imp - 1]


def band_of(rank):
    (level,) = [lv for lv, (lo, hi) in BANDS.items() if lo <= rank <= hi]
    return level


@pytest.fixture(scope="module")
def fr():
    return FuzzyRisk()


def test_matrix_is_the_published_one():
    for lik, imp in CELLS:
        assert RISK_MATRIX[lik - 1, imp - 1] == published_rank(lik, imp)
    assert sorted(RISK_MATRIX.ravel()) == list(range(1, 26))


def test_levels_labels_and_actions():
    assert {k: v.score_range for k, v in RISK_LEVELS.items()} == BANDS
    assert [RISK_LEVELS[k].label for k in range(1, 6)] == [
        "Low", "Low–Moderate", "Moderate", "High", "Very High"]
    assert RISK_LEVELS[1].action.lower().startswith("monitor")
    assert "inspect" in RISK_LEVELS[2].action.lower()
    assert "corrective" in RISK_LEVELS[3].action.lower()
    assert "reduce load" in RISK_LEVELS[4].action.lower()
    assert "stop" in RISK_LEVELS[5].action.lower()
    assert all(RISK_LEVELS[k].level == k for k in RISK_LEVELS)


@pytest.mark.parametrize(("lik", "imp"), CELLS)
def test_every_cell_scores_its_rank_and_level(lik, imp):
    score, level = risk(imp, lik)
    rank = published_rank(lik, imp)
    assert abs(float(score) - rank) <= 0.5
    assert abs(float(score) - rank) <= 1e-9  # symmetric output term: the rank itself
    assert int(level) == band_of(rank)


def test_level_bands_from_score():
    for rank in range(1, 26):
        for s in (rank - 0.49, rank, rank + 0.49):
            if 1 <= s <= 25:
                assert risk_level(s) == band_of(rank)
    assert risk_level(5.5) == 2 and risk_level(5.4999) == 1  # a cut belongs to the upper level


def test_score_is_monotone_between_cells(fr):
    g = np.linspace(1.0, 5.0, 401)
    imp, lik = np.meshgrid(g, g)  # rows: likelihood
    score, level = fr.evaluate(imp, lik)
    assert score.shape == (401, 401)
    assert np.diff(score, axis=1).min() >= -1e-12  # along impact
    assert np.diff(score, axis=0).min() >= -1e-12  # along likelihood
    assert np.diff(level, axis=1).min() >= 0 and np.diff(level, axis=0).min() >= 0
    assert score.min() >= 1.0 and score.max() <= 25.0


def test_score_is_close_to_bilinear_interpolation_of_the_matrix(fr):
    # product AND + equal, nearly rectangular rank terms: weights mu_i(L) mu_j(I)
    g = np.linspace(1.0, 5.0, 81)
    imp, lik = np.meshgrid(g, g)
    score, _ = fr.evaluate(imp, lik)
    i0 = np.minimum(np.floor(imp).astype(int), 4)
    l0 = np.minimum(np.floor(lik).astype(int), 4)
    ti, tl = imp - i0, lik - l0
    m = np.array(PUBLISHED[::-1], dtype=float)  # rows likelihood 1..5
    bilinear = ((1 - tl) * (1 - ti) * m[l0 - 1, i0 - 1] + (1 - tl) * ti * m[l0 - 1, i0]
                + tl * (1 - ti) * m[l0, i0 - 1] + tl * ti * m[l0, i0])
    assert np.abs(score - bilinear).max() <= 0.04


def test_min_and_would_break_monotonicity_in_likelihood():
    # why the AND is the product (module docstring): rank 5 at (L1, I2) outranks rank 2
    # at (L2, I1), and min gives both row-1 rules the same strength
    score_min, _ = FuzzyRisk("min").evaluate(1.1, [1.95, 2.0])
    assert score_min[0] > score_min[1]
    score_prod, _ = FuzzyRisk().evaluate(1.1, [1.95, 2.0])
    assert score_prod[0] < score_prod[1]


def test_broadcasting_and_shapes():
    score, level = risk(np.array([[1.0], [2.0], [3.0]]), np.array([1.0, 5.0]))
    assert score.shape == level.shape == (3, 2)
    assert level.dtype.kind == "i"
    np.testing.assert_allclose(score, [[1, 7], [5, 12], [10, 17]], atol=1e-9)
    s0, l0 = risk(2.0, 1.0)
    assert s0.shape == () and int(l0) == 1


def test_healthy_case_stays_level_one_with_rare_likelihood():
    # the study's scenarios: impact about 1 with spikes to about 1.8, likelihood low
    score, level = risk(np.linspace(1.0, 2.0, 101), 1.0)
    assert np.all(level == 1)


def test_rule_strengths_table(fr):
    df = fr.rule_strengths([1.0, 1.5], [2.0, 1.0])
    assert isinstance(df, pd.DataFrame) and df.shape == (2, 25)
    assert df.columns[5] == "Likelihood 2 (Unlikely) & Impact 1 (Very Low) -> 2"
    assert df.columns[0] == "Likelihood 1 (Rare) & Impact 1 (Very Low) -> 1"
    assert df.columns[24] == "Likelihood 5 (Almost Certain) & Impact 5 (Very High) -> 25"
    assert list(df.index.names) == ["impact", "likelihood"]
    row0 = df.iloc[0]
    assert row0.iloc[5] == pytest.approx(1.0) and row0.drop(row0.index[5]).max() == 0.0
    # impact 1.5, likelihood 1: half "I1", half "I2" in the Rare row (product AND)
    row1 = df.iloc[1]
    assert row1.iloc[0] == pytest.approx(0.5) and row1.iloc[1] == pytest.approx(0.5)
    assert row1.sum() == pytest.approx(1.0)


def _reference(cs, pairs):
    sim = ctrl.ControlSystemSimulation(cs, cache=False)
    out = np.empty(len(pairs))
    for k, (imp, lik) in enumerate(pairs):
        sim.input["impact"] = float(imp)
        sim.input["likelihood"] = float(lik)
        sim.compute()
        out[k] = sim.output["risk_score"]
    return out


def test_equals_skfuzzy_control_sample_by_sample(fr, monkeypatch):
    cs = fr.control_system()
    assert isinstance(cs, ctrl.ControlSystem)
    assert len(list(cs.rules)) == 25
    for ante in cs.antecedents:
        np.testing.assert_array_equal(ante.universe, fr.universe)
    rng = np.random.default_rng(20240601)
    pairs = np.column_stack([rng.uniform(1, 5, 1000), rng.uniform(1, 5, 1000)])
    cells = np.array([(imp, lik) for lik, imp in CELLS], dtype=float)
    # plain skfuzzy.control (about 30 ms per pair: it rebuilds the rule order graph on
    # every compute) on the 25 cells and the first 25 random pairs
    plain = _reference(cs, np.vstack([cells, pairs[:25]]))
    # the same with the rule order memoised (deterministic, no arithmetic changes)
    order = list(cs.rules)
    monkeypatch.setattr(ctrl.ControlSystem, "rules", property(lambda self: iter(order)))
    ref = _reference(cs, pairs)
    np.testing.assert_array_equal(ref[:25], plain[25:])
    # through the public engine, which is the same arithmetic as skfuzzy (round-off only)
    assert isinstance(fr.system, MamdaniSystem) and fr.system.and_func == "product"
    score, _ = fr.evaluate(pairs[:, 0], pairs[:, 1])
    np.testing.assert_allclose(score, ref, rtol=0, atol=1e-12)
    score_cells, _ = fr.evaluate(cells[:, 0], cells[:, 1])
    np.testing.assert_allclose(score_cells, plain[:25], rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("imp", "lik", "words"),
    [
        (np.nan, 1.0, ["impact", "nan"]),
        (1.0, np.inf, ["likelihood", "inf"]),
        (1.0, 0.5, ["likelihood", "0.5", "[1, 5]"]),
        (1.0, 6, ["likelihood", "6"]),
        ([1.0, 5.5], 1.0, ["impact", "5.5", "index 1"]),
        ("high", 1.0, ["impact", "numeric"]),
    ],
)
def test_bad_input(imp, lik, words):
    with pytest.raises(InputError) as err:
        risk(imp, lik)
    for w in words:
        assert w in str(err.value)


def test_bad_score_and_option():
    with pytest.raises(InputError, match="score"):
        risk_level(26.0)
    with pytest.raises(InputError, match="and_method"):
        FuzzyRisk("max")
