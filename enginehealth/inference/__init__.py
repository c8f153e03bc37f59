"""Judging vibration records against their healthy baselines.

``risk/``        scoring a judged component: ISO zones, fuzzy impact and the fuzzy risk
                 matrix, likelihood (with reliability's life models), FMEA knowledge
``settings``     zone table and likelihoods from the ``[inference]`` config table

The diagnosis: ``sensor_check``, ``phase``, ``synchronous``, ``statistics``,
``evidence``, ``anomaly`` (change against the baseline), ``signatures`` feed
``diagnosis`` (one Judgement per record and component); ``severity`` sizes a flagged
fault in the model's terms; ``fingerprint`` is a healthy engine's own baseline.

The package itself exports nothing: import from the modules.
"""
