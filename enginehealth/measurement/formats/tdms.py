"""NI TDMS records (``.tdms``), read with npTDMS.

Each TDMS channel is one column. A channel is named ``"<group>/<channel>"``; a channel
map may use that or the bare channel name, and a channel whose bare name is a column
name (``piston_accel_g``) needs no map entry. The sample interval is the waveform
property ``wf_increment`` [s] (``wf_start_offset`` the first sample's time), which every
channel used must share; else a ``time_s`` channel; else ``--fs``. A channel's
``unit_string`` property, when set, must be its column's unit. npTDMS applies the file's
scaling (DAQmx raw data included), so values are in the stated unit. npTDMS's own log
lines (a truncated last segment, ...) become the record's warnings, not raw stderr.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from enginehealth.errors import InputError
from enginehealth.fileio import open_regular
from enginehealth.measurement.formats.arrays import RawChannel, assemble
from enginehealth.measurement.formats.common import Record, first_line, optional_module

__all__ = ["read_tdms_record"]


def _property(props: dict, key: str, where: str) -> float | None:
    value = props.get(key)
    if value is None:
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: property {key} = {value!r} is not a number") from None
    if not np.isfinite(x):
        raise InputError(f"{where}: property {key} = {x!r} is not finite")
    return x


class _Kept(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


@contextlib.contextmanager
def _library_log(nptdms: Any) -> Iterator[list[str]]:
    """npTDMS's warnings while reading, kept (its loggers print "[nptdms.reader
    WARNING] ..." to stderr through a handler of their own, issue 26 item 20)."""
    manager = nptdms.log.log_manager
    loggers = list(manager.loggers.values())
    kept = _Kept()
    for log in loggers:
        log.removeHandler(manager.console_handler)
        log.addHandler(kept)
    try:
        yield kept.lines
    finally:
        for log in loggers:
            log.removeHandler(kept)
            log.addHandler(manager.console_handler)


def read_tdms_record(path: str | Path, channel_map: str | Path | None = None,
                     fs_hz: float | None = None, interpolate_gaps: bool = False) -> Record:
    """Read a TDMS record (module docstring).

    Parameters
    ----------
    path : path
        TDMS file (its ``.tdms_index`` is not needed).
    channel_map : path, optional
        Channel map; by default ``RECORD.toml`` beside the file when it exists.
    fs_hz : float, optional
        Sample rate [Hz] (``--fs``); overrides ``wf_increment`` and ``time_s``.
    interpolate_gaps : bool
        Fill short gaps (``--interpolate-gaps``).

    Raises
    ------
    InputError
        npTDMS missing (names the ``daq`` extra), an unreadable file, or a failed check.
    """
    nptdms = optional_module("nptdms", "npTDMS", "TDMS records")
    path = Path(path)
    where = str(path)
    with open_regular(path, "record", InputError):
        pass  # refuses a directory, FIFO or device before npTDMS opens it
    raw: list[RawChannel] = []
    with _library_log(nptdms) as said:
        try:
            tdms = nptdms.TdmsFile.read(path)
            for group in tdms.groups():
                for ch in group.channels():
                    name = f"{group.name}/{ch.name}"
                    label = f"{where}: channel {name!r}"
                    props = dict(ch.properties)
                    dt = _property(props, "wf_increment", label)
                    t0 = _property(props, "wf_start_offset", label) or 0.0
                    values = np.asarray(ch[:])
                    unit = props.get("unit_string")
                    raw.append(RawChannel(name, values, None if unit is None else str(unit),
                                          dt, t0, ch.name))
        except InputError:
            raise
        except OSError as exc:
            raise InputError(f"{where}: cannot read record ({exc.strerror or exc})") \
                from None
        except Exception as exc:  # noqa: BLE001 - any failure of the library on these bytes
            raise InputError(f"{where}: not a readable TDMS file ({type(exc).__name__}: "
                             f"{first_line(exc)})") from None
    record = assemble(where, "tdms", raw, channel_map, path.with_suffix(".toml"), fs_hz,
                      interpolate_gaps)
    if not said:
        return record
    return dataclasses.replace(record, warnings=record.warnings + tuple(
        f"{where}: npTDMS: {text}" for text in dict.fromkeys(said)))
