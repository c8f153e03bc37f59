"""Judging vibration records against their healthy baselines.

``diagnosis/``  the diagnosis as a pipeline of stages, one module each (sensor_check ->
                phase -> synchronous -> statistics -> evidence -> anomaly -> attribution
                with signatures -> judgement); ``pipeline.diagnose`` composes them
``risk/``       scoring a judged component: ISO zones, fuzzy impact and the fuzzy risk
                matrix, likelihood (with reliability's life models), FMEA knowledge
``settings``    zone table and likelihoods from the ``[inference]`` config table

Signal metrics live below, in :mod:`enginehealth.signals.metrics`; fault severity beside
the calibration, in :mod:`enginehealth.calibration.severity`. The package exports
nothing: import from the modules.
"""
