"""MATLAB records (``.mat``): v4/v5/v7 through :mod:`scipy.io`, v7.3 through h5py.

Each numeric vector variable is one column, named with the column grammar
(``piston_accel_g = ...``) or named in a channel map by its variable name. The sample
rate is a scalar variable ``fs_hz`` [Hz], or a ``time_s`` vector, or ``--fs``. Scalars,
strings, structs and cell arrays are not channels: they are ignored and listed in the
notes. MATLAB stores no units with a variable, so the column name (or the map) states it.

A v7.3 MAT-file is an HDF5 file (MATLAB's ``save -v7.3``); scipy cannot read it. It is
read with h5py (the ``daq`` extra), its variables being the file's top-level datasets.

Sizes are bounded before scipy inflates anything: the file's elements are walked, the
samples numeric variables declare and the bytes compressed ones inflate to may take at
most :data:`~enginehealth.measurement.formats.common.MAX_EXPANSION` times the file's size
(:class:`~.common.DecodedBudget`); a v7.3 file gets the HDF5 reader's checks.
"""

from __future__ import annotations

import dataclasses
import os
import struct
import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np

from enginehealth.errors import InputError
from enginehealth.fileio import open_regular
from enginehealth.measurement.formats.arrays import RawChannel, assemble
from enginehealth.measurement.formats.common import (
    MAX_EXPANSION,
    MIN_DECODED_BYTES,
    DecodedBudget,
    Record,
    first_line,
    optional_module,
    size_text,
)
from enginehealth.measurement.formats.hdf5 import hdf5_channels

#: Name of the optional sample-rate variable [Hz].
FS_VARIABLE = "fs_hz"
#: Bytes at the start of an HDF5 file (MATLAB v7.3 writes a 512-byte header first).
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

__all__ = ["FS_VARIABLE", "read_mat_record"]


def _fs(values: np.ndarray, where: str) -> float:
    v = np.asarray(values)
    if v.size != 1 or v.dtype.kind not in "iuf":
        raise InputError(f"{where}: variable {FS_VARIABLE} must be one number (the sample "
                         f"rate [Hz]), got {v.dtype} of shape {v.shape}")
    fs = float(v.reshape(-1)[0])
    if not (np.isfinite(fs) and fs > 0):
        raise InputError(f"{where}: variable {FS_VARIABLE} = {fs!r} must be a finite rate > 0")
    return fs


def _is_hdf5(path: Path) -> bool:
    with open_regular(path, "record", InputError) as fh:
        head = fh.read(520)
    return head[512:520] == HDF5_SIGNATURE or head[:8] == HDF5_SIGNATURE


#: MAT v5 element types: a matrix, and a zlib-compressed element (one per variable).
_MI_MATRIX, _MI_COMPRESSED = 14, 15
#: MAT v5 array classes of numbers (double ... uint64): their samples are counted.
_NUMERIC_CLASSES = range(6, 16)
#: Compressed bytes fed to zlib at a time, and most bytes it may return at once.
_ZLIB_IN, _ZLIB_OUT = 1 << 16, 1 << 20


def _matrix_samples(head: bytes, order: str) -> int:
    """Elements a v5 ``miMATRIX`` element declares (0 for a class that is not
    numbers, or a header too short to tell): its array flags, then its dimensions."""
    if len(head) < 32:
        return 0
    flags = int(np.frombuffer(head, f"{order}u4", 1, 16)[0])
    if (flags & 0xFF) not in _NUMERIC_CLASSES:
        return 0
    word = int(np.frombuffer(head, f"{order}u4", 1, 24)[0])
    if word >> 16:  # small element: 4 bytes of data in the tag
        count, start = (word >> 16) // 4, 28
    else:
        count, start = int(np.frombuffer(head, f"{order}u4", 1, 28)[0]) // 4, 32
    count = min(count, (len(head) - start) // 4)
    dims = np.frombuffer(head, f"{order}i4", count, start).astype(object)
    return int(np.prod(np.maximum(dims, 0))) if count else 0


def _check_declared(path: Path, where: str) -> None:
    """Bound what a v5 MAT-file expands to before scipy decompresses any of it.

    scipy inflates each compressed variable whole (a 778 kB file of 1e8 compressed
    zeros took 3 GB): here the elements are walked, each compressed one is inflated in
    bounded pieces and counted, never kept, and the samples the numeric variables
    declare must fit :class:`~.common.DecodedBudget`; the inflated bytes must fit the
    same limit. Uncompressed elements are read by scipy from the file, bounded by its
    size. v4 files hold no compression.

    Raises
    ------
    InputError
        Names the file and the variable (or the element's position).
    """
    with open_regular(path, "record", InputError) as fh:
        size = os.fstat(fh.fileno()).st_size
        head = fh.read(128)
        if len(head) < 128 or head[126:128] not in (b"IM", b"MI"):
            return  # v4, or not a MAT-file: scipy says so
        order = "<" if head[126:128] == b"IM" else ">"
        budget = DecodedBudget(where, size)
        pos = 128
        while pos + 8 <= size:
            fh.seek(pos)
            mdtype, nbytes = np.frombuffer(fh.read(8), f"{order}u4", 2).tolist()
            if mdtype not in (_MI_MATRIX, _MI_COMPRESSED):
                return  # scipy refuses (or skips) it
            label = f"the variable at byte {pos}"
            if mdtype == _MI_MATRIX:
                _declared(struct.pack(f"{order}II", mdtype, nbytes)
                          + fh.read(min(nbytes, 4096)), order, budget, label)
            else:
                _inflate_counting(fh, nbytes, order, budget, label)
            pos += 8 + nbytes + (-(8 + nbytes) % 8 if mdtype == _MI_MATRIX else 0)


def _declared(header: bytes, order: str, budget: DecodedBudget, label: str) -> str:
    """Count the samples a v5 matrix header declares; its variable's name."""
    name = _matrix_name(header, order)
    samples = _matrix_samples(header, order)
    if samples:
        budget.take(samples, f"variable {name!r}" if name else label)
    return name


def _inflate_counting(fh: BinaryIO, nbytes: int, order: str, budget: DecodedBudget,
                      label: str) -> None:
    """Inflate one compressed element in bounded pieces, never kept: its header's
    declared samples and its inflated size are added to ``budget``."""
    z = zlib.decompressobj()
    head = b""
    name = None
    left = nbytes
    try:
        while left > 0 and not z.eof:
            data = fh.read(min(_ZLIB_IN, left))
            if not data:
                break
            left -= len(data)
            while data and not z.eof:
                out = z.decompress(data, _ZLIB_OUT)
                data = z.unconsumed_tail
                budget.inflated += len(out)
                if name is None:
                    head += out[:4096 - len(head)]
                    if len(head) >= 4096 or z.eof:
                        name = _declared(head, order, budget, label)
                if budget.inflated > budget.limit:
                    what = f"variable {name!r}" if name else label
                    raise InputError(
                        f"{budget.where}: {what} inflates to more than "
                        f"{size_text(budget.limit)}, more than a file of "
                        f"{size_text(budget.file_bytes)} may expand to (at most "
                        f"{MAX_EXPANSION}x its size or {size_text(MIN_DECODED_BYTES)}); "
                        "is this a record?")
        if name is None:
            _declared(head, order, budget, label)
    except zlib.error as exc:
        raise InputError(f"{budget.where}: not a readable MAT-file ({label}: {exc})") from None


def _u4(data: bytes, order: str, at: int) -> int:
    return int(np.frombuffer(data, f"{order}u4", 1, at)[0])


def _matrix_name(header: bytes, order: str) -> str:
    """The variable name in a v5 matrix header, or '' when it cannot be told."""
    try:
        word = _u4(header, order, 24)  # the dimensions' tag, after the array flags
        pos = 24 + (8 if word >> 16 else 8 + _u4(header, order, 28))
        pos += -pos % 8
        word = _u4(header, order, pos)
        n, start = (word >> 16, pos + 4) if word >> 16 else (_u4(header, order, pos + 4),
                                                            pos + 8)
        return header[start:start + min(n, 256)].decode("latin-1")
    except (ValueError, IndexError):
        return ""


def _v5_channels(path: Path, where: str) -> tuple[list[RawChannel], list[str]]:
    from scipy import io as sio

    _check_declared(path, where)
    try:
        data = sio.loadmat(path, squeeze_me=False, struct_as_record=True, mat_dtype=False)
    except OSError as exc:
        raise InputError(f"{where}: cannot read record ({exc.strerror or exc})") from None
    except Exception as exc:  # noqa: BLE001 - any failure of the parser on these bytes
        raise InputError(f"{where}: not a readable MAT-file ({type(exc).__name__}: "
                         f"{first_line(exc)})") from None
    fs = None
    raw: list[RawChannel] = []
    skipped: list[str] = []
    for name, value in data.items():
        if name.startswith("__"):
            continue
        v = np.asarray(value)
        if name == FS_VARIABLE:
            fs = _fs(v, where)
            continue
        vector = v.ndim >= 1 and len([d for d in v.shape if d != 1]) <= 1 and v.size > 1
        if v.dtype.kind in "iufb" and vector:
            raw.append(RawChannel(name, v.reshape(-1)))
        else:
            skipped.append(name)
    if fs is not None:
        raw = [dataclasses.replace(r, dt_s=1.0 / fs) for r in raw]
    return raw, skipped


def _v73_channels(path: Path, where: str) -> tuple[list[RawChannel], list[str]]:
    h5py = optional_module("h5py", "h5py", "MATLAB v7.3 records (HDF5 files)")
    try:
        with h5py.File(path, "r") as h5:
            # first: every dataset checked (external storage, declared sizes)
            raw, skipped = hdf5_channels(h5, where, skip=("#refs#", "#subsystem#"))
            fs = None
            link = h5.get(FS_VARIABLE, getlink=True)
            if isinstance(link, h5py.HardLink) and isinstance(h5[FS_VARIABLE], h5py.Dataset):
                fs = _fs(h5[FS_VARIABLE][()], where)  # visited (and checked) above
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of the library on these bytes
        raise InputError(f"{where}: not a readable MATLAB v7.3 (HDF5) file "
                         f"({type(exc).__name__}: {first_line(exc)})") from None
    raw = [r for r in raw if r.name != FS_VARIABLE and r.values.size > 1]
    if fs is not None:
        raw = [dataclasses.replace(r, dt_s=1.0 / fs) for r in raw]
    return raw, skipped


def read_mat_record(path: str | Path, channel_map: str | Path | None = None,
                    fs_hz: float | None = None, interpolate_gaps: bool = False) -> Record:
    """Read a MATLAB record (module docstring).

    Parameters
    ----------
    path : path
        MAT-file, v4 to v7.3.
    channel_map : path, optional
        Channel map (variable name -> column); by default ``RECORD.toml`` beside the file
        when it exists.
    fs_hz : float, optional
        Sample rate [Hz] (``--fs``); overrides ``fs_hz`` and ``time_s``.
    interpolate_gaps : bool
        Fill short gaps (``--interpolate-gaps``).

    Raises
    ------
    InputError
        An unreadable file (h5py missing for v7.3: names the ``daq`` extra) or a failed
        check.
    """
    path = Path(path)
    where = str(path)
    v73 = _is_hdf5(path)
    raw, skipped = (_v73_channels if v73 else _v5_channels)(path, where)
    record = assemble(where, "mat-v7.3" if v73 else "mat", raw, channel_map,
                      path.with_suffix(".toml"), fs_hz, interpolate_gaps)
    if skipped:
        record = dataclasses.replace(record, notes=(
            *record.notes, f"{where}: variable(s) {', '.join(map(repr, skipped))} are not "
                           "numeric vectors, ignored"))
    return record
