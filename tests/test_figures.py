"""Figures: the column envelope keeps every extreme, and a figure's bytes do not depend on
what the process drew before (all figures of a process share one matplotlib figure)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from enginehealth.inference.settings import InferenceSettings
from enginehealth.reports import figures
from enginehealth.reports.assessment import assess_results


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
    # a column where the sine is monotone keeps exactly its first and last sample
    col = np.arange(40 * 20, 41 * 20)  # 288-295.2 deg: rising
    assert sorted(set(keep.tolist()) & set(col.tolist())) == [col[0], col[-1]]
    # samples on the edges of the range fall into the first and last column
    edge = figures.column_envelope(np.array([-5.0, 0.0, 720.0, 800.0]),
                                   np.array([1.0, 2.0, 3.0, 4.0]), (0.0, 720.0), 10)
    assert edge.tolist() == [0, 1, 2, 3]
    assert figures.column_envelope(np.zeros(0), np.zeros(0), (0.0, 1.0), 4).size == 0


@pytest.fixture(scope="module")
def figure_inputs(synthetic_result):
    base = synthetic_result("medium-rpm", n_cycles=2)
    fault = synthetic_result("piston-fault", n_cycles=2, seed=7,
                             sector_gain={"piston": (135.0, 360.0, 3.0)})
    a = assess_results([base, fault], {"medium-rpm": base, "piston-fault": base},
                       InferenceSettings.default())
    return fault, base, a.traces["piston-fault"], a.traces["medium-rpm"]


def _draw(tmp_path, inputs, view: str, tag: str) -> bytes:
    d = tmp_path / tag
    d.mkdir(exist_ok=True)
    figures.write_figures(d, *inputs, (2.3, 4.5, 7.1), views=[view])
    return (d / view).read_bytes()


@pytest.mark.parametrize("view", figures.FIGURE_NAMES)
def test_a_figure_does_not_depend_on_the_figures_drawn_before(tmp_path, monkeypatch,
                                                              figure_inputs, view):
    monkeypatch.setattr(figures, "_FIGURE", [])  # a new figure, as in a new process
    fresh = _draw(tmp_path, figure_inputs, view, "fresh")
    fault, base, trace, base_trace = figure_inputs
    # every other view, and a healthy scenario (no baseline lines, no legend entry)
    for other in figures.FIGURE_NAMES:
        _draw(tmp_path, (base, base, base_trace, base_trace), other, "healthy")
        if other != view:
            _draw(tmp_path, figure_inputs, other, "others")
    assert _draw(tmp_path, figure_inputs, view, "again") == fresh


def test_figures_are_opaque_rgb_of_the_fixed_size(tmp_path, figure_inputs):
    figures.write_figures(tmp_path, *figure_inputs, (2.3, 4.5, 7.1))
    for name in figures.FIGURE_NAMES:
        with Image.open(tmp_path / name) as im:
            assert im.mode == "RGB"
            assert im.size == (round(figures.FIGSIZE_IN[0] * figures.DPI),
                               round(figures.FIGSIZE_IN[1] * figures.DPI))


def test_unknown_view_is_refused(tmp_path, figure_inputs):
    with pytest.raises(ValueError, match="unknown view"):
        figures.write_figures(tmp_path, *figure_inputs, (2.3, 4.5, 7.1), views=["x.png"])
