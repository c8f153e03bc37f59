"""Named channels held as arrays (TDMS, UFF 58, MATLAB, HDF5) -> a validated record.

The binary formats hand over whole arrays with a name, perhaps a unit and a sample
interval per channel; this module gives them the checks a CSV record gets, in one place:

1. names: a channel is read as the column its channel map gives it, else as its own name
   when that is a column name (:mod:`~enginehealth.measurement.formats.common`); without
   a map any other name is refused with the closest valid one; with a map, channels it
   does not name are ignored and listed in the notes;
2. units: a unit the file states must be the column's (:func:`common.check_unit`);
3. time: ``--fs`` overrides whatever the file says (with a warning when the file states
   a time base); else a ``time_s`` channel is checked like a CSV time column (strictly
   increasing, uniform, gaps only with ``--interpolate-gaps``); else the channels' own
   sample interval, which must be the same for all of them;
4. values: equal lengths, finite (or filled with ``--interpolate-gaps``), bounded,
   clipping, g converted to m/s^2.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from enginehealth.errors import InputError
from enginehealth.measurement.formats.common import (
    STANDARD_GRAVITY_M_S2,
    Channel,
    ColumnSpec,
    MapEntry,
    Record,
    allowed_text,
    check_specs,
    check_unit,
    parse_channel_map,
    parse_column,
)
from enginehealth.measurement.validate import (
    MAX_FILL_FRACTION,
    TimeBase,
    clipping_warning,
    fill_nonfinite,
    require_bounded,
    require_finite,
    require_sample_rate,
)

#: Largest relative difference between the sample intervals two channels state [-].
INTERVAL_AGREEMENT = 1e-6

__all__ = ["INTERVAL_AGREEMENT", "RawChannel", "assemble"]


@dataclass(frozen=True)
class RawChannel:
    """One channel as a file holds it.

    Attributes
    ----------
    name : str
        Its name in the file (TDMS ``group/channel``, UFF ``id1``, MATLAB variable,
        HDF5 dataset path).
    values : ndarray, shape (n,)
        Samples in the file's unit (any real dtype; converted to float64 once).
    unit : str or None
        The unit the file states, None when it states none.
    dt_s : float or None
        The sample interval [s] the file states for the channel, None when none.
    t0_s : float
        Time of the first sample [s] the file states (0 when none).
    short : str or None
        A shorter name the channel also answers to (a TDMS channel's name without its
        group, an HDF5 dataset's without its group): a channel map may use either, and
        it is the name read as a column when the map does not name the channel.
    owned : bool
        True when ``values`` is a float64 array the reader made for this record alone
        (it is then converted in place instead of copied).
    """

    name: str
    values: np.ndarray
    unit: str | None = None
    dt_s: float | None = None
    t0_s: float = 0.0
    short: str | None = None
    owned: bool = False


def _specs(where: str, raw: Sequence[RawChannel], mapping: dict[str, MapEntry] | None,
           map_path: Path | None) -> tuple[list[tuple[RawChannel, ColumnSpec, float | None]],
                                           list[str]]:
    """Pair each used channel with its column; list the ignored ones."""
    names = [r.name for r in raw]
    shorts = {r.short for r in raw if r.short is not None}
    used: list[tuple[RawChannel, ColumnSpec, float | None]] = []
    ignored: list[str] = []
    if mapping is not None:
        for key in mapping:
            if key not in names and key not in shorts \
                    and not (key.isdigit() and 1 <= int(key) <= len(raw)):
                raise InputError(f"{where}: channel map {map_path} names channel {key!r}, "
                                 f"which the file does not hold; it holds "
                                 f"{', '.join(repr(n) for n in names) or 'none'}")
    for i, r in enumerate(raw, start=1):
        entry = None
        if mapping is not None:
            entry = mapping.get(r.name)
            if entry is None and r.short is not None:
                entry = mapping.get(r.short)
            if entry is None and str(i) in mapping and str(i) not in names:
                entry = mapping[str(i)]
        if entry is not None:
            used.append((r, entry.spec, entry.full_scale))
        elif mapping is not None:
            try:
                spec = parse_column(r.short or r.name, where)
            except InputError:
                ignored.append(r.name)
                continue
            used.append((r, spec, None))
        else:
            try:
                spec = parse_column(r.short or r.name, f"{where}: channel {r.name!r}")
            except InputError as exc:
                raise InputError(f"{exc}; or name the file's channels in a channel map "
                                 "(--channel-map MAP.toml, [channels.\"<name>\"] column = "
                                 "\"piston_accel_g\")") from None
            used.append((r, spec, None))
    return used, ignored


def assemble(where: str, source_format: str, raw: Sequence[RawChannel],
             channel_map: str | Path | None, default_map: Path, fs_hz: float | None,
             interpolate_gaps: bool) -> Record:
    """Validate named channels and build a :class:`Record` (module docstring).

    Parameters
    ----------
    where : str
        The file, for messages.
    source_format : str
        Format name recorded in the record.
    raw : sequence of RawChannel
        The file's channels in file order.
    channel_map : path, optional
        Channel map given by the user (``--channel-map``).
    default_map : path
        Channel map used when none is given and this file exists (``RECORD.toml``).
    fs_hz : float, optional
        Sample rate [Hz] from ``--fs``; overrides the file's time base.
    interpolate_gaps : bool
        Fill missing samples and non-finite values (``--interpolate-gaps``).

    Raises
    ------
    InputError
        Names, units, lengths, time base or values that fail a check; the message names
        the file and the channel.
    ConfigError
        An invalid channel map.
    """
    map_path = Path(channel_map) if channel_map is not None else (
        default_map if default_map.is_file() else None)
    mapping = parse_channel_map(map_path, numbered=False) if map_path is not None else None
    if not raw:
        raise InputError(f"{where}: the file holds no channel; {allowed_text()}")
    used, ignored = _specs(where, raw, mapping, map_path)
    label = where if map_path is None else f"{where} (channel map {map_path})"
    stated = [r.dt_s for r, _, _ in used if r.dt_s is not None]
    check_specs([s for _, s, _ in used], label, fs_hz is not None or bool(stated))
    lengths = {r.name: int(r.values.size) for r, _, _ in used}
    if len(set(lengths.values())) > 1:
        text = ", ".join(f"{n!r} {m}" for n, m in lengths.items())
        raise InputError(f"{where}: channels differ in length ({text} samples); a record's "
                         "channels are sampled together")
    n = next(iter(lengths.values()))
    if n < 2:
        raise InputError(f"{where}: a record needs more than one sample; channel "
                         f"{used[0][0].name!r} holds {n}")
    for r, spec, _ in used:
        if r.values.ndim != 1 or not (np.issubdtype(r.values.dtype, np.integer)
                                      or np.issubdtype(r.values.dtype, np.floating)
                                      or r.values.dtype == np.bool_):
            raise InputError(f"{where}: channel {r.name!r} holds {r.values.dtype} values of "
                             f"shape {r.values.shape}; a channel is one row of real numbers")
        check_unit(r.unit, spec, f"{where}: channel {r.name!r}")
    notes: list[str] = []
    warns: list[str] = []
    time = next((r for r, s, _ in used if s.kind == "time"), None)
    time_scale = 1e-3 if any(s.kind == "time" and s.unit == "ms" for _, s, _ in used) else 1.0
    index = None
    missing = 0
    if fs_hz is not None:
        require_sample_rate(float(fs_hz), where, "--fs")
        fs, t0 = float(fs_hz), 0.0
        if time is not None or stated:
            source = f"channel {time.name!r}" if time is not None else "the file's sample " \
                "interval"
            warns.append(f"{where}: --fs {fs_hz:g} Hz overrides the time base of {source}")
            if time is not None:
                t0 = float(time.values[0]) * time_scale if np.isfinite(time.values[0]) \
                    else 0.0
    elif time is not None:
        base = TimeBase(where, time.name, interpolate_gaps)
        index = base.feed(np.asarray(time.values, dtype=np.float64) * time_scale)
        fs = base.finish()
        require_sample_rate(fs, where, f"from channel {time.name!r}")
        t0, missing = base.t0_s, base.missing
    else:
        dt = stated[0]
        odd = [r.name for r, _, _ in used
               if r.dt_s is not None and abs(r.dt_s / dt - 1.0) > INTERVAL_AGREEMENT]
        if not np.isfinite(dt) or dt <= 0:
            raise InputError(f"{where}: the file states a sample interval of {dt!r} s; give "
                             "the sample rate with --fs")
        if odd:
            other = next(r.dt_s for r, _, _ in used if r.name == odd[0]) or dt
            raise InputError(f"{where}: channel {odd[0]!r} is sampled at {1 / other:.6g} Hz, "
                             f"another at {1 / dt:.6g} Hz; a record's channels share one "
                             "sample rate")
        fs = 1.0 / dt
        require_sample_rate(fs, where, "the file's sample interval")
        t0 = next(r.t0_s for r, _, _ in used if r.dt_s is not None)
    channels: list[Channel] = []
    filled = 0
    for r, spec, full_scale in used:
        if spec.kind == "time":
            continue
        col = spec.column if spec.column in (r.name, r.short) else \
            f"{spec.column} (channel {r.name!r})"
        # a private float64 array: converted in place
        v = r.values if r.owned and r.values.dtype == np.float64 \
            else np.array(r.values, dtype=np.float64)
        if index is not None:
            v = np.interp(np.arange(int(index[-1]) + 1, dtype=np.float64),
                          index.astype(np.float64), v)
        if interpolate_gaps:
            filled = max(filled, fill_nonfinite(v, where, col, fs, lines=False, word="sample"))
        else:
            require_finite(v, where, col, lines=False)
        require_bounded(v, where, col, lines=False, word="sample")
        scale = full_scale
        if spec.kind == "vibration":
            w = clipping_warning(v, where, col, lines=False)
            if w:
                warns.append(w)
            if spec.unit == "g":
                v *= STANDARD_GRAVITY_M_S2
                scale = None if scale is None else scale * STANDARD_GRAVITY_M_S2
        channels.append(Channel(spec, v, scale, None))
    total = missing + filled
    if total:
        m = channels[0].values.size
        if total > MAX_FILL_FRACTION * m:
            raise InputError(f"{where}: {total} of {m} samples would be interpolated "
                             f"({total / m:.2%}); at most {MAX_FILL_FRACTION:.0%} may be")
        notes.append(f"{where}: --interpolate-gaps filled {missing} missing sample(s) and "
                     f"{filled} non-finite value(s) by linear interpolation")
    if ignored:
        notes.append(f"{where}: channel(s) {', '.join(repr(n) for n in ignored)} not in the "
                     "channel map, ignored")
    return Record(where, fs, t0, tuple(channels), tuple(notes), tuple(warns), lines=False,
                  source_format=source_format)
