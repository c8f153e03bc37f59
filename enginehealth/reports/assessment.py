"""Assessment tables: a :class:`~enginehealth.inference.diagnosis.judgement.Diagnosis` as the
frames and lookups the report writer prints.

The judgement is made in :mod:`enginehealth.inference.diagnosis.judgement`; here it is only laid
out. The summary table (:attr:`Assessment.summary`) has exactly the columns of
:data:`SUMMARY_COLUMNS`, one row per record and judged component in the order given.
Its ``anomaly`` column is a bool (``True`` / ``False`` in CSV, read back as bool by
pandas). ``failure_mode`` is the matched mode's name, ``"none"`` without an anomaly and
``"unclassified"`` for an anomaly no mode of a fitting kind explains.

Floats are rounded so that reports are byte-identical run to run: velocity RMS columns
to :data:`VRMS_DECIMALS` decimals [mm/s], every other float to :data:`DECIMALS`.

The sector table (:attr:`Assessment.sectors`, written as ``sectors.csv``) has the columns
of :func:`sector_columns`: per component its sector RMS, the baseline's and their ratio,
in the order the scenario report prints them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd

from enginehealth import COMPONENTS
from enginehealth.cycle import sector_width_deg
from enginehealth.inference.diagnosis.anomaly import Anomaly, AnomalyThresholds
from enginehealth.inference.diagnosis.evidence import PhaseInfo
from enginehealth.inference.diagnosis.judgement import Diagnosis, Judgement
from enginehealth.inference.risk.knowledge import Knowledge, Match
from enginehealth.inference.risk.likelihood import LikelihoodAssessment
from enginehealth.inference.settings import InferenceSettings

#: The summary's columns, a contract with downstream scripts and the golden regression.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "scenario", "component", "rpm", "vrms_mm_s", "zone", "impact", "likelihood",
    "risk_score", "risk_level", "risk_label", "baseline_vrms_mm_s", "deviation_ratio",
    "anomaly", "failure_mode", "action", "sensor_check",
    "likelihood_reason", "failure_probability", "risk_score_low", "risk_score_high",
    "risk_level_low", "risk_level_high", "risk_level_probability",
    "fault_parameter", "fault_factor", "fault_factor_low", "fault_factor_high",
)

#: Decimals of velocity RMS values [mm/s] and of every other float in the tables.
VRMS_DECIMALS = 6
DECIMALS = 4


def sector_columns() -> list[str]:
    """The columns of a sector table (``sectors.csv``), in order.

    ``sector`` (1..16), ``start_deg``, ``end_deg`` [deg], then per component (in
    :data:`~enginehealth.COMPONENTS` order) ``<c>_vrms_mm_s`` (the record's ISO-band RMS
    in the sector [mm/s]), ``<c>_baseline_vrms_mm_s`` (the healthy baseline's [mm/s]) and
    ``<c>_ratio`` (the sector ratio the anomaly test reads [-]: for a simulation
    ``(vrms + f) / (baseline + f)`` with ``f`` = 5 % of the baseline's overall RMS, so a
    nearly silent sector does not make a large ratio; for a measured record the ratio of
    the engine-synchronous parts). Empty (NaN) where a component is not measured.
    """
    cols = ["sector", "start_deg", "end_deg"]
    for c in COMPONENTS:
        cols += [f"{c}_vrms_mm_s", f"{c}_baseline_vrms_mm_s", f"{c}_ratio"]
    return cols


@dataclass(frozen=True)
class Assessment:
    """Everything the report writer prints, laid out once from a diagnosis.

    Attributes
    ----------
    summary : DataFrame
        One row per record and judged component, columns :data:`SUMMARY_COLUMNS`.
    sectors : dict[str, DataFrame]
        Per record: the columns of :func:`sector_columns` (NaN where not measured).
    traces : dict[str, DataFrame]
        :attr:`Diagnosis.traces <enginehealth.inference.diagnosis.judgement.Diagnosis.traces>`,
        rounded like the tables.
    rules : DataFrame
        The fuzzy rules that fired at each component's RMS: ``scenario, component,
        system`` (``"impact"`` or ``"risk"``), ``rule``, ``strength`` (> 0).
    anomalies : dict[str, dict[str, Anomaly]]
        Per record and judged component.
    matches : dict[str, dict[str, Match | None]]
        The failure mode matched to each anomaly (None without one).
    baseline_of : dict[str, str]
        Record -> its baseline's name.
    knowledge : Knowledge
        FMEA knowledge used.
    thresholds : AnomalyThresholds
        Anomaly thresholds used.
    settings : Any
        The :class:`~enginehealth.inference.settings.InferenceSettings` used.
    transmitted : dict[str, dict[str, str | None]]
        Per record and judged component: the component whose fault this anomaly is
        transmitted from, or None for a source or no anomaly.
    judgements : dict[str, dict[str, Judgement]]
        Per record and component: the judgement itself (sensor check, synchronous and
        background levels, the statistic behind a flag).
    phase : dict[str, PhaseInfo]
        Per record: how its crank angle is known.
    cycles : dict[str, int]
        Per record: the whole 720-degree cycles the judgement scored (a measured record
        after it was trimmed to start at firing TDC). Every report counts cycles this way.
    likelihood : LikelihoodAssessment or None
        How each likelihood was reached and the risk's Monte Carlo spread (None when the
        diagnosis' constant likelihood was used).
    """

    summary: pd.DataFrame
    sectors: dict[str, pd.DataFrame]
    traces: dict[str, pd.DataFrame]
    rules: pd.DataFrame
    anomalies: dict[str, dict[str, Anomaly]]
    matches: dict[str, dict[str, Match | None]]
    baseline_of: dict[str, str]
    knowledge: Knowledge
    thresholds: AnomalyThresholds
    settings: InferenceSettings = field(repr=False)
    transmitted: dict[str, dict[str, str | None]] = field(default_factory=dict)
    judgements: dict[str, dict[str, Judgement]] = field(default_factory=dict, repr=False)
    phase: dict[str, PhaseInfo] = field(default_factory=dict)
    cycles: dict[str, int] = field(default_factory=dict)
    likelihood: LikelihoodAssessment | None = field(default=None, repr=False)

    @property
    def scenarios(self) -> list[str]:
        """Assessed records, in the order given."""
        return list(dict.fromkeys(self.summary["scenario"]))

    def is_reference(self, record: str) -> bool:
        """Whether ``record`` is its own baseline: a healthy preset is the reference the
        other scenarios at its speed are compared with, not compared with itself."""
        return self.baseline_of.get(record) == record


def _sector_frame(anomalies: dict[str, Anomaly], n: int) -> pd.DataFrame:
    """The sector table of one record (:func:`sector_columns`) from its anomalies."""
    width = sector_width_deg(n)
    cols: dict[str, Any] = {
        "sector": np.arange(1, n + 1),
        "start_deg": np.arange(n) * width,
        "end_deg": (np.arange(n) + 1) * width,
    }
    missing = (np.nan,) * n
    for c in COMPONENTS:
        an = anomalies.get(c)
        own = an.sector_vrms_mm_s if an is not None and an.sector_vrms_mm_s else missing
        base = (an.baseline_sector_vrms_mm_s
                if an is not None and an.baseline_sector_vrms_mm_s else missing)
        ratio = an.sector_ratios if an is not None else missing
        cols[f"{c}_vrms_mm_s"] = np.round(np.asarray(own, dtype=float), VRMS_DECIMALS)
        cols[f"{c}_baseline_vrms_mm_s"] = np.round(np.asarray(base, dtype=float),
                                                   VRMS_DECIMALS)
        cols[f"{c}_ratio"] = np.round(np.asarray(ratio, dtype=float), DECIMALS)
    return pd.DataFrame(cols, columns=sector_columns())


def _rounded_trace(trace: pd.DataFrame) -> pd.DataFrame:
    out = trace.copy()
    for c in COMPONENTS:
        out[f"{c}_running_rms_mm_s"] = np.round(out[f"{c}_running_rms_mm_s"], VRMS_DECIMALS)
        out[f"{c}_impact"] = np.round(out[f"{c}_impact"], DECIMALS)
        out[f"{c}_risk_score"] = np.round(out[f"{c}_risk_score"], DECIMALS)
    return out


def _likelihood_columns(likelihood: LikelihoodAssessment | None, record: str,
                        component: str) -> dict[str, Any]:
    """The summary's likelihood and risk-spread columns of one judgement (NaN / -1 where
    there is nothing to say: no likelihood assessment, or a channel not judged)."""
    lj = likelihood.judged.get((record, component)) if likelihood is not None else None
    sp = lj.spread if lj is not None else None
    return {
        "likelihood_reason": (lj.reason if lj is not None else
                              "constant likelihood of the inference settings (no life model "
                              "applied)"),
        "failure_probability": (float(f"{lj.probability:.6g}") if lj is not None
                                and np.isfinite(lj.probability) else np.nan),
        "risk_score_low": round(sp.score_low, DECIMALS) if sp else np.nan,
        "risk_score_high": round(sp.score_high, DECIMALS) if sp else np.nan,
        "risk_level_low": sp.level_low if sp else -1,
        "risk_level_high": sp.level_high if sp else -1,
        "risk_level_probability": round(sp.probability, DECIMALS) if sp else np.nan,
    }


def tabulate(diagnosis: Diagnosis, likelihood: LikelihoodAssessment | None = None
             ) -> Assessment:
    """Lay a diagnosis out as the report's tables (rounded, column contract);
    ``likelihood`` (:func:`~enginehealth.inference.risk.likelihood.assess_likelihood`, whose
    ``diagnosis`` this should be) fills the likelihood-reason and risk-spread columns."""
    rows: list[dict[str, Any]] = []
    rule_rows: list[dict[str, Any]] = []
    anomalies: dict[str, dict[str, Anomaly]] = {s: {} for s in diagnosis.records}
    matches: dict[str, dict[str, Match | None]] = {s: {} for s in diagnosis.records}
    transmitted: dict[str, dict[str, str | None]] = {s: {} for s in diagnosis.records}
    n_sectors: dict[str, int] = {}
    for j in diagnosis.judgements:
        s, c = j.record, j.component
        anomalies[s][c], matches[s][c], transmitted[s][c] = j.anomaly, j.match, j.transmitted_from
        if not j.anomaly.sector_vrms_mm_s:  # the judgement's own sector RMS is the truth
            anomalies[s][c] = replace(j.anomaly, sector_vrms_mm_s=j.sector_vrms_mm_s)
        n_sectors[s] = len(j.sector_vrms_mm_s)
        rows.append({
            "scenario": s, "component": c, "rpm": j.rpm,
            "vrms_mm_s": round(j.vrms_mm_s, VRMS_DECIMALS), "zone": j.zone,
            "impact": round(j.impact, DECIMALS), "likelihood": round(j.likelihood, DECIMALS),
            "risk_score": round(j.risk_score, DECIMALS), "risk_level": j.risk_level,
            "risk_label": j.risk_label,
            "baseline_vrms_mm_s": round(j.baseline_vrms_mm_s, VRMS_DECIMALS),
            "deviation_ratio": round(j.anomaly.deviation_ratio, DECIMALS),
            "anomaly": bool(j.anomaly.flag), "failure_mode": j.failure_mode,
            "action": j.action, "sensor_check": j.sensor_check,
            **_likelihood_columns(likelihood, s, c),
            # filled by the severity fit (enginehealth.reports.trend.with_severity);
            # missing (an empty CSV cell) where nothing is sized
            "fault_parameter": np.nan, "fault_factor": np.nan, "fault_factor_low": np.nan,
            "fault_factor_high": np.nan,
        })
        rule_rows += [{"scenario": s, "component": c, "system": system, "rule": rule,
                       "strength": round(strength, DECIMALS)}
                      for system, rule, strength in j.fired_rules]
    summary = pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))
    summary["anomaly"] = summary["anomaly"].astype(bool)
    summary["risk_level"] = summary["risk_level"].astype(int)
    for col in ("risk_level_low", "risk_level_high"):
        summary[col] = summary[col].astype(int)
    rules = pd.DataFrame(rule_rows, columns=["scenario", "component", "system", "rule",
                                             "strength"])
    return Assessment(
        summary=summary,
        sectors={s: _sector_frame(anomalies[s], n_sectors[s]) for s in diagnosis.records},
        traces={name: _rounded_trace(t) for name, t in diagnosis.traces.items()},
        rules=rules, anomalies=anomalies, matches=matches,
        baseline_of=dict(diagnosis.baseline_of), knowledge=diagnosis.knowledge,
        thresholds=diagnosis.thresholds, settings=diagnosis.settings,
        transmitted=transmitted,
        judgements={r: diagnosis.of(r) for r in diagnosis.records},
        phase=dict(diagnosis.phase), likelihood=likelihood,
        cycles={r: _whole_cycles(diagnosis, r) for r in diagnosis.records},
    )


def _whole_cycles(diagnosis: Diagnosis, record: str) -> int:
    """Whole 720-degree cycles of a record as judged (0 when not known)."""
    rec = diagnosis.aligned.get(record)
    if rec is None:
        return 0
    return int(rec.n_samples // rec.samples_per_cycle)


__all__ = ["DECIMALS", "SUMMARY_COLUMNS", "VRMS_DECIMALS", "Assessment", "sector_columns",
           "tabulate"]
