"""Score records against their baselines: diagnosis, then the report's tables.

The one composition every job uses (``report``, ``assess``, ``sweep``): the judgement of
:func:`enginehealth.inference.diagnosis.pipeline.diagnose`, laid out by
:func:`enginehealth.reports.assessment.tabulate`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from enginehealth.inference.diagnosis.anomaly import DEFAULT_THRESHOLDS, AnomalyThresholds
from enginehealth.inference.diagnosis.pipeline import diagnose
from enginehealth.inference.risk.knowledge import Knowledge
from enginehealth.inference.risk.likelihood import LifeSettings, assess_likelihood
from enginehealth.inference.settings import InferenceSettings
from enginehealth.model.result import SimulationResult
from enginehealth.reports.assessment import Assessment, tabulate
from enginehealth.signals.record import VibrationRecord


def as_record(signal: SimulationResult | VibrationRecord) -> VibrationRecord:
    """The vibration record of a simulation result, or the record itself."""
    return signal.record if isinstance(signal, SimulationResult) else signal


def assess_results(results: Sequence[SimulationResult | VibrationRecord],
                   baselines: Mapping[str, SimulationResult | VibrationRecord],
                   settings: InferenceSettings, knowledge: Knowledge | None = None,
                   thresholds: AnomalyThresholds = DEFAULT_THRESHOLDS,
                   life: LifeSettings | None = None) -> Assessment:
    """Judge every component of every result against its baseline and lay it out.

    ``results`` and ``baselines`` as for
    :func:`~enginehealth.inference.diagnosis.pipeline.diagnose` (simulation results or records);
    ``settings`` an :class:`~enginehealth.inference.settings.InferenceSettings`; ``life``
    the running hours and life models of the likelihood
    (:func:`~enginehealth.inference.risk.likelihood.assess_likelihood`; None: the diagnosis'
    constant likelihood, no risk spread).
    """
    records = [as_record(r) for r in results]
    base = {name: as_record(b) for name, b in baselines.items()}
    diagnosis = diagnose(records, base, settings, knowledge, thresholds)
    if life is None:
        return tabulate(diagnosis)
    rescored = assess_likelihood(diagnosis, life)
    return tabulate(rescored.diagnosis, rescored)


__all__ = ["as_record", "assess_results"]
