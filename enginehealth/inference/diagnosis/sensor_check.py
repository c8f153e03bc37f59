"""Sensor checks before judgement: is this channel measuring the engine at all?

A dead, flat or disconnected sensor reads as a very quiet - that is, healthy - engine, and
a clipped one under-states the level. Each check below is one function returning ``None``
when the channel passes and a one-line reason when it does not; :func:`check_channel`
runs those the caller has data for and returns ``"ok"`` or the reasons joined by ``"; "``.
Thresholds are named constants with their reason.

Units: ``raw`` is the channel as recorded, in the unit of ``full_scale`` (ADC codes for a
WAV file, e.g. 32767 for int16; or the physical unit of a declared full scale in the
channel map). Levels (``level_mm_s``, ``baseline_mm_s``) are ISO-band velocity RMS [mm/s].
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from enginehealth.cycle import CYCLE_SECONDS_RPM
from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.synchronous import synchronous_average

#: Flat: a standard deviation below one quantisation step. A working accelerometer chain has
#: a noise floor of several codes and engine vibration of many; less than one step of
#: scatter means the input does not move.
FLAT_MAX_STD_STEPS = 1.0
#: Clipped: at least this many consecutive samples within half a step of full scale. A
#: band-limited peak touching full scale stays there for 1-2 samples (a sine of 64
#: samples per period at 8 bits: 1 sample); a signal beyond the range stays flat.
CLIP_MIN_RUN = 5
#: Implausibly low: below this fraction of the baseline's level (-14 dB). A healthy
#: engine's level changes with load by tens of percent, not by a factor of five.
LOW_LEVEL_RATIO = 0.2
#: Disconnected: the synchronous (engine-order) part below this fraction of the channel's
#: RMS (its power below 9 %) *and* the level below ``DISCONNECTED_LEVEL_RATIO`` of the
#: baseline's. An engine's casing vibration is dominated by engine orders; an open input
#: picks up amplifier noise and hum that do not repeat with the crank.
DISCONNECTED_SYNC_FRACTION = 0.3
DISCONNECTED_LEVEL_RATIO = 0.5
#: Mains pickup: 50/60 Hz and harmonics, away from engine orders, carry more than this
#: fraction of the channel's power above ``MAINS_MIN_HZ``.
MAINS_POWER_FRACTION = 0.5
MAINS_FREQUENCIES_HZ = (50.0, 60.0)
MAINS_MAX_HARMONIC = 20
#: Half-width of a mains line [Hz]: grid frequency stays within +-0.2 Hz; a Hann window
#: spreads a line over +-2 bins, whichever is wider.
MAINS_HALF_WIDTH_HZ = 0.5
#: Power below this frequency (sensor drift, DC) is left out of the mains fraction [Hz].
MAINS_MIN_HZ = 2.0
#: Welch segment of the mains check [s] (bins of 1/8 Hz).
MAINS_SEGMENT_S = 8.0

__all__ = [
    "CLIP_MIN_RUN",
    "DISCONNECTED_LEVEL_RATIO",
    "DISCONNECTED_SYNC_FRACTION",
    "FLAT_MAX_STD_STEPS",
    "LOW_LEVEL_RATIO",
    "MAINS_FREQUENCIES_HZ",
    "MAINS_HALF_WIDTH_HZ",
    "MAINS_MAX_HARMONIC",
    "MAINS_MIN_HZ",
    "MAINS_POWER_FRACTION",
    "check_channel",
    "check_clipped",
    "check_dead",
    "check_disconnected",
    "check_flat",
    "check_low",
    "check_mains",
    "mains_share",
    "quantisation_step",
]


def _values(raw: np.ndarray, what: str) -> np.ndarray:
    x = np.asarray(raw, dtype=float)
    if x.ndim != 1 or x.size < 2:
        raise InputError(f"{what}: expected a 1-D channel of at least 2 samples, "
                         f"got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise InputError(f"{what}: sample {int(np.flatnonzero(~np.isfinite(x))[0])} "
                         f"is not finite")
    return x


def _positive(value: float, name: str, what: str) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0.0):
        raise InputError(f"{what}: {name} must be a finite number > 0, got {value!r}")
    return v


def quantisation_step(raw: np.ndarray, full_scale: float | None = None,
                      bits: int | None = None) -> float:
    """Quantisation step of a channel [unit of ``raw``].

    ``full_scale / 2^(bits - 1)`` when both are given (int16: ``32767 / 32768`` codes),
    else the smallest positive difference between distinct values (0 for a constant).

    Parameters
    ----------
    raw : ndarray
        The channel as recorded.
    full_scale : float, optional
        Value of a full-scale sample.
    bits : int, optional
        ADC resolution [bit].

    Returns
    -------
    float
        The step [unit of ``raw``].
    """
    if full_scale is not None and bits is not None:
        return float(full_scale) / 2.0 ** (int(bits) - 1)
    u = np.unique(np.asarray(raw, dtype=float))
    return float(np.min(np.diff(u))) if u.size > 1 else 0.0


def check_dead(raw: np.ndarray, what: str = "channel") -> str | None:
    """Dead: every sample exactly zero (an unpowered or unplugged digital input).

    Returns
    -------
    str or None
        The reason, or None when the channel passes.
    """
    x = _values(raw, what)
    return f"{what}: dead (all {x.size} samples are zero)" if not np.any(x) else None


def check_flat(raw: np.ndarray, step: float | None = None, what: str = "channel") -> str | None:
    """Flat: standard deviation below ``FLAT_MAX_STD_STEPS`` quantisation steps, or constant.

    Parameters
    ----------
    raw : ndarray
        The channel as recorded.
    step : float, optional
        Quantisation step [unit of ``raw``]; default :func:`quantisation_step` of ``raw``.
    what : str
        Name for the message.

    Returns
    -------
    str or None
        The reason, or None when the channel passes.
    """
    x = _values(raw, what)
    if np.ptp(x) == 0.0:
        return f"{what}: flat (constant at {x[0]:.6g})"
    sd = float(np.std(x))
    q = quantisation_step(x) if step is None else float(step)
    if sd < FLAT_MAX_STD_STEPS * q:
        return f"{what}: flat (std {sd:.3g} below {FLAT_MAX_STD_STEPS:g} quantisation step {q:.3g})"
    return None


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """Length and start of the longest run of True."""
    if not np.any(mask):
        return 0, -1
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    k = int(np.argmax(ends - starts))
    return int(ends[k] - starts[k]), int(starts[k])


def check_clipped(raw: np.ndarray, full_scale: float, step: float | None = None,
                  what: str = "channel") -> str | None:
    """Clipped: a run of ``CLIP_MIN_RUN`` or more samples at +-full scale.

    A sample is at full scale when ``|x| >= full_scale - step / 2``; the check is against
    the channel's *full scale* (int16 WAV: 32767 codes; or the channel map's
    ``full_scale``), never against the record's own maximum, so a channel using 1 % of its
    range is not clipped however flat its tops. A constant channel is left to
    :func:`check_flat`.

    Parameters
    ----------
    raw : ndarray
        The channel as recorded [unit of ``full_scale``].
    full_scale : float
        Value of a full-scale sample (> 0).
    step : float, optional
        Quantisation step; default ``full_scale / 32767`` (16 bit) - pass it for other ADCs.
    what : str
        Name for the message.

    Returns
    -------
    str or None
        The reason, or None when the channel passes.
    """
    x = _values(raw, what)
    fs = _positive(full_scale, "full_scale", what)
    q = fs / 32767.0 if step is None else _positive(step, "step", what)
    if np.ptp(x) == 0.0:
        return None
    at = np.abs(x) >= fs - 0.5 * q
    n, start = _longest_run(at)
    if n >= CLIP_MIN_RUN:
        return (f"{what}: clipped ({n} consecutive samples at full scale {fs:.6g} from sample "
                f"{start}; {int(at.sum())} samples at full scale in all)")
    return None


def check_low(level_mm_s: float, baseline_mm_s: float, what: str = "channel") -> str | None:
    """Implausibly low: level below ``LOW_LEVEL_RATIO`` of the baseline's.

    Parameters
    ----------
    level_mm_s, baseline_mm_s : float
        ISO-band velocity RMS of the channel and of its baseline [mm/s].
    what : str
        Name for the message.

    Returns
    -------
    str or None
        The reason, or None when the channel passes.
    """
    b = _positive(baseline_mm_s, "baseline_mm_s", what)
    v = float(level_mm_s)
    if not (np.isfinite(v) and v >= 0.0):
        raise InputError(f"{what}: level_mm_s must be finite and >= 0, got {level_mm_s!r}")
    if v < LOW_LEVEL_RATIO * b:
        return (f"{what}: implausibly low ({v:.3g} mm/s is {v / b:.2f}x the baseline's "
                f"{b:.3g} mm/s, below {LOW_LEVEL_RATIO:g}x): check the sensor and its mounting")
    return None


def check_disconnected(velocity_grid: np.ndarray, samples_per_cycle: int, baseline_mm_s: float,
                       what: str = "channel") -> str | None:
    """Disconnected: hardly any engine-order content and a level far below the baseline.

    Parameters
    ----------
    velocity_grid : ndarray
        ISO-band velocity on the crank-angle grid [mm/s].
    samples_per_cycle : int
        ``S`` of the grid (multiple of 16).
    baseline_mm_s : float
        The baseline's velocity RMS [mm/s].
    what : str
        Name for the message.

    Returns
    -------
    str or None
        The reason, or None when the channel passes.
    """
    b = _positive(baseline_mm_s, "baseline_mm_s", what)
    avg = synchronous_average(velocity_grid, samples_per_cycle, what)
    if avg.total_rms == 0.0:
        return f"{what}: disconnected (no signal on the grid)"
    frac = avg.sync_rms / avg.total_rms
    if frac < DISCONNECTED_SYNC_FRACTION and avg.total_rms < DISCONNECTED_LEVEL_RATIO * b:
        return (f"{what}: disconnected? (engine-order part {frac:.0%} of the signal, below "
                f"{DISCONNECTED_SYNC_FRACTION:.0%}, and level {avg.total_rms:.3g} mm/s below "
                f"{DISCONNECTED_LEVEL_RATIO:g}x the baseline's {b:.3g} mm/s)")
    return None


#: The mains check's spectrum below the highest mains harmonic is taken on the channel
#: decimated (polyphase FIR, :func:`scipy.signal.resample_poly`) to a rate of at least
#: this many times that harmonic [-] (2: Nyquist; 4 leaves the filter's transition band
#: well above the last mains line).
MAINS_DECIMATION_MARGIN = 4.0
#: Half-length of the decimation filter, in multiples of the decimation factor, and its
#: Kaiser window's beta: power ripple below 1e-4 up to the last mains line, aliases into
#: the mains bands attenuated by more than 90 dB (tests/test_sensor_check.py).
MAINS_FILTER_HALF_LENGTH = 16
MAINS_FILTER_BETA = 8.0


def _mains_decimation(fs: float, segment: int) -> int:
    """Decimation factor of the mains spectrum (1: none): the largest ``q`` with
    ``fs / q >= MAINS_DECIMATION_MARGIN x`` the highest mains line that divides the
    Welch segment and its half (so the decimated segments cover the same seconds)."""
    top = max(MAINS_FREQUENCIES_HZ) * MAINS_MAX_HARMONIC + MAINS_HALF_WIDTH_HZ
    q = int(fs // (MAINS_DECIMATION_MARGIN * top))
    while q > 1 and (segment % q or (segment // 2) % q):
        q -= 1
    return max(q, 1)


def _segment_power(x: np.ndarray, segment: int, fs: float) -> float:
    """Sum over all bins of the Welch density of :func:`mains_share` (Hann segments,
    half overlapping, mean removed per segment) from the samples: by Parseval the
    one-sided bins of a segment sum to ``N sum((w x)^2) / (fs sum w^2)`` exactly."""
    w = signal.get_window("hann", segment)
    starts = range(0, x.size - segment + 1, segment - segment // 2)
    total = 0.0
    for a in starts:
        seg = x[a:a + segment]
        total += float(np.sum((w * (seg - seg.mean())) ** 2))
    return total * segment / (fs * float(np.sum(w ** 2))) / len(starts)


def mains_share(raw: np.ndarray, fs_hz: float, rpm: float, what: str = "channel",
                decimate: bool = True) -> tuple[float, float]:
    """Largest share of the power above :data:`MAINS_MIN_HZ` at 50 or 60 Hz and their
    harmonics away from engine orders [-], and that mains frequency [Hz]
    (:func:`check_mains`).

    The power spectrum is Welch's (Hann segments of :data:`MAINS_SEGMENT_S`, or the whole
    channel when shorter, half overlapping). With ``decimate`` (the default) the bins up
    to the last mains line are those of the channel decimated to a rate a few times that
    line (:data:`MAINS_DECIMATION_MARGIN`; same segments in seconds, so the same bins)
    and the total is the sum over all bins by Parseval from the full-rate samples:
    the share then differs from the full-rate spectrum's by the decimation filter's
    ripple (below 1e-4 of the power) at a third of the cost.

    Parameters
    ----------
    raw : ndarray
        The channel in time [any unit], uniformly sampled.
    fs_hz : float
        Sample rate [Hz].
    rpm : float
        Engine speed [rev/min].
    what : str
        Name for the message.
    decimate : bool
        Decimate before the spectrum (False: the full-rate spectrum).

    Returns
    -------
    (share, mains_hz) : (float, float)
        0 and 0 for a channel without power above :data:`MAINS_MIN_HZ`.
    """
    x = _values(raw, what)
    fs = _positive(fs_hz, "fs_hz", what)
    f_order = _positive(rpm, "rpm", what) / CYCLE_SECONDS_RPM
    # Welch segments of MAINS_SEGMENT_S (0.125 Hz bins, four inside each +-0.5 Hz band):
    # the same band sums as the whole-record periodogram, at a cost that does not grow
    # with the record's length beyond one pass
    segment = min(x.size, int(round(MAINS_SEGMENT_S * fs)))
    q = _mains_decimation(fs, segment) if decimate and segment == int(round(
        MAINS_SEGMENT_S * fs)) else 1
    if q > 1:
        step = segment - segment // 2
        x = x[:(x.size - segment) // step * step + segment]   # the samples Welch uses
        h = signal.firwin(2 * MAINS_FILTER_HALF_LENGTH * q + 1, 1.0 / q,
                          window=("kaiser", MAINS_FILTER_BETA))
        y = signal.resample_poly(x, 1, q, window=h)
        f, p = signal.welch(y, fs=fs / q, window="hann", nperseg=segment // q,
                            noverlap=(segment // 2) // q, detrend="constant",
                            scaling="density")
    else:
        f, p = signal.welch(x, fs=fs, window="hann", nperseg=segment, noverlap=segment // 2,
                            detrend="constant", scaling="density")
    df = float(f[1] - f[0])
    lo = int(np.searchsorted(f, MAINS_MIN_HZ, "left"))
    total = (_segment_power(x, segment, fs) - float(np.sum(p[:lo]))) if q > 1 else \
        float(np.sum(p[lo:]))
    if total <= 0.0:
        return 0.0, 0.0
    half = max(MAINS_HALF_WIDTH_HZ, 2.0 * df)
    best, best_f = 0.0, 0.0
    for fm in MAINS_FREQUENCIES_HZ:
        taken = np.zeros(f.size, dtype=bool)
        for k in range(1, MAINS_MAX_HARMONIC + 1):
            h_hz = k * fm
            if h_hz >= fs / 2.0:
                break
            order = round(h_hz / f_order) * f_order
            if abs(h_hz - order) <= half:
                continue  # an engine order: not attributable to mains
            a = max(int(math.ceil((h_hz - half) / df)), lo)
            b = min(int(math.floor((h_hz + half) / df)) + 1, f.size)
            taken[a:b] = True
        share = float(np.sum(p[taken])) / total
        if share > best:
            best, best_f = share, fm
    return best, best_f


def check_mains(raw: np.ndarray, fs_hz: float, rpm: float, what: str = "channel") -> str | None:
    """Mains pickup: 50/60 Hz and harmonics carry most of the power, not the engine orders.

    The power spectrum (Welch, Hann segments of :data:`MAINS_SEGMENT_S`, or the whole
    channel when shorter) is summed over
    ``+-max(MAINS_HALF_WIDTH_HZ, 2 bins)`` around each harmonic ``k f_mains``
    (``k <= MAINS_MAX_HARMONIC``, below Nyquist) that does not lie within that width of an
    engine order (a multiple of ``rpm / 120`` Hz: at 1500 rpm every 50 Hz harmonic is an
    order, and pickup cannot be told from the engine there). Flagged when the larger of
    the 50 and 60 Hz sums exceeds ``MAINS_POWER_FRACTION`` of the power above
    ``MAINS_MIN_HZ`` (:func:`mains_share`).

    Parameters
    ----------
    raw : ndarray
        The channel in time [any unit], uniformly sampled.
    fs_hz : float
        Sample rate [Hz].
    rpm : float
        Engine speed [rev/min].
    what : str
        Name for the message.

    Returns
    -------
    str or None
        The reason, or None when the channel passes.
    """
    best, best_f = mains_share(raw, fs_hz, rpm, what)
    if best > MAINS_POWER_FRACTION:
        return (f"{what}: mains pickup ({best:.0%} of the power at {best_f:g} Hz and its "
                f"harmonics, not engine orders)")
    return None


def check_channel(raw: np.ndarray, *, what: str = "channel", full_scale: float | None = None,
                  step: float | None = None, fs_hz: float | None = None,
                  rpm: float | None = None, velocity_grid: np.ndarray | None = None,
                  samples_per_cycle: int | None = None,
                  baseline_mm_s: float | None = None) -> str:
    """Run every check the given data allow on one channel.

    Always: dead, flat. With ``full_scale``: clipped. With ``fs_hz`` and ``rpm``: mains.
    With ``velocity_grid``, ``samples_per_cycle`` and ``baseline_mm_s``: disconnected and
    implausibly low (level = RMS of the whole cycles of ``velocity_grid``).

    Parameters
    ----------
    raw : ndarray
        The channel as recorded [unit of ``full_scale``].
    what : str
        Name for the messages (e.g. ``"run1.wav channel 2 (piston_accel_g)"``).
    full_scale, step : float, optional
        Full-scale value and quantisation step [unit of ``raw``].
    fs_hz : float, optional
        Sample rate [Hz].
    rpm : float, optional
        Engine speed [rev/min].
    velocity_grid : ndarray, optional
        ISO-band velocity on the crank-angle grid [mm/s].
    samples_per_cycle : int, optional
        ``S`` of that grid.
    baseline_mm_s : float, optional
        The baseline's velocity RMS [mm/s].

    Returns
    -------
    str
        ``"ok"``, or the reasons joined by ``"; "`` (a dead channel reports only that).
    """
    dead = check_dead(raw, what)
    if dead:
        return dead
    reasons = [check_flat(raw, step, what)]
    if full_scale is not None:
        reasons.append(check_clipped(raw, full_scale, step, what))
    if fs_hz is not None and rpm is not None:
        reasons.append(check_mains(raw, fs_hz, rpm, what))
    if velocity_grid is not None and samples_per_cycle is not None and baseline_mm_s is not None:
        reasons.append(check_disconnected(velocity_grid, samples_per_cycle, baseline_mm_s, what))
        level = float(np.sqrt(np.mean(
            synchronous_average(velocity_grid, samples_per_cycle, what).cycle_rms ** 2)))
        reasons.append(check_low(level, baseline_mm_s, what))
    found = [r for r in reasons if r]
    return "; ".join(found) if found else "ok"
