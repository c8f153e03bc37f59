"""Calibration (issue 24): sensitivities, features, the fit, and the CLI path
calibrate -> assess --config -> --save-baseline on an engine that is not the model.

Independent checks, not the code's own output:
* the sensitivities against central differences of whole simulations;
* the model's features against what the diagnosis computes from the model baseline it
  simulates for ``assess`` (another path: the whole resampled run, its synchronous
  average and sector levels);
* a record of the nominal engine through a logger chain against the nominal model:
  residuals within their stated sigma;
* an engine whose parameters were changed by hand: the calibration's 95 % intervals hold
  the values set, and the channel gains' product is recovered.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner

from enginehealth import COMPONENTS
from enginehealth.calibration.features import feature_kinds, model_features, record_features
from enginehealth.calibration.fit import CalibrationSettings, predict
from enginehealth.cli import cli
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import Scenario
from enginehealth.model.sensitivity import cycle_sensitivities, steady_cycle
from enginehealth.model.settings import SimulationSettings

SETTINGS = SimulationSettings(warmup_cycles=3)
K = len(feature_kinds())


@pytest.fixture(scope="module")
def runtime():
    return Runtime()


def _record(params, rpm, path, runtime, seed=1, gains=None, noise=0.02, tones=False,
            fault=("healthy", 0.0)):
    """A 12-cycle CSV record of ``params`` at ``rpm`` through the detection benchmark's
    logger (random start, TDC pulse, drift), each channel times its gain; ``fault`` the
    detection benchmark's (kind, size)."""
    from benchmarks import diagnosis as bd
    from enginehealth.model.simulate import simulate

    case = bd.Case(*fault, rpm, 0.75, seed=seed, combustion_cov=0.02,
                   combustion_timing_sd_deg=0.3)
    cond = bd.Condition(cycles=12, start_fraction=0.3, pulse=True, drift=0.002, noise=noise,
                        tones=tones, seed=seed)
    sim = simulate(case.scenario(), params, SimulationSettings(
        cycles=bd.simulated_cycles_needed(cond, case, 25_600.0), warmup_cycles=3), runtime)
    cols = bd.log_record(sim, case, cond, 25_600.0)
    for c, g in (gains or {}).items():
        cols[f"{c}_accel_m_s2"] = cols[f"{c}_accel_m_s2"] * g
    return bd.write_csv(path, cols)


def test_sensitivities_match_central_differences_of_whole_runs(runtime):
    ps = ParameterSet.default()
    sc = Scenario("s", "sensitivity check", rpm=1600.0)
    names = {"backlash_m": ps["backlash_m"], "crank_stiffness_n_m_rad":
             ps["crank_stiffness_n_m_rad"], "injection_timing_deg": 1.0}
    c = cycle_sensitivities(sc, ps, names, SETTINGS, runtime)
    f = model_features(c.velocity_mm_s, c.sensitivity_mm_s, 768, 1600.0, COMPONENTS)
    # steps small against the curvature, large against the integrator's noise (the
    # features move 0.3 per degree of injection timing, 50 per unit log backlash)
    steps = {"backlash_m": 0.005, "crank_stiffness_n_m_rad": 0.005, "injection_timing_deg": 0.25}
    for j, (name, seed) in enumerate(names.items()):
        h = steps[name]
        group = next(g for g, t in ps.groups.items() if name in t)
        up = ps.with_overrides({group: {name: ps[name] + h * seed}})
        dn = ps.with_overrides({group: {name: ps[name] - h * seed}})
        fu = model_features(steady_cycle(sc, up, SETTINGS, runtime), None, 768, 1600.0,
                            COMPONENTS).values
        fd = model_features(steady_cycle(sc, dn, SETTINGS, runtime), None, 768, 1600.0,
                            COMPONENTS).values
        central = (fu - fd) / (2 * h)
        err = np.linalg.norm(central - f.jacobian[:, j]) / np.linalg.norm(central)
        assert err < 0.12, (name, err)


def test_model_features_are_what_the_diagnosis_reads_from_the_model_baseline(runtime):
    from enginehealth.jobs.assess import model_baseline
    from enginehealth.signals.metrics import band_limited

    ps = ParameterSet.default()
    _, base = model_baseline(1600.0, 768, ps, None, "x", runtime, 0.75)
    from_baseline = record_features(band_limited(base.record), 768)
    cycle = steady_cycle(Scenario("calibration-x", "x", rpm=1600.0, load=0.75), ps,
                         SETTINGS, runtime)
    mine = model_features(cycle, None, 768, 1600.0, COMPONENTS)
    assert np.max(np.abs(mine.values - from_baseline.values)) < 5e-3


@pytest.fixture(scope="module")
def nominal_point(runtime, tmp_path_factory):
    from enginehealth.jobs.assess import BaselineCache
    from enginehealth.jobs.calibrate import operating_point

    path = _record(ParameterSet.default(), 1600.0,
                   tmp_path_factory.mktemp("nominal") / "nominal.csv", runtime)
    point, _ = operating_point(path, rpm=None, load=0.75, read_kw={},
                               params=ParameterSet.default(), runtime=runtime,
                               cache=BaselineCache())
    return point


def test_a_record_of_the_nominal_engine_fits_the_nominal_model_within_its_sigma(
        runtime, nominal_point):
    settings = CalibrationSettings()
    f = predict(ParameterSet.default(), nominal_point, runtime, settings)
    sigma = np.sqrt(nominal_point.features.se ** 2
                    + settings.discrepancy(nominal_point.components) ** 2)
    z = (f.values - nominal_point.features.values) / sigma
    assert np.sqrt(np.mean(z * z)) < 1.0
    overall = np.exp(f.values[::K] - nominal_point.features.values[::K])
    assert np.all(np.abs(overall - 1.0) < 0.05)  # overall levels to 5 %


@pytest.fixture(scope="module")
def changed_engine():
    """An engine that is not the model: three estimated parameters and two transmission
    paths moved by one to two prior sd, and its own sensor gains."""
    ps = ParameterSet.default()
    return ps.with_overrides({
        "timing_gear": {"backlash_m": ps["backlash_m"] * 0.78},
        "crankshaft": {"crank_stiffness_n_m_rad": ps["crank_stiffness_n_m_rad"] * 1.25},
        "camshaft": {"cam_drag_torque_n_m": ps["cam_drag_torque_n_m"] * 1.4},
        "sensors": {"valve_train_path_gain": ps["valve_train_path_gain"] * 1.6,
                    "piston_path_gain": ps["piston_path_gain"] * 0.7}})


SENSOR_GAINS = {"piston": 1.03, "crankshaft": 0.98, "camshaft": 1.0, "timing_gear": 1.02,
                "valve_train": 0.97}


@pytest.fixture(scope="module")
def calibrated(changed_engine, runtime, tmp_path_factory):
    """``enginehealth calibrate`` on one record of the changed engine (CLI)."""
    work = tmp_path_factory.mktemp("calibrated")
    rec = _record(changed_engine, 1600.0, work / "healthy.csv", runtime, seed=2,
                  gains=SENSOR_GAINS)
    out = work / "cal"
    res = CliRunner().invoke(cli, ["calibrate", str(rec), "--engine", "test engine 1",
                                   "--date", "2026-12-25", "--out", str(out)])
    assert res.exit_code == 0, res.output
    return work, out, rec, res


def test_calibrate_writes_its_files_and_a_config_every_command_takes(calibrated):
    from enginehealth.jobs.project import Project

    work, out, rec, res = calibrated
    names = {p.name for p in out.iterdir()}
    assert {"engine.toml", "calibration.csv", "calibration.md", "fit.csv",
            "levels.png"} <= names
    project = Project.load(out / "engine.toml")
    assert project.calibration.engine == "test engine 1"
    assert project.calibration.date == "2026-12-25"
    assert project.judged_against.startswith("the model calibrated to engine test engine 1")
    fitted = project.calibration.parameters
    assert fitted and all(project.params.param(n).source.startswith("calibrated from")
                          for n in fitted)
    assert set(project.sensor_gains) == set(COMPONENTS)
    assert "parameter(s) fitted" in res.output


def test_the_calibration_recovers_the_changed_engine(calibrated, changed_engine):
    import pandas as pd

    _, out, _, _ = calibrated
    table = pd.read_csv(out / "calibration.csv")
    params = table[(table["kind"] == "parameter") & table["fitted"]].set_index("name")
    # backlash sets the gear's rattle: the strongest information of all; its interval
    # holds the value set (0.78 x nominal)
    assert "backlash_m" in params.index
    row = params.loc["backlash_m"]
    assert row["lo95"] <= changed_engine["backlash_m"] <= row["hi95"]
    assert row["spread_ratio"] < 0.5
    # each channel's level: path gain x sensor gain, recovered to 10 %
    for c in COMPONENTS:
        path = table[(table["kind"] == "path_gain") & (table["name"] == f"{c}_path_gain")]
        sensor = table[(table["kind"] == "sensor_gain") & (table["name"] == c)]
        got = float(path["estimate"].iloc[0]) * float(sensor["estimate"].iloc[0])
        true = changed_engine[f"{c}_path_gain"] * SENSOR_GAINS[c]
        assert abs(math.log(got / true)) < 0.10, c


def test_commissioning_needs_the_calibration_and_works_with_it(calibrated, changed_engine,
                                                               runtime, tmp_path):
    work, out, _, _ = calibrated
    again = _record(changed_engine, 1600.0, tmp_path / "again.csv", runtime, seed=3,
                    gains=SENSOR_GAINS)
    runner = CliRunner()
    # against the nominal model the engine departs and commissioning is refused, naming
    # the way out
    res = runner.invoke(cli, ["assess", str(again), "--no-severity", "--out",
                              str(tmp_path / "nominal"), "--save-baseline",
                              str(tmp_path / "fp-nominal.json")])
    assert res.exit_code == 1
    assert "enginehealth calibrate" in res.output
    assert "depart(s) from the nominal TF85 model" in res.output
    assert not (tmp_path / "fp-nominal.json").exists()
    # against its calibrated twin: nothing flagged, and commissioning accepted
    res = runner.invoke(cli, ["assess", str(again), "--no-severity", "--config",
                              str(out / "engine.toml"), "--out", str(tmp_path / "twin"),
                              "--save-baseline", str(tmp_path / "fp.json")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "fp.json").is_file()
    assert "judged against the model calibrated to engine test engine 1" in res.output
    fmea = (tmp_path / "twin" / "fmea.md").read_text()
    assert "Judged against the model calibrated to engine test engine 1" in fmea


def test_a_record_judged_outside_the_calibrated_speeds_says_the_twin_extrapolates(
        calibrated, changed_engine, runtime, tmp_path):
    """Calibrated at 1600 rpm, a piston fault recorded at 1100 rpm is flagged with the
    warning that the twin extrapolates there (a healthy engine's part can depart from an
    extrapolated twin: benchmarks/README.md section 7); at a calibrated speed, none."""
    import dataclasses

    from enginehealth.jobs.assess import assess, extrapolation_warnings
    from enginehealth.jobs.project import Project

    _, out, _, _ = calibrated
    project = Project.load(out / "engine.toml")
    rec = _record(changed_engine, 1100.0, tmp_path / "piston-1100.csv", runtime, seed=4,
                  gains=SENSOR_GAINS, fault=("piston", 1.0))
    assessed = assess([rec], project=project, out=None, severity=False, runtime=runtime)
    flagged = {c for j in assessed.assessment.judgements.values() for c, v in j.items()
               if v.anomaly.flag}
    assert "piston" in flagged
    (warning,) = [w for w in assessed.warnings if "extrapolates" in w]
    assert warning.startswith("piston-1100: judged at 1100 rpm, outside the speeds the "
                              "model was calibrated at (1600 rpm)")
    assert "calibrate with a healthy record at this speed" in warning
    # the same judgement with a calibration speed within 5 % of the record's: no warning
    near = dataclasses.replace(project.calibration,
                               near=(*project.calibration.near, (1120.0, {})))
    assert extrapolation_warnings(assessed, near) == []


def test_calibrate_refuses_what_it_cannot_use(tmp_path):
    runner = CliRunner()
    res = runner.invoke(cli, ["calibrate", str(tmp_path / "missing.csv")])
    assert res.exit_code != 0 and "Traceback" not in res.output
    res = runner.invoke(cli, ["calibrate", "x.csv", "--date", "25/12/2026"])
    assert res.exit_code != 0 and "Traceback" not in res.output


def test_the_twin_spread_leaves_out_what_the_channel_gain_takes(nominal_point):
    """A parameter that moves every feature of a channel alike is a gain: the fitted gain
    takes it at the calibration point, so it leaves no spread; one that moves one sector
    leaves that sector its sensitivity."""
    from enginehealth.calibration.fit import twin_spread

    n = nominal_point.features.values.size
    uniform = np.ones((n, 1)) * 0.3
    one_sector = np.zeros((n, 1))
    one_sector[3, 0] = 0.5  # first channel, sector 2
    spread = twin_spread([nominal_point], [np.hstack([uniform, one_sector])])
    first = nominal_point.components[0]
    assert spread[first].shape == (17,)
    assert spread[first][3] == pytest.approx(0.5 * (1 - 1 / K))
    assert np.all(spread[nominal_point.components[1]] < 1e-12)


def test_a_baseline_with_the_twin_spread_carries_it_as_the_levels_standard_error(runtime):
    from enginehealth.inference.diagnosis.synchronous import sync_levels, synchronous_average
    from enginehealth.jobs.assess import model_baseline, with_twin_spread

    _, base = model_baseline(1600.0, 768, ParameterSet.default(), None, "x", runtime, 0.75)
    spread = {c: [0.1] + [0.2] * 16 for c in COMPONENTS}
    rec = with_twin_spread(base.record, spread)
    from enginehealth.signals.metrics import band_limited
    plain = sync_levels(synchronous_average(band_limited(base.record)["piston"], 768))
    lv = rec.provenance["sync_levels"]["piston"]
    assert lv.overall == pytest.approx(plain.overall)
    assert lv.overall_se == pytest.approx(plain.overall * math.expm1(0.1))
    assert np.allclose(lv.sectors_se, plain.sectors * math.expm1(0.2))


def test_engine_toml_is_valid_toml_for_every_kind_of_fitted_value(tmp_path):
    """A normal-prior estimate came out of the fit as numpy's float64 and was written as
    ``ivo_deg = np.float64(345.26)``, which no TOML reader takes (found by the engines
    benchmark); every number is written as a plain float."""
    from types import SimpleNamespace

    from enginehealth.jobs.calibrate import engine_toml
    from enginehealth.jobs.project import Project

    ps = ParameterSet.default()
    fitted = [SimpleNamespace(group="valve_train", name="ivo_deg",
                              estimate=np.float64(345.2574189343251)),
              SimpleNamespace(group="timing_gear", name="backlash_m", estimate=np.float64(8e-5))]
    result = SimpleNamespace(
        points=[SimpleNamespace(source="r.csv", rpm=1600.0, load=0.75)],
        fitted=lambda: fitted, params=ps,
        gains=[SimpleNamespace(component="piston", path_estimate=np.float64(0.05))],
        sensor_gains={"piston": np.float64(1.02)},
        spread={"piston": np.full(17, np.float64(0.25))},
        near_spread=((np.float64(1600.0), {"piston": np.full(17, np.float64(0.05))}),))
    path = tmp_path / "engine.toml"
    path.write_text(engine_toml(result, "e1", "2026-12-25"))
    project = Project.load(path)
    assert project.params["ivo_deg"] == pytest.approx(345.2574189343251)
    assert project.sensor_gains == {"piston": pytest.approx(1.02)}
    assert project.calibration.spread["piston"][0] == pytest.approx(0.25)
    # within 5 % of the calibration speed the twin's spread is the one measured there
    assert project.calibration.spread_at(1620.0)["piston"][0] == pytest.approx(0.05)
    assert project.calibration.spread_at(1300.0)["piston"][0] == pytest.approx(0.25)
    assert project.params.param("ivo_deg").source.startswith("calibrated from r.csv")


def test_the_engines_benchmark_draws_engines_from_the_priors_and_counts_by_hand():
    from benchmarks import engines as be

    a, b = be._engine(3), be._engine(3)
    assert a.params.table() == b.params.table()  # seeded per engine
    base = ParameterSet.default()
    moved = [n for n in base.names() if base.param(n).prior.kind != "none"
             and a.params[n] != base[n]]
    assert len(moved) > 50  # every parameter with a prior is drawn
    assert all(base.param(n).lo <= a.params[n] <= base.param(n).hi for n in base.names())
    assert a.rpm in be.CALIBRATION_RPMS and a.fs_hz in be.LOGGER_RATES_HZ

    def out(arm, record, kind, sev, flagged, sources=None, refused=""):
        fault = be.bd.FAULTS[kind]["component"] if kind in be.bd.FAULTS else None
        return be.Outcome(0, record, kind, sev, arm, frozenset(flagged),
                          frozenset(flagged if sources is None else sources), refused, fault)

    run = be.EngineRun(a, outcomes=[
        out("calibrated twin", "healthy-again", "healthy", 0.0, []),
        out("calibrated twin", "healthy-away", "healthy", 0.0, ["camshaft"]),
        out("calibrated twin", "piston-s1", "piston", 1.0, ["piston"]),
        out("calibrated twin", "bearing-s1", "bearing", 1.0, ["crankshaft", "piston"]),
        out("calibrated twin", "piston-s0.5", "piston", 0.5, []),
        out("earlier record", "healthy-away", "healthy", 0.0, [], refused="speed")],
        calibrate_s=30.0, intervals=(3, 4))
    section = be.Section("t")
    be.tables([run], section)
    row = next(r for r in section.tables[0].rows if r[0] == "calibrated twin")
    assert row[1:6] == ["0/1 (0 %)", "1/1 (100 %)", "2/2 (100 %)", "0/1 (0 %)", "1/2 (50 %)"]
    earlier = next(r for r in section.tables[0].rows if r[0] == "earlier record")
    assert earlier[-1] == 1  # the refused record is counted apart
    verdicts = {t[0]: t[2] for t in section.targets}
    assert verdicts["calibrated: false alarms 300+ rpm away <= 5 %"] == "MISSED"
    assert verdicts["95 % intervals of identified parameters hold the truth >= 90 %"] == \
        "MISSED"
    assert verdicts["calibrate on two 20-cycle records within 60 s (median)"] == "met"
