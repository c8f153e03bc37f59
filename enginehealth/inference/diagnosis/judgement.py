"""Judgement, the last stage of the diagnosis: one frozen judgement per (record, component).

For each component a record has: the ISO-band velocity RMS, its zone, the fuzzy impact,
the component's failure likelihood, the fuzzy risk score and level, the comparison with
the healthy baseline at the same speed (:mod:`enginehealth.inference.diagnosis.anomaly`),
the source attribution (:mod:`enginehealth.inference.diagnosis.attribution`: a rise that
follows another component's through the couplings), the failure mode whose signature fits
(:mod:`enginehealth.inference.risk.knowledge`) and the action (:func:`judge_record`).
:func:`enginehealth.inference.diagnosis.pipeline.diagnose` runs the stages and collects
the judgements in a :class:`Diagnosis`.

Action
------
Without an anomaly the action is the risk level's generic action
(:data:`~enginehealth.inference.risk.matrix.RISK_LEVELS`); with one it is the failure mode's
action at that risk level, which is how a Level 1 piston anomaly inside the ISO zones
still asks for the piston installation to be inspected. A rise transmitted from another
component gets no separate action; an anomaly no mode of a fitting kind explains asks
for an inspection of the component ("unclassified")
(:func:`enginehealth.inference.risk.knowledge.action_for`, beside the FMEA modes, so that
the likelihood's re-scoring gives the same action without importing the diagnosis).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from enginehealth import COMPONENTS
from enginehealth.cycle import DEG_PER_S_PER_RPM
from enginehealth.inference.diagnosis.anomaly import Anomaly, AnomalyThresholds
from enginehealth.inference.diagnosis.attribution import Attribution, low_as_predicted
from enginehealth.inference.diagnosis.evidence import (
    SPEED_NOT_CONFIRMED,
    MeasuredEvidence,
    PhaseInfo,
)
from enginehealth.inference.diagnosis.features import Features
from enginehealth.inference.risk.knowledge import Knowledge, Match, action_for
from enginehealth.inference.risk.likelihood_scale import likelihood_for
from enginehealth.inference.settings import InferenceSettings
from enginehealth.signals.metrics import band_limited
from enginehealth.signals.record import VibrationRecord

if TYPE_CHECKING:
    from enginehealth.inference.risk.impact import FuzzyImpact
    from enginehealth.inference.risk.matrix import FuzzyRisk

#: Window of the running RMS behind the impact and risk traces [crank deg]: one sector,
#: so the traces resolve where in the cycle vibration rises (the study's impact "spikes
#: near TDC"), as the sector table does.
TRACE_WINDOW_DEG = 45.0
#: Traces are decimated to at most this many points per record (the figures are 640 px
#: wide; 2000 points keep about 15 per 45-degree window at 8 cycles).
MAX_TRACE_POINTS = 2000


@dataclass(frozen=True)
class Judgement:
    """What the tool concludes about one component of one record.

    Attributes
    ----------
    record, component : str
        Which record and component.
    rpm : float
        Crank speed of the record [rev/min].
    vrms_mm_s, baseline_vrms_mm_s : float
        ISO-band velocity RMS of the record and of its baseline [mm/s].
    zone : str
        ISO 10816-3 zone of ``vrms_mm_s``.
    impact : float
        Fuzzy impact, 1..5.
    likelihood : float
        Failure likelihood used, 1..5.
    risk_score : float
        Fuzzy risk score, 1..25.
    risk_level : int
        Risk level, 1..5; ``risk_label`` its name.
    anomaly : Anomaly
        The comparison with the baseline.
    transmitted_from : str or None
        The component this anomaly follows through the couplings (None: a source, or no
        anomaly).
    match : Match or None
        The failure mode matched to a source anomaly.
    failure_mode : str
        ``match``'s name; ``"none"`` without an anomaly, ``"unclassified"`` for an anomaly
        no mode explains, ``"transmitted from <component>"``.
    action : str
        What the crew should do.
    sector_vrms_mm_s : tuple of float
        ISO-band RMS of each 45-degree sector [mm/s].
    fired_rules : tuple of (system, rule, strength)
        Fuzzy rules with strength > 0 behind impact (``"impact"``) and risk (``"risk"``).
    sensor_check : str
        ``"ok"``, or why the channel cannot be judged (then ``failure_mode`` is ``"sensor
        fault"``, zone ``"not judged"``, risk level 0 and impact and risk NaN).
    sync_vrms_mm_s, background_vrms_mm_s : float
        Synchronous (engine) and non-synchronous (background) ISO-band level of a measured
        record [mm/s]; NaN for a simulation.
    statistic : str
        The test behind the level verdict of a measured record (empty for a simulation).
    """

    record: str
    component: str
    rpm: float
    vrms_mm_s: float
    zone: str
    impact: float
    likelihood: float
    risk_score: float
    risk_level: int
    risk_label: str
    baseline_vrms_mm_s: float
    anomaly: Anomaly
    transmitted_from: str | None
    match: Match | None
    failure_mode: str
    action: str
    sector_vrms_mm_s: tuple[float, ...]
    fired_rules: tuple[tuple[str, str, float], ...] = field(default=(), repr=False)
    sensor_check: str = "ok"
    sync_vrms_mm_s: float = math.nan
    background_vrms_mm_s: float = math.nan
    statistic: str = ""


@dataclass(frozen=True)
class Diagnosis:
    """The judgements of a set of records, with what they were judged against.

    Attributes
    ----------
    judgements : tuple of Judgement
        One per record and present component, records in the order given, components
        in :data:`~enginehealth.COMPONENTS` order.
    baseline_of : dict[str, str]
        Record -> the name of its baseline record.
    components_of : dict[str, tuple[str, ...]]
        Record -> the components it has (the judged ones).
    traces : dict[str, DataFrame]
        Per record and per baseline: ``t_s`` [s], ``crank_deg`` [deg] and for every
        component ``<c>_running_rms_mm_s`` [mm/s] (ISO band, window
        :data:`TRACE_WINDOW_DEG`), ``<c>_impact`` (1..5), ``<c>_risk_score`` (1..25),
        ``<c>_risk_level`` (1..5); NaN for a component the record does not have.
    knowledge : Knowledge
        FMEA knowledge used.
    thresholds : AnomalyThresholds
        Anomaly thresholds used.
    settings : InferenceSettings
        Zone table and likelihoods used.
    phase : dict[str, PhaseInfo]
        Record -> how its crank angle is known.
    gain : dict[str, tuple[float, bool, str]]
        Measured record -> :func:`~enginehealth.inference.diagnosis.evidence.uniform_gain` of its
        channels that passed their checks against the baseline (phase established only).
    aligned : dict[str, VibrationRecord]
        Record -> the record as judged (a measured one trimmed to start at firing TDC).
    """

    judgements: tuple[Judgement, ...]
    baseline_of: dict[str, str]
    components_of: dict[str, tuple[str, ...]]
    traces: dict[str, pd.DataFrame]
    knowledge: Knowledge
    thresholds: AnomalyThresholds
    settings: InferenceSettings = field(repr=False)
    phase: dict[str, PhaseInfo] = field(default_factory=dict)
    gain: dict[str, tuple[float, bool, str]] = field(default_factory=dict)
    aligned: dict[str, VibrationRecord] = field(default_factory=dict, repr=False)

    @property
    def records(self) -> list[str]:
        """Judged records, in the order given."""
        return list(self.components_of)

    def of(self, record: str) -> dict[str, Judgement]:
        """Component -> judgement for one record."""
        return {j.component: j for j in self.judgements if j.record == record}


def level_traces(record: VibrationRecord, settings: InferenceSettings,
                 band: Mapping[str, np.ndarray] | None = None) -> pd.DataFrame:
    """Running RMS, impact and risk of every component over the record (see
    :attr:`Diagnosis.traces`); ``band`` is
    :func:`~enginehealth.signals.metrics.band_limited` of the record if known."""
    from enginehealth.inference.risk.impact import impact
    from enginehealth.inference.risk.matrix import risk
    from enginehealth.signals.metrics import running_rms

    band = band if band is not None else band_limited(record)
    n = record.n_samples
    step = max(1, -(-n // MAX_TRACE_POINTS))
    keep = slice(0, n, step)
    window_s = TRACE_WINDOW_DEG / (DEG_PER_S_PER_RPM * record.rpm)
    present = record.components
    rms = np.stack([
        np.asarray(running_rms(band[c], record.fs_hz, window_s, periodic=record.periodic,
                               step=step), dtype=float)
        for c in present])
    imp = np.asarray(impact(rms, zones=settings.zone_table), dtype=float)
    like = np.broadcast_to(np.array([[likelihood_of(c, settings)] for c in present]),
                           imp.shape)
    score_a, level_a = risk(imp, like)
    score, level = np.asarray(score_a, dtype=float), np.asarray(level_a, dtype=int)
    cols: dict[str, Any] = {"t_s": record.t_s[keep], "crank_deg": record.crank_deg[keep]}
    n_keep = len(cols["t_s"])
    for c in COMPONENTS:
        if c in present:
            k = present.index(c)
            cols[f"{c}_running_rms_mm_s"] = rms[k]
            cols[f"{c}_impact"] = imp[k]
            cols[f"{c}_risk_score"] = score[k]
            cols[f"{c}_risk_level"] = level[k]
        else:
            for q in ("running_rms_mm_s", "impact", "risk_score", "risk_level"):
                cols[f"{c}_{q}"] = np.full(n_keep, np.nan)
    return pd.DataFrame(cols)


def likelihood_of(component: str, settings: InferenceSettings) -> float:
    """The failure likelihood (1..5) the settings give ``component``."""
    return float(likelihood_for(component, dict(settings.likelihood)))


def _fired(frame: pd.DataFrame) -> list[tuple[str, float]]:
    """Rules with strength > 0 from a one-row rule-strength table, in column order."""
    row = frame.iloc[0]
    return [(str(name), float(v)) for name, v in row.items() if float(v) > 0.0]


def _phase_withheld(component: str, anomaly: Anomaly, level: int) -> tuple[str, str]:
    from enginehealth.inference.risk.matrix import RISK_LEVELS

    part = component.replace("_", " ")
    return ("not matched: crank phase unknown",
            f"{RISK_LEVELS[level].action} Inspect the {part}: its vibration departs from the "
            f"healthy baseline ({anomaly.kind}); the crank phase of this record is not known "
            "well enough to tell the failure mode: record with a once-per-cycle TDC pulse.")


#: The failure-mode state of a component whose record does not show its told speed.
SPEED_WITHHELD = "not judged: speed not confirmed"


def _speed_withheld(component: str, level: int) -> tuple[str, str]:
    from enginehealth.inference.risk.matrix import RISK_LEVELS

    return (SPEED_WITHHELD,
            f"{RISK_LEVELS[level].action} The {component.replace('_', ' ')} is not judged "
            "against its baseline: the record does not show the engine speed it was given; "
            "give the speed the engine ran at (--rpm), or record with a once-per-cycle TDC "
            "pulse.")


def _sensor_fault(record: VibrationRecord, component: str, f: Features, fb: Features,
                  ev: MeasuredEvidence | None, extra: dict[str, Any]) -> Judgement:
    """The judgement of a channel that failed its sensor checks: none."""
    reason = ev.sensor[component] if ev is not None else "sensor fault"
    part = component.replace("_", " ")
    an = Anomaly(component=component, flag=False, kind="none", deviation_ratio=math.nan,
                 vrms_mm_s=f.vrms_mm_s, baseline_vrms_mm_s=fb.vrms_mm_s,
                 sector_ratios=tuple(math.nan for _ in f.sector_rms_mm_s), sectors=(),
                 kurtosis_change=math.nan, crest_ratio=math.nan, centroid_ratio=math.nan,
                 amplitude=False, spread=False,
                 explanation=f"{component}: not judged — sensor check failed: {reason}.")
    return Judgement(
        record=record.name, component=component, rpm=float(record.rpm),
        vrms_mm_s=f.vrms_mm_s, zone="not judged", impact=math.nan, likelihood=math.nan,
        risk_score=math.nan, risk_level=0, risk_label="not judged",
        baseline_vrms_mm_s=fb.vrms_mm_s, anomaly=an, transmitted_from=None, match=None,
        failure_mode="sensor fault",
        action=(f"Check the {part} sensor and its cable, mounting and channel settings "
                f"({reason}); the {part} is not judged until its sensor reads again."),
        sector_vrms_mm_s=tuple(float(v) for v in f.sector_rms_mm_s), **extra)


def judge_record(record: VibrationRecord, features: Mapping[str, Features],
                 base_features: Mapping[str, Features], ev: MeasuredEvidence | None,
                 phase: PhaseInfo, attribution: Attribution, knowledge: Knowledge,
                 settings: InferenceSettings, fuzzy_impact: FuzzyImpact,
                 fuzzy_risk: FuzzyRisk) -> list[Judgement]:
    """The judgement of every component of one record, in its components' order: zone,
    impact, likelihood, risk, the failure mode and the action from its attributed anomaly
    (``attribution``), or none for a channel that failed its sensor checks. ``ev`` is a
    measured record's evidence (None for a simulation); ``fuzzy_impact`` and
    ``fuzzy_risk`` the systems :func:`impact` and :func:`risk` use (for the fired
    rules)."""
    from enginehealth.inference.risk.impact import impact
    from enginehealth.inference.risk.matrix import RISK_LEVELS, risk
    from enginehealth.inference.risk.zones import zone_of

    r = record
    found, sources = attribution.anomalies, attribution.sources
    fit, why = attribution.fit, attribution.why
    out: list[Judgement] = []
    for c in r.components:
        f, fb = features[c], base_features[c]
        vrms = f.vrms_mm_s
        extra: dict[str, Any] = {}
        if ev is not None:
            extra = {"sensor_check": ev.sensor[c], "statistic": ev.statistic(c),
                     "sync_vrms_mm_s": ev.sync[c].sync_rms if c in ev.sync else math.nan,
                     "background_vrms_mm_s": (ev.sync[c].background_rms
                                              if c in ev.sync else math.nan)}
        if c not in found:  # a sensor fault: not judged
            j = _sensor_fault(r, c, f, fb, ev, extra)
            note = low_as_predicted(c, f.vrms_mm_s / fb.vrms_mm_s if fb.vrms_mm_s > 0
                                    else math.nan, ev is not None
                                    and c in ev.low_level_only, fit, why)
            if note:
                j = replace(j, action=j.action + note, anomaly=replace(
                    j.anomaly, explanation=j.anomaly.explanation + note))
            out.append(j)
            continue
        like = likelihood_of(c, settings)
        imp = float(np.asarray(impact(np.array([vrms]), zones=settings.zone_table))[0])
        score_a, level_a = risk(np.array([imp]), np.array([like]))
        score, level = float(np.asarray(score_a)[0]), int(np.asarray(level_a)[0])
        an, source = found[c], sources[c]
        match = knowledge.match(c, an.kind, an.sectors) if an.flag and not source else None
        mode, action = action_for(c, an, source, match, level)
        if an.flag and not source and not phase.reliable:
            match = None
            mode, action = _phase_withheld(c, an, level)
        if phase == SPEED_NOT_CONFIRMED:
            mode, action = _speed_withheld(c, level)
        fired = [("impact", name, s)
                 for name, s in _fired(fuzzy_impact.rule_strengths(np.array([vrms])))]
        fired += [("risk", name, s) for name, s in
                  _fired(fuzzy_risk.rule_strengths(np.array([imp]), np.array([like])))]
        out.append(Judgement(
            record=r.name, component=c, rpm=float(r.rpm), vrms_mm_s=vrms,
            zone=zone_of(vrms, settings.zone_table), impact=imp, likelihood=like,
            risk_score=score, risk_level=level, risk_label=RISK_LEVELS[level].label,
            baseline_vrms_mm_s=fb.vrms_mm_s, anomaly=an, transmitted_from=source,
            match=match, failure_mode=mode, action=action,
            sector_vrms_mm_s=tuple(float(v) for v in f.sector_rms_mm_s),
            fired_rules=tuple(fired), **extra))
    return out


__all__ = [
    "MAX_TRACE_POINTS",
    "SPEED_WITHHELD",
    "TRACE_WINDOW_DEG",
    "Diagnosis",
    "Judgement",
    "judge_record",
    "level_traces",
    "likelihood_of",
]
