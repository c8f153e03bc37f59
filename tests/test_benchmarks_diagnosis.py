"""The detection benchmark (``benchmarks/diagnosis.py``): its corpus, its logger and its
scoring, and one tiny end-to-end run through ``assess``.

Nothing here asserts a detection *rate*: benchmarks report, they do not judge. What is
checked is that the corpus is the one the docstring describes (counts by hand), that a
record is what a logger would write of the simulation (analytic signals), that the
scoring counts what it says, and that a clean record of the model is scored as the model
(RMS ratio 1) while the preset piston fault is found (the golden report: piston x2.01,
"Piston slap").
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from benchmarks import diagnosis as bd
from benchmarks.machine import Section
from enginehealth import COMPONENTS
from enginehealth.measurement.processing import pulse_edges
from enginehealth.model.result import SimulationResult

# ---------------------------------------------------------------------------------------
# corpus
# ---------------------------------------------------------------------------------------


def test_full_corpus_has_the_documented_records():
    specs = bd.build_corpus(bd.FULL)
    # 15 healthy cases (5 speeds x 3 loads) + 40 fault cases (5 kinds: piston, bearing,
    # backlash, lash, spring x 4 severities x 2 speeds); per case: clean, 10 cycles, 50
    # cycles (1 each), 5 random perturbations x 4 draws, speed and speed+pulse on both
    # speed-off twins (2 + 2), combined and combined+pulse x 4 draws: 3 + 20 + 4 + 8 = 35
    assert len(bd.FAULTS) == 5
    assert len(specs) == (15 + 5 * 4 * 2) * 35
    assert len({s.name for s in specs}) == len(specs)
    per_key = pd.Series([s.perturbation for s in specs]).value_counts()
    cases = 15 + 5 * 4 * 2
    assert per_key["clean"] == cases and per_key["phase"] == cases * 4
    assert per_key["speed"] == cases * 2 and per_key["combined+pulse"] == cases * 4
    healthy = [s for s in specs if s.case.kind == "healthy"]
    assert len(healthy) == 15 * 35
    # speed-off twins at nominal x (1 -+ 2 %); everything else at the nominal speed
    for s in specs:
        off = s.perturbation in bd.SPEED_OFF_KEYS
        assert (s.case.speed_factor != 1.0) == off
        if off:
            assert s.case.speed_factor == pytest.approx(1.0 + np.sign(s.case.speed_factor - 1)
                                                        * 0.02)


def test_corpus_is_seeded():
    a, b = bd.build_corpus(bd.QUICK), bd.build_corpus(bd.QUICK)
    assert a == b
    c = bd.build_corpus(replace(bd.QUICK, seed=bd.QUICK.seed + 1))
    assert [s.name for s in c] == [s.name for s in a]
    assert [s.condition for s in c] != [s.condition for s in a]


def test_unknown_perturbation_is_refused():
    with pytest.raises(ValueError, match="unknown perturbation"):
        bd.build_corpus(replace(bd.QUICK, perturbations=("clena",)))


def test_half_severity_halves_every_factor_of_the_preset():
    sc = bd.Case("piston", 0.5, 1600.0, 0.75).scenario()
    # halfway from healthy (1, 1, 0 N) to the piston-fault preset (0.3, 2.0, 150 N)
    assert (sc.piston_damping_factor, sc.piston_clearance_factor,
            sc.piston_noise_rms_n) == pytest.approx((0.65, 1.5, 75.0))
    sc = bd.Case("bearing", 1.0, 2200.0, 0.75, speed_factor=1.02).scenario()
    assert (sc.crankshaft_damping_factor, sc.bearing_clearance_factor) == pytest.approx(
        (0.3, 2.5))
    assert sc.rpm == pytest.approx(2244.0)
    assert bd.Case("healthy", 0.0, 1000.0, 0.5).scenario().piston_damping_factor == 1.0


# ---------------------------------------------------------------------------------------
# logger and perturbations (analytic signals)
# ---------------------------------------------------------------------------------------


def test_time_warp_is_a_linear_speed_drift_with_the_same_mean():
    D, d, t0 = 2.0, 0.01, 0.03
    t = np.linspace(0.0, D, 20001)
    tau = bd.logger_to_sim_time(t, D, t0, d)
    assert tau[0] == t0 and tau[-1] == pytest.approx(t0 + D)     # same mean speed
    rate = np.gradient(tau, t)
    assert rate[0] == pytest.approx(1 - d, abs=1e-6) and rate[-1] == pytest.approx(1 + d,
                                                                                 abs=1e-6)
    assert np.allclose(rate[1:-1], (1 + d * (2 * t / D - 1))[1:-1], atol=1e-9)  # linear


@pytest.mark.parametrize("rpm", [1000.0, 1300.0, 1600.0, 2000.0, 2200.0, 1632.0, 2156.0])
def test_background_tones_avoid_engine_orders_and_mains(rpm):
    rng = np.random.default_rng(3)
    for _ in range(20):
        freqs = bd.tone_frequencies(rpm, rng)
        for f, f0 in zip(freqs, bd.TONES_HZ, strict=True):
            assert 0.8 * f0 <= f <= 1.2 * f0
            q = f / (rpm / 120.0)
            assert abs(q - round(q)) >= 0.25
            assert min(abs(f - k * m) for m in (50.0, 60.0) for k in range(1, 40)) >= 1.0


def test_broadband_background_has_its_velocity_rms_inside_the_band_only():
    fs, n = 12_800.0, 25_600
    a = bd.band_noise_accel(n, fs, 0.4, (10.0, 1000.0), np.random.default_rng(1))
    f = np.fft.rfftfreq(n, 1 / fs)
    A = np.fft.rfft(a)
    assert np.all(np.abs(A[(f > 1000.0) | (f < 10.0)]) < 1e-9 * np.abs(A).max())
    V = np.zeros_like(A)
    V[1:] = A[1:] / (2j * np.pi * f[1:]) * 1e3   # integrate back to velocity [mm/s]
    assert np.sqrt(np.mean(np.fft.irfft(V, n) ** 2)) == pytest.approx(0.4, rel=1e-9)


def _sine_result(rpm: float = 1600.0, f_hz: float = 300.0, cycles: int = 14) -> SimulationResult:
    """A 'simulation' whose every acceleration is 2 sin(2 pi f t) [m/s^2] at 32 kHz."""
    fs = 2400 * rpm / 120.0
    t = np.arange(int(cycles * 2400)) / fs
    acc = {c: 2.0 * np.sin(2 * np.pi * f_hz * t) for c in COMPONENTS}
    vel = {c: -2e3 / (2 * np.pi * f_hz) * np.cos(2 * np.pi * f_hz * t) for c in COMPONENTS}
    zero = {c: np.zeros_like(t) for c in COMPONENTS}
    return SimulationResult("sine", rpm, fs, t, np.mod(t * rpm * 6.0, 720.0), vel, zero, acc,
                            np.zeros_like(t), 0)


def test_logger_samples_the_simulation_at_its_own_instants():
    sim = _sine_result()
    case = bd.Case("healthy", 0.0, 1600.0, 0.75)
    cond = bd.Condition(cycles=10, start_fraction=0.37, seed=5)
    cols = bd.log_record(sim, case, cond)
    t = cols["time_s"]
    assert np.allclose(np.diff(t), 1 / bd.LOGGER_FS_HZ)
    # 10 nominal cycles of 75 ms and one more (record_samples), and the first sample
    # 0.37 of a cycle into the simulation
    assert t.size == int(np.ceil(11 * 0.075 * 12_800)) + 2
    expected = 2.0 * np.sin(2 * np.pi * 300.0 * (t + 0.37 * 0.075))
    inner = slice(200, -200)   # away from the wrap of the periodic anti-alias filter
    for c in COMPONENTS:
        assert np.max(np.abs(cols[f"{c}_accel_m_s2"][inner] - expected[inner])) < 2e-3
    assert "tdc_pulse" not in cols


def test_pulse_marks_every_firing_tdc_at_the_true_speed():
    sim = _sine_result(rpm=1632.0, cycles=16)      # 2 % above a nominal 1600 rpm
    case = bd.Case("healthy", 0.0, 1600.0, 0.75, speed_factor=1.02)
    cols = bd.log_record(sim, case, bd.Condition(cycles=10, start_fraction=0.5, pulse=True))
    edges = pulse_edges(cols["tdc_pulse"], bd.LOGGER_FS_HZ)
    period = 120.0 / 1632.0
    # the record starts half a cycle after firing TDC: the first pulse half a cycle in
    assert edges[0] == pytest.approx(0.5 * period, abs=1.5 / bd.LOGGER_FS_HZ)
    assert np.allclose(np.diff(edges), period, atol=1.5 / bd.LOGGER_FS_HZ)
    assert edges.size >= 11   # at least the 10 cycles the record is for


def test_gain_scales_and_noise_adds_its_stated_share():
    sim = _sine_result()
    case = bd.Case("healthy", 0.0, 1600.0, 0.75)
    clean = bd.log_record(sim, case, bd.Condition(cycles=10))
    gained = bd.log_record(sim, case, bd.Condition(cycles=10, gain=1.3))
    noisy = bd.log_record(sim, case, bd.Condition(cycles=10, noise=0.2, seed=9))
    for c in COMPONENTS:
        x = clean[f"{c}_accel_m_s2"]
        assert np.allclose(gained[f"{c}_accel_m_s2"], 1.3 * x)
        e = noisy[f"{c}_accel_m_s2"] - x
        rms = np.sqrt(np.mean(x ** 2))
        assert np.sqrt(np.mean(e ** 2)) == pytest.approx(0.2 * rms, rel=0.02)
        assert abs(np.corrcoef(e, x)[0, 1]) < 0.05      # white, independent of the signal


# ---------------------------------------------------------------------------------------
# scoring
# ---------------------------------------------------------------------------------------


def _rows(vrms, base, anomaly, modes) -> pd.DataFrame:
    return pd.DataFrame({"scenario": "r", "component": list(COMPONENTS), "vrms_mm_s": vrms,
                         "baseline_vrms_mm_s": base, "anomaly": anomaly,
                         "failure_mode": modes})


def test_judge_rows_applies_each_method():
    spec = bd.RecordSpec("r", bd.Case("piston", 1.0, 1600.0, 0.75), "clean",
                         bd.Condition(cycles=20))
    rows = _rows(vrms=[2.5, 1.3, 1.0, 1.0, 1.0], base=[2.0, 1.0, 1.0, 1.0, 1.0],
                 anomaly=[True, True, False, False, False],
                 modes=["Piston slap", "transmitted from piston", "none", "none", "none"])
    out = bd.judge_rows(spec, rows)
    assert out.flagged["diagnosis"] == {"piston", "crankshaft"}
    assert out.sources["diagnosis"] == {"piston"}
    # 2.5 mm/s is zone B, 2.0 zone A (limit 2.3 mm/s); 1.3 is zone A
    assert out.flagged["ISO zone > baseline"] == {"piston"}
    assert out.flagged["ISO zone not A"] == {"piston"}
    # ratios 1.25 (flagged: at the threshold) and 1.3; the largest ratio names the source
    assert out.flagged["RMS ratio >= 1.25"] == {"piston", "crankshaft"}
    assert out.sources["RMS ratio >= 1.25"] == {"crankshaft"}
    r = bd.rates([out], "diagnosis")
    assert r.detected == {("piston", 1.0): (1, 1)}
    assert r.source == (1, 1) and r.mode == (1, 1)
    assert bd.rates([out], "RMS ratio >= 1.25").source == (0, 1)


def test_rates_count_false_alarms_per_record_and_component():
    case = bd.Case("healthy", 0.0, 1600.0, 0.75)
    quiet = _rows([1.0] * 5, [1.0] * 5, [False] * 5, ["none"] * 5)
    loud = _rows([1.0] * 5, [1.0] * 5, [True, False, True, False, False],
                 ["Piston slap", "none", "Cam lobe wear", "none", "none"])
    outs = [bd.judge_rows(bd.RecordSpec(f"h{i}", case, "clean", bd.Condition(cycles=20)), r)
            for i, r in enumerate([quiet, loud, quiet])]
    outs.append(bd.Outcome(bd.RecordSpec("x", case, "clean", bd.Condition(cycles=20)),
                           refused="too short"))
    r = bd.rates(outs, "diagnosis")
    assert r.fa_records == (1, 3) and r.fa_components == (2, 15)
    assert r.refused == (1, 4) and r.detected == {}


# ---------------------------------------------------------------------------------------
# end to end, tiny corpus (< 30 s)
# ---------------------------------------------------------------------------------------

TINY = bd.Config(healthy_rpm=(1600.0,), healthy_loads=(0.75,), fault_rpm=(1600.0,),
                 severities=(1.0,), fault_kinds=("piston",), repeats=1, default_cycles=10,
                 combined_cycles=(10,), perturbations=("clean", "speed+pulse"))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """The tiny corpus measured once, with the user's compile cache pointed at an empty
    directory that must stay absent (the benchmark compiles into a private cache)."""
    from enginehealth.model.compiled import ENV_CACHE_DIR

    users = tmp_path_factory.mktemp("home") / "users-cache"
    saved = os.environ.get(ENV_CACHE_DIR)
    os.environ[ENV_CACHE_DIR] = str(users)
    try:
        outcomes, timing = bd.measure(TINY, progress=lambda _: None)
    finally:
        if saved is None:
            os.environ.pop(ENV_CACHE_DIR, None)
        else:
            os.environ[ENV_CACHE_DIR] = saved
    return outcomes, timing, users


def test_tiny_corpus_runs_through_assess(tiny_run):
    outcomes, timing, users = tiny_run
    assert not users.exists(), "the benchmark wrote to the user's compile cache"
    assert [o.spec.name for o in outcomes] == [s.name for s in bd.build_corpus(TINY)]
    assert not any(o.refused for o in outcomes)
    for o in outcomes:
        assert o.n_components == 5 and set(o.ratios) == set(COMPONENTS)
    assert set(timing) == {"simulate", "log and perturb", "write CSV", "assess_records"}


def test_clean_and_pulsed_healthy_records_score_as_the_model(tiny_run):
    # the record is the baseline's own model, sampled by the logger (and, with a pulse,
    # at 1600 x 0.98 / x 1.02 rpm, which the pulse measures): the ISO-band RMS is the model's
    # (the case's combustion scatter, CoV 1-3 %, moves the cycle-mean RMS well below 3 %)
    for o in tiny_run[0]:
        if o.spec.case.kind == "healthy":
            for c, ratio in o.ratios.items():
                assert ratio == pytest.approx(1.0, abs=0.03), (o.spec.name, c)
            assert not o.flagged["RMS ratio >= 1.25"] and not o.flagged["ISO zone > baseline"]


def test_clean_preset_piston_fault_is_found_at_the_piston(tiny_run):
    (o,) = [o for o in tiny_run[0]
            if o.spec.case.kind == "piston" and o.spec.perturbation == "clean"]
    # the golden report: piston x1.58 of the healthy engine (8 cycles, another noise seed:
    # within 10 % of it), source of a "Piston slap"
    assert 1.58 / 1.1 < o.ratios["piston"] < 1.58 * 1.1
    assert o.sources["RMS ratio >= 1.25"] == {"piston"}
    assert o.sources["diagnosis"] == {"piston"}
    assert o.modes["piston"] == "Piston slap"


def test_report_tables_count_every_record(tiny_run):
    outcomes, timing, _ = tiny_run
    section = Section(bd.TITLE)
    bd.report(section, TINY, outcomes, timing)
    text = section.to_markdown()
    assert text.startswith(f"## {bd.TITLE}")
    assert f"corpus seed {bd.SEED}" in text
    overview = section.tables[0]
    assert [row[0] for row in overview.rows] == ["clean", "speed+pulse", "all"]
    # clean: 1 healthy + 1 piston record; speed+pulse: both on each of the 2 twins
    assert [row[1] for row in overview.rows] == [2, 4, 6]
    assert {v for _, _, v in section.targets} <= {"met", "MISSED", "skipped"}
    # no half-severity record in this corpus: that target cannot be judged
    assert any("half severity" in t and v == "skipped" for t, _, v in section.targets)


def test_section_reports_a_failure_as_a_skip(monkeypatch):
    def boom(cfg, progress=None, jobs=1):
        raise RuntimeError("no model today")

    monkeypatch.setattr(bd, "measure", boom)
    section = bd.run(cfg=TINY)
    assert section.skipped.startswith("failed with RuntimeError: no model today")


def test_every_case_runs_a_healthy_level_of_combustion_scatter_drawn_per_case():
    specs = bd.build_corpus(bd.QUICK)
    cases = {s.case for s in specs}
    for c in cases:
        assert bd.SCATTER_COV_RANGE[0] <= c.combustion_cov <= bd.SCATTER_COV_RANGE[1]
        lo, hi = bd.SCATTER_TIMING_SD_RANGE
        assert lo <= c.combustion_timing_sd_deg <= hi
        sc = c.scenario()
        assert (sc.combustion_cov, sc.combustion_timing_sd_deg) == (
            c.combustion_cov, c.combustion_timing_sd_deg)
        assert sc.healthy == (c.kind == "healthy")  # scatter is no fault
    # one draw per case, shared by its speed-off twins, different between cases
    draws: dict[tuple, set] = {}
    for c in cases:
        draws.setdefault((c.kind, c.severity, c.rpm, c.load), set()).add(
            (c.combustion_cov, c.combustion_timing_sd_deg))
    assert all(len(v) == 1 for v in draws.values())
    assert len({v for vs in draws.values() for v in vs}) == len(draws)
    # the draw takes nothing from the corpus stream: without scatter the corpus is the same
    plain = bd.build_corpus(replace(bd.QUICK, scatter=False))
    assert [s.condition for s in plain] == [s.condition for s in specs]
    assert [s.case for s in plain] == [
        replace(s.case, combustion_cov=0.0, combustion_timing_sd_deg=0.0) for s in specs]


def test_one_row_per_record_says_what_it_was_and_whether_it_was_right(tiny_run, tmp_path):
    outcomes = tiny_run[0]
    rows = bd.outcome_rows(outcomes)
    assert list(rows["record"]) == [o.spec.name for o in outcomes]
    healthy = rows[rows["kind"] == "healthy"]
    assert healthy["source_correct"].isna().all() and not healthy["detected"].any()
    assert (healthy["false_alarm"] == (healthy["flagged"] != "")).all()
    piston = rows[(rows["kind"] == "piston") & (rows["perturbation"] == "clean")].iloc[0]
    assert piston["detected"] and piston["sources"] == "piston" and piston["source_correct"]
    assert {f"ratio_{c}" for c in COMPONENTS} <= set(rows.columns)


def test_speeds_are_split_into_groups_of_about_equal_record_counts():
    parts = bd.speed_parts(bd.FULL, 2)
    speeds = [r for g in parts for r in g]
    assert sorted(speeds) == sorted(bd.FULL.healthy_rpm)  # each speed in one group only
    specs = bd.build_corpus(bd.FULL)
    counts = [sum(s.case.rpm in g for s in specs) for g in parts]
    # largest first onto the lighter group: the groups differ by at most one speed's
    # records, and the last placed is one of the smallest (a healthy-only speed)
    smallest = min(sum(s.case.rpm == r for s in specs) for r in bd.FULL.healthy_rpm)
    assert max(counts) - min(counts) <= smallest
    assert bd.speed_parts(bd.FULL, 1) == [tuple(sorted(bd.FULL.healthy_rpm))]
    assert len(bd.speed_parts(TINY, 4)) == 1  # never more groups than speeds


@pytest.mark.parametrize("args", [["--jobs", "0"], ["--repeats", "0"]])
def test_bad_command_line_values_are_usage_errors(args, capsys):
    with pytest.raises(SystemExit) as exc:
        bd.main(args)
    assert exc.value.code == 2 and "must be at least 1" in capsys.readouterr().err
