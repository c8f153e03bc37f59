"""The judgement on records the model did not make the same way (issue: diagnosis that holds).

Records are the model's own signals written as a logger would (acceleration with 2 %
white sensor noise), then changed as real installations change them: the record starts
at another crank angle and has no pulse, a once-per-revolution pulse marks the wrong
TDC, a channel is dead, flat or at 5 % of its level, the "record" is tones that the
engine does not make, or every channel reads 1.4x through another gain. Each case has an
independent expectation: a shifted healthy engine is healthy (nothing about it changed
but where the record starts); the piston fault is the piston's wherever the record
starts; a failed sensor is a sensor fault, never a verdict on its component.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from enginehealth import COMPONENTS
from enginehealth.cli import cli
from enginehealth.jobs.assess import assess_records
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate

SETTINGS = SimulationSettings(cycles=12)
SPC = SETTINGS.samples_per_cycle  # simulated samples per 720-degree cycle


@pytest.fixture(scope="module")
def runtime():
    return Runtime()


@pytest.fixture(scope="module")
def sims(runtime):
    return {n: simulate(PRESETS[n], settings=SETTINGS, runtime=runtime)
            for n in ("medium-rpm", "piston-fault")}


def as_csv(path: Path, sim, shift_deg: float = 0.0, seed: int = 1, change=None,
           pulse: str | None = None) -> Path:
    """``sim`` as a logger's CSV starting ``shift_deg`` into the cycle (module docstring)."""
    rng = np.random.default_rng(seed)
    k = int(round(shift_deg / 720.0 * SPC))
    n = sim.t_s.size - k
    cols: dict[str, np.ndarray] = {"time_s": sim.t_s[:n]}
    for c in COMPONENTS:
        x = sim.acceleration_m_s2[c][k:k + n]
        x = x + 0.02 * np.sqrt(np.mean(x ** 2)) * rng.standard_normal(n)
        cols[f"{c}_accel_m_s2"] = change(c, x) if change else x
    if pulse == "rev":  # a mark at every TDC (both revolutions)
        angle = np.mod(sim.crank_deg[k:k + n], 360.0)
        cols["rev_pulse"] = (angle < 5.0).astype(float)
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.10g")
    return path


def _assess(paths, runtime):
    got = assess_records(paths, rpm=1600.0, settings=SETTINGS, runtime=runtime)
    return got, got.assessment.summary


@pytest.mark.parametrize("shift", [45.0, 180.0, 517.5])
def test_a_healthy_engine_recorded_from_anywhere_in_the_cycle_raises_no_alarm(
        sims, runtime, tmp_path, shift):
    got, s = _assess([as_csv(tmp_path / "h.csv", sims["medium-rpm"], shift)], runtime)
    assert not s["anomaly"].any(), s[["component", "anomaly", "failure_mode"]]
    assert (s["sensor_check"] == "ok").all()
    phase = got.assessment.phase["h"]
    assert phase.source == "estimated" and phase.reliable
    # the estimate is the shift, to one analysis-grid step
    step = 720.0 / got.aligned["h"].samples_per_cycle
    assert abs((phase.offset_deg - shift + 360.0) % 720.0 - 360.0) <= step


def test_the_piston_fault_is_the_pistons_wherever_the_record_starts(sims, runtime, tmp_path):
    got, s = _assess([as_csv(tmp_path / "pf.csv", sims["piston-fault"], 180.0)], runtime)
    s = s.set_index("component")
    sources = s[s["anomaly"] & ~s["failure_mode"].str.startswith("transmitted")]
    assert list(sources.index) == ["piston"]
    assert "piston" in sources.loc["piston", "failure_mode"].lower() or \
        "slap" in sources.loc["piston", "failure_mode"].lower()
    # the report says what the flag rests on: the statistic and the two levels
    j = got.assessment.judgements["pf"]["piston"]
    assert "false-alarm level" in j.statistic and j.background_vrms_mm_s > 0.0


def test_failed_sensors_are_sensor_faults_not_component_verdicts(sims, runtime, tmp_path):
    base = sims["medium-rpm"]
    paths = [
        as_csv(tmp_path / "dead.csv", base, 90.0, change=lambda c, x: 0 * x
               if c == "piston" else x),
        as_csv(tmp_path / "flat.csv", base, 90.0, change=lambda c, x: 0 * x + 0.3
               if c == "timing_gear" else x),
        as_csv(tmp_path / "low.csv", base, 90.0, change=lambda c, x: 0.05 * x
               if c == "camshaft" else x),
    ]
    got, s = _assess(paths, runtime)
    faulty = s[s["sensor_check"] != "ok"].set_index("scenario")
    assert faulty["component"].to_dict() == {"dead": "piston", "flat": "timing_gear",
                                             "low": "camshaft"}
    assert "dead" in faulty.loc["dead", "sensor_check"]
    assert "flat" in faulty.loc["flat", "sensor_check"]
    assert "implausibly low" in faulty.loc["low", "sensor_check"]
    assert (faulty["failure_mode"] == "sensor fault").all()
    assert (faulty["zone"] == "not judged").all() and (faulty["risk_level"] == 0).all()
    assert faulty["action"].str.contains("Check the .* sensor and its cable").all()
    # the other channels are judged, and the engine is healthy
    assert not s["anomaly"].any()


def test_tones_the_engine_does_not_make_are_not_a_fault(sims, runtime, tmp_path):
    t = sims["medium-rpm"].t_s
    cols = {"time_s": t}
    for c in COMPONENTS:  # non-synchronous tones at about the engine's level
        a = 0.9 * np.sqrt(2.0) * np.sqrt(np.mean(sims["medium-rpm"].acceleration_m_s2[c] ** 2))
        cols[f"{c}_accel_m_s2"] = a * np.sin(2 * np.pi * 137.3 * t) + \
            0.5 * a * np.sin(2 * np.pi * 411.7 * t)
    path = tmp_path / "tones.csv"
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.10g")
    got, s = _assess([path], runtime)
    assert not s["anomaly"].any()
    assert not s["failure_mode"].str.contains("slap|misalignment", case=False).any()
    assert not got.assessment.phase["tones"].reliable  # nothing engine-like to align


def test_a_once_per_revolution_pulse_at_gas_exchange_tdc_is_resolved(sims, runtime, tmp_path):
    """Starting 350 deg into the cycle, the first rev_pulse edge is gas-exchange TDC (at
    360 deg); taken as firing TDC it would put every sector half a cycle off."""
    got, s = _assess([as_csv(tmp_path / "rev.csv", sims["piston-fault"], 350.0,
                             pulse="rev")], runtime)
    phase = got.assessment.phase["rev"]
    assert phase.source == "pulse + correlation" and phase.offset_deg == 360.0
    src = s[s["anomaly"] & ~s["failure_mode"].str.startswith("transmitted")]
    assert list(src["component"]) == ["piston"]


def test_save_baseline_then_judge_against_the_engines_own_fingerprint(sims, tmp_path):
    runner = CliRunner()
    healthy = as_csv(tmp_path / "commissioning.csv", sims["medium-rpm"], 90.0, seed=5)
    fp = tmp_path / "engine1.json"
    res = runner.invoke(cli, ["assess", str(healthy), "--rpm", "1600", "--save-baseline",
                              str(fp), "--out", str(tmp_path / "o1"), "-q"])
    assert res.exit_code == 0, res.output
    assert fp.read_text().lstrip().startswith("{")
    later = as_csv(tmp_path / "later.csv", sims["medium-rpm"], 270.0, seed=6)
    worn = as_csv(tmp_path / "worn.csv", sims["piston-fault"], 30.0, seed=7)
    res = runner.invoke(cli, ["assess", str(later), str(worn), "--rpm", "1600", "--baseline",
                              str(fp), "--out", str(tmp_path / "o2"), "-q"])
    assert res.exit_code == 0, res.output
    s = pd.read_csv(tmp_path / "o2" / "summary.csv")
    assert not s[s["scenario"] == "later"]["anomaly"].any()
    w = s[(s["scenario"] == "worn")].set_index("component")
    assert bool(w.loc["piston", "anomaly"])
    # a faulty record is refused as a baseline
    res = runner.invoke(cli, ["assess", str(worn), "--rpm", "1600", "--save-baseline",
                              str(tmp_path / "bad.json"), "--out", str(tmp_path / "o3"), "-q"])
    assert res.exit_code == 1 and "healthy" in res.output
    assert not (tmp_path / "bad.json").exists()


def test_a_record_named_like_the_reports_own_files_gets_its_own_folder(sims, runtime,
                                                                        tmp_path):
    path = as_csv(tmp_path / "summary.csv.csv", sims["medium-rpm"])
    got = assess_records([path], rpm=1600.0, settings=SETTINGS, runtime=runtime)
    assert got.assessment.scenarios == ["summary.csv-2"]


def test_one_gain_on_every_channel_is_a_calibration_difference_not_a_fault(sims, runtime,
                                                                           tmp_path):
    """Another mount or amplifier gain multiplies every channel alike; the engine did not
    change. A fault under the same gain still shows: the piston's rise is its own, and the
    gain the other channels share is still the installation's."""
    healthy = as_csv(tmp_path / "gain.csv", sims["medium-rpm"], 90.0,
                     change=lambda c, x: 1.4 * x)
    faulty = as_csv(tmp_path / "gainpf.csv", sims["piston-fault"], 90.0,
                    change=lambda c, x: 1.4 * x)
    got, s = _assess([healthy, faulty], runtime)
    assert not s[s["scenario"] == "gain"]["anomaly"].any()
    assert any("calibration difference" in n and "x1.40" in n for n in got.notes)
    f = s[s["scenario"] == "gainpf"].set_index("component")
    assert bool(f.loc["piston", "anomaly"])
    # the other four channels share the x1.40: the installation's gain; the piston departs
    # from it and is judged at it (evidence.uniform_gain), where its own rise shows
    note = [n for n in got.notes if "gainpf" in n and "calibration difference" in n]
    assert len(note) == 1 and "piston depart(s) from that gain" in note[0]
    assert not f.drop(index="piston")["anomaly"].any() or \
        f.drop(index="piston")["failure_mode"].str.startswith("transmitted").all()


def test_a_small_bearing_fault_is_the_crankshafts_though_the_piston_shows_it_first(
        runtime, tmp_path):
    """A quarter of the crankshaft-fault preset (damping 0.825, bearing clearance 1.375) at
    2200 rpm: the crankshaft's level rises about 10 % over the whole cycle, inside the
    level test's 10 % margin against the model, while the piston, fed through the
    connecting rod, rises about 2x in the sector before firing TDC and passes its test
    alone. The largest change is the crankshaft's (the model: +10.5 % against the
    piston's +6 %; a piston fault leaves the crankshaft within 1 %): it is the source, the
    piston's rise is transmitted (anomaly.UNFLAGGED_SOURCE_CHANGE)."""
    import dataclasses

    fault = dataclasses.replace(PRESETS["crankshaft-fault"], name="bearing-quarter",
                                rpm=2200.0, crankshaft_damping_factor=0.825,
                                bearing_clearance_factor=1.375)
    sim = simulate(fault, settings=SETTINGS, runtime=runtime)
    path = as_csv(tmp_path / "bearing.csv", sim, 200.0, seed=4)
    got = assess_records([path], rpm=2200.0, settings=SETTINGS, runtime=runtime)
    s = got.assessment.summary.set_index("component")
    assert s.loc["crankshaft", "anomaly"], s[["anomaly", "failure_mode"]]
    assert not s.loc["crankshaft", "failure_mode"].startswith("transmitted")
    assert not s.loc["piston", "anomaly"] or \
        s.loc["piston", "failure_mode"] == "transmitted from crankshaft"
    for c in ("camshaft", "timing_gear", "valve_train"):
        assert not s.loc[c, "anomaly"] or s.loc[c, "failure_mode"].startswith("transmitted")


def test_a_fatigued_spring_is_the_valve_trains_though_it_quietens_the_gear_most(
        runtime, tmp_path):
    """The spring-fatigue preset (stiffness and preload x0.2) run at 1600 rpm: below its
    float speed the weak spring lowers the valve train (x0.33), the camshaft (x0.6) and
    the timing gear (x0.02: its backlash impacts stop with the cam's torque reversals).
    No part rose, the camshaft's spikes are flagged, the gear reads as an implausibly low
    sensor. The model's fault signatures fit the valve spring: the valve train is the
    source, and the gear's sensor verdict says its level is what that fault predicts."""
    import dataclasses

    fault = dataclasses.replace(PRESETS["spring-fatigue"], name="spring-1600", rpm=1600.0)
    sim = simulate(fault, settings=SETTINGS, runtime=runtime)
    path = as_csv(tmp_path / "spring.csv", sim, 0.0, seed=6)
    from enginehealth.inference.diagnosis.signatures import SignatureLibrary

    library = SignatureLibrary(settings=SETTINGS, runtime=runtime)  # shared by the caller
    got = assess_records([path], rpm=1600.0, settings=SETTINGS, runtime=runtime,
                         signatures=library)
    assert list(library.built) == [(1600.0, 0.75)]
    j = got.assessment.judgements["spring"]
    sources = {c for c, v in j.items() if v.anomaly.flag and not v.transmitted_from}
    assert sources == {"valve_train"}, {c: v.failure_mode for c, v in j.items()}
    assert j["valve_train"].anomaly.attribution.startswith(
        "Source by the model's fault signatures")
    assert j["timing_gear"].failure_mode == "sensor fault"
    assert "spring-fatigue" in j["timing_gear"].action
    assert "the valve train is the part to inspect" in j["timing_gear"].action
    without = assess_records([path], rpm=1600.0, settings=SETTINGS, runtime=runtime,
                             signatures=False).assessment.judgements["spring"]
    assert {c for c, v in without.items() if v.anomaly.flag and not v.transmitted_from} \
        != {"valve_train"}


def test_records_at_one_speed_on_two_grids_are_each_judged_against_their_own_baseline(
        sims, runtime, tmp_path):
    """A record without a pulse gets its grid from --rpm (2 % off here), one with a pulse
    from its own speed: the same measured speed on two grids, so two model baselines. They
    used to share one name, and the diagnosis (which keeps bands by baseline name) judged
    one record against the other's grid: a healthy engine read as every part anomalous,
    but only beside the other record (found in the detection benchmark's batches)."""
    sim = sims["medium-rpm"]
    tracked = as_csv(tmp_path / "tracked.csv", sim, 0.0, seed=2)
    frame = pd.read_csv(as_csv(tmp_path / "pulsed.csv", sim, 0.0, seed=3))
    frame["tdc_pulse"] = (sim.crank_deg[:len(frame)] < 10.0).astype(float)
    frame.to_csv(tmp_path / "pulsed.csv", index=False, float_format="%.10g")
    both = assess_records([tracked, tmp_path / "pulsed.csv"], rpm=1570.0, settings=SETTINGS,
                          runtime=runtime)
    s = both.assessment.summary
    assert not s["anomaly"].any(), s[["scenario", "component", "anomaly", "failure_mode"]]
    grids = {n: r.samples_per_cycle for n, r in both.aligned.items()}
    assert grids["tracked"] != grids["pulsed"]  # the case this test is about
    base = both.assessment.baseline_of
    assert base["tracked"] != base["pulsed"]


@pytest.mark.parametrize("free_gain", [True, False])
def test_excess_valve_clearance_through_another_gain_is_the_valve_trains(
        runtime, tmp_path, monkeypatch, free_gain):
    """Half the valve-clearance preset (0.1 mm) at rated speed, recorded through another
    mount (every channel x1.3; the detection corpus' case). The fault raises the
    camshaft's and the gear's 405-450 deg sectors as well, so the uniform-gain test
    refuses the gain (their shape changed) and every part is flagged; the signature fit
    with its common gain names the valve train and explains the rest as that fault seen
    x1.3. Without the free gain (``free_gain`` False: the fit as it was) every part's
    x1.3 rise reads as a second source."""
    import dataclasses

    from enginehealth.inference.diagnosis import signatures

    if not free_gain:
        monkeypatch.setattr(signatures, "GAIN_MIN_PARTS", 99)
    fault = dataclasses.replace(PRESETS["valve-clearance"], name="lash-2200", rpm=2200.0,
                                valve_clearance_excess_mm=0.1)
    sim = simulate(fault, settings=SETTINGS, runtime=runtime)
    path = as_csv(tmp_path / "lash.csv", sim, 0.0, seed=8, change=lambda c, x: 1.3 * x)
    got = assess_records([path], rpm=2200.0, settings=SETTINGS, runtime=runtime)
    j = got.assessment.judgements["lash"]
    assert all(v.anomaly.flag for v in j.values())  # the gain was not taken out before
    sources = {c for c, v in j.items() if v.anomaly.flag and not v.transmitted_from}
    if free_gain:
        assert sources == {"valve_train"}, {c: v.failure_mode for c, v in j.items()}
        # the gain the fit found, to the prior's shrinkage and the severity grid's step
        assert re.search(r"x1\.(29|30|31) \(another mount or gain\)",
                         j["valve_train"].anomaly.attribution)
    else:
        assert sources != {"valve_train"}


def test_records_on_two_grids_against_one_fingerprint_are_each_judged_on_their_own(
        sims, runtime, tmp_path):
    """The fingerprint twin of the two-grids case above: the fingerprint is resampled to
    each record's grid, and each resampled baseline needs its own name (the diagnosis
    keeps bands by baseline name), else the second record is judged on the first's grid."""
    sim = sims["medium-rpm"]
    fp = tmp_path / "engine.json"
    res = CliRunner().invoke(cli, ["assess", str(as_csv(tmp_path / "commissioning.csv", sim,
                                                        90.0, seed=5)),
                                   "--rpm", "1600", "--save-baseline", str(fp),
                                   "--out", str(tmp_path / "o1"), "-q"])
    assert res.exit_code == 0, res.output
    tracked = as_csv(tmp_path / "tracked.csv", sim, 0.0, seed=2)
    frame = pd.read_csv(as_csv(tmp_path / "pulsed.csv", sim, 0.0, seed=3))
    frame["tdc_pulse"] = (sim.crank_deg[:len(frame)] < 10.0).astype(float)
    frame.to_csv(tmp_path / "pulsed.csv", index=False, float_format="%.10g")
    both = assess_records([tracked, tmp_path / "pulsed.csv"], rpm=1570.0, baseline=fp,
                          settings=SETTINGS, runtime=runtime)
    grids = {n: r.samples_per_cycle for n, r in both.aligned.items()}
    assert grids["tracked"] != grids["pulsed"]  # the case this test is about
    base = both.assessment.baseline_of
    assert base["tracked"] != base["pulsed"]
    for name in ("tracked", "pulsed"):
        alone = assess_records([tracked if name == "tracked" else tmp_path / "pulsed.csv"],
                               rpm=1570.0, baseline=fp, settings=SETTINGS, runtime=runtime)
        cols = ["component", "anomaly", "failure_mode", "vrms_mm_s", "baseline_vrms_mm_s"]
        pd.testing.assert_frame_equal(
            both.assessment.summary.query("scenario == @name")[cols].reset_index(drop=True),
            alone.assessment.summary[cols].reset_index(drop=True))


def test_two_different_baselines_of_one_name_are_refused():
    """The guard behind both two-grids tests: the diagnosis keeps bands by baseline name,
    so two different baseline signals of one name would judge a record on the other's."""
    from enginehealth.errors import InputError
    from enginehealth.inference.diagnosis.pipeline import diagnose
    from enginehealth.inference.settings import InferenceSettings
    from enginehealth.signals.record import VibrationRecord

    def rec(name: str, cycles: int, s: int = 240) -> VibrationRecord:
        n = cycles * s
        return VibrationRecord(name, 1600.0, s * 1600.0 / 120.0, (np.arange(n) % s) * 720.0 / s,
                               {"piston": np.sin(2 * np.pi * 3 * np.arange(n) / s)})

    records = [rec("a", 4), rec("b", 4)]
    with pytest.raises(InputError, match="two different baselines are both named 'base'"):
        diagnose(records, {"a": rec("base", 4), "b": rec("base", 2)},
                 InferenceSettings.default())
