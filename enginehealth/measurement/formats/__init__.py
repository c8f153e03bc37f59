"""One reader per record format, chosen by the file's ending.

=================  ==========================================  ==========================
ending             format                                      library
=================  ==========================================  ==========================
``.csv`` (other)   CSV with a header row                       pandas (C parser)
``.wav``           WAV, PCM 8/16/24/32-bit or float            scipy.io.wavfile
``.tdms``          NI TDMS                                     npTDMS (``daq`` extra)
``.uff``, ``.unv`` Universal File Format, datasets 58 / 58b    pyuff (``daq`` extra)
``.mat``           MATLAB v4-v7 (v7.3 is HDF5: read by h5py)   scipy.io (h5py for v7.3)
``.h5``, ``.hdf5`` HDF5, one dataset per column: the fast path  h5py (``daq`` extra)
=================  ==========================================  ==========================

All of them name their signals with one column grammar and validate them alike
(:mod:`~enginehealth.measurement.formats.common`,
:mod:`~enginehealth.measurement.formats.arrays`).
"""

from __future__ import annotations

from pathlib import Path

from enginehealth.measurement.formats.common import Record

#: Ending -> format name, for every format a directory or glob collects.
SUFFIX_FORMATS: tuple[tuple[str, str], ...] = (
    (".csv", "csv"), (".wav", "wav"), (".tdms", "tdms"), (".uff", "uff58"),
    (".unv", "uff58"), (".mat", "mat"), (".h5", "hdf5"), (".hdf5", "hdf5"),
)

__all__ = ["SUFFIX_FORMATS", "format_of", "read_by_format"]


def format_of(path: str | Path) -> str:
    """Format name of a record by its ending (anything unknown is read as CSV)."""
    suffix = Path(path).suffix.lower()
    return next((f for s, f in SUFFIX_FORMATS if s == suffix), "csv")


def read_by_format(path: Path, fs_hz: float | None, channel_map: str | Path | None,
                   interpolate_gaps: bool, ignore_unknown_columns: bool = False) -> Record:
    """Read ``path`` with the reader of its format (see the module table).

    The readers are imported here, when a file of their format is read, so that the
    optional libraries are needed only for their formats. ``ignore_unknown_columns``
    applies to CSV files (the named formats ignore unmapped channels anyway).
    """
    fmt = format_of(path)
    if fmt == "wav":
        from enginehealth.measurement.formats.wav import read_wav_record

        return read_wav_record(path, channel_map, interpolate_gaps)
    if fmt == "tdms":
        from enginehealth.measurement.formats.tdms import read_tdms_record

        return read_tdms_record(path, channel_map, fs_hz, interpolate_gaps)
    if fmt == "uff58":
        from enginehealth.measurement.formats.uff import read_uff_record

        return read_uff_record(path, channel_map, fs_hz, interpolate_gaps)
    if fmt == "mat":
        from enginehealth.measurement.formats.matlab import read_mat_record

        return read_mat_record(path, channel_map, fs_hz, interpolate_gaps)
    if fmt == "hdf5":
        from enginehealth.measurement.formats.hdf5 import read_hdf5_record

        return read_hdf5_record(path, channel_map, fs_hz, interpolate_gaps)
    from enginehealth.measurement.formats.csvfile import read_csv_record

    return read_csv_record(path, fs_hz, interpolate_gaps, channel_map=channel_map,
                           ignore_unknown_columns=ignore_unknown_columns)
