"""The cheaper ``assess`` paths of issue 14 give the judgement of the plain ones.

* :class:`~enginehealth.jobs.assess.BaselineCache`: a cached model baseline is the one
  simulated (same arrays, read-only), keyed on everything that decides it, bounded;
  a record judged with a warm cache gets the summary of a cold run, value for value.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from enginehealth import COMPONENTS
from enginehealth.errors import InputError
from enginehealth.jobs.assess import BaselineCache, assess_records
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate

SETTINGS = SimulationSettings(cycles=10)


@pytest.fixture(scope="module")
def runtime() -> Runtime:
    return Runtime()


@pytest.fixture(scope="module")
def record(runtime, tmp_path_factory) -> Path:
    sim = simulate(PRESETS["piston-fault"], settings=SETTINGS, runtime=runtime)
    rng = np.random.default_rng(3)
    cols = {"time_s": sim.t_s}
    for c in COMPONENTS:
        x = sim.acceleration_m_s2[c]
        cols[f"{c}_accel_m_s2"] = x + 0.01 * np.sqrt(np.mean(x ** 2)) * rng.standard_normal(x.size)
    path = tmp_path_factory.mktemp("speed") / "piston.csv"
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.10g")
    return path


def test_a_cached_baseline_is_simulated_once_per_key_and_read_only(runtime):
    cache = BaselineCache(size=2)
    a = cache.get(1600.0, 768, settings=SETTINGS, runtime=runtime)
    b = cache.get(1600.0, 768, settings=SETTINGS, runtime=runtime)
    assert b is a and (cache.hits, cache.misses) == (1, 1)
    assert not a[1].velocity_mm_s["piston"].flags.writeable
    with pytest.raises(ValueError):
        a[1].velocity_mm_s["piston"][0] = 1.0
    # everything that decides the simulation is in the key
    stiffer = ParameterSet.default().with_overrides(
        {"crankshaft": {"crank_stiffness_n_m_rad": 1.3e5}})
    others = [dict(rpm=1700.0, samples_per_cycle=768), dict(rpm=1600.0, samples_per_cycle=784),
              dict(rpm=1600.0, samples_per_cycle=768, load=1.0)]
    for kw in others:
        cache.get(settings=SETTINGS, runtime=runtime, **kw)
    assert cache.misses == 1 + len(others) and len(cache) == 2   # bounded, LRU
    longer = dataclasses.replace(SETTINGS, cycles=11)
    c = cache.get(1600.0, 768, settings=longer, runtime=runtime)
    assert c[1].t_s.size == 11 * 768 and cache.misses == 2 + len(others)
    cache.get(1600.0, 768, params=stiffer, settings=SETTINGS, runtime=runtime)
    assert cache.misses == 3 + len(others)
    with pytest.raises(InputError, match="size"):
        BaselineCache(size=0)


def test_a_warm_cache_gives_the_judgement_of_a_cold_run(record, runtime):
    cache = BaselineCache()
    cold = assess_records([record], rpm=1600.0, settings=SETTINGS, runtime=runtime,
                          severity=False)
    first = assess_records([record], rpm=1600.0, settings=SETTINGS, runtime=runtime,
                           severity=False, baseline_cache=cache)
    warm = assess_records([record], rpm=1600.0, settings=SETTINGS, runtime=runtime,
                          severity=False, baseline_cache=cache)
    assert (cache.hits, cache.misses) == (1, 1)
    for got in (first, warm):
        pd.testing.assert_frame_equal(got.assessment.summary, cold.assessment.summary)
    assert warm.assessment.summary.set_index("component").loc["piston", "anomaly"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_shape_features_of_a_periodic_signal_do_not_depend_on_the_cycle_count(seed):
    """evidence.SYNC_FEATURE_CYCLES: the features of a synchronous average tiled twice
    equal those of the same average tiled 40 times (what a long record used to tile),
    each of them an average or maximum over identical cycles or a ratio of line powers."""
    from enginehealth.inference.diagnosis.evidence import SYNC_FEATURE_CYCLES
    from enginehealth.inference.diagnosis.features import signal_features

    S, rpm = 768, 1600.0
    fs = S * rpm / 120.0
    rng = np.random.default_rng(seed)
    k = np.arange(1, 120)
    phase = 2 * np.pi * np.arange(S) / S
    avg = (rng.uniform(0, 1, k.size) / k) @ np.cos(np.outer(k, phase)
                                                   + rng.uniform(0, 2 * np.pi, k.size)[:, None])
    avg[300:310] += 3.0 * np.hanning(10)          # a sharp event in one sector

    def features(n):
        x = np.tile(avg, n)
        crank = (np.arange(x.size) % S) * (720.0 / S)
        return signal_features(x, fs, rpm, crank, band_limited=x)

    short, long = features(SYNC_FEATURE_CYCLES), features(40)
    for name in ("vrms_mm_s", "kurtosis", "crest_factor", "centroid_hz"):
        assert getattr(short, name) == pytest.approx(getattr(long, name), rel=1e-9), name
    np.testing.assert_allclose(short.sector_rms_mm_s, long.sector_rms_mm_s, rtol=1e-9)
    np.testing.assert_allclose(short.sector_peak_mm_s, long.sector_peak_mm_s, rtol=0)
    assert short.vrms_mm_s == pytest.approx(np.sqrt(np.mean(avg ** 2)), rel=1e-12)


def test_the_assess_job_hands_its_caches_to_assess_records(monkeypatch, tmp_path):
    """``assess(baseline_cache=..., signatures=...)`` passes both to ``assess_records``
    as given (a monitoring loop or the formats benchmark shares them across calls); by
    default the signatures are built per call (``True``)."""
    import importlib

    from enginehealth.inference.diagnosis.signatures import SignatureLibrary

    job = importlib.import_module("enginehealth.jobs.assess")  # the module, not the job

    seen: list[dict] = []

    def fake(sources, **kw):
        seen.append(kw)
        raise InputError("stop here")

    monkeypatch.setattr(job, "assess_records", fake)
    cache, library = BaselineCache(), SignatureLibrary()
    for kw in ({"baseline_cache": cache, "signatures": library}, {}):
        with pytest.raises(InputError, match="stop here"):
            job.assess([tmp_path / "r.csv"], out=None, **kw)
    assert seen[0]["baseline_cache"] is cache and seen[0]["signatures"] is library
    assert seen[1]["baseline_cache"] is None and seen[1]["signatures"] is True
