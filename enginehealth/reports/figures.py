"""PNG figures of a scenario or assessed record, drawn with matplotlib's object API.

``vibration.png``
    vibration velocity of each component against crank angle over 0–720° (every kept cycle
    drawn over the others, so a "thicker" waveform shows as such), the four strokes shaded,
    the valve events IVO / IVC / EVO / EVC and firing TDC marked;
``sectors.png``
    velocity RMS of each 45° crank-angle sector, record against its reference, with the
    level at which the diagnosis flags a sector and the sectors it flagged;
``orders.png``
    order spectrum (RMS amplitude of each spectral line against engine order, 1 = once per
    revolution; half orders are the four-stroke cycle's), record against reference;
``zones.png``
    the overall ISO-band RMS of each component against the ISO 10816-3 zone bands A–D;
``trend.png`` (assessed records only)
    the level of each cycle over the whole record, against the reference's.

A healthy scenario is its own baseline: it is drawn alone and called the reference.

Drawing: :class:`matplotlib.figure.Figure` on a
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg` (no pyplot, no global state);
:func:`write_figures` reuses one figure for a scenario's views and clears it before each,
so a figure's bytes do not depend on what was drawn before. PNGs are saved at :data:`DPI`
without software or date metadata, so the same data give the same bytes. Long vibration
traces are reduced to their per-pixel-column envelope (:func:`column_envelope`), which
keeps every extreme. matplotlib is imported inside the functions only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from enginehealth import COMPONENTS
from enginehealth.cycle import CYCLE_DEG, cycles_per_s
from enginehealth.model.result import SimulationResult

#: Resolution of every figure [dots per inch].
DPI = 120
#: Size of the figures with one panel per component [inch] (960 x 1200 px at 120 dpi).
FIGSIZE_IN = (8.0, 10.0)
#: Size of the one-panel zone figure [inch] (960 x 540 px).
ZONES_FIGSIZE_IN = (8.0, 4.5)
#: Panel layout as figure fractions (room below for the legend).
LEFT, RIGHT, TOP, BOTTOM, HSPACE = 0.14, 0.97, 0.92, 0.10, 0.18

VIBRATION, SECTORS, ORDERS, ZONES, TREND = (
    "vibration.png", "sectors.png", "orders.png", "zones.png", "trend.png")
#: Figures of a simulated scenario, in the order the reports list them.
SCENARIO_FIGURES: tuple[str, ...] = (VIBRATION, SECTORS, ORDERS, ZONES)
#: Figures of an assessed (measured) record.
RECORD_FIGURES: tuple[str, ...] = SCENARIO_FIGURES + (TREND,)
#: Every figure this module draws.
FIGURE_NAMES: tuple[str, ...] = RECORD_FIGURES
#: One-line caption of each figure (the reports' alternative text).
FIGURE_CAPTIONS: dict[str, str] = {
    VIBRATION: "Vibration velocity against crank angle, strokes and valve events marked",
    SECTORS: "Velocity RMS per 45° sector against the reference, with the flag level",
    ORDERS: "Order spectrum against the reference",
    ZONES: "Overall ISO-band velocity RMS against the ISO 10816-3 zones",
    TREND: "Level of each cycle over the record",
}

RECORD_COLOUR = "tab:red"
REFERENCE_COLOUR = "0.15"
THRESHOLD_COLOUR = "tab:blue"
#: Fill colours of the ISO zones A, B, C, D.
ZONE_COLOURS = ("#b7e1a1", "#fff3a8", "#ffc98b", "#f4a3a3")
#: Shading of the four strokes (expansion, exhaust, intake, compression).
STROKES: tuple[tuple[str, float, float, str], ...] = (
    ("expansion", 0.0, 180.0, "#fde8d8"), ("exhaust", 180.0, 360.0, "#eeeeee"),
    ("intake", 360.0, 540.0, "#dbe9f6"), ("compression", 540.0, 720.0, "#e6f2e0"))
#: zlib level of the PNGs (the default 6 is about 3x slower for 10 % smaller files).
PNG_COMPRESS_LEVEL = 2
#: Highest engine order the order spectrum shows.
MAX_ORDER = 25.0
#: Pixel columns a vibration trace is reduced to: the axes' width in pixels.
ENVELOPE_COLUMNS = round(FIGSIZE_IN[0] * DPI * (RIGHT - LEFT))


def label_of(component: str) -> str:
    """``"timing_gear"`` -> ``"Timing gear"``."""
    return component.replace("_", " ").capitalize()


@dataclass(frozen=True)
class ValveEvents:
    """Valve timing marked on the vibration figure [crank deg from firing TDC, 0–720].

    Defaults: ``valve_train`` group of :mod:`enginehealth.model.parameters` (estimates from
    the domain notes: IVO 15° bTDC, IVC 40° aBDC, EVO 45° bBDC, EVC 12° aTDC).
    """

    ivo_deg: float = 345.0
    ivc_deg: float = 580.0
    evo_deg: float = 135.0
    evc_deg: float = 372.0

    @classmethod
    def from_rows(cls, rows: Any) -> ValveEvents:
        """From parameter rows (``name``, ``value``; a report's ``meta["parameters"]``);
        the model's defaults for what is missing."""
        from enginehealth.model.parameters import ParameterSet

        values = {n: float(p.value) for n, p in ParameterSet.default().groups["valve_train"]
                  .items() if n in ("ivo_deg", "ivc_deg", "evo_deg", "evc_deg")}
        if isinstance(rows, pd.DataFrame):
            rows = rows.to_dict("records")
        for row in rows or ():
            if isinstance(row, Mapping) and row.get("name") in values:
                values[str(row["name"])] = float(row["value"])
        return cls(**values)

    def events(self) -> list[tuple[str, float]]:
        """(label, angle) in crank-angle order."""
        return sorted([("EVO", self.evo_deg), ("IVO", self.ivo_deg), ("EVC", self.evc_deg),
                       ("IVC", self.ivc_deg)], key=lambda e: e[1])


@dataclass(frozen=True)
class ComponentVerdict:
    """What the figures show of one component's judgement (from its
    :class:`~enginehealth.inference.diagnosis.judgement.Judgement`).

    Attributes
    ----------
    vrms_mm_s, baseline_vrms_mm_s : float
        Overall ISO-band RMS of the record and its reference [mm/s].
    sector_vrms_mm_s : tuple of float
        The record's RMS per 45° sector [mm/s].
    flagged_sectors : tuple of int
        0-based sectors where the diagnosis places the anomaly.
    statistical : bool
        The level was judged by the statistical test of a measured record (its flag level
        is not a fixed ratio and is not drawn).
    sensor_check : str
        ``"ok"`` or why the channel was not judged.
    """

    vrms_mm_s: float
    baseline_vrms_mm_s: float
    sector_vrms_mm_s: tuple[float, ...]
    flagged_sectors: tuple[int, ...]
    statistical: bool
    sensor_check: str = "ok"

    @classmethod
    def of(cls, judgement: Any) -> ComponentVerdict:
        """From a :class:`~enginehealth.inference.diagnosis.judgement.Judgement`."""
        return cls(vrms_mm_s=float(judgement.vrms_mm_s),
                   baseline_vrms_mm_s=float(judgement.baseline_vrms_mm_s),
                   sector_vrms_mm_s=tuple(float(v) for v in judgement.sector_vrms_mm_s),
                   flagged_sectors=tuple(int(i) for i in judgement.anomaly.sectors),
                   statistical=bool(judgement.statistic), sensor_check=judgement.sensor_check)


@dataclass(frozen=True)
class FigureData:
    """Everything one scenario's (or record's) figures show.

    Attributes
    ----------
    result, baseline : SimulationResult
        The scenario (or the report view of a record) and its healthy reference; the same
        name for a healthy scenario, which is then drawn alone as the reference.
    verdicts : dict[str, ComponentVerdict]
        Judged components.
    thresholds : Any
        The :class:`~enginehealth.inference.diagnosis.anomaly.AnomalyThresholds` the diagnosis used.
    zone_limits_mm_s : tuple of 3 floats
        Zone limits A/B, B/C, C/D [mm/s] of the zone table used.
    zone_top_mm_s : float
        Where zone D is drawn to at least [mm/s] (the next severity grade).
    trace, baseline_trace : DataFrame or None
        Level traces over the whole record (:attr:`Diagnosis.traces`); used by the trend.
    valves : ValveEvents
        Valve timing to mark.
    record : bool
        A measured record (adds the trend figure).
    """

    result: SimulationResult
    baseline: SimulationResult
    verdicts: dict[str, ComponentVerdict]
    thresholds: Any
    zone_limits_mm_s: tuple[float, float, float]
    zone_top_mm_s: float
    trace: pd.DataFrame | None = None
    baseline_trace: pd.DataFrame | None = None
    valves: ValveEvents = ValveEvents()
    record: bool = False

    @property
    def self_reference(self) -> bool:
        """A healthy scenario judged against itself."""
        return self.baseline.scenario == self.result.scenario

    @property
    def names(self) -> tuple[str, ...]:
        """The figures to draw."""
        return RECORD_FIGURES if self.record else SCENARIO_FIGURES

    @property
    def reference_label(self) -> str:
        return (f"{self.result.scenario} (reference)" if self.self_reference
                else f"reference: {self.baseline.scenario}")


# --------------------------------------------------------------------------------------
# envelope
# --------------------------------------------------------------------------------------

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
                 n_columns: int | None = ENVELOPE_COLUMNS) -> tuple[np.ndarray, np.ndarray]:
    """The envelope of a trace over the cycle, NaN where the crank angle wraps to 0."""
    crank = np.asarray(crank_deg, dtype=float)
    v = np.asarray(values, dtype=float)
    if n_columns is not None and np.isfinite(v).all():
        keep = column_envelope(crank, v, (0.0, CYCLE_DEG), n_columns)
        crank, v = crank[keep], v[keep]
    wraps = np.flatnonzero(np.diff(crank) < 0.0) + 1
    return np.insert(crank, wraps, np.nan), np.insert(v, wraps, np.nan)


# --------------------------------------------------------------------------------------
# figure plumbing
# --------------------------------------------------------------------------------------

def new_figure() -> Any:
    """A :class:`~matplotlib.figure.Figure` on an Agg canvas, reused by :func:`write_figures`."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def prepare() -> None:
    """Import matplotlib now, so that worker processes forked afterwards have it loaded
    instead of each importing it again."""
    new_figure()


def _fresh(fig: Any | None, size: tuple[float, float] = FIGSIZE_IN) -> Any:
    fig = fig if fig is not None else new_figure()
    fig.clear()
    fig.set_size_inches(*size)
    fig.set_dpi(DPI)
    return fig


def _panels(fig: Any, sharex: bool = True) -> list[Any]:
    axes = fig.subplots(len(COMPONENTS), 1, sharex=sharex, squeeze=False)[:, 0]
    fig.subplots_adjust(left=LEFT, right=RIGHT, top=TOP, bottom=BOTTOM, hspace=HSPACE)
    return list(axes)


def _save(fig: Any, path: str | Path) -> None:
    fig.savefig(Path(path), format="png", dpi=DPI, metadata={"Software": None},
                facecolor="white", pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})


def _legend(fig: Any, handles: Sequence[Any], ncol: int | None = None) -> None:
    """Below the panels, outside the data."""
    if handles:
        fig.legend(handles=list(handles), loc="lower center", ncol=ncol or len(handles),
                   frameon=False, fontsize=9, bbox_to_anchor=(0.5, 0.0))


def _title(fig: Any, text: str) -> None:
    fig.suptitle(text, fontsize=12, y=0.985)


def _crank_axis(ax: Any) -> None:
    from matplotlib.ticker import FixedLocator

    ax.set_xlim(0.0, CYCLE_DEG)
    ax.xaxis.set_major_locator(FixedLocator(np.arange(0.0, CYCLE_DEG + 1.0, 90.0)))


def _y_ticks(ax: Any) -> None:
    """Few y ticks: matplotlib's tick artists are the figures' main cost."""
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(nbins=4))
    ax.tick_params(labelsize=8)


def _bars(ax: Any, left: np.ndarray, width: float, heights: np.ndarray,
          colours: Sequence[Any] | Any) -> Any:
    """Bars as one collection of rectangles (``Axes.bar`` makes one patch per bar, ten
    times slower to draw); the caller sets the y limits."""
    from matplotlib.collections import PolyCollection

    h = np.nan_to_num(np.asarray(heights, dtype=float))
    verts = [((x, 0.0), (x, y), (x + width, y), (x + width, 0.0))
             for x, y in zip(np.asarray(left, dtype=float), h, strict=True)]
    coll = PolyCollection(verts, facecolors=colours, edgecolors="none", zorder=2)
    ax.add_collection(coll, autolim=False)
    return coll


def _not_shown(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center",
            fontsize=9, color="0.4")


def _measured(v: np.ndarray) -> bool:
    return bool(np.asarray(v).size) and bool(np.isfinite(v).all())


# --------------------------------------------------------------------------------------
# the views
# --------------------------------------------------------------------------------------

def plot_vibration(path: str | Path, data: FigureData, fig: Any | None = None) -> Any:
    """Velocity of each component against crank angle over 0–720° [mm/s], strokes shaded,
    valve events and firing TDC marked, the reference drawn over the record.

    Returns the figure (drawn and saved), so a test can inspect its artists.
    """
    from matplotlib.collections import PolyCollection
    from matplotlib.lines import Line2D

    fig = _fresh(fig)
    axes = _panels(fig)
    r, b = data.result, data.baseline
    for k, (ax, c) in enumerate(zip(axes, COMPONENTS, strict=True)):
        band = ax.get_xaxis_transform()
        ax.add_collection(PolyCollection(
            [((lo, 0.0), (lo, 1.0), (hi, 1.0), (hi, 0.0)) for _, lo, hi, _ in STROKES],
            facecolors=[colour for *_, colour in STROKES], edgecolors="none", zorder=0,
            transform=band), autolim=False)
        ax.vlines([0.0, CYCLE_DEG], 0.0, 1.0, colors="k", lw=1.2, zorder=1,
                  transform=band)
        ax.vlines([deg for _, deg in data.valves.events()], 0.0, 1.0, colors="0.35",
                  lw=0.8, linestyles="--", zorder=1, transform=band)
        if _measured(r.velocity_mm_s[c]):
            x, y = _cycle_lines(r.crank_deg, r.velocity_mm_s[c])
            ax.plot(x, y, color=RECORD_COLOUR if not data.self_reference else REFERENCE_COLOUR,
                    lw=0.6, alpha=0.85, zorder=2)
        else:
            _not_shown(ax, "not measured")
        if not data.self_reference and _measured(b.velocity_mm_s[c]):
            x, y = _cycle_lines(b.crank_deg, b.velocity_mm_s[c])
            ax.plot(x, y, color=REFERENCE_COLOUR, lw=0.5, zorder=3)
        ax.set_ylabel(f"{label_of(c)}\n[mm/s]", fontsize=9)
        _y_ticks(ax)
        _crank_axis(ax)
        if k == 0:
            top = ax.get_xaxis_transform()
            for name, lo, hi, _ in STROKES:
                ax.text((lo + hi) / 2.0, 1.02, name, transform=top, ha="center",
                        va="bottom", fontsize=8)
            for i, (name, deg) in enumerate(data.valves.events()):
                ax.text(deg, 1.12 + 0.22 * (i % 2), f"{name} {deg:g}°", transform=top,
                        ha="center", va="bottom", fontsize=7, color="0.25")
            ax.text(0.0, 1.16, "firing\nTDC", transform=top, ha="center", va="bottom",
                    fontsize=7)
    axes[-1].set_xlabel("crank angle [deg] (0 = firing TDC)", fontsize=9)
    handles = [Line2D([], [], color=RECORD_COLOUR, lw=1.5, label=r.scenario)]
    handles = [Line2D([], [], color=REFERENCE_COLOUR, lw=1.5, label=data.reference_label)] \
        if data.self_reference else handles + [
            Line2D([], [], color=REFERENCE_COLOUR, lw=1.5, label=data.reference_label)]
    handles.append(Line2D([], [], color="0.35", lw=0.8, ls="--",
                          label="valve events (IVO/IVC intake, EVO/EVC exhaust)"))
    _legend(fig, handles)
    fig.subplots_adjust(top=0.87)
    _title(fig, f"{r.scenario}: vibration velocity over the 720° cycle ({r.rpm:g} rpm)")
    _save(fig, path)
    return fig


def sector_levels(data: FigureData, component: str) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray | None]:
    """Record and reference RMS per sector [mm/s] and the flag level per sector (None
    where the diagnosis' level test is statistical)."""
    from enginehealth.inference.diagnosis.anomaly import sector_flag_levels
    from enginehealth.signals.metrics import signal_metrics

    v = data.verdicts[component]
    b = data.baseline
    ref = np.asarray(signal_metrics(b.velocity_mm_s[component], b.crank_deg, b.fs_hz,
                                    b.rpm).sector_rms_mm_s, dtype=float)
    rec = np.asarray(v.sector_vrms_mm_s, dtype=float)
    level = None if v.statistical else sector_flag_levels(ref, v.baseline_vrms_mm_s,
                                                          data.thresholds)
    return rec, ref, level


def plot_sectors(path: str | Path, data: FigureData, fig: Any | None = None) -> Any:
    """RMS of each 45° sector, record against reference [mm/s], with the diagnosis' flag
    level and the flagged sectors."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig = _fresh(fig)
    axes = _panels(fig)
    statistical = False
    for ax, c in zip(axes, COMPONENTS, strict=True):
        ax.set_ylabel(f"{label_of(c)}\n[mm/s]", fontsize=9)
        _y_ticks(ax)
        _crank_axis(ax)
        v = data.verdicts.get(c)
        if v is None or v.sensor_check != "ok":
            _not_shown(ax, "not measured" if v is None else f"not judged: {v.sensor_check}")
            continue
        rec, ref, level = sector_levels(data, c)
        n = rec.size
        w = CYCLE_DEG / n
        left = np.arange(n) * w
        if data.self_reference:
            _bars(ax, left + 0.15 * w, 0.7 * w, rec, "0.55")
        else:
            _bars(ax, left + 0.1 * w, 0.4 * w, ref, "0.55")
            colours = [RECORD_COLOUR if i in v.flagged_sectors else "#f3a6a6"
                       for i in range(n)]
            _bars(ax, left + 0.5 * w, 0.4 * w, rec, colours)
        if level is not None:
            ax.hlines(level, left + 0.05 * w, left + 0.95 * w, colors=THRESHOLD_COLOUR,
                      lw=1.2, zorder=3)
        else:
            statistical = True
        top = max(float(np.nanmax(rec)), float(np.nanmax(ref)),
                  float(np.nanmax(level)) if level is not None else 0.0)
        ax.set_ylim(0.0, 1.15 * top if top > 0 else 1.0)
    axes[-1].set_xlabel("crank angle [deg] (0 = firing TDC), 16 sectors of 45°", fontsize=9)
    handles: list[Any]
    if data.self_reference:
        handles = [Patch(color="0.55", label=data.reference_label)]
    else:
        handles = [Patch(color="0.55", label=data.reference_label),
                   Patch(color="#f3a6a6", label=data.result.scenario),
                   Patch(color=RECORD_COLOUR, label="where the diagnosis places the anomaly")]
    handles.append(Line2D([], [], color=THRESHOLD_COLOUR, lw=1.2,
                          label="flag level (sector ratio "
                                f"{data.thresholds.sector_ratio:g} x)"))
    _legend(fig, handles)
    note = "; measured: flagged by the level test, see report" if statistical else ""
    _title(fig, f"{data.result.scenario}: velocity RMS per crank-angle sector (ISO band)"
           f"{note}")
    _save(fig, path)
    return fig


def order_spectrum(velocity_mm_s: np.ndarray, fs_hz: float, rpm: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Engine order (f / (rpm / 60)) and RMS amplitude [mm/s] of each spectral line.

    ``velocity_mm_s`` holds whole cycles, so the lines fall on multiples of ``1 / n``
    cycles' orders and a periodic signal needs no window: a sine of amplitude ``A`` on a
    line gives ``A / sqrt 2``.
    """
    x = np.asarray(velocity_mm_s, dtype=float)
    n = x.size
    amp = np.abs(np.fft.rfft(x - x.mean())) * (math.sqrt(2.0) / n)
    f = np.fft.rfftfreq(n, 1.0 / fs_hz)
    return f / (rpm / 60.0), amp


def plot_orders(path: str | Path, data: FigureData, fig: Any | None = None) -> Any:
    """Order spectrum of each component, record against reference, orders marked."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MultipleLocator

    from enginehealth.signals.metrics import iso_band_hz

    fig = _fresh(fig)
    axes = _panels(fig)
    r, b = data.result, data.baseline
    lo_hz, hi_hz = iso_band_hz(r.rpm)
    top_order = min(MAX_ORDER, hi_hz / (r.rpm / 60.0))
    for ax, c in zip(axes, COMPONENTS, strict=True):
        ax.set_ylabel(f"{label_of(c)}\n[mm/s RMS]", fontsize=9)
        _y_ticks(ax)
        ax.set_xlim(0.0, top_order)
        ax.xaxis.set_major_locator(MultipleLocator(1.0 if top_order <= 12 else 2.0))
        ax.vlines(np.arange(0.5, top_order + 1e-9, 0.5), 0.0, 1.0, colors="0.85", lw=0.5,
                  zorder=1, transform=ax.get_xaxis_transform())
        ax.axvspan(0.0, lo_hz / (r.rpm / 60.0), color="0.92", lw=0, zorder=0)
        series = [] if data.self_reference else [(b, REFERENCE_COLOUR)]
        series.insert(0, (r, REFERENCE_COLOUR if data.self_reference else RECORD_COLOUR))
        peak = 0.0
        for k, (res, colour) in enumerate(series):
            v = res.velocity_mm_s[c]
            if not _measured(v):
                if k == 0:
                    _not_shown(ax, "not measured")
                continue
            order, amp = order_spectrum(v, res.fs_hz, res.rpm)
            inside = order <= top_order
            if k == 0:
                ax.vlines(order[inside], 0.0, amp[inside], colors=colour, lw=1.0, zorder=2)
            else:
                ax.plot(order[inside], amp[inside], ls="none", marker="_", ms=6, mew=1.2,
                        color=colour, zorder=3)
            peak = max(peak, float(amp[inside].max(initial=0.0)))
        ax.set_ylim(0.0, 1.1 * peak if peak > 0 else 1.0)
    axes[-1].set_xlabel("engine order [-] (1 = once per revolution, 0.5 = once per cycle); "
                        f"grey: below the ISO band ({lo_hz:g} Hz)", fontsize=9)
    rec_label = data.reference_label if data.self_reference else r.scenario
    handles = [Line2D([], [], color=REFERENCE_COLOUR if data.self_reference
                      else RECORD_COLOUR, lw=1.5, label=rec_label)]
    if not data.self_reference:
        handles.append(Line2D([], [], ls="none", marker="_", ms=8, mew=1.5,
                              color=REFERENCE_COLOUR, label=data.reference_label))
    _legend(fig, handles)
    _title(fig, f"{r.scenario}: order spectrum ({r.rpm:g} rpm, order 1 = "
           f"{r.rpm / 60.0:.4g} Hz)")
    _save(fig, path)
    return fig


def plot_zones(path: str | Path, data: FigureData, fig: Any | None = None) -> Any:
    """Overall ISO-band velocity RMS of each component against the zone bands A–D."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from enginehealth.inference.risk.zones import ZONE_LETTERS, ZONE_NAMES

    fig = _fresh(fig, ZONES_FIGSIZE_IN)
    ax = fig.add_subplot(1, 1, 1)
    fig.subplots_adjust(left=0.16, right=0.97, top=0.84, bottom=0.25)
    comps = [c for c in COMPONENTS if c in data.verdicts]
    values = [data.verdicts[c].vrms_mm_s for c in comps]
    refs = [data.verdicts[c].baseline_vrms_mm_s for c in comps]
    finite = [v for v in values + refs if np.isfinite(v)]
    right = max([data.zone_top_mm_s] + [1.1 * v for v in finite])
    edges = (0.0, *data.zone_limits_mm_s, right)
    for k in range(4):
        ax.axvspan(edges[k], edges[k + 1], color=ZONE_COLOURS[k], lw=0, zorder=0,
                   label=f"zone {ZONE_LETTERS[k]}")
        ax.text((edges[k] + edges[k + 1]) / 2.0, 1.02, f"{ZONE_LETTERS[k]} {ZONE_NAMES[k]}",
                transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=8)
    y = np.arange(len(comps))[::-1]
    colour = REFERENCE_COLOUR if data.self_reference else RECORD_COLOUR
    ax.barh(y, values, height=0.5, color=colour, zorder=2)
    if not data.self_reference:
        ax.plot(refs, y, ls="none", marker="|", ms=18, mew=2.0, color=REFERENCE_COLOUR,
                zorder=3)
    for yy, v in zip(y, values, strict=True):
        if np.isfinite(v):
            ax.text(v, yy, f" {v:.2f}", va="center", ha="left", fontsize=8, zorder=4)
    ax.set_yticks(y, [label_of(c) for c in comps], fontsize=9)
    ax.set_xlim(0.0, right)
    ax.set_xlabel("velocity RMS, ISO band [mm/s]", fontsize=9)
    ax.tick_params(labelsize=8)
    handles: list[Any] = [Patch(color=colour, label=data.reference_label
                                if data.self_reference else data.result.scenario)]
    if not data.self_reference:
        handles.append(Line2D([], [], ls="none", marker="|", ms=10, mew=2.0,
                              color=REFERENCE_COLOUR, label=data.reference_label))
    _legend(fig, handles)
    limits = " / ".join(f"{v:g}" for v in data.zone_limits_mm_s)
    _title(fig, f"{data.result.scenario}: overall RMS against the ISO 10816-3 zones "
           f"({limits} mm/s)")
    _save(fig, path)
    return fig


def cycle_levels(trace: pd.DataFrame, component: str, rpm: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Cycle number (1-based) and level of each cycle [mm/s]: the root mean square of the
    45° running RMS over the cycle, which is the cycle's RMS for a trace sampled evenly."""
    t = trace["t_s"].to_numpy(dtype=float)
    v = trace[f"{component}_running_rms_mm_s"].to_numpy(dtype=float)
    k = np.floor(t * cycles_per_s(rpm) + 1e-9).astype(int)
    ok = np.isfinite(v)
    k, v = k[ok], v[ok]
    if k.size == 0:
        return np.zeros(0), np.zeros(0)
    cycles, inverse = np.unique(k, return_inverse=True)
    ms = np.bincount(inverse, weights=v * v) / np.bincount(inverse)
    return cycles + 1.0, np.sqrt(ms)


def plot_trend(path: str | Path, data: FigureData, fig: Any | None = None) -> Any:
    """Level of each cycle over the whole record, against the reference's."""
    from matplotlib.lines import Line2D

    fig = _fresh(fig)
    axes = _panels(fig)
    rpm = data.result.rpm
    for ax, c in zip(axes, COMPONENTS, strict=True):
        ax.set_ylabel(f"{label_of(c)}\n[mm/s]", fontsize=9)
        _y_ticks(ax)
        v = data.verdicts.get(c)
        if data.trace is None or v is None:
            _not_shown(ax, "not measured")
            continue
        n, lv = cycle_levels(data.trace, c, rpm)
        ax.plot(n, lv, color=RECORD_COLOUR, lw=1.0, marker="." if n.size <= 200 else None,
                ms=3)
        top = float(lv.max(initial=0.0))
        if data.baseline_trace is not None and not data.self_reference:
            nb, lb = cycle_levels(data.baseline_trace, c, rpm)
            if lb.size:
                ax.axhline(float(np.sqrt(np.mean(lb * lb))), color=REFERENCE_COLOUR,
                           lw=1.0, ls="--")
                top = max(top, float(lb.max()))
        ax.set_ylim(0.0, 1.2 * top if top > 0 else 1.0)
    axes[-1].set_xlabel("cycle of the record (720° each)", fontsize=9)
    handles = [Line2D([], [], color=RECORD_COLOUR, lw=1.5, label=data.result.scenario)]
    if not data.self_reference:
        handles.append(Line2D([], [], color=REFERENCE_COLOUR, lw=1.0, ls="--",
                              label=f"{data.reference_label} (mean level)"))
    _legend(fig, handles)
    _title(fig, f"{data.result.scenario}: vibration level of each cycle (ISO band)")
    _save(fig, path)
    return fig


PLOTTERS = {VIBRATION: plot_vibration, SECTORS: plot_sectors, ORDERS: plot_orders,
            ZONES: plot_zones, TREND: plot_trend}


def write_figures(directory: str | Path, data: FigureData,
                  views: Sequence[str] | None = None) -> list[str]:
    """Write the figures of one scenario or record into ``directory``; return their names.

    Parameters
    ----------
    directory : path
        Existing directory.
    data : FigureData
        What the figures show.
    views : sequence of str, optional
        Only these of ``data.names``; all by default.

    Raises
    ------
    ValueError
        An unknown view.
    """
    d = Path(directory)
    wanted = list(data.names) if views is None else list(views)
    unknown = sorted(set(wanted) - set(data.names))
    if unknown:
        raise ValueError(f"write_figures: unknown view(s) {unknown}; known: {data.names}")
    fig = new_figure()
    for name in data.names:
        if name in wanted:
            PLOTTERS[name](d / name, data, fig)
    return [f for f in data.names if f in wanted]
