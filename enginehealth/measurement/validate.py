"""Checks of a measured record: time base, finite values, length, clipping.

Every refusal is an :class:`~enginehealth.errors.InputError` whose message names the file,
the column and the row. Rows are counted as a spreadsheet shows them without its header:
**row 1 is the first data row**, which is line 2 of a CSV file (both are printed).

What is checked, and the tolerances
-----------------------------------
Time (``time_s``)
    strictly increasing, and uniformly sampled: every step must lie within
    :data:`TIME_TOLERANCE` (25 %) of the sample interval ``dt``, estimated as the median
    step of the first block of rows. The tolerance is per step, so printed time stamps
    rounded to 1 us (2.6 % of ``dt`` at 25.6 kHz) pass, while a single missing sample (a
    step of ``2 dt``) does not. After reading, the mean interval of the whole record must
    agree with ``dt`` within :data:`DRIFT_TOLERANCE` (1 %).
Values
    every sample finite; empty cells, ``nan`` and ``inf`` are refused with their rows.
    Every value also lies within +-:data:`MAX_ABS_VALUE` (in the column's unit) and every
    time stamp within +-:data:`MAX_ABS_TIME_S`: far beyond any sensor, far below where
    the squares and sums of the processing would overflow float64.
Sample rate
    at most :data:`MAX_SAMPLE_RATE_HZ` (a sample interval of at least 0.1 us).
Gaps
    only with ``interpolate_gaps``: missing samples (a time step that is a whole multiple
    ``k >= 2`` of ``dt``) and non-finite values are filled by linear interpolation, each
    gap at most :data:`MAX_GAP_S` long (a longer run of missing samples is refused as
    soon as it is read, so a time jump never allocates the samples it skips) and all of
    them together at most :data:`MAX_FILL_FRACTION` of the record. Linear interpolation
    removes the vibration in the gap, so it is never done silently: the report notes how
    much was filled.
Length
    at least :data:`MIN_CYCLES` complete 720-degree engine cycles
    (:func:`require_cycles`, called once the speed is known).
Clipping
    a channel whose largest (or smallest) value repeats in runs of at least
    :data:`CLIP_RUN` consecutive samples has probably hit the sensor's range: a *warning*,
    because the record is still usable but its RMS reads low.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from enginehealth.cycle import CYCLE_SECONDS_RPM
from enginehealth.errors import InputError

#: Allowed deviation of one time step from the sample interval [fraction of dt].
TIME_TOLERANCE = 0.25
#: Allowed difference between the first block's interval and the whole record's [-].
DRIFT_TOLERANCE = 0.01
#: Longest gap that ``interpolate_gaps`` fills [s] (96 deg of crank at 1600 rpm).
MAX_GAP_S = 0.01
#: Largest fraction of a record that may be filled by interpolation [-].
MAX_FILL_FRACTION = 0.01
#: Fewest complete engine cycles (720 deg) a record must hold.
MIN_CYCLES = 10
#: Consecutive samples at a channel's extreme value that count as a flat top.
CLIP_RUN = 3
#: At most this many rows are listed in a message.
MAX_LISTED = 5
#: Largest magnitude of a value, in its column's unit (m/s^2, g, mm/s, rev/min, ...).
MAX_ABS_VALUE = 1e12
#: Largest magnitude of a time stamp [s] (about 31 700 years).
MAX_ABS_TIME_S = 1e12
#: Highest sample rate accepted [Hz].
MAX_SAMPLE_RATE_HZ = 1e7

__all__ = [
    "CLIP_RUN",
    "DRIFT_TOLERANCE",
    "MAX_FILL_FRACTION",
    "MAX_ABS_TIME_S",
    "MAX_ABS_VALUE",
    "MAX_GAP_S",
    "MAX_SAMPLE_RATE_HZ",
    "MIN_CYCLES",
    "TIME_TOLERANCE",
    "TimeBase",
    "clipping_warning",
    "fill_nonfinite",
    "require_cycles",
    "require_bounded",
    "require_finite",
    "require_sample_rate",
    "rows_text",
]


def rows_text(rows: np.ndarray | list[int], lines: bool = True, word: str = "row") -> str:
    """``"rows 3, 4 (lines 4, 5)"`` for 1-based data rows; at most :data:`MAX_LISTED`.

    ``lines=False`` leaves out the CSV line numbers (WAV files, or samples inserted by gap
    filling); ``word`` names what is counted (``"row"`` or ``"sample"``).
    """
    rows = [int(r) for r in rows]
    shown = rows[:MAX_LISTED]
    more = f" and {len(rows) - len(shown)} more" if len(rows) > len(shown) else ""
    word = word if len(rows) == 1 else word + "s"
    text = f"{word} {', '.join(str(r) for r in shown)}{more}"
    if lines:
        lw = "line" if len(rows) == 1 else "lines"
        text += f" ({lw} {', '.join(str(r + 1) for r in shown)}{more and ', ...'})"
    return text


def require_finite(values: np.ndarray, path: str, column: str, first_row: int = 1,
                   lines: bool = True) -> None:
    """Refuse non-finite samples, naming the file, the column and the rows.

    Parameters
    ----------
    values : ndarray
        Samples of one column.
    path, column : str
        For the message.
    first_row : int
        Row number of ``values[0]`` (1 = first data row).
    lines : bool
        Also print CSV line numbers (False for WAV files).
    """
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise InputError(
            f"{path}: column {column}: {bad.size} missing or non-finite value(s) at "
            f"{rows_text(bad + first_row, lines)}; fix the record, or pass "
            f"--interpolate-gaps to fill short gaps by linear interpolation")


def require_bounded(values: np.ndarray, path: str, column: str, first_row: int = 1,
                    lines: bool = True, word: str = "row") -> None:
    """Refuse finite values beyond +-:data:`MAX_ABS_VALUE`, naming file, column and rows.

    Parameters
    ----------
    values : ndarray
        Samples of one column, in the column's unit.
    path, column : str
        For the message.
    first_row : int
        Row number of ``values[0]`` (1 = first data row).
    lines, word : bool, str
        How positions are printed (see :func:`rows_text`).
    """
    if values.size == 0 or (np.nanmax(values) <= MAX_ABS_VALUE
                            and np.nanmin(values) >= -MAX_ABS_VALUE):
        return  # the common case, two reductions without temporaries
    with np.errstate(invalid="ignore"):
        bad = np.flatnonzero(np.abs(values) > MAX_ABS_VALUE)
    if bad.size:
        raise InputError(
            f"{path}: column {column}: {bad.size} value(s) beyond +-{MAX_ABS_VALUE:g} "
            f"(the first {float(values[bad[0]]):.6g}) at "
            f"{rows_text(bad + first_row, lines, word)}; no sensor reads that: check the "
            "column's unit and the logger's scaling")


def require_sample_rate(fs_hz: float, path: str, source: str) -> None:
    """Refuse a sample rate [Hz] that is not finite, not positive or above
    :data:`MAX_SAMPLE_RATE_HZ`; ``source`` says where it came from (for the message)."""
    if not (math.isfinite(fs_hz) and 0.0 < fs_hz <= MAX_SAMPLE_RATE_HZ):
        raise InputError(f"{path}: sample rate {fs_hz:.6g} Hz ({source}) is outside "
                         f"(0, {MAX_SAMPLE_RATE_HZ:g}] Hz")


def _runs(index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and length of runs of consecutive integers in a sorted index array."""
    if index.size == 0:
        return index, index
    breaks = np.flatnonzero(np.diff(index) != 1)
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks, [index.size - 1]))
    return index[starts], ends - starts + 1


def fill_nonfinite(values: np.ndarray, path: str, column: str, fs_hz: float,
                   first_row: int = 1, lines: bool = True, word: str = "row") -> int:
    """Fill runs of non-finite samples in place by linear interpolation.

    Parameters
    ----------
    values : ndarray
        Samples of one column, modified in place.
    path, column : str
        For messages.
    fs_hz : float
        Sample rate [Hz]; sets the longest fillable gap (:data:`MAX_GAP_S`).
    first_row : int
        Row number of ``values[0]``.
    lines, word : bool, str
        How positions are printed (see :func:`rows_text`).

    Returns
    -------
    int
        Number of samples filled.

    Raises
    ------
    InputError
        A gap longer than :data:`MAX_GAP_S`, or a column with no finite sample.
    """
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size == 0:
        return 0
    if bad.size == values.size:
        raise InputError(f"{path}: column {column}: no finite value at all")
    max_gap = max(1, int(math.floor(MAX_GAP_S * fs_hz)))
    starts, lengths = _runs(bad)
    long_ = np.flatnonzero(lengths > max_gap)
    if long_.size:
        k = int(long_[0])
        raise InputError(
            f"{path}: column {column}: a gap of {int(lengths[k])} samples "
            f"({lengths[k] / fs_hz:.4g} s) starts at "
            f"{rows_text([starts[k] + first_row], lines, word)}; "
            f"--interpolate-gaps fills gaps of at most {max_gap} samples ({MAX_GAP_S:g} s)")
    n = values.size
    for s, m in zip(starts.tolist(), lengths.tolist(), strict=True):
        left, right = s - 1, s + m
        if left < 0:            # leading gap: hold the first valid value
            values[s:right] = values[right]
        elif right >= n:        # trailing gap: hold the last valid value
            values[s:] = values[left]
        else:
            w = np.arange(1, m + 1) / (m + 1)
            values[s:right] = values[left] + w * (values[right] - values[left])
    return int(bad.size)


def clipping_warning(values: np.ndarray, path: str, column: str, first_row: int = 1,
                     lines: bool = True) -> str | None:
    """A warning when a channel shows flat tops at its extreme values, else None.

    A run of at least :data:`CLIP_RUN` consecutive samples equal to the channel's
    maximum (or minimum) is what a sensor or an amplifier driven past its range records;
    a smooth vibration signal repeats its exact extreme value almost never. This is the
    check for files that do not state their full scale (CSV); a WAV channel is checked
    against its full scale instead (:mod:`enginehealth.inference.diagnosis.sensor_check`), and a
    constant channel is flat, not clipped (the sensor checks say so).
    """
    if values.size < CLIP_RUN or np.ptp(values) == 0.0:
        return None
    found = []
    for label, extreme in (("maximum", float(np.max(values))), ("minimum",
                                                                float(np.min(values)))):
        at = np.flatnonzero(values == extreme)
        if at.size < CLIP_RUN:
            continue
        starts, lengths = _runs(at)
        flat = lengths >= CLIP_RUN
        if flat.any():
            found.append((label, extreme, int(lengths[flat].sum()), starts[flat]))
    if not found:
        return None
    parts = [f"{n} samples in flat runs at its {label} {ext:.6g} (from "
             f"{rows_text(starts + first_row, lines)})" for label, ext, n, starts in found]
    return (f"{path}: column {column} looks clipped: {'; '.join(parts)}; the sensor's "
            f"range may have been exceeded, so its velocity RMS may read low")


def require_cycles(n_cycles: float, path: str, rpm: float) -> None:
    """Refuse a record with fewer than :data:`MIN_CYCLES` complete engine cycles."""
    if n_cycles < MIN_CYCLES:
        need_s = MIN_CYCLES * CYCLE_SECONDS_RPM / rpm
        raise InputError(
            f"{path}: the record holds {n_cycles:.2f} complete engine cycles at {rpm:g} rpm; "
            f"at least {MIN_CYCLES} are needed ({need_s:.3g} s at this speed)")


@dataclass
class TimeBase:
    """Streaming check of a time column, block by block.

    Feed the blocks of ``time_s`` in order with :meth:`feed`; :meth:`finish` returns the
    sample rate. With ``allow_gaps`` a step of ``k >= 2`` intervals is accepted as ``k - 1``
    missing samples and reported to the caller for filling.

    Attributes
    ----------
    path : str
        Record, for messages.
    column : str
        Name of the time column.
    allow_gaps : bool
        Accept missing samples (``--interpolate-gaps``).
    """

    path: str
    column: str = "time_s"
    allow_gaps: bool = False
    dt_s: float = 0.0
    t0_s: float = math.nan
    t_last_s: float = math.nan
    rows: int = 0
    samples: int = 0
    missing: int = 0

    def feed(self, t: np.ndarray) -> np.ndarray | None:
        """Check the next block of time stamps.

        Parameters
        ----------
        t : ndarray
            Time stamps [s] of the next rows.

        Returns
        -------
        ndarray of int or None
            None when the block has no missing samples; otherwise the regular sample index
            of each row of the block (counting from the record's first sample), for
            :meth:`fill`.

        Raises
        ------
        InputError
            Non-finite, non-increasing or non-uniform time, naming the row.
        """
        first_row = self.rows + 1
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            raise InputError(f"{self.path}: column {self.column}: missing or non-finite time "
                             f"at {rows_text(bad + first_row)}; every row needs its time "
                             "stamp (rows that are left out are what --interpolate-gaps "
                             "fills)")
        if t.size == 0:
            return None
        far = np.flatnonzero(np.abs(t) > MAX_ABS_TIME_S)
        if far.size:
            raise InputError(f"{self.path}: column {self.column}: time stamp "
                             f"{float(t[far[0]]):.6g} s at {rows_text(far[:1] + first_row)} "
                             f"is beyond +-{MAX_ABS_TIME_S:g} s; time is in seconds")
        has_prev = self.rows > 0
        tt = np.concatenate(([self.t_last_s], t)) if has_prev else t
        steps = np.diff(tt)
        # row number of tt[j] is base + j; step i ends at tt[i + 1]
        base = self.rows if has_prev else 1
        if not (steps > 0.0).all():
            i = int(np.flatnonzero(steps <= 0.0)[0])
            raise InputError(
                f"{self.path}: column {self.column} is not strictly increasing at "
                f"{rows_text([base + i + 1])}: {tt[i + 1]:.9g} s after {tt[i]:.9g} s")
        if not has_prev:
            if steps.size == 0:
                raise InputError(f"{self.path}: a record needs more than one row")
            self.t0_s = float(t[0])
            self.dt_s = float(np.median(steps))
            if self.dt_s < 1.0 / MAX_SAMPLE_RATE_HZ:
                raise InputError(
                    f"{self.path}: column {self.column}: a sample interval of "
                    f"{self.dt_s:.6g} s ({1.0 / self.dt_s:.6g} Hz) is shorter than "
                    f"{1.0 / MAX_SAMPLE_RATE_HZ:g} s; time is in seconds")
        lo, hi = (1.0 - TIME_TOLERANCE) * self.dt_s, (1.0 + TIME_TOLERANCE) * self.dt_s
        if steps.size == 0 or (steps.min() > lo and steps.max() < hi):
            # the common case, checked with two reductions: every step within tolerance
            self.samples += t.size
            self.rows += t.size
            self.t_last_s = float(t[-1])
            return None
        ratio = steps * (1.0 / self.dt_s)
        k = np.rint(ratio)
        off = np.abs(ratio - k)
        empty = np.zeros(0, dtype=np.intp)
        bad_step = np.flatnonzero(off > TIME_TOLERANCE) if off.max() > TIME_TOLERANCE \
            else empty
        gaps = np.flatnonzero(k >= 2) if k.max() >= 2 else empty
        stop = [int(bad_step[0])] if bad_step.size else []
        if gaps.size and not self.allow_gaps:
            stop.append(int(gaps[0]))
        max_gap = max(1, int(math.floor(MAX_GAP_S / self.dt_s * (1.0 + 1e-9))))
        long_gaps = np.flatnonzero(k - 1 > max_gap) if gaps.size and self.allow_gaps \
            else empty
        if long_gaps.size and (not stop or int(long_gaps[0]) < min(stop)):
            i = int(long_gaps[0])
            raise InputError(
                f"{self.path}: column {self.column}: {int(k[i]) - 1} missing samples "
                f"({steps[i]:.6g} s) before {rows_text([base + i + 1])}; --interpolate-gaps "
                f"fills gaps of at most {max_gap} samples ({MAX_GAP_S:g} s)")
        if stop:
            i = min(stop)
            gap_like = abs(ratio[i] - k[i]) <= TIME_TOLERANCE and k[i] >= 2
            hint = (f" ({int(k[i]) - 1} missing sample(s)? --interpolate-gaps fills short "
                    "gaps)" if gap_like else
                    "; if the time stamps are rounded (printed with too few significant "
                    "digits), give the sample rate with --fs HZ, which overrides the time "
                    "column")
            raise InputError(
                f"{self.path}: column {self.column} is not uniformly sampled at "
                f"{rows_text([base + i + 1])}: a step of {steps[i]:.6g} s against the "
                f"sample interval {self.dt_s:.6g} s ({ratio[i]:.3g} x; each step must be "
                f"within {TIME_TOLERANCE:.0%} of it){hint}")
        index = None
        if gaps.size:
            ki = np.cumsum(k.astype(np.int64))
            if has_prev:
                index = (self.samples - 1) + ki
            else:
                index = np.concatenate(([0], ki))
            after = int(index[-1]) + 1
            self.missing += (after - self.samples) - t.size
            self.samples = after
        else:
            self.samples += t.size
        self.rows += t.size
        self.t_last_s = float(t[-1])
        return index

    def finish(self) -> float:
        """The record's sample rate [Hz] from its first and last time stamp.

        Raises
        ------
        InputError
            Fewer than two rows, or the mean interval drifting away from the first
            block's by more than :data:`DRIFT_TOLERANCE`.
        """
        if self.samples < 2:
            raise InputError(f"{self.path}: a record needs more than one row")
        dt = (self.t_last_s - self.t0_s) / (self.samples - 1)
        if abs(dt / self.dt_s - 1.0) > DRIFT_TOLERANCE:
            raise InputError(
                f"{self.path}: column {self.column}: the sample interval drifts from "
                f"{self.dt_s:.6g} s at the start to a mean of {dt:.6g} s over the record "
                f"(more than {DRIFT_TOLERANCE:.0%}); the record is not uniformly sampled (if it "
                "is, give its sample rate with --fs HZ, which overrides the time column)")
        return 1.0 / dt
