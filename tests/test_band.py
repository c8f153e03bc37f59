"""The vibration meter's band filter (``signals.band.iso_band_gain``) against ISO 2954.

Independent references: scipy's analog Butterworth design (``scipy.signal.butter`` with
``analog=True``, evaluated by ``scipy.signal.freqs``), and the relative-sensitivity table
of ISO 2954:2012 as a meter's manual prints it (Extech 407860, Appendix B): nominal 1.0,
limits 0.8-1.1 at 10 and 1000 Hz, 0.9-1.1 at 20, 40, 160 and 500 Hz, 1.0 at 80 Hz
against the 79.4 Hz reference.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from enginehealth import COMPONENTS
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate
from enginehealth.signals.band import iso_band_corners_hz, iso_band_gain
from enginehealth.signals.metrics import velocity_rms

#: ISO 2954 Table 2 (frequency [Hz]: (minimum, maximum) relative sensitivity)
ISO2954 = {10.0: (0.8, 1.1), 20.0: (0.9, 1.1), 40.0: (0.9, 1.1), 160.0: (0.9, 1.1),
           500.0: (0.9, 1.1), 1000.0: (0.8, 1.1)}


@pytest.mark.parametrize("rpm", [1600.0, 500.0])
def test_gain_is_the_scipy_butterworth_cascade(rpm):
    """|H| equals scipy's third-order analog high-pass at f1 times low-pass at f2."""
    f1, f2 = iso_band_corners_hz(rpm)
    f = np.geomspace(0.1, 20_000.0, 400)
    w = 2.0 * math.pi * f
    hp = signal.freqs(*signal.butter(3, 2.0 * math.pi * f1, "highpass", analog=True), worN=w)[1]
    lp = signal.freqs(*signal.butter(3, 2.0 * math.pi * f2, "lowpass", analog=True), worN=w)[1]
    np.testing.assert_allclose(iso_band_gain(f, rpm), np.abs(hp * lp), rtol=1e-10)


def test_relative_sensitivity_meets_iso_2954():
    """Against the 79.4 Hz reference every tabulated frequency is inside its limits, and
    80 Hz reads 1.0 (to 1e-6)."""
    ref = iso_band_gain(np.array([79.4]), 1600)[0]
    for f, (lo, hi) in ISO2954.items():
        rel = iso_band_gain(np.array([f]), 1600)[0] / ref
        assert lo <= rel <= hi, f
    assert iso_band_gain(np.array([80.0]), 1600)[0] / ref == pytest.approx(1.0, abs=1e-6)


def test_band_edges_and_cut_offs():
    """The cut-offs lie one third octave (10^0.1) outside the band limits and are the
    -3 dB points; at the band limits themselves a tone reads 0.894 (inside ISO 2954's
    0.8-1.1)."""
    f1, f2 = iso_band_corners_hz(1600)
    assert f1 == pytest.approx(10.0 / 10 ** 0.1) and f2 == pytest.approx(1000.0 * 10 ** 0.1)
    g = iso_band_gain(np.array([f1, f2, 10.0, 1000.0]), 1600)
    assert g[:2] == pytest.approx([1 / math.sqrt(2)] * 2, rel=1e-4)  # the other filter: ~1
    expected = 1.0 / math.sqrt(1.0 + 10 ** -0.6)  # (f/f_c)^6 = 10^-0.6 at a band limit
    assert g[2:] == pytest.approx([expected] * 2, rel=1e-5)
    assert expected == pytest.approx(0.894, abs=1e-3)


def test_harmonic_on_the_band_edge_does_not_jump_with_the_sample_rate():
    """Issue 13, finding 3: at 1600 rpm the 75th cycle harmonic lands on 1000 Hz, and a
    sample rate read back from a 9-decimal time column (32000.0000000035 Hz) flipped it
    out of a brick-wall band. With the instrument's smooth gain no level moves by more
    than 1e-6 relative."""
    fs, fs_read = 32000.0, 32000.0000000035
    n = 8 * 2400  # 8 cycles at 1600 rpm
    t = np.arange(n) / fs
    x = np.sin(2 * math.pi * 1000.0 * t) + 0.3 * np.sin(2 * math.pi * 40.0 * t)
    a, b = velocity_rms(x, fs, 1600), velocity_rms(x, fs_read, 1600)
    assert abs(b / a - 1.0) < 1e-6


def test_simulated_levels_do_not_move_with_the_last_digit_of_the_sample_rate():
    """The crankshaft-fault preset (where the issue measured 1.6055 vs 1.5891 mm/s), a
    short run of whole cycles: every component within 1e-6."""
    res = simulate(PRESETS["crankshaft-fault"],
                   settings=SimulationSettings(cycles=3, warmup_cycles=1))
    for c in COMPONENTS:
        v = res.velocity_mm_s[c]
        a = velocity_rms(v, res.fs_hz, res.rpm)
        b = velocity_rms(v, res.fs_hz * (1.0 + 1.1e-13), res.rpm)
        assert abs(b / a - 1.0) < 1e-6, c
