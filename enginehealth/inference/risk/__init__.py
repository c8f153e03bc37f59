"""Scoring a judged component: ISO zones, fuzzy impact and risk, likelihood, FMEA modes.

Lowest first (each module imports only the ones above it):

``zones``             ISO 10816-3 zone tables A-D
``mamdani``           the vectorised fuzzy engine of ``impact`` and ``matrix``
``impact``            velocity RMS -> impact 1..5 (Mamdani, scikit-fuzzy)
``likelihood_scale``  the likelihood scale 1..5 and each component's default likelihood
``matrix``            the fuzzy risk matrix: (impact, likelihood) -> risk score 1..25 and
                      level 1..5 (``RISK_LEVELS``, their actions), its spread
``reliability``       Weibull life models
``knowledge``         the FMEA failure modes and how a change matches one
``likelihood``        likelihood from running hours, life models and the vibration
                      evidence: re-scores a diagnosis

The package itself exports nothing: import from the modules
(``from enginehealth.inference.risk.matrix import risk``).
"""
