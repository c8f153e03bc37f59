"""Likelihood from running hours and vibration evidence, and the risk with its spread.

The presets are simulated once (module fixture) and judged with different hours. The
expected likelihoods follow from the closed-form Weibull probability and the printed
rules (bands, evidence steps), not from the code's own output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner

from enginehealth.cli import cli
from enginehealth.errors import ConfigError, InputError
from enginehealth.inference.risk.likelihood import (
    PROBABILITY_BANDS,
    STRONG_RATIO,
    LifeSettings,
    life_class,
)
from enginehealth.inference.risk.matrix import RISK_MATRIX, cycle_levels, risk_level, risk_spread
from enginehealth.inference.risk.reliability import DEFAULT_LIFE
from enginehealth.jobs.project import Project
from enginehealth.jobs.report import report
from enginehealth.jobs.scoring import assess_results


def closed_form_p(component: str, age: float, horizon: float = 500.0) -> float:
    m = DEFAULT_LIFE[component]
    return 1.0 - math.exp((age / m.scale_h) ** m.shape - ((age + horizon) / m.scale_h) ** m.shape)


def band(p: float) -> int:
    """The class of the printed table, by hand."""
    return 1 + sum(p >= edge for edge in PROBABILITY_BANDS)


@pytest.fixture(scope="module")
def sims():
    done = report(["medium-rpm", "piston-fault"], out=None)
    return done.results, done.baselines


def judged(sims, hours):
    results, baselines = sims
    project = Project.load()
    life = project.life.with_inputs(hours)
    s = assess_results(results, baselines, project.inference, life=life).summary
    return s.set_index(["scenario", "component"])


def test_life_class_follows_the_bands():
    assert list(life_class([0.0, 0.0099, 0.01, 0.049, 0.05, 0.19, 0.2, 0.49, 0.5, 1.0])) == \
        [1, 1, 2, 2, 3, 3, 4, 4, 5, 5]


def test_without_hours_the_default_stays_1_and_the_report_says_why(sims):
    s = judged(sims, None)
    assert (s["likelihood"] == 1.0).all()
    assert s["likelihood_reason"].str.contains("no running hours or history given").all()
    assert s["failure_probability"].isna().all()
    # likelihood 1 and impact at most 2 (zones A/B) keep every sample in row L1 of the
    # matrix between ranks 1 and 5: level 1 with certainty
    assert (s["impact"] <= 2).all()
    assert (s["risk_level_low"] == 1).all() and (s["risk_level_high"] == 1).all()
    assert (s["risk_level_probability"] == 1).all()
    assert (s["risk_score_low"] >= RISK_MATRIX[0, 0]).all()
    assert (s["risk_score_high"] <= RISK_MATRIX[0, 1] + 1e-9).all()


def test_faulty_record_is_more_likely_and_riskier_at_9000_h_than_at_200_h(sims):
    lo, hi = judged(sims, 200.0), judged(sims, 9000.0)
    key = ("piston-fault", "piston")
    # by hand: P(200 h) = 0.079 % -> class 1, P(9000 h) = 6.8 % -> class 3; the piston
    # fault is a source anomaly: +2 at >= STRONG_RATIO x its baseline, else +1 (the
    # preset is x1.58 since the skirt's squeeze film cushions the slap)
    step = 2 if hi.loc[key, "deviation_ratio"] >= STRONG_RATIO else 1
    for s, age in ((lo, 200.0), (hi, 9000.0)):
        p = closed_form_p("piston", age)
        assert s.loc[key, "failure_probability"] == pytest.approx(p, rel=1e-4)
        assert s.loc[key, "likelihood"] == min(5, band(p) + step)
        assert f"| {age:,.0f} h)" in s.loc[key, "likelihood_reason"]
        assert f"+{step}" in s.loc[key, "likelihood_reason"]
    like = int(hi.loc[key, "likelihood"])
    assert (lo.loc[key, "likelihood"], like) == (1 + step, min(5, 3 + step))
    assert hi.loc[key, "risk_score"] > lo.loc[key, "risk_score"]
    # the risk score is the matrix between cells: at that likelihood and impact in [1, 3]
    # it lies between the (L, I1) and (L, I3) ranks
    assert RISK_MATRIX[like - 1, 0] <= hi.loc[key, "risk_score"] <= RISK_MATRIX[like - 1, 2]


def test_healthy_record_is_only_as_likely_as_its_life_model_says(sims):
    s = judged(sims, 9000.0)
    for c in DEFAULT_LIFE:
        row = s.loc[("medium-rpm", c)]
        assert not row["anomaly"]
        assert row["likelihood"] == band(closed_form_p(c, 9000.0))
        assert "no anomaly +0" in row["likelihood_reason"]
        # impact about 1 (zone A): the matrix's first column keeps it at level 1 unless
        # the life model alone says Almost Certain (rank 7)
        assert row["risk_level"] == (2 if row["likelihood"] == 5 else 1)


def test_the_monte_carlo_is_seeded_and_recorded(sims):
    a, b = judged(sims, 9000.0), judged(sims, 9000.0)
    cols = ["risk_score_low", "risk_score_high", "risk_level_low", "risk_level_high",
            "risk_level_probability"]
    assert a[cols].equals(b[cols])
    key = ("piston-fault", "piston")
    assert a.loc[key, "risk_level_low"] <= a.loc[key, "risk_level"] <= \
        a.loc[key, "risk_level_high"]
    assert 0 < a.loc[key, "risk_level_probability"] <= 1
    results, baselines = sims
    project = Project.load()
    other = project.life.with_inputs(9000.0)
    from dataclasses import replace
    c = assess_results(results, baselines, project.inference,
                       life=replace(other, seed=other.seed + 1)).summary
    c = c.set_index(["scenario", "component"])
    assert c.loc[key, "risk_level_probability"] != a.loc[key, "risk_level_probability"]


def test_risk_spread_of_certain_inputs_is_a_point():
    sp = risk_spread(np.full(500, 1.0), np.full(500, 1.0), 1, seed=0)
    assert (sp.level_low, sp.level_high, sp.probability) == (1, 1, 1.0)
    assert sp.score_low == pytest.approx(1.0) and sp.text() == "level 1 (1), 100 %"
    # half the samples at the cell (L3, I3) -> rank 13, half at (L5, I5) -> rank 25
    sp = risk_spread(np.r_[np.full(50, 3.0), np.full(50, 5.0)],
                     np.r_[np.full(50, 3.0), np.full(50, 5.0)], 3, seed=0)
    assert sp.level_low == int(risk_level(13)) and sp.level_high == int(risk_level(25))
    assert sp.probability == pytest.approx(0.5)


def test_cycle_bootstrap_of_identical_cycles_is_exact_and_unbiased_in_mean_square():
    spc = 100
    rng = np.random.default_rng(0)
    x = np.tile(np.sin(np.linspace(0, 2 * np.pi, spc, endpoint=False)), 8)
    lv = cycle_levels(x, spc, 0.7, rng, 1000)
    np.testing.assert_allclose(lv, 0.7, rtol=1e-12)
    amp = np.repeat(rng.uniform(0.5, 1.5, 8), spc)
    y = amp * np.tile(np.sin(np.linspace(0, 2 * np.pi, spc, endpoint=False)), 8)
    vrms = float(np.sqrt(np.mean(y ** 2)))
    lv = cycle_levels(y, spc, vrms, np.random.default_rng(1), 20_000)
    # the bootstrap mean of the mean square is the sample's mean square
    assert np.mean(lv ** 2) == pytest.approx(vrms ** 2, rel=0.01)
    assert lv.std() > 0


def test_config_tables_are_validated(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[engine]\nrunning_hours = 9000\n[engine.hours_since_overhaul]\n"
                   "piston = 3000\n[reliability]\nhorizon_hours = 1000\nseed = 5\n"
                   "[reliability.weibull.valve_train]\nshape = 1.5\nscale_hours = 6000\n"
                   "source = 'fleet'\n")
    life = Project.load(cfg).life
    assert life.running_hours == 9000 and life.hours_since_overhaul == {"piston": 3000}
    assert life.horizon_h == 1000 and life.seed == 5
    assert life.weibull["valve_train"].shape == 1.5 and "fleet" in \
        life.weibull["valve_train"].source
    assert life.component("piston").age_h == 3000 and life.component("camshaft").age_h == 9000
    for text, match in [
        ("[engine]\nrunning_hour = 1\n", "unknown key 'running_hour'"),
        ("[engine]\nrunning_hours = -1\n", r"engine.running_hours: value -1 is outside"),
        ("[engine]\nrunning_hours = 100\n[engine.hours_since_overhaul]\npiston = 200\n",
         "below the piston's hours since overhaul"),
        ("[reliability]\nsamples = 5\n", r"reliability.samples: expected an integer in"),
        ("[reliability.weibull.piston]\nshape = 2\n", "missing key 'scale_hours'"),
        ("[reliability.weibull.pistn]\nshape = 2\nscale_hours = 3\n", "did you mean 'piston'"),
    ]:
        cfg.write_text(text)
        with pytest.raises(ConfigError, match=match):
            Project.load(cfg)


def test_explicit_config_likelihood_wins_over_the_life_model(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[inference.likelihood]\npiston = 4\n")
    life = Project.load(cfg).life.with_inputs(9000.0)
    assert life.overrides == {"piston": 4.0}
    with pytest.raises(InputError, match="--hours"):
        LifeSettings().with_inputs(-1.0)


def test_cli_refuses_bad_hours_and_a_bad_history_before_simulating(tmp_path):
    runner = CliRunner()
    r = runner.invoke(cli, ["report", "medium-rpm", "--hours", "-5", "--out",
                            str(tmp_path / "o")])
    assert r.exit_code == 2 and "--hours" in r.output
    h = tmp_path / "h.csv"
    h.write_text("component,event,running_hours\npiston,exploded,10\n")
    r = runner.invoke(cli, ["report", "medium-rpm", "--history", str(h), "--out",
                            str(tmp_path / "o")])
    assert r.exit_code == 1
    assert "h.csv: line 2: column event: unknown event 'exploded'" in r.output
    assert not (tmp_path / "o").exists()


def test_a_history_replaces_the_default_life_model_where_it_has_enough_failures(sims,
                                                                                tmp_path):
    from tests.test_reliability import synthetic_history

    text, now = synthetic_history(2.5, 12_000.0, 60, seed=7)
    path = tmp_path / "history.csv"
    path.write_text(text + f"valve_train,failure,{now / 2:.1f},\n")
    from enginehealth.measurement.history import read_history

    results, baselines = sims
    project = Project.load()
    life = project.life.with_inputs(now, read_history(path))
    a = assess_results(results, baselines, project.inference, life=life)
    s = a.summary.set_index(["scenario", "component"])
    assert "fitted" in s.loc[("medium-rpm", "piston"), "likelihood_reason"]
    assert "default" in s.loc[("medium-rpm", "valve_train"), "likelihood_reason"]
    lives_ = a.likelihood.lives
    assert lives_["piston"].model.fitted and not lives_["valve_train"].model.fitted
    assert "fewer than 3 failures" in lives_["valve_train"].note
    # the piston's age is the hours since its last renewal in the history
    last = max(float(r.split(",")[2]) for r in text.splitlines()[1:]
               if r.startswith("piston,") and r.split(",")[1] != "inspection")
    assert lives_["piston"].age_h == pytest.approx(now - last)


def test_a_measured_faulty_record_through_assess(tmp_path):
    from enginehealth.inference.risk.matrix import RISK_LEVELS
    from enginehealth.jobs.assess import assess
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.simulate import simulate
    from tests.test_assess_cli import SETTINGS, as_record

    path = as_record(simulate(PRESETS["piston-fault"], settings=SETTINGS), tmp_path / "r.csv")
    got = {}
    for hours in (200.0, 9000.0):
        a = assess([path], rpm=1600, out=None, hours=hours).assessment
        got[hours] = a.summary.set_index("component").loc["piston"]
    lo, hi = got[200.0], got[9000.0]
    assert bool(hi["anomaly"]) and "9,000 h" in hi["likelihood_reason"]
    assert hi["likelihood"] > lo["likelihood"] and hi["risk_score"] > lo["risk_score"]
    # the level never falls with the hours, and the failure mode's action carries the
    # action of the level reached (e.g. level 2: "Schedule an inspection")
    assert int(hi["risk_level"]) >= int(lo["risk_level"]) >= 1
    if int(hi["risk_level"]) >= 2:  # level 1 keeps the failure mode's own action
        assert RISK_LEVELS[int(hi["risk_level"])].action in str(hi["action"])


def test_level_samples_replace_the_cycle_bootstrap(sims):
    """The hook for a fault-severity interval: levels spanning zones A..D give impacts 1..5
    and so a wide risk range even at likelihood 1 (row L1: ranks 1..20)."""
    from enginehealth.inference.diagnosis.pipeline import diagnose
    from enginehealth.inference.risk.likelihood import assess_likelihood
    from enginehealth.jobs.scoring import as_record

    results, baselines = sims
    project = Project.load()
    d = diagnose([as_record(r) for r in results],
                 {k: as_record(v) for k, v in baselines.items()}, project.inference)
    key = ("piston-fault", "piston")
    a = assess_likelihood(d, project.life, {key: np.linspace(0.5, 12.0, 200)})
    sp = a.judged[key].spread
    assert sp.level_low == 1 and sp.level_high >= 4  # up to rank 20 (L1, I5): level 5
    assert a.judged[("piston-fault", "crankshaft")].spread.level_high == 1
    with pytest.raises(InputError, match="level_samples"):
        assess_likelihood(d, project.life, {key: [math.nan]})
