"""Severity columns of the summary and the trend figure of ``enginehealth trend``
(format only: the fits are made in :mod:`enginehealth.calibration.severity` and
:mod:`enginehealth.jobs.trend`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from enginehealth.calibration.severity import Severity
from enginehealth.reports.assessment import DECIMALS, Assessment


def with_severity(assessment: Assessment,
                  severities: Mapping[tuple[str, str], Severity]) -> Assessment:
    """``assessment`` with the summary's ``fault_parameter``, ``fault_factor``,
    ``fault_factor_low`` and ``fault_factor_high`` filled for each (record, component)
    in ``severities`` (left empty elsewhere); values rounded to ``DECIMALS``."""
    summary = assessment.summary.copy()
    summary["fault_parameter"] = summary["fault_parameter"].astype(object)
    for (record, component), s in severities.items():
        row = (summary["scenario"] == record) & (summary["component"] == component)
        summary.loc[row, "fault_parameter"] = s.field
        summary.loc[row, "fault_factor"] = round(s.factor, DECIMALS)
        summary.loc[row, "fault_factor_low"] = round(s.low, DECIMALS)
        summary.loc[row, "fault_factor_high"] = round(s.high, DECIMALS)
    return dataclasses.replace(assessment, summary=summary)


def trend_figure(path: str | Path, component: str, points: pd.DataFrame,
                 fits: Mapping[str, Mapping[str, Any]], limits: Mapping[str, float],
                 act: float | None, field_name: str) -> None:
    """Draw one component's trend: level [mm/s] and fault size over running hours.

    Parameters
    ----------
    path : path
        PNG to write.
    component : str
        The component drawn.
    points : DataFrame
        Per record: ``running_hours`` [h], ``vrms_mm_s`` [mm/s], ``fault_factor``,
        ``fault_factor_low``, ``fault_factor_high`` (NaN where not sized).
    fits : mapping
        Metric (``"vrms_mm_s"``, ``"fault_factor"``) -> ``{"hours": array, "fit": array,
        "low": array, "high": array}`` (the fitted line and its confidence band).
    limits : mapping of str to float
        Zone limit name -> level [mm/s] (zone C and D boundaries), drawn as lines.
    act : float, optional
        The fault size at which to act, drawn as a line.
    field_name : str
        The fault field plotted.

    Drawn with matplotlib's object API (no pyplot), imported here.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 5.6), dpi=100)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    h = points["running_hours"].to_numpy(float)
    ax1.plot(h, points["vrms_mm_s"].to_numpy(float), "o", color="C0", label="records")
    for name, color in (("vrms_mm_s", "C0"), ("fault_factor", "C1")):
        ax = ax1 if name == "vrms_mm_s" else ax2
        fit = fits.get(name)
        if fit is not None:
            ax.plot(fit["hours"], fit["fit"], "-", color=color, label="least-squares trend")
            ax.fill_between(fit["hours"], fit["low"], fit["high"], color=color, alpha=0.2,
                            label="95 % confidence band")
    for name, value in limits.items():
        ax1.axhline(value, linestyle="--", color="C3" if "D" in name else "C2", label=name)
    ax1.set_ylabel("ISO-band velocity RMS [mm/s]")
    ax1.set_title(f"{component}: level and fault size over running hours")
    ax1.legend(fontsize=7, loc="upper left")
    f = points["fault_factor"].to_numpy(float)
    if np.isfinite(f).any():
        lo = f - points["fault_factor_low"].to_numpy(float)
        hi = points["fault_factor_high"].to_numpy(float) - f
        ax2.errorbar(h, f, yerr=np.vstack([lo, hi]), fmt="o", color="C1", capsize=3,
                     label="fitted fault size (interval)")
    if act is not None:
        ax2.axhline(act, linestyle="--", color="C3", label=f"act at {act:g}")
    ax2.set_ylabel(field_name or "fault size")
    ax2.set_xlabel("running hours [h]")
    ax2.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)


__all__ = ["trend_figure", "with_severity"]
