"""HDF5 records (``.h5``, ``.hdf5``): the fast binary path for long records.

Layout
------
One one-dimensional numeric dataset per column, anywhere in the file (groups are
walked), named with the column grammar (:mod:`~enginehealth.measurement.formats.common`)
or named in a channel map by its path (``"vib/ch1"``) or its name (``"ch1"``). The
sample rate is the root attribute ``fs_hz`` [Hz] (a dataset's own ``fs_hz`` attribute
takes precedence), or a ``time_s`` dataset, or ``--fs``; a root attribute ``t0_s`` [s]
gives the first sample's time. A dataset's ``unit`` attribute, when present, must be its
column's unit (``"m/s^2"``, ``"g"``, ``"mm/s"``, ``"rpm"``). float32 and integer datasets
are converted to float64 once while they are read.

Why HDF5 (and not Parquet): the same library (h5py) reads MATLAB v7.3 files, which are
HDF5 files, so one optional dependency serves both; a contiguous dataset is read with
one ``read_direct`` straight into the record's float64 array (no intermediate table, no
second copy); per-channel attributes carry the unit and the rate the way TDMS and UFF
do; and it is what MATLAB, LabVIEW and Python DAQ tools write without a columnar
engine. :func:`write_hdf5_record` writes this layout (e.g. to convert a large CSV once).

Hostile files: anything h5py cannot open is refused as "not a readable HDF5 file";
a dataset whose samples live in another file (external raw storage, a virtual dataset)
is refused before anything is read (a record is one file: external storage was followed
to any file, and blocked on a FIFO); links to other files are not followed;
datasets that are not one row of real numbers (strings, compound, 2-D) are refused by
:mod:`~enginehealth.measurement.formats.arrays` when they are mapped or named like a
column, ignored with a note otherwise (metadata). Sizes are checked before anything is
allocated: an unfiltered dataset must store every sample it declares (never-written
samples are fill values, not a record), a compressed one something, and all of them
together may take at most :data:`~enginehealth.measurement.formats.common.MAX_EXPANSION`
times the file's size as float64 (:class:`~.common.DecodedBudget`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from enginehealth.errors import InputError
from enginehealth.fileio import open_regular
from enginehealth.measurement.formats.arrays import RawChannel, assemble
from enginehealth.measurement.formats.common import (
    DecodedBudget,
    Record,
    check_unit,
    first_line,
    optional_module,
    parse_column,
    size_text,
)

#: Largest number of datasets read from one file.
MAX_DATASETS = 4096

__all__ = ["MAX_DATASETS", "read_hdf5_record", "write_hdf5_record", "hdf5_channels"]


def _text(value: Any) -> str | None:  # noqa: ANN401 - an HDF5 attribute of any type
    if value is None:
        return None
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray) and value.size == 1:
        return _text(value.reshape(-1)[0])
    return str(value)


def _number(value: Any, where: str, name: str) -> float | None:  # noqa: ANN401
    if value is None:
        return None
    try:
        x = float(np.asarray(value, dtype=np.float64).reshape(-1)[0])
    except (TypeError, ValueError, IndexError):
        raise InputError(f"{where}: attribute {name} = {value!r} is not a number") from None
    if not np.isfinite(x):
        raise InputError(f"{where}: attribute {name} = {x!r} is not finite")
    return x


def refuse_foreign_storage(ds: Any, name: str, where: str) -> None:  # noqa: ANN401
    """Refuse a dataset whose samples live outside the file.

    HDF5 lets a dataset's raw data be *external* (bytes of any other file, such as
    ``/etc/passwd`` or a FIFO that blocks for ever) or *virtual* (a view of datasets of
    other files). A record is one file: such datasets are refused before they are read.

    Raises
    ------
    InputError
        Names the file and the dataset.
    """
    external = ds.external
    if external:
        raise InputError(f"{where}: dataset {name!r} keeps its samples in another file "
                         "(HDF5 external storage); a record must hold its own samples: "
                         "copy them into the file")
    if ds.is_virtual:
        raise InputError(f"{where}: dataset {name!r} is a virtual dataset (a view of other "
                         "files); a record must hold its own samples: copy them into the "
                         "file")


def check_stored(ds: Any, name: str, n: int, where: str) -> None:  # noqa: ANN401
    """Refuse a dataset that declares more samples than the file stores.

    An unfiltered dataset stores each sample: fewer stored bytes than its samples need
    mean samples that were never written (HDF5 returns its fill value for them, so a
    1.5 kB file can declare 2e8 samples). A compressed dataset must store something;
    how far it may expand is :class:`~.common.DecodedBudget`'s to bound.

    Raises
    ------
    InputError
        Names the file, the dataset, what it declares and what is stored.
    """
    if n == 0:
        return
    stored = int(ds.id.get_storage_size())
    filtered = ds.id.get_create_plist().get_nfilters() > 0
    need = n * ds.dtype.itemsize
    if stored == 0 or (not filtered and stored < need):
        raise InputError(f"{where}: dataset {name!r} declares {n} samples "
                         f"({size_text(need)}) but the file stores "
                         f"{size_text(stored)} of them; samples that were never written "
                         "are not a record")


def hdf5_channels(h5: Any, where: str, skip: tuple[str, ...] = ()  # noqa: ANN401
                  ) -> tuple[list[RawChannel], list[str]]:
    """The one-dimensional numeric datasets of an open h5py file, and what was skipped.

    Parameters
    ----------
    h5 : h5py.File
        Open file.
    where : str
        The file, for messages.
    skip : tuple of str
        Top-level names not to walk (MATLAB's ``#refs#``).
    """
    h5py = optional_module("h5py", "h5py", "HDF5 records")
    datasets: list[tuple[str, Any]] = []

    def visit(name: str, obj: Any) -> None:  # noqa: ANN401
        if isinstance(obj, h5py.Dataset) and name.split("/")[0] not in skip:
            datasets.append((name, obj))
            if len(datasets) > MAX_DATASETS:
                raise InputError(f"{where}: more than {MAX_DATASETS} datasets; is this a "
                                 "record?")

    h5.visititems(visit)
    for name, ds in datasets:
        refuse_foreign_storage(ds, name, where)
    budget = DecodedBudget(where, h5.id.get_filesize())
    fs_root = _number(h5.attrs.get("fs_hz"), where, "fs_hz")
    t0 = _number(h5.attrs.get("t0_s"), where, "t0_s") or 0.0
    raw: list[RawChannel] = []
    skipped: list[str] = []
    for name, ds in datasets:
        short = name.rsplit("/", 1)[-1]
        numeric = ds.dtype.kind in "iufb" and ds.dtype.fields is None
        shape = tuple(ds.shape) if ds.shape is not None else ()
        vector = len([d for d in shape if d != 1]) <= 1 and len(shape) >= 1
        if not (numeric and vector):
            skipped.append(name)
            continue
        n = int(np.prod(shape))
        check_stored(ds, name, n, where)
        budget.take(n, f"dataset {name!r}")
        values = np.empty(n, dtype=np.float64)
        if n:
            if ds.dtype.kind in "iuf":  # HDF5 converts while it reads: one copy
                ds.read_direct(values.reshape(shape))
            else:
                values[:] = np.asarray(ds[()], dtype=np.float64).reshape(-1)
        fs = _number(ds.attrs.get("fs_hz"), where, f"fs_hz of dataset {name!r}") or fs_root
        if fs is not None and fs <= 0:
            raise InputError(f"{where}: fs_hz = {fs!r} must be > 0")
        raw.append(RawChannel(name, values, _text(ds.attrs.get("unit")),
                              None if fs is None else 1.0 / fs, t0,
                              short if short != name else None, owned=True))
    return raw, skipped


def read_hdf5_record(path: str | Path, channel_map: str | Path | None = None,
                     fs_hz: float | None = None, interpolate_gaps: bool = False) -> Record:
    """Read an HDF5 record (module docstring).

    Parameters
    ----------
    path : path
        HDF5 file.
    channel_map : path, optional
        Channel map (dataset path or name -> column); by default ``RECORD.toml`` beside
        the file when it exists.
    fs_hz : float, optional
        Sample rate [Hz] (``--fs``); overrides the file's ``fs_hz`` / ``time_s``.
    interpolate_gaps : bool
        Fill short gaps (``--interpolate-gaps``).

    Raises
    ------
    InputError
        h5py missing (names the ``daq`` extra), an unreadable file, or a failed check.
    """
    h5py = optional_module("h5py", "h5py", "HDF5 records")
    path = Path(path)
    where = str(path)
    with open_regular(path, "record", InputError):
        pass  # refuses a directory, FIFO or device before h5py opens it
    try:
        with h5py.File(path, "r") as h5:
            raw, skipped = hdf5_channels(h5, where)
    except InputError:
        raise
    except OSError as exc:
        raise InputError(f"{where}: not a readable HDF5 file ({first_line(exc)})") from None
    except Exception as exc:  # noqa: BLE001 - any failure of the library on these bytes
        raise InputError(f"{where}: not a readable HDF5 file ({type(exc).__name__}: "
                         f"{first_line(exc)})") from None
    record = assemble(where, "hdf5", raw, channel_map, path.with_suffix(".toml"), fs_hz,
                      interpolate_gaps)
    if skipped:
        record = _with_note(record, f"{where}: dataset(s) {', '.join(map(repr, skipped))} "
                                    "are not one row of numbers, ignored")
    return record


def _with_note(record: Record, note: str) -> Record:
    return dataclasses.replace(record, notes=(*record.notes, note))


def write_hdf5_record(path: str | Path, columns: Mapping[str, np.ndarray], fs_hz: float,
                      units: Mapping[str, str] | None = None, t0_s: float = 0.0,
                      dtype: str = "float64") -> Path:
    """Write columns in the layout :func:`read_hdf5_record` reads, atomically.

    Parameters
    ----------
    path : path
        Output file (written beside as ``.part`` and renamed: nothing half-written).
    columns : mapping of str to ndarray
        Column name (the column grammar) -> samples, all of one length.
    fs_hz : float
        Sample rate [Hz], stored as the root attribute ``fs_hz``.
    units : mapping of str to str, optional
        Unit attribute per column (e.g. ``{"piston_accel_g": "g"}``).
    t0_s : float
        Time of the first sample [s].
    dtype : str
        Stored sample type (``"float64"`` or ``"float32"``: half the bytes, 24 bits of
        mantissa, ample for any accelerometer's ADC).

    Raises
    ------
    InputError
        A name outside the column grammar, unequal lengths, or h5py missing.
    """
    h5py = optional_module("h5py", "h5py", "HDF5 records")
    path = Path(path)
    lengths = {int(np.asarray(v).size) for v in columns.values()}
    if len(lengths) != 1:
        raise InputError(f"{path}: columns differ in length ({sorted(lengths)})")
    for name in columns:
        parse_column(name, str(path))
    part = path.with_name(path.name + ".part")
    try:
        with h5py.File(part, "w") as h5:
            h5.attrs["fs_hz"] = float(fs_hz)
            h5.attrs["t0_s"] = float(t0_s)
            for name, values in columns.items():
                ds = h5.create_dataset(name, data=np.asarray(values, dtype=dtype))
                if units and name in units:
                    check_unit(units[name], parse_column(name, str(path)),
                               f"{path}: column {name!r}")
                    ds.attrs["unit"] = units[name]
        os.replace(part, path)
    finally:
        if part.exists():
            part.unlink()
    return path
