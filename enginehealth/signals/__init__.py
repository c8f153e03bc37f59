"""Vibration signals: the one record type every judgement reads, simulated or measured."""

from enginehealth.signals.record import VibrationRecord

__all__ = ["VibrationRecord"]
