"""Work the assessment shares or skips gives the same numbers as doing it afresh: the
band-limited record handed to the features, and the fuzzy centroid of a term that fires
alone (the plateaus of a trace), which is known once per system."""

from __future__ import annotations

import numpy as np

from enginehealth.inference.diagnosis.features import signal_features
from enginehealth.inference.risk.impact import FuzzyImpact, impact, impact_system
from enginehealth.inference.risk.matrix import FuzzyRisk, risk, risk_system
from enginehealth.signals.metrics import band_limit, signal_metrics, signal_metrics_and_band

FS, RPM = 20_000.0, 1600.0


def _record(seed: int = 5, n: int = 6000) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    x = np.sin(2 * np.pi * 160.0 * t) + 0.3 * rng.standard_normal(n)
    return x, np.mod(t * RPM * 6.0, 720.0)


def test_features_from_a_given_band_limited_record_are_the_same():
    x, crank = _record()
    bl = band_limit(x, FS, RPM)
    assert signal_features(x, FS, RPM, crank, band_limited=bl) == \
        signal_features(x, FS, RPM, crank)
    m, band = signal_metrics_and_band(x, crank, FS, RPM)
    np.testing.assert_array_equal(band, bl)
    fresh = signal_metrics(x, crank, FS, RPM)
    assert m.to_dict() == fresh.to_dict()


def test_a_batch_with_plateaus_scores_each_value_as_alone():
    # values on every plateau (one term fully true) and in every transition
    v = np.array([0.0, 1.0, 2.0, 2.2, 2.25, 3.0, 4.4, 5.0, 7.0, 7.1, 9.0, 11.2, 13.0, 30.0])
    batch = impact(v)
    alone = np.array([impact(np.array([x]))[0] for x in v])
    np.testing.assert_allclose(batch, alone, rtol=0.0, atol=1e-12)
    assert batch[0] == 1.0 and batch[-1] == 5.0
    i = np.array([1.0, 1.0, 2.0, 2.5, 3.0, 5.0, 4.2])
    li = np.array([1.0, 3.0, 2.0, 2.0, 5.0, 5.0, 1.0])
    score, level = risk(i, li)
    for k in range(i.size):
        s1, l1 = risk(i[k:k + 1], li[k:k + 1])
        assert abs(score[k] - s1[0]) <= 1e-12 and level[k] == l1[0]


def test_the_shared_systems_are_the_ones_a_new_system_equals():
    v = np.linspace(0.0, 14.0, 57)
    np.testing.assert_allclose(impact_system().evaluate(v), FuzzyImpact().evaluate(v),
                               rtol=0.0, atol=1e-12)
    assert impact_system() is impact_system(None)
    i, li = np.meshgrid(np.linspace(1, 5, 9), np.linspace(1, 5, 9))
    np.testing.assert_allclose(risk_system().evaluate(i, li)[0], FuzzyRisk().evaluate(i, li)[0],
                               rtol=0.0, atol=1e-12)
