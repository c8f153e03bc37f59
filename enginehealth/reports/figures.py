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
the scenario's red. matplotlib is imported inside the plotting functions only (Agg canvas, no
pyplot state), and figures are deterministic: fixed size and dpi, no software or date
metadata, so the same data give the same bytes.

Speed (a report draws 20 figures): a process draws all its figures on one
:class:`matplotlib.figure.Figure` whose five axes and their ticks are built once (building
them is most of the cost of a plot) and emptied before each plot; everything a plot sets
is reset, so the bytes do not depend on what was drawn before. The vibration traces are
drawn as their per-pixel-column envelope (:func:`column_envelope`: every peak is kept), and
the PNG is written as RGB (the figure is opaque) with fast zlib settings.
"""

from __future__ import annotations

from collections.abc import Sequence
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

#: Risk-score edges between the levels 1|2, 2|3, 3|4, 4|5 (bands 1–5, 6–11, 12–15, 16–19).
RISK_BAND_EDGES = (5.5, 11.5, 15.5, 19.5)

#: zlib level of the PNGs (1: fastest; 6, the default, gains 3 % in size at twice the time).
PNG_COMPRESS_LEVEL = 1
#: Crank-angle span of the vibration plot [deg].
CYCLE_DEG = 720.0
#: Pixel columns the vibration traces are reduced to: the axes' width in pixels (544;
#: 2400 samples per cycle are 4.4 per column).
ENVELOPE_COLUMNS = round(FIGSIZE_IN[0] * DPI * (0.98 - 0.13))


def _new_figure() -> tuple[Any, Any]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    # a fixed layout: deterministic and much cheaper than constrained layout
    fig.subplots_adjust(left=0.13, right=0.98, top=0.95, bottom=0.06, hspace=0.12)
    axes = fig.subplots(len(COMPONENTS), 1, sharex=True)
    for ax in axes:
        ax.grid(True, lw=0.3)
    return fig, axes


#: This process's figure (built on first use; a forked worker inherits the parent's).
_FIGURE: list[tuple[Any, Any]] = []


def _figure() -> tuple[Any, Any]:
    """The process's figure and axes, emptied of the previous plot.

    Each plot sets its labels, limits and x ticks itself; what it adds (lines, texts,
    legend) is removed here and the axes return to autoscaling with default x ticks, the
    state of a new figure, so a figure's bytes do not depend on the plots before it.
    """
    from matplotlib.ticker import AutoLocator

    if not _FIGURE:
        _FIGURE.append(_new_figure())
    fig, axes = _FIGURE[0]
    for ax in axes:
        for artist in [*ax.lines, *ax.texts]:
            artist.remove()
        if ax.legend_ is not None:
            ax.legend_.remove()
        ax.relim()  # no artists left: empty data limits, as on new axes
        ax.set_autoscale_on(True)
    axes[0].xaxis.set_major_locator(AutoLocator())  # shared by all five axes
    axes[0].xaxis.isDefault_majloc = True
    return fig, axes


def _save(fig: Any, path: Path) -> None:
    from PIL import Image

    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    # The figure is opaque, so RGB loses nothing; zlib level 1 encodes about twice as fast
    # as the default 6 for files about 3 % larger.
    Image.fromarray(np.ascontiguousarray(rgba[..., :3])).save(
        path, format="png", compress_level=PNG_COMPRESS_LEVEL, dpi=(DPI, DPI))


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
    fig, axes = _figure()
    same = baseline.scenario == result.scenario
    for ax, c in zip(axes, COMPONENTS, strict=True):
        ax.plot(*_cycle_lines(result.crank_deg, result.velocity_mm_s[c], ENVELOPE_COLUMNS),
                color=SCENARIO_COLOUR, lw=0.5, alpha=0.8, label=result.scenario)
        if not same:  # the baseline on top, thin and dark, so both stay visible
            ax.plot(*_cycle_lines(baseline.crank_deg, baseline.velocity_mm_s[c],
                                  ENVELOPE_COLUMNS),
                    color=BASELINE_COLOUR, lw=0.5, label=f"baseline ({baseline.scenario})")
        ax.set_ylabel(f"{c}\n[mm/s]")
    axes[-1].set_xlim(0.0, CYCLE_DEG)
    axes[-1].set_xticks(np.arange(0.0, CYCLE_DEG + 1.0, 90.0))
    axes[-1].set_xlabel("crank angle [deg] (0 = firing TDC)")
    axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{result.scenario}: vibration velocity over the cycle ({result.rpm:g} rpm)")
    _save(fig, Path(path))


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
    fig, axes = _figure()
    for ax, c in zip(axes, COMPONENTS, strict=True):
        col = f"{c}{suffix}"
        top = float(trace[col].max())
        if baseline_trace is not None:
            top = max(top, float(baseline_trace[col].max()))
        ax.plot(trace["t_s"], trace[col], color=SCENARIO_COLOUR, lw=0.9, label=scenario)
        if baseline_trace is not None:
            ax.plot(baseline_trace["t_s"], baseline_trace[col], color=BASELINE_COLOUR, lw=0.7,
                    label="baseline")
        top = max(min_top, 1.15 * top)
        for value, label in zip(limits, limit_labels, strict=False):
            if value < top:
                ax.axhline(value, color=LIMIT_COLOUR, ls="--", lw=0.7)
                ax.text(0.005, value, f" {label}", transform=ax.get_yaxis_transform(),
                        va="bottom", fontsize=6)
        ax.set_ylim(floor, top)
        ax.set_ylabel(f"{c}\n{ylabel}")
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(title)
    _save(fig, Path(path))


def prepare() -> None:
    """Import matplotlib and build this process's figure now, so that worker processes
    forked afterwards inherit both instead of each doing it again."""
    _figure()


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
