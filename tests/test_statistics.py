"""Level tests with a stated false-alarm rate: measured on synthetic healthy records (the
false-alarm rate) and on records with a known rise (the detection rate)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.statistics import (
    MODEL_MARGINS,
    RECORD_MARGINS,
    Margins,
    compare_levels,
    sidak_threshold,
)
from enginehealth.inference.diagnosis.synchronous import (
    SyncLevels,
    sync_levels,
    synchronous_average,
)

S = 96
U = np.arange(S) / S
N_COMP = 5


def templates(rng: np.random.Generator) -> np.ndarray:
    """Five component cycles (harmonics of the cycle and an impulsive event each), RMS 1."""
    out = np.empty((N_COMP, S))
    for c in range(N_COMP):
        orders = rng.choice(np.arange(1, 20), size=4, replace=False)
        x = sum(rng.uniform(0.3, 1.0) * np.sin(2 * np.pi * o * U + rng.uniform(0, 2 * np.pi))
                for o in orders)
        centre = rng.uniform(0, 1)
        d = np.mod(U - centre + 0.5, 1.0) - 0.5
        x = x + 2.0 * np.exp(-((d / 0.02) ** 2)) * np.cos(2 * np.pi * d / 0.04)
        out[c] = x / np.sqrt(np.mean(x**2))
    return out


def healthy(rng: np.random.Generator, tmpl: np.ndarray, n: int,
            gain: np.ndarray | None = None) -> np.ndarray:
    """``(5, n * S)`` records: each cycle the template times (1 + 4 % scatter), times an
    optional per-sample ``gain`` (a fault), plus white noise at 20-50 % of the level and an
    incommensurate background tone (0.3 of the level at 7.25..7.75, 10.25..10.75 or
    13.25..13.75 orders: at least a quarter order from every engine order, so it does not
    look synchronous over 10 cycles; one within ``1 / n`` orders of an engine order would,
    and is counted as engine vibration by any synchronous average)."""
    amp = 1.0 + 0.04 * rng.standard_normal((N_COMP, n, 1))
    cyc = tmpl[:, None, :] * (gain if gain is not None else 1.0)
    x = amp * cyc + rng.uniform(0.2, 0.5, (N_COMP, 1, 1)) * rng.standard_normal((N_COMP, n, S))
    f = rng.choice([7.25, 10.25, 13.25], (N_COMP, 1)) + rng.uniform(0.0, 0.5, (N_COMP, 1))
    u = np.arange(n * S)[None, :] / S
    return x.reshape(N_COMP, n * S) + 0.3 * np.sin(2 * np.pi * f * u + rng.uniform(0, 6, (5, 1)))


def levels(x: np.ndarray) -> list[SyncLevels]:
    return [sync_levels(synchronous_average(x[c], S)) for c in range(N_COMP)]


def model_levels(tmpl: np.ndarray) -> list[SyncLevels]:
    """The scatter-free model baseline: one periodic cycle."""
    return levels(tmpl)


def run(n_records: int, seed: int, margins: Margins, gain: np.ndarray | None = None,
        model_scale: float = 1.0) -> np.ndarray:
    """Flags ``(n_records, 5)`` of component 0 (faulty when ``gain``) and the others."""
    rng = np.random.default_rng(seed)
    flags = np.zeros((n_records, N_COMP), dtype=bool)
    for r in range(n_records):
        tmpl = templates(rng)
        n = int(rng.integers(10, 101))
        g = None
        if gain is not None:
            g = np.ones((N_COMP, 1, S))
            g[0, 0] = gain
        rec = levels(healthy(rng, tmpl, n, g))
        if margins is RECORD_MARGINS:
            base = levels(healthy(rng, tmpl, int(rng.integers(10, 101))))
        else:
            base = model_levels(tmpl / model_scale)
        for c in range(N_COMP):
            flags[r, c] = compare_levels(rec[c], base[c], margins=margins).flag
    return flags


def sector_gain(sector: int, g: float) -> np.ndarray:
    out = np.ones(S)
    out[sector * S // 16:(sector + 1) * S // 16] = g
    return out


def test_sidak_threshold_for_85_tests():
    a1, z = sidak_threshold(0.01, 85)
    assert (1 - a1) ** 85 == pytest.approx(0.99, rel=1e-12)
    assert z == pytest.approx(3.85, abs=0.01)  # Phi^-1(1 - 1.18e-4 / 2)


def test_false_alarm_rate_against_an_earlier_healthy_record_is_at_most_about_1_percent():
    flags = run(500, seed=1, margins=RECORD_MARGINS)
    records = int(np.sum(flags.any(axis=1)))
    # a 1 % family-wise test over 500 records: 5 expected, more than 12 would be < 0.1 % likely
    assert records <= 12, f"{records} of 500 healthy records flagged"


def test_false_alarm_rate_against_the_model_within_its_margin():
    # the real engine 10 % above the model's level: inside the model margin, no alarm
    flags = run(200, seed=2, margins=MODEL_MARGINS, model_scale=1.1)
    assert int(np.sum(flags)) <= 2


def test_detection_of_a_1_5x_sector_rise_against_an_earlier_record():
    flags = run(150, seed=3, margins=RECORD_MARGINS, gain=sector_gain(5, 1.5))
    assert np.mean(flags[:, 0]) >= 0.9


def test_detection_of_a_1_3x_overall_rise_against_an_earlier_record():
    flags = run(150, seed=4, margins=RECORD_MARGINS, gain=np.full(S, 1.3))
    assert np.mean(flags[:, 0]) >= 0.9


def test_detection_against_the_model_needs_more_than_the_margin():
    assert np.mean(run(60, seed=5, margins=MODEL_MARGINS, gain=sector_gain(5, 2.0))[:, 0]) >= 0.9
    assert np.mean(run(60, seed=6, margins=MODEL_MARGINS, gain=np.full(S, 1.5))[:, 0]) >= 0.9
    # exactly at the margin: about half at best, never reliably
    assert np.mean(run(60, seed=7, margins=MODEL_MARGINS, gain=sector_gain(5, 1.5))[:, 0]) <= 0.6


def test_a_decrease_is_flagged_with_its_direction_and_a_clear_line():
    rng = np.random.default_rng(8)
    tmpl = templates(rng)
    rec = levels(0.05 * healthy(rng, tmpl, 40))  # a channel at 5 % of its level
    base = levels(healthy(rng, tmpl, 40))
    v = compare_levels(rec[0], base[0], "piston", margins=RECORD_MARGINS)
    assert v.flag and v.direction == "decrease" and v.overall.flag
    assert v.effect_size < 0.2 and v.statistic > v.threshold
    assert v.explanation.startswith("piston: ") and "x baseline, z = " in v.explanation
    assert "(1 % false-alarm level over 85 tests)" in v.explanation


def test_a_sector_rise_names_its_sector():
    rng = np.random.default_rng(9)
    tmpl = templates(rng)
    g = np.ones((N_COMP, 1, S))
    g[0, 0] = sector_gain(3, 2.0)
    rec = levels(healthy(rng, tmpl, 60, g))
    base = levels(healthy(rng, tmpl, 60))
    v = compare_levels(rec[0], base[0], "piston", margins=RECORD_MARGINS)
    assert v.flag and v.direction == "increase"
    assert (135.0, 180.0) in v.sectors
    assert "sector 135-180 deg" in v.explanation or "overall" in v.explanation


def test_scatter_free_comparison_reduces_to_the_fixed_ratios():
    # model vs model: no scatter, so flag exactly when the ratio passes 1.25 / 1.5
    def lv(overall, sectors):
        return SyncLevels(overall, 0.0, np.asarray(sectors, float), np.zeros(16), 1)
    base = lv(1.0, np.ones(16))
    assert not compare_levels(lv(1.24, np.full(16, 1.24)), base).flag
    v = compare_levels(lv(1.26, np.full(16, 1.24)), base)
    assert v.flag and v.overall.flag and v.sectors == () and math.isinf(v.statistic)
    s = np.ones(16)
    s[7] = 1.6  # (1.6 + 0.05) / 1.05 = 1.571 > 1.5
    v = compare_levels(lv(1.0, s), base)
    assert v.flag and v.sectors == ((315.0, 360.0),)
    same = compare_levels(base, base)
    assert not same.flag and same.direction == "none" and same.effect_size == 1.0
    assert same.explanation.startswith("channel: no departure")


def test_bad_input_is_refused():
    good = SyncLevels(1.0, 0.1, np.ones(16), np.zeros(16), 10)
    silent = SyncLevels(0.0, 0.0, np.zeros(16), np.zeros(16), 10)
    with pytest.raises(InputError, match="baseline is silent"):
        compare_levels(good, silent, "piston")
    with pytest.raises(InputError, match="alpha"):
        compare_levels(good, good, alpha=1.5)
    with pytest.raises(InputError, match="n_tests"):
        compare_levels(good, good, n_tests=0)
    with pytest.raises(InputError, match="16 sector"):
        compare_levels(SyncLevels(1.0, 0.1, np.ones(8), np.zeros(8), 10), good)
    with pytest.raises(InputError, match="finite"):
        compare_levels(SyncLevels(float("nan"), 0.1, np.ones(16), np.zeros(16), 10), good)
    with pytest.raises(InputError, match="margin"):
        Margins(-0.1, 0.0)
