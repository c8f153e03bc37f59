"""Drawing machinery: the column envelope keeps every extreme; the panels choose the ticks,
tick labels and autoscaled limits that matplotlib's own axes choose for the same layout; the
PNG encoder and the copied texts give the very pixels."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from enginehealth.reports import canvas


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
    keep = canvas.column_envelope(x, y, (0.0, 720.0), 97)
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
    keep = canvas.column_envelope(x, y, (0.0, 720.0), 100)  # 20 samples per column
    assert y[keep].max() == y.max() and y[keep].min() == y.min()
    assert keep[0] == 0 and keep[-1] == n - 1
    # a column where the sine is monotone keeps exactly its first and last sample
    col = np.arange(40 * 20, 41 * 20)  # 288-295.2 deg: rising
    assert sorted(set(keep.tolist()) & set(col.tolist())) == [col[0], col[-1]]
    # samples on the edges of the range fall into the first and last column
    edge = canvas.column_envelope(np.array([-5.0, 0.0, 720.0, 800.0]),
                                   np.array([1.0, 2.0, 3.0, 4.0]), (0.0, 720.0), 10)
    assert edge.tolist() == [0, 1, 2, 3]
    assert canvas.column_envelope(np.zeros(0), np.zeros(0), (0.0, 1.0), 4).size == 0


def _matplotlib_axes():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=canvas.FIGSIZE_IN, dpi=canvas.DPI)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=canvas.LEFT, right=canvas.RIGHT, top=canvas.TOP,
                        bottom=canvas.BOTTOM, hspace=canvas.HSPACE)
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
        locs, labels, offset = canvas.ticks(lo, hi, axis)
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
    np.testing.assert_allclose(canvas.data_limits(np.asarray(data)), axes[0].get_ylim(),
                               rtol=1e-12, atol=1e-15)
    assert canvas.data_limits(np.array([np.nan])) == (0.0, 1.0)


def test_png_bytes_read_back_as_the_same_pixels(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(7, 5, 3), dtype=np.uint8)
    rgb[2:5] = 255  # flat rows, as in the plots
    path = tmp_path / "x.png"
    path.write_bytes(canvas.png_bytes(rgb, 80))
    with Image.open(path) as im:
        assert im.mode == "RGB" and im.size == (5, 7)
        np.testing.assert_array_equal(np.asarray(im), rgb)
        assert im.info["dpi"] == pytest.approx((80, 80), abs=0.02)
    assert canvas.png_bytes(rgb, 80) == path.read_bytes()


@pytest.mark.parametrize("s, size, angle", [("0.25", 10.0, 0.0), ("−2.5", 10.0, 0.0),
                                            ("piston", 10.0, 90.0), ("[mm/s]", 10.0, 90.0),
                                            (" level 1 | 2", 6.0, 0.0),
                                            ("medium-rpm: fuzzy risk score", 12.0, 0.0),
                                            ("gjpqy|ÅÉ", 10.0, 0.0), ("gjpqy|ÅÉ", 10.0, 90.0),
                                            ("tilted", 10.0, 45.0)])
def test_a_copied_text_is_the_pixels_draw_text_gives(s, size, angle):
    from matplotlib.backends.backend_agg import RendererAgg

    copy = canvas.Canvas()
    copy.clear()
    copy._draw_text(s, 200.0, 300.0, size, angle, "black")
    copy._draw_text(s, 200.0, 300.0, size, angle, "black")  # drawn again from the cache
    copied = np.asarray(copy.renderer.buffer_rgba()).copy()
    direct = canvas.Canvas()
    direct.clear()
    gc = direct.renderer.new_gc()
    gc.set_foreground((0.0, 0.0, 0.0, 1.0), isRGBA=True)
    gc.set_antialiased(True)
    for _ in range(2):
        direct.renderer.draw_text(gc, 200.0, direct.height - 300.0, s, copy.font(size), angle)
    assert isinstance(direct.renderer, RendererAgg)
    np.testing.assert_array_equal(copied, np.asarray(direct.renderer.buffer_rgba()))
