"""Which part is the source: attribution of a record's anomalies.

A rise that follows another component's through the engine's couplings is transmitted,
not a fault of its own (:func:`~enginehealth.inference.diagnosis.anomaly.attribute_sources`:
the largest change is the source; for a measured record the synchronous level's change,
:func:`sync_changes`). Where the model's fault signatures
(:mod:`enginehealth.inference.diagnosis.signatures`) fit a measured record's level changes
clearly, the source is the part of the fault type that fits (:func:`by_signature`). A
source without a flag of its own is flagged (:func:`promote_sources`). :func:`attribute`
runs these for one record.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

from enginehealth.inference.diagnosis.anomaly import (
    UNFLAGGED_SOURCE_CHANGE,
    Anomaly,
    attribute_sources,
)
from enginehealth.inference.diagnosis.evidence import MeasuredEvidence
from enginehealth.inference.diagnosis.signatures import (
    MODEL_SD,
    SIGNATURE_ATTRIBUTION,
    Explanation,
    Signature,
    SignatureLibrary,
    explain,
)


def sync_changes(found: Mapping[str, Anomaly], ev: MeasuredEvidence,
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

def by_signature(found: dict[str, Anomaly], sources: dict[str, str | None],
                  ev: MeasuredEvidence, signatures: Sequence[Signature]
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

def low_as_predicted(component: str, ratio: float, low_level_only: bool,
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

def promote_sources(found: dict[str, Anomaly], sources: Mapping[str, str | None],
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


@dataclass(frozen=True)
class Attribution:
    """The anomalies of one record after attribution.

    Attributes
    ----------
    anomalies : dict[str, Anomaly]
        Component -> its anomaly, with the attribution's reason and any promoted source.
    sources : dict[str, str or None]
        Component -> the component its anomaly follows (None: a source, or no anomaly).
    fit : Signature or None
        The fault signature that fits the record's level changes (None without a
        decisive fit); ``why`` the fit.
    """

    anomalies: dict[str, Anomaly]
    sources: dict[str, str | None]
    fit: Signature | None = None
    why: Explanation | None = None


def attribute(found: dict[str, Anomaly], ev: MeasuredEvidence | None,
              local: Mapping[str, str], signatures: SignatureLibrary | None,
              rpm: float) -> Attribution:
    """Sources of one record's anomalies ``found`` (its judged components): by the
    largest change, by the model's fault signatures at ``rpm`` for a measured record with
    a flag (simulated on first use) when ``signatures`` are given, then a source without a
    flag of its own promoted. ``ev`` is the measured record's evidence (None for a
    simulation), ``local`` its parts flagged by their own rise off the engine orders."""
    changes = sync_changes(found, ev, local) if ev is not None else None
    sources = attribute_sources(found, changes=changes,
                                unflagged_min_change=UNFLAGGED_SOURCE_CHANGE)
    fit, why = None, None
    if ev is not None and signatures is not None and any(a.flag for a in found.values()):
        sources, found, fit, why = by_signature(found, sources, ev, signatures.at(rpm))
    found = promote_sources(found, sources, changes)
    return Attribution(anomalies=found, sources=sources, fit=fit, why=why)


__all__ = [
    "PREDICTED_LOW_FACTOR",
    "SECOND_SOURCE_SIGMA",
    "Attribution",
    "attribute",
    "by_signature",
    "low_as_predicted",
    "promote_sources",
    "sync_changes",
]
