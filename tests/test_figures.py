"""Figures: every view renders for a simulated and a measured record as a PNG of the stated
size and dpi; the same inputs give the same bytes, whatever was drawn before; the zone bands
sit at the zone limits and the sector flag levels are where the diagnosis flags; the
column envelope keeps every extreme."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from enginehealth import COMPONENTS
from enginehealth.inference.diagnosis.anomaly import (
    DEFAULT_THRESHOLDS,
    compare_features,
    sector_flag_levels,
)
from enginehealth.inference.diagnosis.features import Features
from enginehealth.inference.risk.zones import ZONE_TABLES
from enginehealth.inference.settings import InferenceSettings
from enginehealth.jobs.assess import assess_records
from enginehealth.jobs.scoring import assess_results
from enginehealth.reports import figures
from enginehealth.reports.writer import figure_data

PX_5 = (round(figures.FIGSIZE_IN[0] * figures.DPI), round(figures.FIGSIZE_IN[1] * figures.DPI))
PX_1 = (round(figures.ZONES_FIGSIZE_IN[0] * figures.DPI),
        round(figures.ZONES_FIGSIZE_IN[1] * figures.DPI))


@pytest.fixture(scope="module")
def simulated(synthetic_result):
    """A piston-fault-like synthetic scenario and its healthy baseline, as the writer
    draws them; and the healthy one, its own reference."""
    base = synthetic_result("medium-rpm", n_cycles=2)
    fault = synthetic_result("piston-fault", n_cycles=2, seed=7,
                             sector_gain={"piston": (135.0, 360.0, 3.0)})
    a = assess_results([base, fault], {"medium-rpm": base, "piston-fault": base},
                       InferenceSettings.default())
    return (figure_data(a, fault, base, {}), figure_data(a, base, base, {}), a)


@pytest.fixture(scope="module")
def measured(synthetic_result, tmp_path_factory):
    """A measured record (CSV, three channels) against an earlier record of the engine."""
    d = tmp_path_factory.mktemp("figure-records")
    paths = {}
    for name, gain in (("earlier", 1.0), ("today", 2.5)):
        r = synthetic_result(name, n_cycles=12, fs_hz=12_800.0, seed=3,
                             sector_gain={"crankshaft": (0.0, 90.0, gain)})
        cols = {"time_s": r.t_s}
        for c in ("piston", "crankshaft", "valve_train"):
            cols[f"{c}_velocity_mm_s"] = r.velocity_mm_s[c]
        # a baseline record's speed must be its own (issue 25 item 3): the synthetic
        # signal has too few engine lines for order tracking, so both get a TDC pulse
        cols["tdc_pulse"] = (np.asarray(r.crank_deg) % 720.0 < 10.0).astype(float)
        paths[name] = d / f"{name}.csv"
        pd.DataFrame(cols).to_csv(paths[name], index=False, float_format="%.10g")
    got = assess_records([paths["today"]], rpm=1600.0, baseline=paths["earlier"])
    s = got.assessment.scenarios[0]
    return figure_data(got.assessment, got.results[0], got.baselines[s], got.meta())


def _png(path) -> tuple[tuple[int, int], tuple[float, float], str]:
    with Image.open(path) as im:
        im.load()
        return im.size, tuple(round(v) for v in im.info["dpi"]), im.format


@pytest.mark.parametrize("kind", ["simulated", "healthy", "measured"])
def test_every_figure_renders_as_a_png_of_the_stated_size_and_dpi(tmp_path, simulated,
                                                                  measured, kind):
    data = {"simulated": simulated[0], "healthy": simulated[1], "measured": measured}[kind]
    names = figures.write_figures(tmp_path, data)
    assert names == list(figures.RECORD_FIGURES if kind == "measured"
                         else figures.SCENARIO_FIGURES)
    for name in names:
        size, dpi, fmt = _png(tmp_path / name)
        assert fmt == "PNG" and dpi == (figures.DPI, figures.DPI), name
        assert size == (PX_1 if name == figures.ZONES else PX_5), name
        assert 120 <= figures.DPI <= 150


def test_measured_record_gets_the_trend_and_leaves_unmeasured_panels_empty(measured):
    assert measured.record and figures.TREND in measured.names
    assert set(measured.verdicts) == {"piston", "crankshaft", "valve_train"}
    fig = figures.plot_vibration("/dev/null", measured)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert texts.count("not measured") == 2  # camshaft, timing gear


@pytest.mark.parametrize("view", figures.RECORD_FIGURES)
def test_a_figure_is_byte_identical_whatever_was_drawn_before(tmp_path, simulated, measured,
                                                              view):
    data = measured if view == figures.TREND else simulated[0]
    first = tmp_path / "first"
    first.mkdir()
    figures.write_figures(first, data, views=[view])
    # the same figure object after every other view, of another scenario too
    fig = figures.new_figure()
    for other in (simulated[1], measured):
        for name in other.names:
            figures.PLOTTERS[name](tmp_path / f"other-{name}", other, fig)
    figures.PLOTTERS[view](tmp_path / "again.png", data, fig)
    assert (tmp_path / "again.png").read_bytes() == (first / view).read_bytes()


def test_zone_bands_are_at_the_zone_limits(tmp_path, simulated):
    data = simulated[0]
    fig = figures.plot_zones(tmp_path / "z.png", data)
    (ax,) = fig.axes
    bands = [p for p in ax.patches if str(p.get_label()).startswith("zone ")]
    assert [p.get_label() for p in bands] == ["zone A", "zone B", "zone C", "zone D"]
    lims = ZONE_TABLES["iso10816-3-group2-flexible"].limits_mm_s  # 2.3 / 4.5 / 7.1 mm/s
    # the band's own vertices in data x (a Rectangle from matplotlib 3.9 on, a Polygon
    # before: both through their patch transform)
    boxes = [p.get_path().transformed(p.get_patch_transform()).get_extents() for p in bands]
    edges = [(b.x0, b.x1) for b in boxes]
    assert [e[0] for e in edges] == pytest.approx([0.0, *lims])
    assert [e[1] for e in edges[:3]] == pytest.approx(list(lims))
    assert edges[3][1] >= 11.2  # zone D drawn to the next severity grade at least
    # one bar per component, at its judged RMS
    bars = ax.containers[0]
    assert [b.get_width() for b in bars] == pytest.approx(
        [data.verdicts[c].vrms_mm_s for c in COMPONENTS])


def test_sector_flag_levels_are_where_the_diagnosis_flags(tmp_path, simulated):
    data, _, a = simulated
    piston = data.verdicts["piston"]
    rec, ref, level = figures.sector_levels(data, "piston")
    assert level is not None
    above = {i for i in range(rec.size) if rec[i] >= level[i]}
    amp = a.anomalies["piston-fault"]["piston"]
    assert amp.amplitude
    # the amplitude sectors are exactly those at or above the level (the spread adds the
    # sectors of its spikes)
    assert above and above <= set(piston.flagged_sectors)
    assert all(135.0 <= 45 * i < 360.0 for i in above)
    # the baseline drawn is the one judged: its sectors give the judged ratios
    eps = DEFAULT_THRESHOLDS.sector_floor_fraction * piston.baseline_vrms_mm_s + 1e-6
    np.testing.assert_allclose((rec + eps) / (ref + eps), amp.sector_ratios, rtol=1e-9)
    fig = figures.plot_sectors(tmp_path / "s.png", data)
    drawn = fig.axes[0].collections[-1].get_segments()  # the flag-level segments
    np.testing.assert_allclose([s[0][1] for s in drawn], level)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 10.0), min_size=16, max_size=16),
       st.lists(st.floats(0.0, 10.0), min_size=16, max_size=16),
       st.floats(0.01, 10.0))
def test_sector_flag_level_agrees_with_compare_features(base, rec, vb):
    def feats(v: float, sectors: list[float]) -> Features:
        return Features(v, tuple(sectors), tuple(sectors), 3.0, 3.0, 100.0)

    an = compare_features("piston", feats(vb, rec), feats(vb, base))
    level = sector_flag_levels(base, vb)
    s = np.asarray(rec)
    clear = np.abs(s - level) > 1e-9 * (1.0 + level)  # away from a tie
    flagged = np.zeros(16, dtype=bool)
    flagged[list(an.sectors)] = True
    assert np.array_equal(flagged[clear], (s >= level)[clear])


def test_order_spectrum_of_a_sine_on_an_order_line():
    """A sine of amplitude A at order 1.5 gives one line of RMS A / sqrt 2 at 1.5."""
    rpm, fs, cycles = 1200.0, 9600.0, 4
    n = int(cycles * 120.0 / rpm * fs)
    t = np.arange(n) / fs
    x = 3.0 * np.sin(2 * np.pi * 1.5 * rpm / 60.0 * t) + 0.7
    order, amp = figures.order_spectrum(x, fs, rpm)
    k = int(np.argmax(amp))
    assert order[k] == pytest.approx(1.5)
    assert amp[k] == pytest.approx(3.0 / np.sqrt(2.0), rel=1e-12)
    assert np.delete(amp, k).max() < 1e-12


def test_cycle_levels_are_the_rms_of_each_cycle():
    """A running RMS constant within each cycle at 1, 2, 3 mm/s gives those levels."""
    rpm = 1200.0  # 0.1 s per cycle
    t = np.arange(300) * 0.001
    trace = pd.DataFrame({"t_s": t, "piston_running_rms_mm_s": 1.0 + np.floor(t / 0.1)})
    n, lv = figures.cycle_levels(trace, "piston", rpm)
    assert n.tolist() == [1.0, 2.0, 3.0]
    np.testing.assert_allclose(lv, [1.0, 2.0, 3.0])


def test_labels_are_readable_and_a_healthy_scenario_is_the_reference(tmp_path, simulated):
    fault, healthy, _ = simulated
    assert figures.label_of("timing_gear") == "Timing gear"
    fig = figures.plot_vibration(tmp_path / "v.png", healthy)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend[0] == "medium-rpm (reference)" and len(legend) == 2
    fig = figures.plot_vibration(tmp_path / "v.png", fault)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend[:2] == ["piston-fault", "reference: medium-rpm"]
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels[3] == "Timing gear\n[mm/s]" and not any("_" in s for s in labels)
    # the four valve events at the model's timing, each drawn on every panel
    marks = fig.axes[0].collections[2].get_segments()
    assert sorted(s[0][0] for s in marks) == [135.0, 345.0, 372.0, 580.0]


def test_unknown_view_is_refused(tmp_path, simulated):
    with pytest.raises(ValueError, match="unknown view"):
        figures.write_figures(tmp_path, simulated[0], views=["x.png"])
    with pytest.raises(ValueError, match="unknown view"):  # a scenario has no trend
        figures.write_figures(tmp_path, simulated[0], views=[figures.TREND])


# --------------------------------------------------------------------------------------
# the column envelope
# --------------------------------------------------------------------------------------

def _runs(x: np.ndarray, x_range: tuple[float, float], n_columns: int) -> list[np.ndarray]:
    """Sample indices of each run of consecutive samples in one column (reference loop)."""
    lo, hi = x_range
    col = [min(max(int(np.floor((v - lo) * n_columns / (hi - lo))), 0), n_columns - 1)
           for v in x]
    runs, current = [], [0]
    for i in range(1, x.size):
        if col[i] == col[i - 1]:
            current.append(i)
        else:
            runs.append(np.array(current))
            current = [i]
    runs.append(np.array(current))
    return runs


def test_envelope_of_noisy_cycles_holds_each_columns_true_min_and_max():
    rng = np.random.default_rng(3)
    n_cycle, cycles = 700, 3
    x = np.tile(np.arange(n_cycle) * (720.0 / n_cycle), cycles)  # wraps to 0 each cycle
    y = rng.standard_normal(x.size)
    keep = figures.column_envelope(x, y, (0.0, 720.0), 97)
    assert np.all(np.diff(keep) > 0)
    kept = set(keep.tolist())
    runs = _runs(x, (0.0, 720.0), 97)
    assert len(runs) == 97 * cycles  # a new cycle starts new runs
    for idx in runs:
        # the first sample holding the run's minimum and maximum, and nothing else
        assert {int(idx[np.argmin(y[idx])]), int(idx[np.argmax(y[idx])])} == \
            kept.intersection(idx.tolist())
    assert keep.size <= 2 * len(runs)


def test_envelope_of_a_sine_keeps_its_peaks_and_a_monotone_column_its_ends():
    n = 2000
    x = np.arange(n) * (720.0 / n)
    y = np.sin(2 * np.pi * x / 360.0)  # two periods, peaks at 90, 450 and troughs 270, 630
    keep = figures.column_envelope(x, y, (0.0, 720.0), 100)  # 20 samples per column
    assert y[keep].max() == y.max() and y[keep].min() == y.min()
    assert keep[0] == 0 and keep[-1] == n - 1
    col = np.arange(40 * 20, 41 * 20)  # 288-295.2 deg: rising
    assert sorted(set(keep.tolist()) & set(col.tolist())) == [col[0], col[-1]]
    edge = figures.column_envelope(np.array([-5.0, 0.0, 720.0, 800.0]),
                                   np.array([1.0, 2.0, 3.0, 4.0]), (0.0, 720.0), 10)
    assert edge.tolist() == [0, 1, 2, 3]
    assert figures.column_envelope(np.zeros(0), np.zeros(0), (0.0, 1.0), 4).size == 0


def test_the_vibration_figure_draws_the_envelope_with_every_extreme(simulated,
                                                                  synthetic_result):
    import dataclasses

    dense = synthetic_result("piston-fault", n_cycles=2, fs_hz=80_000.0, seed=7)
    data = dataclasses.replace(simulated[0], result=dense)  # 7.4 samples per pixel column
    fig = figures.plot_vibration("/dev/null", data)
    line = fig.axes[0].lines[0]
    y = np.asarray(line.get_ydata(), dtype=float)
    v = data.result.velocity_mm_s["piston"]
    assert np.nanmax(y) == v.max() and np.nanmin(y) == v.min()
    kept = int(np.isfinite(y).sum())
    assert kept < v.size  # reduced: at most two samples per pixel column and cycle
    assert kept <= 2 * figures.ENVELOPE_COLUMNS * round(data.result.n_cycles)
