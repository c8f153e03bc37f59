"""Assessment: from simulation results to the judgement a report prints.

For each scenario and component: the ISO-band velocity RMS, its zone, the fuzzy impact,
the component's failure likelihood, the fuzzy risk score and level, the comparison with
the healthy baseline at the same speed (:mod:`enginehealth.inference.anomaly`), the
failure mode whose signature fits (:mod:`enginehealth.reports.knowledge`) and the action.

The summary table (:attr:`Assessment.summary`) has exactly the columns of
:data:`SUMMARY_COLUMNS`, one row per scenario and component in the order given. Its
``anomaly`` column is a bool (``True`` / ``False`` in CSV, read back as bool by pandas).
``failure_mode`` is the matched mode's name, ``"none"`` without an anomaly and
``"unclassified"`` for an anomaly no mode of a fitting kind explains. Without an anomaly
the action is the risk level's generic action (``RISK_LEVELS``); with one it is the
failure mode's action at that risk level, which is how a Level 1 piston anomaly inside
the ISO zones still asks for the piston installation to be inspected.

Floats are rounded so that reports are byte-identical run to run: velocity RMS columns
to :data:`VRMS_DECIMALS` decimals [mm/s], every other float to :data:`DECIMALS`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from enginehealth import COMPONENTS
from enginehealth.errors import InputError
from enginehealth.inference.anomaly import (
    DEFAULT_THRESHOLDS,
    Anomaly,
    AnomalyThresholds,
    Features,
    attribute_sources,
    compare_features,
    signal_features,
)
from enginehealth.model.result import SimulationResult
from enginehealth.reports.knowledge import Knowledge, Match, load_knowledge

#: The summary's columns, a contract with downstream scripts and the golden regression.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "scenario", "component", "rpm", "vrms_mm_s", "zone", "impact", "likelihood",
    "risk_score", "risk_level", "risk_label", "baseline_vrms_mm_s", "deviation_ratio",
    "anomaly", "failure_mode", "action",
)

#: Decimals of velocity RMS values [mm/s] and of every other float in the tables.
VRMS_DECIMALS = 6
DECIMALS = 4

#: Traces for the figures are decimated to at most this many points per scenario (the
#: figures are 640 px wide; 2000 points keep about 15 per 45-degree window at 8 cycles).
MAX_TRACE_POINTS = 2000
#: Window of the running RMS behind the impact and risk traces [crank deg]: one sector,
#: so the traces resolve where in the cycle vibration rises (the study's impact "spikes
#: near TDC"), as the sector table does.
TRACE_WINDOW_DEG = 45.0


@dataclass(frozen=True)
class Assessment:
    """Everything the report writer prints, computed once.

    Attributes
    ----------
    summary : DataFrame
        One row per scenario and component, columns :data:`SUMMARY_COLUMNS`.
    sectors : dict[str, DataFrame]
        Per scenario: ``sector`` (1..16), ``start_deg``, ``end_deg`` [deg] and
        ``<component>_vrms_mm_s`` [mm/s] for each component.
    traces : dict[str, DataFrame]
        Per scenario, including every baseline: ``t_s`` [s], ``crank_deg`` [deg] and for
        each component ``<c>_running_rms_mm_s`` [mm/s] (ISO band-limited, window
        :data:`TRACE_WINDOW_DEG` of crank angle),
        ``<c>_impact`` (1..5) = impact(running RMS), ``<c>_risk_score`` (1..25) and
        ``<c>_risk_level`` (1..5) = risk(impact trace, likelihood).
    rules : DataFrame
        The fuzzy rules that fired at each component's RMS: ``scenario, component,
        system`` (``"impact"`` or ``"risk"``), ``rule``, ``strength`` (> 0).
    anomalies : dict[str, dict[str, Anomaly]]
        Per scenario and component.
    matches : dict[str, dict[str, Match | None]]
        The failure mode matched to each anomaly (None without one).
    baseline_of : dict[str, str]
        Scenario -> its baseline scenario's name.
    knowledge : Knowledge
        FMEA knowledge used.
    thresholds : AnomalyThresholds
        Anomaly thresholds used.
    settings : Any
        The :class:`~enginehealth.inference.settings.InferenceSettings` used.
    transmitted : dict[str, dict[str, str | None]]
        Per scenario and component: the component whose fault this anomaly is
        transmitted from (:func:`~enginehealth.inference.anomaly.attribute_sources`), or
        None for a source or no anomaly.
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
    settings: Any = field(repr=False)
    transmitted: dict[str, dict[str, str | None]] = field(default_factory=dict)

    @property
    def scenarios(self) -> list[str]:
        """Assessed scenarios, in the order given."""
        return list(dict.fromkeys(self.summary["scenario"]))


def _check_inputs(results: Sequence[SimulationResult],
                  baselines: Mapping[str, SimulationResult]) -> None:
    if not results:
        raise InputError("assess_results: no results to assess")
    names = [r.scenario for r in results]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise InputError(f"assess_results: scenario(s) given more than once: {', '.join(dupes)}")
    for r in results:
        if r.scenario not in baselines:
            raise InputError(f"assess_results: no healthy baseline for scenario {r.scenario!r}; "
                             f"pass baselines[{r.scenario!r}] (a healthy scenario is its own)")
        b = baselines[r.scenario]
        if not np.isclose(b.rpm, r.rpm, rtol=1e-9, atol=0.0):
            raise InputError(f"scenario {r.scenario!r} at {r.rpm:g} rpm: its baseline "
                             f"{b.scenario!r} runs at {b.rpm:g} rpm; a baseline must run at "
                             f"the same speed")
        if not np.isclose(b.fs_hz, r.fs_hz, rtol=1e-9, atol=0.0):
            raise InputError(f"scenario {r.scenario!r}: sample rate {r.fs_hz:g} Hz differs from "
                             f"its baseline's {b.fs_hz:g} Hz")
        for res in (r, b):
            missing = [c for c in COMPONENTS if c not in res.velocity_mm_s]
            if missing:
                raise InputError(f"scenario {res.scenario!r}: no velocity for "
                                 f"{', '.join(missing)}")


def _band_limited(result: SimulationResult) -> dict[str, np.ndarray]:
    """The ISO-band velocity of each component, which the features and the traces share."""
    from enginehealth.inference.metrics import band_limit

    return {c: band_limit(result.velocity_mm_s[c], result.fs_hz, result.rpm)
            for c in COMPONENTS}


def _features(result: SimulationResult, band_limited: Mapping[str, np.ndarray]
              ) -> dict[str, Features]:
    return {c: signal_features(result.velocity_mm_s[c], result.fs_hz, result.rpm,
                               result.crank_deg, band_limited=band_limited[c])
            for c in COMPONENTS}


def _traces(result: SimulationResult, settings: Any,
            band_limited: Mapping[str, np.ndarray]) -> pd.DataFrame:
    from enginehealth.inference.impact import impact
    from enginehealth.inference.metrics import running_rms
    from enginehealth.inference.risk import risk

    n = result.t_s.size
    step = max(1, -(-n // MAX_TRACE_POINTS))
    keep = slice(0, n, step)
    window_s = TRACE_WINDOW_DEG / (6.0 * result.rpm)  # 6 rpm = crank deg per second
    rms = np.stack([
        np.asarray(running_rms(band_limited[c], result.fs_hz, window_s,
                               periodic=bool(result.info.get("periodic", False))),
                   dtype=float)[keep]
        for c in COMPONENTS])
    imp = np.asarray(impact(rms, zones=settings.zone_table), dtype=float)
    like = np.broadcast_to(np.array([[_likelihood(c, settings)] for c in COMPONENTS]),
                           imp.shape)
    # most samples sit on an impact plateau (1, 2, ...), where a single risk rule fires
    # fully and the fuzzy system knows the score without evaluating it
    score_a, level_a = risk(imp, like)
    score, level = np.asarray(score_a, dtype=float), np.asarray(level_a, dtype=int)
    cols: dict[str, np.ndarray] = {"t_s": result.t_s[keep], "crank_deg": result.crank_deg[keep]}
    for k, c in enumerate(COMPONENTS):
        cols[f"{c}_running_rms_mm_s"] = np.round(rms[k], VRMS_DECIMALS)
        cols[f"{c}_impact"] = np.round(imp[k], DECIMALS)
        cols[f"{c}_risk_score"] = np.round(score[k], DECIMALS)
        cols[f"{c}_risk_level"] = level[k]
    return pd.DataFrame(cols)


def _likelihood(component: str, settings: Any) -> float:
    from enginehealth.inference.likelihood import likelihood_for

    return float(likelihood_for(component, dict(settings.likelihood)))


def _sector_frame(features: dict[str, Features]) -> pd.DataFrame:
    n = len(features[COMPONENTS[0]].sector_rms_mm_s)
    width = 720.0 / n
    cols: dict[str, Any] = {
        "sector": np.arange(1, n + 1),
        "start_deg": np.arange(n) * width,
        "end_deg": (np.arange(n) + 1) * width,
    }
    for c in COMPONENTS:
        cols[f"{c}_vrms_mm_s"] = np.round(np.asarray(features[c].sector_rms_mm_s),
                                          VRMS_DECIMALS)
    return pd.DataFrame(cols)


def _fired(frame: pd.DataFrame) -> list[tuple[str, float]]:
    """Rules with strength > 0 from a one-row rule-strength table, in column order."""
    row = frame.iloc[0]
    return [(str(name), round(float(v), DECIMALS)) for name, v in row.items() if float(v) > 0.0]


def assess_results(results: Sequence[SimulationResult],
                   baselines: Mapping[str, SimulationResult],
                   settings: Any,
                   knowledge: Knowledge | None = None,
                   thresholds: AnomalyThresholds = DEFAULT_THRESHOLDS) -> Assessment:
    """Score every component of every result and explain the judgement.

    Parameters
    ----------
    results : sequence of SimulationResult
        The scenarios to assess, in report order; names must be unique.
    baselines : mapping of str to SimulationResult
        For each result's scenario name, the healthy result at the same speed (a healthy
        scenario maps to itself).
    settings : InferenceSettings
        Zone table (``.zone_table``) and component likelihoods (``.likelihood``).
    knowledge : Knowledge, optional
        FMEA knowledge; the packaged file by default.
    thresholds : AnomalyThresholds
        Anomaly thresholds (see :mod:`enginehealth.inference.anomaly`).

    Returns
    -------
    Assessment

    Raises
    ------
    InputError
        No results, duplicate names, a missing baseline, or a baseline at another speed
        or sample rate.
    """
    from enginehealth.inference.impact import impact, impact_system
    from enginehealth.inference.risk import RISK_LEVELS, risk, risk_system
    from enginehealth.inference.zones import zone_of

    _check_inputs(results, baselines)
    knowledge = knowledge if knowledge is not None else load_knowledge()
    fuzzy_impact = impact_system(settings.zone_table)  # the systems impact() and risk() use
    fuzzy_risk = risk_system()

    features: dict[str, dict[str, Features]] = {}
    band_limited: dict[str, dict[str, np.ndarray]] = {}
    every = list(results) + [baselines[r.scenario] for r in results]
    for res in every:
        if res.scenario not in features:
            band_limited[res.scenario] = _band_limited(res)
            features[res.scenario] = _features(res, band_limited[res.scenario])

    rows: list[dict[str, Any]] = []
    rule_rows: list[dict[str, Any]] = []
    anomalies: dict[str, dict[str, Anomaly]] = {}
    matches: dict[str, dict[str, Match | None]] = {}
    sectors: dict[str, pd.DataFrame] = {}
    transmitted: dict[str, dict[str, str | None]] = {}
    for r in results:
        base = baselines[r.scenario]
        anomalies[r.scenario], matches[r.scenario] = {}, {}
        sectors[r.scenario] = _sector_frame(features[r.scenario])
        found = {c: compare_features(c, features[r.scenario][c], features[base.scenario][c],
                                     thresholds) for c in COMPONENTS}
        sources = attribute_sources(found)
        transmitted[r.scenario] = sources
        for c in COMPONENTS:
            f, fb = features[r.scenario][c], features[base.scenario][c]
            vrms = f.vrms_mm_s
            like = _likelihood(c, settings)
            imp = float(np.asarray(impact(np.array([vrms]), zones=settings.zone_table))[0])
            score_a, level_a = risk(np.array([imp]), np.array([like]))
            score, level = float(np.asarray(score_a)[0]), int(np.asarray(level_a)[0])
            an = found[c]
            source = sources[c]
            m = knowledge.match(c, an.kind, an.sectors) if an.flag and not source else None
            anomalies[r.scenario][c], matches[r.scenario][c] = an, m
            generic = RISK_LEVELS[level].action
            if not an.flag:
                mode_name, action = "none", generic
            elif source is not None:
                src = source.replace("_", " ")
                mode_name = f"transmitted from {source}"
                action = (f"No separate action: this rise follows the {src} finding through "
                          f"the engine's couplings; recheck after the {src} is corrected.")
            elif m is None:
                mode_name = "unclassified"
                action = (f"{generic} Inspect the {c.replace('_', ' ')}: its vibration departs "
                          f"from the healthy baseline ({an.kind}).")
            else:
                mode_name, action = m.mode.name, m.mode.action(level)
            rows.append({
                "scenario": r.scenario, "component": c, "rpm": float(r.rpm),
                "vrms_mm_s": round(vrms, VRMS_DECIMALS),
                "zone": zone_of(vrms, settings.zone_table),
                "impact": round(imp, DECIMALS), "likelihood": round(like, DECIMALS),
                "risk_score": round(score, DECIMALS), "risk_level": level,
                "risk_label": RISK_LEVELS[level].label,
                "baseline_vrms_mm_s": round(fb.vrms_mm_s, VRMS_DECIMALS),
                "deviation_ratio": round(an.deviation_ratio, DECIMALS),
                "anomaly": bool(an.flag), "failure_mode": mode_name, "action": action,
            })
            fired = [("impact", name, s)
                     for name, s in _fired(fuzzy_impact.rule_strengths(np.array([vrms])))]
            fired += [("risk", name, s) for name, s in
                      _fired(fuzzy_risk.rule_strengths(np.array([imp]), np.array([like])))]
            rule_rows += [{"scenario": r.scenario, "component": c, "system": sys_,
                           "rule": name, "strength": s} for sys_, name, s in fired]

    traces = {name: _traces(res, settings, band_limited[name])
              for name, res in {res.scenario: res for res in every}.items()}
    summary = pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))
    summary["anomaly"] = summary["anomaly"].astype(bool)
    summary["risk_level"] = summary["risk_level"].astype(int)
    rules = pd.DataFrame(rule_rows, columns=["scenario", "component", "system", "rule",
                                             "strength"])
    return Assessment(
        summary=summary, sectors=sectors, traces=traces, rules=rules, anomalies=anomalies,
        matches=matches, baseline_of={r.scenario: baselines[r.scenario].scenario
                                      for r in results},
        knowledge=knowledge, thresholds=thresholds, settings=settings,
        transmitted=transmitted,
    )
