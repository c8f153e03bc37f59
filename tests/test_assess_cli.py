"""``enginehealth assess``: round trip through the model, report format, bad inputs, trends.

The round trip writes a simulated preset as a measured record would be (acceleration with
seeded sensor noise, time stamps) and expects the judgement ``report`` gives for the same
simulation: same zones, anomaly flags and failure modes. All five channels are written as
acceleration: the simulated acceleration is the band-limited derivative of the sampled
velocity, as a logger behind its anti-alias filter records it (the model's point-sampled
acceleration would alias the sub-sample valve-seat impacts into the ISO band).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from enginehealth import COMPONENTS
from enginehealth.cli import cli
from enginehealth.errors import InputError
from enginehealth.inference.settings import InferenceSettings
from enginehealth.jobs.assess import assess_records, model_baseline
from enginehealth.jobs.scoring import assess_results
from enginehealth.measurement.processing import analysis_samples_per_cycle
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate
from enginehealth.reports.assessment import SUMMARY_COLUMNS

SETTINGS = SimulationSettings(cycles=10)      # 10 cycles: the fewest a record may hold
NOISE = 0.01                                  # sensor noise, fraction of the channel RMS


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> Path:
    pd.DataFrame(columns).to_csv(path, index=False, float_format="%.10g", lineterminator="\n")
    return path


def as_record(result, path: Path, seed: int = 1) -> Path:
    """A simulated result as a logger would write it (module docstring)."""
    rng = np.random.default_rng(seed)
    cols: dict[str, np.ndarray] = {"time_s": result.t_s}
    for c in COMPONENTS:
        # every channel as an accelerometer: the simulated acceleration is what an
        # anti-aliased logger records (simulate.sensor_acceleration)
        x, name = result.acceleration_m_s2[c], f"{c}_accel_m_s2"
        cols[name] = x + NOISE * np.sqrt(np.mean(x ** 2)) * rng.standard_normal(x.size)
    return write_csv(path, cols)


@pytest.fixture(scope="module")
def sims():
    return {n: simulate(PRESETS[n], settings=SETTINGS) for n in ("medium-rpm", "piston-fault")}


@pytest.fixture(scope="module")
def records(sims, tmp_path_factory):
    d = tmp_path_factory.mktemp("records")
    return {n: as_record(r, d / f"{n}.csv") for n, r in sims.items()}


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


def _no_traceback(res) -> None:
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)


# ---------------------------------------------------------------------------------------
# round trip
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["piston-fault", "medium-rpm"])
def test_round_trip_gives_the_judgement_of_report(sims, records, name):
    # what `report` computes for the same simulation: the scenario against medium-rpm
    expected = assess_results([sims[name]], {name: sims["medium-rpm"]},
                              InferenceSettings.default()).summary.set_index("component")
    got = assess_records([records[name]], rpm=1600.0, settings=SETTINGS)
    summary = got.assessment.summary.set_index("component")
    assert list(summary.index) == list(COMPONENTS)
    assert (summary["scenario"] == name).all()
    for col in ("zone", "anomaly", "failure_mode"):
        assert list(summary[col]) == list(expected[col]), col
    # 1 % white sensor noise over the whole 0-16 kHz band adds about 1e-3 to the ISO-band
    # RMS: RMS within 5e-3 (observed 1.3e-3; without noise the
    # resampling and integration agree to 5e-5)
    assert np.allclose(summary["vrms_mm_s"], expected["vrms_mm_s"], rtol=5e-3)
    assert np.allclose(summary["deviation_ratio"], expected["deviation_ratio"], rtol=5e-3)
    assert np.allclose(summary["baseline_vrms_mm_s"], expected["baseline_vrms_mm_s"],
                       rtol=5e-6)  # the record grid carries the meter's band to 3 % gain
    # the study's outcome (domain notes section 6): the piston fault flags the piston,
    # the healthy engine flags nothing
    flagged = set(summary.index[summary["anomaly"]])
    assert flagged == ({"piston"} if name == "piston-fault" else set())


def test_model_baseline_is_the_simulation_on_the_record_grid(sims):
    """On the analysis grid (768 samples per cycle at 1600 rpm: 10240 Hz, carrying the
    span the vibration meter's band filter passes, up to 4029 Hz where its gain is 3 %)
    the baseline reads as the simulation to 5e-6: beyond that span the filter leaves
    under 1e-3 of the mean square of what lies there."""
    grid = analysis_samples_per_cycle(1600.0)
    scen, base = model_baseline(1600.0, grid, settings=SETTINGS)
    assert scen.name == "model-healthy-1600rpm" and scen.healthy
    assert base.fs_hz == pytest.approx(grid * 1600.0 / 120.0) and base.crank_deg[0] == 0.0
    assert base.t_s.size == 10 * grid
    from enginehealth.signals.metrics import velocity_rms
    sim = sims["medium-rpm"]
    for c in COMPONENTS:
        assert velocity_rms(base.velocity_mm_s[c], base.fs_hz, 1600.0) == pytest.approx(
            velocity_rms(sim.velocity_mm_s[c], sim.fs_hz, 1600.0), rel=5e-6)


def test_cli_writes_the_report_format(runner, records, tmp_path):
    out = tmp_path / "out"
    res = runner.invoke(cli, ["assess", str(records["medium-rpm"]), "--rpm", "1600",
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    summary = pd.read_csv(out / "summary.csv")
    assert tuple(summary.columns) == SUMMARY_COLUMNS
    assert list(summary["component"]) == list(COMPONENTS)
    assert not summary["anomaly"].any()
    rec = out / "medium-rpm"
    for f in ("sectors.csv", "timeseries.csv", "report.md", "vibration.png",
              "sectors.png", "orders.png", "zones.png", "trend.png"):
        assert (rec / f).is_file(), f
    fmea = (out / "fmea.md").read_text()
    assert "## Scenario medium-rpm" in fmea and "model-healthy-1600rpm" in fmea
    assert "crank angle is assumed" in fmea and "1600 rpm; 10 whole 720° cycles scored" in fmea
    ts = pd.read_csv(rec / "timeseries.csv")
    assert ts["crank_deg"].iloc[0] == 0.0
    assert len(ts) == 10 * analysis_samples_per_cycle(1600.0)   # 768 per cycle


# ---------------------------------------------------------------------------------------
# several records, absent components
# ---------------------------------------------------------------------------------------

def synthetic(path: Path, columns: list[str], rpm: float = 1600.0, cycles: int = 12,
              fs: float = 12_800.0, seed: int = 0, pulse: bool = False,
              fault: tuple[float, float, float] | None = None) -> Path:
    """Order-based vibration (harmonics of the crank rotation) with optional TDC pulse and
    a gain ``fault = (start_deg, end_deg, gain)`` over part of each cycle."""
    rng = np.random.default_rng(seed)
    first_tdc = 0.013 if pulse else 0.0
    n = int((cycles * 120.0 / rpm + first_tdc + 0.01) * fs)
    t = np.arange(n) / fs
    theta = (t - first_tdc) * rpm * 6.0                     # crank angle [deg]
    cols: dict[str, np.ndarray] = {"time_s": t}
    for k, name in enumerate(columns):
        v = sum(a * np.sin(2 * np.pi * order * theta / 360.0 + k)
                for a, order in ((1.0, 4.0 + k), (0.4, 11.0 + 2 * k)))
        v = v + 0.05 * rng.standard_normal(n)
        if fault:
            lo, hi, g = fault
            ph = np.mod(theta, 720.0)
            v = np.where((ph >= lo) & (ph < hi), g * v, v)
        cols[name] = v
    if pulse:
        cols["tdc_pulse"] = (np.mod(theta, 720.0) < 10.0).astype(float)
    return write_csv(path, cols)


def test_several_records_one_row_per_record_and_measured_component(runner, tmp_path):
    a = synthetic(tmp_path / "engine-a.csv", ["piston_velocity_mm_s",
                                              "crankshaft_velocity_mm_s"])
    b = synthetic(tmp_path / "engine-b.csv", ["valve_train_velocity_mm_s"], seed=3)
    out = tmp_path / "out"
    res = runner.invoke(cli, ["assess", str(tmp_path / "*.csv"), "--rpm", "1600",
                              "--out", str(out), "-q"])
    assert res.exit_code == 0, res.output
    summary = pd.read_csv(out / "summary.csv")
    assert list(zip(summary["scenario"], summary["component"], strict=True)) == [
        ("engine-a", "piston"), ("engine-a", "crankshaft"), ("engine-b", "valve_train")]
    fmea = (out / "fmea.md").read_text()
    assert "camshaft: not measured in this record" in fmea
    ts = pd.read_csv(out / "engine-a" / "timeseries.csv")
    assert ts["camshaft_velocity_mm_s"].isna().all()
    assert ts["piston_velocity_mm_s"].notna().all()
    sectors = pd.read_csv(out / "engine-b" / "sectors.csv")
    assert sectors["piston_vrms_mm_s"].isna().all() and sectors["valve_train_vrms_mm_s"].gt(0).all()
    assert a.exists() and b.exists()


# ---------------------------------------------------------------------------------------
# trend against an earlier record
# ---------------------------------------------------------------------------------------

def test_baseline_record_trend(runner, tmp_path):
    cols = ["piston_velocity_mm_s", "crankshaft_velocity_mm_s"]
    earlier = synthetic(tmp_path / "earlier.csv", cols, rpm=1590.0, pulse=True, seed=1)
    same = synthetic(tmp_path / "same.csv", cols, rpm=1610.0, pulse=True, seed=2)
    worse = synthetic(tmp_path / "worse.csv", cols, rpm=1610.0, pulse=True, seed=2,
                      fault=(270.0, 315.0, 3.0))
    got = assess_records([same, worse], baseline=earlier)
    s = got.assessment.summary
    assert set(s["scenario"]) == {"same", "worse"}
    assert got.assessment.baseline_of == {"same": "baseline-earlier",
                                          "worse": "baseline-earlier"}
    assert not s[s["scenario"] == "same"]["anomaly"].any()     # order-normalised: no change
    w = s[s["scenario"] == "worse"].set_index("component")
    assert bool(w.loc["piston", "anomaly"]) and bool(w.loc["crankshaft", "anomaly"])
    assert got.assessment.anomalies["worse"]["piston"].sectors == (6,)   # 270-315 deg
    out = tmp_path / "out"
    res = runner.invoke(cli, ["assess", str(worse), "--baseline", str(earlier),
                              "--out", str(out), "-q"])
    assert res.exit_code == 0, res.output
    assert (out / "worse" / "vibration.png").is_file()


def test_baseline_record_at_another_speed_is_refused(tmp_path):
    cols = ["piston_velocity_mm_s"]
    earlier = synthetic(tmp_path / "earlier.csv", cols, rpm=1400.0, pulse=True)
    now = synthetic(tmp_path / "now.csv", cols, rpm=1600.0, pulse=True)
    with pytest.raises(InputError, match=r"runs at 1400 rpm.*1600 rpm.*more than 5%"):
        assess_records([now], baseline=earlier)


# ---------------------------------------------------------------------------------------
# bad input: exit 1, a message naming file, column and row, no traceback, no output
# ---------------------------------------------------------------------------------------

def _good(n_cycles: int = 12) -> dict[str, np.ndarray]:
    fs = 8000.0
    t = np.arange(int(n_cycles * 120.0 / 1600.0 * fs)) / fs
    return {"time_s": t, "piston_accel_g": np.sin(2 * np.pi * 160.0 * t)}


def _case(kind: str, tmp_path: Path) -> tuple[str, list[str]]:
    path = tmp_path / f"{kind}.csv"
    cols = _good()
    if kind == "missing-column":
        cols = {"time_s": cols["time_s"]}
        needles = ["no vibration column"]
    elif kind == "misnamed-column":
        cols["piston_acel_g"] = cols.pop("piston_accel_g")
        needles = ["piston_acel_g", "did you mean 'piston_accel_g'"]
    elif kind == "unknown-unit":
        cols["piston_accel_ms2"] = cols.pop("piston_accel_g")
        needles = ["piston_accel_ms2", "unknown unit 'ms2'"]
    elif kind == "nan":
        cols["piston_accel_g"][[99]] = np.nan
        needles = ["piston_accel_g", "row 100 (line 101)"]
    elif kind == "non-monotonic":
        cols["time_s"][300] = cols["time_s"][298]
        needles = ["time_s", "not strictly increasing at row 301 (line 302)"]
    elif kind == "non-uniform":
        cols["time_s"][400:] += 0.4 / 8000.0
        needles = ["time_s", "not uniformly sampled at row 401 (line 402)"]
    elif kind == "too-short":
        cols = _good(6)
        needles = ["6.00 complete engine cycles", "at least 10"]
    if kind == "unreadable":
        path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
        needles = ["not a UTF-8 text CSV"]
    elif kind == "wav-without-map":
        from scipy.io import wavfile
        path = tmp_path / "logger.wav"
        wavfile.write(path, 8000, np.zeros((800, 2), dtype=np.int16))
        needles = ["channel map", "logger.toml"]
    elif kind == "no-such-file":
        path = tmp_path / "nowhere.csv"
        needles = ["no such record file"]
    else:
        write_csv(path, cols)
    return str(path), [str(path.name)] + needles


@pytest.mark.parametrize("kind", ["missing-column", "misnamed-column", "unknown-unit", "nan",
                                  "non-monotonic", "non-uniform", "too-short", "unreadable",
                                  "wav-without-map", "no-such-file"])
def test_bad_input_exit_1_with_clear_message_and_no_output(runner, tmp_path, kind):
    path, needles = _case(kind, tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("earlier run")
    res = runner.invoke(cli, ["assess", path, "--rpm", "1600", "--out", str(out)])
    assert res.exit_code == 1, res.output
    for needle in needles:
        assert needle in res.output, (needle, res.output)
    _no_traceback(res)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]


@pytest.mark.parametrize("args", [["assess"], ["assess", "r.csv", "--rpm", "-5"],
                                  ["assess", "r.csv", "--rpm", "fast"],
                                  ["assess", "r.csv", "--no-such-option"]])
def test_usage_errors_exit_2(runner, args):
    res = runner.invoke(cli, args)
    assert res.exit_code == 2
    _no_traceback(res)


def test_speed_outside_the_model_is_refused_before_simulating(runner, tmp_path):
    fs = 4000.0
    t = np.arange(int(6.5 * fs)) / fs                     # 10.8 cycles at 200 rpm
    path = write_csv(tmp_path / "slow.csv", {"time_s": t, "piston_accel_g": np.sin(80 * t)})
    res = runner.invoke(cli, ["assess", str(path), "--rpm", "200", "--out",
                              str(tmp_path / "o")])
    assert res.exit_code == 1
    assert "outside the model's range" in res.output and "--baseline" in res.output
    assert not (tmp_path / "o").exists()


def test_sample_rate_option_replaces_a_time_column(runner, tmp_path):
    """A record without time_s is read at --fs: the same record with and without its
    time column gives the same summary; without either the message names both ways."""
    with_time = synthetic(tmp_path / "with.csv", ["piston_velocity_mm_s"])
    frame = pd.read_csv(with_time)
    no_time = tmp_path / "without.csv"
    frame.drop(columns=["time_s"]).to_csv(no_time, index=False)
    outs = {}
    for name, args in (("with", [str(with_time)]), ("without", [str(no_time), "--fs",
                                                                   "12800"])):
        out = tmp_path / f"out-{name}"
        res = runner.invoke(cli, ["assess", *args, "--rpm", "1600", "--out", str(out), "-q"])
        assert res.exit_code == 0, res.output
        outs[name] = pd.read_csv(out / "summary.csv")
    assert np.allclose(outs["with"]["vrms_mm_s"], outs["without"]["vrms_mm_s"], rtol=1e-9)
    res = runner.invoke(cli, ["assess", str(no_time), "--rpm", "1600",
                              "--out", str(tmp_path / "x"), "-q"])
    assert res.exit_code == 1 and "time_s" in res.output and "--fs" in res.output


def test_wav_record_with_channel_map_through_the_cli(runner, tmp_path):
    """A logger WAV (int16 codes, full scale 4 mm/s) of a 200 Hz in-band velocity tone of
    amplitude 2 mm/s reads RMS 2/sqrt(2) mm/s (quantisation 4/32768 mm/s is far below the
    1e-3 tolerance); the channel map is given with --channel-map."""
    from scipy.io import wavfile

    fs, f, a, full = 12_800, 200.0, 2.0, 4.0
    t = np.arange(fs) / fs                                       # 1 s: 13 cycles at 1600 rpm
    codes = np.round(a * np.sin(2 * np.pi * f * t) / full * 32768).astype(np.int16)
    wav = tmp_path / "logger.wav"
    wavfile.write(wav, fs, codes)
    cmap = tmp_path / "map.toml"
    cmap.write_text(f'[channels.1]\ncolumn = "piston_velocity_mm_s"\nfull_scale = {full}\n')
    out = tmp_path / "out"
    res = runner.invoke(cli, ["assess", str(wav), "--channel-map", str(cmap), "--rpm", "1600",
                              "--out", str(out), "-q"])
    assert res.exit_code == 0, res.output
    row = pd.read_csv(out / "summary.csv").set_index("component").loc["piston"]
    assert row["vrms_mm_s"] == pytest.approx(a / np.sqrt(2.0), rel=1e-3)


def test_gap_interpolation_only_when_asked_and_reported(runner, tmp_path):
    """Missing samples refuse the record, naming the rows; with --interpolate-gaps it is
    scored and the report says that samples were interpolated."""
    path = synthetic(tmp_path / "gappy.csv", ["piston_velocity_mm_s"])
    frame = pd.read_csv(path)
    frame.loc[500:502, "piston_velocity_mm_s"] = np.nan
    frame.to_csv(path, index=False)
    res = runner.invoke(cli, ["assess", str(path), "--rpm", "1600", "--out",
                              str(tmp_path / "a"), "-q"])
    # rows count data rows from 1 (the 501st to 503rd here), lines count the header too
    assert res.exit_code == 1 and "gappy.csv" in res.output and "502" in res.output
    assert not (tmp_path / "a").exists()
    res = runner.invoke(cli, ["assess", str(path), "--rpm", "1600", "--interpolate-gaps",
                              "--out", str(tmp_path / "b"), "-q"])
    assert res.exit_code == 0, res.output
    assert "interpolat" in (tmp_path / "b" / "fmea.md").read_text().lower()


# ---------------------------------------------------------------------------------------
# the engine's own records: a speed or a baseline the record does not confirm (issue 25)
# ---------------------------------------------------------------------------------------

def logger_record(result, path: Path, cycles: int = 20, fs: float = 25_600.0,
                  noise: float = 0.02, start_s: float = 0.0123, seed: int = 4) -> Path:
    """A simulated result as a logger in g writes it (issue 25's records): its periodic
    cycles repeated to ``cycles``, resampled exactly to ``fs``, ``noise`` of each
    channel's RMS, starting ``start_s`` into a cycle, no pulse."""
    from enginehealth.measurement.processing import resample_periodic

    rng = np.random.default_rng(seed)
    reps = -(-(cycles + 1) // int(round(result.n_cycles)))   # one cycle more: the start
    n_cycle = int(round(fs * 120.0 / result.rpm))
    skip = int(round(start_s * fs))
    cols: dict[str, np.ndarray] = {}
    for c in COMPONENTS:
        x = np.tile(result.acceleration_m_s2[c], reps)
        x = resample_periodic(x, reps * int(round(result.n_cycles)) * n_cycle,
                              result.fs_hz)[skip:skip + cycles * n_cycle] / 9.80665
        cols[f"{c}_accel_g"] = x + noise * np.sqrt(np.mean(x ** 2)) * rng.standard_normal(
            x.size)
    return write_csv(path, {"time_s": np.arange(cycles * n_cycle) / fs, **cols})


@pytest.fixture(scope="module")
def logged(sims, tmp_path_factory):
    d = tmp_path_factory.mktemp("logged")
    return {n: logger_record(r, d / f"{n}-logged.csv") for n, r in sims.items()}


def test_a_speed_the_record_does_not_show_is_not_confirmed_and_not_judged(runner, logged,
                                                                          tmp_path):
    """Issue 25 item 2: --rpm 1200 on a 1600 rpm record without a pulse gave a note and
    an all-clear. Now a warning says the speed is not confirmed (and which speed the
    vibration shows), and every part's verdict is withheld: no anomaly, state 'not
    judged: speed not confirmed'. The right speed still judges the record."""
    for name in ("piston-fault", "medium-rpm"):
        got = assess_records([logged[name]], rpm=1200.0, settings=SETTINGS,
                             signatures=False, severity=False)
        text = " ".join(got.warnings)
        assert "speed not confirmed" in text and "1200 rpm given" in text, got.warnings
        assert "1600 rpm" in text or "1601 rpm" in text, text
        s = got.assessment.summary
        assert (s["failure_mode"] == "not judged: speed not confirmed").all(), s
        assert not s["anomaly"].any()
        assert s["vrms_mm_s"].gt(0).all() and s["zone"].isin(["Good", "Satisfactory"]).all()
    right = assess_records([logged["piston-fault"]], rpm=1600.0, settings=SETTINGS,
                           signatures=False, severity=False)
    assert not right.warnings
    assert bool(right.assessment.summary.set_index("component").loc["piston", "anomaly"])
    out = tmp_path / "out"
    res = runner.invoke(cli, ["assess", str(logged["medium-rpm"]), "--rpm", "1200",
                              "--no-severity", "--out", str(out)])
    _no_traceback(res)
    assert "warning:" in res.output and "speed not confirmed" in res.output
    assert res.exit_code == 0   # judged in part, as for an unknown crank phase; warned
    assert "not judged against the baseline (speed not confirmed)" in (
        out / "fmea.md").read_text()


@pytest.fixture(scope="module")
def logged_speeds(tmp_path_factory):
    """Healthy engines at 1500 and 1800 rpm as a logger records them without a pulse."""
    import dataclasses

    d = tmp_path_factory.mktemp("speeds")
    return {rpm: logger_record(simulate(dataclasses.replace(PRESETS["medium-rpm"], rpm=rpm,
                                                            name=f"at-{rpm:g}"),
                                        settings=SETTINGS), d / f"at-{rpm:g}.csv")
            for rpm in (1500.0, 1800.0)}


def test_a_baseline_record_at_another_speed_is_refused_without_a_pulse(logged_speeds):
    """Issue 25 item 3: without a pulse, the typed --rpm was taken as the baseline
    record's speed when order tracking did not confirm it, so a 1500 rpm baseline was
    accepted for an 1800 rpm record. The baseline's speed is now its own (order tracking
    finds its comb at 1500 rpm), and the documented refusal beyond 5 % follows."""
    with pytest.raises(InputError, match=r"at-1500\.csv: baseline record runs at 1500 rpm, "
                                         r".*at-1800\.csv at 1799\.6 rpm.*more than 5%"):
        assess_records([logged_speeds[1800.0]], rpm=1800.0, baseline=logged_speeds[1500.0],
                       signatures=False, severity=False)
    # a baseline whose vibration shows no speed at all: refused, naming it, not judged
    # at the typed speed
    frame = pd.read_csv(logged_speeds[1800.0])
    rng = np.random.default_rng(5)
    for col in frame.columns[1:]:
        frame[col] = rng.standard_normal(len(frame))
    noise = write_csv(logged_speeds[1800.0].with_name("noise.csv"), dict(frame.items()))
    with pytest.raises(InputError, match=r"noise\.csv: the baseline record's own speed "
                                         r"cannot be confirmed.*no common speed"):
        assess_records([logged_speeds[1800.0]], rpm=1800.0, baseline=noise,
                       signatures=False, severity=False)


def test_a_baseline_without_engine_cycles_is_named_not_called_silent(logged_speeds):
    """Issue 25 item 4: a baseline whose synchronous part collapses at the record's speed
    (here one of noise, analysed at it as the typed speed once made it) was "the baseline
    is silent (0 mm/s)" though it reads mm/s: now the message names its file and says
    what is wrong, no common speed."""
    from enginehealth.inference.diagnosis.pipeline import diagnose
    from enginehealth.jobs.assess import record_of
    from enginehealth.measurement.processing import analyse_record
    from enginehealth.measurement.records import read_record

    rec = analyse_record(read_record(logged_speeds[1800.0]), rpm=1800.0)
    frame = pd.read_csv(logged_speeds[1800.0])
    rng = np.random.default_rng(6)
    for col in frame.columns[1:]:
        frame[col] = rng.standard_normal(len(frame))
    noise = write_csv(logged_speeds[1800.0].with_name("silent.csv"), dict(frame.items()))
    base = analyse_record(read_record(noise), rpm=rec.rpm,
                          samples_per_cycle=rec.samples_per_cycle, tracking_on=False)
    with pytest.raises(InputError, match=r"silent\.csv: the baseline's piston shows no "
                                         r"engine-synchronous vibration.*reads [0-9.]+ mm/s"
                                         r".*no common speed"):
        diagnose([record_of("now", rec)], {"now": record_of("then", base)},
                 InferenceSettings.default())


def test_one_record_its_baseline_refuses_fails_alone_and_the_exit_code_says_so(
        runner, tmp_path):
    """Issue 25 item 4: one record at another speed than the baseline ended the whole
    batch. Now the others are judged and written, the refused one is named with its
    reason (console and fmea.md), and the exit code is 1: not everything was judged."""
    cols = ["piston_velocity_mm_s", "crankshaft_velocity_mm_s"]
    earlier = synthetic(tmp_path / "earlier.csv", cols, rpm=1590.0, pulse=True, seed=1)
    d = tmp_path / "logs"
    d.mkdir()
    for k in range(3):
        synthetic(d / f"same-{k}.csv", cols, rpm=1610.0, pulse=True, seed=2 + k)
    synthetic(d / "other.csv", cols, rpm=1400.0, pulse=True, seed=9)
    got = assess_records(sorted(d.glob("*.csv")), baseline=earlier, signatures=False,
                         severity=False)
    assert list(dict.fromkeys(got.assessment.summary["scenario"])) == [
        "same-0", "same-1", "same-2"]
    assert list(got.failed) == ["other"]
    assert "runs at 1590.1 rpm" in got.failed["other"] and "other.csv" in got.failed["other"]
    out = tmp_path / "out"
    res = runner.invoke(cli, ["assess", str(d), "--baseline", str(earlier), "--no-severity",
                              "--out", str(out)])
    _no_traceback(res)
    assert res.exit_code == 1, res.output
    assert "error: not judged:" in res.output and "other.csv" in res.output
    assert "1 of 4 record(s) could not be judged (other)" in res.output
    assert set(pd.read_csv(out / "summary.csv")["scenario"]) == {"same-0", "same-1",
                                                                  "same-2"}
    fmea = (out / "fmea.md").read_text()
    assert "record other not judged:" in fmea and "more than 5%" in fmea


def test_a_fingerprint_gives_its_speed_to_a_record_without_one(runner, logged, logged_speeds,
                                                               tmp_path):
    """Issue 25 item 8: the --help example `assess today.csv --baseline engine1.json`
    failed with "no engine speed" though the fingerprint holds it. Its speed is now the
    told speed of a record without a pulse or rpm column, which the record must show: a
    healthy record is judged and a piston fault flagged, a record at 1800 rpm against
    the 1600 rpm fingerprint is not confirmed."""
    fp = tmp_path / "engine1.json"
    res = runner.invoke(cli, ["assess", str(logged["medium-rpm"]), "--rpm", "1600",
                              "--save-baseline", str(fp), "--no-severity", "--out",
                              str(tmp_path / "o1"), "-q"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(cli, ["assess", str(logged["medium-rpm"]), "--baseline", str(fp),
                              "--no-severity", "--out", str(tmp_path / "o2")])
    assert res.exit_code == 0, res.output
    assert "order tracking confirms a constant 1600 rpm (the speed of the fingerprint" in \
        res.output and "engine1.json" in res.output
    got = assess_records([logged["piston-fault"]], baseline=fp, signatures=False,
                         severity=False)
    assert bool(got.assessment.summary.set_index("component").loc["piston", "anomaly"])
    other = assess_records([logged_speeds[1800.0]], baseline=fp, signatures=False,
                           severity=False)
    assert "speed not confirmed" in " ".join(other.warnings)
    assert "fingerprint" in " ".join(other.warnings)
    assert (other.assessment.summary["failure_mode"]
            == "not judged: speed not confirmed").all()


def test_a_fleet_manifest_gives_the_speed_and_a_fleet_judged_nowhere_exits_1(
        runner, logged, tmp_path):
    """Issue 25 item 9: records without a pulse failed every engine with "give --rpm",
    while --rpm is refused with --manifest, and a fleet of only failed engines exited 0.
    Now an ``rpm`` column gives a record's speed (told: the record must show it), the
    console says how many engines failed, and a fleet with none assessed exits 1."""
    import shutil

    missing = tmp_path / "nowhere.csv"
    manifest = tmp_path / "fleet.csv"
    # records lie in the manifest's folder (issue 26 item 9)
    record = shutil.copy(logged["medium-rpm"], tmp_path / "medium-rpm-logged.csv")
    manifest.write_text("engine_id,record,date,running_hours,rpm\n"
                        f"aux-1,{record},2026-12-14,4100,1600\n"
                        f"aux-2,{missing},2026-12-14,880,\n")
    res = runner.invoke(cli, ["assess", "--manifest", str(manifest), "--out",
                              str(tmp_path / "fleet")])
    _no_traceback(res)
    assert res.exit_code == 0, res.output
    table = pd.read_csv(tmp_path / "fleet" / "fleet.csv", keep_default_na=False)
    assert list(table["status"]) == ["ok", "error"], table["error"].tolist()
    assert "1 of 2 engine(s) could not be assessed: aux-2" in res.output
    manifest.write_text("engine_id,record,date,running_hours,rpm\n"
                        f"aux-2,{missing},2026-12-14,880,\n"
                        f"aux-3,{missing.with_name('gone.csv')},2026-12-14,10,1600\n")
    res = runner.invoke(cli, ["assess", "--manifest", str(manifest), "--out",
                              str(tmp_path / "none")])
    _no_traceback(res)
    assert res.exit_code == 1, res.output
    assert "no engine was assessed: all 2 engine(s) failed" in res.output
    manifest.write_text("engine_id,record,date,running_hours,rpm\n"
                        f"aux-1,{logged['medium-rpm']},2026-12-14,4100,fast\n")
    res = runner.invoke(cli, ["assess", "--manifest", str(manifest), "--out",
                              str(tmp_path / "bad")])
    assert res.exit_code == 1 and "line 2: column rpm: 'fast'" in res.output


def test_a_logger_csv_through_a_channel_map_with_time_in_ms_and_extra_columns(runner,
                                                                                tmp_path):
    """Issue 25 item 11: --channel-map was silently ignored for CSV, a time column in ms
    refused, any extra column refused. A channel map now reads a logger's header names
    as columns in their units (g, m/s², mm/s; time in s or ms), the columns it leaves
    out are named in a note, and --ignore-unknown-columns leaves out what is not a
    column instead of refusing the file; the record reads as the same record written in
    the column grammar."""
    from enginehealth.measurement.records import read_record

    cols = ["piston_accel_g", "crankshaft_accel_m_s2", "valve_train_velocity_mm_s"]
    plain = synthetic(tmp_path / "plain.csv", cols)
    frame = pd.read_csv(plain)
    logger = pd.DataFrame({"Time [ms]": frame["time_s"] * 1000.0,
                           "Ch1 (g)": frame["piston_accel_g"],
                           "Ch2 (m/s2)": frame["crankshaft_accel_m_s2"],
                           "Ch3 (mm/s)": frame["valve_train_velocity_mm_s"],
                           "Status": np.ones(len(frame))})
    log_csv = write_csv(tmp_path / "logger.csv", dict(logger.items()))
    cmap = tmp_path / "logger.toml"
    cmap.write_text('[channels."Time [ms]"]\ncolumn = "time_ms"\n'
                    '[channels."Ch1 (g)"]\ncolumn = "piston_accel_g"\nfull_scale = 50.0\n'
                    '[channels."Ch2 (m/s2)"]\ncolumn = "crankshaft_accel_m_s2"\n'
                    '[channels."Ch3 (mm/s)"]\ncolumn = "valve_train_velocity_mm_s"\n')
    a, b = read_record(plain), read_record(log_csv, channel_map=cmap)
    assert b.fs_hz == pytest.approx(a.fs_hz, rel=1e-9)
    assert [c.spec.column for c in b.channels] == cols
    for x, y in zip(a.channels, b.channels, strict=True):
        assert np.allclose(x.values, y.values, rtol=1e-9, atol=0.0)
    assert b.channels[0].full_scale == pytest.approx(50.0 * 9.80665)
    assert any("'Status'" in n and "ignored" in n for n in b.notes), b.notes
    # without a map: the grammar's own time_ms; an extra column refused unless ignored
    frame.insert(0, "time_ms", frame.pop("time_s") * 1000.0)
    frame["temperature_c"] = 40.0
    extra = write_csv(tmp_path / "extra.csv", dict(frame.items()))
    res = runner.invoke(cli, ["assess", str(extra), "--rpm", "1600", "--out",
                              str(tmp_path / "o1"), "-q"])
    assert res.exit_code == 1 and "temperature_c" in res.output
    assert "--ignore-unknown-columns" in res.output
    c = read_record(extra, ignore_unknown_columns=True)
    assert c.fs_hz == pytest.approx(a.fs_hz, rel=1e-9)
    assert any("'temperature_c'" in n for n in c.notes)
    res = runner.invoke(cli, ["assess", str(log_csv), "--channel-map", str(cmap), "--rpm",
                              "1600", "--no-severity", "--out", str(tmp_path / "o2")])
    assert res.exit_code == 0, res.output
    assert "'Status'" in res.output
    s = pd.read_csv(tmp_path / "o2" / "summary.csv")
    assert list(s["component"]) == ["piston", "crankshaft", "valve_train"]
