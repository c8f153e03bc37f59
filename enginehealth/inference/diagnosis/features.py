"""The features of a component's signal: what the comparison with the baseline reads.

The first stage of :func:`enginehealth.inference.diagnosis.pipeline.diagnose`, for every
record and baseline: from each signal (band-limited as ISO 10816-3 measures it, through
:func:`enginehealth.signals.metrics.signal_metrics`) the velocity RMS, the RMS in each of
the 16 crank-angle sectors of 45 degrees, the kurtosis and the crest factor; and from the
ISO band of its spectrum (10–1000 Hz, 2–1000 Hz below 600 rpm) the spectral centroid, i.e.
the power-weighted mean frequency [Hz], and the peak in each sector. A measured record's
evidence (:mod:`~enginehealth.inference.diagnosis.evidence`) takes the same features of
its synchronous part; :mod:`~enginehealth.inference.diagnosis.anomaly` compares them with
the baseline's.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from enginehealth.cycle import CYCLE_DEG
from enginehealth.errors import InputError
from enginehealth.signals.metrics import iso_band_hz, signal_metrics_and_band
from enginehealth.signals.record import VibrationRecord


@dataclass(frozen=True)
class Features:
    """What the comparison reads from one component's signal.

    Attributes
    ----------
    vrms_mm_s : float
        Band-limited velocity RMS [mm/s].
    sector_rms_mm_s : tuple of float
        Band-limited RMS in each 45-degree sector of 0–720° [mm/s].
    sector_peak_mm_s : tuple of float
        Largest absolute band-limited velocity in each sector [mm/s] (0 for an empty sector).
    kurtosis : float
        Kurtosis of the band-limited signal [-] (as the metrics module defines it).
    crest_factor : float
        Peak / RMS of the band-limited signal [-].
    centroid_hz : float
        Power-weighted mean frequency of the ISO band [Hz] (0 for a silent signal).
    """

    vrms_mm_s: float
    sector_rms_mm_s: tuple[float, ...]
    sector_peak_mm_s: tuple[float, ...]
    kurtosis: float
    crest_factor: float
    centroid_hz: float


def spectral_centroid(signal_mm_s: np.ndarray, fs_hz: float, band_hz: tuple[float, float]
                      ) -> float:
    """Power-weighted mean frequency of the signal within ``band_hz`` [Hz].

    Parameters
    ----------
    signal_mm_s : ndarray
        Velocity [mm/s], uniformly sampled.
    fs_hz : float
        Sample rate [Hz].
    band_hz : (float, float)
        Band edges [Hz]; bins outside are ignored (an ideal band-pass).

    Returns
    -------
    float
        ``sum(f P(f)) / sum(P(f))`` over the band, 0 when the band holds no power.
    """
    x = np.asarray(signal_mm_s, dtype=float)
    power = np.abs(np.fft.rfft(x - x.mean())) ** 2
    f = np.fft.rfftfreq(x.size, 1.0 / fs_hz)
    inband = (f >= band_hz[0]) & (f <= band_hz[1])
    total = float(power[inband].sum())
    if total <= 0.0:
        return 0.0
    return float((f[inband] * power[inband]).sum() / total)


def signal_features(signal_mm_s: np.ndarray, fs_hz: float, rpm: float,
                    crank_deg: np.ndarray, band_limited: np.ndarray | None = None) -> Features:
    """The features
    :func:`~enginehealth.inference.diagnosis.anomaly.compare_features` compares, from one
    velocity signal.

    Parameters
    ----------
    signal_mm_s : ndarray
        Vibration velocity [mm/s], uniformly sampled over whole 720-degree cycles.
    fs_hz : float
        Sample rate [Hz].
    rpm : float
        Crank speed [rev/min] (selects the ISO band).
    crank_deg : ndarray
        Crank angle of each sample within the cycle [deg], 0 <= angle < 720.
    band_limited : ndarray, optional
        ``band_limit(signal_mm_s, fs_hz, rpm)`` when the caller has it already; computed
        here otherwise.

    Returns
    -------
    Features
    """
    x = np.asarray(signal_mm_s, dtype=float)
    crank = np.asarray(crank_deg, dtype=float)
    if x.shape != crank.shape or x.ndim != 1 or x.size < 16:
        raise InputError(f"signal and crank angle must be 1-D arrays of the same length "
                         f"(>= 16 samples); got shapes {x.shape} and {crank.shape}")
    m, bl = signal_metrics_and_band(x, crank, fs_hz, rpm, band_limited)
    band = iso_band_hz(rpm)
    n_sectors = len(m.sector_rms_mm_s)
    idx = np.clip((np.mod(crank, CYCLE_DEG) // (CYCLE_DEG / n_sectors)).astype(int),
                  0, n_sectors - 1)
    peaks = np.zeros(n_sectors)
    np.maximum.at(peaks, idx, np.abs(bl))
    return Features(
        vrms_mm_s=float(m.vrms_mm_s),
        sector_rms_mm_s=tuple(float(v) if np.isfinite(v) else 0.0 for v in m.sector_rms_mm_s),
        sector_peak_mm_s=tuple(float(v) for v in peaks),
        kurtosis=float(m.kurtosis),
        crest_factor=float(m.crest_factor),
        centroid_hz=spectral_centroid(x, fs_hz, band),
    )


def record_features(record: VibrationRecord, band: Mapping[str, np.ndarray]
                    ) -> dict[str, Features]:
    """:func:`signal_features` of each of a record's components, from its band-limited
    velocities ``band`` (:func:`enginehealth.signals.metrics.band_limited`)."""
    return {c: signal_features(record.velocity_mm_s[c], record.fs_hz, record.rpm,
                               record.crank_deg, band_limited=band[c])
            for c in record.components}


__all__ = ["Features", "record_features", "signal_features", "spectral_centroid"]
