"""Reading measured vibration records: CSV and WAV files, directories and globs.

Column names
------------
A CSV record has a header row and one column per signal:

``time_s``
    time stamp [s] of each row (or give the sample rate with ``--fs`` instead).
``<component>_<quantity>_<unit>``
    one column per measurement point, ``component`` one of ``piston``, ``crankshaft``,
    ``camshaft``, ``timing_gear``, ``valve_train`` and ``quantity_unit`` one of
    ``accel_m_s2`` (acceleration [m/s^2]), ``accel_g`` (acceleration [g], 1 g =
    9.80665 m/s^2) or ``velocity_mm_s`` (velocity [mm/s]). Any subset of the components
    may be present, each at most once.
``rpm``
    optional engine speed [rev/min] per row.
``tdc_pulse`` / ``rev_pulse``
    optional reference pulse: a once-per-cycle pulse at firing TDC (e.g. a camshaft
    sensor), or a once-per-revolution pulse at TDC (a flywheel mark). Rising edges mark
    TDC (see :mod:`enginehealth.measurement.processing`).

Any other column is refused with the closest valid name, so that a misspelt column never
goes unnoticed.

WAV records
-----------
Vibration loggers often write WAV files. Their samples carry no names or units, so each
WAV needs a *channel map*: a TOML file, by default beside the WAV with the same stem
(``run1.wav`` -> ``run1.toml``), or given with ``--channel-map``::

    [channels.1]                  # channel numbers count from 1
    column = "piston_accel_g"     # any column name above
    full_scale = 50.0             # value of a full-scale sample in the column's unit
    [channels.2]
    column = "tdc_pulse"

Integer samples are scaled so that the largest positive code (32767 for 16-bit PCM) is
just below ``full_scale``; float WAV samples are multiplied by it. Channels not in the
map are ignored (and listed in the notes).

Memory
------
CSV files are parsed in blocks of :data:`CHUNK_ROWS` rows; only the data columns are kept
(the time stamps are checked block by block and dropped), as one float64 array per
column, so a record costs 8 bytes per sample and channel once.

Hostile files
-------------
A record must be a regular file: a directory, FIFO, device (``/dev/zero``) or socket is
refused before anything is read from it. A CSV line may be at most :data:`MAX_LINE_BYTES`
bytes long and hold no NUL byte (a logger's preallocated, zero-filled file cut short by
a power loss), and the rows of one block may average at most
:data:`MAX_MEAN_LINE_BYTES`, so that reading needs memory in proportion to the block,
never to a line; both are refused with the file and the line number. A WAV file's
header is checked (channels, sample size, rate, data size against the file size)
before its samples are read. Channel maps are TOML files of at most 1 MiB
(:func:`enginehealth.config.parse_toml_file`).
"""

from __future__ import annotations

import contextlib
import csv
import glob
import io
import math
import os
import struct
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from enginehealth import COMPONENTS
from enginehealth.config import closest, parse_toml_file
from enginehealth.errors import ConfigError, InputError
from enginehealth.fileio import open_regular
from enginehealth.measurement.validate import (
    MAX_FILL_FRACTION,
    TimeBase,
    clipping_warning,
    fill_nonfinite,
    require_bounded,
    require_finite,
    require_sample_rate,
    rows_text,
)

#: Name of the time column [s].
TIME_COLUMN = "time_s"
#: Name of the optional speed column [rev/min].
RPM_COLUMN = "rpm"
#: Reference-pulse columns and their pulses per 720-degree cycle.
PULSE_COLUMNS: dict[str, int] = {"tdc_pulse": 1, "rev_pulse": 2}
#: Allowed ``<quantity>_<unit>`` endings of a component column.
QUANTITY_UNITS: dict[str, tuple[str, ...]] = {"accel": ("m_s2", "g"), "velocity": ("mm_s",)}
#: Standard gravity [m/s^2] (ISO 80000-3), for columns in g.
STANDARD_GRAVITY_M_S2 = 9.80665
#: Rows parsed per block.
CHUNK_ROWS = 1 << 20
#: File endings :func:`expand_record_paths` collects from a directory.
RECORD_SUFFIXES = (".csv", ".wav")
#: Longest CSV line, header included [bytes].
MAX_LINE_BYTES = 1 << 16
#: Largest mean line length over one block of rows [bytes]: bounds the parser's memory
#: to about ``CHUNK_ROWS * MAX_MEAN_LINE_BYTES`` (512 MiB).
MAX_MEAN_LINE_BYTES = 512

__all__ = [
    "CHUNK_ROWS",
    "MAX_LINE_BYTES",
    "MAX_MEAN_LINE_BYTES",
    "PULSE_COLUMNS",
    "QUANTITY_UNITS",
    "RECORD_SUFFIXES",
    "RPM_COLUMN",
    "STANDARD_GRAVITY_M_S2",
    "TIME_COLUMN",
    "Channel",
    "ColumnSpec",
    "Record",
    "expand_record_paths",
    "load_channel_map",
    "parse_column",
    "read_csv_record",
    "read_record",
    "read_wav_record",
]


# --------------------------------------------------------------------------------------
# column names
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ColumnSpec:
    """What one column holds.

    Attributes
    ----------
    column : str
        Name as in the file.
    kind : str
        ``"time"``, ``"rpm"``, ``"pulse"`` or ``"vibration"``.
    component : str or None
        For vibration columns, one of ``COMPONENTS``.
    quantity : str or None
        ``"accel"`` or ``"velocity"`` for vibration columns.
    unit : str or None
        ``"m_s2"``, ``"g"`` or ``"mm_s"`` as written in the name.
    pulses_per_cycle : int
        For pulse columns: pulses per 720-degree cycle (1 or 2).
    """

    column: str
    kind: str
    component: str | None = None
    quantity: str | None = None
    unit: str | None = None
    pulses_per_cycle: int = 0


def valid_column_names() -> list[str]:
    """Every allowed column name (for messages and suggestions)."""
    names = [TIME_COLUMN, RPM_COLUMN, *PULSE_COLUMNS]
    for c in COMPONENTS:
        for q, units in QUANTITY_UNITS.items():
            names += [f"{c}_{q}_{u}" for u in units]
    return names


def _allowed_text() -> str:
    endings = ", ".join(f"_{q}_{u}" for q, units in QUANTITY_UNITS.items() for u in units)
    return (f"columns are {TIME_COLUMN}, {RPM_COLUMN}, {', '.join(PULSE_COLUMNS)} or "
            f"<component>_<quantity>_<unit> with component one of {', '.join(COMPONENTS)} "
            f"and ending {endings}")


def parse_column(name: str, where: str) -> ColumnSpec:
    """Interpret a column name; ``where`` (the file) prefixes error messages.

    Raises
    ------
    InputError
        For an unknown component, quantity or unit, with the closest valid name.
    """
    if name == TIME_COLUMN:
        return ColumnSpec(name, "time")
    if name == RPM_COLUMN:
        return ColumnSpec(name, "rpm")
    if name in PULSE_COLUMNS:
        return ColumnSpec(name, "pulse", pulses_per_cycle=PULSE_COLUMNS[name])
    hint = closest(name, valid_column_names())
    comp = next((c for c in sorted(COMPONENTS, key=len, reverse=True)
                 if name.startswith(c + "_")), None)
    if comp is None:
        raise InputError(f"{where}: unknown column {name!r}{hint}; {_allowed_text()}")
    rest = name[len(comp) + 1:]
    quantity, _, unit = rest.partition("_")
    if quantity not in QUANTITY_UNITS:
        raise InputError(f"{where}: column {name!r}: unknown quantity {quantity!r}{hint}; "
                         f"allowed: {', '.join(QUANTITY_UNITS)}")
    if unit not in QUANTITY_UNITS[quantity]:
        raise InputError(f"{where}: column {name!r}: unknown unit {unit!r} for {quantity}"
                         f"{hint}; allowed: {', '.join(QUANTITY_UNITS[quantity])}")
    return ColumnSpec(name, "vibration", comp, quantity, unit)


def _check_specs(specs: Sequence[ColumnSpec], where: str, has_fs: bool) -> None:
    names = [s.column for s in specs]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise InputError(f"{where}: column {dupes[0]!r} appears more than once")
    seen: dict[str, str] = {}
    for s in specs:
        if s.kind == "vibration":
            assert s.component is not None
            if s.component in seen:
                raise InputError(f"{where}: columns {seen[s.component]!r} and {s.column!r} "
                                 f"both measure the {s.component}; keep one")
            seen[s.component] = s.column
    if not seen:
        raise InputError(f"{where}: no vibration column; {_allowed_text()}")
    pulses = [s.column for s in specs if s.kind == "pulse"]
    if len(pulses) > 1:
        raise InputError(f"{where}: give one reference pulse column, not {', '.join(pulses)}")
    if TIME_COLUMN not in names and not has_fs:
        raise InputError(f"{where}: missing column {TIME_COLUMN!r} (time [s]); add it, or "
                         "give the sample rate with --fs")


# --------------------------------------------------------------------------------------
# records
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Channel:
    """One column of a record, in SI-style units.

    Attributes
    ----------
    spec : ColumnSpec
        What the column is.
    values : ndarray, shape (n,)
        Samples: acceleration [m/s^2] (columns in g are converted), velocity [mm/s],
        speed [rev/min] or pulse signal [any unit].
    full_scale : float or None
        Largest magnitude the acquisition can record, in the unit of ``values`` (a WAV
        channel: its channel map's ``full_scale`` times the largest code over the code
        range); None where the file does not say (CSV).
    step : float or None
        Quantisation step in the unit of ``values`` (a WAV channel: one code); None where
        unknown.
    """

    spec: ColumnSpec
    values: np.ndarray
    full_scale: float | None = None
    step: float | None = None


@dataclass(frozen=True)
class Record:
    """A validated, uniformly sampled measured record.

    Attributes
    ----------
    path : str
        The file it was read from.
    fs_hz : float
        Sample rate [Hz].
    t0_s : float
        Time stamp of the first sample [s] (0 without a time column).
    channels : tuple of Channel
        Vibration, speed and pulse channels, in file order.
    notes : tuple of str
        What was done to the record (gap filling, ignored channels).
    warnings : tuple of str
        Doubts about the record (clipping).
    lines : bool
        True for CSV files (messages also give line numbers).
    """

    path: str
    fs_hz: float
    t0_s: float
    channels: tuple[Channel, ...]
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    lines: bool = True

    @property
    def n_samples(self) -> int:
        """Samples per channel."""
        return int(self.channels[0].values.size)

    @property
    def duration_s(self) -> float:
        """Length of the record [s]: ``n_samples / fs_hz``."""
        return self.n_samples / self.fs_hz

    @property
    def vibration(self) -> tuple[Channel, ...]:
        """The vibration channels, in ``COMPONENTS`` order."""
        vib = [c for c in self.channels if c.spec.kind == "vibration"]
        return tuple(sorted(vib, key=lambda c: COMPONENTS.index(c.spec.component or "")))

    @property
    def components(self) -> tuple[str, ...]:
        """Components measured, in ``COMPONENTS`` order."""
        return tuple(c.spec.component or "" for c in self.vibration)

    def find(self, kind: str) -> Channel | None:
        """The first channel of ``kind`` (``"rpm"`` or ``"pulse"``), or None."""
        return next((c for c in self.channels if c.spec.kind == kind), None)


class _Columns:
    """The data columns while a file is read, filled block by block into arrays
    allocated once from an estimate of the row count (grown if it was too small)."""

    def __init__(self, names: list[str], capacity: int) -> None:
        self.names = names
        self.arrays = {n: np.empty(max(capacity, 16)) for n in names}
        self.size = 0
        self.last_index = -1

    def _reserve(self, m: int) -> None:
        cap = next(iter(self.arrays.values())).size
        if self.size + m <= cap:
            return
        new_cap = max(int(cap * 1.25), self.size + m)
        for name, old in self.arrays.items():
            grown = np.empty(new_cap)
            grown[:self.size] = old[:self.size]
            self.arrays[name] = grown

    def add(self, values: dict[str, np.ndarray], index: np.ndarray | None) -> None:
        """Append a block; with ``index`` (regular sample numbers), fill missing samples."""
        if index is not None:
            start = self.last_index + 1
            grid = np.arange(start, int(index[-1]) + 1, dtype=np.float64)
            xp = index.astype(np.float64)
            for name, v in values.items():
                if self.size:
                    xv = np.concatenate(([float(self.last_index)], xp))
                    fv = np.concatenate(([self.arrays[name][self.size - 1]], v))
                else:
                    xv, fv = xp, v
                values[name] = np.interp(grid, xv, fv)
        m = next(iter(values.values())).size
        self._reserve(m)
        for name, v in values.items():
            self.arrays[name][self.size:self.size + m] = v
        self.size += m
        self.last_index = self.size - 1

    def column(self, name: str) -> np.ndarray:
        """One column, trimmed to the rows read (a copy only when much was over-allocated)."""
        arr = self.arrays.pop(name)
        out = arr[:self.size]
        return out.copy() if arr.size > 1.1 * self.size + 4096 else out


def _estimate_rows(path: Path) -> int:
    """Rows of a CSV file, estimated from the line length at its start, middle and end
    (65536 when the probes hold too few lines: the arrays grow as needed)."""
    probe = 1 << 18
    try:
        size = path.stat().st_size
        with path.open("rb") as fh:
            if size <= 3 * probe:
                return fh.read().count(b"\n") + 1
            count = length = 0
            for at in (0, size // 2, size - probe):
                fh.seek(at)
                part = fh.read(probe)
                first = part.find(b"\n") + 1        # start at a whole line
                last = part.rfind(b"\n") + 1
                count += part.count(b"\n", first, last)
                length += last - first
    except OSError:
        return 1 << 16
    if count < 64:  # too few lines to extrapolate from (a file that is not rows of numbers)
        return 1 << 16
    return int(size * count / max(length, 1) * 1.01) + 1024


class _LineGuard(io.RawIOBase):
    """A raw binary stream over a record that refuses, while the parser reads it, a NUL
    byte, a line longer than :data:`MAX_LINE_BYTES` and a block of rows longer than its
    budget (:meth:`start_block`), naming the file and the line.

    Lines are not counted on the way (that would cost a fifth of the parse time): the
    line number of an error is counted from the file when it is raised.
    """

    def __init__(self, fh: io.BufferedReader, where: str, budget: int) -> None:
        super().__init__()
        self._fh = fh
        self._where = where
        self._budget = budget
        self._offset = 0        # bytes read so far
        self._since = 0         # bytes since the last newline
        self._block_start = 0   # offset at start_block

    def readable(self) -> bool:
        return True

    def start_block(self) -> None:
        """The parser has handed over a block of rows: reset the block's budget."""
        self._block_start = self._offset

    def _line_at(self, offset: int) -> int:
        """1-based line number of the byte at ``offset``."""
        count, at = 1, 0
        with contextlib.suppress(OSError), open(self._where, "rb") as fh:
            while at < offset:
                part = fh.read(min(1 << 20, offset - at))
                if not part:
                    break
                count += part.count(b"\n")
                at += len(part)
        return count

    def readinto(self, buffer: Any) -> int:  # noqa: ANN401 - a writable buffer
        try:
            data = self._fh.read(len(buffer))
        except OSError as exc:
            raise InputError(f"{self._where}: cannot read record "
                             f"({exc.strerror or exc})") from None
        n = len(data)
        if not n:
            return 0
        nul = data.find(b"\0")
        if nul >= 0:
            raise InputError(f"{self._where}: not a UTF-8 text CSV file: a NUL byte in line "
                             f"{self._line_at(self._offset + nul)} (a zero-filled tail, as "
                             "a logger leaves after a power loss?); cut the file after its "
                             "last whole line")
        # hop from line start to the last newline within reach: a line longer than the
        # limit is a stretch of MAX_LINE_BYTES + 1 bytes without a newline
        pos, carry = 0, self._since
        while True:
            reach = pos + MAX_LINE_BYTES + 1 - carry
            last = data.rfind(b"\n", pos, reach)
            if last < 0:
                if reach <= n:
                    line = self._line_at(self._offset + pos)
                    raise InputError(
                        f"{self._where}: line {line} is longer than {MAX_LINE_BYTES} bytes "
                        "(the most a CSV line of a record may hold); is this a CSV record?")
                carry += n - pos
                break
            pos, carry = last + 1, 0
            if pos >= n:
                break
        self._since = carry
        self._offset += n
        if self._offset - self._block_start > self._budget:
            first = self._line_at(self._block_start)
            raise InputError(
                f"{self._where}: lines {first} to {self._line_at(self._offset)} hold "
                f"{self._offset - self._block_start} bytes, more than "
                f"{MAX_MEAN_LINE_BYTES} bytes per line on average; a record's rows are a "
                "few numbers each")
        buffer[:n] = data
        return n


@contextlib.contextmanager
def _guarded(path: Path, chunk_rows: int) -> Iterator[tuple[io.BufferedReader, _LineGuard]]:
    """The record opened for the parser through a :class:`_LineGuard`."""
    budget = max(chunk_rows, 1) * MAX_MEAN_LINE_BYTES + 2 * MAX_LINE_BYTES + (1 << 21)
    with open_regular(path, "record", InputError) as fh:
        guard = _LineGuard(fh, str(path), budget)  # type: ignore[arg-type]
        with io.BufferedReader(guard, 1 << 20) as buffered:
            yield buffered, guard


def _read_header(path: Path) -> list[str]:
    with open_regular(path, "record", InputError) as fh:
        try:
            first = fh.readline(MAX_LINE_BYTES + 1)
        except OSError as exc:
            raise InputError(f"{path}: cannot read record ({exc.strerror or exc})") from None
    if len(first) > MAX_LINE_BYTES:
        raise InputError(f"{path}: line 1 (the header) is longer than {MAX_LINE_BYTES} "
                         "bytes; is this a CSV record?")
    try:
        text = first.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text CSV file ({exc.reason} at byte "
                         f"{exc.start} of line 1)") from None
    nul = first.find(b"\0")
    if nul >= 0:
        raise InputError(f"{path}: not a UTF-8 text CSV file: a NUL byte at byte {nul} of "
                         "line 1 (a zero-filled logger file?)")
    if not text.strip():
        raise InputError(f"{path}: empty file, or no header row in line 1")
    try:
        return [c.strip() for c in next(csv.reader([text]))]
    except (csv.Error, StopIteration) as exc:
        raise InputError(f"{path}: line 1: cannot read the header row ({exc})") from None


def _locate_bad_cell(path: Path, names: list[str], chunk_rows: int) -> InputError:
    """Find the first cell that is not a number (the slow path, only after a failure)."""
    row0 = 1
    try:
        with _guarded(path, chunk_rows) as (fh, guard), \
                pd.read_csv(fh, chunksize=chunk_rows, dtype=str, engine="c",
                            encoding="utf-8-sig", header=0, names=names) as reader:
            for frame in reader:
                guard.start_block()
                for name in names:
                    s = frame[name]
                    num = pd.to_numeric(s.str.strip(), errors="coerce")
                    bad = np.flatnonzero(num.isna().to_numpy() & s.notna().to_numpy())
                    if bad.size:
                        value = s.iloc[int(bad[0])]
                        return InputError(f"{path}: column {name}: not a number {value!r} "
                                          f"at {rows_text([row0 + int(bad[0])])}")
                row0 += len(frame)
    except (ValueError, pd.errors.ParserError, OverflowError) as exc:
        return InputError(f"{path}: cannot parse CSV: {_first_line(exc)}")
    return InputError(f"{path}: cannot parse CSV (a cell that is not a number)")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def read_csv_record(path: str | Path, fs_hz: float | None = None,
                    interpolate_gaps: bool = False, chunk_rows: int = CHUNK_ROWS) -> Record:
    """Read and validate a CSV record.

    Parameters
    ----------
    path : path
        CSV file with a header row (columns: module docstring).
    fs_hz : float, optional
        Sample rate [Hz]; required without a ``time_s`` column, checked against it
        (within 1 %) with one.
    interpolate_gaps : bool
        Fill missing samples and non-finite values by linear interpolation
        (:mod:`enginehealth.measurement.validate`); otherwise they are refused.
    chunk_rows : int
        Rows parsed per block.

    Returns
    -------
    Record

    Raises
    ------
    InputError
        Unreadable file, bad column names, a cell that is not a number, non-finite
        values, a time column that is not strictly increasing or uniform; the message
        names the file, the column and the row.
    """
    path = Path(path)
    where = str(path)
    if fs_hz is not None:
        require_sample_rate(float(fs_hz), where, "--fs")
    names = _read_header(path)
    specs = [parse_column(n, where) for n in names]
    _check_specs(specs, where, fs_hz is not None)
    has_time = TIME_COLUMN in names
    data_names = [n for n in names if n != TIME_COLUMN]
    capacity = _estimate_rows(path)

    def read(na_filter: bool) -> tuple[_Columns, TimeBase | None, int]:
        timebase = TimeBase(where, TIME_COLUMN, interpolate_gaps) if has_time else None
        cols = _Columns(data_names, capacity)
        rows = 0
        with _guarded(path, chunk_rows) as (fh, guard), \
                pd.read_csv(fh, chunksize=chunk_rows, dtype=np.float64, engine="c",
                            encoding="utf-8-sig", header=0, names=names,
                            na_filter=na_filter) as reader:
            for frame in reader:
                guard.start_block()
                values = {n: frame[n].to_numpy(dtype=np.float64) for n in data_names}
                index = timebase.feed(frame[TIME_COLUMN].to_numpy(dtype=np.float64)) \
                    if timebase is not None else None
                rows += len(frame)
                cols.add(values, index)
                del frame, values
        return cols, timebase, rows

    try:
        try:
            # fast path: no test for empty cells; "nan" and "inf" still parse as numbers
            cols, timebase, rows = read(na_filter=False)
        except ValueError:
            # an empty cell or a word: parse again, empty cells as NaN
            cols, timebase, rows = read(na_filter=True)
    except InputError:
        raise
    except pd.errors.EmptyDataError:
        raise InputError(f"{where}: no data rows after the header") from None
    except pd.errors.ParserError as exc:
        raise InputError(f"{where}: cannot parse CSV: {_first_line(exc)}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{where}: not a UTF-8 text CSV file ({exc.reason})") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot read record ({exc.strerror or exc})") from None
    except (ValueError, OverflowError):
        raise _locate_bad_cell(path, names, chunk_rows) from None
    if rows == 0:
        raise InputError(f"{where}: no data rows after the header")
    notes: list[str] = []
    missing = 0
    if timebase is not None:
        fs = timebase.finish()
        require_sample_rate(fs, where, f"from column {TIME_COLUMN}")
        t0 = timebase.t0_s
        missing = timebase.missing
        if fs_hz is not None and abs(fs / fs_hz - 1.0) > 0.01:
            raise InputError(f"{where}: --fs {fs_hz:g} Hz disagrees with column {TIME_COLUMN}, "
                             f"which gives {fs:.6g} Hz; drop --fs or fix the record")
    else:
        assert fs_hz is not None
        fs, t0 = float(fs_hz), 0.0
    channels, warns, filled = _channels(cols, specs, where, fs, interpolate_gaps,
                                        lines=missing == 0)
    total = missing + filled
    if total:
        n = channels[0].values.size
        if total > MAX_FILL_FRACTION * n:
            raise InputError(f"{where}: {total} of {n} samples would be interpolated "
                             f"({total / n:.2%}); at most {MAX_FILL_FRACTION:.0%} may be")
        notes.append(f"{where}: --interpolate-gaps filled {missing} missing sample(s) and "
                     f"{filled} non-finite value(s) by linear interpolation")
    return Record(where, fs, t0, tuple(channels), tuple(notes), tuple(warns), lines=True)


def _channels(cols: _Columns, specs: Sequence[ColumnSpec], where: str, fs: float,
              interpolate: bool, lines: bool) -> tuple[list[Channel], list[str], int]:
    """Concatenate, check and convert each data column."""
    channels, warns, filled = [], [], 0
    word = "row" if lines else "sample"
    for spec in specs:
        if spec.kind == "time":
            continue
        v = cols.column(spec.column)
        if interpolate:
            filled = max(filled, fill_nonfinite(v, where, spec.column, fs, lines=lines,
                                                word=word))
        else:
            require_finite(v, where, spec.column, lines=lines)
        require_bounded(v, where, spec.column, lines=lines, word=word)
        if spec.kind == "vibration":
            w = clipping_warning(v, where, spec.column, lines=lines)
            if w:
                warns.append(w)
            if spec.unit == "g":
                v *= STANDARD_GRAVITY_M_S2
        channels.append(Channel(spec, v))
    return channels, warns, filled


# --------------------------------------------------------------------------------------
# WAV
# --------------------------------------------------------------------------------------

def load_channel_map(path: str | Path) -> dict[int, tuple[ColumnSpec, float]]:
    """Read a WAV channel map (module docstring): channel number -> (column, full scale).

    Raises
    ------
    ConfigError
        Unreadable file, invalid TOML, unknown keys, bad channel numbers, column names
        or full-scale values; the message names the file and the key.
    """
    path = Path(path)
    data = parse_toml_file(path, "channel map")
    extra = [k for k in data if k != "channels"]
    if extra:
        raise ConfigError(f"{path}: unknown key {extra[0]!r}{closest(extra[0], ['channels'])};"
                          " a channel map holds [channels.<n>] tables")
    table = data.get("channels")
    if not isinstance(table, dict) or not table:
        raise ConfigError(f"{path}: no [channels.<n>] table (n counts from 1), e.g. "
                          "[channels.1] column = \"piston_accel_g\", full_scale = 50.0")
    out: dict[int, tuple[ColumnSpec, float]] = {}
    for key, body in table.items():
        where = f"{path}: channels.{key}"
        if not key.isdigit() or int(key) < 1:
            raise ConfigError(f"{where}: channel numbers are integers from 1, got {key!r}")
        if not isinstance(body, dict):
            raise ConfigError(f"{where}: expected a table with 'column' and 'full_scale'")
        for k in body:
            if k not in ("column", "full_scale"):
                raise ConfigError(f"{where}: unknown key {k!r}"
                                  f"{closest(k, ['column', 'full_scale'])}; allowed keys: "
                                  "column, full_scale")
        column = body.get("column")
        if not isinstance(column, str):
            raise ConfigError(f"{where}.column: expected a column name such as "
                              f"'piston_accel_g', got {column!r}")
        try:
            spec = parse_column(column, f"{where}.column")
        except InputError as exc:
            raise ConfigError(str(exc)) from None
        if spec.kind == "time":
            raise ConfigError(f"{where}.column: a WAV file has no time column; its sample "
                              "rate is in the file")
        scale = body.get("full_scale", 1.0)
        if isinstance(scale, bool) or not isinstance(scale, int | float) \
                or not math.isfinite(scale) or scale <= 0:
            raise ConfigError(f"{where}.full_scale: expected a finite number > 0 (the value "
                              f"of a full-scale sample in the column's unit), got {scale!r}")
        out[int(key)] = (spec, float(scale))
    return out


def _wav_scale(dtype: np.dtype) -> tuple[float, float]:
    """(offset, divisor) that map a WAV sample to [-1, 1)."""
    if dtype == np.uint8:
        return 128.0, 128.0
    if np.issubdtype(dtype, np.integer):
        return 0.0, float(2 ** (8 * dtype.itemsize - 1))
    return 0.0, 1.0


def _wav_layout(path: Path, where: str) -> int:
    """Check a WAV header before the samples are read; return bytes per sample.

    Refuses what :mod:`scipy.io.wavfile` would trip over with a raw error or read
    without bound: no RIFF/WAVE header, a truncated chunk header, no ``fmt `` or
    ``data`` chunk, zero channels, a sample container of zero bytes, a zero sample
    rate, or a data chunk that claims more bytes than the file holds.
    """
    def bad(why: str) -> InputError:
        return InputError(f"{where}: not a readable WAV file ({why})")

    with open_regular(path, "record", InputError) as fh:
        size = os.fstat(fh.fileno()).st_size
        head = fh.read(12)
        if len(head) < 12 or head[:4] not in (b"RIFF", b"RIFX", b"RF64") \
                or head[8:12] != b"WAVE":
            raise bad("no RIFF/WAVE header")
        endian = ">" if head[:4] == b"RIFX" else "<"
        pos, fmt = 12, None
        while True:
            chunk = fh.read(8)
            if len(chunk) < 8:
                raise bad("no data chunk" if fmt else "no fmt chunk")
            cid, csize = chunk[:4], struct.unpack(endian + "I", chunk[4:])[0]
            pos += 8
            if cid == b"fmt ":
                body = fh.read(16)
                if csize < 16 or len(body) < 16:
                    raise bad("fmt chunk too short")
                _, channels, rate, _, block_align, bits = struct.unpack(endian + "HHIIHH",
                                                                         body)
                if channels < 1:
                    raise bad("the header gives 0 channels")
                if block_align // channels < 1 or bits < 1:
                    raise bad(f"the header gives a sample of {block_align} bytes per "
                              f"frame of {channels} channel(s) and {bits} bits")
                if rate < 1:
                    raise bad("the header gives a sample rate of 0 Hz")
                fmt = block_align // channels
            elif cid == b"data":
                if fmt is None:
                    raise bad("data chunk before the fmt chunk")
                if head[:4] != b"RF64" and csize > size - pos:
                    raise bad(f"the data chunk claims {csize} bytes, the file holds "
                              f"{size - pos} after its header: a file cut short?")
                return fmt
            pos += csize + (csize & 1)
            if pos > size:
                raise bad(f"chunk {cid!r} runs past the end of the file")
            fh.seek(pos)


def read_wav_record(path: str | Path, channel_map: str | Path | None = None,
                    interpolate_gaps: bool = False) -> Record:
    """Read a WAV record with its channel map.

    Parameters
    ----------
    path : path
        WAV file (PCM 8/16/24/32-bit or float).
    channel_map : path, optional
        Channel map TOML; by default the ``.toml`` file beside the WAV with its stem.
    interpolate_gaps : bool
        Fill non-finite samples of float WAV files (see :func:`read_csv_record`).

    Raises
    ------
    InputError
        Unreadable WAV, no channel map, a mapped channel the file does not have.
    ConfigError
        An invalid channel map.
    """
    from scipy.io import wavfile

    path = Path(path)
    where = str(path)
    map_path = Path(channel_map) if channel_map is not None else path.with_suffix(".toml")
    if channel_map is None and not map_path.is_file():
        raise InputError(
            f"{where}: a WAV record needs a channel map naming each channel: write "
            f"{map_path} (or pass --channel-map FILE) with a table per channel, e.g. "
            "[channels.1] column = \"piston_accel_g\", full_scale = 50.0")
    mapping = load_channel_map(map_path)
    sample_bytes = _wav_layout(path, where)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # unknown chunks of logger files
            # memory-mapped where numpy has the container size; 24-bit (3-byte) and other
            # packed samples are read and widened by scipy (the data size is checked)
            rate, data = wavfile.read(path, mmap=sample_bytes in (1, 2, 4, 8))
    except OSError as exc:
        raise InputError(f"{where}: cannot read record ({exc.strerror or exc})") from None
    except Exception as exc:  # noqa: BLE001 - any failure of the parser on these bytes
        raise InputError(f"{where}: not a readable WAV file ({type(exc).__name__}: "
                         f"{_first_line(exc)})") from None
    require_sample_rate(float(rate), where, "WAV header")
    if data.size == 0:
        raise InputError(f"{where}: a record needs more than one sample; the WAV file "
                         "holds none")
    data2 = data.reshape(data.shape[0], -1)
    n_ch = data2.shape[1]
    specs = []
    for ch, (spec, _) in sorted(mapping.items()):
        if ch > n_ch:
            raise InputError(f"{where}: channel map {map_path} names channel {ch} "
                             f"({spec.column}), but the file has {n_ch} channel(s)")
        specs.append(spec)
    _check_specs(specs, f"{where} (channel map {map_path})", True)
    offset, divisor = _wav_scale(data2.dtype)
    channels, warns, notes = [], [], []
    filled = 0
    for ch, (spec, full_scale) in sorted(mapping.items()):
        v = np.array(data2[:, ch - 1], dtype=np.float64)
        # clipping is judged against this full scale (sensor checks), not the record's max
        integer = np.issubdtype(data2.dtype, np.integer)
        top = (divisor - 1.0) / divisor if integer else 1.0
        unit = STANDARD_GRAVITY_M_S2 if spec.unit == "g" else 1.0
        ch_full_scale = full_scale * top * unit
        ch_step = full_scale / divisor * unit if integer else None
        finite = np.isfinite(v)
        with np.errstate(over="ignore", invalid="ignore"):
            if offset:
                v -= offset
            v *= full_scale / divisor
        overflow = finite & ~np.isfinite(v)
        if overflow.any():  # finite samples that full_scale took past float64
            require_bounded(np.where(overflow, np.inf, 0.0), where,
                            f"{spec.column} (channel {ch})", lines=False, word="sample")
        if interpolate_gaps:
            filled = max(filled, fill_nonfinite(v, where, spec.column, float(rate),
                                                lines=False, word="sample"))
        else:
            require_finite(v, where, spec.column, lines=False)
        require_bounded(v, where, f"{spec.column} (channel {ch})", lines=False,
                        word="sample")
        if spec.unit == "g":
            v *= STANDARD_GRAVITY_M_S2
        channels.append(Channel(spec, v, ch_full_scale, ch_step))
    unmapped = [str(i + 1) for i in range(n_ch) if i + 1 not in mapping]
    if unmapped:
        notes.append(f"{where}: channel(s) {', '.join(unmapped)} not in the channel map, "
                     "ignored")
    if filled:
        notes.append(f"{where}: --interpolate-gaps filled {filled} non-finite sample(s)")
    del data, data2
    if channels[0].values.size < 2:
        raise InputError(f"{where}: a record needs more than one sample")
    return Record(where, float(rate), 0.0, tuple(channels), tuple(notes), tuple(warns),
                  lines=False)


# --------------------------------------------------------------------------------------
# dispatch and path expansion
# --------------------------------------------------------------------------------------

def read_record(path: str | Path, fs_hz: float | None = None,
                channel_map: str | Path | None = None,
                interpolate_gaps: bool = False) -> Record:
    """Read a record by its ending: ``.wav`` as WAV, anything else as CSV.

    See :func:`read_csv_record` and :func:`read_wav_record`.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such record file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory (give it alone to assess every record "
                         "in it)")
    if path.suffix.lower() == ".wav":
        if fs_hz is not None:
            raise InputError(f"{path}: --fs applies to CSV records without {TIME_COLUMN}; "
                             "a WAV file carries its own sample rate")
        return read_wav_record(path, channel_map, interpolate_gaps)
    return read_csv_record(path, fs_hz, interpolate_gaps)


def _has_magic(text: str) -> bool:
    return any(ch in text for ch in "*?[")


def expand_record_paths(args: Iterable[str | Path]) -> list[Path]:
    """Record files named by files, directories (their ``.csv`` / ``.wav`` files) or globs.

    Results keep the order given (each directory and glob sorted by name), without
    duplicates: a file reached by two paths (``a.csv`` and ``./a.csv``, a directory and
    a file in it, a symbolic link and its target) is kept once, under the first path
    given.

    Raises
    ------
    InputError
        A directory without records, or a pattern that matches nothing.
    """
    out: list[Path] = []
    seen: set[str] = set()
    for arg in args:
        p = Path(arg)
        if p.is_dir():
            found = sorted(q for q in p.iterdir()
                           if q.is_file() and q.suffix.lower() in RECORD_SUFFIXES)
            if not found:
                raise InputError(f"{p}: directory holds no record "
                                 f"({' or '.join(RECORD_SUFFIXES)} files)")
        elif not p.exists() and _has_magic(str(arg)):
            found = sorted(Path(q) for q in glob.glob(str(arg))
                           if Path(q).is_file() and Path(q).suffix.lower() in RECORD_SUFFIXES)
            if not found:
                raise InputError(f"{arg}: no record file matches this pattern")
        else:
            found = [p]
        for q in found:
            key = os.path.realpath(q)
            if key not in seen:
                seen.add(key)
                out.append(q)
    return out


def describe(record: Record) -> dict[str, Any]:
    """Plain facts of a record for reports."""
    return {"path": record.path, "fs_hz": record.fs_hz, "samples": record.n_samples,
            "duration_s": record.duration_s,
            "columns": [c.spec.column for c in record.channels]}
