"""The diagnosis of a set of records: the stages of this package, composed.

:func:`diagnose` runs, for each record against its healthy baseline, in this order: the
features of both (:mod:`~enginehealth.inference.diagnosis.features`); for a measured record
its evidence (:func:`~enginehealth.inference.diagnosis.evidence.measured_evidence`: sensor
checks, crank phase, synchronous average and background, level statistics); the change
against the baseline (:mod:`~enginehealth.inference.diagnosis.anomaly`:
``compare_features``, for a measured record ``measured_anomalies``); the source
attribution (:mod:`~enginehealth.inference.diagnosis.attribution`, with the model's fault
signatures); and the judgement of each component
(:func:`~enginehealth.inference.diagnosis.judgement.judge_record`). It is the one place
this judgement is made; ``report``, ``assess`` and ``sweep`` all call it, and the reports
only format what it returns.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.anomaly import (
    DEFAULT_THRESHOLDS,
    AnomalyThresholds,
    compare_features,
    measured_anomalies,
)
from enginehealth.inference.diagnosis.attribution import attribute
from enginehealth.inference.diagnosis.evidence import (
    KNOWN_PHASE,
    MeasuredEvidence,
    PhaseInfo,
    is_measured,
    measured_evidence,
    uniform_gain,
)
from enginehealth.inference.diagnosis.features import Features, record_features
from enginehealth.inference.diagnosis.judgement import (
    Diagnosis,
    Judgement,
    judge_record,
    level_traces,
)
from enginehealth.inference.diagnosis.signatures import SignatureLibrary
from enginehealth.inference.risk.knowledge import Knowledge, load_knowledge
from enginehealth.inference.settings import InferenceSettings
from enginehealth.signals.metrics import band_limited
from enginehealth.signals.record import VibrationRecord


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
    from enginehealth.inference.risk.impact import impact_system
    from enginehealth.inference.risk.matrix import risk_system

    _check_inputs(records, baselines)
    knowledge = knowledge if knowledge is not None else load_knowledge()
    fuzzy_impact = impact_system(settings.zone_table)  # the systems impact() and risk() use
    fuzzy_risk = risk_system()

    features: dict[str, dict[str, Features]] = {}
    bands: dict[str, dict[str, np.ndarray]] = {}

    def featured(rec: VibrationRecord, band: dict[str, np.ndarray] | None = None) -> None:
        if rec.name not in features:
            bands[rec.name] = band if band is not None else band_limited(rec)
            features[rec.name] = record_features(rec, bands[rec.name])

    for base in {b.name: b for b in baselines.values()}.values():
        featured(base)
    judged: list[VibrationRecord] = []
    phase: dict[str, PhaseInfo] = {}
    measured: dict[str, MeasuredEvidence] = {}
    for r in records:  # sensor checks, phase, synchronous average, statistics: evidence
        base = baselines[r.name]
        if is_measured(r):
            r, phase[r.name], measured[r.name] = measured_evidence(
                r, base, bands[base.name], features[base.name])
        else:
            phase[r.name] = KNOWN_PHASE
        judged.append(r)
        featured(r, measured[r.name].band if r.name in measured else None)

    judgements: list[Judgement] = []
    for r in judged:  # change against the baseline, attribution, judgement
        base, ev = baselines[r.name], measured.get(r.name)
        own, theirs = features[r.name], features[base.name]
        ok = [c for c in r.components if ev is None or ev.sensor[c] == "ok"]
        found = {c: compare_features(c, own[c], theirs[c], thresholds) for c in ok}
        local: dict[str, str] = {}
        if ev is not None:
            found, local = measured_anomalies(r, found, ev, phase[r.name], own, theirs)
        attribution = attribute(found, ev, local, signatures, r.rpm)
        judgements += judge_record(r, own, theirs, ev, phase[r.name], attribution, knowledge,
                                   settings, fuzzy_impact, fuzzy_risk)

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


__all__ = ["diagnose"]
