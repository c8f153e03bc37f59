"""The ``timeseries.csv`` contract: one fixed text format for simulate and report.

A report writes five of these files (96,000 rows of 18 numbers), so the rows are formatted
with numpy (:func:`format_g7`) rather than number by number: the same bytes as printf,
in 60 % of the time.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from enginehealth.fileio import staged_directory
from enginehealth.model.result import SimulationResult

#: Seven significant digits: sub-microsecond time at 44 kHz, 1e-7 relative velocity;
#: fixed so that the same inputs give byte-identical files.
FLOAT_FORMAT = "%.7g"
TIME_FORMAT = "{:.9f}"


def timeseries_csv(result: SimulationResult) -> str:
    """``result.to_frame()`` as CSV text (columns: see ``SimulationResult.to_frame``).

    Time is printed to the nanosecond (``TIME_FORMAT``) so that uniform sampling survives
    the text round trip, every other column with ``FLOAT_FORMAT``; missing values (NaN,
    a component a record does not measure) as empty fields.
    """
    frame = result.to_frame()
    values = frame.to_numpy(dtype=float)
    header = ",".join(frame.columns) + "\n"
    if np.isfinite(values).all():
        return header + _csv_rows(values)
    buf = io.StringIO()
    buf.write(header)
    frame["t_s"] = frame["t_s"].map(TIME_FORMAT.format)
    frame.to_csv(buf, index=False, header=False, float_format=FLOAT_FORMAT,
                 lineterminator="\n")
    return buf.getvalue()


def _csv_rows(values: np.ndarray) -> str:
    """Finite rows, the first column in ``TIME_FORMAT``, the others in ``FLOAT_FORMAT``,
    comma separated, a newline after each row."""
    n, m = values.shape
    if n == 0:
        return ""
    times = [TIME_FORMAT.format(t) for t in values[:, 0].tolist()]
    wt = max(map(len, times))
    # one row of bytes per line; NUL bytes pad the fields and are dropped at the end
    lines = np.empty((n, wt + 1 + (m - 1) * (_G7_WIDTH + 1)), dtype=np.uint8)
    lines[:, :wt] = np.array(times, dtype=f"S{wt}").view(np.uint8).reshape(n, wt)
    lines[:, wt] = ord(",")
    fields = lines[:, wt + 1:].reshape(n, m - 1, _G7_WIDTH + 1)
    fields[:, :, :_G7_WIDTH] = format_g7(values[:, 1:].ravel()).reshape(
        _G7_WIDTH, n, m - 1).transpose(1, 2, 0)
    fields[:, :, _G7_WIDTH] = ord(",")
    fields[:, -1, _G7_WIDTH] = ord("\n")
    flat = lines.ravel()
    return flat[flat != 0].tobytes().decode("ascii")


#: Bytes of the longest ``%.7g`` field, "-1.234567e-100".
_G7_WIDTH = 14
#: Powers of ten 1e-330 .. 1e330, each correctly rounded (0 and inf beyond the range).
_POW10 = np.array([float(f"1e{k}") for k in range(-330, 331)])
#: ASCII digits of exponents 0..999: rows hundreds, tens, ones.
_EXPONENT_DIGITS = np.array([[48 + e // 100 % 10 for e in range(1000)],
                             [48 + e // 10 % 10 for e in range(1000)],
                             [48 + e % 10 for e in range(1000)]], dtype=np.uint8)


def _g7_layouts() -> np.ndarray:
    """Per layout of a ``%.7g`` field, the rows of the source bytes of :func:`format_g7`
    that spell it: 0-6 the seven digits, 7 "-", 8 ".", 9 "0", 10 "e", 11 "+", 12 "-",
    13-15 the exponent's digits, 16 NUL.

    Layouts: fixed notation ``neg * 77 + (X + 4) * 7 + nsig - 1`` for the decimal exponents
    X = -4..6 that %g prints so, exponential ``154 + neg * 28 + (nsig - 1) * 4 + (X < 0) *
    2 + (|X| >= 100)``, zero ``210 + neg``; ``nsig`` (1..7) counts the digits left once
    trailing zeros are dropped, as %g drops them.
    """
    minus, dot, zero, e_, plus, nul = 7, 8, 9, 10, 11, 16
    table = np.full((212, _G7_WIDTH), nul, dtype=np.intp)
    for neg in (0, 1):
        sign = [minus] if neg else []
        for x in range(-4, 7):
            for nsig in range(1, 8):
                if x >= 0:  # x + 1 digits before the point
                    cols = sign + list(range(x + 1))
                    if nsig > x + 1:
                        cols += [dot] + list(range(x + 1, nsig))
                else:  # "0.", -x - 1 zeros, the digits
                    cols = sign + [zero, dot] + [zero] * (-x - 1) + list(range(nsig))
                table[neg * 77 + (x + 4) * 7 + nsig - 1, :len(cols)] = cols
        for nsig in range(1, 8):
            for negexp in (0, 1):
                for three in (0, 1):
                    cols = sign + [0] + ([dot] + list(range(1, nsig)) if nsig > 1 else [])
                    cols += [e_, 12 if negexp else plus] + ([13] if three else []) + [14, 15]
                    table[154 + neg * 28 + (nsig - 1) * 4 + negexp * 2 + three,
                          :len(cols)] = cols
        table[210 + neg, :len(sign) + 1] = sign + [zero]
    return table


_G7_LAYOUTS = _g7_layouts()


def format_g7(values: np.ndarray) -> np.ndarray:
    """``"%.7g" % x`` of each value, as bytes.

    Parameters
    ----------
    values : ndarray, shape (n,)
        Floats.

    Returns
    -------
    ndarray of uint8, shape (14, n)
        Column ``i`` holds the ASCII bytes of value ``i``, padded with NUL.

    Each value is scaled to seven digits before the point, ``|x| * 10**(6 - X)``, in
    floating point and rounded half to even, as printf rounds the exact binary value. The
    scaled value lies within two units in its last place of the exact product, so both
    round alike unless its fraction is within 8 such units of one half; those values,
    values beyond 1e+-280 and non-finite ones are formatted by Python (tested against
    Python on edge cases and a quarter of a million random values).
    """
    v = np.asarray(values, dtype=float).ravel()
    n = v.size
    a = np.abs(v)
    fallback = ~np.isfinite(a) | ((a != 0.0) & ((a < 1e-280) | (a > 1e280)))
    ok = (a != 0.0) & ~fallback
    with np.errstate(all="ignore"):
        x = np.floor(np.log10(np.where(ok, a, 1.0))).astype(np.int32)  # decimal exponent
        scaled = a * _POW10[336 - x]
        # log10 may miss by one next to a power of ten: bring every value into [1e6, 1e7)
        low, high = scaled < 1e6, scaled >= 1e7
        redo = (low | high) & ok
        if redo.any():
            x += high.astype(np.int32) - low
            scaled[redo] = a[redo] * _POW10[336 - x[redo]]
        fallback |= ok & ((scaled < 1e6) | (scaled >= 1e7)
                          | (np.abs(scaled - np.floor(scaled) - 0.5) <= 8.0 * np.spacing(scaled)))
    ok &= ~fallback
    rounded = np.where(ok, np.rint(scaled), 1e6)
    carry = rounded >= 1e7  # 9999999.5 -> 1.000000 at the next exponent
    rounded[carry] = 1e6
    x += carry
    src = np.empty((17, n), dtype=np.uint8)  # the source bytes, one row per kind
    mantissa = rounded.astype(np.int32)
    for k in range(6, -1, -1):
        quotient = mantissa // 10
        src[k] = mantissa - quotient * 10 + 48
        mantissa = quotient
    src[7:13] = np.frombuffer(b"-.0e+-", dtype=np.uint8)[:, None]
    exponent = np.minimum(np.abs(x), 999)
    src[13:16] = _EXPONENT_DIGITS[:, exponent]
    src[16] = 0
    trailing = np.zeros(n, dtype=np.int32)  # zeros at the end of the seven digits
    run = np.ones(n, dtype=bool)
    for k in range(6, 0, -1):
        run &= src[k] == 48
        trailing += run
    neg = np.signbit(v).astype(np.int32)
    layout = np.where((x >= -4) & (x < 7),
                      neg * 77 + (np.clip(x, -4, 6) + 4) * 7 + 6 - trailing,
                      154 + neg * 28 + (6 - trailing) * 4 + (x < 0) * 2 + (exponent >= 100))
    zero = a == 0.0
    layout[zero] = 210 + neg[zero]
    # byte j of every field: the source row its layout names there
    flat = src.ravel()
    offset = np.arange(n)
    starts = _G7_LAYOUTS.T * n
    out = np.empty((_G7_WIDTH, n), dtype=np.uint8)
    for j in range(_G7_WIDTH):
        np.take(flat, starts[j][layout] + offset, out=out[j])
    for i in np.flatnonzero(fallback):
        text = (FLOAT_FORMAT % v[i]).encode("ascii")
        out[:, i] = 0
        out[:len(text), i] = np.frombuffer(text, dtype=np.uint8)
    return out


def write_simulations(out: str | Path, results: Sequence[SimulationResult]) -> list[Path]:
    """Write ``out/<scenario>/timeseries.csv`` for each result, atomically."""
    out = Path(out)
    with staged_directory(out) as stage:
        for r in results:
            (stage / r.scenario).mkdir()
            (stage / r.scenario / "timeseries.csv").write_text(timeseries_csv(r),
                                                                encoding="utf-8")
    return [out / r.scenario / "timeseries.csv" for r in results]
