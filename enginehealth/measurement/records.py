"""Reading measured vibration records: the public entry points.

One module per format lives in :mod:`enginehealth.measurement.formats` (CSV, WAV, NI
TDMS, UFF 58, MATLAB, HDF5); they share the column grammar, the channel maps and the
checks (:mod:`enginehealth.measurement.formats.common`, whose docstring lists the
column names). This module dispatches by the file's ending, expands directories and
globs, and re-exports the names the rest of the package uses.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from enginehealth.errors import InputError
from enginehealth.measurement.formats import SUFFIX_FORMATS, format_of, read_by_format
from enginehealth.measurement.formats.common import (
    PULSE_COLUMNS,
    QUANTITY_UNITS,
    RPM_COLUMN,
    STANDARD_GRAVITY_M_S2,
    TIME_COLUMN,
    Channel,
    ColumnSpec,
    Record,
    load_channel_map,
    parse_channel_map,
    parse_column,
    valid_column_names,
)
from enginehealth.measurement.formats.csvfile import (
    CHUNK_ROWS,
    MAX_LINE_BYTES,
    MAX_MEAN_LINE_BYTES,
    read_csv_record,
)
from enginehealth.measurement.formats.wav import read_wav_record

#: File endings :func:`expand_record_paths` collects from a directory or glob.
RECORD_SUFFIXES = tuple(s for s, _ in SUFFIX_FORMATS)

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
    "describe",
    "expand_record_paths",
    "format_of",
    "load_channel_map",
    "parse_channel_map",
    "parse_column",
    "read_csv_record",
    "read_record",
    "read_wav_record",
    "valid_column_names",
]


def read_record(path: str | Path, fs_hz: float | None = None,
                channel_map: str | Path | None = None,
                interpolate_gaps: bool = False,
                ignore_unknown_columns: bool = False) -> Record:
    """Read a record by its ending (:mod:`enginehealth.measurement.formats`).

    Parameters
    ----------
    path : path
        Record file: ``.csv`` (and any other ending), ``.wav``, ``.tdms``, ``.uff`` /
        ``.unv``, ``.mat``, ``.h5`` / ``.hdf5``.
    fs_hz : float, optional
        Sample rate [Hz] (``--fs``): for files without a time base, and overriding the
        time base of those with one (a warning says so); refused for WAV files, whose
        header states the rate.
    channel_map : path, optional
        Channel map (``--channel-map``); by default ``RECORD.toml`` beside the file.
    interpolate_gaps : bool
        Fill short gaps by linear interpolation (``--interpolate-gaps``).
    ignore_unknown_columns : bool
        CSV: leave out header names that are not columns, with a note
        (``--ignore-unknown-columns``), instead of refusing the file.

    Raises
    ------
    InputError
        No such file, a directory, or what the format's reader refuses.
    ConfigError
        An invalid channel map.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such record file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory (give it alone to assess every record "
                         "in it)")
    if format_of(path) == "wav" and fs_hz is not None:
        raise InputError(f"{path}: --fs applies to records without a sample rate, or "
                         "overrides a time column; a WAV file carries its own sample rate")
    return read_by_format(path, fs_hz, channel_map, interpolate_gaps, ignore_unknown_columns)


def _has_magic(text: str) -> bool:
    return any(ch in text for ch in "*?[")


def expand_record_paths(args: Iterable[str | Path]) -> list[Path]:
    """Record files named by files, directories (their record files, by ending) or globs.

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
    return {"path": record.path, "format": record.source_format, "fs_hz": record.fs_hz,
            "samples": record.n_samples, "duration_s": record.duration_s,
            "columns": [c.spec.column for c in record.channels]}
