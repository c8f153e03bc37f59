"""Diagnosis: from vibration records to one frozen judgement per (record, component).

For each component a record has: the ISO-band velocity RMS, its zone, the fuzzy impact,
the component's failure likelihood, the fuzzy risk score and level, the comparison with
the healthy baseline at the same speed (:mod:`enginehealth.inference.diagnosis.anomaly`), the source
attribution (a rise that follows another component's through the couplings), the
failure mode whose signature fits (:mod:`enginehealth.inference.risk.knowledge`) and the
action. :func:`diagnose` is the one place this judgement is made; ``report``, ``assess``
and ``sweep`` all call it, and the reports only format what it returns.

Action
------
Without an anomaly the action is the risk level's generic action
(:data:`~enginehealth.inference.risk.matrix.RISK_LEVELS`); with one it is the failure mode's
action at that risk level, which is how a Level 1 piston anomaly inside the ISO zones
still asks for the piston installation to be inspected. A rise transmitted from another
component gets no separate action; an anomaly no mode of a fitting kind explains asks
for an inspection of the component ("unclassified").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd

from enginehealth import COMPONENTS
from enginehealth.cycle import DEG_PER_S_PER_RPM
from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.anomaly import (
    DEFAULT_THRESHOLDS,
    UNFLAGGED_SOURCE_CHANGE,
    Anomaly,
    AnomalyThresholds,
    Features,
    attribute_sources,
    compare_features,
    signal_features,
)
from enginehealth.inference.diagnosis.evidence import (
    KNOWN_PHASE,
    SECTOR_MIN_SNR,
    SECTOR_NOISE_ALPHA,
    SPEED_NOT_CONFIRMED,
    PhaseInfo,
    ShapeTest,
    align_phase,
    background_excess,
    is_measured,
    level_verdicts,
    sector_heard,
    sensor_verdict,
    shape_tests,
    trimmed,
    uniform_gain,
)
from enginehealth.inference.diagnosis.signatures import (
    MODEL_SD,
    SIGNATURE_ATTRIBUTION,
    Explanation,
    Signature,
    SignatureLibrary,
    explain,
)
from enginehealth.inference.diagnosis.statistics import SILENT_MM_S, LevelVerdict
from enginehealth.inference.diagnosis.synchronous import SynchronousAverage, synchronous_average
from enginehealth.inference.risk.knowledge import Knowledge, Match, load_knowledge
from enginehealth.inference.risk.likelihood_scale import likelihood_for
from enginehealth.inference.settings import InferenceSettings
from enginehealth.signals.metrics import band_limited
from enginehealth.signals.record import VibrationRecord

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


def _check_inputs(records: Sequence[VibrationRecord],
                  baselines: Mapping[str, VibrationRecord]) -> None:
    if not records:
        raise InputError("diagnose: no results to judge")
    names = [r.name for r in records]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise InputError(f"diagnose: record(s) given more than once: {', '.join(dupes)}")
    for r in records:
        if r.name not in baselines:
            raise InputError(f"diagnose: no healthy baseline for {r.name!r}; pass "
                             f"baselines[{r.name!r}] (a healthy scenario is its own)")
        b = baselines[r.name]
        if not np.isclose(b.rpm, r.rpm, rtol=1e-9, atol=0.0):
            raise InputError(f"scenario {r.name!r} at {r.rpm:g} rpm: its baseline "
                             f"{b.name!r} runs at {b.rpm:g} rpm; a baseline must run at "
                             f"the same speed")
        if not np.isclose(b.fs_hz, r.fs_hz, rtol=1e-9, atol=0.0):
            raise InputError(f"scenario {r.name!r}: sample rate {r.fs_hz:g} Hz differs from "
                             f"its baseline's {b.fs_hz:g} Hz")
        if not r.components:
            raise InputError(f"{r.name!r}: no component to judge")
        missing = [c for c in r.components if c not in b.velocity_mm_s]
        if missing:
            raise InputError(f"scenario {b.name!r}: no velocity for {', '.join(missing)}, "
                             f"which {r.name!r} has")
    # bands and features are kept by baseline name: two baselines of one name must be one
    # signal (else a record is judged on another record's grid: every part anomalous)
    seen: dict[str, VibrationRecord] = {}
    for b in baselines.values():
        first = seen.setdefault(b.name, b)
        if first is not b and (first.fs_hz, first.rpm, first.samples_per_cycle,
                               first.n_samples, sorted(first.velocity_mm_s)) != (
                b.fs_hz, b.rpm, b.samples_per_cycle, b.n_samples, sorted(b.velocity_mm_s)):
            raise InputError(f"diagnose: two different baselines are both named {b.name!r} "
                             f"({first.samples_per_cycle} and {b.samples_per_cycle} samples "
                             f"per cycle, {first.n_samples} and {b.n_samples} samples); give "
                             "each its own name")


def _features(record: VibrationRecord, band: Mapping[str, np.ndarray]) -> dict[str, Features]:
    return {c: signal_features(record.velocity_mm_s[c], record.fs_hz, record.rpm,
                               record.crank_deg, band_limited=band[c])
            for c in record.components}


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


def action_for(component: str, anomaly: Anomaly, source: str | None, match: Match | None,
               level: int) -> tuple[str, str]:
    """The failure-mode name and the action for a judged component (module docstring)."""
    from enginehealth.inference.risk.matrix import RISK_LEVELS

    generic = RISK_LEVELS[level].action
    if not anomaly.flag:
        return "none", generic
    if source is not None:
        src = source.replace("_", " ")
        return (f"transmitted from {source}",
                f"No separate action: this rise follows the {src} finding through the "
                f"engine's couplings; recheck after the {src} is corrected.")
    if match is None:
        return ("unclassified",
                f"{generic} Inspect the {component.replace('_', ' ')}: its vibration departs "
                f"from the healthy baseline ({anomaly.kind}).")
    return match.mode.name, match.mode.action(level)


@dataclass(frozen=True)
class _MeasuredEvidence:
    """What a measured record's judgement rests on besides its features."""

    sensor: dict[str, str]
    low_level_only: frozenset[str]
    band: dict[str, np.ndarray]
    sync: dict[str, SynchronousAverage]
    base_sync: dict[str, SynchronousAverage]
    verdicts: dict[str, LevelVerdict]
    sync_features: dict[str, Features]
    base_sync_features: dict[str, Features]
    shape: dict[str, ShapeTest]

    def statistic(self, component: str) -> str:
        v = self.verdicts.get(component)
        return v.explanation if v is not None else ""


#: Cycles of a synchronous average the shape features are computed on. Every feature
#: of an exactly periodic signal is the same for any count >= 2 (to rounding): RMS,
#: sector RMS and peaks, kurtosis and crest factor are means and maxima over identical
#: cycles; the centroid's spectrum has the same lines at the same frequencies, each
#: scaled alike; the dominant order's periodic Hann window spreads a line over +-1 bin
#: only, and lines of >= 2 cycles lie >= 2 bins apart, so each line bin reads its own
#: amplitude (one cycle would mix neighbouring harmonics). Test:
#: tests/test_assess_speed.py.
SYNC_FEATURE_CYCLES = 2


def _tiled(avg: np.ndarray, n: int) -> np.ndarray:
    return np.tile(avg, n)


def _measured_evidence(record: VibrationRecord, baseline: VibrationRecord,
                       base_band: Mapping[str, np.ndarray], base_features: dict[str, Features]
                       ) -> tuple[VibrationRecord, PhaseInfo, _MeasuredEvidence]:
    """Sensor checks, crank phase, synchronous part and level statistics of a measured
    record (:mod:`enginehealth.inference.diagnosis.evidence`)."""
    band = band_limited(record)
    checked = {c: sensor_verdict(record, c, band[c], base_features[c].vrms_mm_s)
               for c in record.components}
    sensor = {c: v.text for c, v in checked.items()}
    ok = [c for c in record.components if sensor[c] == "ok"]
    start, phase = align_phase(record, baseline, band, base_band, ok)
    if is_measured(baseline) and phase.reliable:
        base_phase = baseline.provenance.get("phase_source", "assumed")
        if base_phase != "tdc_pulse":
            phase = replace(phase, reliable=False, explanation=(
                f"{phase.explanation}; aligned with the baseline record, whose own crank "
                f"phase is {base_phase.replace('_', ' ')}: absolute crank angles unknown, "
                "failure-mode matches withheld"))
    record = trimmed(record, start)
    band = band_limited(record) if start else band
    s = record.samples_per_cycle
    sync = {c: synchronous_average(band[c], s, f"{record.name}: {c}") for c in ok}
    base_sync = {c: synchronous_average(base_band[c], s, f"{baseline.name}: {c}") for c in ok}
    known = baseline.provenance.get("sync_levels") or {}
    for c in ok:
        if is_measured(baseline) and c not in known and not base_sync[c].sync_rms > SILENT_MM_S:
            raise InputError(
                f"{baseline.provenance.get('path') or baseline.name}: the baseline's {c} "
                f"shows no engine-synchronous vibration on the cycles of {record.name} "
                f"({record.rpm:g} rpm) although it reads {base_features[c].vrms_mm_s:.3g} "
                "mm/s over the whole band: not a silent sensor, the record and its baseline "
                "have no common speed; compare records taken at the same speed")
    verdicts = level_verdicts(sync, base_sync,
                              baseline.provenance.get("source") == "simulation",
                              baseline.provenance.get("sync_levels"))
    n = record.n_samples // s

    def features_of(avg: SynchronousAverage, rec: VibrationRecord) -> Features:
        # the features of a periodic signal are those of any whole number >= 2 of its
        # cycles (issue 14: not the record's thousands; see SYNC_FEATURE_CYCLES)
        x = _tiled(avg.average, min(n, SYNC_FEATURE_CYCLES))
        return signal_features(x, rec.fs_hz, rec.rpm, rec.crank_deg[:x.size], band_limited=x)

    shape = {c: shape_tests(band[c], base_band[c], s, record.fs_hz, record.rpm, len(ok))
             for c in ok}
    return record, phase, _MeasuredEvidence(
        sensor=sensor, low_level_only=frozenset(c for c, v in checked.items()
                                                if v.low_level_only),
        band=band, sync=sync, base_sync=base_sync, verdicts=verdicts,
        sync_features={c: features_of(sync[c], record) for c in ok},
        base_sync_features={c: features_of(base_sync[c], record) for c in ok},
        shape=shape)


def _measured_anomaly(component: str, whole_band: Anomaly, ev: _MeasuredEvidence,
                      phase: PhaseInfo, local_excess: str | None = None) -> Anomaly:
    """A measured component's anomaly: the level from the statistics of its synchronous
    part or from its own non-synchronous rise (``local_excess``), the shape (kurtosis,
    crest factor, centroid) from the synchronous part; the ratio reported stays the
    whole band's."""
    v = ev.verdicts[component]
    shape = compare_features(component, ev.sync_features[component],
                             ev.base_sync_features[component])
    overall_up = bool(v.overall.flag and v.overall.direction == "increase")
    heard = sector_heard(ev.sync[component])
    unheard = [t.label for k, t in enumerate(v.sector_tests)
               if t.flag and t.direction == "increase" and not heard[k]]
    if phase.reliable:
        # a sector rise counts only where the synchronous level is above the average's
        # own noise (evidence.SECTOR_MIN_SNR)
        level_sectors = [k for k, t in enumerate(v.sector_tests)
                         if t.flag and t.direction == "increase" and heard[k]]
        amplitude = overall_up or bool(level_sectors)
    else:  # sector verdicts withheld: the overall level alone
        amplitude = bool(v.overall.flag and v.overall.direction == "increase")
        level_sectors = []
    amplitude = amplitude or local_excess is not None
    spread = ev.shape[component].spread
    kind = {(False, False): "none", (True, False): "amplitude",
            (False, True): "spread", (True, True): "both"}[(amplitude, spread)]
    sectors = set(level_sectors)
    if spread and phase.reliable:
        sectors.update(shape.sectors)
    sync = ev.sync[component]
    sync_rose = (overall_up or bool(level_sectors)) if phase.reliable else overall_up
    level_text = ("the engine-synchronous vibration level rose" if sync_rose or not
                  local_excess else "its own vibration off the engine orders rose")
    head = ("no significant change from the healthy baseline" if kind == "none" else
            {"amplitude": f"anomaly — {level_text}",
             "spread": "anomaly — the vibration spread across frequency (spikes)",
             "both": "anomaly — the level rose and spread across frequency"}[kind])
    explanation = (
        f"{component}: {head}. Whole-band RMS {whole_band.vrms_mm_s:.3f} mm/s "
        f"({whole_band.deviation_ratio:.2f} x the baseline's); synchronous part "
        f"{sync.sync_rms:.3f} mm/s, non-synchronous background {sync.background_rms:.3f} "
        f"mm/s over {sync.n_cycles} cycles. Level test: {v.explanation}. Shape test, "
        f"{ev.shape[component].explanation}."
        + (f" Off the engine orders: {local_excess}." if local_excess else "")
        + (f" Not counted: {', '.join(unheard)} rose within the noise left in its cycle "
           f"average ({SECTOR_MIN_SNR:g} noise errors, or the level such noise reaches once "
           f"in {1 / SECTOR_NOISE_ALPHA:,.0f} averages: leftover noise, not the engine)."
           if unheard else "")
        + ("" if phase.reliable else f" Crank phase: {phase.explanation}."))
    return replace(whole_band, flag=kind != "none", kind=kind,
                   sector_ratios=tuple(float(t.ratio) for t in v.sector_tests),
                   sectors=tuple(sorted(sectors)), kurtosis_change=shape.kurtosis_change,
                   crest_ratio=shape.crest_ratio, centroid_ratio=shape.centroid_ratio,
                   amplitude=amplitude, spread=spread, explanation=explanation)


def _sync_changes(found: Mapping[str, Anomaly], ev: _MeasuredEvidence,
                  local: Mapping[str, str]) -> dict[str, float]:
    """The level ratio source attribution compares for a measured record: the
    synchronous level's (what the engine makes; sensor noise and ship background add to
    every channel's whole-band ratio by their own share), except for a part flagged by
    its own rise off the engine orders (``local``), whose change is in its whole band."""
    out = {}
    for c, an in found.items():
        sync = ev.verdicts[c].overall.ratio if c in ev.verdicts else math.nan
        if not math.isfinite(sync):
            out[c] = an.deviation_ratio
        else:
            out[c] = max(sync, an.deviation_ratio) if c in local else sync
    return out


#: A flagged part whose level rose this many standard errors (its own and the model's
#: discrepancy, signatures.MODEL_SD) above what the fitted fault type predicts for it is a
#: second source, not fed by the first.
SECOND_SOURCE_SIGMA = 3.0


def _by_signature(found: dict[str, Anomaly], sources: dict[str, str | None],
                  ev: _MeasuredEvidence, signatures: Sequence[Signature]
                  ) -> tuple[dict[str, str | None], dict[str, Anomaly], Signature | None,
                             Explanation | None]:
    """Sources by the model's fault signatures (:mod:`enginehealth.inference.diagnosis.signatures`)
    where one fault type fits the record's level changes clearly; else ``sources`` as
    given, with the reason in each flagged anomaly's ``attribution``. Also the fitted
    signature and the fit (None without a decisive fit)."""
    judged = [c for c in found if c in ev.verdicts]
    u = {c: ev.verdicts[c].overall.log_ratio for c in judged}
    se = {c: ev.verdicts[c].overall.se_log for c in judged}
    why = explain(u, se, signatures)
    src = why.component
    if src is None or src not in found:
        text = f"Source by the largest change: {why.text}."
        return sources, {c: replace(a, attribution=text) if a.flag else a
                         for c, a in found.items()}, None, None
    sig = next(s for s in signatures if s.fault.name == why.fault)
    out: dict[str, str | None] = {c: None for c in found}
    for c, a in found.items():
        if not a.flag or c == src:
            continue
        # what the fit explains: its fault at its size, on top of the common gain
        predicted = why.gain_log + sig.predict_one(why.severity, c) if c in u else 0.0
        sd = math.hypot(se.get(c, 0.0), MODEL_SD)
        own = c in u and (u[c] - predicted) / sd > SECOND_SOURCE_SIGMA
        out[c] = None if own else src
    text = f"{SIGNATURE_ATTRIBUTION}: {why.text}."
    return out, {c: replace(a, attribution=text) if a.flag or c == src else a
                 for c, a in found.items()}, sig, why


#: A channel refused as implausibly low reads what the fitted fault type predicts for it
#: when the two agree within this factor: said beside the sensor verdict.
PREDICTED_LOW_FACTOR = 2.0


def _low_as_predicted(component: str, ratio: float, low_level_only: bool,
                      fit: Signature | None, why: Explanation | None) -> str:
    """A sentence for a channel refused only as implausibly low (``low_level_only``)
    whose level is what the record's fitted fault type predicts for it (a fatigued valve
    spring quietens the timing gear to 0.02x at 1600 rpm), else ''."""
    if fit is None or why is None or not low_level_only or component not in fit.log_ratios:
        return ""
    severity = why.severity
    predicted = math.exp(why.gain_log + fit.predict_one(severity, component))
    if not (math.isfinite(ratio) and ratio > 0.0
            and abs(math.log(ratio / predicted)) <= math.log(PREDICTED_LOW_FACTOR)):
        return ""
    return (f" Its level ({ratio:.3g}x the baseline's) is also what the model's "
            f"{fit.fault.name} at {severity:.2f} of the preset predicts for it "
            f"({predicted:.3g}x), the fault that fits the other parts: if the sensor is "
            f"sound, the {fit.fault.component.replace('_', ' ')} is the part to inspect.")


def _promote_sources(found: dict[str, Anomaly], sources: Mapping[str, str | None],
                     changes: Mapping[str, float] | None) -> dict[str, Anomaly]:
    """Flag a component that is the source of a flagged neighbour's rise without a flag
    of its own (:data:`~enginehealth.inference.diagnosis.anomaly.UNFLAGGED_SOURCE_CHANGE`): an
    amplitude anomaly at the crank angles where the rise it passes on shows."""
    out = dict(found)
    for d in sorted({s for s in sources.values() if s is not None and not found[s].flag}):
        fed = sorted(c for c, s in sources.items() if s == d)
        ratio = (changes or {}).get(d, found[d].deviation_ratio)
        sectors = tuple(sorted({k for c in fed for k in found[c].sectors}))
        names = " and the ".join(c.replace("_", " ") for c in fed)
        if found[d].attribution:  # named by the model's fault signatures
            head = (f"{d}: anomaly — the source of the {names}'s flagged change: its own "
                    f"level is {ratio:.2f} x the baseline's, within the level test's "
                    "margin alone, and the pattern over the parts is this part's fault "
                    "(see the attribution). ")
        else:
            head = (f"{d}: anomaly — the source of the {names}'s flagged rise: its level "
                    f"rose {100 * (ratio - 1):.0f} % ({ratio:.2f} x the baseline's), the "
                    "largest change in this record, though within the level test's margin "
                    "on its own (a part passes on less than it makes). ")
        rest = found[d].explanation.split(". ", 1)[-1]
        out[d] = replace(found[d], flag=True, kind="amplitude", amplitude=True,
                         sectors=sectors, explanation=head + rest)
    return out


def _phase_withheld(component: str, anomaly: Anomaly, level: int) -> tuple[str, str]:
    from enginehealth.inference.risk.matrix import RISK_LEVELS

    part = component.replace("_", " ")
    return ("not matched: crank phase unknown",
            f"{RISK_LEVELS[level].action} Inspect the {part}: its vibration departs from the "
            f"healthy baseline ({anomaly.kind}); the crank phase of this record is not known "
            "well enough to tell the failure mode: record with a once-per-cycle TDC pulse.")


#: The failure-mode state of a component whose record does not show its told speed.
SPEED_WITHHELD = "not judged: speed not confirmed"


def _speed_withheld_anomaly(anomaly: Anomaly) -> Anomaly:
    """An anomaly verdict withheld because the record's speed is not confirmed: no flag,
    the measured levels kept, the explanation saying why."""
    return replace(anomaly, flag=False, kind="none", sectors=(), amplitude=False,
                   spread=False, explanation=(
                       f"{anomaly.component}: not judged against the baseline — the record "
                       "does not show the speed it was given, so its cycles, crank angles "
                       "and baseline are in doubt (whole-band RMS "
                       f"{anomaly.vrms_mm_s:.3f} mm/s, {anomaly.deviation_ratio:.2f} x the "
                       "baseline's at the speed given)."))


def _speed_withheld(component: str, level: int) -> tuple[str, str]:
    from enginehealth.inference.risk.matrix import RISK_LEVELS

    return (SPEED_WITHHELD,
            f"{RISK_LEVELS[level].action} The {component.replace('_', ' ')} is not judged "
            "against its baseline: the record does not show the engine speed it was given; "
            "give the speed the engine ran at (--rpm), or record with a once-per-cycle TDC "
            "pulse.")


def _sensor_fault(record: VibrationRecord, component: str, f: Features, fb: Features,
                  ev: _MeasuredEvidence | None, extra: dict[str, Any]) -> Judgement:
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


def diagnose(records: Sequence[VibrationRecord], baselines: Mapping[str, VibrationRecord],
             settings: InferenceSettings, knowledge: Knowledge | None = None,
             thresholds: AnomalyThresholds = DEFAULT_THRESHOLDS,
             signatures: SignatureLibrary | None = None) -> Diagnosis:
    """Judge every component of every record against its healthy baseline.

    Parameters
    ----------
    records : sequence of VibrationRecord
        The records to judge, in report order; names must be unique.
    baselines : mapping of str to VibrationRecord
        For each record's name, the healthy record at the same speed and sample rate (a
        healthy scenario maps to itself); it must have every component the record has.
    settings : InferenceSettings
        Zone table (``.zone_table``) and component likelihoods (``.likelihood``).
    knowledge : Knowledge, optional
        FMEA knowledge; the packaged file by default.
    thresholds : AnomalyThresholds
        Anomaly thresholds (see :mod:`enginehealth.inference.diagnosis.anomaly`).
    signatures : SignatureLibrary, optional
        The model's fault signatures: with them, the source of a measured record's
        anomalies is the part of the fault type that fits its level changes where one
        fits clearly (:mod:`enginehealth.inference.diagnosis.signatures`); without, and where none
        fits, the largest change is the source.

    Returns
    -------
    Diagnosis

    Raises
    ------
    InputError
        No records, duplicate names, a missing baseline, a baseline at another speed or
        sample rate, or one without a component the record has.
    """
    from enginehealth.inference.risk.impact import impact, impact_system
    from enginehealth.inference.risk.matrix import RISK_LEVELS, risk, risk_system
    from enginehealth.inference.risk.zones import zone_of

    _check_inputs(records, baselines)
    knowledge = knowledge if knowledge is not None else load_knowledge()
    fuzzy_impact = impact_system(settings.zone_table)  # the systems impact() and risk() use
    fuzzy_risk = risk_system()

    features: dict[str, dict[str, Features]] = {}
    bands: dict[str, dict[str, np.ndarray]] = {}

    def featured(rec: VibrationRecord, band: dict[str, np.ndarray] | None = None) -> None:
        if rec.name not in features:
            bands[rec.name] = band if band is not None else band_limited(rec)
            features[rec.name] = _features(rec, bands[rec.name])

    for base in {b.name: b for b in baselines.values()}.values():
        featured(base)
    judged: list[VibrationRecord] = []
    phase: dict[str, PhaseInfo] = {}
    measured: dict[str, _MeasuredEvidence] = {}
    for r in records:
        base = baselines[r.name]
        if is_measured(r):
            r, phase[r.name], measured[r.name] = _measured_evidence(
                r, base, bands[base.name], features[base.name])
        else:
            phase[r.name] = KNOWN_PHASE
        judged.append(r)
        featured(r, measured[r.name].band if r.name in measured else None)

    judgements: list[Judgement] = []
    for r in judged:
        base = baselines[r.name]
        ev = measured.get(r.name)
        ok = [c for c in r.components if ev is None or ev.sensor[c] == "ok"]
        found = {c: compare_features(c, features[r.name][c], features[base.name][c],
                                     thresholds) for c in ok}
        if ev is not None:
            local = background_excess(
                {c: ev.sync[c] for c in ok}, {c: features[base.name][c].vrms_mm_s for c in ok},
                {c: features[r.name][c].vrms_mm_s for c in ok}, r.fs_hz, r.rpm) \
                if phase[r.name].reliable else {}
            found = {c: _measured_anomaly(c, found[c], ev, phase[r.name], local.get(c))
                     for c in ok}
            if phase[r.name] == SPEED_NOT_CONFIRMED:
                found = {c: _speed_withheld_anomaly(a) for c, a in found.items()}
        else:
            local = {}
        changes = _sync_changes(found, ev, local) if ev is not None else None
        sources = attribute_sources(found, changes=changes,
                                    unflagged_min_change=UNFLAGGED_SOURCE_CHANGE)
        fit, why = None, None
        if ev is not None and signatures is not None and any(a.flag for a in found.values()):
            sources, found, fit, why = _by_signature(found, sources, ev,
                                                     signatures.at(r.rpm))
        found = _promote_sources(found, sources, changes)
        for c in r.components:
            f, fb = features[r.name][c], features[base.name][c]
            vrms = f.vrms_mm_s
            extra: dict[str, Any] = {}
            if ev is not None:
                extra = {"sensor_check": ev.sensor[c], "statistic": ev.statistic(c),
                         "sync_vrms_mm_s": ev.sync[c].sync_rms if c in ev.sync else math.nan,
                         "background_vrms_mm_s": (ev.sync[c].background_rms
                                                  if c in ev.sync else math.nan)}
            if c not in found:  # a sensor fault: not judged
                j = _sensor_fault(r, c, f, fb, ev, extra)
                note = _low_as_predicted(c, f.vrms_mm_s / fb.vrms_mm_s if fb.vrms_mm_s > 0
                                         else math.nan, ev is not None
                                         and c in ev.low_level_only, fit, why)
                if note:
                    j = replace(j, action=j.action + note, anomaly=replace(
                        j.anomaly, explanation=j.anomaly.explanation + note))
                judgements.append(j)
                continue
            like = likelihood_of(c, settings)
            imp = float(np.asarray(impact(np.array([vrms]), zones=settings.zone_table))[0])
            score_a, level_a = risk(np.array([imp]), np.array([like]))
            score, level = float(np.asarray(score_a)[0]), int(np.asarray(level_a)[0])
            an, source = found[c], sources[c]
            match = knowledge.match(c, an.kind, an.sectors) if an.flag and not source else None
            mode, action = action_for(c, an, source, match, level)
            if an.flag and not source and not phase[r.name].reliable:
                match = None
                mode, action = _phase_withheld(c, an, level)
            if phase[r.name] == SPEED_NOT_CONFIRMED:
                mode, action = _speed_withheld(c, level)
            fired = [("impact", name, s)
                     for name, s in _fired(fuzzy_impact.rule_strengths(np.array([vrms])))]
            fired += [("risk", name, s) for name, s in
                      _fired(fuzzy_risk.rule_strengths(np.array([imp]), np.array([like])))]
            judgements.append(Judgement(
                record=r.name, component=c, rpm=float(r.rpm), vrms_mm_s=vrms,
                zone=zone_of(vrms, settings.zone_table), impact=imp, likelihood=like,
                risk_score=score, risk_level=level, risk_label=RISK_LEVELS[level].label,
                baseline_vrms_mm_s=fb.vrms_mm_s, anomaly=an, transmitted_from=source,
                match=match, failure_mode=mode, action=action,
                sector_vrms_mm_s=tuple(float(v) for v in f.sector_rms_mm_s),
                fired_rules=tuple(fired), **extra))

    every = list(judged) + [baselines[r.name] for r in records]
    traces = {rec.name: level_traces(rec, settings, bands[rec.name])
              for rec in {rec.name: rec for rec in every}.values()}
    return Diagnosis(
        judgements=tuple(judgements),
        baseline_of={r.name: baselines[r.name].name for r in records},
        components_of={r.name: r.components for r in records},
        traces=traces, knowledge=knowledge, thresholds=thresholds, settings=settings,
        phase=phase, aligned={r.name: r for r in judged},
        gain={name: uniform_gain(ev.sync, ev.base_sync) for name, ev in measured.items()
              if phase[name].reliable})


__all__ = [
    "MAX_TRACE_POINTS",
    "SPEED_WITHHELD",
    "TRACE_WINDOW_DEG",
    "Diagnosis",
    "Judgement",
    "action_for",
    "diagnose",
    "level_traces",
    "likelihood_of",
]
