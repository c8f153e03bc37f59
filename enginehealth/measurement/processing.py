"""From a measured record to ISO-band velocity on a crank-angle grid.

Three steps, each a small function:

1. **Speed** (:func:`measure_speed`). From a reference pulse column when there is one
   (``tdc_pulse``: one pulse per 720-degree cycle at firing TDC; ``rev_pulse``: one per
   revolution at TDC, the first pulse taken as firing TDC, since a once-per-revolution
   mark cannot tell firing from gas-exchange TDC); else from ``--rpm``; else from the
   mean of an ``rpm`` column. A pulse is a rising edge through the midpoint between the
   column's minimum and maximum, timed by linear interpolation between samples. Without
   a pulse, the speed given is only the first guess: order tracking
   (:func:`track_speed`, :mod:`enginehealth.measurement.tracking`) finds the mean speed
   and the start of every cycle from the vibration itself, so that a speed off the one
   typed, or drifting within the record, does not smear the cycle average.
2. **Crank-angle grid** (:func:`crank_grid`). The analysis grid has ``S`` samples per
   720-degree cycle (:func:`analysis_samples_per_cycle`): a multiple of 16, so that every
   45-degree sector holds the same number of samples, with ``S rpm / 120 >= 10240 Hz``,
   above twice the 5036 Hz top of the integration band below, so that nothing aliases
   and the mean square of the ISO-band signal, hence every RMS, is exact on the grid.
   With a pulse the grid is *angle-domain*: between consecutive pulses the crank is
   taken to turn uniformly, so every cycle gets exactly ``S`` samples from firing TDC on,
   whatever the speed fluctuation between cycles. Cycle starts found by order tracking
   are used the same way. Without either the crank angle is *assumed*: firing TDC at the
   first sample and the given speed throughout (a note says so). Without a pulse the
   crank *phase* (where firing TDC is) is unknown either way: the diagnosis estimates it
   against the baseline.
3. **Velocity** (:func:`band_velocities`). Frequency-domain integration,
   ``V(f) = 1000 G(f) A(f) / (j 2 pi f)`` [mm/s from m/s^2] (velocity columns: ``G(f)
   X(f)``), where the gain ``G`` is 1 from the ISO band's lower edge (10 Hz; 2 Hz below
   600 rpm) up to where the vibration meter's band filter passes 3 %
   (:func:`enginehealth.signals.band.iso_band_support_hz`: 4029 Hz) and falls to 0 by
   raised-cosine edges over half the lower edge to it and over 1-1.25 times the upper
   edge (:func:`taper_gain`). The scoring then applies the instrument's band filter (ISO
   2954, :func:`~enginehealth.signals.metrics.band_limit`), and because ``G = 1``
   above 10 Hz wherever that filter passes, the result is the simulated record's
   (below 10 Hz the taper removes what the instrument's roll-off would still pass,
   0.89-0.24 of it from 10 to 5 Hz). The smooth edges keep the filter's impulse
   response short, which is what lets long records be processed in blocks (below). The
   band-limited signal is then evaluated on the grid by cubic (Keys) interpolation from
   an intermediate rate of at least 20 kHz (20 samples per period at 1000 Hz:
   interpolation error below 3e-4 of the amplitude), obtained exactly by zero-padding or
   truncating the spectrum.

Chunked processing
------------------
A record of up to :data:`BLOCK` samples (41 s at 25.6 kHz) is transformed in one piece,
exactly (taken as periodic, like ``band_limit``). A longer one is processed in blocks of
:data:`BLOCK` samples overlapping by :data:`MARGIN` samples on each side (overlap-save):
each block's result is kept only in its core, away from the block's ends, where the
circular wrap of the FFT does not reach (the margin is at least 10 periods of the lowest
frequency kept, :func:`margin_samples`). Memory therefore stays at the record itself plus
a few blocks, whatever its length. Away from the record's ends the blockwise result
equals the whole-record transform to 1e-3 of the RMS
(``tests/test_measurement_processing.py``); at the ends both carry the wrap-around of a
record that is not periodic.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft

from enginehealth.cycle import CYCLE_DEG, CYCLE_SECONDS_RPM
from enginehealth.errors import InputError
from enginehealth.measurement import tracking
from enginehealth.measurement.records import Record
from enginehealth.measurement.validate import MIN_CYCLES, require_cycles, rows_text
from enginehealth.signals.band import ISO_BAND_HIGH_HZ, iso_band_hz, iso_band_support_hz

#: Lowest sample rate of the analysis grid [Hz] (above twice the integration band's top,
#: 1.25 x 4029 Hz: the span the instrument's band filter passes).
ANALYSIS_MIN_FS_HZ = 10240.0
#: Samples per FFT block, and the overlap kept away from each block end.
BLOCK = 1 << 20
MARGIN = 1 << 16
#: The smooth band of the integration reaches from ``TAPER_LOW`` times the ISO band's
#: lower edge to ``TAPER_HIGH`` times its upper edge (see :func:`taper_band_hz`).
TAPER_LOW = 0.5
TAPER_HIGH = 1.25
#: Periods of the lowest kept frequency in each block margin (see :func:`margin_samples`).
MARGIN_PERIODS = 10.0
#: Lowest rate [Hz] the band-limited signal is interpolated from.
MIN_INTERP_RATE_HZ = 20_000.0
#: A pulse interval more than this fraction away from the median is refused.
PULSE_TOLERANCE = 0.2
#: Speed fluctuation (max - min over mean) above which a note is added [-].
SPEED_VARIATION_NOTE = 0.02
#: Measured and given speeds further apart than this give a warning [-].
SPEED_CROSS_CHECK = 0.02
#: Measured speeds are rounded to this step [rev/min] (the model baseline's speed).
RPM_STEP = 0.1
#: FFT worker threads.
WORKERS = 2
#: Positions interpolated at a time: the weights and gathered samples of a chunk (a few
#: hundred kB) stay in the processor's cache, three times faster than the whole block at
#: once and the same arithmetic, element by element.
KEYS_CHUNK = 1 << 13

__all__ = [
    "ANALYSIS_MIN_FS_HZ",
    "BLOCK",
    "MARGIN",
    "Analysed",
    "Grid",
    "Speed",
    "analyse_record",
    "analysis_samples_per_cycle",
    "band_transform",
    "band_velocities",
    "band_velocity",
    "crank_grid",
    "measure_speed",
    "pulse_edges",
    "resample_periodic",
    "track_speed",
]


def analysis_samples_per_cycle(rpm: float) -> int:
    """Samples per 720-degree cycle of the analysis grid at ``rpm`` [rev/min].

    The smallest multiple of 16 with ``S * rpm / 120 >= ANALYSIS_MIN_FS_HZ`` (768 at
    1600 rpm: 10240 Hz, 0.94 degrees per sample).
    """
    if not rpm > 0:
        raise InputError(f"engine speed must be > 0 rpm, got {rpm!r}")
    return 16 * math.ceil(ANALYSIS_MIN_FS_HZ * CYCLE_SECONDS_RPM / rpm / 16.0)


# --------------------------------------------------------------------------------------
# speed
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Speed:
    """The engine speed of a record and where it came from.

    Attributes
    ----------
    rpm : float
        Mean crank speed [rev/min] used for the analysis.
    source : str
        ``"tdc_pulse"``, ``"rev_pulse"``, ``"--rpm"`` or ``"rpm column"``.
    edges_s : ndarray or None
        Pulse times [s from the first sample], None without a pulse column.
    pulses_per_cycle : int
        1 (``tdc_pulse``, or cycle starts found by order tracking) or 2 (``rev_pulse``);
        0 without either.
    notes, warnings : tuple of str
        For the report.
    tracked : bool
        The edges are cycle starts found by order tracking
        (:mod:`enginehealth.measurement.tracking`), not pulses: they time the cycles but
        do not say where firing TDC is.
    told : bool
        The speed was only told (``--rpm``), not measured (a pulse, an ``rpm`` column: a
        tachometer's reading): without a pulse, order tracking must then find the
        engine's comb of cycle harmonics at it (:func:`track_speed`).
    confirmed : bool
        False when a told speed is not what the record's vibration shows
        (:func:`track_speed`): the grid is then at a speed the engine may not have run
        at, and the diagnosis withholds its verdicts.
    shown_rpm : float or None
        With ``confirmed`` False: the speed of the comb of cycle harmonics the vibration
        shows instead [rev/min], when it shows one.
    doubt : str
        With ``confirmed`` False: why (the record shows no comb near the told speed, or
        a stronger one at another speed).
    """

    rpm: float
    source: str
    edges_s: np.ndarray | None = None
    pulses_per_cycle: int = 0
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    tracked: bool = False
    told: bool = False
    confirmed: bool = True
    shown_rpm: float | None = None
    doubt: str = ""


#: The told speed is also checked against the strongest comb within this fraction of it
#: [-]: a comb of lines at another speed (1600 rpm under a --rpm 1200) outranks a few
#: chance coincidences near the told one (37 % of the harmonics of a 1230 rpm comb fell
#: on a 1600 rpm record's dense lines, and order tracking "timed" it at 1082-1327 rpm).
#: Within 0.6-1.4x: the combs at half and twice the speed lie outside (their gaps fall
#: on the engine's lines anyway, :mod:`enginehealth.measurement.tracking`).
SPEED_CHECK_SEARCH = 0.4


def pulse_edges(values: np.ndarray, fs_hz: float, where: str = "record",
                column: str = "pulse") -> np.ndarray:
    """Times of the rising edges of a pulse signal [s from the first sample].

    The threshold is the midpoint between the signal's minimum and maximum; each edge is
    timed by linear interpolation between the samples either side of it.

    Raises
    ------
    InputError
        A flat signal (no pulses).
    """
    lo, hi = float(np.min(values)), float(np.max(values))
    if not hi > lo:
        raise InputError(f"{where}: column {column} is constant: no pulse found")
    thr = 0.5 * (lo + hi)
    above = values >= thr
    i = np.flatnonzero(~above[:-1] & above[1:]) + 1
    v0, v1 = values[i - 1], values[i]
    return (i - 1 + (thr - v0) / (v1 - v0)) / fs_hz


def _check_pulses(edges: np.ndarray, record: Record, column: str, per_cycle: int) -> None:
    where = record.path
    if edges.size < per_cycle + 1:
        raise InputError(f"{where}: column {column}: {edges.size} pulse(s) found; a complete "
                         f"cycle needs {per_cycle + 1}, and the analysis at least "
                         f"{MIN_CYCLES} cycles")
    d = np.diff(edges)
    med = float(np.median(d))
    bad = np.flatnonzero(np.abs(d / med - 1.0) > PULSE_TOLERANCE)
    if bad.size:
        k = int(bad[0])
        row = int(round(edges[k + 1] * record.fs_hz)) + 1
        raise InputError(
            f"{where}: column {column}: the pulse at {rows_text([row], record.lines)} comes "
            f"{d[k]:.6g} s after the one before, against a median interval of {med:.6g} s "
            f"(more than {PULSE_TOLERANCE:.0%} off): a missing or extra pulse?")


#: Range of a believable mean of an ``rpm`` column [rev/min]: the command line's sanity
#: range of ``--rpm``; a column outside it (0, negative, 1e6) is refused, ``--rpm`` or not.
RPM_COLUMN_RANGE = (1.0, 20_000.0)


def _rpm_column_mean(values: np.ndarray, where: str) -> float:
    mean = float(np.mean(values))
    lo, hi = RPM_COLUMN_RANGE
    if not lo <= mean <= hi:  # NaN fails too
        raise InputError(f"{where}: column rpm: mean speed {mean:g} rpm is impossible for "
                         f"an engine speed (allowed {lo:g} to {hi:g} rpm): a wrong column or "
                         "unit?")
    return mean


def measure_speed(record: Record, rpm: float | None = None) -> Speed:
    """The record's engine speed (module docstring, step 1).

    Parameters
    ----------
    record : Record
        The measured record.
    rpm : float, optional
        Speed given by the user [rev/min]; without a pulse column it is used as is, with
        one it is only cross-checked (a warning when more than 2 % off). An ``rpm``
        column is always checked (its mean within :data:`RPM_COLUMN_RANGE`) and, with
        ``rpm``, cross-checked the same way (a warning; ``rpm`` is used).

    Raises
    ------
    InputError
        No way to know the speed, an irregular pulse train, or an impossible ``rpm``
        column.
    """
    notes: list[str] = []
    warns: list[str] = []
    where = record.path
    pulse = record.find("pulse")
    rpm_col = record.find("rpm")
    if pulse is not None:
        column, per_cycle = pulse.spec.column, pulse.spec.pulses_per_cycle
        edges = pulse_edges(pulse.values, record.fs_hz, where, column)
        _check_pulses(edges, record, column, per_cycle)
        n_cycles = (edges.size - 1) // per_cycle
        span = edges[n_cycles * per_cycle] - edges[0]
        measured = CYCLE_SECONDS_RPM * n_cycles / span
        per_interval = CYCLE_SECONDS_RPM / (per_cycle * np.diff(edges[:n_cycles * per_cycle + 1]))
        variation = (per_interval.max() - per_interval.min()) / measured
        used = round(measured / RPM_STEP) * RPM_STEP
        notes.append(f"{where}: speed {used:g} rpm from {column} (mean over {n_cycles} "
                     f"cycles); crank angle from the pulses by angle-domain resampling")
        if per_cycle == 2:
            notes.append(f"{where}: {column} marks every TDC; the first pulse is taken as "
                         "firing TDC (a once-per-revolution pulse cannot tell firing from "
                         "gas-exchange TDC: use tdc_pulse from the camshaft to be sure)")
        if variation > SPEED_VARIATION_NOTE:
            notes.append(f"{where}: the speed varies by {variation:.1%} between pulses "
                         f"({per_interval.min():.1f}-{per_interval.max():.1f} rpm)")
        if rpm is not None and abs(rpm / used - 1.0) > SPEED_CROSS_CHECK:
            warns.append(f"{where}: --rpm {rpm:g} differs from the speed measured by "
                         f"{column}, {used:g} rpm, by {abs(rpm / used - 1.0):.1%}; the "
                         "measured speed is used")
        return Speed(used, column, edges, per_cycle, tuple(notes), tuple(warns))
    col_mean = _rpm_column_mean(rpm_col.values, where) if rpm_col is not None else None
    if rpm is not None:
        if col_mean is not None:
            notes.append(f"{where}: --rpm {rpm:g} is used instead of the rpm column (mean "
                         f"{col_mean:.1f} rpm)")
            if abs(rpm / col_mean - 1.0) > SPEED_CROSS_CHECK:
                warns.append(f"{where}: --rpm {rpm:g} differs from the mean of the rpm column, "
                             f"{col_mean:.1f} rpm, by {abs(rpm / col_mean - 1.0):.1%}; --rpm "
                             "is used")
        return Speed(float(rpm), "--rpm", None, 0, tuple(notes), tuple(warns), told=True)
    if rpm_col is not None and col_mean is not None:
        v = rpm_col.values
        mean = col_mean
        used = round(mean / RPM_STEP) * RPM_STEP
        variation = float(v.max() - v.min()) / mean
        notes.append(f"{where}: speed {used:g} rpm, the mean of the rpm column")
        if variation > SPEED_VARIATION_NOTE:
            notes.append(f"{where}: the rpm column varies by {variation:.1%} "
                         f"({v.min():.1f}-{v.max():.1f} rpm)")
        return Speed(used, "rpm column", None, 0, tuple(notes), ())
    raise InputError(f"{where}: no engine speed: give --rpm, or add an 'rpm' column or a "
                     "'tdc_pulse' / 'rev_pulse' column")


# --------------------------------------------------------------------------------------
# crank-angle grid
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Grid:
    """Where the analysis samples fall in the record.

    Attributes
    ----------
    positions : ndarray
        Fractional source-sample index of every analysis sample (increasing).
    samples_per_cycle : int
        Analysis samples per 720-degree cycle; sample ``k`` is at crank angle
        ``(k * 720 / samples_per_cycle) mod 720`` [deg].
    n_cycles : int
        Complete cycles on the grid.
    start_s : float
        Time of the first analysis sample (firing TDC) after the record's first sample [s].
    notes : tuple of str
        For the report.
    """

    positions: np.ndarray
    samples_per_cycle: int
    n_cycles: int
    start_s: float
    notes: tuple[str, ...] = ()

    @property
    def crank_deg(self) -> np.ndarray:
        """Crank angle of each analysis sample [deg], 0 <= angle < 720."""
        k = np.arange(self.positions.size) % self.samples_per_cycle
        return k * (CYCLE_DEG / self.samples_per_cycle)


#: A record of at least this many complete cycles is judged on the largest number of them
#: with no prime factor above 11 (:func:`fast_cycle_count`): the diagnosis transforms the
#: whole grid, and a count with a large prime factor makes every transform several times
#: slower (7989 cycles = 3 x 2663: the 10-minute benchmark record's diagnosis took 36 s,
#: 14 s with 8000). It leaves at most 4.3 % of the cycles (2.2 % beyond 1000, 1.6 %
#: beyond 5000); shorter records (the detection corpus) keep every cycle.
FAST_MIN_CYCLES = 200
FAST_PRIMES = (2, 3, 5, 7, 11)


def fast_cycle_count(n_cycles: int) -> int:
    """The cycles a grid keeps of ``n_cycles`` complete ones: all below
    :data:`FAST_MIN_CYCLES`, else the largest count whose prime factors are all in
    :data:`FAST_PRIMES` (the radices of the FFT)."""
    if n_cycles < FAST_MIN_CYCLES:
        return n_cycles
    for m in range(n_cycles, 0, -1):
        r = m
        for q in FAST_PRIMES:
            while r % q == 0:
                r //= q
        if r == 1:
            return m
    return n_cycles


def _fewer_note(path: str, n_complete: int, n_cycles: int) -> tuple[str, ...]:
    if n_cycles == n_complete:
        return ()
    return (f"{path}: {n_cycles} of the {n_complete} complete cycles are judged (a count "
            "with small prime factors keeps the whole-record transforms fast)",)


def crank_grid(record: Record, speed: Speed, samples_per_cycle: int) -> Grid:
    """The analysis grid of a record (module docstring, step 2).

    Raises
    ------
    InputError
        Fewer than ``MIN_CYCLES`` complete cycles.
    """
    fs = record.fs_hz
    S = int(samples_per_cycle)
    if speed.edges_s is not None:
        P = speed.pulses_per_cycle
        if S % P:
            raise InputError(f"samples per cycle {S} is not a multiple of {P}")
        n_complete = (speed.edges_s.size - 1) // P
        require_cycles(n_complete, record.path, speed.rpm)
        n_cycles = fast_cycle_count(n_complete)
        e = speed.edges_s[:n_cycles * P + 1] * fs
        frac = np.arange(S // P) / (S // P)
        positions = (e[:-1, None] + frac[None, :] * np.diff(e)[:, None]).ravel()
        start = float(speed.edges_s[0])
        tail = record.duration_s - float(speed.edges_s[n_cycles * P])
        first = "the first cycle found by order tracking" if speed.tracked else \
            "the first pulse"
        notes = (f"{record.path}: {n_cycles} complete cycles from {first} at "
                 f"{start:.4f} s; {start:.3f} s before it and {max(tail, 0.0):.3f} s after "
                 "the last complete cycle are not used",)
        return Grid(positions, S, n_cycles, start,
                    notes + _fewer_note(record.path, n_complete, n_cycles))
    cycles = record.duration_s * speed.rpm / CYCLE_SECONDS_RPM
    n_complete = int(math.floor(cycles + 1e-9))
    require_cycles(n_complete, record.path, speed.rpm)
    n_cycles = fast_cycle_count(n_complete)
    fs_a = S * speed.rpm / CYCLE_SECONDS_RPM
    positions = np.arange(n_cycles * S) * (fs / fs_a)
    notes = (f"{record.path}: no tdc_pulse / rev_pulse column, so the crank angle is "
             "assumed: firing TDC at the first sample and constant speed; the sector "
             "results hold only if that is so",)
    return Grid(positions, S, n_cycles, 0.0,
                notes + _fewer_note(record.path, n_complete, n_cycles))


# --------------------------------------------------------------------------------------
# velocity in the ISO band
# --------------------------------------------------------------------------------------

def _blocks(n: int, block: int, margin: int) -> list[tuple[int, int, int, int]]:
    """(data start, data length, core start, core end) of each block."""
    if n <= block:
        return [(0, n, 0, n)]
    if block <= 2 * margin:
        raise InputError(f"block {block} must exceed twice the margin {margin}")
    plan = []
    c0 = 0
    while c0 < n:
        ds = max(0, c0 - margin)
        if ds + block >= n:
            ds, c1 = n - block, n
        else:
            c1 = ds + block - margin
        plan.append((ds, block, c0, c1))
        c0 = c1
    return plan


def _cubic_weights(q: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices (4, k) and weights (4, k) of Keys cubic convolution (a = -1/2) at
    positions ``q`` of periodic samples of length ``n``."""
    i = np.floor(q).astype(np.intp)
    s = q - i
    s2 = s * s
    s3 = s2 * s
    w = np.empty((4, q.size))
    w[0] = -0.5 * s3 + s2 - 0.5 * s
    w[1] = 1.5 * s3 - 2.5 * s2 + 1.0
    w[2] = -1.5 * s3 + 2.0 * s2 + 0.5 * s
    w[3] = 0.5 * s3 - 0.5 * s2
    idx = np.add.outer(np.arange(-1, 3, dtype=np.intp), i)
    # periodic wrap: comparisons instead of an integer modulo of every index (a division
    # each), then the modulo only if something still lies more than one period out
    idx[idx < 0] += n
    idx[idx >= n] -= n
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        np.mod(idx, n, out=idx)
    return idx, w


def _cubic(y: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Keys cubic convolution (a = -1/2) of periodic samples ``y`` at positions ``q``."""
    idx, w = _cubic_weights(q, y.size)
    return np.einsum("kj,kj->j", y[idx], w)


def taper_band_hz(rpm: float) -> tuple[float, float, float, float]:
    """Edges [Hz] of the smooth band kept by :func:`band_velocity`: zero below ``a``, a
    raised-cosine rise to 1 at ``b`` (the ISO band's lower edge), 1 up to ``c`` (its upper
    edge), a raised-cosine fall to zero at ``d``."""
    lo = iso_band_hz(rpm)[0]
    hi = iso_band_support_hz(rpm)[1]
    return TAPER_LOW * lo, lo, hi, TAPER_HIGH * hi


def taper_gain(f: np.ndarray, rpm: float) -> np.ndarray:
    """Gain [-] of the smooth band of :func:`taper_band_hz` at frequencies ``f`` [Hz]."""
    a, b, c, d = taper_band_hz(rpm)
    g = np.zeros(f.shape)
    g[(f >= b) & (f <= c)] = 1.0
    rise = (f > a) & (f < b)
    g[rise] = 0.5 - 0.5 * np.cos(np.pi * (f[rise] - a) / (b - a))
    fall = (f > c) & (f < d)
    g[fall] = 0.5 + 0.5 * np.cos(np.pi * (f[fall] - c) / (d - c))
    return g


def margin_samples(fs_hz: float, rpm: float, margin: int = MARGIN) -> int:
    """Overlap kept from each block end [samples]: at least ``margin`` and
    :data:`MARGIN_PERIODS` periods of the lower taper edge."""
    a = taper_band_hz(rpm)[0]
    return max(int(margin), int(math.ceil(MARGIN_PERIODS / a * fs_hz)))


def _band_bins(length: int, fs_hz: float, rpm: float) -> tuple[int, int]:
    a, _, _, d = taper_band_hz(rpm)
    k_lo = int(math.floor(a * length / fs_hz)) + 1
    k_hi = int(math.ceil(d * length / fs_hz)) - 1
    return max(k_lo, 1), min(k_hi, (length - 1) // 2)


def band_velocity(values: np.ndarray, quantity: str, fs_hz: float, rpm: float,
                  positions: np.ndarray, block: int = BLOCK, margin: int = MARGIN
                  ) -> np.ndarray:
    """ISO-band velocity [mm/s] of one channel at fractional sample ``positions``.

    Parameters
    ----------
    values : ndarray, shape (n,)
        Acceleration [m/s^2] (``quantity="accel"``) or velocity [mm/s] (``"velocity"``),
        uniformly sampled at ``fs_hz``.
    quantity : str
        ``"accel"`` or ``"velocity"``.
    fs_hz : float
        Sample rate [Hz].
    rpm : float
        Crank speed [rev/min]; selects the band.
    positions : ndarray
        Increasing fractional sample indices at which to evaluate the velocity.
    block, margin : int
        Block length and overlap [samples] (module docstring).

    Returns
    -------
    ndarray, same shape as ``positions``
        Velocity [mm/s] in the smooth band of :func:`taper_band_hz` (1 over the ISO band).
    """
    return band_velocities([(values, quantity)], fs_hz, rpm, positions, block, margin)[0]


def band_velocities(channels: Sequence[tuple[np.ndarray, str]], fs_hz: float, rpm: float,
                    positions: np.ndarray, block: int = BLOCK, margin: int = MARGIN
                    ) -> list[np.ndarray]:
    """:func:`band_velocity` of several channels of one record at once.

    The channels share the block plan and the interpolation weights, and each block's
    transforms run over all channels together (threaded across channels).

    Parameters
    ----------
    channels : sequence of (ndarray, str)
        Samples of each channel, all of the same length, and their quantity
        (``"accel"`` [m/s^2] or ``"velocity"`` [mm/s]).
    fs_hz, rpm, positions, block, margin
        As for :func:`band_velocity`.

    Returns
    -------
    list of ndarray
        Velocity [mm/s] of each channel at ``positions``.
    """
    for _, quantity in channels:
        if quantity not in ("accel", "velocity"):
            raise InputError(f"band_velocity: quantity must be 'accel' or 'velocity', "
                             f"got {quantity!r}")
    n = channels[0][0].size
    nc = len(channels)
    out = np.empty((nc, positions.size))
    margin = margin_samples(fs_hz, rpm, margin)
    plan = _blocks(n, max(block, 4 * margin), margin)
    buf = np.empty((nc, plan[0][1]))
    for b, (ds, length, c0, c1) in enumerate(plan):
        a = int(np.searchsorted(positions, c0, "left"))
        z = positions.size if b == len(plan) - 1 else int(np.searchsorted(positions, c1,
                                                                           "left"))
        if z <= a:
            continue
        for k, (values, _) in enumerate(channels):
            buf[k, :length] = values[ds:ds + length]
        X = sfft.rfft(buf[:, :length], axis=-1, workers=WORKERS)
        k_lo, k_hi = _band_bins(length, fs_hz, rpm)
        f = np.arange(k_lo, k_hi + 1, dtype=float)
        f *= fs_hz / length
        gain = taper_gain(f, rpm)
        # intermediate length: >= MIN_INTERP_RATE_HZ and holding the whole band
        m = max(int(math.ceil(length * MIN_INTERP_RATE_HZ / fs_hz)), 2 * k_hi + 2)
        m = sfft.next_fast_len(m, real=True)
        Y = np.zeros((nc, m // 2 + 1), dtype=complex)
        for k, (_, quantity) in enumerate(channels):  # in place: no band-sized temporaries
            band = Y[k, k_lo:k_hi + 1]
            band[:] = X[k, k_lo:k_hi + 1]
            band *= gain
            if quantity == "accel":  # V = 1000 G A / (j 2 pi f)
                band *= 1000.0 / (2j * np.pi)
                band /= f
        del X, f, gain
        y = sfft.irfft(Y, n=m, axis=-1, workers=WORKERS)
        y *= m / length
        scale = m / length
        for c0 in range(a, z, KEYS_CHUNK):   # chunks: the temporaries stay in cache
            c1 = min(c0 + KEYS_CHUNK, z)
            idx, w = _cubic_weights((positions[c0:c1] - ds) * scale, m)
            for k in range(nc):
                out[k, c0:c1] = np.einsum("kj,kj->j", y[k][idx], w)
    return list(out)


def band_transform(x: np.ndarray, fs_hz: float, rpm: float, power: int) -> np.ndarray:
    """Multiply the integration band of a record (:func:`taper_gain`) by ``(j 2 pi f) **
    power``.

    ``power = 1`` turns velocity [mm/s] into acceleration [mm/s^2], ``-1`` into
    displacement [mm]; the record is taken as periodic.
    """
    X = np.fft.rfft(x)
    f = np.fft.rfftfreq(x.size, 1.0 / fs_hz)
    gain = taper_gain(f, rpm)
    keep = gain > 0.0
    Y = np.zeros_like(X)
    Y[keep] = X[keep] * gain[keep] * (2j * np.pi * f[keep]) ** power
    return np.fft.irfft(Y, n=x.size)


def resample_periodic(x: np.ndarray, n_out: int, fs_hz: float, rpm: float | None = None
                      ) -> np.ndarray:
    """Resample a periodic record (whole cycles) to ``n_out`` samples over the same span.

    Exact for a band-limited periodic signal: the spectrum is truncated (or zero-padded)
    below both Nyquist frequencies. With ``rpm`` the result is also limited to the
    integration band of a measured record (:func:`taper_gain`), so that a model baseline
    and a record carry the same band.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Samples over whole periods at ``fs_hz`` [Hz].
    n_out : int
        Samples of the result over the same span.
    fs_hz : float
        Sample rate of ``x`` [Hz].
    rpm : float, optional
        Selects the ISO band; None keeps DC and everything below the Nyquist limits.
    """
    n = x.size
    X = np.fft.rfft(x)
    keep = min(n, n_out) // 2          # bins strictly below both Nyquist frequencies
    if min(n, n_out) % 2:
        keep += 1
    Y = np.zeros(n_out // 2 + 1, dtype=complex)
    Y[:keep] = X[:keep]
    if rpm is not None:
        Y *= taper_gain(np.arange(Y.size) * (fs_hz / n), rpm)
    return np.fft.irfft(Y, n=n_out) * (n_out / n)


# --------------------------------------------------------------------------------------
# the whole record
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Analysed:
    """A record as ISO-band velocity on its crank-angle grid.

    Attributes
    ----------
    path : str
        Source file.
    rpm : float
        Crank speed [rev/min].
    fs_hz : float
        Analysis sample rate ``samples_per_cycle * rpm / 120`` [Hz].
    samples_per_cycle : int
        Samples per 720-degree cycle.
    n_cycles : int
        Complete cycles.
    velocity_mm_s : dict[str, ndarray]
        ISO-band velocity [mm/s] of each measured component.
    crank_deg : ndarray
        Crank angle of each sample [deg].
    speed : Speed
        How the speed was found.
    source_fs_hz : float
        The record's own sample rate [Hz].
    start_s : float
        Time of the first analysis sample in the record [s from its first sample].
    columns : dict[str, str]
        Component -> the record's column.
    notes, warnings : tuple of str
        For the report.
    """

    path: str
    rpm: float
    fs_hz: float
    samples_per_cycle: int
    n_cycles: int
    velocity_mm_s: dict[str, np.ndarray]
    crank_deg: np.ndarray
    speed: Speed
    source_fs_hz: float
    start_s: float
    columns: dict[str, str]
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()


#: The order-tracking comparison runs on the band-limited vibration at this many times
#: the analysis rate (linear interpolation between its samples then errs by < 3 % of
#: the amplitude at the band's top: enough to time a cycle, never used for a level).
TRACKING_OVERSAMPLING = 4
#: Fewest cycles order tracking compares (a record with fewer than ``MIN_CYCLES`` at the
#: speed found is then refused by the grid, not judged at a speed it does not run at).
TRACKING_MIN_CYCLES = 3


def track_speed(record: Record, speed: Speed, samples_per_cycle: int,
                block: int = BLOCK, margin: int = MARGIN) -> Speed:
    """The speed of a record without a pulse, corrected by order tracking.

    The record's band-limited vibration (all channels) gives the mean speed and the
    start of every cycle (:func:`enginehealth.measurement.tracking.track_cycles`);
    they replace ``speed`` when they move some cycle start by more than
    :data:`~enginehealth.measurement.tracking.ADOPT_SAMPLES` analysis samples from the
    constant given speed. Otherwise, and when the vibration shows no cycle-periodic
    content, ``speed`` is returned unchanged (with a note saying why). A speed only told
    (``Speed.told``, e.g. ``--rpm``) that the record does not show - no comb
    within ``tracking.SEARCH`` of it, or a stronger comb at another speed
    (:data:`SPEED_CHECK_SEARCH`) - is returned unchanged with ``confirmed=False`` and a
    warning naming the speed the vibration shows, if any.
    """
    return _tracked(record, speed, samples_per_cycle, block, margin)[0]


def _tracked(record: Record, speed: Speed, samples_per_cycle: int, block: int, margin: int
             ) -> tuple[Speed, list[np.ndarray] | None]:
    """:func:`track_speed`, and the band-limited vibration it compared (at
    :data:`TRACKING_OVERSAMPLING` times the analysis rate from the record's first
    sample; None when no tracking ran). When the constant speed is kept, every
    ``TRACKING_OVERSAMPLING``-th sample of it is the analysis grid's velocity itself:
    the same positions (``4 k step / 4 = k step`` exactly in binary floating point),
    the same blocks, the same arithmetic."""
    if speed.edges_s is not None or not record.vibration:
        return speed, None
    where = record.path
    S = int(samples_per_cycle)
    fs_w = TRACKING_OVERSAMPLING * S * speed.rpm / CYCLE_SECONDS_RPM
    positions = np.arange(0.0, record.n_samples - 1.0, record.fs_hz / fs_w)
    signals = band_velocities([(ch.values, ch.spec.quantity or "") for ch in record.vibration],
                              record.fs_hz, speed.rpm, positions, block, margin)
    band = taper_band_hz(speed.rpm)
    found = tracking.track_cycles(signals, fs_w, speed.rpm, S, TRACKING_MIN_CYCLES,
                                  band_top_hz=band[3], band_low_hz=band[0])
    if speed.told:
        doubt, shown = _speed_doubt(signals, fs_w, speed, found, band[3])
        if doubt:
            return dataclasses.replace(speed, confirmed=False, shown_rpm=shown, doubt=doubt,
                                       warnings=speed.warnings + (
                f"{where}: speed not confirmed: {doubt}; the verdicts against the baseline "
                f"are withheld (not judged: speed not confirmed); give the speed the engine "
                "ran at, or record with a tdc_pulse",)), signals
    if found is None:
        return dataclasses.replace(speed, notes=speed.notes + (
            f"{where}: order tracking found no cycle-periodic vibration within "
            f"{tracking.SEARCH:.0%} of {speed.rpm:g} rpm; the constant speed "
            f"{speed.rpm:g} rpm ({speed.source}) is used",)), signals
    if found.max_shift_samples <= tracking.ADOPT_SAMPLES:
        return dataclasses.replace(speed, notes=speed.notes + (
            f"{where}: order tracking confirms a constant {speed.rpm:g} rpm "
            f"({speed.source}; cycle starts "
            f"within {found.max_shift_samples:.2f} samples of it)",)), signals
    # the edges are times at the working rate's clock: the same seconds as the record's
    used = round(found.rpm / RPM_STEP) * RPM_STEP
    per_cycle = CYCLE_SECONDS_RPM / np.diff(found.starts_s)
    notes = list(speed.notes)
    warns = list(speed.warnings)
    notes.append(f"{where}: speed {used:g} rpm and the timing of each cycle from the "
                 f"vibration by order tracking ({found.starts_s.size - 1} cycles, "
                 f"{found.line_fraction:.0%} of the harmonics are lines, cycle correlation "
                 f"{found.correlation:.2f}); crank angle by angle-domain resampling between "
                 "the cycle starts")
    variation = float(per_cycle.max() - per_cycle.min()) / found.rpm
    if variation > SPEED_VARIATION_NOTE:
        notes.append(f"{where}: the speed varies by {variation:.1%} over the record "
                     f"({per_cycle.min():.1f}-{per_cycle.max():.1f} rpm, order tracking)")
    if abs(speed.rpm / used - 1.0) > SPEED_CROSS_CHECK:
        off = abs(speed.rpm / used - 1.0)
        warns.append(f"{where}: the vibration shows {used:g} rpm, {off:.1%} from the "
                     f"{speed.rpm:g} rpm given ({speed.source}); the measured speed is used")
    return Speed(used, f"order tracking ({speed.source} {speed.rpm:g} rpm as first guess)",
                 found.starts_s, 1, tuple(notes), tuple(warns), tracked=True), None


def _speed_doubt(signals: Sequence[np.ndarray], fs_hz: float, speed: Speed,
                 found: tracking.Tracking | None, band_top_hz: float
                 ) -> tuple[str, float | None]:
    """Why a told speed is not what the record shows ('' when it is): order tracking
    found no comb within ``tracking.SEARCH`` of it, or the strongest comb within
    :data:`SPEED_CHECK_SEARCH` lies outside that window and has more lines than the one
    tracking found; and the speed of that comb [rev/min] (None when there is none)."""
    rpm = speed.rpm
    wide, lines = tracking.comb_speed(signals, fs_hz, rpm, SPEED_CHECK_SEARCH, band_top_hz)
    elsewhere = (abs(wide / rpm - 1.0) > tracking.SEARCH
                 and lines >= tracking.MIN_LINE_FRACTION)
    shows = (f"its vibration shows a comb of cycle harmonics at {wide:.0f} rpm "
             f"({lines:.0%} of them lines)")
    shown = wide if elsewhere else None
    if found is None:
        return (f"the record shows no cycle-periodic vibration within {tracking.SEARCH:.0%} "
                f"of the {rpm:g} rpm given ({speed.source})"
                + (f"; {shows}" if elsewhere else "")), shown
    if elsewhere and lines > found.line_fraction:
        return (f"{shows}, not the {rpm:g} rpm given ({speed.source}), near which only "
                f"{found.line_fraction:.0%} of the harmonics are lines"), shown
    return "", None


def _check_rate(record: Record) -> None:
    need = 2.0 * ISO_BAND_HIGH_HZ
    if record.fs_hz < need:
        raise InputError(f"{record.path}: sample rate {record.fs_hz:g} Hz is too low for the "
                         f"ISO band up to {ISO_BAND_HIGH_HZ:g} Hz (needs at least "
                         f"{need:g} Hz)")


def analyse_record(record: Record, rpm: float | None = None,
                   samples_per_cycle: int | None = None, speed: Speed | None = None,
                   block: int = BLOCK, margin: int = MARGIN, tracking_on: bool = True
                   ) -> Analysed:
    """Speed, grid and ISO-band velocity of every vibration channel of a record.

    Parameters
    ----------
    record : Record
        A validated record.
    rpm : float, optional
        Speed given by the user [rev/min] (see :func:`measure_speed`).
    samples_per_cycle : int, optional
        Grid density; :func:`analysis_samples_per_cycle` of the speed by default.
    speed : Speed, optional
        A speed already measured (skips :func:`measure_speed`).
    block, margin : int
        Chunking (module docstring).
    tracking_on : bool
        Without a pulse, time the cycles from the vibration (:func:`track_speed`);
        False keeps the constant speed given.

    Returns
    -------
    Analysed
    """
    _check_rate(record)
    speed = speed or measure_speed(record, rpm)
    S = samples_per_cycle or analysis_samples_per_cycle(speed.rpm)
    tracked = None
    if tracking_on:
        speed, tracked = _tracked(record, speed, S, block, margin)
    grid = crank_grid(record, speed, S)
    vib = record.vibration
    n_grid = grid.positions.size
    if (tracked is not None and speed.edges_s is None and grid.start_s == 0.0
            and tracked[0][::TRACKING_OVERSAMPLING].size >= n_grid):
        # constant speed kept: the grid is every 4th sample of what tracking compared
        result = [np.ascontiguousarray(x[::TRACKING_OVERSAMPLING][:n_grid]) for x in tracked]
    else:
        result = band_velocities([(ch.values, ch.spec.quantity or "") for ch in vib],
                                 record.fs_hz, speed.rpm, grid.positions, block, margin)
    del tracked
    velocity = {ch.spec.component or "": v for ch, v in zip(vib, result, strict=True)}
    columns = {ch.spec.component or "": ch.spec.column for ch in vib}
    return Analysed(
        path=record.path, rpm=speed.rpm, fs_hz=S * speed.rpm / CYCLE_SECONDS_RPM,
        samples_per_cycle=S,
        n_cycles=grid.n_cycles, velocity_mm_s=velocity, crank_deg=grid.crank_deg,
        speed=speed, source_fs_hz=record.fs_hz, start_s=grid.start_s, columns=columns,
        notes=record.notes + speed.notes + grid.notes,
        warnings=record.warnings + speed.warnings)
