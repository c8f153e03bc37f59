"""Vibration signals: the one record type every judgement reads, simulated or measured.

``record``   VibrationRecord (only the components present)
``band``     the ISO 10816-3 measurement band and its instrument gain
``metrics``  what is measured on a signal: ISO-band velocity RMS (``band_limit``), crank-
             angle sectors, running RMS, orders, peak, crest factor, kurtosis (numpy only)
"""

from enginehealth.signals.record import VibrationRecord

__all__ = ["VibrationRecord"]
