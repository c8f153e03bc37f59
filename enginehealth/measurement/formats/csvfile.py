"""CSV records: a header row of column names, one row per sample.

Columns follow :mod:`enginehealth.measurement.formats.common`. ``--fs`` gives the sample
rate of a file without ``time_s``, and overrides a ``time_s`` column that is there (its
time stamps printed with too few digits to be uniform, say): the record then says so in a
warning line, with the rate the time stamps give on average.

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
never to a line; both are refused with the file and the line number.
"""

from __future__ import annotations

import contextlib
import csv
import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from enginehealth.config import closest
from enginehealth.errors import InputError
from enginehealth.fileio import open_regular
from enginehealth.measurement.formats.common import (
    STANDARD_GRAVITY_M_S2,
    Channel,
    ColumnSpec,
    Record,
    allowed_text,
    check_specs,
    first_line,
    parse_channel_map,
    parse_column,
    valid_column_names,
)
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

#: Rows parsed per block.
CHUNK_ROWS = 1 << 20
#: Longest CSV line, header included [bytes].
MAX_LINE_BYTES = 1 << 16
#: Largest mean line length over one block of rows [bytes]: bounds the parser's memory
#: to about ``CHUNK_ROWS * MAX_MEAN_LINE_BYTES`` (512 MiB).
MAX_MEAN_LINE_BYTES = 512

__all__ = ["CHUNK_ROWS", "MAX_LINE_BYTES", "MAX_MEAN_LINE_BYTES", "read_csv_record"]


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


def _refuse_foreign_header(names: list[str], where: str) -> None:
    """Refuse a first line without one column name, without quoting it.

    Such a file is not a record (a password file, a manifest named by mistake): its
    text could be anyone's, and the message lands in reports (the fleet table's
    ``error`` column), so it names the field's position and the allowed names only.
    A header with at least one column name is a record's: a misspelt name in it is
    quoted, with the closest valid one.
    """
    for name in names:
        try:
            parse_column(name, where)
            return
        except InputError:
            continue
    raise InputError(f"{where}: line 1 is not a record's header: none of its {len(names)} "
                     f"field(s) is a column name (field 1{closest(names[0], valid_column_names())}"
                     f" is not); is this a CSV record? {allowed_text()}")


def _header_specs(names: list[str], where: str, channel_map: str | Path | None,
                  ignore_unknown: bool) -> tuple[dict[str, tuple[ColumnSpec, float | None]],
                                                 list[str]]:
    """Header name -> (column it is read as, full scale from the channel map or None),
    and the header names left out. A name the channel map keys is read as its entry's
    column; any other must be a column name; an unknown one is refused, unless a channel
    map is given or ``ignore_unknown``: then it is left out (and named in a note)."""
    mapped = parse_channel_map(channel_map, numbered=False) if channel_map is not None else {}
    absent = [k for k in mapped if k not in names]
    if absent:
        raise InputError(f"{channel_map}: channels.{absent[0]!r}: {where} has no column "
                         f"{absent[0]!r} (its header: {', '.join(map(repr, names))})")
    out: dict[str, tuple[ColumnSpec, float | None]] = {}
    ignored: list[str] = []
    for name in names:
        if name in mapped:
            out[name] = (mapped[name].spec, mapped[name].full_scale)
            continue
        try:
            out[name] = (parse_column(name, where), None)
        except InputError as exc:
            if channel_map is None and not ignore_unknown:
                raise InputError(f"{exc} (or map the file's columns with --channel-map, or "
                                 "leave unknown columns out with --ignore-unknown-columns)"
                                 ) from None
            ignored.append(name)
    return out, ignored


def _locate_bad_cell(path: Path, names: list[str], chunk_rows: int,
                     check: list[str] | None = None) -> InputError:
    """Find the first cell that is not a number (the slow path, only after a failure)
    among the columns ``check`` (default: all)."""
    row0 = 1
    try:
        with _guarded(path, chunk_rows) as (fh, guard), \
                pd.read_csv(fh, chunksize=chunk_rows, dtype=str, engine="c",
                            encoding="utf-8-sig", header=0, names=names) as reader:
            for frame in reader:
                guard.start_block()
                for name in names if check is None else check:
                    s = frame[name]
                    num = pd.to_numeric(s.str.strip(), errors="coerce")
                    bad = np.flatnonzero(num.isna().to_numpy() & s.notna().to_numpy())
                    if bad.size:
                        value = s.iloc[int(bad[0])]
                        return InputError(f"{path}: column {name}: not a number {value!r} "
                                          f"at {rows_text([row0 + int(bad[0])])}")
                row0 += len(frame)
    except (ValueError, pd.errors.ParserError, OverflowError) as exc:
        return InputError(f"{path}: cannot parse CSV: {first_line(exc)}")
    return InputError(f"{path}: cannot parse CSV (a cell that is not a number)")


def read_csv_record(path: str | Path, fs_hz: float | None = None,
                    interpolate_gaps: bool = False, chunk_rows: int = CHUNK_ROWS,
                    channel_map: str | Path | None = None,
                    ignore_unknown_columns: bool = False) -> Record:
    """Read and validate a CSV record.

    Parameters
    ----------
    path : path
        CSV file with a header row (columns: module docstring).
    fs_hz : float, optional
        Sample rate [Hz] (``--fs``); required without a ``time_s`` column, and it
        overrides one: the time stamps are then only parsed (every cell a number), not
        checked for uniform sampling, and a warning line says so with the rate they give
        on average (first to last stamp).
    interpolate_gaps : bool
        Fill missing samples and non-finite values by linear interpolation
        (:mod:`enginehealth.measurement.validate`); otherwise they are refused.
    chunk_rows : int
        Rows parsed per block.
    channel_map : path, optional
        Channel map keyed by header names (``[channels."Ch1 (g)"] column =
        "piston_accel_g"``, optional ``full_scale`` in the column's unit): a logger's
        columns read as the column grammar's, in its units (``_accel_g``,
        ``_accel_m_s2``, ``_velocity_mm_s``; ``time_s`` or ``time_ms``); header names
        the map leaves out are read by their own name when they are columns, else left
        out and named in a note.
    ignore_unknown_columns : bool
        Leave out (with a note naming them) header names that are not columns, instead
        of refusing the file.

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
    if channel_map is None and not ignore_unknown_columns:
        _refuse_foreign_header(names, where)
    columns, ignored = _header_specs(names, where, channel_map, ignore_unknown_columns)
    specs = [spec for spec, _ in columns.values()]
    check_specs(specs, where, fs_hz is not None)
    time_name = next((n for n, (sp, _) in columns.items() if sp.kind == "time"), None)
    time_scale = 1e-3 if time_name is not None and columns[time_name][0].unit == "ms" else 1.0
    has_time = time_name is not None
    data_names = [n for n in columns if n != time_name]
    kept = list(columns)
    capacity = _estimate_rows(path)
    ends = [np.nan, np.nan]  # first and last time stamp when --fs overrides time_s

    def read(na_filter: bool) -> tuple[_Columns, TimeBase | None, int]:
        timebase = TimeBase(where, time_name, interpolate_gaps) \
            if time_name is not None and fs_hz is None else None
        cols = _Columns(data_names, capacity)
        rows = 0
        ends[:] = [np.nan, np.nan]
        with _guarded(path, chunk_rows) as (fh, guard), \
                pd.read_csv(fh, chunksize=chunk_rows, dtype=np.float64, engine="c",
                            encoding="utf-8-sig", header=0, names=names,
                            usecols=kept if ignored else None,
                            na_filter=na_filter) as reader:
            for frame in reader:
                guard.start_block()
                values = {n: frame[n].to_numpy(dtype=np.float64) for n in data_names}
                index = None
                if timebase is not None:
                    index = timebase.feed(frame[time_name].to_numpy(dtype=np.float64)
                                          * time_scale)
                elif has_time and len(frame):
                    stamps = frame[time_name].to_numpy(dtype=np.float64) * time_scale
                    ends[0] = stamps[0] if rows == 0 else ends[0]
                    ends[1] = stamps[-1]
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
        raise InputError(f"{where}: cannot parse CSV: {first_line(exc)}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{where}: not a UTF-8 text CSV file ({exc.reason})") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot read record ({exc.strerror or exc})") from None
    except (ValueError, OverflowError):
        raise _locate_bad_cell(path, names, chunk_rows, kept) from None
    if rows == 0:
        raise InputError(f"{where}: no data rows after the header")
    notes: list[str] = []
    missing = 0
    override = None
    if timebase is not None:
        fs = timebase.finish()
        require_sample_rate(fs, where, f"from column {time_name}")
        t0 = timebase.t0_s
        missing = timebase.missing
    else:
        assert fs_hz is not None
        fs, t0 = float(fs_hz), 0.0
        if has_time:
            first, last = float(ends[0]), float(ends[1])
            t0 = first if np.isfinite(first) else 0.0
            span = (last - first) / (rows - 1) if rows > 1 else np.nan
            mean = (f"; they give {1.0 / span:.7g} Hz on average" if np.isfinite(span)
                    and span > 0 else "")
            override = (f"{where}: --fs {fs_hz:g} Hz overrides column {time_name} (its "
                        f"time stamps are not used{mean})")
    channels, warns, filled = _channels(cols, columns, where, fs, interpolate_gaps,
                                        lines=missing == 0)
    if ignored:
        notes.append(f"{where}: column(s) {', '.join(map(repr, ignored))} are not columns "
                     + ("of the channel map or " if channel_map is not None else "")
                     + "of the column grammar: ignored")
    if override is not None:
        warns.insert(0, override)
    total = missing + filled
    if total:
        n = channels[0].values.size
        if total > MAX_FILL_FRACTION * n:
            raise InputError(f"{where}: {total} of {n} samples would be interpolated "
                             f"({total / n:.2%}); at most {MAX_FILL_FRACTION:.0%} may be")
        notes.append(f"{where}: --interpolate-gaps filled {missing} missing sample(s) and "
                     f"{filled} non-finite value(s) by linear interpolation")
    return Record(where, fs, t0, tuple(channels), tuple(notes), tuple(warns), lines=True)


def _channels(cols: _Columns, columns: dict[str, tuple[ColumnSpec, float | None]],
              where: str, fs: float, interpolate: bool, lines: bool
              ) -> tuple[list[Channel], list[str], int]:
    """Concatenate, check and convert each data column (header name -> column read as,
    full scale in the column's unit or None)."""
    channels, warns, filled = [], [], 0
    word = "row" if lines else "sample"
    for name, (spec, full_scale) in columns.items():
        if spec.kind == "time":
            continue
        v = cols.column(name)
        label = name if name == spec.column else f"{name} (read as {spec.column})"
        if interpolate:
            filled = max(filled, fill_nonfinite(v, where, label, fs, lines=lines, word=word))
        else:
            require_finite(v, where, label, lines=lines)
        require_bounded(v, where, label, lines=lines, word=word)
        if spec.kind == "vibration":
            w = clipping_warning(v, where, label, lines=lines)
            if w:
                warns.append(w)
            if spec.unit == "g":
                v *= STANDARD_GRAVITY_M_S2
                full_scale = None if full_scale is None else full_scale * STANDARD_GRAVITY_M_S2
        channels.append(Channel(spec, v, full_scale=full_scale))
    return channels, warns, filled
