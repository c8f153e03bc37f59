"""Order tracking without a tachometer (``enginehealth.measurement.tracking``).

The synthetic records are cycle-periodic signals (75 harmonics of the cycle frequency
with random amplitudes and phases, like the engine's comb up to 1000 Hz at 1600 rpm)
played at a *known* crank timing ``c(t)`` [cycles]: a constant speed off the one given, a
linear drift, a slow speed oscillation. The truth of every tracked cycle start is then
exact: the true cycle count at start ``j`` must be ``j`` plus one common offset. The
tolerance, a quarter of an analysis sample (0.75 degrees at 240 samples per cycle), is
four times below the 3-degree grid step and 60 times below a 45-degree sector, so a
timing error cannot move a sector boundary by a visible amount (measured: below 0.05
sample on clean records, 0.12 with noise at half the signal's RMS).

Then the records the model makes, as a logger records them at a speed 2 % off the one the
crew typed and drifting: the healthy engine raises no alarm and the piston fault is the
piston's, with the failure mode that needs the crank angle.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline

from enginehealth import COMPONENTS
from enginehealth.jobs.assess import assess_records
from enginehealth.measurement import tracking
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate

FS = 12_800.0       # logger rate [Hz]
RPM = 1600.0        # the speed "typed" [rev/min]
S = 240             # analysis samples per cycle at 1600 rpm
TOL_SAMPLES = 0.25  # module docstring


def comb(seed: int = 1, n_harm: int = 75):
    rng = np.random.default_rng(seed)
    k = np.arange(1, n_harm + 1)
    amp = rng.uniform(0.2, 1.0, k.size) / np.sqrt(k)
    ph = rng.uniform(0.0, 2.0 * np.pi, k.size)
    return lambda cyc: (amp[:, None] * np.cos(2 * np.pi * k[:, None] * cyc[None, :]
                                              + ph[:, None])).sum(axis=0)


def timing_error(found: tracking.Tracking, t: np.ndarray, cyc: np.ndarray) -> float:
    """Largest timing error of a tracked cycle start [analysis samples]: the true cycle
    count at start ``j`` must be ``j`` plus one common offset (the unknown phase)."""
    c = np.interp(found.starts_s, t, cyc)
    e = c - np.arange(c.size)
    return float(np.max(np.abs(e - np.mean(e)))) * S


CASES = {
    # name: (speed factor, cycles(t) relative part, noise of the signal's RMS)
    "given speed": (1.0, lambda t, T: 0.0 * t, 0.0),
    "2 % fast": (1.02, lambda t, T: 0.0 * t, 0.0),
    "3 % slow, noisy": (0.97, lambda t, T: 0.0 * t, 0.5),
    "drift +-1 %": (1.0, lambda t, T: 0.01 * (t ** 2 / T - t), 0.0),
    "drift +-1 %, 2 % slow, noisy": (0.98, lambda t, T: 0.01 * (t ** 2 / T - t), 0.5),
    "oscillating 0.5 %": (1.0, lambda t, T: 0.005 * T / (2 * np.pi) * np.sin(2 * np.pi * t / T),
                          0.2),
}


@pytest.mark.parametrize("name", list(CASES))
def test_tracked_cycle_starts_are_whole_cycles_of_the_true_timing(name):
    factor, warp, noise = CASES[name]
    f0 = RPM / 120.0 * factor
    n_cycles = 30
    T = n_cycles / f0
    t = np.arange(int(T * FS)) / FS
    cyc = f0 * (t + warp(t, T)) + 0.3          # starts 0.3 cycle in: phase unknown
    x = comb()(cyc)
    x = x + noise * np.std(x) * np.random.default_rng(2).standard_normal(x.size)
    found = tracking.track_cycles([x], FS, RPM, S, 10)
    assert found is not None
    assert timing_error(found, t, cyc) < TOL_SAMPLES
    span_true = np.interp(found.starts_s[[0, -1]], t, cyc)
    true_rpm = 120.0 * (span_true[1] - span_true[0]) / (found.starts_s[-1] - found.starts_s[0])
    assert found.rpm == pytest.approx(true_rpm, rel=1e-4)
    assert found.starts_s.size - 1 >= n_cycles - 2


def test_the_comb_is_not_fooled_by_half_or_double_the_cycle_frequency():
    """A search wide enough to hold f0 / 2 still finds f0: the gaps of the f0 / 2 comb
    fall on the engine's lines."""
    f0 = RPM / 120.0
    t = np.arange(int(20 / f0 * FS)) / FS
    x = comb()(f0 * t)
    rpm, lines = tracking.comb_speed([x], FS, RPM * 0.75, search=0.4)  # 0.45-1.05 x
    assert rpm == pytest.approx(RPM, rel=2e-3)
    assert lines > 0.9


@pytest.mark.parametrize("what", ["zeros", "noise", "one tone", "three background tones"])
def test_a_record_without_the_engines_comb_keeps_the_given_speed(what):
    t = np.arange(int(1.5 * FS)) / FS
    rng = np.random.default_rng(3)
    x = {"zeros": np.zeros(t.size),
         "noise": rng.standard_normal(t.size),
         "one tone": np.sin(2 * np.pi * 250.0 * t),
         "three background tones": (np.sin(2 * np.pi * 37.3 * t) + np.sin(2 * np.pi * 113 * t)
                                    + np.sin(2 * np.pi * 271 * t))}[what]
    assert tracking.track_cycles([x], FS, RPM, S, 10) is None


@settings(max_examples=25, deadline=None)
@given(factor=st.floats(0.93, 1.07), start=st.floats(0.0, 1.0), seed=st.integers(0, 1000))
def test_any_speed_within_the_search_and_any_start_is_tracked(factor, start, seed):
    f0 = RPM / 120.0 * factor
    t = np.arange(int(15 / f0 * FS)) / FS
    cyc = f0 * t + start
    found = tracking.track_cycles([comb(seed)(cyc)], FS, RPM, S, 10)
    assert found is not None
    assert timing_error(found, t, cyc) < TOL_SAMPLES


# --------------------------------------------------------------------------------------
# the model's records, logged at a speed off the one typed and drifting
# --------------------------------------------------------------------------------------

SETTINGS = SimulationSettings(cycles=16)


@pytest.fixture(scope="module")
def runtime():
    return Runtime()


def logged(path: Path, sim, drift: float, seed: int = 1) -> Path:
    """``sim`` as a 12.8 kHz logger records it while the speed drifts linearly by
    ``+-drift`` about the simulated mean (the logger's time warped onto the simulation's:
    ``tau = t + drift (t^2 / D - t)``), with 2 % sensor noise and no pulse."""
    rng = np.random.default_rng(seed)
    D = float(sim.t_s[-1])
    t = np.arange(int(D * FS)) / FS
    tau = t + drift * (t ** 2 / D - t)
    cols: dict[str, np.ndarray] = {"time_s": t}
    for c in COMPONENTS:
        x = CubicSpline(sim.t_s, sim.acceleration_m_s2[c])(tau)
        cols[f"{c}_accel_m_s2"] = x + 0.02 * np.sqrt(np.mean(x ** 2)) * rng.standard_normal(t.size)
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.10g")
    return path


@pytest.fixture(scope="module")
def off_speed(runtime, tmp_path_factory):
    """Healthy and piston fault simulated at 1632 rpm (2 % above the 1600 typed), logged
    with a +-1 % drift."""
    d = tmp_path_factory.mktemp("tracking")
    paths = []
    for name in ("medium-rpm", "piston-fault"):
        scenario = dataclasses.replace(PRESETS[name], rpm=1632.0)
        sim = simulate(scenario, settings=SETTINGS, runtime=runtime)
        paths.append(logged(d / f"{name}.csv", sim, 0.01))
    return assess_records(paths, rpm=RPM, settings=SETTINGS, runtime=runtime)


def test_the_speed_is_the_engines_not_the_one_typed(off_speed):
    s = off_speed.assessment.summary
    # the mean over the cycles tracked: a drifting record's first and last part cycles
    # are not used, so within 0.1 % of the simulated mean
    assert np.allclose(s["rpm"], 1632.0, rtol=1e-3)
    text = "\n".join(off_speed.notes)
    assert text.count("the timing of each cycle from the vibration by order tracking") == 2


def test_off_speed_and_drifting_the_healthy_engine_raises_no_alarm(off_speed):
    s = off_speed.assessment.summary
    h = s[s["scenario"] == "medium-rpm"]
    assert not h["anomaly"].any(), h[["component", "anomaly", "failure_mode"]]


def test_off_speed_and_drifting_the_piston_fault_is_the_pistons_with_its_mode(off_speed):
    s = off_speed.assessment.summary.set_index(["scenario", "component"])
    row = s.loc[("piston-fault", "piston")]
    assert row["anomaly"]
    assert "transmitted" not in row["failure_mode"].lower()
    assert "slap" in row["failure_mode"].lower()


# --------------------------------------------------------------------------------------
# the cheaper paths give the same answer (issue 14)
# --------------------------------------------------------------------------------------

def _band_limited(x: np.ndarray, fs: float, top: float) -> np.ndarray:
    X = np.fft.rfft(x)
    X[np.fft.rfftfreq(x.size, 1.0 / fs) > top] = 0.0
    return np.fft.irfft(X, n=x.size)


@pytest.mark.parametrize("factor", [1.0, 1.013, 0.975])
def test_the_comb_of_every_qth_sample_of_a_band_limited_record_is_the_same(factor):
    """Sampling theorem: a signal holding nothing above 5 kHz, sampled at 40.96 kHz,
    keeps its spectrum below 5 kHz when every 4th sample is taken (10.24 kHz > 2 x 5 kHz),
    segments and bin spacing being the same in seconds and hertz: the speed and the line
    fraction must come out identical, not merely close."""
    fs = 40_960.0
    f0 = RPM / 120.0 * factor
    t = np.arange(int(20 / f0 * fs)) / fs
    x = comb(4)(f0 * t + 0.3)
    noise = _band_limited(np.random.default_rng(4).standard_normal(t.size), fs, 5000.0)
    x = x + 0.5 * np.std(x) * noise / np.std(noise)
    assert tracking.subsample_step(fs, 5036.0) == 4
    full = tracking.comb_speed([x, 0.3 * x[::-1]], fs, RPM)
    sub = tracking.comb_speed([x, 0.3 * x[::-1]], fs, RPM, band_top_hz=5036.0)
    assert sub == full
    assert full[0] == pytest.approx(RPM * factor, rel=1e-3)


def test_the_kept_constant_speed_grid_is_the_tracking_signal_itself():
    """Order tracking that confirms the given speed hands its band-limited signal to the
    grid (every 4th sample): the velocity must equal the direct computation (tracking off)
    to rounding, and carry the tone's known amplitude (A / sqrt 2 RMS)."""
    from enginehealth.measurement.processing import analyse_record
    from enginehealth.measurement.records import Channel, ColumnSpec, Record

    fs = 25_600.0
    f0 = RPM / 120.0
    t = np.arange(int(12 / f0 * fs)) / fs
    x = 5.0 * comb(5)(f0 * t) / np.sqrt(75)
    spec = ColumnSpec("piston_velocity_mm_s", "vibration", "piston", "velocity", "mm_s")
    rec = Record("synthetic.csv", fs, 0.0, (Channel(spec, x),))
    tracked = analyse_record(rec, rpm=RPM)
    direct = analyse_record(rec, rpm=RPM, tracking_on=False)
    assert tracked.speed.edges_s is None
    assert "order tracking confirms" in " ".join(tracked.notes)
    np.testing.assert_allclose(tracked.velocity_mm_s["piston"], direct.velocity_mm_s["piston"],
                               rtol=0, atol=1e-12 * np.max(np.abs(x)))
    tone = 3.0 * np.sin(2 * np.pi * 40 * f0 * t)  # 533 Hz, inside the ISO band
    rec = Record("tone.csv", fs, 0.0, (Channel(spec, x + tone),))
    v = analyse_record(rec, rpm=RPM).velocity_mm_s["piston"]
    w = analyse_record(Record("comb.csv", fs, 0.0, (Channel(spec, x),)),
                       rpm=RPM).velocity_mm_s["piston"]
    mid = slice(v.size // 4, 3 * v.size // 4)   # away from the wrap at the ends
    assert np.sqrt(np.mean((v - w)[mid] ** 2)) == pytest.approx(3.0 / np.sqrt(2), rel=1e-3)


@pytest.mark.parametrize("segments", [5, 32, 33, 97])
def test_the_chunked_welch_spectrum_is_scipys(segments):
    """welch_mean transforms at most WELCH_CHUNK_SEGMENTS segments at a time (memory of a
    10-minute record); the mean over all segments must be scipy's, to rounding."""
    from scipy import signal

    seg = 512
    x = np.random.default_rng(segments).standard_normal((segments + 1) * seg // 2 + 37)
    f, p = signal.welch(x, fs=1000.0, window="hann", nperseg=seg, noverlap=seg // 2,
                        nfft=4 * seg, detrend="constant", scaling="spectrum")
    g, q = tracking.welch_mean(x, 1000.0, seg)
    np.testing.assert_array_equal(f, g)
    np.testing.assert_allclose(q, p, rtol=1e-12)


# --------------------------------------------------------------------------------------
# long records: the cycles next to the record's ends (issue 14)
# --------------------------------------------------------------------------------------

def _accelerometers(rpm: float, seconds: float, drift: float, noise: float, seed: int):
    """Three accelerometer channels [m/s^2] of engine orders (order 0.5 to 40, 0.2 g / h)
    plus white noise at ``noise`` of each channel's RMS, at a known timing: a speed that
    drifts linearly by ``drift`` either way over the record."""
    rng = np.random.default_rng(seed)
    f0 = rpm / 120.0
    D = seconds + 0.37 / f0                    # not whole cycles
    t = np.arange(int(D * FS)) / FS
    cyc = f0 * (t + drift * (t ** 2 / D - t)) + 0.3
    chans = []
    for k in range(3):
        x = np.zeros(t.size)
        for h in range(1, 81, 3 + k):
            x += (0.2 / h) * np.sin(2 * np.pi * h * cyc + rng.uniform(0, 2 * np.pi))
        x += noise * np.std(x) * rng.standard_normal(t.size)
        chans.append((9.80665 * x, "accel"))
    return t, cyc, chans


LONG_CASES = {
    # name: (rpm, seconds, drift, noise, the old fit's error is larger than [samples])
    "1000 rpm, 30 s": (1000.0, 30.0, 0.0, 0.1, 4.0),
    "1600 rpm, 60 s": (1600.0, 60.0, 0.0, 0.1, 4.0),
    "1600 rpm, 20 s, drifting 0.3 %": (1600.0, 20.0, 0.003, 0.1, 4.0),
    "2200 rpm, 20 s, drifting 0.2 %, noisy": (2200.0, 20.0, 0.002, 0.3, 1.5),
}


def _tracked(rpm: float, seconds: float, drift: float, noise: float):
    """The record's ISO-band velocity, as order tracking gets it from ``analyse_record``,
    tracked with and without the band's lower edge; and a function giving the largest
    error of a tracking's cycle starts [analysis samples] against the truth."""
    from enginehealth.measurement import processing
    S = processing.analysis_samples_per_cycle(rpm)
    t, cyc, chans = _accelerometers(rpm, seconds, drift, noise, seed=2)
    fs_w = processing.TRACKING_OVERSAMPLING * S * rpm / 120.0
    signals = processing.band_velocities(chans, FS, rpm, np.arange(0.0, t.size - 1.0,
                                                                    FS / fs_w))
    a, _, _, d = processing.taper_band_hz(rpm)

    def error(found: tracking.Tracking) -> float:
        c = np.interp(found.starts_s, t, cyc)
        e = c - np.arange(c.size)
        return float(np.max(np.abs(e - np.median(e)))) * S

    new = tracking.track_cycles(signals, fs_w, rpm, S, 3, band_top_hz=d, band_low_hz=a)
    old = tracking.track_cycles(signals, fs_w, rpm, S, 3, band_top_hz=d)
    return new, old, error, a


@pytest.mark.parametrize("name", list(LONG_CASES))
def test_a_long_record_is_timed_without_its_ends(name):
    """The band-limited velocity of a record that is not whole cycles is off where the
    circular transform wraps it around: by 5 % of its RMS in the first cycle, 1 % in the
    second (measured at 1600 rpm). Tracked with them, the lag spline followed the first
    cycles and the first start, the anchor, carried their error into the record: 6-45
    analysis samples here (measured; 1.9 for the noisy record). A long record is now
    tracked from two periods of the band's lowest frequency (0.4 s) after its start to as
    long before its end: every start must be within 1.5 samples of the truth (measured
    0.4-1.1; one sample is 0.94 degrees at 1600 rpm), and the old fit must miss by more
    than the last column (so the test can fail)."""
    rpm, seconds, drift, noise, old_min = LONG_CASES[name]
    new, old, error, band_low_hz = _tracked(rpm, seconds, drift, noise)
    edge = tracking.EDGE_PERIODS / band_low_hz
    assert new.starts_s[0] >= edge
    assert new.starts_s.size - 1 >= int((seconds - 2 * edge) * rpm / 120.0)
    assert error(new) < 1.5
    assert error(old) > old_min


def test_a_short_record_is_tracked_whole():
    """Fewer than ``EDGE_MIN_CYCLES`` cycles (50 here): every cycle is kept for the
    statistics and the tracking is the one without the edges, bit for bit."""
    new, old, _, _ = _tracked(1600.0, 3.75, 0.01, 0.3)
    assert np.array_equal(new.starts_s, old.starts_s)
    assert new.starts_s[0] == 0.0


def test_a_long_drifting_record_is_timed_block_by_block(monkeypatch):
    """100 s at 1600 rpm (1333 cycles) drifting 0.2 % either way: at the constant mean
    speed the middle of the record is 0.67 cycle off, far beyond the per-cycle search
    (an eighth of a cycle), and the per-cycle fit alone lost the timing there (measured
    on 150 s: starts 811 samples off, cycles "at" 1312-1971 rpm). The block averages'
    drift is taken out first: every start within 1.5 samples of the truth (measured
    0.5), and without it (BLOCK_MIN_BLOCKS out of reach) the fit misses by more than 10
    (measured 814)."""
    new, _, error, _ = _tracked(1600.0, 100.0, 0.002, 0.1)
    assert error(new) < 1.5
    monkeypatch.setattr(tracking, "BLOCK_MIN_BLOCKS", 10 ** 9)
    without, _, error, _ = _tracked(1600.0, 100.0, 0.002, 0.1)
    assert without is None or error(without) > 10.0
