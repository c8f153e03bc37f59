"""The diagnosis of vibration records against their healthy baselines, stage by stage.

In the order the data flows (a simulated record skips the measured-only stages 2-6: its
crank angle is exact, it has no sensor and no background):

1. ``features``      what the comparison reads from each channel of every record and
                     baseline (band-limited RMS, sector levels and peaks, kurtosis, crest
                     factor, spectral centroid)
2. ``sensor_check``  is each channel a working sensor (dead, flat, clipped, mains, an
                     implausible level against the baseline)
3. ``phase``         where firing TDC is: the crank phase from a TDC or revolution pulse,
                     or by aligning the record's cycle with the baseline's
4. ``synchronous``   the synchronous average over the cycles and the non-synchronous
                     background: the engine's part of each channel
5. ``statistics``    level tests of the synchronous part against the baseline (overall
                     and per sector, with their false-alarm rate)
6. ``evidence``      the measured-record steps above put together for one record (sensor
                     verdicts, phase alignment, shape tests, level verdicts, background
                     excess, a common gain)
7. ``anomaly``       the change of a record's features against the baseline's (every
                     record; a measured one from its evidence: ``measured_anomalies``)
8. ``attribution``   which part is the source: a rise that follows another part's through
                     the couplings (``anomaly.attribute_sources``), or the part whose fault
                     type fits by the model's fault ``signatures``
9. ``judgement``     per component: zone, impact, likelihood, risk, the FMEA failure mode
                     and the action; ``Judgement`` and ``Diagnosis``, what a diagnosis holds

``pipeline.diagnose`` composes the stages for a set of records (the one place the
judgement is made).

``fingerprint`` is the other kind of baseline: a healthy engine's own stored record
statistics (the data and its file), which a record's levels are compared with instead
of a model run; ``fingerprint_comparison`` tells a calibration difference against it
from a fault.

Plain module names, not numbered ones: the names are what every import spells, and the
order is this list (and docs/development.md's diagram). The package exports nothing:
import from the modules (``from enginehealth.inference.diagnosis.pipeline import
diagnose``).
"""
