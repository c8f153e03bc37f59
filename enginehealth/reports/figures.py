"""PNG figures of a scenario, the four views of the source study, baseline overlaid.

``vibration.png``
    vibration velocity of each component against crank angle over the 720-degree cycle
    (all kept cycles drawn over one another, so a "thicker" waveform shows as such);
``rms_trace.png``
    running velocity RMS (window of one 45-degree sector) against time, with the ISO zone limits;
``impact_trace.png``
    fuzzy impact of the running RMS (1..5);
``risk_trace.png``
    fuzzy risk score of the impact trace and the component's likelihood (1..25), with the
    risk-level band edges.

Each figure has one panel per component and draws the healthy baseline as a thin dark line over
the scenario's red. Figures are deterministic: fixed size and dpi, no software or date
metadata, so the same data give the same bytes.

Drawing: the figures have one fixed layout (five stacked panels sharing the x axis), so they
are drawn straight onto matplotlib's Agg renderer (:class:`_Canvas`) with matplotlib's own
tick choice (:class:`~matplotlib.ticker.MaxNLocator` as the default ``AutoLocator`` sets it
up for these panel sizes), tick labels (:class:`~matplotlib.ticker.ScalarFormatter`),
fonts, line styles and autoscale margins, and the look of a ``Figure`` with
``subplots(5, 1, sharex=True)`` and ``subplots_adjust(left=0.13, right=0.98, top=0.95,
bottom=0.06, hspace=0.12)``. A report draws 20 figures; matplotlib's figure, axes and tick
artists cost about 90 ms a figure, most of it Python bookkeeping, the renderer calls about
a third of that, and leaving out ``matplotlib.figure`` and ``matplotlib.axes`` halves the
import. matplotlib is imported inside the plotting functions only. The vibration traces are
drawn as their per-pixel-column envelope (:func:`column_envelope`: every peak is kept), each
distinct text is rendered once per process and copied, and the PNG is written as RGB (the
figure is opaque) with the "up" filter at zlib level 2 (:func:`png_bytes`).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from enginehealth import COMPONENTS
from enginehealth.model.result import SimulationResult

#: File names of the four views, in the order the reports list them.
FIGURE_NAMES: tuple[str, ...] = ("vibration.png", "rms_trace.png", "impact_trace.png",
                                 "risk_trace.png")

FIGSIZE_IN = (8.0, 10.0)
DPI = 80
BASELINE_COLOUR = "0.15"
SCENARIO_COLOUR = "tab:red"
LIMIT_COLOUR = "tab:blue"
GRID_COLOUR = "#b0b0b0"
#: Panel layout as figure fractions (the ``subplots_adjust`` of the module docstring).
LEFT, RIGHT, TOP, BOTTOM, HSPACE = 0.13, 0.98, 0.95, 0.06, 0.12
#: matplotlib's default sizes [pt]: tick labels, axis labels, title, legend, limit labels,
#: tick length and pad, axis label pad, line widths of grid, ticks, spines, legend frame.
TICK_FONT, LABEL_FONT, TITLE_FONT, LEGEND_FONT, LIMIT_FONT = 10.0, 10.0, 12.0, 7.0, 6.0
TICK_LENGTH, TICK_PAD, LABEL_PAD, OFFSET_PAD = 3.5, 3.5, 4.0, 3.0
GRID_LW, TICK_LW, SPINE_LW, LEGEND_LW = 0.3, 0.8, 0.8, 1.0
#: Autoscale margin of a data range (matplotlib's ``axes.xmargin`` / ``ymargin``).
MARGIN = 0.05

#: Risk-score edges between the levels 1|2, 2|3, 3|4, 4|5 (bands 1–5, 6–11, 12–15, 16–19).
RISK_BAND_EDGES = (5.5, 11.5, 15.5, 19.5)

#: zlib level of the PNGs (6 gains 10 % in size at twice the time).
PNG_COMPRESS_LEVEL = 2
#: Crank-angle span of the vibration plot [deg].
CYCLE_DEG = 720.0
#: Pixel columns the vibration traces are reduced to: the axes' width in pixels (544;
#: 2400 samples per cycle are 4.4 per column).
ENVELOPE_COLUMNS = round(FIGSIZE_IN[0] * DPI * (RIGHT - LEFT))


class _Canvas:
    """One figure of five stacked panels, drawn with matplotlib's Agg renderer.

    Coordinates are pixels from the bottom left; sizes of fonts and lines are in points,
    as in matplotlib. The renderer is cleared for every figure, so a figure's bytes do not
    depend on what was drawn before.
    """

    def __init__(self) -> None:
        from matplotlib.backends.backend_agg import RendererAgg
        from matplotlib.font_manager import FontProperties

        self.width, self.height = round(FIGSIZE_IN[0] * DPI), round(FIGSIZE_IN[1] * DPI)
        self.renderer = RendererAgg(self.width, self.height, DPI)
        self._fonts: dict[float, Any] = {}
        self._metrics: dict[tuple[str, float], tuple[float, float, float]] = {}
        self._sprites: dict[tuple[Any, ...], tuple[np.ndarray | None, int, int]] = {}
        self._font_properties = FontProperties
        # panel boxes (x0, y0, x1, y1) from the top, as matplotlib's gridspec places them
        cell = (TOP - BOTTOM) / (len(COMPONENTS) + HSPACE * (len(COMPONENTS) - 1))
        self.boxes = []
        for k in range(len(COMPONENTS)):
            top = TOP - k * cell * (1.0 + HSPACE)
            self.boxes.append((LEFT * self.width, (top - cell) * self.height,
                               RIGHT * self.width, top * self.height))

    # -- primitives --------------------------------------------------------------------

    @staticmethod
    def px(points: float) -> float:
        """Points to pixels."""
        return points * DPI / 72.0

    def clear(self) -> None:
        """A white, opaque figure."""
        self.renderer.clear()
        w, h = self.width, self.height
        self.fill([(0, 0), (w, 0), (w, h), (0, h)], "white")

    def _gc(self, colour: Any, lw: float, alpha: float | None, clip: Any, dashed: bool,
            capstyle: str) -> Any:
        from matplotlib.colors import to_rgba
        from matplotlib.transforms import Bbox

        gc = self.renderer.new_gc()
        gc.set_foreground(to_rgba(colour), isRGBA=True)
        gc.set_alpha(alpha)
        gc.set_linewidth(lw)
        gc.set_antialiased(True)
        gc.set_capstyle("butt" if dashed else capstyle)
        gc.set_joinstyle("round")
        if dashed:  # matplotlib's "--", scaled with the line width
            gc.set_dashes(0.0, [3.7 * lw, 1.6 * lw])
        if clip is not None:
            gc.set_clip_rectangle(Bbox.from_extents(*clip))
        return gc

    def line(self, x: np.ndarray, y: np.ndarray, colour: Any, lw: float,
             alpha: float | None = None, clip: Any = None, dashed: bool = False,
             capstyle: str = "projecting") -> None:
        """A polyline (NaN breaks it) in pixels; ``lw`` in points."""
        from matplotlib.path import Path as MplPath
        from matplotlib.transforms import IdentityTransform

        gc = self._gc(colour, lw, alpha, clip, dashed, capstyle)
        self.renderer.draw_path(gc, MplPath(np.column_stack([x, y])), IdentityTransform())
        gc.restore()

    def segments(self, starts: np.ndarray, ends: np.ndarray, colour: Any, lw: float,
                 capstyle: str = "projecting") -> None:
        """Straight segments from ``starts`` to ``ends`` (arrays of shape (n, 2)), one path."""
        from matplotlib.path import Path as MplPath
        from matplotlib.transforms import IdentityTransform

        if len(starts) == 0:
            return
        verts = np.empty((2 * len(starts), 2))
        verts[0::2], verts[1::2] = starts, ends
        codes = np.tile([MplPath.MOVETO, MplPath.LINETO], len(starts)).astype(np.uint8)
        gc = self._gc(colour, lw, None, None, False, capstyle)
        self.renderer.draw_path(gc, MplPath(verts, codes), IdentityTransform())
        gc.restore()

    def fill(self, corners: Any, face: Any, edge: Any = None, lw: float = 0.0,
             alpha: float | None = None, path: Any = None) -> None:
        """A filled polygon (``corners``) or ``path``, with an edge of ``lw`` points."""
        from matplotlib.colors import to_rgba
        from matplotlib.path import Path as MplPath
        from matplotlib.transforms import IdentityTransform

        gc = self._gc(edge if edge is not None else face, lw, alpha, None, False,
                      "projecting")
        gc.set_joinstyle("miter")
        if edge is None:
            gc.set_linewidth(0.0)
        outline = path if path is not None else MplPath(np.vstack([corners, corners[:1]]),
                                                      closed=True)
        rgb = to_rgba(face)
        self.renderer.draw_path(gc, outline, IdentityTransform(),
                                rgb if alpha is None else (*rgb[:3], alpha))
        gc.restore()

    def font(self, size: float) -> Any:
        """matplotlib's default font at ``size`` points."""
        if size not in self._fonts:
            self._fonts[size] = self._font_properties(size=size)
        return self._fonts[size]

    def metrics(self, s: str, size: float) -> tuple[float, float, float]:
        """Width, height and descent [px] of one line, at least those of "lp" (matplotlib
        lays every line out with the height of "lp")."""
        key = (s, size)
        if key not in self._metrics:
            w, h, d = self.renderer.get_text_width_height_descent(s, self.font(size), False)
            _, lp_h, lp_d = self.renderer.get_text_width_height_descent("lp", self.font(size),
                                                                        False)
            self._metrics[key] = (w, max(h, lp_h), max(d, lp_d))
        return self._metrics[key]

    def text(self, s: str, x: float, y: float, size: float, ha: str = "left",
             va: str = "baseline", colour: Any = "black") -> tuple[float, float, float, float]:
        """One line of text anchored at (x, y) as matplotlib aligns it; returns its box
        (x0, y0, x1, y1)."""
        w, h, d = self.metrics(s, size)
        x0 = x - {"left": 0.0, "center": w / 2.0, "right": w}[ha]
        base = y - {"top": h - d, "bottom": -d, "center": h / 2.0 - d, "baseline": 0.0,
                    "center_baseline": (h - d) / 2.0}[va]
        self._draw_text(s, x0, base, size, 0.0, colour)
        return x0, base - d, x0 + w, base - d + h

    def vertical_label(self, lines: Sequence[str], x: float, y: float, size: float) -> None:
        """Lines rotated by 90 degrees, the block's bottom (right after rotation) centred
        on (x, y): matplotlib's y-axis label (``rotation_mode="anchor"``)."""
        metrics = [self.metrics(s, size) for s in lines]
        _, lp_h, lp_d = self.metrics("lp", size)
        ys, cursor = [], 0.0  # baselines below the block top, unrotated
        for i, (_, h, d) in enumerate(metrics):
            cursor = -(h - d) if i == 0 else cursor - max((lp_h - lp_d) * 1.2, (h - d) * 1.2)
            ys.append(cursor)
            cursor -= d
        bottom = ys[-1] - metrics[-1][2]
        for s, (w, _, _), yb in zip(lines, metrics, ys, strict=True):
            # each line centred on the anchor (multialignment "center"), then rotated
            along, up = -w / 2.0, yb - bottom
            self._draw_text(s, x - up, y + along, size, 90.0, "black")

    def _draw_text(self, s: str, x: float, baseline: float, size: float, angle: float,
                   colour: Any) -> None:
        """Text with its baseline start at the pixel nearest (x, baseline).

        Each distinct text is rendered once per process (:meth:`_sprite`) and then copied
        onto the canvas: 5 us instead of 400 us, and tick labels, axis labels and legends
        repeat across the figures. The copy is the very pixels ``draw_text`` gives at a
        whole-pixel position (tested).
        """
        key = (s, size, angle, colour)
        if key not in self._sprites:
            self._sprites[key] = self._sprite(s, size, angle, colour)
        image, dx, dy = self._sprites[key]
        if image is not None:
            gc = self.renderer.new_gc()
            self.renderer.draw_image(gc, round(x) + dx, round(baseline) + dy, image)
            gc.restore()

    def _sprite(self, s: str, size: float, angle: float, colour: Any
                ) -> tuple[np.ndarray | None, int, int]:
        """``s`` rendered on a transparent canvas: the RGBA pixels it covers (bottom row
        first, as ``draw_image`` takes them) and their lower left corner relative to the
        baseline start."""
        from matplotlib.backends.backend_agg import RendererAgg
        from matplotlib.colors import to_rgba

        w, h, d = self.metrics(s, size)
        pad = 6  # room for glyphs that reach past their metrics
        along, across = int(np.ceil(w)) + 2 * pad, int(np.ceil(h)) + 2 * pad
        if angle == 0.0:  # canvas just large enough; the baseline start (x, y) from below
            width, height, x, y = along, across, pad, pad + int(np.ceil(d))
        elif angle == 90.0:  # the ascent to the left, the text upwards
            width, height, x, y = across, along, pad + int(np.ceil(h - d)), pad
        else:  # any other angle: the start in the middle of a square
            x = y = along + across
            width = height = 2 * x
        scratch = RendererAgg(width, height, DPI)
        gc = scratch.new_gc()
        gc.set_foreground(to_rgba(colour), isRGBA=True)
        gc.set_antialiased(True)
        # the Agg renderer takes text positions from the top (matplotlib's flipy)
        scratch.draw_text(gc, x, height - y, s, self.font(size), angle)
        gc.restore()
        pixels = np.asarray(scratch.buffer_rgba())
        alpha = pixels[..., 3]
        rows, cols = np.flatnonzero(alpha.any(axis=1)), np.flatnonzero(alpha.any(axis=0))
        if rows.size == 0:
            return None, 0, 0
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        image = np.ascontiguousarray(pixels[r0:r1, c0:c1][::-1])
        return image, int(c0) - x, (height - int(r1)) - y

    def png(self, path: Path) -> None:
        rgba = np.asarray(self.renderer.buffer_rgba())
        path.write_bytes(png_bytes(rgba[..., :3], DPI))  # opaque: RGB loses nothing


def png_bytes(rgb: np.ndarray, dpi: float) -> bytes:
    """An 8-bit RGB PNG of an image, shape (height, width, 3), with its dpi (pHYs) and no
    other metadata.

    Every row but the first is stored as its difference from the row above (PNG filter 2,
    "up") and deflated at zlib level :data:`PNG_COMPRESS_LEVEL`: for these plots (mostly
    flat white, many vertical edges) as small as matplotlib's PNGs (Pillow, level 6,
    adaptive filters) at a quarter of the time.
    """
    import struct
    import zlib

    rgb = np.asarray(rgb, dtype=np.uint8)
    height, width, _ = rgb.shape
    flat = rgb.reshape(height, -1)
    rows = np.empty((height, 1 + 3 * width), dtype=np.uint8)
    rows[:, 0] = 2  # filter byte of each row: "up"
    rows[0, 0] = 0  # the first row has none above it
    rows[0, 1:] = flat[0]
    np.subtract(flat[1:], flat[:-1], out=rows[1:, 1:])  # modulo 256, as PNG defines it

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    per_metre = round(dpi / 0.0254)
    return (b"\x89PNG\r\n\x1a\n"
            + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1))
            + chunk(b"IDAT", zlib.compress(rows.tobytes(), PNG_COMPRESS_LEVEL))
            + chunk(b"IEND", b""))


#: This process's canvas (built on first use; a forked worker inherits the parent's).
_CANVAS: list[_Canvas] = []


def _canvas() -> _Canvas:
    if not _CANVAS:
        _CANVAS.append(_Canvas())
    canvas = _CANVAS[0]
    canvas.clear()
    return canvas


# -- axes: limits, ticks, labels ---------------------------------------------------------

def data_limits(*arrays: np.ndarray) -> tuple[float, float]:
    """matplotlib's autoscaled view of data: the finite range widened by :data:`MARGIN` on
    both sides (a single value first widened by 5 % of itself, or to +-0.05 at zero);
    (0, 1) without finite data, as an empty axes shows."""
    finite = [a[np.isfinite(a)] for a in (np.asarray(v, dtype=float) for v in arrays)]
    finite = [a for a in finite if a.size]
    if not finite:
        return 0.0, 1.0
    lo, hi = min(float(a.min()) for a in finite), max(float(a.max()) for a in finite)
    lo, hi = _nonsingular(lo, hi)
    pad = MARGIN * (hi - lo)
    return lo - pad, hi + pad


def _nonsingular(lo: float, hi: float) -> tuple[float, float]:
    from matplotlib.ticker import MaxNLocator

    a, b = MaxNLocator().nonsingular(lo, hi)  # what autoscaling asks the default locator
    return float(a), float(b)


@cache
def _tick_bins(axis: str) -> int:
    """The tick count ``AutoLocator`` aims at on a panel: its length over three (x) or
    two (y) tick-label font sizes, 1..9 (``Axis.get_tick_space``)."""
    x0, y0, x1, y1 = (LEFT, BOTTOM, RIGHT, TOP)
    n = len(COMPONENTS)
    cell = (y1 - y0) / (n + HSPACE * (n - 1))
    length_pt = ((x1 - x0) * FIGSIZE_IN[0] if axis == "x" else cell * FIGSIZE_IN[1]) * 72.0
    return int(np.clip(np.floor(length_pt / (TICK_FONT * (3 if axis == "x" else 2))), 1, 9))


def ticks(lo: float, hi: float, axis: str, fixed: np.ndarray | None = None
          ) -> tuple[np.ndarray, list[str], str]:
    """Tick positions inside [lo, hi], their labels and the offset text, as matplotlib's
    default locator and formatter give them for an ``axis`` ("x" or "y") of a panel."""
    from matplotlib.ticker import MaxNLocator, ScalarFormatter

    if fixed is None:
        locs = MaxNLocator(nbins=_tick_bins(axis), steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi)
    else:
        locs = np.asarray(fixed, dtype=float)
    formatter = ScalarFormatter()
    formatter.create_dummy_axis()
    formatter.axis.set_view_interval(lo, hi)
    labels = formatter.format_ticks(locs)
    # inside the view, with matplotlib's tolerance of a tiny fraction of the range
    tol = 1e-10 * (hi - lo)
    inside = (locs >= lo - tol) & (locs <= hi + tol)
    return locs[inside], [lab for lab, k in zip(labels, inside, strict=True) if k], \
        formatter.get_offset()


class _Panel:
    """The data-to-pixel map of one panel."""

    def __init__(self, box: tuple[float, float, float, float], xlim: tuple[float, float],
                 ylim: tuple[float, float]) -> None:
        self.box, self.xlim, self.ylim = box, xlim, ylim

    def x(self, v: Any) -> np.ndarray:
        x0, _, x1, _ = self.box
        return x0 + (np.asarray(v, dtype=float) - self.xlim[0]) * (
            (x1 - x0) / (self.xlim[1] - self.xlim[0]))

    def y(self, v: Any) -> np.ndarray:
        _, y0, _, y1 = self.box
        return y0 + (np.asarray(v, dtype=float) - self.ylim[0]) * (
            (y1 - y0) / (self.ylim[1] - self.ylim[0]))


def _draw_axes(canvas: _Canvas, panels: list[_Panel], x_ticks: tuple[np.ndarray, list[str], str],
               ylabels: Sequence[str], xlabel: str) -> None:
    """Grid, ticks, tick labels and axis labels of the panels (x axis shared, its labels
    under the last panel); drawn before the data, as matplotlib draws the axes."""
    tick_len = canvas.px(TICK_LENGTH)
    label_gap = canvas.px(TICK_LENGTH + TICK_PAD)
    xlocs, xlabs, xoffset = x_ticks
    for k, (p, ylabel) in enumerate(zip(panels, ylabels, strict=True)):
        x0, y0, x1, y1 = p.box
        ylocs, ylabs, yoffset = ticks(*p.ylim, "y")
        gx, gy = p.x(xlocs), p.y(ylocs)
        # grid lines under the data, as with axes.axisbelow = "line"
        canvas.segments(np.column_stack([gx, np.full_like(gx, y0)]),
                        np.column_stack([gx, np.full_like(gx, y1)]), GRID_COLOUR, GRID_LW)
        canvas.segments(np.column_stack([np.full_like(gy, x0), gy]),
                        np.column_stack([np.full_like(gy, x1), gy]), GRID_COLOUR, GRID_LW)
        canvas.segments(np.column_stack([gx, np.full_like(gx, y0)]),
                        np.column_stack([gx, np.full_like(gx, y0 - tick_len)]), "black",
                        TICK_LW, capstyle="butt")
        canvas.segments(np.column_stack([np.full_like(gy, x0), gy]),
                        np.column_stack([np.full_like(gy, x0 - tick_len), gy]), "black",
                        TICK_LW, capstyle="butt")
        left = x0
        for v, lab in zip(gy, ylabs, strict=True):
            left = min(left, canvas.text(lab, x0 - label_gap, float(v), TICK_FONT, ha="right",
                                         va="center_baseline")[0])
        if yoffset:
            canvas.text(yoffset, x0, y1 + canvas.px(OFFSET_PAD), TICK_FONT)
        canvas.vertical_label(ylabel.split("\n"), left - canvas.px(LABEL_PAD),
                              (y0 + y1) / 2.0, LABEL_FONT)
        if k == len(panels) - 1:
            bottom = y0
            for v, lab in zip(gx, xlabs, strict=True):
                bottom = min(bottom, canvas.text(lab, float(v), y0 - label_gap, TICK_FONT,
                                                 ha="center", va="top")[1])
            if xoffset:
                canvas.text(xoffset, x1, bottom, TICK_FONT, ha="right", va="top")
            canvas.text(xlabel, (x0 + x1) / 2.0, bottom - canvas.px(LABEL_PAD), LABEL_FONT,
                        ha="center", va="top")


def _frame(canvas: _Canvas, p: _Panel) -> None:
    """The panel's four spines (over the data lines, under texts and the legend)."""
    x0, y0, x1, y1 = p.box
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    canvas.segments(corners, np.roll(corners, -1, axis=0), "black", SPINE_LW)


def _legend(canvas: _Canvas, p: _Panel, entries: Sequence[tuple[str, Any, float, float | None]]
            ) -> None:
    """matplotlib's default legend in the upper right of a panel: a white rounded box at
    80 % opacity with a light grey edge, one line sample and label per entry."""
    from matplotlib.path import Path as MplPath

    fs = canvas.px(LEGEND_FONT)
    pad, gap, spacing, handle, text_pad = 0.4 * fs, 0.5 * fs, 0.5 * fs, 2.0 * fs, 0.8 * fs
    metrics = [canvas.metrics(label, LEGEND_FONT) for label, *_ in entries]
    row_h = max(h for _, h, _ in metrics)
    width = 2 * pad + handle + text_pad + max(w for w, _, _ in metrics)
    height = 2 * pad + len(entries) * row_h + (len(entries) - 1) * spacing
    x1, y1 = p.box[2] - gap, p.box[3] - gap
    x0, y0 = x1 - width, y1 - height
    r = 0.2 * fs  # boxstyle "round", rounding_size 0.2 of the font size
    verts = [(x0 + r, y0), (x1 - r, y0), (x1, y0), (x1, y0 + r), (x1, y1 - r), (x1, y1),
             (x1 - r, y1), (x0 + r, y1), (x0, y1), (x0, y1 - r), (x0, y0 + r), (x0, y0),
             (x0 + r, y0), (x0 + r, y0)]
    c3, lt = MplPath.CURVE3, MplPath.LINETO
    codes = [MplPath.MOVETO, lt, c3, c3, lt, c3, c3, lt, c3, c3, lt, c3, c3, MplPath.CLOSEPOLY]
    canvas.fill(None, "white", edge="0.8", lw=LEGEND_LW, alpha=0.8,
                path=MplPath(np.array(verts), np.array(codes, dtype=np.uint8)))
    top = y1 - pad
    for (label, colour, lw, alpha), (_, h, d) in zip(entries, metrics, strict=True):
        mid = top - row_h / 2.0
        canvas.line(np.array([x0 + pad, x0 + pad + handle]), np.array([mid, mid]), colour, lw,
                    alpha=alpha)
        canvas.text(label, x0 + pad + handle + text_pad, top - (h - d), LEGEND_FONT)
        top -= row_h + spacing


def column_envelope(x: np.ndarray, y: np.ndarray, x_range: tuple[float, float],
                    n_columns: int) -> np.ndarray:
    """Indices of the samples that draw the same line as all of them at ``n_columns`` pixel
    columns: per run of consecutive samples in one column, the sample with the smallest
    and the one with the largest ``y`` (the first of equal ones), in their order.

    Parameters
    ----------
    x, y : ndarray, shape (n,)
        Line coordinates; ``x`` ascending within each run (a new run starts where ``x``
        decreases, e.g. a new cycle); ``y`` finite.
    x_range : (float, float)
        Data range that spans the ``n_columns`` columns; samples outside fall into the
        first or last column.
    n_columns : int
        Columns across ``x_range``, >= 1.

    Returns
    -------
    ndarray of int
        Increasing sample indices: every run of samples of one column keeps its minimum and
        maximum, so the envelope of each column, and every peak, is drawn as before.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = x.size
    if n == 0:
        return np.zeros(0, dtype=np.intp)
    lo, hi = x_range
    col = np.clip(np.floor((x - lo) * (n_columns / (hi - lo))), 0, n_columns - 1)
    # a run ends where the column changes (a new cycle starts a new run too)
    new_run = np.empty(n, dtype=bool)
    new_run[0] = True
    np.not_equal(col[1:], col[:-1], out=new_run[1:])
    starts = np.flatnonzero(new_run)
    run = np.cumsum(new_run) - 1
    keep = np.zeros(n, dtype=bool)
    for extreme in (np.minimum, np.maximum):
        hit = np.flatnonzero(y == extreme.reduceat(y, starts)[run])
        first = np.empty(hit.size, dtype=bool)
        first[:1] = True
        np.not_equal(run[hit[1:]], run[hit[:-1]], out=first[1:])
        keep[hit[first]] = True
    return np.flatnonzero(keep)


def _cycle_lines(crank_deg: np.ndarray, values: np.ndarray,
                 n_columns: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Insert NaN where the crank angle wraps from 720 to 0, so cycles are drawn apart;
    with ``n_columns``, keep only each column's envelope (:func:`column_envelope`)."""
    crank = np.asarray(crank_deg, dtype=float)
    v = np.asarray(values, dtype=float)
    if n_columns is not None and np.isfinite(v).all():
        keep = column_envelope(crank, v, (0.0, CYCLE_DEG), n_columns)
        crank, v = crank[keep], v[keep]
    wraps = np.flatnonzero(np.diff(crank) < 0.0) + 1
    return np.insert(crank, wraps, np.nan), np.insert(v, wraps, np.nan)


def plot_vibration(path: str | Path, result: SimulationResult, baseline: SimulationResult
                   ) -> None:
    """Velocity of each component against crank angle, 0–720° [mm/s], baseline overlaid.

    Parameters
    ----------
    path : path
        PNG file to write.
    result, baseline : SimulationResult
        Scenario and its healthy baseline at the same speed.
    """
    canvas = _canvas()
    same = baseline.scenario == result.scenario
    series = [(result, SCENARIO_COLOUR, 0.8, result.scenario)]
    if not same:  # the baseline on top, thin and dark, so both stay visible
        series.append((baseline, BASELINE_COLOUR, None, f"baseline ({baseline.scenario})"))
    xlim = (0.0, CYCLE_DEG)
    lines = [[_cycle_lines(r.crank_deg, r.velocity_mm_s[c], ENVELOPE_COLUMNS)
              for r, *_ in series] for c in COMPONENTS]
    panels = [_Panel(box, xlim, data_limits(*(v for _, v in row)))
              for box, row in zip(canvas.boxes, lines, strict=True)]
    x_ticks = ticks(*xlim, "x", fixed=np.arange(0.0, CYCLE_DEG + 1.0, 90.0))
    _draw_axes(canvas, panels, x_ticks, [f"{c}\n[mm/s]" for c in COMPONENTS],
               "crank angle [deg] (0 = firing TDC)")
    for p, row in zip(panels, lines, strict=True):
        for (x, v), (_, colour, alpha, _) in zip(row, series, strict=True):
            canvas.line(p.x(x), p.y(v), colour, 0.5, alpha=alpha, clip=p.box)
        _frame(canvas, p)
    _legend(canvas, panels[0], [(label, colour, 0.5, alpha)
                                for _, colour, alpha, label in series])
    canvas.text(f"{result.scenario}: vibration velocity over the cycle ({result.rpm:g} rpm)",
                canvas.width / 2.0, 0.98 * canvas.height, TITLE_FONT, ha="center", va="top")
    canvas.png(Path(path))


def plot_trace(path: str | Path, scenario: str, trace: pd.DataFrame,
               baseline_trace: pd.DataFrame | None, suffix: str, ylabel: str, title: str,
               limits: Sequence[float] = (), limit_labels: Sequence[str] = (),
               floor: float = 0.0, min_top: float = 1.0) -> None:
    """One trace column per component against time, baseline overlaid, with limit lines.

    Parameters
    ----------
    path : path
        PNG file to write.
    scenario : str
        Scenario name (legend, title).
    trace, baseline_trace : DataFrame
        Traces from :class:`~enginehealth.reports.assessment.Assessment` (``t_s`` [s] and
        ``<component><suffix>`` columns); the baseline may be None (a healthy scenario).
    suffix : str
        Column suffix, e.g. ``"_running_rms_mm_s"``.
    ylabel, title : str
        Axis label (with unit) and figure title.
    limits, limit_labels : sequence
        Horizontal reference lines (zone limits, band edges) and their labels; only those
        below the top of the axis are drawn.
    floor, min_top : float
        Bottom of the y axis, and the least top of the y axis.
    """
    canvas = _canvas()
    frames = [trace] if baseline_trace is None else [trace, baseline_trace]
    series = [(scenario, SCENARIO_COLOUR, 0.9), ("baseline", BASELINE_COLOUR, 0.7)][:len(frames)]
    t = [f["t_s"].to_numpy(dtype=float) for f in frames]
    xlim = data_limits(*t)
    panels, tops = [], []
    for box, c in zip(canvas.boxes, COMPONENTS, strict=True):
        col = f"{c}{suffix}"
        top = float(trace[col].max())
        if baseline_trace is not None:
            top = max(top, float(baseline_trace[col].max()))
        top = max(min_top, 1.15 * top)
        panels.append(_Panel(box, xlim, (floor, top)))
        tops.append(top)
    _draw_axes(canvas, panels, ticks(*xlim, "x"), [f"{c}\n{ylabel}" for c in COMPONENTS],
               "time [s]")
    for p, c, top in zip(panels, COMPONENTS, tops, strict=True):
        col = f"{c}{suffix}"
        for f, tf, (_, colour, lw) in zip(frames, t, series, strict=True):
            canvas.line(p.x(tf), p.y(f[col].to_numpy(dtype=float)), colour, lw, clip=p.box)
        drawn = [(v, lab) for v, lab in zip(limits, limit_labels, strict=False) if v < top]
        x0, _, x1, _ = p.box
        for value, _ in drawn:
            y = float(p.y(value))
            canvas.line(np.array([x0, x1]), np.array([y, y]), LIMIT_COLOUR, 0.7, clip=p.box,
                        dashed=True)
        _frame(canvas, p)
        for value, label in drawn:
            canvas.text(f" {label}", x0 + 0.005 * (x1 - x0), float(p.y(value)), LIMIT_FONT,
                        va="bottom")
    _legend(canvas, panels[0], [(label, colour, lw, None) for label, colour, lw in series])
    canvas.text(title, canvas.width / 2.0, 0.98 * canvas.height, TITLE_FONT, ha="center",
                va="top")
    canvas.png(Path(path))


def prepare() -> None:
    """Import matplotlib and build this process's canvas now, so that worker processes
    forked afterwards inherit both instead of each doing it again."""
    _canvas()


def write_figures(directory: str | Path, result: SimulationResult, baseline: SimulationResult,
                  trace: pd.DataFrame, baseline_trace: pd.DataFrame,
                  zone_limits: Sequence[float], views: Sequence[str] | None = None
                  ) -> list[str]:
    """Write the four views of one scenario into ``directory``; return their file names.

    Parameters
    ----------
    directory : path
        Existing directory.
    result, baseline : SimulationResult
        Scenario and its healthy baseline.
    trace, baseline_trace : DataFrame
        Their traces (see :class:`~enginehealth.reports.assessment.Assessment`).
    zone_limits : sequence of float
        Zone boundaries A/B, B/C, C/D [mm/s] drawn on the RMS plot.
    views : sequence of str, optional
        Only these of :data:`FIGURE_NAMES` (so that the views can be drawn in parallel);
        all by default.
    """
    d = Path(directory)
    base = None if baseline.scenario == result.scenario else baseline_trace
    s = result.scenario
    wanted = list(FIGURE_NAMES) if views is None else list(views)
    unknown = sorted(set(wanted) - set(FIGURE_NAMES))
    if unknown:
        raise ValueError(f"write_figures: unknown view(s) {unknown}; known: {FIGURE_NAMES}")
    if FIGURE_NAMES[0] in wanted:
        plot_vibration(d / FIGURE_NAMES[0], result, baseline)
    if FIGURE_NAMES[1] in wanted:
        plot_trace(d / FIGURE_NAMES[1], s, trace, base, "_running_rms_mm_s", "RMS [mm/s]",
                   f"{s}: running velocity RMS (window 45° of crank angle)",
                   limits=zone_limits,
                   min_top=1.15 * zone_limits[0] if len(zone_limits) else 1.0,
                   limit_labels=("Good | Satisfactory", "Satisfactory | Unsatisfactory",
                                 "Unsatisfactory | Unacceptable"))
    if FIGURE_NAMES[2] in wanted:
        plot_trace(d / FIGURE_NAMES[2], s, trace, base, "_impact", "impact [1..5]",
                   f"{s}: fuzzy impact of the running RMS", floor=0.0, min_top=5.5)
    if FIGURE_NAMES[3] in wanted:
        plot_trace(d / FIGURE_NAMES[3], s, trace, base, "_risk_score", "risk [1..25]",
                   f"{s}: fuzzy risk score", limits=RISK_BAND_EDGES,
                   limit_labels=("level 1 | 2", "level 2 | 3", "level 3 | 4", "level 4 | 5"),
                   floor=0.0, min_top=6.5)
    return [f for f in FIGURE_NAMES if f in wanted]
