"""Drawing machinery of the report figures: one figure of five stacked panels sharing the
x axis, drawn on matplotlib's Agg renderer with matplotlib's ticks, tick labels, fonts and
look, and written as PNG.

:mod:`enginehealth.reports.figures` draws the four views of a scenario with it; this module
holds everything that does not depend on what is plotted: the canvas and its primitives
(:class:`Canvas`: lines, segments, fills, texts rendered once and copied), the layout of the
five panels (the constants below), the autoscaled limits and ticks of an axis
(:func:`data_limits`, :func:`ticks`), the data-to-pixel map of a panel (:class:`Panel`), its
grid, ticks, labels, spines and legend (:func:`draw_axes`, :func:`frame`, :func:`legend`),
the pixel-column envelope of a long line (:func:`column_envelope`) and the PNG encoder
(:func:`png_bytes`). It exists so that the figures need none of matplotlib's figure and
axes machinery, for the reasons that follow.

Drawing: the figures have one fixed layout (five stacked panels sharing the x axis), so they
are drawn straight onto matplotlib's Agg renderer (:class:`Canvas`) with matplotlib's own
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

from enginehealth import COMPONENTS

FIGSIZE_IN = (8.0, 10.0)
DPI = 80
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

#: zlib level of the PNGs (6 gains 10 % in size at twice the time).
PNG_COMPRESS_LEVEL = 2


class Canvas:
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


class Panel:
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


def draw_axes(canvas: Canvas, panels: list[Panel], x_ticks: tuple[np.ndarray, list[str], str],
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


def frame(canvas: Canvas, p: Panel) -> None:
    """The panel's four spines (over the data lines, under texts and the legend)."""
    x0, y0, x1, y1 = p.box
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    canvas.segments(corners, np.roll(corners, -1, axis=0), "black", SPINE_LW)


def legend(canvas: Canvas, p: Panel, entries: Sequence[tuple[str, Any, float, float | None]]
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
