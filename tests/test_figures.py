"""Figures: the column envelope keeps every extreme; the panels choose the ticks, tick
labels and autoscaled limits that matplotlib's own axes choose for the same layout; and a
figure's bytes do not depend on what the process drew before (one canvas per process)."""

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
    monkeypatch.setattr(figures, "_CANVAS", [])  # a new canvas, as in a new process
    fresh = _draw(tmp_path, figure_inputs, view, "fresh")
    fault, base, trace, base_trace = figure_inputs
    # every other view, and a healthy scenario (no baseline lines, no legend entry)
    for other in figures.FIGURE_NAMES:
        _draw(tmp_path, (base, base, base_trace, base_trace), other, "healthy")
        if other != view:
            _draw(tmp_path, figure_inputs, other, "others")
    assert _draw(tmp_path, figure_inputs, view, "again") == fresh


def test_figures_are_opaque_rgb_of_the_fixed_size(tmp_path, figure_inputs):
    for name in figures.FIGURE_NAMES:
        figures.write_figures(tmp_path, *figure_inputs, (2.3, 4.5, 7.1), views=[name])
        # every pixel opaque, so storing RGB only loses nothing
        assert (np.asarray(figures._CANVAS[0].renderer.buffer_rgba())[..., 3] == 255).all()
    for name in figures.FIGURE_NAMES:
        with Image.open(tmp_path / name) as im:
            assert im.mode == "RGB"
            assert im.size == (round(figures.FIGSIZE_IN[0] * figures.DPI),
                               round(figures.FIGSIZE_IN[1] * figures.DPI))


def test_unknown_view_is_refused(tmp_path, figure_inputs):
    with pytest.raises(ValueError, match="unknown view"):
        figures.write_figures(tmp_path, *figure_inputs, (2.3, 4.5, 7.1), views=["x.png"])


def _matplotlib_axes():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figures.FIGSIZE_IN, dpi=figures.DPI)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=figures.LEFT, right=figures.RIGHT, top=figures.TOP,
                        bottom=figures.BOTTOM, hspace=figures.HSPACE)
    return fig, fig.subplots(5, 1, sharex=True)


@pytest.mark.parametrize("lo, hi", [(0.0, 5.5), (0.0, 6.5), (0.0, 11.4), (0.0, 25.3),
                                    (-11.7, 16.2), (-3.52, 7.71), (0.0, 0.0021),
                                    (-0.03, 0.6), (99.1, 99.7), (1e-6, 4e-6)])
def test_ticks_and_labels_are_matplotlibs(lo, hi):
    fig, axes = _matplotlib_axes()
    for ax in axes:
        ax.set_ylim(lo, hi)
    axes[-1].set_xlim(lo, hi)
    fig.canvas.draw()
    for axis, mpl_axis in (("y", axes[1].yaxis), ("x", axes[-1].xaxis)):
        locs, labels, offset = figures.ticks(lo, hi, axis)
        view = mpl_axis.get_view_interval()
        want = [t for t in mpl_axis.get_major_ticks()[:len(mpl_axis.get_majorticklocs())]]
        shown = [(t.get_loc(), t.label1.get_text()) for t in want
                 if view[0] - 1e-9 * (hi - lo) <= t.get_loc() <= view[1] + 1e-9 * (hi - lo)]
        np.testing.assert_allclose(locs, [loc for loc, _ in shown], rtol=0, atol=1e-12)
        assert labels == [lab for _, lab in shown]
        assert offset == mpl_axis.get_major_formatter().get_offset()


@pytest.mark.parametrize("data", [[0.1, 3.7], [-2.0, 5.0], [4.0, 4.0], [0.0, 0.0],
                                  [np.nan, 1.0, 2.5], [-1e-3, 2e-3]])
def test_autoscaled_limits_are_matplotlibs(data):
    fig, axes = _matplotlib_axes()
    axes[0].plot(np.arange(len(data)), data)
    fig.canvas.draw()
    np.testing.assert_allclose(figures.data_limits(np.asarray(data)), axes[0].get_ylim(),
                               rtol=1e-12, atol=1e-15)
    assert figures.data_limits(np.array([np.nan])) == (0.0, 1.0)


def test_png_bytes_read_back_as_the_same_pixels(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(7, 5, 3), dtype=np.uint8)
    rgb[2:5] = 255  # flat rows, as in the plots
    path = tmp_path / "x.png"
    path.write_bytes(figures.png_bytes(rgb, 80))
    with Image.open(path) as im:
        assert im.mode == "RGB" and im.size == (5, 7)
        np.testing.assert_array_equal(np.asarray(im), rgb)
        assert im.info["dpi"] == pytest.approx((80, 80), abs=0.02)
    assert figures.png_bytes(rgb, 80) == path.read_bytes()


@pytest.mark.parametrize("s, size, angle", [("0.25", 10.0, 0.0), ("−2.5", 10.0, 0.0),
                                            ("piston", 10.0, 90.0), ("[mm/s]", 10.0, 90.0),
                                            (" level 1 | 2", 6.0, 0.0),
                                            ("medium-rpm: fuzzy risk score", 12.0, 0.0),
                                            ("gjpqy|ÅÉ", 10.0, 0.0), ("gjpqy|ÅÉ", 10.0, 90.0),
                                            ("tilted", 10.0, 45.0)])
def test_a_copied_text_is_the_pixels_draw_text_gives(s, size, angle):
    from matplotlib.backends.backend_agg import RendererAgg

    canvas = figures._Canvas()
    canvas.clear()
    canvas._draw_text(s, 200.0, 300.0, size, angle, "black")
    canvas._draw_text(s, 200.0, 300.0, size, angle, "black")  # drawn again from the cache
    copied = np.asarray(canvas.renderer.buffer_rgba()).copy()
    direct = figures._Canvas()
    direct.clear()
    gc = direct.renderer.new_gc()
    gc.set_foreground((0.0, 0.0, 0.0, 1.0), isRGBA=True)
    gc.set_antialiased(True)
    for _ in range(2):
        direct.renderer.draw_text(gc, 200.0, direct.height - 300.0, s, canvas.font(size), angle)
    assert isinstance(direct.renderer, RendererAgg)
    np.testing.assert_array_equal(copied, np.asarray(direct.renderer.buffer_rgba()))
