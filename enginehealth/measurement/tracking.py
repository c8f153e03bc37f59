"""Order tracking without a tachometer: the crank's timing from the vibration itself.

A record without a TDC pulse still carries the engine's timing: every 720-degree cycle
repeats the same combustion, slap and valve events. Two steps recover it:

1. **Mean speed** (:func:`comb_speed`). The power spectrum of a cycle-periodic signal is
   a comb of lines at the multiples of the cycle frequency ``f0 = rpm / 120``. The
   estimate is the ``f0`` within ``+-SEARCH`` of the speed the user gave whose comb has
   the largest mean log ratio of the power at each harmonic over the power half a
   harmonic either side of it, where a four-stroke engine makes no line (Welch spectrum
   of Hann segments of :data:`SEGMENT_CYCLES` cycles, each channel normalised by its own
   power, so every channel counts alike). The ratio makes the comb scale-free, and its
   log mean chooses a comb for having many lines, as pitch detection's harmonic product
   spectrum does, not for passing through one strong one: a tone (mains pickup, a
   generator, the hull) cannot pull the speed, nor a smooth background. A comb at
   ``f0 / 2`` puts its gaps on the lines, one at ``2 f0`` misses the half orders, so
   neither wins. The candidates are spaced so that the highest harmonic used moves by at
   most one padded bin (a quarter of the Welch resolution) between candidates. The record
   is taken to show the engine's comb only when at least :data:`MIN_LINE_FRACTION` of the
   harmonics stand :data:`LINE_OVER_GAP` times above their gaps (noise, a dead channel, a
   few tones do not): otherwise the given speed is kept.
2. **Cycle timing** (:func:`track_cycles`). From the constant-speed timing of step 1 (on
   a record of :data:`BLOCK_MIN_BLOCKS` blocks of :data:`BLOCK_CYCLES` cycles or more,
   first corrected by the drift of the block averages, :func:`_block_timing`: the comb's
   speed is too coarse to time thousands of cycles), each cycle is compared with the
   record's own cycle average (all channels, each normalised by its RMS; circular
   cross-correlation over the 720-degree cycle, lags within ``+-MAX_LAG_FRACTION`` of a
   cycle, sub-sample by a parabola through the peak). The per-cycle lags are smoothed by
   a least-squares cubic spline in time with a knot every :data:`KNOT_CYCLES` cycles (for
   a record of up to that many cycles a cubic: a speed that changes linearly or
   smoothly), the cycle start times moved by the smoothed lag, and the average taken
   again, until the largest correction is below :data:`CONVERGED_SAMPLES`. A cycle is
   never re-timed alone: the smoothing keeps noise and a single odd cycle from being
   "aligned" into the average. A long record is tracked without its first and last
   :data:`EDGE_PERIODS` periods of the band's lowest frequency, where the circular band
   filter's wrap-around distorts the velocity.

The result is a set of cycle start times, used like the edges of a once-per-cycle pulse
(the crank taken to turn uniformly within each cycle). Its crank *phase* is still unknown
(the first start is wherever the record began): the diagnosis estimates it against the
baseline as for any record without a pulse. Validated in
``tests/test_measurement_tracking.py`` on records whose timing is known: a speed off the
given one, a linear and a sinusoidal drift, noise, and records with no periodic content.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft
from scipy import signal
from scipy.interpolate import make_lsq_spline

from enginehealth.cycle import CYCLE_SECONDS_RPM

#: The mean speed is searched within this fraction of the given speed [-]: a generating
#: set's governor holds its set speed within a few per cent (droop 3-5 %, an estimate).
SEARCH = 0.08
#: The mean-speed spectrum averages Hann segments of this many cycles (Welch): long
#: enough to resolve the harmonics, short enough that a speed drifting within the record
#: does not smear its high harmonics into one another within a segment.
SEGMENT_CYCLES = 8
#: Highest frequency whose comb lines enter the speed estimate [Hz]: the top of the ISO
#: band, where the engine's lines stand clear of the noise.
COMB_TOP_HZ = 1000.0
#: A harmonic counts as a line when its power is this many times the mean power half a
#: harmonic either side of it [-] (6 dB).
LINE_OVER_GAP = 4.0
#: The record shows the engine's comb when at least this fraction of the harmonics up to
#: :data:`COMB_TOP_HZ` are lines [-]; below, the given speed is kept. A healthy TF85
#: record shows lines at most harmonics (a tone shows one).
MIN_LINE_FRACTION = 0.3
#: Largest lag searched per cycle, as a fraction of a cycle (90 degrees).
MAX_LAG_FRACTION = 0.125
#: The cross-correlation is evaluated this many times finer than the samples.
LAG_UPSAMPLING = 8
#: A knot of the lag spline every this many cycles.
KNOT_CYCLES = 5
#: Iterations stop when the largest correction is below this [analysis samples].
CONVERGED_SAMPLES = 0.05
#: At most this many iterations.
MAX_ITERATIONS = 8
#: The tracked timing replaces the constant-speed one only where it moves some cycle
#: start by more than this [analysis samples]: below, the constant speed is kept as is.
ADOPT_SAMPLES = 0.25
#: A long record is tracked from this many periods of the band's lowest frequency after
#: its start to as many before its end: the band filter is circular, and where it wraps
#: the record around, the velocity is off (measured on engine orders at 1600 rpm, band
#: from 5 Hz: by 5 % of the RMS in the first cycle, 1 % in the second, 0.3 % in the third,
#: 4x less every 75 ms on). Tracked, the first cycles pulled the lag spline, and the first
#: start, the anchor, carried their error into the record: every cycle but the first off
#: it by up to 10 samples, the record's timing adopted where the speed was constant. Two
#: periods (0.4 s): the worst start of a 60 s record at 1600 rpm is then 0.4 sample off
#: the truth (1.3 at one period, 45 with the ends tracked).
EDGE_PERIODS = 2.0
#: Only records of at least this many cycles (besides the ends) are tracked without their
#: ends: a short record needs every cycle for its statistics (the detection corpus'
#: records, 10-50 cycles, are judged as before); a long one loses at most 7 % of them
#: (2200 rpm: 0.8 s is 15 cycles).
EDGE_MIN_CYCLES = 200

#: A record of at least ``BLOCK_MIN_BLOCKS`` blocks of this many cycles is first timed
#: block by block (:func:`_block_timing`): the comb's mean speed is only as fine as its
#: 8-cycle segments allow (candidates 0.67 rpm apart at 1600 rpm), and 0.2 rpm off puts
#: the constant timing an eighth of a cycle off after 1000 cycles, beyond the per-cycle
#: search (:data:`MAX_LAG_FRACTION`): the middle of a 10-minute record at a constant
#: 1600 rpm was timed at 1537-1996 rpm. 50 cycles: a block's average smears by under a
#: tenth of the per-cycle search at that speed error.
BLOCK_CYCLES = 50
BLOCK_MIN_BLOCKS = 4
#: Cycles whose correlations are computed at a time (their upsampled correlations, 6 MB
#: at 768 samples per cycle, stay in the processor's cache).
LAG_CHUNK_CYCLES = 256
#: Threads of the per-cycle transforms (each cycle's transform is computed alone, so the
#: result does not depend on it).
FFT_WORKERS = 2

__all__ = ["SEARCH", "Tracking", "comb_speed", "subsample_step", "track_cycles", "welch_mean"]


#: Welch segments transformed at a time (scipy's Welch holds every segment's spectrum
#: at once: 2000 segments of a 10-minute record would be 400 MB per channel).
WELCH_CHUNK_SEGMENTS = 32


def welch_mean(x: np.ndarray, fs_hz: float, segment: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`scipy.signal.welch` of ``x`` (Hann, half overlapping, 4x padded, mean
    removed, ``scaling="spectrum"``) computed over at most
    :data:`WELCH_CHUNK_SEGMENTS` segments at a time: each call sees exactly the
    segments of its stretch (same starts), and the mean of all segment spectra is the
    segment-weighted mean of the stretches' means."""
    kw = dict(fs=fs_hz, window="hann", nperseg=segment, noverlap=segment // 2,
              nfft=4 * segment, detrend="constant", scaling="spectrum")
    step = segment - segment // 2
    n_seg = (x.size - segment) // step + 1 if x.size >= segment else 1
    if n_seg <= WELCH_CHUNK_SEGMENTS:
        return signal.welch(x, **kw)
    total: np.ndarray | None = None
    f = np.empty(0)
    for first in range(0, n_seg, WELCH_CHUNK_SEGMENTS):
        k = min(WELCH_CHUNK_SEGMENTS, n_seg - first)
        a = first * step
        f, p = signal.welch(x[a:a + (k - 1) * step + segment], **kw)
        total = p * k if total is None else total + p * k
    assert total is not None
    return f, total / n_seg


def _normalised_power(signals: Sequence[np.ndarray], fs_hz: float, segment: int
                      ) -> tuple[np.ndarray, float]:
    """Sum over channels of each channel's Welch spectrum over its total power, and the
    bin spacing [Hz] (Hann segments of ``segment`` samples, half overlapping, 4x padded;
    :func:`welch_mean`)."""
    total: np.ndarray | None = None
    df = 0.0
    for x in signals:
        f, p = welch_mean(x, fs_hz, segment)
        df = float(f[1] - f[0])
        total = np.zeros_like(p) if total is None else total
        s = float(p.sum())
        if s > 0.0 and math.isfinite(s):
            total += p / s
    assert total is not None
    return total, df


def subsample_step(fs_hz: float, band_top_hz: float | None) -> int:
    """Largest step ``q`` [samples] with ``fs_hz / q > 2 band_top_hz`` (1 without a band
    top): subsampling by it keeps a signal band-limited below ``band_top_hz`` [Hz]
    alias-free."""
    if band_top_hz is None or not band_top_hz > 0.0:
        return 1
    return max(1, int(math.ceil(fs_hz / (2.0 * band_top_hz))) - 1)


def comb_speed(signals: Sequence[np.ndarray], fs_hz: float, rpm_guess: float,
               search: float = SEARCH, band_top_hz: float | None = None
               ) -> tuple[float, float]:
    """Mean engine speed of a record from the comb of its cycle harmonics (step 1).

    Parameters
    ----------
    signals : sequence of ndarray
        Band-limited vibration of each channel, uniformly sampled at ``fs_hz`` [Hz].
    fs_hz : float
        Sample rate [Hz].
    rpm_guess : float
        The speed given [rev/min]; the search spans ``+-search`` of it.
    search : float
        Half-width of the search range [-].
    band_top_hz : float, optional
        The signals hold nothing above this frequency [Hz] (they are band-limited, e.g.
        by :func:`enginehealth.measurement.processing.taper_gain`). The spectrum is then
        taken of every ``q``-th sample, the largest ``q`` whose rate still exceeds twice
        it: the samples of a band-limited signal at any rate above its Nyquist rate hold
        the same spectrum (same segments in seconds, same bin spacing), so the comb is
        the same at ``1/q`` of the cost (:func:`subsample_step`).

    Returns
    -------
    rpm : float
        The speed whose comb has the largest mean log power [rev/min].
    line_fraction : float
        Fraction of that comb's harmonics that are lines (:data:`LINE_OVER_GAP`) [-].
    """
    q = subsample_step(fs_hz, band_top_hz)
    if q > 1:
        signals = [x[::q] for x in signals]
        fs_hz = fs_hz / q
    n = min(x.size for x in signals)
    f_guess = rpm_guess / CYCLE_SECONDS_RPM
    segment = min(n, int(round(SEGMENT_CYCLES * fs_hz / f_guess)))
    power, df = _normalised_power([x[:n] for x in signals], fs_hz, segment)
    top = min(COMB_TOP_HZ, 0.5 * fs_hz)
    k_max = max(int(top / (f_guess * (1.0 + search))), 1)
    if not float(power.max()) > 0.0:
        return float(rpm_guess), 0.0
    tiny = 1e-12 * float(power.max())
    step = df / k_max                                 # top line moves <= 1 padded bin
    f0 = np.arange(f_guess * (1.0 - search), f_guess * (1.0 + search) + step, step)
    harmonics = np.arange(1, k_max + 1)

    def at(k: np.ndarray) -> np.ndarray:
        b = np.rint(np.outer(f0, k) / df).astype(np.intp)
        return power[np.clip(b, 0, power.size - 1)] + tiny

    # each harmonic against the gaps half a harmonic either side (no engine line there)
    ratio = at(harmonics) / (0.5 * (at(harmonics - 0.5) + at(harmonics + 0.5)))
    score = np.log(ratio).mean(axis=1)
    best = int(np.argmax(score))
    return float(f0[best] * CYCLE_SECONDS_RPM), float(np.mean(ratio[best] > LINE_OVER_GAP))


@dataclass(frozen=True)
class Tracking:
    """Cycle timing recovered from the vibration.

    Attributes
    ----------
    rpm : float
        Mean speed over the tracked cycles [rev/min].
    starts_s : ndarray
        Start time of each whole cycle and the end of the last [s from the first sample];
        ``starts_s.size - 1`` cycles.
    line_fraction : float
        Of the mean-speed comb [-] (:func:`comb_speed`).
    correlation : float
        Mean normalised correlation of the cycles with their average at the end [-].
    max_shift_samples : float
        Largest difference from constant-speed timing at the same mean speed
        [analysis samples].
    iterations : int
        Re-timing passes made.
    """

    rpm: float
    starts_s: np.ndarray
    line_fraction: float
    correlation: float
    max_shift_samples: float
    iterations: int


def _sample(signals: Sequence[np.ndarray], idx: np.ndarray, starts_s: np.ndarray,
            samples_per_cycle: int) -> np.ndarray:
    """Channels x cycles x samples: each cycle resampled uniformly between its starts
    (``idx``: the time of every sample of the signals [s], made once per record)."""
    frac = np.arange(samples_per_cycle) / samples_per_cycle
    t = starts_s[:-1, None] + frac[None, :] * np.diff(starts_s)[:, None]
    out = np.empty((len(signals), t.shape[0], samples_per_cycle))
    for c, x in enumerate(signals):
        out[c] = np.interp(t, idx, x)
    return out


def _normalised(cycles: np.ndarray) -> np.ndarray:
    """Channels x cycles x samples, each channel over its RMS (so every channel counts
    alike; a silent channel stays zero)."""
    rms = np.sqrt(np.mean(cycles ** 2, axis=(1, 2), keepdims=True))
    return np.divide(cycles, rms, out=np.zeros_like(cycles), where=rms > 0.0)


def _parabola(left: np.ndarray, peak: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Offset [samples, within +-0.5] of the vertex of the parabola through a peak and its
    two neighbours (0 where they do not bend down)."""
    den = left - 2.0 * peak + right
    sub = np.where(den < 0.0, 0.5 * (left - right) / np.where(den < 0.0, den, -1.0), 0.0)
    return np.clip(sub, -0.5, 0.5)


def _moved(starts: np.ndarray, shift: np.ndarray, samples_per_cycle: int) -> np.ndarray:
    """Cycle starts moved by ``shift`` [samples of the cycle each begins; the last
    start by the last cycle's]."""
    sample_len = np.diff(starts) / samples_per_cycle
    return starts + shift * np.r_[sample_len, sample_len[-1]]


def _inside(starts: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The first run of consecutive cycle starts within ``[lo, hi]`` [s]."""
    keep = (starts >= lo) & (starts <= hi)
    if keep.all():
        return starts
    first = int(np.argmax(keep))
    last = first + int(np.argmin(keep[first:])) if not keep[first:].all() else starts.size
    return starts[first:last]


def _cycle_lags(cycles: np.ndarray, max_lag: int) -> tuple[np.ndarray, np.ndarray]:
    """Lag [samples] of each cycle against the average, and the peak correlation [-].

    The circular cross-correlation is evaluated :data:`LAG_UPSAMPLING` times finer than
    the samples (zero-padded product of the spectra: exact for the band-limited cycles),
    then refined by a parabola through the peak: a parabola on the coarse samples alone
    is biased by up to a few tenths of a sample on a correlation this sharp.
    """
    nch, ncy, S = cycles.shape
    z = _normalised(cycles)
    template = z.mean(axis=1, keepdims=True)
    T = np.conj(sfft.rfft(template, axis=-1))
    norm = np.sqrt(np.sum(z ** 2, axis=(0, 2)) * np.sum(template ** 2)) + 1e-300
    U = LAG_UPSAMPLING
    n = U * S
    reach = U * max_lag
    lags = np.r_[np.arange(0, reach + 1), np.arange(-reach, 0)]
    out_lag = np.empty(ncy)
    out_peak = np.empty(ncy)
    # a few hundred cycles at a time: each cycle's transforms are its own (the same
    # numbers in any batch), and the upsampled correlations of a whole long record
    # (200 MB at 10 minutes) no longer pass through memory
    for a in range(0, ncy, LAG_CHUNK_CYCLES):
        b = min(a + LAG_CHUNK_CYCLES, ncy)
        X = sfft.rfft(z[:, a:b], axis=-1, workers=FFT_WORKERS)
        # the upsampled correlation in single precision: its 7 digits place the peak
        # within 1e-4 sample of the double-precision one (measured 3e-5 on 800 noisy
        # cycles), 500 times below the 0.05-sample convergence test
        cross = (X * T).sum(axis=0).astype(np.complex64)
        xc = sfft.irfft(cross, n=n, axis=-1, workers=FFT_WORKERS)  # cycles x lags
        xc *= (U / norm[a:b, None]).astype(np.float32)
        window = xc[:, lags % n]
        k = np.argmax(window, axis=1)
        rows = np.arange(b - a)
        peak = window[rows, k].astype(float)
        left = xc[rows, (lags[k] - 1) % n].astype(float)
        right = xc[rows, (lags[k] + 1) % n].astype(float)
        out_lag[a:b] = (lags[k] + _parabola(left, peak, right)) / U
        out_peak[a:b] = peak
    return out_lag, out_peak


def _block_timing(signals: Sequence[np.ndarray], idx: np.ndarray, starts: np.ndarray,
                  samples_per_cycle: int) -> np.ndarray:
    """Cycle starts corrected by the drift of block averages (:data:`BLOCK_CYCLES`).

    Each block's cycle average (every channel normalised by its RMS) is correlated with
    the next block's over the whole cycle (8x upsampled, parabola through the peak); the
    lags, summed from the first block, are the offset of every block from ``starts``
    (consecutive blocks differ by far less than half a cycle, so the sum needs no
    search), interpolated linearly between the blocks' centres and extended at the slope
    of the end blocks. The first start stays where it was."""
    S = int(samples_per_cycle)
    B = BLOCK_CYCLES
    n_cycles = starts.size - 1
    nb = n_cycles // B
    z = _normalised(_sample(signals, idx, starts[:nb * B + 1], S))
    blocks = z.reshape(z.shape[0], nb, B, S).mean(axis=2)
    X = sfft.rfft(blocks, axis=-1)
    cross = (X[:, 1:] * np.conj(X[:, :-1])).sum(axis=0)
    U = LAG_UPSAMPLING
    n = U * S
    xc = sfft.irfft(cross, n=n, axis=-1)
    k = np.argmax(xc, axis=1)
    rows = np.arange(nb - 1)
    sub = _parabola(xc[rows, (k - 1) % n], xc[rows, k], xc[rows, (k + 1) % n])
    signed = np.where(k > n // 2, k - n, k) + sub
    offset = np.r_[0.0, np.cumsum(signed / U)]             # [samples], per block
    centres = (np.arange(nb) + 0.5) * B
    at = np.arange(n_cycles + 1, dtype=float)
    shift = np.interp(at, centres, offset)
    slope_lo = (offset[1] - offset[0]) / B
    slope_hi = (offset[-1] - offset[-2]) / B
    shift = np.where(at < centres[0], offset[0] + (at - centres[0]) * slope_lo, shift)
    shift = np.where(at > centres[-1], offset[-1] + (at - centres[-1]) * slope_hi, shift)
    return _moved(starts, shift - shift[0], S)


def _smooth(centres: np.ndarray, lags: np.ndarray, weights: np.ndarray,
            n_cycles: int) -> np.ndarray:
    """Least-squares cubic spline of the lags over cycle number, at the cycle starts."""
    n_int = max(int(n_cycles // KNOT_CYCLES), 1)
    k = 3 if n_cycles >= 8 else 1
    inner = np.linspace(0.0, float(n_cycles), n_int + 1)[1:-1]
    knots = np.r_[[0.0] * (k + 1), inner, [float(n_cycles)] * (k + 1)]
    spline = make_lsq_spline(centres, lags, knots, k=k, w=np.maximum(weights, 1e-6))
    return spline(np.arange(n_cycles + 1, dtype=float))


def track_cycles(signals: Sequence[np.ndarray], fs_hz: float, rpm_guess: float,
                 samples_per_cycle: int, min_cycles: int, search: float = SEARCH,
                 band_top_hz: float | None = None, band_low_hz: float | None = None
                 ) -> Tracking | None:
    """Cycle start times of a record without a pulse, from its vibration (step 2).

    Parameters
    ----------
    signals : sequence of ndarray
        Band-limited vibration of each channel at ``fs_hz`` [Hz], all the same length.
    fs_hz : float
        Sample rate [Hz].
    rpm_guess : float
        The speed given [rev/min].
    samples_per_cycle : int
        Samples per cycle of the comparison (the analysis grid's).
    min_cycles : int
        Fewest whole cycles to track at all (the comparison needs a few; the analysis'
        own minimum is applied to the result by the caller, so that a record shorter
        than it at the speed found is refused rather than judged at the wrong speed).
    search : float
        Half-width of the mean-speed search [-].
    band_top_hz : float, optional
        Band top of the signals [Hz], for the mean-speed spectrum (:func:`comb_speed`).
    band_low_hz : float, optional
        Lowest frequency the band-limited signals hold [Hz]: a record of at least
        :data:`EDGE_MIN_CYCLES` cycles is then tracked, and its cycles kept, only from
        :data:`EDGE_PERIODS` of its period after the start to as long before the end.
        None tracks the whole record.

    Returns
    -------
    Tracking or None
        None when the record shows no engine comb (line fraction below
        :data:`MIN_LINE_FRACTION`) or fewer than ``min_cycles`` cycles: the given speed
        is then kept.
    """
    rpm, line_fraction = comb_speed(signals, fs_hz, rpm_guess, search, band_top_hz)
    if line_fraction < MIN_LINE_FRACTION:
        return None
    duration = signals[0].size / fs_hz
    period = CYCLE_SECONDS_RPM / rpm
    lo, hi = 0.0, duration - 1.0 / fs_hz      # the span whose cycles are tracked
    edge_s = EDGE_PERIODS / band_low_hz if band_low_hz else 0.0
    if edge_s > 0.0 and (hi - 2.0 * edge_s) / period >= EDGE_MIN_CYCLES:
        lo, hi = edge_s, hi - edge_s
    n_cycles = int(math.floor((hi - lo) / period))
    if n_cycles < min_cycles:
        return None
    S = int(samples_per_cycle)
    dt = period / S
    starts = lo + np.arange(n_cycles + 1) * period
    max_lag = max(int(MAX_LAG_FRACTION * S), 2)
    idx = np.arange(signals[0].size) / fs_hz
    if n_cycles >= BLOCK_MIN_BLOCKS * BLOCK_CYCLES:
        starts = _inside(_block_timing(signals, idx, starts, S), lo, hi)
        n_cycles = starts.size - 1
        if n_cycles < min_cycles:
            return None
    iterations = 0
    for iterations in range(1, MAX_ITERATIONS + 1):   # noqa: B007 - kept for the result
        cycles = _sample(signals, idx, starts, S)
        lags, peak = _cycle_lags(cycles, max_lag)
        step = _smooth(np.arange(n_cycles) + 0.5, lags, np.clip(peak, 0.0, None), n_cycles)
        # a common shift is only the (unknown) phase: anchor the first start, so that a
        # record of whole cycles keeps them all
        step -= step[0]
        starts = _inside(_moved(starts, step, S), lo, hi)
        n_cycles = starts.size - 1
        if n_cycles < min_cycles:
            return None
        if float(np.max(np.abs(step))) < CONVERGED_SAMPLES:
            break
    cycles = _sample(signals, idx, starts, S)
    _, peak = _cycle_lags(cycles, max_lag)
    mean_rpm = CYCLE_SECONDS_RPM * n_cycles / float(starts[-1] - starts[0])
    given = starts[0] + np.arange(n_cycles + 1) * (CYCLE_SECONDS_RPM / rpm_guess)
    shift = float(np.max(np.abs(starts - given))) / dt
    return Tracking(rpm=mean_rpm, starts_s=starts, line_fraction=line_fraction,
                    correlation=float(np.mean(peak)), max_shift_samples=shift,
                    iterations=iterations)

