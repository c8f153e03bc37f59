"""Judging vibration records: signal metrics, ISO zones, fuzzy impact and risk, the
diagnosis of records against their healthy baselines, likelihood, reliability, FMEA
knowledge, fault severity and the engine's own fingerprint.

Scoring, lowest first (each module imports only the ones above it in its group):

``metrics``          ISO-band velocity RMS, crank-angle sectors, orders (numpy only)
``zones``            ISO 10816-3 zone tables A-D
``mamdani``          the vectorised fuzzy engine of ``impact`` and ``risk``
``impact``           velocity RMS -> impact 1..5 (Mamdani, scikit-fuzzy)
``likelihood_scale`` the likelihood scale 1..5 and each component's default likelihood
``risk``             (impact, likelihood) -> risk score 1..25 and level 1..5, its spread
``settings``         zone table and likelihoods from the ``[inference]`` config table

Judgement: ``anomaly`` (change against the baseline), ``evidence``, ``sensor_check``,
``phase``, ``synchronous``, ``statistics``, ``signatures`` and ``knowledge`` (FMEA modes)
feed ``diagnosis`` (one Judgement per record and component); above it, ``likelihood``
re-scores a diagnosis from running hours, ``reliability``'s Weibull life models and the
vibration evidence. ``severity`` sizes a flagged fault in the model's terms;
``fingerprint`` is a healthy engine's own baseline.

Note: the package attributes ``impact`` and ``risk`` are the *functions*; they shadow the
submodules of the same name as attributes, so import classes and constants from the
submodules explicitly (``from enginehealth.inference.impact import FuzzyImpact``).
"""

from enginehealth.inference.impact import (
    IMPACT_RULES,
    IMPACT_TERMS,
    VELOCITY_TERMS,
    FuzzyImpact,
    impact,
)
from enginehealth.inference.likelihood_scale import (
    DEFAULT_LIKELIHOOD,
    LIKELIHOOD_TERMS,
    Likelihood,
    likelihood_for,
)
from enginehealth.inference.metrics import (
    SignalMetrics,
    band_limit,
    crest_factor,
    dominant_order,
    iso_band_hz,
    kurtosis,
    order_spectrum,
    peak,
    running_rms,
    sector_edges_deg,
    sector_rms,
    signal_metrics,
    velocity_rms,
)
from enginehealth.inference.risk import (
    LEVEL_CUTS,
    RISK_LEVELS,
    RISK_MATRIX,
    FuzzyRisk,
    RiskLevel,
    risk,
    risk_level,
)
from enginehealth.inference.settings import InferenceSettings
from enginehealth.inference.zones import (
    DEFAULT_ZONE_TABLE,
    ZONE_LETTERS,
    ZONE_NAMES,
    ZONE_TABLES,
    ZoneTable,
    get_zone_table,
    next_severity_grade,
    zone_letter_of,
    zone_of,
)

__all__ = [
    "DEFAULT_LIKELIHOOD",
    "DEFAULT_ZONE_TABLE",
    "IMPACT_RULES",
    "IMPACT_TERMS",
    "LEVEL_CUTS",
    "LIKELIHOOD_TERMS",
    "RISK_LEVELS",
    "RISK_MATRIX",
    "VELOCITY_TERMS",
    "ZONE_LETTERS",
    "ZONE_NAMES",
    "ZONE_TABLES",
    "FuzzyImpact",
    "FuzzyRisk",
    "InferenceSettings",
    "Likelihood",
    "RiskLevel",
    "SignalMetrics",
    "ZoneTable",
    "band_limit",
    "crest_factor",
    "dominant_order",
    "get_zone_table",
    "impact",
    "iso_band_hz",
    "kurtosis",
    "likelihood_for",
    "next_severity_grade",
    "order_spectrum",
    "peak",
    "risk",
    "risk_level",
    "running_rms",
    "sector_edges_deg",
    "sector_rms",
    "signal_metrics",
    "velocity_rms",
    "zone_letter_of",
    "zone_of",
]
