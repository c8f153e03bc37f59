"""The ISO 10816-3 broadband measurement band every vibration level is taken in.

Velocity RMS is measured over 10-1000 Hz, or 2-1000 Hz for machines below 600 rpm
(ISO 10816-3; domain notes, section 3). The band belongs to the signal, not to a
judgement: the readers integrate measured acceleration in it and the metrics limit
simulated velocity to it, so it lives here, below both.
"""

from __future__ import annotations

import math
from typing import Any

from enginehealth.errors import InputError

#: ISO 10816-3 upper band edge [Hz].
ISO_BAND_HIGH_HZ = 1000.0
#: Lower band edge [Hz] for machines at or above 600 rpm, and below 600 rpm.
ISO_BAND_LOW_HZ = 10.0
ISO_BAND_LOW_SLOW_HZ = 2.0
#: Speed [rpm] below which the 2 Hz lower edge applies.
ISO_SLOW_RPM = 600.0


def iso_band_hz(rpm: Any) -> tuple[float, float]:
    """ISO 10816-3 measurement band for a machine turning at ``rpm``.

    Parameters
    ----------
    rpm : float
        Shaft speed [rev/min], > 0.

    Returns
    -------
    (lo, hi) : tuple of float
        Band edges [Hz]: (10, 1000), or (2, 1000) when ``rpm < 600``.

    Raises
    ------
    InputError
        ``rpm`` is not a finite number > 0.
    """
    try:
        value = float(rpm)
    except (TypeError, ValueError):
        raise InputError(f"iso_band_hz: rpm must be a finite number > 0, got {rpm!r}") from None
    if not math.isfinite(value) or value <= 0.0 or isinstance(rpm, bool):
        raise InputError(f"iso_band_hz: rpm must be a finite number > 0, got {rpm!r}")
    lo = ISO_BAND_LOW_SLOW_HZ if value < ISO_SLOW_RPM else ISO_BAND_LOW_HZ
    return lo, ISO_BAND_HIGH_HZ


__all__ = ["ISO_BAND_HIGH_HZ", "ISO_BAND_LOW_HZ", "ISO_BAND_LOW_SLOW_HZ", "ISO_SLOW_RPM",
           "iso_band_hz"]
