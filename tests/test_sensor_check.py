"""Sensor checks: every failure case is caught, healthy and faulty-engine channels pass."""

from __future__ import annotations

import numpy as np
import pytest

from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.sensor_check import (
    check_channel,
    check_clipped,
    check_dead,
    check_disconnected,
    check_flat,
    check_low,
    check_mains,
    quantisation_step,
)

RPM, S, N = 1600.0, 240, 20
FS = S * RPM / 120.0  # 3200 Hz: constant speed, one grid sample per time sample
FULL = 50.0  # mm/s at int16 full scale (a declared channel-map full scale)
STEP = FULL / 32767.0


def engine(n_cycles: int = N, gain: float = 1.0, seed: int = 0) -> np.ndarray:
    """Engine-like velocity [mm/s, RMS about 1.2]: orders 0.5..12 plus a firing burst each
    cycle, 3 % per-cycle amplitude scatter and 10 % noise."""
    rng = np.random.default_rng(seed)
    u = np.arange(S) / S
    cyc = sum(a * np.sin(2 * np.pi * o * u + o) for o, a in
              ((1, 0.4), (2, 0.8), (4, 0.9), (7, 0.4), (24, 0.3)))
    d = np.mod(u - 8 / 720 + 0.5, 1.0) - 0.5
    cyc = cyc + 1.5 * np.exp(-((d / 0.015) ** 2)) * np.cos(2 * np.pi * d / 0.03)
    amp = 1.0 + 0.03 * rng.standard_normal((n_cycles, 1))
    x = gain * amp * cyc + 0.1 * rng.standard_normal((n_cycles, S))
    return x.ravel()


def codes(v: np.ndarray) -> np.ndarray:
    """Velocity as int16 codes of the full scale FULL, expressed in mm/s."""
    return np.clip(np.round(v / STEP), -32768, 32767) * STEP


BASE_MM_S = float(np.sqrt(np.mean(engine(seed=99) ** 2)))


def all_checks(v: np.ndarray, raw: np.ndarray | None = None) -> str:
    return check_channel(codes(v) if raw is None else raw, what="piston", full_scale=FULL,
                         step=STEP, fs_hz=FS, rpm=RPM, velocity_grid=v, samples_per_cycle=S,
                         baseline_mm_s=BASE_MM_S)


@pytest.mark.parametrize("gain", [1.0, 2.0])
def test_a_healthy_and_a_faulty_engine_channel_pass_every_check(gain):
    assert all_checks(engine(gain=gain, seed=1)) == "ok"


def test_dead_and_flat_channels():
    assert "dead" in check_dead(np.zeros(1000))
    assert check_dead(engine()) is None
    assert "constant at 3.2" in check_flat(np.full(1000, 3.2))
    # toggling by less than a step of a 16-bit ADC
    toggle = np.round(np.random.default_rng(0).uniform(-0.2, 0.2, 5000)) * STEP
    assert "flat" in check_flat(toggle, STEP)
    assert check_flat(codes(engine()), STEP) is None
    assert all_checks(np.zeros(N * S)).startswith("piston: dead")
    r = all_checks(np.full(N * S, 0.7))
    assert "flat" in r and "clipped" not in r  # a flat channel is not called clipped


def test_clipping_is_judged_against_full_scale_not_the_records_own_maximum():
    # int16 channel using 1 % of its range, with flat tops at its own maximum
    quiet = np.clip(0.01 * 32767 * np.sin(2 * np.pi * np.arange(20_000) / 64) * 1.3,
                    -327, 327)
    assert check_clipped(quiet, 32767.0, 1.0) is None
    loud = np.clip(1.3 * 32767 * np.sin(2 * np.pi * np.arange(20_000) / 64), -32768, 32767)
    assert "clipped" in check_clipped(np.round(loud), 32767.0, 1.0)


def test_an_8_bit_sine_touching_full_scale_once_is_not_clipped_but_a_run_of_5_is():
    k = np.arange(64 * 50)
    touch = np.round(127 * np.cos(2 * np.pi * k / 64))  # one sample per peak at 127
    assert int(np.max(np.diff(np.flatnonzero(touch == 127)))) == 64
    assert check_clipped(touch, 127.0, 1.0) is None
    over = np.clip(np.round(127 * 1.3 * np.cos(2 * np.pi * k / 64)), -128, 127)
    assert "clipped" in check_clipped(over, 127.0, 1.0)  # driven 30 % beyond the range
    runs5 = touch.copy()
    runs5[100:105] = 127
    assert "5 consecutive samples" in check_clipped(runs5, 127.0, 1.0)
    runs4 = touch.copy()
    runs4[100:104] = 127
    assert check_clipped(runs4, 127.0, 1.0) is None


def test_a_channel_at_5_percent_of_its_level_is_implausibly_low():
    v = engine(gain=0.05, seed=2)
    r = all_checks(v)
    assert "implausibly low" in r and "0.11x the baseline" in r
    assert check_low(0.25 * BASE_MM_S, BASE_MM_S) is None
    assert check_low(0.15 * BASE_MM_S, BASE_MM_S) is not None


def test_a_disconnected_input_is_noise_without_engine_orders():
    rng = np.random.default_rng(3)
    hiss = 0.3 * BASE_MM_S * rng.standard_normal(N * S)
    r = check_disconnected(hiss, S, BASE_MM_S, "piston")
    assert r is not None and "disconnected" in r
    assert check_disconnected(engine(seed=4), S, BASE_MM_S) is None
    # loud broadband noise (a rough running engine) is not "disconnected": level is high
    assert check_disconnected(3 * BASE_MM_S * rng.standard_normal(N * S), S, BASE_MM_S) is None


def test_mains_pickup_is_detected_and_engine_orders_are_not_mistaken_for_it():
    t = np.arange(N * S) / FS
    hum = 2.0 * np.sin(2 * np.pi * 50.0 * t) + 0.7 * np.sin(2 * np.pi * 150.0 * t)
    r = check_mains(engine(gain=0.3) + hum, FS, RPM, "piston")
    assert r is not None and "50 Hz" in r
    assert check_mains(engine(), FS, RPM) is None
    # at 1500 rpm 50 Hz is engine order 4: an engine tone there is not called mains
    fs = S * 1500.0 / 120.0
    t = np.arange(N * S) / fs
    assert check_mains(np.sin(2 * np.pi * 50.0 * t), fs, 1500.0) is None
    assert "60 Hz" in check_mains(np.sin(2 * np.pi * 60.0 * t), fs, 1500.0)


def test_quantisation_step():
    assert quantisation_step(np.zeros(3), 32767.0, 16) == pytest.approx(32767 / 32768)
    assert quantisation_step(np.array([0.0, 0.5, 1.5, 0.5])) == 0.5
    assert quantisation_step(np.ones(4)) == 0.0


def test_bad_input_is_refused():
    with pytest.raises(InputError, match="not finite"):
        check_dead(np.array([0.0, np.nan]))
    with pytest.raises(InputError, match="full_scale"):
        check_clipped(np.arange(10.0), 0.0)
    with pytest.raises(InputError, match="baseline_mm_s"):
        check_low(1.0, 0.0)
    with pytest.raises(InputError, match="1-D"):
        check_flat(np.zeros((3, 3)))


@pytest.mark.parametrize("fs", [25_600.0, 51_200.0, 12_800.0])
def test_the_decimated_mains_share_is_the_full_rate_one_and_the_known_one(fs):
    """mains_share on the decimated channel (issue 14) against the full-rate Welch
    spectrum and against the known content: hum at 50 and 250 Hz carrying 60 % of the
    power, an engine order (40 x 13.33 Hz) 40 %, a strong tone at 4040 Hz (5120 - 1080:
    after decimating 25.6 kHz by 5 it would alias onto the 60 Hz line at 1080 Hz unless
    the filter removes it) and broadband noise. The two paths differ by the decimation
    filter's ripple (< 1e-4 of the power); the share is the known one to the noise's
    and the Hann window's leakage (1e-2)."""
    from enginehealth.inference.diagnosis.sensor_check import mains_share

    t = np.arange(int(21.7 * fs)) / fs
    rng = np.random.default_rng(5)
    hum = np.sqrt(2 * 0.45) * np.sin(2 * np.pi * 50 * t) + np.sqrt(2 * 0.15) * np.sin(
        2 * np.pi * 250 * t + 1.0)
    order = np.sqrt(2 * 0.4) * np.sin(2 * np.pi * 40 * RPM / 120 * t)
    alias = 0.3 * np.sin(2 * np.pi * 4040 * t)
    x = hum + order + alias + 0.03 * rng.standard_normal(t.size)
    full = mains_share(x, fs, RPM, decimate=False)
    fast = mains_share(x, fs, RPM)
    assert fast[1] == full[1] == 50.0
    assert fast[0] == pytest.approx(full[0], rel=1e-4)
    known = 0.6 / (1.0 + 0.3 ** 2 / 2 + 0.03 ** 2)
    assert fast[0] == pytest.approx(known, rel=1e-2)
    assert "mains pickup" in check_mains(x, fs, RPM)
