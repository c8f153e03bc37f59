"""Processing measured records against analytic truth.

Test signals are tones on harmonics of the cycle frequency (``rpm / 120``), so that a
record of whole cycles holds whole periods and the FFT band limit is exact; the only
approximation left is the cubic interpolation onto the crank-angle grid (below 3e-4 of
the amplitude at 20 samples per period), hence the tolerances of 1e-3.
"""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from enginehealth.errors import InputError
from enginehealth.measurement.processing import (
    ANALYSIS_MIN_FS_HZ,
    analyse_record,
    analysis_samples_per_cycle,
    band_velocity,
    measure_speed,
    resample_periodic,
    taper_gain,
)
from enginehealth.measurement.records import Channel, ColumnSpec, Record, read_csv_record
from enginehealth.signals.band import iso_band_gain
from enginehealth.signals.metrics import sector_rms, velocity_rms

FS = 25_600.0
RPM = 1500.0            # cycle frequency 12.5 Hz
CYCLE_S = 120.0 / RPM


def vib(component: str, quantity: str, unit: str, values: np.ndarray) -> Channel:
    return Channel(ColumnSpec(f"{component}_{quantity}_{unit}", "vibration", component,
                              quantity, unit), values)


def record(*channels: Channel, fs: float = FS) -> Record:
    return Record("synthetic.csv", fs, 0.0, tuple(channels))


def times(n_cycles: int = 12, rpm: float = RPM, fs: float = FS) -> np.ndarray:
    return np.arange(int(round(n_cycles * 120.0 / rpm * fs))) / fs


def iso_vrms(a) -> float:
    """What assess_results measures: ISO-band RMS of the analysed velocity [mm/s]."""
    return float(np.mean([velocity_rms(v, a.fs_hz, a.rpm) for v in a.velocity_mm_s.values()]))


def test_grid_density():
    for rpm in (300.0, 1000.0, 1600.0, 2200.0, 2600.0):
        S = analysis_samples_per_cycle(rpm)
        assert S % 16 == 0 and S * rpm / 120.0 >= ANALYSIS_MIN_FS_HZ
        assert (S - 16) * rpm / 120.0 < ANALYSIS_MIN_FS_HZ


def test_in_band_velocity_tones_give_amplitude_over_sqrt2():
    t = times()
    A1, A2 = 3.0, 1.5
    v = A1 * np.sin(2 * np.pi * 100.0 * t) + A2 * np.cos(2 * np.pi * 737.5 * t + 0.3)
    a = analyse_record(record(vib("piston", "velocity", "mm_s", v)), rpm=RPM)
    assert a.n_cycles == 12 and a.samples_per_cycle == analysis_samples_per_cycle(RPM)
    # through the vibration meter's band filter (ISO 2954, signals.band.iso_band_gain)
    g1, g2 = iso_band_gain(np.array([100.0, 737.5]), RPM)
    assert iso_vrms(a) == pytest.approx(np.hypot(A1 * g1, A2 * g2) / np.sqrt(2), rel=1e-3)


def test_acceleration_sine_integrates_to_amplitude_over_omega():
    t = times()
    A, f = 20.0, 250.0                        # m/s^2, Hz
    w = 2 * np.pi * f
    a = analyse_record(record(vib("crankshaft", "accel", "m_s2", A * np.sin(w * t))), rpm=RPM)
    v = a.velocity_mm_s["crankshaft"]
    tg = np.arange(v.size) / a.fs_hz
    truth = -1000.0 * A / w * np.cos(w * tg)  # integral of A sin(wt), zero mean [mm/s]
    assert np.max(np.abs(v - truth)) < 1e-3 * 1000.0 * A / w
    assert iso_vrms(a) == pytest.approx(1000.0 * A / w / np.sqrt(2), rel=1e-3)


def test_out_of_band_tones_are_read_as_the_instrument_reads_them():
    """Outside 10-1000 Hz a tone is attenuated by the meter's roll-off (ISO 2954's
    third-order filters), not cut: the measured path applies the same gain as the
    simulated one; far outside (3.125 Hz, 6.25 kHz) little is left."""
    t = times()
    inband = 2.0 * np.sin(2 * np.pi * 500.0 * t)
    low = 5.0 * np.sin(2 * np.pi * 6.25 * t)      # below 10 Hz
    high = 5.0 * np.sin(2 * np.pi * 1500.0 * t)   # above 1000 Hz
    a = analyse_record(record(vib("piston", "velocity", "mm_s", inband + low + high)), rpm=RPM)
    f = np.array([500.0, 6.25, 1500.0])
    g = iso_band_gain(f, RPM) * taper_gain(f, RPM)  # below 10 Hz the taper cuts too
    expected = np.sqrt((2.0 * g[0]) ** 2 + (5.0 * g[1]) ** 2 + (5.0 * g[2]) ** 2) / np.sqrt(2)
    assert iso_vrms(a) == pytest.approx(expected, rel=1e-3)
    far = 5.0 * np.sin(2 * np.pi * 3.125 * t) + 5.0 * np.sin(2 * np.pi * 6250.0 * t)
    only_far = analyse_record(record(vib("piston", "velocity", "mm_s", far)), rpm=RPM)
    # 3.125 Hz lies below the integration taper, 6.25 kHz beyond it (the instrument's
    # gains there: 5 % and 0.8 %)
    assert iso_band_gain(np.array([3.125, 6250.0]), RPM).max() < 0.07
    assert iso_vrms(only_far) < 1e-3


def test_slow_engines_keep_2_hz_and_up():
    rpm = 500.0                                   # below 600 rpm: band 2-1000 Hz
    t = times(12, rpm)
    tone = 2.0 * np.sin(2 * np.pi * 6.25 * t)     # 1.5 x the cycle frequency 4.17 Hz
    a = analyse_record(record(vib("piston", "velocity", "mm_s", tone)), rpm=rpm)
    assert iso_vrms(a) == pytest.approx(2.0 / np.sqrt(2), rel=1e-3)


def test_g_and_m_s2_columns_agree(tmp_path: Path):
    t = times()
    acc = 30.0 * np.sin(2 * np.pi * 150.0 * t) + 4.0 * np.sin(2 * np.pi * 912.5 * t)
    pd.DataFrame({"time_s": t, "piston_accel_m_s2": acc}).to_csv(
        tmp_path / "si.csv", index=False, float_format="%.12g")
    pd.DataFrame({"time_s": t, "piston_accel_g": acc / 9.80665}).to_csv(
        tmp_path / "g.csv", index=False, float_format="%.12g")
    a_si = analyse_record(read_csv_record(tmp_path / "si.csv"), rpm=RPM)
    a_g = analyse_record(read_csv_record(tmp_path / "g.csv"), rpm=RPM)
    assert a_g.velocity_mm_s["piston"] == pytest.approx(a_si.velocity_mm_s["piston"],
                                                        rel=1e-9, abs=1e-9)
    expected = 1000.0 * np.hypot(30.0 / (2 * np.pi * 150.0), 4.0 / (2 * np.pi * 912.5))
    assert iso_vrms(a_g) == pytest.approx(expected / np.sqrt(2), rel=1e-3)


# ---------------------------------------------------------------------------------------
# speed and crank angle
# ---------------------------------------------------------------------------------------

def crank_record(cycle_rpm: list[float], t_first_tdc: float, burst_deg: tuple[float, float],
                 fs: float = FS, pulse: str = "tdc_pulse") -> tuple[Record, np.ndarray]:
    """A record whose speed changes cycle by cycle, with a burst at fixed crank angles.

    Returns the record and the crank angle [deg, unwrapped] of each sample.
    """
    edges = np.concatenate(([t_first_tdc], t_first_tdc + np.cumsum(120.0 / np.array(cycle_rpm))))
    n = int((edges[-1] + 0.02) * fs)
    t = np.arange(n) / fs
    # crank angle: linear within each cycle between firing-TDC instants
    theta = np.interp(t, edges, 720.0 * np.arange(edges.size),
                      left=np.nan, right=np.nan)
    theta = np.where(np.isnan(theta),
                     np.where(t < edges[0], (t - edges[0]) * cycle_rpm[0] * 6.0,
                              720.0 * (edges.size - 1) + (t - edges[-1]) * cycle_rpm[-1] * 6.0),
                     theta)
    phase = np.mod(theta, 720.0)
    base = 0.5 * np.sin(2 * np.pi * 200.0 * t)
    lo, hi = burst_deg
    inside = (phase >= lo) & (phase < hi)
    window = np.where(inside, np.sin(np.pi * (phase - lo) / (hi - lo)) ** 2, 0.0)
    burst = 6.0 * window * np.sin(2 * np.pi * 600.0 * t)
    per = 720.0 if pulse == "tdc_pulse" else 360.0
    pulse_sig = (np.mod(theta, per) < 10.0).astype(float)
    chans = (vib("piston", "velocity", "mm_s", base + burst),
             Channel(ColumnSpec(pulse, "pulse", pulses_per_cycle=1 if per == 720 else 2),
                     pulse_sig))
    return Record("pulsed.csv", fs, 0.0, chans), theta


def test_speed_from_tdc_and_rev_pulses():
    speeds = [1580.0] * 12
    for pulse in ("tdc_pulse", "rev_pulse"):
        rec, _ = crank_record(speeds, 0.0213, (100.0, 120.0), pulse=pulse)
        sp = measure_speed(rec)
        assert sp.source == pulse and sp.rpm == pytest.approx(1580.0, abs=0.05)
        assert sp.edges_s[0] == pytest.approx(0.0213, abs=1.0 / FS)


def test_sector_confined_burst_lands_in_its_sector_with_tdc_pulse():
    # speed alternates 1450 / 1550 rpm cycle by cycle; the record starts mid-cycle
    speeds = [1450.0, 1550.0] * 6
    rec, _ = crank_record(speeds, 0.0371, (190.0, 220.0))   # inside sector 180-225 deg
    a = analyse_record(rec)
    assert a.n_cycles == 12 and a.speed.source == "tdc_pulse"
    assert a.crank_deg[0] == 0.0
    from enginehealth.signals.metrics import band_limit
    bl = band_limit(a.velocity_mm_s["piston"], a.fs_hz, a.rpm)
    sectors = sector_rms(bl, a.crank_deg)
    assert int(np.argmax(sectors)) == 4                     # 180-225 deg
    others = np.delete(sectors, 4)
    assert sectors[4] > 5.0 * np.median(others)
    # analytic level of the sector: base tone plus the sin^2-windowed burst over 30 of 45 deg
    burst_ms = 36.0 * 0.5 * (3.0 / 8.0) * (30.0 / 45.0)     # A^2/2 * mean(sin^4) * coverage
    assert sectors[4] == pytest.approx(np.sqrt(0.125 + burst_ms), rel=0.05)


def test_without_pulse_the_angle_is_assumed_and_noted():
    rec, _ = crank_record([1500.0] * 12, 0.0, (190.0, 220.0))
    rec = Record(rec.path, rec.fs_hz, 0.0, rec.channels[:1])     # drop the pulse
    a = analyse_record(rec, rpm=1500.0)
    assert any("crank angle is assumed" in n for n in a.notes)
    from enginehealth.signals.metrics import band_limit
    sectors = sector_rms(band_limit(a.velocity_mm_s["piston"], a.fs_hz, a.rpm), a.crank_deg)
    assert int(np.argmax(sectors)) == 4   # starts at TDC at constant speed: still right


def test_irregular_pulses_are_refused_with_row():
    rec, _ = crank_record([1500.0] * 12, 0.01, (100.0, 120.0))
    pulse = rec.channels[1].values.copy()
    edges = np.flatnonzero(np.diff(pulse) > 0) + 1
    pulse[edges[5]:edges[5] + 50] = 0.0                      # one pulse lost
    rec = Record(rec.path, FS, 0.0, (rec.channels[0], Channel(rec.channels[1].spec, pulse)))
    with pytest.raises(InputError) as err:
        measure_speed(rec)
    msg = str(err.value)
    assert "tdc_pulse" in msg and "missing or extra pulse" in msg
    assert f"row {edges[6] + 1}" in msg


def test_speed_sources_and_their_priority():
    t = times()
    v = vib("piston", "velocity", "mm_s", np.sin(2 * np.pi * 100 * t))
    rpm_col = Channel(ColumnSpec("rpm", "rpm"), np.full(t.size, 1499.96))
    assert measure_speed(record(v, rpm_col)).rpm == pytest.approx(1500.0)
    both = measure_speed(record(v, rpm_col), rpm=1510.0)
    assert both.rpm == 1510.0 and any("instead of the rpm column" in n for n in both.notes)
    with pytest.raises(InputError, match="no engine speed: give --rpm"):
        measure_speed(record(v))


def test_too_short_record_is_refused():
    t = times(9)
    rec = record(vib("piston", "velocity", "mm_s", np.sin(2 * np.pi * 100 * t)))
    with pytest.raises(InputError, match=r"holds 9\.00 complete engine cycles .* at least 10"):
        analyse_record(rec, rpm=RPM)


def test_too_low_sample_rate_is_refused():
    t = times(12, fs=1500.0)
    rec = record(vib("piston", "velocity", "mm_s", np.sin(t)), fs=1500.0)
    with pytest.raises(InputError, match="1500 Hz is too low for the ISO band"):
        analyse_record(rec, rpm=RPM)


# ---------------------------------------------------------------------------------------
# chunking, memory, resampling
# ---------------------------------------------------------------------------------------

def test_blockwise_equals_whole_record_away_from_the_ends():
    rng = np.random.default_rng(7)
    n = 1_200_000
    x = rng.standard_normal(n)                     # broadband acceleration [m/s^2]
    pos = np.arange(0, n - 1, 6.0)
    whole = band_velocity(x, "accel", FS, RPM, pos, block=1 << 22)
    blocks = band_velocity(x, "accel", FS, RPM, pos, block=1 << 18)   # 5+ blocks
    middle = (pos > 0.1 * n) & (pos < 0.9 * n)
    scale = np.sqrt(np.mean(whole ** 2))
    assert np.max(np.abs(blocks - whole)[middle]) < 1e-3 * scale
    assert np.sqrt(np.mean(blocks ** 2)) == pytest.approx(scale, rel=1e-3)


def test_blockwise_memory_stays_bounded():
    block = 1 << 18
    for n in (2_000_000, 4_000_000):
        x = np.random.default_rng(1).standard_normal(n)
        pos = np.arange(0, n - 1, 6.0)
        tracemalloc.start()
        out = band_velocity(x, "accel", FS, RPM, pos, block=block)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        # beyond its result, the work takes a few blocks (spectra, FFT buffers) whatever
        # the record's length: no copy of the record (16 and 32 MB here)
        assert peak - out.nbytes < 6 * block * 8 < x.nbytes


def test_resample_periodic_is_exact_for_band_limited_cycles():
    S_in, S_out, cycles = 2400, 320, 8
    fs_in = S_in * RPM / 120.0
    t_in = np.arange(cycles * S_in) / fs_in
    t_out = np.arange(cycles * S_out) / (S_out * RPM / 120.0)

    def sig(t):
        return 2.0 * np.sin(2 * np.pi * 87.5 * t) + 0.7 * np.cos(2 * np.pi * 962.5 * t)

    out = resample_periodic(sig(t_in) + 4.0 * np.sin(2 * np.pi * 6000 * t_in) + 3.0,
                            cycles * S_out, fs_in, RPM)
    assert out == pytest.approx(sig(t_out), abs=1e-9)


def test_a_long_grid_keeps_a_cycle_count_the_fft_is_fast_for():
    """A record of 200 complete cycles or more is judged on the largest count with no
    prime factor above 11 (7989 = 3 x 2663 made the diagnosis' whole-record transforms
    2.5x slower on a 10-minute record); shorter ones keep every cycle (the detection
    corpus); the count is never more than the complete cycles, and never 4.3 % fewer."""
    from enginehealth.measurement.processing import FAST_PRIMES, fast_cycle_count

    def smooth(m: int) -> bool:
        for q in FAST_PRIMES:
            while m % q == 0:
                m //= q
        return m == 1

    assert [fast_cycle_count(n) for n in (3, 13, 47, 199)] == [3, 13, 47, 199]
    assert fast_cycle_count(7989) == 7986 and fast_cycle_count(8000) == 8000
    for n in range(200, 3000):
        m = fast_cycle_count(n)
        assert smooth(m) and m <= n and (n - m) / n < 0.044
        assert not any(smooth(k) for k in range(m + 1, n + 1))
