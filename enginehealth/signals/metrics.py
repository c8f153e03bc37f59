"""Vibration metrics of one velocity record: ISO 10816-3 RMS, crank-angle sectors, orders.

Everything here is plain numpy (no filtering state, no resampling) and exact for the
analytic test signals in ``tests/test_metrics.py``.

Band limiting
-------------
ISO 10816-3 measures broadband velocity RMS over 10-1000 Hz (2-1000 Hz for machines
below 600 rpm) with an instrument whose band is set by third-order Butterworth high- and
low-pass filters (ISO 2954:2012). :func:`band_limit` applies that instrument's magnitude
response, :func:`enginehealth.signals.band.iso_band_gain` (cut-offs one third octave
outside the band limits, 0.894 at 10 and 1000 Hz), to the rFFT of the whole record and
transforms back. The gain is real and even, so the filter is zero-phase; for the RMS of
a steady record only the magnitude matters, so the level is the instrument's. DC is
removed (gain 0). A tone on an FFT bin comes out scaled by exactly the gain at its
frequency, which keeps the ``A |H(f)| / sqrt(2)`` and Parseval tests exact; and because
the gain is smooth, a harmonic near a band edge cannot flip in or out of the band when
the sample rate changes in its last digit (it did with the former brick-wall mask).

Edge treatment: the FFT treats the record as one period of a periodic signal. The
steady-state records of :class:`enginehealth.model.result.SimulationResult` hold whole
720-degree cycles and are periodic, so nothing leaks. A record that is not periodic
has a jump where its end wraps onto its start; the filter then leaks a little broadband
energy from that jump into the band. It is not windowed away: for RMS it is small when
the record spans many cycles, and windowing would bias the RMS. The frequency
resolution is ``fs_hz / n``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from enginehealth.cycle import CYCLE_DEG, N_SECTORS
from enginehealth.errors import InputError
from enginehealth.signals.band import (
    ISO_BAND_HIGH_HZ,
    ISO_BAND_LOW_HZ,
    ISO_BAND_LOW_SLOW_HZ,
    ISO_SLOW_RPM,
    iso_band_gain,
    iso_band_hz,
)

if TYPE_CHECKING:
    from enginehealth.signals.record import VibrationRecord

__all__ = [
    "CYCLE_DEG",
    "ISO_BAND_HIGH_HZ",
    "ISO_BAND_LOW_HZ",
    "ISO_BAND_LOW_SLOW_HZ",
    "ISO_SLOW_RPM",
    "N_SECTORS",
    "SignalMetrics",
    "band_limit",
    "band_limited",
    "crest_factor",
    "dominant_order",
    "iso_band_hz",
    "kurtosis",
    "order_spectrum",
    "peak",
    "running_rms",
    "sector_edges_deg",
    "sector_rms",
    "signal_metrics",
    "signal_metrics_and_band",
    "velocity_rms",
]


# ---------------------------------------------------------------------------------------
# argument checks
# ---------------------------------------------------------------------------------------

def _positive(func: str, name: str, value: Any) -> float:
    """A finite real number > 0, else :class:`InputError` naming ``func`` and ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{func}: {name} must be a finite number > 0, got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0 or isinstance(value, bool):
        raise InputError(f"{func}: {name} must be a finite number > 0, got {value!r}")
    return v


def _finite_array(func: str, name: str, value: Any, min_size: int = 1) -> np.ndarray:
    """``value`` as a float array with at least ``min_size`` elements, all finite."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{func}: {name} must be numeric, got {type(value).__name__}") from None
    if arr.size < min_size:
        need = "non-empty" if min_size == 1 else f"at least {min_size} samples"
        raise InputError(f"{func}: {name} must be {need}, got {arr.size} sample(s)")
    bad = ~np.isfinite(arr)
    if bad.any():
        flat = np.flatnonzero(bad.ravel())
        first = flat[0]
        raise InputError(
            f"{func}: {name} must be finite, got {float(arr.ravel()[first])!r} at index {first} "
            f"({flat.size} non-finite value(s) of {arr.size})"
        )
    return arr


def _signal(func: str, name: str, value: Any, min_size: int = 1) -> np.ndarray:
    """A finite, one-dimensional record."""
    arr = _finite_array(func, name, value, min_size)
    if arr.ndim != 1:
        raise InputError(f"{func}: {name} must be one-dimensional, got shape {arr.shape}")
    return arr


# ---------------------------------------------------------------------------------------
# ISO band and broadband RMS
# ---------------------------------------------------------------------------------------

def band_limit(signal: Any, fs_hz: float, rpm: float) -> np.ndarray:
    """Zero-phase band-pass of a record with the ISO 2954 instrument's band filter.

    Parameters
    ----------
    signal : array_like, shape (n,)
        Uniformly sampled record (any unit; the result has the same unit), n >= 2.
    fs_hz : float
        Sample rate [Hz], > 0.
    rpm : float
        Shaft speed [rev/min], > 0; selects the band (see :func:`iso_band_hz`).

    Returns
    -------
    ndarray, shape (n,)
        The record with every Fourier component at ``f`` scaled by
        :func:`~enginehealth.signals.band.iso_band_gain` ``(f, rpm)`` (DC removed).
        Edge treatment: the record is taken as periodic (module docstring).
    """
    x = _signal("band_limit", "signal", signal, min_size=2)
    fs = _positive("band_limit", "fs_hz", fs_hz)
    iso_band_hz(rpm)  # checks rpm
    spectrum = np.fft.rfft(x)
    freqs = np.fft.rfftfreq(x.size, d=1.0 / fs)
    return np.fft.irfft(spectrum * iso_band_gain(freqs, rpm), n=x.size)


def band_limited(record: VibrationRecord) -> dict[str, np.ndarray]:
    """The ISO-band velocity [mm/s] of each component the record has
    (:func:`band_limit` of each channel)."""
    return {c: band_limit(v, record.fs_hz, record.rpm) for c, v in record.velocity_mm_s.items()}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x)))


def velocity_rms(signal_mm_s: Any, fs_hz: float, rpm: float) -> float:
    """Broadband velocity RMS as ISO 10816-3 measures it.

    Parameters
    ----------
    signal_mm_s : array_like, shape (n,)
        Vibration velocity [mm/s], uniformly sampled, n >= 2; whole engine cycles give
        an exact result (see the module docstring on edge treatment).
    fs_hz : float
        Sample rate [Hz], > 0.
    rpm : float
        Shaft speed [rev/min], > 0.

    Returns
    -------
    float
        RMS of the band-limited record [mm/s].
    """
    x = _signal("velocity_rms", "signal_mm_s", signal_mm_s, min_size=2)
    return _rms(band_limit(x, fs_hz, rpm))


# ---------------------------------------------------------------------------------------
# crank-angle sectors and running RMS
# ---------------------------------------------------------------------------------------

def _sector_args(func: str, n_sectors: Any, cycle_deg: Any) -> tuple[int, float]:
    if isinstance(n_sectors, bool) or not isinstance(n_sectors, int | np.integer) \
            or n_sectors < 1:
        raise InputError(f"{func}: n_sectors must be an integer >= 1, got {n_sectors!r}")
    return int(n_sectors), _positive(func, "cycle_deg", cycle_deg)


def sector_edges_deg(n_sectors: int = N_SECTORS, cycle_deg: float = CYCLE_DEG) -> np.ndarray:
    """Edges of equal crank-angle sectors.

    Parameters
    ----------
    n_sectors : int
        Number of sectors, >= 1 (default 16).
    cycle_deg : float
        Length of the cycle [deg crank], > 0 (default 720, one four-stroke cycle).

    Returns
    -------
    ndarray, shape (n_sectors + 1,)
        Sector edges [deg], from 0 to ``cycle_deg``; sector ``k`` is the half-open
        interval ``[edges[k], edges[k + 1])``.
    """
    n, cycle = _sector_args("sector_edges_deg", n_sectors, cycle_deg)
    return np.arange(n + 1) * (cycle / n)


def sector_rms(signal: Any, crank_deg: Any, n_sectors: int = N_SECTORS,
               cycle_deg: float = CYCLE_DEG) -> np.ndarray:
    """RMS of a record over each crank-angle sector, pooled over all cycles of the record.

    Parameters
    ----------
    signal : array_like, shape (n,)
        Record (any unit; the result has the same unit).
    crank_deg : array_like, shape (n,)
        Crank angle of each sample [deg]; taken modulo ``cycle_deg``.
    n_sectors : int
        Number of equal sectors (default 16, i.e. 45 degrees each over 720 degrees).
    cycle_deg : float
        Cycle length [deg] (default 720).

    Returns
    -------
    ndarray, shape (n_sectors,)
        RMS of the samples whose angle falls in ``[edges[k], edges[k + 1])`` (an angle on
        an edge belongs to the sector that starts there); NaN for a sector without
        samples.
    """
    func = "sector_rms"
    x = _signal(func, "signal", signal)
    ang = _signal(func, "crank_deg", crank_deg)
    if ang.size != x.size:
        raise InputError(f"{func}: crank_deg has {ang.size} samples but signal has {x.size}; "
                         "they must match")
    n, cycle = _sector_args(func, n_sectors, cycle_deg)
    width = cycle / n
    idx = np.floor(np.mod(ang, cycle) / width).astype(np.intp)
    np.clip(idx, 0, n - 1, out=idx)  # mod() may round up to exactly `cycle`
    sumsq = np.bincount(idx, weights=x * x, minlength=n)
    count = np.bincount(idx, minlength=n)
    mean_sq = np.full(n, np.nan)
    np.divide(sumsq, count, out=mean_sq, where=count > 0)
    return np.sqrt(mean_sq)


def running_rms(signal: Any, fs_hz: float, window_s: float,
                periodic: bool = False, step: int = 1) -> np.ndarray:
    """Centred moving RMS of a record, for plots.

    Parameters
    ----------
    signal : array_like, shape (n,)
        Record (any unit).
    fs_hz : float
        Sample rate [Hz], > 0.
    window_s : float
        Window length [s], > 0; rounded to ``w = max(1, round(window_s * fs_hz))``
        samples (one revolution is ``60 / rpm`` s, one 45-degree sector ``7.5 / rpm`` s).

    Returns
    -------
    ndarray, shape (n,)
        RMS over samples ``i - (w - 1) // 2 .. i + w // 2``. Near the ends of the record
        the window is cut to the samples that exist (it shrinks; no padding), unless
        ``periodic``: then the record is taken as whole periods (a simulated steady
        state) and the window wraps around, so the ends are not biased by a half window.
        With ``step > 1`` only every ``step``-th of them (samples ``0, step, 2 step, ...``:
        the same values, for a plot that keeps one point in ``step``).
    """
    func = "running_rms"
    x = _signal(func, "signal", signal)
    fs = _positive(func, "fs_hz", fs_hz)
    w = max(1, int(round(_positive(func, "window_s", window_s) * fs)))
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 1:
        raise InputError(f"{func}: step must be a whole number >= 1, got {step!r}")
    n = x.size
    if periodic and n > 1:
        w = min(w, n)
        before, after = (w - 1) // 2, w // 2
        wrapped = np.concatenate((x[n - before:] if before else x[:0], x, x[:after]))
        csum = np.concatenate(([0.0], np.cumsum(wrapped * wrapped)))
        i = np.arange(0, n, step)
        mean_sq = (csum[i + w] - csum[i]) / w
        return np.sqrt(np.maximum(mean_sq, 0.0))
    csum = np.concatenate(([0.0], np.cumsum(x * x)))
    i = np.arange(0, n, step)
    lo = np.maximum(i - (w - 1) // 2, 0)
    hi = np.minimum(i + w // 2 + 1, n)
    mean_sq = (csum[hi] - csum[lo]) / (hi - lo)
    return np.sqrt(np.maximum(mean_sq, 0.0))  # cumsum round-off can dip below zero


# ---------------------------------------------------------------------------------------
# shape statistics
# ---------------------------------------------------------------------------------------

def peak(signal: Any) -> float:
    """Largest absolute value of a record (same unit as the record)."""
    return float(np.max(np.abs(_signal("peak", "signal", signal))))


def crest_factor(signal: Any) -> float:
    """Peak over RMS of a record (dimensionless; sqrt(2) for a sine).

    Returns NaN for a record that is identically zero (the ratio is undefined).
    """
    x = _signal("crest_factor", "signal", signal)
    r = _rms(x)
    return float(np.max(np.abs(x)) / r) if r > 0.0 else float("nan")


def kurtosis(signal: Any) -> float:
    """Pearson kurtosis ``E[(x - mean)^4] / var^2`` of a record (normal = 3, sine = 1.5).

    Returns NaN for a constant record (zero variance).
    """
    x = _signal("kurtosis", "signal", signal)
    d = x - x.mean()
    d2 = d * d
    m2 = float(np.mean(d2))
    if m2 <= 0.0:
        return float("nan")
    return float(np.mean(d2 * d2) / (m2 * m2))  # d2 * d2: 80x faster than d ** 4 (pow)


# ---------------------------------------------------------------------------------------
# order spectrum
# ---------------------------------------------------------------------------------------

def order_spectrum(signal: Any, fs_hz: float, rpm: float) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided amplitude spectrum with its frequency axis in engine orders.

    A periodic Hann window with amplitude (coherent-gain) correction is applied, so a
    sine of amplitude ``A`` that falls on an FFT bin shows as exactly ``A`` (off-grid
    tones read up to 15 % low: Hann scalloping). Records of whole cycles put every
    multiple of order ``1 / (2 * n_cycles)`` on the grid.

    Parameters
    ----------
    signal : array_like, shape (n,)
        Uniformly sampled record (any unit), n >= 2.
    fs_hz : float
        Sample rate [Hz], > 0.
    rpm : float
        Crank speed [rev/min], > 0. Order 1 is the crank rotation frequency
        ``rpm / 60`` Hz; the four-stroke firing frequency ``rpm / 120`` Hz is order 0.5.

    Returns
    -------
    orders : ndarray, shape (n // 2 + 1,)
        Bin frequencies in orders (``f_hz * 60 / rpm``).
    amplitude : ndarray, shape (n // 2 + 1,)
        Amplitude per bin [unit of the record]; the DC and Nyquist bins are not doubled.
    """
    func = "order_spectrum"
    x = _signal(func, "signal", signal, min_size=2)
    fs = _positive(func, "fs_hz", fs_hz)
    rpm = _positive(func, "rpm", rpm)
    n = x.size
    window = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)  # periodic Hann
    amp = np.abs(np.fft.rfft(x * window)) * (2.0 / window.sum())
    amp[0] *= 0.5
    if n % 2 == 0:
        amp[-1] *= 0.5
    orders = np.fft.rfftfreq(n, d=1.0 / fs) * (60.0 / rpm)
    return orders, amp


def dominant_order(signal: Any, fs_hz: float, rpm: float, min_order: float = 0.25) -> float:
    """Engine order with the largest amplitude in :func:`order_spectrum`.

    Parameters
    ----------
    signal : array_like, shape (n,)
        Uniformly sampled record.
    fs_hz : float
        Sample rate [Hz], > 0.
    rpm : float
        Crank speed [rev/min], > 0.
    min_order : float
        Orders below this are ignored (default 0.25: skips DC and drift), >= 0.

    Returns
    -------
    float
        Order of the strongest bin (grid resolution ``60 fs_hz / (n rpm)``); NaN when
        the record has no energy at or above ``min_order``.
    """
    func = "dominant_order"
    try:
        mo = float(min_order)
    except (TypeError, ValueError):
        mo = float("nan")
    if isinstance(min_order, bool) or not np.isfinite(mo) or mo < 0.0:
        raise InputError(f"{func}: min_order must be a finite number >= 0, got {min_order!r}")
    orders, amp = order_spectrum(signal, fs_hz, rpm)
    sel = orders >= mo
    if not sel.any():
        raise InputError(
            f"{func}: no spectral line at or above min_order={mo:g}; the record "
            f"reaches only order {orders[-1]:g} (raise fs_hz)"
        )
    orders, amp = orders[sel], amp[sel]
    k = int(np.argmax(amp))
    return float(orders[k]) if amp[k] > 0.0 else float("nan")


# ---------------------------------------------------------------------------------------
# all metrics of one record
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class SignalMetrics:
    """Metrics of one vibration-velocity record.

    Attributes
    ----------
    vrms_mm_s : float
        ISO 10816-3 velocity RMS of the band-limited record [mm/s].
    peak_mm_s : float
        Largest absolute band-limited velocity [mm/s].
    crest_factor : float
        ``peak_mm_s / vrms_mm_s`` [-] (NaN for a zero record).
    kurtosis : float
        Pearson kurtosis of the band-limited record [-] (normal 3, sine 1.5).
    dominant_order : float
        Strongest engine order of the *unfiltered* record at or above order 0.25, so
        that orders below the ISO band (the 0.5 firing order is 8.3 Hz at 1000 rpm) are
        still identified.
    sector_rms_mm_s : ndarray, shape (16,)
        Band-limited RMS per 45-degree sector of the 720-degree cycle [mm/s].
    """

    vrms_mm_s: float
    peak_mm_s: float
    crest_factor: float
    kurtosis: float
    dominant_order: float
    sector_rms_mm_s: np.ndarray

    def to_dict(self) -> dict[str, float]:
        """Flat mapping for tables: scalar metrics, then ``sector_<k>_rms_mm_s`` (k = 0..15)."""
        out = {
            "vrms_mm_s": self.vrms_mm_s,
            "peak_mm_s": self.peak_mm_s,
            "crest_factor": self.crest_factor,
            "kurtosis": self.kurtosis,
            "dominant_order": self.dominant_order,
        }
        for k, v in enumerate(self.sector_rms_mm_s):
            out[f"sector_{k}_rms_mm_s"] = float(v)
        return out


def signal_metrics(signal_mm_s: Any, crank_deg: Any, fs_hz: float, rpm: float) -> SignalMetrics:
    """All metrics of one velocity record (see :class:`SignalMetrics`).

    Parameters
    ----------
    signal_mm_s : array_like, shape (n,)
        Vibration velocity [mm/s], uniformly sampled, preferably whole 720-degree cycles.
    crank_deg : array_like, shape (n,)
        Crank angle of each sample [deg] (taken modulo 720).
    fs_hz : float
        Sample rate [Hz], > 0.
    rpm : float
        Crank speed [rev/min], > 0.

    Returns
    -------
    SignalMetrics
    """
    return signal_metrics_and_band(signal_mm_s, crank_deg, fs_hz, rpm)[0]


def signal_metrics_and_band(signal_mm_s: Any, crank_deg: Any, fs_hz: float, rpm: float,
                            band_limited: np.ndarray | None = None
                            ) -> tuple[SignalMetrics, np.ndarray]:
    """:func:`signal_metrics` and the band-limited record it is computed from.

    Parameters
    ----------
    signal_mm_s, crank_deg, fs_hz, rpm
        As for :func:`signal_metrics`.
    band_limited : ndarray, shape (n,), optional
        ``band_limit(signal_mm_s, fs_hz, rpm)`` when the caller has it already (the
        costly part, an FFT pair); computed here otherwise.

    Returns
    -------
    (SignalMetrics, ndarray)
        The metrics, and the band-limited record [mm/s] for further use.
    """
    func = "signal_metrics"
    x = _signal(func, "signal_mm_s", signal_mm_s, min_size=2)
    ang = _signal(func, "crank_deg", crank_deg)
    if ang.size != x.size:
        raise InputError(f"{func}: crank_deg has {ang.size} samples but signal_mm_s has "
                         f"{x.size}; they must match")
    bl = band_limit(x, fs_hz, rpm) if band_limited is None else band_limited
    vrms = _rms(bl)
    pk = float(np.max(np.abs(bl)))
    metrics = SignalMetrics(
        vrms_mm_s=vrms,
        peak_mm_s=pk,
        crest_factor=pk / vrms if vrms > 0.0 else float("nan"),
        kurtosis=kurtosis(bl),
        dominant_order=dominant_order(x, fs_hz, rpm),
        sector_rms_mm_s=sector_rms(bl, ang),
    )
    return metrics, bl
