"""Fault severity (enginehealth.calibration.severity): the fitted fault size of simulated
records at severities that are not library grid points.

Independent reason: the truth is the fault field the record was simulated with; the
library never contains it (the truths sit 40 % and 75 % of the way between grid points).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from enginehealth.calibration import severity as sv
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import Scenario
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate
from enginehealth.signals.band import iso_band_gain
from enginehealth.signals.record import VibrationRecord

SPEEDS = (1200.0, 2000.0)
GRID_POINTS = 5


@pytest.fixture(scope="module")
def runtime() -> Runtime:
    return Runtime()


def test_every_factor_field_has_a_component_and_an_action_threshold() -> None:
    fields = sv.severity_fields()
    assert set(fields) == {"piston_damping_factor", "crankshaft_damping_factor",
                           "piston_clearance_factor", "bearing_clearance_factor"}
    owned = {f for c in ("piston", "crankshaft") for f in sv.component_fields(c)}
    assert owned == set(fields)
    for mode, f in sv.MODE_FIELDS.items():
        assert f in fields, mode
    assert set(sv.ACT_THRESHOLDS) == set(fields)
    assert sv.candidate_fields("camshaft", None) == ()
    assert sv.candidate_fields("piston", "piston_slap") == ("piston_clearance_factor",)
    assert sv.candidate_fields("piston", "piston_fatigue") == sv.component_fields("piston")


def test_default_grid_runs_from_healthy_towards_the_fault() -> None:
    g = sv.default_grid("piston_clearance_factor", 5)
    assert g[0] == 1.0 and g[-1] == pytest.approx(5.0)
    assert np.allclose(np.diff(np.log(g)), np.log(5.0) / 4)  # geometric
    g = sv.default_grid("piston_damping_factor", 3)
    assert g[0] == 1.0 and g[-1] == pytest.approx(0.05)


def test_features_of_a_sine_are_its_rms() -> None:
    # order 8 at 1200 rpm = 160 Hz, inside the ISO band; RMS of a sine = A / sqrt 2
    rpm, S, n = 1200.0, 2400, 4
    fs = S * rpm / 120.0
    k = np.arange(n * S)
    crank = (k % S) * 720.0 / S
    v = 3.0 * np.sin(2 * np.pi * 8.0 * rpm / 60.0 * k / fs)
    rec = VibrationRecord("sine", rpm, fs, crank, {"piston": v}, periodic=True)
    f = sv.record_features(rec, "piston")
    assert f.n_cycles == n
    # the ISO 2954 meter's gain at 160 Hz (0.99999..., signals.band.iso_band_gain)
    rms = 3.0 / math.sqrt(2.0) * float(iso_band_gain(np.array([160.0]), rpm)[0])
    assert math.exp(f.mean[0]) == pytest.approx(rms, rel=1e-9)
    assert np.allclose(np.exp(f.mean[1:17]), rms, rtol=1e-2)
    # all of it in the 3-10 order band, none in the others
    assert math.exp(f.mean[18]) == pytest.approx(rms, rel=1e-9)
    assert math.exp(f.mean[17]) < 1e-6 and math.exp(f.mean[19]) < 1e-6
    assert np.all(f.sd < 1e-9)


@pytest.mark.parametrize("rpm", SPEEDS)
def test_severity_off_grid_is_bracketed_and_within_25_percent(runtime: Runtime,
                                                              rpm: float) -> None:
    grids = {f: sv.default_grid(f, GRID_POINTS) for f in sv.severity_fields()}
    libraries = sv.Libraries(runtime=runtime, grids=grids)
    base = simulate(Scenario("healthy", "", rpm=rpm), runtime=runtime).record
    for name in sv.severity_fields():
        g = grids[name]
        truth = g[1] + 0.4 * (g[2] - g[1])
        assert truth not in g
        comp = next(c for c in ("piston", "crankshaft") if name in sv.component_fields(c))
        rec = simulate(Scenario("faulty", "", rpm=rpm, **{name: truth}),
                       runtime=runtime).record
        s = sv.estimate(rec, base, comp, libraries, fields_=[name])
        assert s is not None and s.field == name
        assert s.low <= truth <= s.high, (name, truth, s.describe())
        assert abs(s.factor - truth) <= 0.25 * truth, (name, truth, s.describe())
        assert s.low < s.high  # an interval, not a point


def test_healthy_record_sizes_as_healthy(runtime: Runtime) -> None:
    libraries = sv.Libraries(runtime=runtime,
                             grids={"bearing_clearance_factor": (1.0, 2.0, 3.0, 4.0)})
    settings = SimulationSettings(cycles=6)
    base = simulate(Scenario("healthy", "", rpm=1500.0), runtime=runtime).record
    again = simulate(Scenario("again", "", rpm=1500.0), settings=settings,
                     runtime=runtime).record
    s = sv.estimate(again, base, "crankshaft", libraries, fields_=["bearing_clearance_factor"])
    assert s is not None and s.low <= 1.0 <= s.high and s.factor < 1.25


def test_libraries_built_in_one_batch_are_those_built_one_at_a_time(
        runtime: Runtime, monkeypatch: pytest.MonkeyPatch) -> None:
    """``Libraries.prefetch`` (what a report uses: one set of workers for every library it
    needs) shares the healthy run of one speed and load between its fields; the features
    are bit for bit those of each library built alone."""
    import enginehealth.model.simulate as simulate_module

    settings = SimulationSettings(cycles=2, warmup_cycles=1)
    grids = {"piston_damping_factor": (0.5,), "bearing_clearance_factor": (2.0,)}
    calls: list[int] = []
    real = simulate_module.simulate_many

    def counted(scenarios, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        calls.append(len(scenarios))
        return real(scenarios, *args, **kwargs)

    monkeypatch.setattr(simulate_module, "simulate_many", counted)
    batch = sv.Libraries(settings=settings, runtime=runtime, grids=grids)
    batch.prefetch([(f, 1600.0, 0.75) for f in grids] * 2)  # asked twice: built once
    assert calls == [3]  # one call: two faulty runs and one shared healthy run
    for f in grids:  # each built alone, by the public build_library
        a = batch.get(f, 1600.0, 0.75)
        b = sv.build_library(f, 1600.0, grid=grids[f], load=0.75, settings=settings,
                             runtime=runtime)
        assert a.grid == b.grid and len(a.grid) == 2
        for c in a.features:
            for x, y in zip(a.features[c], b.features[c], strict=True):
                assert np.array_equal(x.mean, y.mean) and np.array_equal(x.sd, y.sd)
    assert calls == [3, 2, 2]
    batch.prefetch([("piston_damping_factor", 1600.0, 0.75)])  # built: nothing to run
    assert calls == [3, 2, 2]
