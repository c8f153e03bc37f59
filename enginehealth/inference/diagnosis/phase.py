"""Crank phase of a record without a (reliable) pulse, from its vibration.

A record without a ``tdc_pulse`` is put on the crank-angle grid by *assuming* firing TDC
at its first sample; a ``rev_pulse`` (once per revolution) leaves a 360-degree ambiguity
(firing TDC or gas-exchange TDC). Sector verdicts against a baseline are only meaningful
once the record's crank angle is known. The engine's vibration is itself a crank-angle
reference: its synchronous average over one 720-degree cycle has the combustion, the
valve events and the inertia forces at fixed angles. This module finds the shift that
best aligns the record's cycle average with the baseline's.

Method (:func:`estimate_phase`)
-------------------------------
For each channel ``c`` measured in both, the cycle averages ``r_c`` (record) and ``b_c``
(baseline), ``S`` samples over 720 deg, have their mean removed and are scaled to unit
Euclidean norm. The circular cross-correlation

    rho(k) = (1 / C) sum_c sum_i r_c[i] b_c[(i + k) mod S]

(computed for all ``k`` at once by FFT, ``irfft(conj(R) B)``) is the mean over the ``C``
usable channels of the Pearson correlation at lag ``k``, in [-1, 1]: every channel counts
equally whatever its level. A channel flat in either record (norm below
``FLAT_FRACTION`` of the largest channel's, or zero) is left out. The best integer lag
is refined by a parabola through the peak and its two neighbours (sub-sample offset
``0.5 (y- - y+) / (y- - 2 y0 + y+)``, within half a sample).

Convention: ``offset_deg`` is the crank angle of the record's first sample, i.e. the
record sample ``i`` lies at ``(i * 720 / S + offset_deg) mod 720`` deg; ``np.roll(r,
round(offset_deg / (720 / S)))`` puts the record on the baseline's crank angles.

Confidence
----------
``confidence = max(rho_1, 0) - max(rho_2, 0)`` clipped to [0, 1], with ``rho_1`` the peak
correlation and ``rho_2`` the highest correlation outside the peak's main lobe (the lobe
runs from the peak down to the first local minimum on each side). It is high only when the
best alignment both matches well (``rho_1`` near 1) and beats every distinct alternative
(a clear margin over ``rho_2``). It is 0 for a flat record, near 0 for noise (the peak
of a random correlation is barely above the next one) and 0 for a signal that repeats
every 360 deg (two equal peaks: the 720-degree phase is undecidable, though the
360-degree one is not). **Sector verdicts must be withheld when the confidence is below**
``PHASE_MIN_CONFIDENCE = 0.2``: measured in ``tests/test_phase.py`` at S = 240, pure
noise stayed below 0.15 over 200 seeds (largest 0.09 for one channel, 0.04 for five; 0.10
over 500 seeds at S = 144, the grid of 2600 rpm), while the synthetic engine cycle at
0 dB SNR on the raw samples, averaged over 10 cycles, never fell below 0.31 (one
channel) or 0.42 (five channels) over 40 random offsets, all found within 0.16 deg.
The clean synthetic cycle itself scores 0.49 (its runner-up, 0.51, is the 360-degree
alias carried by the inertia orders): the confidence measures how well the part that
differs between the two revolutions stands out, so it is lower for an engine whose
vibration is dominated by once-per-revolution inertia.

Once-per-revolution pulse (:func:`resolve_revolution`)
------------------------------------------------------
With a ``rev_pulse`` the grid is right up to 0 or 360 deg, so only ``rho(0)`` and
``rho(S / 2)`` are compared, with the same confidence definition (``rho_best -
max(rho_other, 0)``): it is the part of the correlation that tells firing from
gas-exchange TDC (combustion, the valve events, the cam), 0 for a signal symmetric
under 360 deg.

Assumptions: constant speed within the cycle (the grid is right but for its origin);
the baseline's cycle has the same shape as the record's, up to noise and level (a fault
changes levels and adds energy but leaves most events where they were); ``S`` equal in
both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from enginehealth.cycle import CYCLE_DEG
from enginehealth.errors import InputError

#: Below this confidence the phase is not known well enough to judge sectors (module docstring).
PHASE_MIN_CONFIDENCE = 0.2

#: A channel whose centred norm is below this fraction of the largest channel's (or zero)
#: is treated as flat and left out of the correlation (float round-off of a constant).
FLAT_FRACTION = 1e-9

__all__ = [
    "CYCLE_DEG",
    "FLAT_FRACTION",
    "PHASE_MIN_CONFIDENCE",
    "PhaseEstimate",
    "RevolutionDecision",
    "cycle_correlation",
    "estimate_phase",
    "resolve_revolution",
]


def _pair(record_avg: np.ndarray, baseline_avg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both averages as finite 2-D ``(channels, S)`` arrays of the same shape."""
    r = np.asarray(record_avg, dtype=float)
    b = np.asarray(baseline_avg, dtype=float)
    r = r[None, :] if r.ndim == 1 else r
    b = b[None, :] if b.ndim == 1 else b
    if r.ndim != 2 or r.shape != b.shape:
        raise InputError(f"phase: record and baseline cycle averages must both be (channels, S) "
                         f"of one shape, got {np.shape(record_avg)} and {np.shape(baseline_avg)}")
    if r.shape[1] < 4 or r.shape[0] < 1:
        raise InputError(f"phase: need at least 4 samples per cycle and one channel, "
                         f"got shape {r.shape}")
    for name, a in (("record", r), ("baseline", b)):
        if not np.all(np.isfinite(a)):
            raise InputError(f"phase: the {name} cycle average is not finite")
    return r, b


def _normalised(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centred rows scaled to unit norm, and which rows are usable (not flat)."""
    c = a - a.mean(axis=1, keepdims=True)
    norm = np.sqrt(np.sum(c * c, axis=1))
    top = float(norm.max()) if norm.size else 0.0
    ok = (norm > 0.0) & (norm > FLAT_FRACTION * top)
    out = np.zeros_like(c)
    out[ok] = c[ok] / norm[ok, None]
    return out, ok


def cycle_correlation(record_avg: np.ndarray, baseline_avg: np.ndarray) -> np.ndarray:
    """Mean normalised circular cross-correlation of cycle averages over all channels.

    Parameters
    ----------
    record_avg, baseline_avg : ndarray, shape (C, S) or (S,)
        Synchronous cycle averages of the ``C`` channels measured in both (same order),
        ``S`` samples over 720 deg [any unit; each channel is normalised].

    Returns
    -------
    ndarray, shape (S,)
        ``rho(k)`` for lag ``k`` = record start ``k * 720 / S`` deg into the baseline's
        cycle, in [-1, 1]; all zeros when no channel is usable (flat).

    Raises
    ------
    InputError
        Shapes differ, fewer than 4 samples, or values not finite.
    """
    r, b = _pair(record_avg, baseline_avg)
    rn, rok = _normalised(r)
    bn, bok = _normalised(b)
    use = rok & bok
    s = r.shape[1]
    if not np.any(use):
        return np.zeros(s)
    R = np.fft.rfft(rn[use], axis=1)
    B = np.fft.rfft(bn[use], axis=1)
    rho = np.fft.irfft(np.conj(R) * B, n=s, axis=1).mean(axis=0)
    return np.clip(rho, -1.0, 1.0)


def _main_lobe(rho: np.ndarray, k: int) -> np.ndarray:
    """Mask of the circular main lobe around ``k``: down to the first local minimum each side."""
    s = rho.size
    lobe = np.zeros(s, dtype=bool)
    lobe[k] = True
    for step in (1, -1):
        i = k
        for _ in range(s - 1):
            j = (i + step) % s
            if lobe[j] or rho[j] > rho[i]:
                break
            lobe[j] = True
            i = j
    return lobe


@dataclass(frozen=True)
class PhaseEstimate:
    """Crank phase of a record from its vibration.

    Attributes
    ----------
    offset_deg : float
        Crank angle of the record's first sample [deg, 0..720) (0 when nothing aligns).
    confidence : float
        ``max(rho_1, 0) - max(rho_2, 0)`` in [0, 1] (module docstring); sector verdicts
        must be withheld below :data:`PHASE_MIN_CONFIDENCE`.
    peak_correlation : float
        ``rho_1``, mean normalised correlation at the best lag [-1, 1].
    second_correlation : float
        ``rho_2``, the best correlation outside the main lobe [-1, 1].
    correlation : ndarray, shape (S,)
        ``rho(k)`` at lags ``k * 720 / S`` deg.
    channels_used : int
        Channels that entered the correlation (not flat in either average).
    """

    offset_deg: float
    confidence: float
    peak_correlation: float
    second_correlation: float
    correlation: np.ndarray
    channels_used: int

    @property
    def reliable(self) -> bool:
        """Whether the confidence reaches :data:`PHASE_MIN_CONFIDENCE`."""
        return self.confidence >= PHASE_MIN_CONFIDENCE

    @property
    def lag_deg(self) -> np.ndarray:
        """Crank angle of each correlation lag [deg]."""
        return np.arange(self.correlation.size) * (CYCLE_DEG / self.correlation.size)


def _usable(record_avg: np.ndarray, baseline_avg: np.ndarray) -> int:
    r, b = _pair(record_avg, baseline_avg)
    return int(np.sum(_normalised(r)[1] & _normalised(b)[1]))


def estimate_phase(record_avg: np.ndarray, baseline_avg: np.ndarray) -> PhaseEstimate:
    """Phase offset of a record against the baseline, over all channels jointly.

    Parameters
    ----------
    record_avg : ndarray, shape (C, S) or (S,)
        The record's synchronous cycle average per channel (e.g.
        :attr:`enginehealth.inference.diagnosis.synchronous.SynchronousAverage.average`) on the
        assumed crank-angle grid, ``S`` samples per 720 deg [mm/s or any unit].
    baseline_avg : ndarray, shape (C, S) or (S,)
        The baseline's cycle average of the same channels, firing TDC at sample 0.

    Returns
    -------
    PhaseEstimate
        Offset [deg], confidence [0, 1], the peak and runner-up correlations and the
        correlation curve.

    Raises
    ------
    InputError
        Shapes differ, fewer than 4 samples per cycle, or values not finite.
    """
    rho = cycle_correlation(record_avg, baseline_avg)
    used = _usable(record_avg, baseline_avg)
    s = rho.size
    if used == 0:
        return PhaseEstimate(0.0, 0.0, 0.0, 0.0, rho, 0)
    k = int(np.argmax(rho))
    ym, y0, yp = rho[(k - 1) % s], rho[k], rho[(k + 1) % s]
    den = ym - 2.0 * y0 + yp
    frac = 0.5 * (ym - yp) / den if den < 0.0 else 0.0
    frac = float(np.clip(frac, -0.5, 0.5))
    offset = ((k + frac) * (CYCLE_DEG / s)) % CYCLE_DEG
    lobe = _main_lobe(rho, k)
    rho2 = float(rho[~lobe].max()) if np.any(~lobe) else -1.0
    rho1 = float(y0)
    conf = float(np.clip(max(rho1, 0.0) - max(rho2, 0.0), 0.0, 1.0))
    return PhaseEstimate(float(offset), conf, rho1, rho2, rho, used)


@dataclass(frozen=True)
class RevolutionDecision:
    """Firing or gas-exchange TDC at a once-per-revolution pulse.

    Attributes
    ----------
    offset_deg : float
        0.0 (the first pulse is firing TDC) or 360.0 (it is gas-exchange TDC): the crank
        angle of the record's first sample [deg].
    confidence : float
        ``max(rho_best, 0) - max(rho_other, 0)`` in [0, 1]; withhold the decision below
        :data:`PHASE_MIN_CONFIDENCE`.
    rho_0, rho_360 : float
        Mean normalised correlation at offsets 0 and 360 deg [-1, 1].
    """

    offset_deg: float
    confidence: float
    rho_0: float
    rho_360: float

    @property
    def reliable(self) -> bool:
        """Whether the confidence reaches :data:`PHASE_MIN_CONFIDENCE`."""
        return self.confidence >= PHASE_MIN_CONFIDENCE


def resolve_revolution(record_avg: np.ndarray, baseline_avg: np.ndarray) -> RevolutionDecision:
    """Decide whether a once-per-revolution pulse record starts at firing TDC or 360 deg later.

    Parameters
    ----------
    record_avg : ndarray, shape (C, S) or (S,)
        The record's cycle average per channel, its grid started at the first pulse,
        ``S`` even [any unit].
    baseline_avg : ndarray, shape (C, S) or (S,)
        The baseline's cycle average, firing TDC at sample 0.

    Returns
    -------
    RevolutionDecision
        Offset 0 or 360 deg, confidence and the two correlations.

    Raises
    ------
    InputError
        Shapes differ, ``S`` odd or below 4, or values not finite.
    """
    rho = cycle_correlation(record_avg, baseline_avg)
    s = rho.size
    if s % 2:
        raise InputError(f"phase: samples per cycle must be even to compare 0 and 360 deg, "
                         f"got {s}")
    r0, r360 = float(rho[0]), float(rho[s // 2])
    best, other = (r0, r360) if r0 >= r360 else (r360, r0)
    conf = float(np.clip(max(best, 0.0) - max(other, 0.0), 0.0, 1.0))
    return RevolutionDecision(0.0 if r0 >= r360 else 360.0, conf, r0, r360)
