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

Drawing: see :mod:`enginehealth.reports.canvas` (matplotlib's Agg renderer, no figure or axes).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from enginehealth import COMPONENTS
from enginehealth.cycle import CYCLE_DEG
from enginehealth.inference.risk import LEVEL_CUTS
from enginehealth.model.result import SimulationResult
from enginehealth.reports.canvas import (
    DPI,
    FIGSIZE_IN,
    LEFT,
    LIMIT_FONT,
    RIGHT,
    TITLE_FONT,
    Canvas,
    Panel,
    column_envelope,
    data_limits,
    draw_axes,
    frame,
    legend,
    ticks,
)

#: File names of the four views, in the order the reports list them.
FIGURE_NAMES: tuple[str, ...] = ("vibration.png", "rms_trace.png", "impact_trace.png",
                                 "risk_trace.png")

BASELINE_COLOUR = "0.15"
SCENARIO_COLOUR = "tab:red"
LIMIT_COLOUR = "tab:blue"

#: Pixel columns the vibration traces are reduced to: the axes' width in pixels (544;
#: 2400 samples per cycle are 4.4 per column).
ENVELOPE_COLUMNS = round(FIGSIZE_IN[0] * DPI * (RIGHT - LEFT))


def new_canvas() -> Canvas:
    """A canvas for one scenario's figures (each figure clears it before drawing)."""
    return Canvas()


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


def plot_vibration(path: str | Path, result: SimulationResult, baseline: SimulationResult,
                   canvas: Canvas | None = None) -> None:
    """Velocity of each component against crank angle, 0–720° [mm/s], baseline overlaid.

    Parameters
    ----------
    path : path
        PNG file to write.
    result, baseline : SimulationResult
        Scenario and its healthy baseline at the same speed.
    canvas : Canvas, optional
        Canvas to draw on (reused across figures; a new one by default).
    """
    canvas = canvas if canvas is not None else new_canvas()
    canvas.clear()
    same = baseline.scenario == result.scenario
    series = [(result, SCENARIO_COLOUR, 0.8, result.scenario)]
    if not same:  # the baseline on top, thin and dark, so both stay visible
        series.append((baseline, BASELINE_COLOUR, None, f"baseline ({baseline.scenario})"))
    xlim = (0.0, CYCLE_DEG)
    lines = [[_cycle_lines(r.crank_deg, r.velocity_mm_s[c], ENVELOPE_COLUMNS)
              for r, *_ in series] for c in COMPONENTS]
    panels = [Panel(box, xlim, data_limits(*(v for _, v in row)))
              for box, row in zip(canvas.boxes, lines, strict=True)]
    x_ticks = ticks(*xlim, "x", fixed=np.arange(0.0, CYCLE_DEG + 1.0, 90.0))
    draw_axes(canvas, panels, x_ticks, [f"{c}\n[mm/s]" for c in COMPONENTS],
               "crank angle [deg] (0 = firing TDC)")
    for p, row in zip(panels, lines, strict=True):
        for (x, v), (_, colour, alpha, _) in zip(row, series, strict=True):
            canvas.line(p.x(x), p.y(v), colour, 0.5, alpha=alpha, clip=p.box)
        frame(canvas, p)
    legend(canvas, panels[0], [(label, colour, 0.5, alpha)
                                for _, colour, alpha, label in series])
    canvas.text(f"{result.scenario}: vibration velocity over the cycle ({result.rpm:g} rpm)",
                canvas.width / 2.0, 0.98 * canvas.height, TITLE_FONT, ha="center", va="top")
    canvas.png(Path(path))


def plot_trace(path: str | Path, scenario: str, trace: pd.DataFrame,
               baseline_trace: pd.DataFrame | None, suffix: str, ylabel: str, title: str,
               limits: Sequence[float] = (), limit_labels: Sequence[str] = (),
               floor: float = 0.0, min_top: float = 1.0, canvas: Canvas | None = None
               ) -> None:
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
    canvas : Canvas, optional
        Canvas to draw on (reused across figures; a new one by default).
    """
    canvas = canvas if canvas is not None else new_canvas()
    canvas.clear()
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
        panels.append(Panel(box, xlim, (floor, top)))
        tops.append(top)
    draw_axes(canvas, panels, ticks(*xlim, "x"), [f"{c}\n{ylabel}" for c in COMPONENTS],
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
        frame(canvas, p)
        for value, label in drawn:
            canvas.text(f" {label}", x0 + 0.005 * (x1 - x0), float(p.y(value)), LIMIT_FONT,
                        va="bottom")
    legend(canvas, panels[0], [(label, colour, lw, None) for label, colour, lw in series])
    canvas.text(title, canvas.width / 2.0, 0.98 * canvas.height, TITLE_FONT, ha="center",
                va="top")
    canvas.png(Path(path))


def prepare() -> None:
    """Import matplotlib's renderer now, so that worker processes forked afterwards have
    it loaded instead of each importing it again (~0.25 s)."""
    new_canvas()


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
    canvas = new_canvas()
    if FIGURE_NAMES[0] in wanted:
        plot_vibration(d / FIGURE_NAMES[0], result, baseline, canvas)
    if FIGURE_NAMES[1] in wanted:
        plot_trace(d / FIGURE_NAMES[1], s, trace, base, "_running_rms_mm_s", "RMS [mm/s]",
                   f"{s}: running velocity RMS (window 45° of crank angle)",
                   limits=zone_limits,
                   min_top=1.15 * zone_limits[0] if len(zone_limits) else 1.0,
                   limit_labels=("Good | Satisfactory", "Satisfactory | Unsatisfactory",
                                 "Unsatisfactory | Unacceptable"), canvas=canvas)
    if FIGURE_NAMES[2] in wanted:
        plot_trace(d / FIGURE_NAMES[2], s, trace, base, "_impact", "impact [1..5]",
                   f"{s}: fuzzy impact of the running RMS", floor=0.0, min_top=5.5,
                   canvas=canvas)
    if FIGURE_NAMES[3] in wanted:
        plot_trace(d / FIGURE_NAMES[3], s, trace, base, "_risk_score", "risk [1..25]",
                   f"{s}: fuzzy risk score", limits=LEVEL_CUTS,
                   limit_labels=("level 1 | 2", "level 2 | 3", "level 3 | 4", "level 4 | 5"),
                   floor=0.0, min_top=6.5, canvas=canvas)
    return [f for f in FIGURE_NAMES if f in wanted]
