"""Life models (Weibull), the maintenance-history reader and the lives it implies.

Independent reasons: the closed-form Weibull conditional probability (and the memoryless
exponential case), a censored fit to a seeded synthetic history whose true parameters
are known, the coverage of the fit's intervals over repeated samples, and property-based
tests of the history reader.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from enginehealth import COMPONENTS
from enginehealth.errors import EngineHealthError, InputError
from enginehealth.inference.risk.likelihood import lives
from enginehealth.inference.risk.reliability import (
    DEFAULT_LIFE,
    MIN_FAILURES,
    WeibullLife,
    conditional_failure_probability,
    fit_weibull,
)
from enginehealth.measurement.history import EVENTS, parse_history, read_history

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def closed_form(beta: float, eta: float, t: float, h: float) -> float:
    """1 - exp((t/eta)^beta - ((t+h)/eta)^beta), written out by hand."""
    return 1.0 - math.exp((t / eta) ** beta - ((t + h) / eta) ** beta)


@pytest.mark.parametrize("beta,eta,t,h", [(2.5, 12_000, 200, 500), (2.5, 12_000, 9000, 500),
                                          (0.8, 5_000, 100, 1000), (6.17, 9435, 8000, 500),
                                          (3.0, 20_000, 0, 500)])
def test_conditional_probability_matches_the_closed_form(beta, eta, t, h):
    p = float(conditional_failure_probability(beta, eta, t, h))
    assert p == pytest.approx(closed_form(beta, eta, t, h), rel=1e-12, abs=1e-15)


def test_exponential_case_is_memoryless():
    # shape 1: P(fail within h | t) = 1 - exp(-h / eta) at every age
    p = conditional_failure_probability(1.0, 4000.0, np.array([0.0, 1e3, 1e4, 1e5]), 500.0)
    np.testing.assert_allclose(p, 1 - math.exp(-500 / 4000), rtol=1e-12)


def test_wear_out_probability_rises_with_age_and_stays_finite_in_the_tail():
    ages = np.linspace(0, 2e5, 50)
    p = conditional_failure_probability(2.5, 12_000, ages, 500)
    assert np.all(np.diff(p) > 0) and np.isfinite(p).all()
    assert p[-1] == pytest.approx(closed_form(2.5, 12_000, 2e5, 500), rel=1e-12)
    assert p[-1] > 0.99
    # far beyond any finite float of exp(-(t/eta)^beta): the log-survival form still works
    assert float(conditional_failure_probability(2.5, 12_000, 1e7, 500)) == 1.0


@pytest.mark.parametrize("bad", [{"shape": 0}, {"scale_h": -1}, {"age_h": -1},
                                 {"horizon_h": math.nan}])
def test_conditional_probability_refuses_bad_input(bad):
    kw = {"shape": 2.0, "scale_h": 1000.0, "age_h": 10.0, "horizon_h": 500.0} | bad
    with pytest.raises(InputError, match=next(iter(bad))):
        conditional_failure_probability(**kw)


def synthetic_history(shape: float, scale: float, n: int, seed: int) -> tuple[str, float]:
    """One engine's piston over ``n`` lives: each ends in a failure or, first, a preventive
    replacement at a uniform random age; returns the CSV text and the hours now."""
    rng = np.random.default_rng(seed)
    rows, t = ["component,event,running_hours,note"], 0.0
    for _ in range(n):
        life = scale * rng.weibull(shape)
        renew = rng.uniform(0.3, 2.0) * scale
        if life < renew:
            t += life
            rows += [f"piston,failure,{t:.3f},", f"piston,replacement,{t:.3f},restored"]
        else:
            t += renew
            rows.append(f"piston,replacement,{t:.3f},preventive")
        rows.append(f"piston,inspection,{t:.3f},")
    return "\n".join(rows) + "\n", t + 0.5 * scale * rng.uniform()


def test_censored_fit_recovers_known_parameters_within_its_interval(tmp_path):
    text, now = synthetic_history(2.5, 12_000.0, 60, seed=7)
    path = tmp_path / "history.csv"
    path.write_text(text)
    failures, censored, _ = lives(read_history(path), "piston", now)
    assert len(failures) >= 20 and len(censored) >= 10  # both kinds present
    model, note = fit_weibull(failures, censored, DEFAULT_LIFE["piston"], "synthetic")
    assert model.fitted and "fitted" in note and "CensoredData" in model.source
    (b_lo, b_hi), (e_lo, e_hi) = model.interval(0.95)
    assert b_lo <= 2.5 <= b_hi and e_lo <= 12_000 <= e_hi
    assert b_hi / b_lo < 2.5  # an informative interval, not a vacuous one


def test_fit_intervals_cover_the_truth_about_as_often_as_stated():
    hits = 0
    trials = 20
    for seed in range(trials):
        rng = np.random.default_rng(100 + seed)
        life = 8000.0 * rng.weibull(2.0, 40)
        cens = rng.uniform(2000, 16000, 40)
        f, c = life[life <= cens], cens[life > cens]
        model, _ = fit_weibull(f, c, DEFAULT_LIFE["valve_train"])
        (b_lo, b_hi), (e_lo, e_hi) = model.interval(0.90)
        hits += (b_lo <= 2.0 <= b_hi) and (e_lo <= 8000 <= e_hi)
    # joint coverage of two 90 % intervals: about 0.8 to 0.9; 20 trials, so >= 12 of 20
    assert hits >= 12


def test_too_few_failures_keep_the_default_and_say_why():
    default = DEFAULT_LIFE["piston"]
    model, note = fit_weibull([4000.0, 7000.0], [3000.0, 9000.0], default, "log.csv (piston)")
    assert model is default
    assert f"fewer than {MIN_FAILURES} failures" in note and "log.csv (piston)" in note


def test_lives_from_events():
    text = ("component,event,running_hours\n"
            "piston,inspection,100\n"
            "piston,failure,1000\n"
            "piston,replacement,1000\n"      # restoration of that failure: no extra life
            "piston,replacement,3000\n"      # preventive: censored at 2000
            "piston,failure,4500\n"
            "valve_train,failure,50\n")
    h = parse_history(text, "h.csv")
    failures, censored, last = lives(h, "piston", 5000.0)
    assert failures == [1000.0, 1500.0]
    assert censored == [2000.0, 500.0]  # the preventive life and the present one
    assert last == 4500.0
    with pytest.raises(InputError, match=r"h.csv: line 6: piston failure at 4500 h is later"):
        lives(h, "piston", 4000.0)


def test_weibull_sample_is_seeded_and_centred():
    m = WeibullLife(2.5, 12_000.0, "test", log_sd=(0.2, 0.3), correlation=-0.5)
    a = m.sample(np.random.default_rng(3), 20_000)
    b = m.sample(np.random.default_rng(3), 20_000)
    np.testing.assert_array_equal(a[0], b[0])
    assert np.median(a[0]) == pytest.approx(2.5, rel=0.02)
    assert np.median(a[1]) == pytest.approx(12_000, rel=0.02)
    assert np.corrcoef(np.log(a[0]), np.log(a[1]))[0, 1] == pytest.approx(-0.5, abs=0.03)


# --- the history reader -----------------------------------------------------------------

@pytest.mark.parametrize("text,match", [
    ("", "empty history"),
    ("component,event\npiston,failure\n", "missing column.*running_hours"),
    ("component,event,running_hours,hours\n", "line 1: unknown column 'hours'"),
    ("component,event,running_hours\npistn,failure,10\n",
     r"line 2: column component: unknown component 'pistn' \(did you mean 'piston'"),
    ("component,event,running_hours\npiston,broke,10\n",
     "line 2: column event: unknown event 'broke'.*allowed: failure, repair"),
    ("component,event,running_hours\n# note\npiston,failure,-1\n",
     r"line 3: column running_hours: running_hours '-1' is outside .* 0 \.\. 1e\+06"),
    ("component,event,running_hours\npiston,failure,nan\n", "outside the allowed range"),
    ("component,event,running_hours\npiston,failure,ten\n", "'ten' is not a number"),
    ("component,event,running_hours\npiston,failure\n", "line 2: 2 cell"),
    ("component,component,running_hours,event\n", "given more than once"),
])
def test_history_errors_name_line_column_and_value(text, match):
    with pytest.raises(InputError, match=match):
        parse_history(text, "h.csv")


def test_history_file_that_is_not_a_regular_file(tmp_path):
    with pytest.raises(InputError, match="not a regular file"):
        read_history(tmp_path)
    (tmp_path / "bin.csv").write_bytes(b"component,event,running_hours\n\xff\xfe\n")
    with pytest.raises(InputError, match="not UTF-8"):
        read_history(tmp_path / "bin.csv")


@FUZZ
@given(st.binary(max_size=400))
def test_history_reader_survives_arbitrary_bytes(data):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "h.csv"
        p.write_bytes(b"component,event,running_hours\n" + data)
        try:
            h = read_history(p)
        except EngineHealthError:
            return
        for e in h.events:
            assert e.component in COMPONENTS and e.event in EVENTS
            assert 0 <= e.running_hours <= 1e6


rows = st.lists(st.tuples(st.sampled_from(COMPONENTS), st.sampled_from(EVENTS),
                          st.floats(min_value=0, max_value=1e6, allow_nan=False)),
                max_size=20)


@FUZZ
@given(rows, st.permutations(["component", "event", "running_hours"]))
def test_history_reader_reads_valid_rows_back_in_any_column_order(events, order):
    lines = [",".join(order)]
    for comp, ev, hours in events:
        cell = {"component": comp, "event": ev, "running_hours": repr(hours)}
        lines.append(",".join(cell[k] for k in order))
    h = parse_history("\n".join(lines) + "\n", "h.csv")
    assert [(e.component, e.event, e.running_hours) for e in h.events] == events
    for c in COMPONENTS:
        failures, censored, _ = lives(h, c, 1e6)
        assert all(x > 0 for x in failures + censored)
