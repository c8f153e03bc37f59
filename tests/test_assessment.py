"""assess_results on synthetic results whose faults are known by construction."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from enginehealth import COMPONENTS
from enginehealth.errors import InputError
from enginehealth.inference.risk.knowledge import load_knowledge
from enginehealth.inference.risk.matrix import RISK_LEVELS
from enginehealth.inference.settings import InferenceSettings
from enginehealth.jobs.scoring import assess_results
from enginehealth.reports.assessment import sector_columns

#: The summary contract, copied from the issue (not from the code).
CONTRACT = ["scenario", "component", "rpm", "vrms_mm_s", "zone", "impact", "likelihood",
            "risk_score", "risk_level", "risk_label", "baseline_vrms_mm_s", "deviation_ratio",
            "anomaly", "failure_mode", "action", "sensor_check",
            "likelihood_reason", "failure_probability", "risk_score_low", "risk_score_high",
            "risk_level_low", "risk_level_high", "risk_level_probability",
            "fault_parameter", "fault_factor", "fault_factor_low", "fault_factor_high"]

BURSTS = [(0, 30.0), (1, 200.0), (2, 400.0), (3, 600.0)]


@pytest.fixture(scope="module")
def synthetic_runs(synthetic_result):
    high = synthetic_result("high-rpm", rpm=2200.0, n_cycles=4, seed=1)
    medium = synthetic_result("medium-rpm", n_cycles=4)
    piston = synthetic_result("piston-fault", n_cycles=4,
                              sector_gain={"piston": (135.0, 360.0, 2.0)})
    crank = synthetic_result("crankshaft-fault", n_cycles=4, bursts={"crankshaft": BURSTS})
    results = [high, medium, piston, crank]
    baselines = {"high-rpm": high, "medium-rpm": medium, "piston-fault": medium,
                 "crankshaft-fault": medium}
    return results, baselines


@pytest.fixture(scope="module")
def synthetic_assessment(synthetic_runs):
    results, baselines = synthetic_runs
    return assess_results(results, baselines, InferenceSettings.default())


def _row(a, scenario, component):
    s = a.summary
    rows = s[(s["scenario"] == scenario) & (s["component"] == component)]
    assert len(rows) == 1
    return rows.iloc[0]


def test_summary_has_exactly_the_contract_columns_and_one_row_per_pair(synthetic_assessment):
    s = synthetic_assessment.summary
    assert list(s.columns) == CONTRACT
    expected = [(sc, c) for sc in ("high-rpm", "medium-rpm", "piston-fault", "crankshaft-fault")
                for c in COMPONENTS]
    assert list(zip(s["scenario"], s["component"], strict=True)) == expected
    assert s["anomaly"].dtype == bool
    assert s["risk_level"].dtype.kind == "i"


def test_vrms_is_the_analytic_rms_of_the_synthetic_sines(synthetic_assessment):
    """a (sin + 0.4 sin): RMS a sqrt((1 + 0.16) / 2); the 2 % white noise adds < 0.1 %."""
    from tests.conftest import SYNTHETIC_BASE

    for c in COMPONENTS:
        a = SYNTHETIC_BASE[c][0]
        assert _row(synthetic_assessment, "medium-rpm", c)["vrms_mm_s"] == \
            pytest.approx(a * np.sqrt(0.58), rel=2e-3)


def test_healthy_scenarios_are_good_level_one_without_flags(synthetic_assessment):
    """All synthetic levels are below 2.07 mm/s: Good, impact 1 (the study's steady 1);
    likelihood 1 x impact 1 is rank 1 of the matrix, level 1."""
    s = synthetic_assessment.summary
    healthy = s[s["scenario"].isin(["high-rpm", "medium-rpm"])]
    assert (healthy["zone"] == "Good").all()
    assert (healthy["impact"] == 1.0).all()
    assert (healthy["risk_level"] == 1).all()
    assert (healthy["risk_score"].between(0.5, 1.5)).all()
    assert not healthy["anomaly"].any()
    assert (healthy["deviation_ratio"] == 1.0).all()
    assert (healthy["vrms_mm_s"] == healthy["baseline_vrms_mm_s"]).all()
    assert (healthy["failure_mode"] == "none").all()
    assert (healthy["action"] == RISK_LEVELS[1].action).all()


def test_piston_fault_calls_for_the_piston_inspection_at_level_one(synthetic_assessment):
    """The study's central point: inside the zones and at risk level 1, the anomaly still
    asks for the piston installation to be inspected and recalibrated."""
    r = _row(synthetic_assessment, "piston-fault", "piston")
    assert r["zone"] == "Good" and r["risk_level"] == 1
    assert r["anomaly"]
    assert r["failure_mode"] in ("Piston slap", "Ring and liner wear")
    assert r["deviation_ratio"] == pytest.approx(np.sqrt(1 + 3 * 5 / 16), rel=0.02)
    if r["failure_mode"] == "Piston slap":
        assert "inspect and recalibrate the piston installation" in r["action"].lower()
    for c in COMPONENTS[1:]:
        assert not _row(synthetic_assessment, "piston-fault", c)["anomaly"], c


def test_crankshaft_fault_calls_for_a_bearing_or_lubrication_check(synthetic_assessment):
    r = _row(synthetic_assessment, "crankshaft-fault", "crankshaft")
    assert r["anomaly"] and r["risk_level"] == 1
    assert r["failure_mode"] in ("Crankshaft loosened", "Main bearing wear",
                                 "Crankshaft lubrication failure")
    action = r["action"].lower()
    assert "lubric" in action or "bearing" in action
    an = synthetic_assessment.anomalies["crankshaft-fault"]["crankshaft"]
    assert an.spread
    for c in COMPONENTS:
        if c != "crankshaft":
            assert not _row(synthetic_assessment, "crankshaft-fault", c)["anomaly"], c


def test_summary_values_are_consistent_and_rounded(synthetic_assessment):
    s = synthetic_assessment.summary
    ratio = s["vrms_mm_s"] / s["baseline_vrms_mm_s"]
    assert np.allclose(s["deviation_ratio"], ratio, rtol=1e-4)
    for col, decimals in (("vrms_mm_s", 6), ("baseline_vrms_mm_s", 6), ("impact", 4),
                          ("likelihood", 4), ("risk_score", 4), ("deviation_ratio", 4)):
        assert (s[col] == s[col].round(decimals)).all(), col
    assert set(s["risk_label"]) == {RISK_LEVELS[1].label}


def test_sector_tables(synthetic_assessment):
    sec = synthetic_assessment.sectors
    assert set(sec) == {"high-rpm", "medium-rpm", "piston-fault", "crankshaft-fault"}
    df = sec["piston-fault"]
    assert list(df.columns) == ["sector", "start_deg", "end_deg"] + [
        f"{c}_{col}" for c in COMPONENTS for col in ("vrms_mm_s", "baseline_vrms_mm_s", "ratio")]
    assert list(df.columns) == sector_columns()
    assert list(df["sector"]) == list(range(1, 17))
    assert list(df["start_deg"]) == [45.0 * k for k in range(16)]
    assert list(df["end_deg"]) == [45.0 * (k + 1) for k in range(16)]
    base = sec["medium-rpm"]
    ratio = df["piston_vrms_mm_s"] / base["piston_vrms_mm_s"]
    # gain 2 over 135-360 deg = sectors 4..8 (1-based), untouched elsewhere
    inside = df["sector"].between(4, 8)
    assert np.allclose(ratio[inside], 2.0, rtol=0.05)
    assert np.allclose(ratio[~inside], 1.0, rtol=0.1)
    # the baseline columns are the baseline's own sector levels, the ratio the anomaly's
    for c in COMPONENTS:
        assert np.allclose(df[f"{c}_baseline_vrms_mm_s"], base[f"{c}_vrms_mm_s"], atol=1e-6)
        an = synthetic_assessment.anomalies["piston-fault"][c]
        assert np.allclose(df[f"{c}_ratio"], an.sector_ratios, atol=1e-4)
    # a healthy scenario is the reference: its baseline is itself, every ratio 1
    assert synthetic_assessment.is_reference("medium-rpm")
    assert not synthetic_assessment.is_reference("piston-fault")
    assert (base["piston_ratio"] == 1.0).all()


def test_cycles_are_the_whole_cycles_judged(synthetic_assessment):
    """One definition of "cycles scored": whole 720-degree cycles of the judged record
    (the synthetic results hold 4 cycles each, the high-rpm one too)."""
    assert synthetic_assessment.cycles == {s: 4 for s in synthetic_assessment.scenarios}


def test_traces_for_every_scenario_and_baseline(synthetic_assessment):
    tr = synthetic_assessment.traces
    assert set(tr) == {"high-rpm", "medium-rpm", "piston-fault", "crankshaft-fault"}
    for df in tr.values():
        assert list(df.columns[:2]) == ["t_s", "crank_deg"]
        for c in COMPONENTS:
            assert df[f"{c}_impact"].between(1.0, 5.0).all()
            assert df[f"{c}_risk_score"].between(1.0, 25.0).all()
            assert df[f"{c}_risk_level"].between(1, 5).all()
            assert (df[f"{c}_running_rms_mm_s"] >= 0).all()
    # a steady sine well inside Good: impact 1 everywhere
    assert (tr["medium-rpm"]["piston_impact"] == 1.0).all()


def test_fired_rules_are_the_good_zone_rule_and_the_lowest_matrix_cell(synthetic_assessment):
    rules = synthetic_assessment.rules
    assert list(rules.columns) == ["scenario", "component", "system", "rule", "strength"]
    assert (rules["strength"] > 0).all()
    for (sc, c), g in rules.groupby(["scenario", "component"]):
        imp = g[g["system"] == "impact"]
        assert list(imp["rule"]) == ["Good -> Very Low"], (sc, c)
        assert imp["strength"].iloc[0] == 1.0
        assert (g["system"] == "risk").sum() >= 1


def test_a_level_in_zone_d_gives_a_high_impact_and_the_modes_action(synthetic_result):
    """Piston x10: RMS about 9.1 mm/s, beyond the 7.1 mm/s C/D limit; at least High."""
    base = synthetic_result("medium-rpm", n_cycles=4)
    loud = synthetic_result("loud", n_cycles=4, scale={"piston": 10.0})
    a = assess_results([loud], {"loud": base}, InferenceSettings.default())
    r = _row(a, "loud", "piston")
    assert r["zone"] == "Unacceptable"
    assert r["impact"] >= 4.0
    assert r["deviation_ratio"] == pytest.approx(10.0, rel=1e-4)
    assert r["anomaly"]
    mode = load_knowledge().mode(a.matches["loud"]["piston"].mode.id)
    assert r["action"] == mode.action(int(r["risk_level"]))


def test_assessment_is_deterministic(synthetic_runs, synthetic_assessment):
    results, baselines = synthetic_runs
    again = assess_results(results, baselines, InferenceSettings.default())
    pd.testing.assert_frame_equal(again.summary, synthetic_assessment.summary)
    assert again.summary.to_csv() == synthetic_assessment.summary.to_csv()
    pd.testing.assert_frame_equal(again.rules, synthetic_assessment.rules)


def test_a_user_knowledge_file_changes_the_failure_mode(tmp_path, synthetic_runs):
    results, baselines = synthetic_runs
    p = tmp_path / "fmea.toml"
    p.write_text(
        '[[components.piston.modes]]\nid = "piston_slap"\nname = "Our slap"\ncause = "c"\n'
        'local_effect = "l"\nend_effect = "e"\nseverity = 6\ndetection = 5\n'
        'signature = { components = ["piston"], sectors_deg = [[135, 360]], '
        'kind = "amplitude" }\n[components.piston.modes.actions]\n'
        + "".join(f'{i} = "our action {i}"\n' for i in range(1, 6)), encoding="utf-8")
    a = assess_results(results[2:3], baselines, InferenceSettings.default(),
                       knowledge=load_knowledge(p))
    r = _row(a, "piston-fault", "piston")
    assert r["failure_mode"] == "Our slap" and r["action"] == "our action 1"


def test_bad_inputs(synthetic_result, synthetic_runs):
    results, baselines = synthetic_runs
    settings = InferenceSettings.default()
    with pytest.raises(InputError, match="no healthy baseline.*medium-rpm"):
        assess_results(results, {"high-rpm": results[0]}, settings)
    with pytest.raises(InputError, match="same speed"):
        assess_results(results[2:3], {"piston-fault": results[0]}, settings)
    with pytest.raises(InputError, match="more than once"):
        assess_results([results[1], results[1]], baselines, settings)
    with pytest.raises(InputError, match="no results"):
        assess_results([], baselines, settings)


def test_impact_trace_resolves_the_firing_spike_at_medium_rpm():
    """domain.md §6: at medium rpm the impact is about 1 with spikes (to about 1.8) near
    TDC. With a 45-degree window the healthy engine's impact trace sits at 1 for most
    of the cycle and rises above 1.5 only near firing TDC (within 60 deg of it)."""
    from enginehealth.inference.settings import InferenceSettings
    from enginehealth.jobs.scoring import assess_results
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate

    r = simulate(PRESETS["medium-rpm"], settings=SimulationSettings(cycles=2, warmup_cycles=2))
    tr = assess_results([r], {r.scenario: r}, InferenceSettings.default()).traces[r.scenario]
    imp, deg = tr["piston_impact"].to_numpy(), tr["crank_deg"].to_numpy()
    assert np.median(imp) == pytest.approx(1.0, abs=1e-6)
    high = imp > 1.5
    assert high.any()
    near_tdc = np.minimum(deg, 720.0 - deg) <= 60.0
    assert np.all(near_tdc[high])
