"""The public Mamdani engine on textbook systems whose centroids are computed by hand,
and against skfuzzy.control on a system with overlapping terms and shared consequents."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import skfuzzy as fuzz

from enginehealth.errors import InputError
from enginehealth.inference.risk.mamdani import (
    CentroidEngine,
    MamdaniSystem,
    Rule,
    Variable,
    checked_array,
    fuzzify,
)

X = np.linspace(0.0, 10.0, 11)      # input universe, step 1
Y = np.linspace(0.0, 10.0, 21)      # output universe, step 0.5
A, B = (1.0, 3.0, 5.0), (5.0, 6.0, 9.0)  # output triangles: symmetric, and lopsided


def _input(name: str) -> Variable:
    # "low" falls 1 -> 0 over [0, 10], "high" rises: low(x) = 1 - x/10, high(x) = x/10
    return Variable(name, X, {"low": fuzz.trimf(X, [0, 0, 10]), "high": fuzz.trimf(X, [0, 10, 10])})


def _output() -> Variable:
    return Variable("y", Y, {"A": fuzz.trimf(Y, list(A)), "B": fuzz.trimf(Y, list(B))})


def clipped_triangle(a: float, b: float, c: float, h: float) -> tuple[float, float]:
    """Area and first moment of the triangle (a, b, c) of height 1 cut at height h, by
    geometry: left triangle + rectangle + right triangle."""
    lo, hi = a + h * (b - a), c - h * (c - b)     # where the cut meets the flanks
    parts = [(0.5 * (lo - a) * h, a + 2.0 * (lo - a) / 3.0),
             ((hi - lo) * h, 0.5 * (lo + hi)),
             (0.5 * (c - hi) * h, hi + (c - hi) / 3.0)]
    return sum(p for p, _ in parts), sum(p * m for p, m in parts)


def centroid_by_hand(ha: float, hb: float) -> float:
    """A and B touch only at 5 (both 0 there): the aggregated area is the sum."""
    (a1, m1), (a2, m2) = clipped_triangle(*A, ha), clipped_triangle(*B, hb)
    return (m1 + m2) / (a1 + a2)


def one_input_system() -> MamdaniSystem:
    return MamdaniSystem([_input("x")], _output(),
                         [Rule((("x", "low"),), "A"), Rule((("x", "high"),), "B")])


def two_input_system(and_func: str) -> MamdaniSystem:
    return MamdaniSystem([_input("u"), _input("v")], _output(),
                         [Rule((("u", "low"), ("v", "low")), "A"),
                          Rule((("u", "high"), ("v", "high")), "B")], and_func=and_func)


def test_the_hand_geometry_is_right():
    # a full triangle: area 2 (base 4, height 1), centroid (a + b + c) / 3
    area, moment = clipped_triangle(*B, 1.0)
    assert area == pytest.approx(2.0) and moment / area == pytest.approx(20.0 / 3.0)
    # B cut at 0.5: trapezoid (5, 0) (5.5, .5) (7.5, .5) (9, 0), area 1.5, moment 61/6
    assert clipped_triangle(*B, 0.5) == pytest.approx((1.5, 61.0 / 6.0))


def test_a_rule_fired_fully_alone_gives_its_triangles_centroid():
    s = one_input_system()
    # x = 0: only "low -> A" fires (strength 1): the centre of the symmetric triangle A;
    # x = 10: only "high -> B": the centroid (5 + 6 + 9) / 3 of the lopsided B
    np.testing.assert_allclose(s.evaluate([0.0, 10.0]), [3.0, 20.0 / 3.0], rtol=0, atol=1e-12)


def test_two_rules_at_half_strength():
    # x = 5: both rules at 0.5; A cut at 0.5 has area 1.5 about 3, B cut at 0.5 area 1.5
    # about 61/9, so the centroid is (3 + 61/9) / 2 = 44/9
    s = one_input_system()
    assert s.evaluate(5.0) == pytest.approx(44.0 / 9.0, abs=1e-12)
    assert centroid_by_hand(0.5, 0.5) == pytest.approx(44.0 / 9.0, abs=1e-12)


@pytest.mark.parametrize("x", [1.0, 2.5, 3.7, 6.0, 8.2, 9.9])
def test_one_input_anywhere_matches_the_geometry(x):
    assert one_input_system().evaluate(x) == pytest.approx(
        centroid_by_hand(1.0 - x / 10.0, x / 10.0), abs=1e-12)


def test_min_and_product_and_differ_as_they_should():
    # u = v = 5: min AND fires both rules at 0.5 (-> 44/9); product at 0.25 each
    s_min, s_prod = two_input_system("min"), two_input_system("product")
    assert s_min.evaluate(5.0, 5.0) == pytest.approx(44.0 / 9.0, abs=1e-12)
    assert s_prod.evaluate(5.0, 5.0) == pytest.approx(centroid_by_hand(0.25, 0.25), abs=1e-12)
    assert centroid_by_hand(0.25, 0.25) == pytest.approx(415.0 / 84.0, abs=1e-12)
    # u = 5, v = 2: low = (0.5, 0.8), high = (0.5, 0.2)
    assert s_min.evaluate(5.0, 2.0) == pytest.approx(centroid_by_hand(0.5, 0.2), abs=1e-12)
    assert s_prod.evaluate(5.0, 2.0) == pytest.approx(centroid_by_hand(0.4, 0.1), abs=1e-12)
    np.testing.assert_allclose(s_prod.rule_strengths(5.0, 2.0).to_numpy(), [[0.4, 0.1]],
                               atol=1e-15)


def test_rules_with_one_consequent_aggregate_by_max():
    # both rules conclude A; at x = 3 strengths 0.7 and 0.3: A is cut at 0.7, not 1.0
    s = MamdaniSystem([_input("x")], _output(),
                      [Rule((("x", "low"),), "A"), Rule((("x", "high"),), "A"),
                       Rule((("x", "high"),), "B")])
    a1, m1 = clipped_triangle(*A, 0.7)
    a2, m2 = clipped_triangle(*B, 0.3)
    assert s.evaluate(3.0) == pytest.approx((m1 + m2) / (a1 + a2), abs=1e-12)


def test_a_rule_need_not_name_every_input():
    s = MamdaniSystem([_input("u"), _input("v")], _output(),
                      [Rule((("u", "low"),), "A"), Rule((("v", "high"),), "B")], "product")
    assert s.evaluate(3.0, 6.0) == pytest.approx(centroid_by_hand(0.7, 0.6), abs=1e-12)


def test_no_rule_fired_is_nan_and_inputs_clip_to_the_universe():
    s = MamdaniSystem([_input("x")], _output(), [Rule((("x", "low"),), "A")])
    out = s.evaluate([10.0, 25.0, -3.0])
    assert np.isnan(out[0]) and np.isnan(out[1])  # 25 clips to 10: low = 0
    assert out[2] == pytest.approx(3.0, abs=1e-12)  # -3 clips to 0: low = 1


def test_shapes_broadcast_and_the_strength_table():
    s = two_input_system("product")
    out = s.evaluate(np.array([[0.0], [10.0]]), np.array([0.0, 5.0, 10.0]))
    assert out.shape == (2, 3)
    assert s.evaluate(0.0, 0.0).shape == ()
    assert s.evaluate(np.array([]), np.array([])).shape == (0,)
    df = s.rule_strengths([2.0, 40.0], 5.0)
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns) == ["low & low -> A", "high & high -> B"]
    assert list(df.index.names) == ["u", "v"]
    assert list(df.index.get_level_values("u")) == [2.0, 40.0]  # as given, not clipped
    np.testing.assert_allclose(df.to_numpy(), [[0.4, 0.1], [0.0, 0.5]], atol=1e-15)
    assert one_input_system().rule_strengths([1.0]).index.name == "x"


def test_chunks_do_not_change_the_result():
    s = two_input_system("min")
    rng = np.random.default_rng(3)
    u, v = rng.uniform(0, 10, (2, 3 * s.engine.chunk + 17))
    parts = np.concatenate([s.evaluate(u[i:i + 50], v[i:i + 50]) for i in range(0, u.size, 50)])
    np.testing.assert_allclose(s.evaluate(u, v), parts, rtol=0, atol=1e-12)


@pytest.mark.parametrize("and_func", ["min", "product"])
def test_equals_skfuzzy_control_with_overlapping_terms(and_func):
    # overlapping output terms (the dense path), three rules onto two terms, trapezoids
    y = np.linspace(0.0, 10.0, 41)
    out = Variable("y", y, {"lo": fuzz.trapmf(y, [0, 1, 3, 6]), "mid": fuzz.trimf(y, [2, 5, 8]),
                            "hi": fuzz.trapmf(y, [4, 7, 9, 10])})
    x = np.linspace(0.0, 10.0, 101)
    temp = Variable("t", x, {"cold": fuzz.trapmf(x, [0, 0, 2, 6]),
                             "warm": fuzz.trimf(x, [2, 5, 8]),
                             "hot": fuzz.trapmf(x, [4, 8, 10, 10])})
    s = MamdaniSystem([temp, _input("v")], out,
                      [Rule((("t", "cold"), ("v", "low")), "lo"),
                       Rule((("t", "warm"),), "mid"),
                       Rule((("t", "hot"), ("v", "high")), "hi"),
                       Rule((("t", "cold"), ("v", "high")), "mid")], and_func)
    rng = np.random.default_rng(20240601)
    t, v = rng.uniform(0, 10, (2, 1000))
    ref = s.evaluate_skfuzzy(t, v)
    assert np.isfinite(ref).all() and np.ptp(ref) > 4.0  # a real spread, no empty output
    np.testing.assert_allclose(s.evaluate(t, v), ref, rtol=0, atol=1e-12)


def test_fuzzify_is_linear_interpolation():
    mfs = np.vstack([fuzz.trimf(X, [0, 0, 10]), fuzz.trapmf(X, [1, 3, 4, 9])])
    v = np.array([0.0, 0.5, 2.0, 3.5, 8.7, 10.0])
    expect = np.vstack([np.interp(v, X, m) for m in mfs])
    np.testing.assert_allclose(fuzzify(X, mfs, v), expect, rtol=0, atol=1e-15)


def test_checked_array_names_what_and_where():
    assert checked_array("f", "x", [1, 2]).dtype == float
    with pytest.raises(InputError, match=r"f: x must be >= 0, got -2.0 at index 1 \(2 bad"):
        checked_array("f", "x", [1.0, -2.0, np.nan], lambda a: a >= 0, ">= 0")
    with pytest.raises(InputError, match="numeric"):
        checked_array("f", "x", "fast")


def test_bad_definitions_are_refused():
    xin, yout = _input("x"), _output()
    cases = [
        (lambda: MamdaniSystem([xin], yout, [Rule((("x", "lukewarm"),), "A")]),
         "input 'x' has no term 'lukewarm'"),
        (lambda: MamdaniSystem([xin], yout, [Rule((("z", "low"),), "A")]), "unknown input 'z'"),
        (lambda: MamdaniSystem([xin], yout, [Rule((("x", "low"),), "C")]), "no term 'C'"),
        (lambda: MamdaniSystem([xin], yout, [Rule((("x", "low"), ("x", "high")), "A")]),
         "twice"),
        (lambda: MamdaniSystem([xin], yout, []), "no rules"),
        (lambda: MamdaniSystem([xin, xin], yout, [Rule((("x", "low"),), "A")]), "distinct"),
        (lambda: MamdaniSystem([xin], yout, [Rule((("x", "low"),), "A")], and_func="max"),
         "and_func"),
        (lambda: Variable("x", [0.0, 2.0, 1.0], {"t": [0.0, 1.0, 0.0]}), "strictly increasing"),
        (lambda: Variable("x", X, {"t": np.full(X.size, 1.5)}), r"term 't' .* \[0, 1\]"),
        (lambda: Variable("x", X, {}), "no terms"),
        (lambda: CentroidEngine(Y, np.tile([0.0, 1.0, 0.5], 7)), "not unimodal"),  # 2 peaks
    ]
    for case, match in cases:
        with pytest.raises(InputError, match=match):
            case()


def test_bad_inputs_are_refused():
    s = two_input_system("min")
    with pytest.raises(InputError, match="expected 2 input"):
        s.evaluate(1.0)
    with pytest.raises(InputError, match="v must be finite, got nan at index 1"):
        s.evaluate([1.0, 2.0], [3.0, np.nan])
    with pytest.raises(InputError, match="broadcast"):
        s.evaluate([1.0, 2.0], [1.0, 2.0, 3.0])
