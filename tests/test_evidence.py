"""The local non-synchronous rise (evidence, step 5) on signals built by hand.

Five channels carry the same engine cycle (a synchronous pulse train); one of them gets
extra non-synchronous content. High-frequency broadband noise on one channel (rough
contact) is that part's own rise; the same amount of low-frequency noise (what white
acceleration noise becomes when integrated to velocity) or the same noise on every
channel (ship background) is not.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal as ss

from enginehealth.inference.diagnosis.evidence import (
    BACKGROUND_MIN_CENTROID_HZ,
    LOCAL_LOW_MIN_RATIO,
    SECTOR_MIN_SNR,
    SensorVerdict,
    background_centroid_hz,
    background_excess,
    sector_heard,
    sensor_verdict,
    uniform_gain,
)
from enginehealth.inference.diagnosis.synchronous import synchronous_average
from enginehealth.signals.record import VibrationRecord

S, N, FS, RPM = 256, 30, 256 * 1600.0 / 120.0, 1600.0
COMPONENTS = ("piston", "crankshaft", "camshaft", "timing_gear", "valve_train")


def _engine(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cycle = np.convolve(rng.standard_normal(S), np.hanning(9), "same")
    return np.tile(cycle / np.sqrt(np.mean(cycle ** 2)), N)


def _noise(band: tuple[float, float], rms: float, seed: int) -> np.ndarray:
    sos = ss.butter(4, band, btype="bandpass", fs=FS, output="sos")
    x = ss.sosfilt(sos, np.random.default_rng(seed).standard_normal(S * N))
    return rms * x / np.sqrt(np.mean(x ** 2))


def _judge(signals: dict[str, np.ndarray]) -> dict[str, str]:
    sync = {c: synchronous_average(x, S, c) for c, x in signals.items()}
    base = {c: 1.0 for c in signals}  # healthy level: the engine cycle's RMS
    whole = {c: float(np.sqrt(np.mean(x ** 2))) for c, x in signals.items()}
    return background_excess(sync, base, whole, FS, RPM)


def test_high_frequency_noise_on_one_channel_is_that_parts_own_rise():
    signals = {c: _engine(k) for k, c in enumerate(COMPONENTS)}
    signals["piston"] = signals["piston"] + _noise((300.0, 1000.0), 1.5, 1)
    assert list(_judge(signals)) == ["piston"]


def test_low_frequency_noise_is_not():
    signals = {c: _engine(k) for k, c in enumerate(COMPONENTS)}
    signals["piston"] = signals["piston"] + _noise((10.0, 80.0), 1.5, 1)
    assert _judge(signals) == {}
    avg = synchronous_average(signals["piston"], S, "piston")
    assert background_centroid_hz(avg, FS, RPM) < BACKGROUND_MIN_CENTROID_HZ


def test_a_low_frequency_rise_on_one_channel_counts_only_when_it_is_huge():
    # below 150 Hz, where integrated sensor noise and ship background sit: x1.8 on one
    # channel is not the part (above), x6 on that channel alone is the part or its sensor
    # (LOCAL_LOW_MIN_RATIO), and x6 on every channel is background again
    signals = {c: _engine(k) for k, c in enumerate(COMPONENTS)}
    rms = math.sqrt(LOCAL_LOW_MIN_RATIO ** 2 * 1.2 ** 2 - 1.0)  # whole band 1.2 x 5 x
    signals["valve_train"] = signals["valve_train"] + _noise((10.0, 80.0), rms, 2)
    found = _judge(signals)
    assert list(found) == ["valve_train"] and "or its sensor's" in found["valve_train"]
    just_below = dict(signals)
    below = math.sqrt(0.9 ** 2 * LOCAL_LOW_MIN_RATIO ** 2 - 1.0)
    just_below["valve_train"] = _engine(4) + _noise((10.0, 80.0), below, 2)
    assert _judge(just_below) == {}
    everywhere = {c: _engine(k) + _noise((10.0, 80.0), rms, 20 + k)
                  for k, c in enumerate(COMPONENTS)}
    assert _judge(everywhere) == {}


def test_the_same_noise_on_every_channel_is_background():
    signals = {c: _engine(k) + _noise((300.0, 1000.0), 1.5, 10 + k)
               for k, c in enumerate(COMPONENTS)}
    assert _judge(signals) == {}


def test_a_sector_level_within_the_noise_of_its_average_is_not_heard():
    """White noise of RMS 1 over 10 cycles leaves about 1/sqrt(10) = 0.32 in each sector
    of the average; a burst of RMS 2 in one sector (6 noise errors) is heard, the
    noise-only sectors (at most about 1.6 noise errors after the bias correction) are not
    (evidence.SECTOR_MIN_SNR = 3)."""
    rng = np.random.default_rng(7)
    S, N = 240, 10
    x = rng.standard_normal((N, S))
    burst = np.zeros(S)
    burst[45:60] = 2.0 * np.sqrt(2.0) * np.sin(np.linspace(0.0, 6.0 * np.pi, 15))
    avg = synchronous_average((x + burst).ravel(), S)
    heard = sector_heard(avg)
    assert heard[3]                       # samples 45-60 lie in sector 3 (135-180 deg)
    assert heard.sum() <= 2               # noise alone: almost never SECTOR_MIN_SNR errors
    quiet = synchronous_average(x.ravel(), S)
    assert not sector_heard(quiet).any()


def test_a_common_gain_is_found_through_the_noise_of_a_short_average():
    """Five channels at 0.76 x their baseline's cycle, each with white noise of the
    cycle's own RMS, over 11 cycles: every sector's share then scatters by about
    1/sqrt(11 x 16) ~ 0.1 in amplitude terms, sometimes 0.2 and more in one of 80 sectors,
    which alone is no change of shape (evidence.GAIN_SHAPE_ERRORS). A real change of shape
    at the same level - one channel's cycle turned by 180 degrees, clean - is still refused,
    and a channel that rose departs from the common gain."""
    n_cycles = 11
    base = {c: synchronous_average(_engine(k)[:S], S, c) for k, c in enumerate(COMPONENTS)}
    rng = np.random.default_rng(3)
    noisy = {c: synchronous_average(0.76 * _engine(k)[:S * n_cycles]
                                    + rng.standard_normal(S * n_cycles), S, c)
             for k, c in enumerate(COMPONENTS)}
    gain, uniform, text = uniform_gain(noisy, base)
    assert uniform, text
    assert gain == pytest.approx(0.76, rel=0.05)
    turned = {c: 0.76 * _engine(k)[:S * n_cycles] for k, c in enumerate(COMPONENTS)}
    turned["camshaft"] = np.roll(turned["camshaft"], S // 4)
    gain, uniform, text = uniform_gain(
        {c: synchronous_average(x, S, c) for c, x in turned.items()}, base)
    assert not uniform and "shape changed at camshaft" in text, text
    risen = {c: 0.76 * _engine(k)[:S * n_cycles] for k, c in enumerate(COMPONENTS)}
    risen["camshaft"] = 1.5 * risen["camshaft"]
    gain, uniform, text = uniform_gain(
        {c: synchronous_average(x, S, c) for c, x in risen.items()}, base)
    assert uniform and "camshaft depart" in text, text


def _integrated_noise(seed: int, S: int, N: int, fs: float, rpm: float) -> np.ndarray:
    """White acceleration noise integrated to velocity and band-limited like a record:
    its power sits at the ISO band's 10-Hz edge, near the first cycle harmonics."""
    from enginehealth.signals.metrics import band_limit

    acc = np.random.default_rng(seed).standard_normal(S * N)
    V = np.fft.rfft(acc)
    f = np.fft.rfftfreq(acc.size, 1.0 / fs)
    V[0] = 0.0
    V[1:] /= 2j * np.pi * f[1:]
    return band_limit(np.fft.irfft(V, n=acc.size), fs, rpm)


def test_low_frequency_noise_left_in_an_average_is_not_heard():
    """Integrated sensor noise alone at 1000 rpm, 21 cycles: the noise left in the average
    sits in a few low cycle harmonics (few degrees of freedom), so 3 noise errors are
    often passed (evidence.SECTOR_MIN_SNR alone: 13 of 200 seeds); read from the record's
    own spectrum between the harmonics (evidence.sector_noise_power) it is rarely
    heard (2 of 200)."""
    S, N, rpm = 1232, 21, 1000.0
    fs = S * rpm / 120.0
    snr_only = both = 0
    for seed in range(60):
        avg = synchronous_average(_integrated_noise(seed, S, N, fs, rpm), S)
        noise = avg.sector_background_rms / np.sqrt(avg.n_cycles)
        snr_only += bool((avg.sector_sync_rms > SECTOR_MIN_SNR * noise).any())
        both += bool(sector_heard(avg).any())
    assert snr_only >= 2          # the weakness: measured 13 of 200
    assert both <= 1 and both < snr_only


def test_an_engine_sector_above_low_frequency_noise_is_still_heard():
    """The same noise plus a burst of 3x its RMS in one sector of every cycle."""
    S, N, rpm = 1232, 21, 1000.0
    fs = S * rpm / 120.0
    x = _integrated_noise(1, S, N, fs, rpm).reshape(N, S)
    w = S // 16
    burst = np.zeros(S)
    burst[5 * w:6 * w] = 3.0 * np.std(x) * np.sqrt(2.0) * np.sin(
        np.linspace(0.0, 8.0 * np.pi, w))
    heard = sector_heard(synchronous_average((x + burst).ravel(), S))
    assert heard[5]


def _record_of(v: np.ndarray) -> VibrationRecord:
    s, rpm = 240, 1600.0
    return VibrationRecord("r", rpm, s * rpm / 120.0, (np.arange(v.size) % s) * 3.0,
                           {"piston": v}, provenance={"source": "measurement"})


def test_a_quiet_channel_is_low_only_and_a_silent_one_is_not():
    # a sound sensor on a part a fault has quietened reads "implausibly low" and nothing
    # else: the diagnosis may then say what a fitted fault predicts there; a channel with
    # no engine-order content (disconnected) must never be read that way
    s = 240
    u = np.arange(20 * s) / s
    engine = np.sin(2 * np.pi * 3.0 * u) + 0.5 * np.sin(2 * np.pi * 7.0 * u + 1.0)
    base = float(np.sqrt(np.mean(engine ** 2)))
    quiet = sensor_verdict(_record_of(0.05 * engine), "piston", 0.05 * engine, base)
    assert quiet.low_level_only and "implausibly low" in quiet.text
    ok = sensor_verdict(_record_of(engine), "piston", engine, base)
    assert ok == SensorVerdict("ok")
    silent = np.random.default_rng(3).standard_normal(u.size) * 1e-3 * base
    cut = sensor_verdict(_record_of(silent), "piston", silent, base)
    assert cut.text != "ok" and not cut.low_level_only
    flagged = _record_of(engine)
    flagged = VibrationRecord(flagged.name, flagged.rpm, flagged.fs_hz, flagged.crank_deg,
                              flagged.velocity_mm_s, provenance={
                                  "source": "measurement",
                                  "sensor_checks": {"piston": "r: clipped (...)"}})
    assert sensor_verdict(flagged, "piston", engine, base) == SensorVerdict("r: clipped (...)")
