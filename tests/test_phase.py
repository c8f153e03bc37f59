"""Crank phase from vibration: shifted copies of a synthetic engine-like cycle are put back
where they belong; noise, flat channels and 360-degree symmetry give low confidence."""

from __future__ import annotations

import numpy as np
import pytest

from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.phase import (
    PHASE_MIN_CONFIDENCE,
    cycle_correlation,
    estimate_phase,
    resolve_revolution,
)
from enginehealth.inference.diagnosis.synchronous import synchronous_average

S = 240
STEP = 720.0 / S
#: (crank angle [deg], relative amplitude) of the impulsive events: combustion near firing
#: TDC, exhaust opening, intake opening, exhaust closing, intake closing (docs/model.md,
#: valve trains).
EVENTS = ((8.0, 3.0), (135.0, 1.0), (345.0, 0.8), (372.0, 1.2), (580.0, 0.9))


def engine(theta_deg: np.ndarray, channel: int = 0) -> np.ndarray:
    """An engine-like cycle at crank angles ``theta_deg``: decaying bursts at the events
    (10 deg envelope, 24 deg period) plus inertia orders 1 and 2 and the firing order 0.5;
    each channel weighs and phases the parts differently."""
    th = np.mod(np.asarray(theta_deg, dtype=float), 720.0)
    x = np.zeros_like(th)
    for ang, amp in EVENTS:
        d = np.mod(th - ang + 360.0, 720.0) - 360.0
        x += amp * (1 + 0.3 * channel) * np.exp(-((d / 10.0) ** 2)) * \
            np.cos(2 * np.pi * d / 24.0 + channel)
    r = np.deg2rad(th)
    return x + 0.5 * np.cos(r + channel) + 0.3 * np.cos(2 * r) + 0.2 * np.sin(0.5 * r + 0.3)


def cycles(offset_deg: float, n_channels: int = 5, s: int = S) -> np.ndarray:
    """One cycle per channel of a record whose first sample lies at ``offset_deg``."""
    grid = np.arange(s) * (720.0 / s)
    return np.array([engine(grid + offset_deg, c) for c in range(n_channels)])


def circ_err(a: float, b: float) -> float:
    return abs(np.mod(a - b + 360.0, 720.0) - 360.0)


BASE = cycles(0.0)


@pytest.mark.parametrize("offset", [0.0, 45.0, 180.0, 360.0, 517.3, 719.0])
def test_a_shifted_copy_is_put_back_within_one_grid_step(offset):
    est = estimate_phase(cycles(offset), BASE)
    assert circ_err(est.offset_deg, offset) < STEP
    assert est.reliable and est.channels_used == 5
    one = estimate_phase(cycles(offset)[2], BASE[2])  # a single channel does it too
    assert circ_err(one.offset_deg, offset) < STEP


def test_sub_sample_refinement_beats_the_grid():
    # 517.3 deg lies 0.43 of a step from the grid: the parabola gets within 0.1 step
    est = estimate_phase(cycles(517.3), BASE)
    assert circ_err(est.offset_deg, 517.3) < 0.1 * STEP


def test_the_offset_convention_rolls_the_record_onto_the_baseline():
    rec = cycles(90.0)
    est = estimate_phase(rec, BASE)
    np.testing.assert_allclose(np.roll(rec, round(est.offset_deg / STEP), axis=1), BASE,
                               atol=1e-12)
    assert est.lag_deg[int(np.argmax(est.correlation))] == pytest.approx(90.0)


@pytest.mark.parametrize("n_channels", [1, 5])
def test_at_0_db_snr_over_10_cycles_the_phase_is_still_found(n_channels):
    # raw samples: noise power equal to the signal's, per channel; the average of 10 cycles
    rng = np.random.default_rng(11)
    worst_err, worst_conf = 0.0, 1.0
    for _ in range(40):
        off = float(rng.uniform(0.0, 720.0))
        clean = cycles(off, n_channels)
        p = np.sqrt(np.mean(clean**2, axis=1))
        avg = np.empty_like(clean)
        for c in range(n_channels):
            raw = np.tile(clean[c], 10) + p[c] * rng.standard_normal(10 * S)
            avg[c] = synchronous_average(raw, S).average
        est = estimate_phase(avg, BASE[:n_channels])
        worst_err = max(worst_err, circ_err(est.offset_deg, off))
        worst_conf = min(worst_conf, est.confidence)
    assert worst_err < STEP
    assert worst_conf > PHASE_MIN_CONFIDENCE


@pytest.mark.parametrize("n_channels", [1, 5])
def test_pure_noise_has_low_confidence(n_channels):
    rng = np.random.default_rng(3)
    conf = [estimate_phase(rng.standard_normal((n_channels, S)), BASE[:n_channels]).confidence
            for _ in range(200)]
    assert max(conf) < 0.15 < PHASE_MIN_CONFIDENCE


def test_a_flat_record_has_zero_confidence_and_is_left_out():
    est = estimate_phase(np.full((5, S), 3.0), BASE)
    assert est.confidence == 0.0 and est.channels_used == 0 and not est.reliable
    # a flat channel among good ones is ignored: the others still align
    rec = cycles(225.0)
    rec[1] = 0.0
    est = estimate_phase(rec, BASE)
    assert est.channels_used == 4 and circ_err(est.offset_deg, 225.0) < STEP


def test_a_signal_repeating_every_revolution_has_no_720_degree_phase():
    grid = np.arange(S) * STEP
    sym = np.array([np.cos(np.deg2rad(grid) * k + k) for k in (1, 2, 5)])
    est = estimate_phase(np.roll(sym, 20, axis=1), sym)
    assert est.confidence < 1e-9
    # ... and its 360 deg decision is undecidable too
    dec = resolve_revolution(sym, sym)
    assert dec.confidence < 1e-9 and not dec.reliable


@pytest.mark.parametrize("true_offset", [0.0, 360.0])
def test_a_rev_pulse_record_is_told_firing_from_gas_exchange_tdc(true_offset):
    dec = resolve_revolution(cycles(true_offset), BASE)
    assert dec.offset_deg == true_offset and dec.reliable
    assert max(dec.rho_0, dec.rho_360) == pytest.approx(1.0)


def test_the_revolution_decision_with_noise():
    rng = np.random.default_rng(5)
    clean = cycles(360.0)
    avg = clean + np.sqrt(np.mean(clean**2)) / np.sqrt(10) * rng.standard_normal(clean.shape)
    dec = resolve_revolution(avg, BASE)
    assert dec.offset_deg == 360.0 and dec.reliable


def test_correlation_is_a_mean_of_pearson_correlations():
    rho = cycle_correlation(cycles(0.0), 5.0 * BASE + 2.0)  # level and offset do not matter
    assert rho[0] == pytest.approx(1.0) and np.all(np.abs(rho) <= 1.0)
    assert rho.shape == (S,)


@pytest.mark.parametrize("rec, base, match", [
    (np.zeros((2, S)), np.zeros((3, S)), "one shape"),
    (np.zeros(3), np.zeros(3), "at least 4"),
    (np.r_[np.zeros(S - 1), np.nan], np.zeros(S), "record cycle average is not finite"),
])
def test_bad_input_is_refused(rec, base, match):
    with pytest.raises(InputError, match=match):
        estimate_phase(rec, base)


def test_odd_grid_is_refused_for_the_revolution_decision():
    with pytest.raises(InputError, match="even"):
        resolve_revolution(np.arange(9.0), np.arange(9.0))
