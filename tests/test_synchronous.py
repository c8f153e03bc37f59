"""Time-synchronous averaging: the split of a record into its cycle-repeating and
non-synchronous parts, against signals whose parts are known by construction."""

from __future__ import annotations

import numpy as np
import pytest

from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.synchronous import as_cycles, sync_levels, synchronous_average

S = 240


def _tones(n_cycles: int, sync_amp: float, bg_amp: float, bg_orders: float, sigma: float,
           seed: int, s: int = S) -> np.ndarray:
    """Synchronous tone (3 per cycle) + background tone (bg_orders per cycle) + noise."""
    rng = np.random.default_rng(seed)
    u = np.arange(n_cycles * s) / s  # cycles
    x = sync_amp * np.sin(2 * np.pi * 3.0 * u + 0.4) + bg_amp * np.sin(2 * np.pi * bg_orders * u)
    return x + sigma * rng.standard_normal(u.size)


def test_total_power_is_sync_plus_residual_exactly():
    x = _tones(17, 1.0, 0.7, 5.318, 0.9, seed=1)
    a = synchronous_average(x, S)
    assert a.total_rms**2 == pytest.approx(a.sync_rms_raw**2 + a.residual_rms_raw**2,
                                           rel=1e-13)
    # the corrected split keeps the identity too (derivation in the module docstring)
    assert a.total_rms**2 == pytest.approx(a.sync_rms**2 + a.background_rms**2, rel=1e-12)
    # per sector: the corrected sector powers average to the totals
    assert np.mean(a.sector_sync_rms**2 + a.sector_background_rms**2) == \
        pytest.approx(a.total_rms**2, rel=1e-12)


def test_a_periodic_signal_has_no_residual():
    u = np.arange(S) / S
    cycle = np.sin(2 * np.pi * 0.5 * u * 2) + 0.3 * np.cos(2 * np.pi * 7 * u) + \
        np.exp(-(((u - 0.3) / 0.01) ** 2))
    a = synchronous_average(np.tile(cycle, 12), S)
    assert np.max(np.abs(a.residual)) < 1e-12
    assert a.background_rms < 1e-12 and a.sync_rms == pytest.approx(a.total_rms, rel=1e-12)
    np.testing.assert_allclose(a.sync_gain, 1.0, atol=1e-12)
    lv = sync_levels(a)
    assert lv.overall_se < 1e-12 and np.all(lv.sectors_se < 1e-12)


@pytest.mark.parametrize("n_cycles", [10, 40, 100])
def test_levels_recovered_within_a_tolerance_derived_from_n_cycles(n_cycles):
    # sync tone amplitude 1 (RMS 1/sqrt2); background tone 0.6 at 5.318 orders of the cycle,
    # phase advance per cycle theta = 2 pi 0.318; white noise sigma = 0.8.
    A, B, F, SIG = 1.0, 0.6, 5.318, 0.8
    theta = 2 * np.pi * (F % 1.0)
    leak = B / (n_cycles * abs(np.sin(theta / 2)))  # amplitude left in the average
    true_sync = A / np.sqrt(2)
    true_bg = np.sqrt(B**2 / 2 + SIG**2)
    ns = n_cycles * S
    # 5 standard deviations of the noise terms (module docstring) plus the tone's leak
    tol_sync = 5 * SIG / np.sqrt(ns) + leak / np.sqrt(2)
    tol_bg = 5 * true_bg / np.sqrt(2 * ns) + leak
    for seed in range(3):
        a = synchronous_average(_tones(n_cycles, A, B, F, SIG, seed), S)
        assert abs(a.sync_rms - true_sync) <= tol_sync, (seed, a.sync_rms, true_sync, tol_sync)
        assert abs(a.background_rms - true_bg) <= tol_bg, (seed, a.background_rms, true_bg)


def test_the_raw_average_overstates_the_sync_level_and_the_correction_removes_it():
    # weak sync part under strong noise, few cycles: E[sync_raw^2] = s^2 + sigma^2 / N
    A, SIG, N = 0.4243, 1.0, 10  # sync RMS 0.3
    tol = 5 * SIG / np.sqrt(N * S)
    a = synchronous_average(_tones(N, A, 0.0, 0.0, SIG, seed=4), S)
    assert abs(a.sync_rms - 0.3) <= tol
    assert a.sync_rms_raw - 0.3 > tol  # uncorrected: sqrt(0.09 + 0.1) = 0.436
    assert a.sync_rms_raw == pytest.approx(np.sqrt(0.09 + SIG**2 / N), abs=tol)


def test_sector_levels_locate_a_synchronous_burst():
    u = np.arange(S) / S
    cycle = np.where((u >= 3 / 16) & (u < 4 / 16), np.sin(2 * np.pi * 48 * u), 0.0)
    rng = np.random.default_rng(2)
    x = np.tile(cycle, 50) + 0.2 * rng.standard_normal(50 * S)
    a = synchronous_average(x, S)
    m = S // 16
    tol = 5 * 0.2 / np.sqrt(50 * m)
    assert a.sector_sync_rms[3] == pytest.approx(np.sqrt(0.5), abs=tol)
    others = np.delete(a.sector_sync_rms, 3)
    assert np.all(others <= tol)
    assert a.cycle_sector_rms.shape == (50, 16)
    np.testing.assert_allclose(a.sector_background_rms, 0.2, rtol=0.25)


def test_amplitude_modulation_gives_gains_scatter_and_trend():
    u = np.arange(S) / S
    cycle = np.sin(2 * np.pi * 4 * u)
    n = 30
    growth = 1.0 + 0.01 * np.arange(n)
    a = synchronous_average((growth[:, None] * cycle).ravel(), S)
    # each cycle is the template scaled by growth_k / mean(growth)
    np.testing.assert_allclose(a.cycle_gain, growth / growth.mean(), rtol=1e-12)
    np.testing.assert_allclose(a.sync_gain, np.repeat((growth / growth.mean())[:, None], 16, 1),
                               rtol=1e-12)
    assert a.trend_per_cycle == pytest.approx(0.01 / growth.mean(), rel=1e-12)
    np.testing.assert_allclose(a.cycle_rms, growth / np.sqrt(2), rtol=1e-12)


def test_standard_error_matches_the_scatter_between_records():
    # 300 records of 20 cycles with 5 % random per-cycle amplitude and noise: the spread of
    # the level between records equals the standard error each record reports (within 20 %).
    rng = np.random.default_rng(7)
    s, n = 64, 20
    u = np.arange(s) / s
    cycle = np.sin(2 * np.pi * 2 * u) + 0.5 * np.sin(2 * np.pi * 9 * u)
    levels, ses = [], []
    for _ in range(300):
        amp = 1.0 + 0.05 * rng.standard_normal(n)
        x = amp[:, None] * cycle + 0.3 * rng.standard_normal((n, s))
        lv = sync_levels(synchronous_average(x.ravel(), s))
        levels.append(lv.overall)
        ses.append(lv.overall_se)
    assert np.std(levels, ddof=1) == pytest.approx(np.mean(ses), rel=0.2)


def test_a_trailing_incomplete_cycle_is_ignored():
    x = _tones(5, 1.0, 0.0, 0.0, 0.1, seed=0)
    a = synchronous_average(np.concatenate([x, np.full(S // 2, 99.0)]), S)
    b = synchronous_average(x, S)
    assert a.n_cycles == 5 and a.total_rms == b.total_rms


@pytest.mark.parametrize("x, s, match", [
    (np.zeros(480), 100, "multiple of 16"),
    (np.zeros(480), 0, "multiple of 16"),
    (np.zeros(100), 240, "less than one cycle"),
    (np.zeros((2, 240)), 240, "1-D"),
    (np.r_[np.zeros(300), np.nan, np.zeros(179)], 240, "sample 300 is not finite"),
])
def test_bad_input_is_refused_with_a_clear_message(x, s, match):
    with pytest.raises(InputError, match=match):
        as_cycles(x, s, "piston")


def test_sector_standard_errors_match_the_scatter_between_records_even_where_quiet():
    # sector 0..7 carry a synchronous burst train, 8..15 only noise (sync level ~ 0): the
    # jackknife error must cover the scatter in both (a template-gain error would be 0 where
    # the template is empty).
    rng = np.random.default_rng(9)
    s, n = 64, 25
    u = np.arange(s) / s
    cycle = np.where(u < 0.5, np.sin(2 * np.pi * 12 * u), 0.0)
    lv = []
    for _ in range(300):
        amp = 1.0 + 0.04 * rng.standard_normal(n)
        x = amp[:, None] * cycle + 0.5 * rng.standard_normal((n, s))
        lv.append(sync_levels(synchronous_average(x.ravel(), s)))
    sec = np.array([v.sectors for v in lv])
    se = np.array([v.sectors_se for v in lv])
    ratio = np.std(sec, axis=0, ddof=1) / np.mean(se, axis=0)
    assert np.all(np.mean(se[:, 8:], axis=0) > 0)
    np.testing.assert_allclose(ratio[:8], 1.0, atol=0.25)
    assert np.all((ratio[8:] > 0.5) & (ratio[8:] < 1.6)), ratio[8:]


def test_raw_sector_mean_square_is_the_averages_own_before_the_bias_correction():
    # the raw sector mean square is that of the cycle average itself (what the noise test
    # of evidence.sector_heard compares), and it exceeds the bias-corrected level by the
    # sigma^2 / N noise the correction removes
    x = _tones(9, 1.0, 0.0, 5.318, 0.8, seed=4)
    a = synchronous_average(x, S)
    by_hand = np.mean(a.average.reshape(16, S // 16) ** 2, axis=1)
    assert np.array_equal(a.sector_sync_ms_raw, by_hand)
    assert np.all(a.sector_sync_ms_raw >= a.sector_sync_rms ** 2)
