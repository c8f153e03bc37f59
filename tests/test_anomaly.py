"""Anomaly against the healthy baseline, on synthetic signals changed in known ways."""

from __future__ import annotations

import numpy as np
import pytest

from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.anomaly import (
    DEFAULT_THRESHOLDS,
    AnomalyThresholds,
    compare_features,
    detect_anomaly,
    sector_ranges,
)
from enginehealth.inference.diagnosis.features import (
    Features,
    signal_features,
    spectral_centroid,
)
from enginehealth.inference.risk.knowledge import load_knowledge

FS = 20_000.0
RPM = 1600.0
#: Crank angle a 3 ms burst spans at 1600 rpm [deg]: 1600 / 60 * 360 * 0.003.
BURST_DEG = RPM / 60.0 * 360.0 * 0.003


def _anomaly(result, baseline, component, thresholds=DEFAULT_THRESHOLDS):
    return detect_anomaly(result.velocity_mm_s[component], baseline.velocity_mm_s[component],
                          result.fs_hz, result.rpm, result.crank_deg, baseline.crank_deg,
                          component, thresholds)


def test_identical_inputs_give_no_anomaly_and_ratio_one(synthetic_result):
    healthy = synthetic_result()
    for c in healthy.velocity_mm_s:
        a = _anomaly(healthy, healthy, c)
        assert not a.flag and a.kind == "none"
        assert a.deviation_ratio == 1.0
        assert a.sector_ratios == (1.0,) * 16
        assert a.sectors == ()
        assert a.kurtosis_change == 0.0 and a.crest_ratio == 1.0 and a.centroid_ratio == 1.0
        assert "no significant change" in a.explanation


def test_a_re_run_with_the_same_seed_is_no_anomaly(synthetic_result):
    a = _anomaly(synthetic_result(seed=3), synthetic_result(seed=3), "piston")
    assert a.kind == "none" and a.deviation_ratio == 1.0


def test_doubled_amplitude_is_an_amplitude_anomaly_with_ratio_two(synthetic_result):
    """RMS is linear in scale; kurtosis, crest factor and centroid are scale-free."""
    healthy = synthetic_result()
    doubled = synthetic_result(scale={"piston": 2.0})
    a = _anomaly(doubled, healthy, "piston")
    assert a.flag and a.kind == "amplitude"
    assert a.amplitude and not a.spread
    assert a.deviation_ratio == pytest.approx(2.0, rel=1e-12)
    assert a.crest_ratio == pytest.approx(1.0, rel=1e-12)
    assert a.kurtosis_change == pytest.approx(0.0, abs=1e-9)
    assert a.centroid_ratio == pytest.approx(1.0, rel=1e-12)
    # the other components did not change
    assert _anomaly(doubled, healthy, "crankshaft").kind == "none"


def test_a_sector_confined_rise_is_amplitude_in_exactly_those_sectors(synthetic_result):
    """Gain 2 over 135-360 deg (the study's piston fault): sectors 3..7 by construction.

    A sine doubled over p = 5/16 of the cycle has overall RMS ratio sqrt(1 + 3p) = 1.392
    and crest factor ratio 2 / sqrt(1 + 3p) = 1.437 (< 1.5: not spikes).
    """
    healthy = synthetic_result()
    faulty = synthetic_result(sector_gain={"piston": (135.0, 360.0, 2.0)})
    a = _anomaly(faulty, healthy, "piston")
    assert a.kind == "amplitude"
    assert a.sectors == (3, 4, 5, 6, 7)
    assert a.sector_ranges_deg == [(135.0, 360.0)]
    assert a.deviation_ratio == pytest.approx(np.sqrt(1 + 3 * 5 / 16), rel=0.02)
    assert a.crest_ratio < DEFAULT_THRESHOLDS.crest_ratio
    assert "135–360°" in a.explanation


def test_a_rise_inside_one_sector_of_small_overall_effect_still_flags(synthetic_result):
    """One sector tripled changes the overall RMS by sqrt(1 + 8/16) = 1.22 < 1.25 only."""
    healthy = synthetic_result()
    faulty = synthetic_result(sector_gain={"piston": (135.0, 180.0, 3.0)})
    a = _anomaly(faulty, healthy, "piston")
    assert a.deviation_ratio < DEFAULT_THRESHOLDS.overall_ratio
    assert a.amplitude and 3 in a.sectors


BURSTS = [(0, 30.0), (1, 200.0), (2, 400.0), (3, 600.0), (4, 100.0), (5, 500.0)]


def _touched(starts):
    out = set()
    for _, deg in starts:
        out.update(range(int(deg // 45), int((deg + BURST_DEG) // 45) + 1))
    return out


def test_spikes_are_a_spread_anomaly_placed_where_they_were_put(synthetic_result):
    healthy = synthetic_result()
    spiky = synthetic_result(bursts={"crankshaft": BURSTS})
    a = _anomaly(spiky, healthy, "crankshaft")
    assert a.kind == "spread", a.explanation
    assert a.spread and not a.amplitude
    assert a.deviation_ratio < DEFAULT_THRESHOLDS.overall_ratio
    # bursts of 3x the sine amplitude: the crest factor at least doubles
    assert a.crest_ratio > 2.0
    # each burst's centre sector is flagged, and nothing outside the sectors they touch
    centres = {int((deg + BURST_DEG / 2) // 45) for _, deg in BURSTS}
    assert centres <= set(a.sectors) <= _touched(BURSTS)
    # 700 Hz bursts on a low-order signal move the spectral centroid up
    assert a.centroid_ratio > 1.25


def test_spikes_on_the_crankshaft_match_loosened_bearing_or_lubrication(synthetic_result):
    a = _anomaly(synthetic_result(bursts={"crankshaft": BURSTS}), synthetic_result(),
                 "crankshaft")
    m = load_knowledge().match("crankshaft", a.kind, a.sectors)
    assert m is not None
    assert m.mode.id in ("crankshaft_loosened", "main_bearing_wear",
                         "crankshaft_lubrication_failure")


def test_piston_rise_in_135_to_360_matches_piston_slap_or_ring_wear(synthetic_result):
    a = _anomaly(synthetic_result(sector_gain={"piston": (135.0, 360.0, 2.0)}),
                 synthetic_result(), "piston")
    m = load_knowledge().match("piston", a.kind, a.sectors)
    assert m is not None and m.mode.id in ("piston_slap", "ring_liner_wear")


def test_a_decrease_is_not_flagged(synthetic_result):
    a = _anomaly(synthetic_result(scale={"valve_train": 0.5}), synthetic_result(),
                 "valve_train")
    assert a.kind == "none" and a.deviation_ratio == pytest.approx(0.5, rel=1e-12)


def test_thresholds_are_honoured(synthetic_result):
    healthy = synthetic_result()
    raised = synthetic_result(scale={"piston": 1.2})
    assert _anomaly(raised, healthy, "piston").kind == "none"
    strict = AnomalyThresholds(overall_ratio=1.1)
    assert _anomaly(raised, healthy, "piston", strict).kind == "amplitude"


def _features(vrms, sectors, kurt=1.5, crest=1.414, centroid=100.0):
    return Features(vrms, tuple(sectors), tuple(2 * s for s in sectors), kurt, crest, centroid)


def test_quiet_sectors_do_not_count():
    """A sector going from 0.01 to 0.1 mm/s (ratio ~2.3 regularised) holds no meaningful energy."""
    base = _features(1.0, [1.0] * 15 + [0.01])
    test = _features(1.0, [1.0] * 15 + [0.1])
    a = compare_features("piston", test, base)
    assert a.sector_ratios[15] > 1.5
    assert a.kind == "none"


def test_silent_baseline_and_silent_signal_give_ratio_one():
    base = _features(0.0, [0.0] * 16, kurt=float("nan"), crest=float("nan"), centroid=0.0)
    a = compare_features("camshaft", base, base)
    assert a.kind == "none" and a.deviation_ratio == 1.0


def test_kurtosis_rise_alone_flags_spread():
    base = _features(1.0, [1.0] * 16)
    a = compare_features("crankshaft", _features(1.0, [1.0] * 16, kurt=2.6), base)
    assert a.kind == "spread"


def test_bad_inputs_raise_input_error():
    base = _features(1.0, [1.0] * 16)
    with pytest.raises(InputError, match="unknown component"):
        compare_features("turbo", base, base)
    with pytest.raises(InputError, match="sectors"):
        compare_features("piston", _features(1.0, [1.0] * 8), base)
    with pytest.raises(InputError, match="same length"):
        signal_features(np.zeros(100), FS, RPM, np.zeros(99))


def test_spectral_centroid_of_a_tone_is_its_frequency():
    t = np.arange(20_000) / FS
    assert spectral_centroid(np.sin(2 * np.pi * 250.0 * t), FS, (10.0, 1000.0)) == \
        pytest.approx(250.0, rel=1e-9)
    two = np.sin(2 * np.pi * 100.0 * t) + np.sin(2 * np.pi * 300.0 * t)
    assert spectral_centroid(two, FS, (10.0, 1000.0)) == pytest.approx(200.0, rel=1e-9)
    # out-of-band tone ignored
    assert spectral_centroid(two + 5 * np.sin(2 * np.pi * 2000.0 * t), FS, (10.0, 1000.0)) == \
        pytest.approx(200.0, rel=1e-9)


def test_sector_ranges_merge_neighbours():
    assert sector_ranges((3, 4, 5, 9)) == [(135.0, 270.0), (405.0, 450.0)]
    assert sector_ranges(()) == []
