"""Signal metrics against analytic truth (tones on the FFT grid, exact-cycle records)."""

import numpy as np
import pytest

from enginehealth.errors import InputError
from enginehealth.signals.band import iso_band_gain
from enginehealth.signals.metrics import (
    band_limit,
    crest_factor,
    dominant_order,
    iso_band_hz,
    kurtosis,
    order_spectrum,
    peak,
    running_rms,
    sector_edges_deg,
    sector_rms,
    signal_metrics,
    velocity_rms,
)

FS = 20_000.0


def tone(freq_hz, amp, n, fs=FS, phase=0.0):
    t = np.arange(n) / fs
    return amp * np.sin(2 * np.pi * freq_hz * t + phase)


def engine_record(rpm, n_cycles, fs):
    """Time and crank angle [deg, 0..720) of whole four-stroke cycles."""
    n = int(round(n_cycles * 120.0 / rpm * fs))
    t = np.arange(n) / fs
    crank = np.mod(t * rpm / 60.0 * 360.0, 720.0)
    return t, crank


# --- ISO band -------------------------------------------------------------------------

@pytest.mark.parametrize(("rpm", "band"), [(2200, (10.0, 1000.0)), (600, (10.0, 1000.0)),
                                           (599.9, (2.0, 1000.0)), (300, (2.0, 1000.0))])
def test_iso_band(rpm, band):
    assert iso_band_hz(rpm) == band


def gain(f, rpm=1600):
    return float(iso_band_gain(np.array([f]), rpm)[0])


def test_rms_of_a_sine_is_amplitude_times_the_band_gain_over_sqrt2():
    """On-grid tones come out scaled by exactly |H(f)| (zero phase, no leakage)."""
    for f in (10.0, 100.0, 437.0, 1000.0):
        x = tone(f, 3.0, 20_000, phase=0.3)  # 1 s: every integer frequency is on the grid
        assert velocity_rms(x, FS, 1600) == pytest.approx(3.0 * gain(f) / np.sqrt(2), rel=1e-12)
    # in the flat part of the band the instrument reads the tone within 0.2 %
    x = tone(100.0, 3.0, 20_000)
    assert velocity_rms(x, FS, 1600) == pytest.approx(3.0 / np.sqrt(2), rel=2e-3)


@pytest.mark.parametrize("f_out", [3.0, 3000.0, 6000.0])
def test_out_of_band_tone_is_attenuated_as_a_third_order_filter(f_out):
    """Beyond a cut-off a third-order filter falls 18 dB per octave: below 10 % of the
    tone at 3 Hz and 3 kHz; an in-band tone beside it is kept."""
    x = tone(f_out, 5.0, 20_000)
    assert velocity_rms(x, FS, 1600) < 0.1 * 5.0 / np.sqrt(2)
    both = x + tone(50.0, 1.0, 20_000)
    expected = np.hypot(5.0 * gain(f_out), gain(50.0)) / np.sqrt(2)
    assert velocity_rms(both, FS, 1600) == pytest.approx(expected, rel=1e-9)


def test_low_speed_band_starts_at_2_hz():
    """Below 600 rpm the lower cut-off is 2 Hz / 1.2589 = 1.59 Hz: a 3 Hz tone passes
    within 1.2 %; above 600 rpm (cut-off 7.94 Hz) it is cut to about 5 %."""
    x = tone(3.0, 2.0, 20_000)
    assert velocity_rms(x, FS, 500) == pytest.approx(2.0 / np.sqrt(2), rel=1.2e-2)
    assert velocity_rms(x, FS, 700) < 0.06 * 2.0 / np.sqrt(2)


def test_dc_offset_is_removed():
    x = 4.0 + tone(120.0, 1.0, 20_000)
    assert velocity_rms(x, FS, 1600) == pytest.approx(gain(120.0) / np.sqrt(2), rel=1e-12)


def test_multitone_parseval():
    # mean square of the band-limited record = sum of (A_i |H(f_i)|)^2 / 2
    amps = {5.0: 1.0, 25.0: 0.5, 310.0: 2.0, 999.0: 0.25, 2500.0: 3.0}
    x = sum(tone(f, a, 20_000, phase=f / 100) for f, a in amps.items())
    expected = sum((a * gain(f)) ** 2 / 2 for f, a in amps.items())
    assert velocity_rms(x, FS, 1600) ** 2 == pytest.approx(expected, rel=1e-12)


def test_band_limit_is_zero_phase():
    t = np.arange(20_000) / FS
    x = np.cos(2 * np.pi * 77.0 * t)
    np.testing.assert_allclose(band_limit(x, FS, 1600), gain(77.0) * x, atol=1e-12)


# --- sectors and running RMS ----------------------------------------------------------

def test_sector_edges():
    np.testing.assert_allclose(sector_edges_deg(), np.arange(17) * 45.0)
    np.testing.assert_allclose(sector_edges_deg(4, 360.0), [0, 90, 180, 270, 360])


def test_sector_rms_of_signal_confined_to_one_sector():
    crank = np.arange(2 * 7200) * 0.1  # two cycles, 0.1 deg steps: 450 samples per sector
    x = np.where((crank % 720 >= 90) & (crank % 720 < 135),
                 2.0 * np.sin(2 * np.pi * 3 * (crank - 90) / 45.0), 0.0)
    s = sector_rms(x, crank)
    assert s.shape == (16,)
    inside = (crank % 720 >= 90) & (crank % 720 < 135)
    assert s[2] == pytest.approx(np.sqrt(np.mean(x[inside] ** 2)), rel=1e-12)
    assert s[2] == pytest.approx(2.0 / np.sqrt(2), rel=1e-9)  # three whole periods
    assert np.all(np.delete(s, 2) == 0.0)


def test_sector_boundaries_wrap_and_empty_sectors():
    # an angle on an edge belongs to the sector starting there; angles wrap modulo 720
    s = sector_rms([1.0, 2.0, 3.0, 4.0], [45.0, 44.999, 720.0 + 46.0, -1.0])
    assert s[1] == pytest.approx(np.sqrt((1 + 9) / 2))
    assert s[0] == pytest.approx(2.0)
    assert s[15] == pytest.approx(4.0)
    assert np.isnan(s[5])


def test_running_rms():
    fs, f = 10_000.0, 50.0
    x = tone(f, 3.0, 10_000, fs=fs)
    r = running_rms(x, fs, 1 / f)  # one period
    assert r.shape == x.shape
    np.testing.assert_allclose(r[200:-200], 3.0 / np.sqrt(2), rtol=1e-9)
    # the window shrinks at the ends: first sample averages samples 0 .. w//2
    assert r[0] == pytest.approx(np.sqrt(np.mean(x[:101] ** 2)), rel=1e-9)
    np.testing.assert_allclose(running_rms(np.full(50, -2.0), fs, 0.001), 2.0)
    # every step-th value is the full trace's value there, bit for bit, both edge modes
    for periodic in (False, True):
        full = running_rms(x, fs, 1 / f, periodic=periodic)
        assert np.array_equal(running_rms(x, fs, 1 / f, periodic=periodic, step=7), full[::7])
    with pytest.raises(InputError, match="step"):
        running_rms(x, fs, 1 / f, step=0)


# --- shape statistics -----------------------------------------------------------------

def test_peak_crest_kurtosis_of_sine_and_square():
    x = tone(50.0, 2.0, 20_000)  # 400 samples per period: the crest is sampled
    assert peak(x) == pytest.approx(2.0, rel=1e-12)
    assert crest_factor(x) == pytest.approx(np.sqrt(2), rel=1e-9)
    assert kurtosis(x) == pytest.approx(1.5, rel=1e-9)  # E[sin^4] / E[sin^2]^2 = 3/8 / 1/4
    sq = np.sign(np.sin(2 * np.pi * (np.arange(1000) + 0.5) / 100))
    assert crest_factor(sq) == pytest.approx(1.0)
    assert kurtosis(sq) == pytest.approx(1.0)


def test_kurtosis_of_gaussian_noise_is_three():
    x = np.random.default_rng(3).normal(size=400_000)
    assert kurtosis(x) == pytest.approx(3.0, abs=0.05)


def test_zero_record_has_undefined_ratios():
    assert np.isnan(crest_factor(np.zeros(10)))
    assert np.isnan(kurtosis(np.zeros(10)))


# --- orders ---------------------------------------------------------------------------

def test_order_spectrum_puts_firing_frequency_at_order_half():
    rpm, fs = 1600.0, 16_000.0
    t, _ = engine_record(rpm, 10, fs)
    x = 2.0 * np.sin(2 * np.pi * rpm / 120 * t) + 0.7 * np.cos(2 * np.pi * 1.5 * rpm / 60 * t)
    orders, amp = order_spectrum(x, fs, rpm)
    k = np.argmax(amp)
    assert orders[k] == pytest.approx(0.5)
    assert amp[k] == pytest.approx(2.0, rel=1e-9)
    k15 = np.argmin(np.abs(orders - 1.5))
    assert orders[k15] == pytest.approx(1.5) and amp[k15] == pytest.approx(0.7, rel=1e-9)
    assert dominant_order(x, fs, rpm) == pytest.approx(0.5)


def test_dominant_order_ignores_dc_and_sees_harmonics():
    rpm, fs = 2200.0, 22_000.0
    t, _ = engine_record(rpm, 8, fs)
    x = 10.0 + 0.5 * np.sin(2 * np.pi * rpm / 120 * t) + 1.2 * np.sin(2 * np.pi * rpm / 60 * t)
    assert dominant_order(x, fs, rpm) == pytest.approx(1.0)
    orders, amp = order_spectrum(x, fs, rpm)
    assert amp[0] == pytest.approx(10.0, rel=1e-9)  # DC shown, not doubled


# --- all metrics ----------------------------------------------------------------------

def test_signal_metrics_of_a_firing_order_tone():
    rpm, fs = 2200.0, 26_400.0  # exactly 0.5 deg per sample: 90 samples in every sector
    n = 8 * 1440
    t = np.arange(n) / fs
    crank = np.mod(np.arange(n) * 0.5, 720.0)
    x = 3.0 * np.sin(2 * np.pi * rpm / 120 * t) + 0.2  # order 0.5 = 18.3 Hz, in band
    m = signal_metrics(x, crank, fs, rpm)
    g = gain(rpm / 120, rpm)  # 0.9985: the instrument's response at 18.3 Hz
    assert m.vrms_mm_s == pytest.approx(3.0 * g / np.sqrt(2), rel=1e-9)
    assert m.peak_mm_s == pytest.approx(3.0 * g, rel=1e-3)
    assert m.crest_factor == pytest.approx(np.sqrt(2), rel=1e-3)
    assert m.kurtosis == pytest.approx(1.5, rel=1e-6)
    assert m.dominant_order == pytest.approx(0.5)
    assert m.sector_rms_mm_s.shape == (16,)
    # equal sectors: the mean of the sector mean squares is the overall mean square
    assert np.mean(m.sector_rms_mm_s**2) == pytest.approx(m.vrms_mm_s**2, rel=1e-6)
    d = m.to_dict()
    assert d["vrms_mm_s"] == m.vrms_mm_s and "sector_15_rms_mm_s" in d


def test_firing_order_below_band_is_filtered_but_still_dominant():
    """Order 0.5 at 1000 rpm is 8.3 Hz, below the 10 Hz band limit: the instrument passes
    it with its roll-off (0.76 of it, between the 7.94 Hz cut-off's 0.71 and 10 Hz's
    0.89), and the unfiltered order spectrum still finds it."""
    rpm, fs = 1000.0, 10_000.0  # order 0.5 = 8.3 Hz < 10 Hz
    t, crank = engine_record(rpm, 6, fs)
    x = np.sin(2 * np.pi * rpm / 120 * t)
    m = signal_metrics(x, crank, fs, rpm)
    assert m.vrms_mm_s == pytest.approx(gain(rpm / 120, rpm) / np.sqrt(2), rel=1e-9)
    assert 0.71 < gain(rpm / 120, rpm) < 0.89
    assert m.dominant_order == pytest.approx(0.5)


# --- bad input ------------------------------------------------------------------------

@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda: velocity_rms([1.0, np.nan, 2.0], FS, 1600), ["signal_mm_s", "nan", "index 1"]),
        (lambda: velocity_rms([1.0, np.inf], FS, 1600), ["signal_mm_s", "inf"]),
        (lambda: velocity_rms([], FS, 1600), ["signal_mm_s", "0 sample"]),
        (lambda: velocity_rms([1.0, 2.0], 0.0, 1600), ["fs_hz", "0.0"]),
        (lambda: velocity_rms([1.0, 2.0], FS, -5), ["rpm", "-5"]),
        (lambda: band_limit([1.0, 2.0], float("nan"), 1600), ["fs_hz", "nan"]),
        (lambda: sector_rms([1.0, 2.0], [0.0]), ["crank_deg", "1", "2"]),
        (lambda: sector_rms([1.0], [0.0], n_sectors=0), ["n_sectors", "0"]),
        (lambda: signal_metrics(np.ones(4), np.ones(3), FS, 1600), ["crank_deg", "3", "4"]),
        (lambda: signal_metrics(np.ones((2, 2)), np.ones(4), FS, 1600), ["one-dimensional"]),
        (lambda: running_rms([1.0], FS, -1.0), ["window_s", "-1.0"]),
        (lambda: order_spectrum([1.0, 2.0], FS, 0), ["rpm", "0"]),
        (lambda: dominant_order([1.0, 2.0], FS, 1600, min_order=-1), ["min_order", "-1"]),
        (lambda: peak(["a"]), ["signal", "numeric"]),
    ],
)
def test_bad_input_raises_input_error_naming_argument_and_value(call, words):
    with pytest.raises(InputError) as err:
        call()
    for w in words:
        assert w in str(err.value)


def test_periodic_running_rms_has_no_edge_bias():
    """A sine over whole periods: with wrap-around every sample's window holds whole
    periods, so the running RMS is A/sqrt(2) everywhere, ends included; without it the
    ends see half windows."""
    from enginehealth.signals.metrics import running_rms

    fs, f, a = 10_000.0, 50.0, 2.0
    t = np.arange(int(fs)) / fs                      # 1 s = 50 whole periods
    x = a * np.sin(2 * np.pi * f * t)
    wrapped = running_rms(x, fs, 1.0 / f, periodic=True)
    assert np.allclose(wrapped, a / np.sqrt(2), rtol=1e-9)
    cut = running_rms(x, fs, 1.0 / f)
    assert not np.allclose(cut[:5], a / np.sqrt(2), rtol=1e-3)
