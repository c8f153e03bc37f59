"""What every record reader shares: the column grammar, the record type, channel maps.

Column names
------------
Every format names its signals with the same grammar as a CSV header:

``time_s``
    time stamp [s] of each sample (or give the sample rate with ``--fs`` instead).
``<component>_<quantity>_<unit>``
    one column per measurement point, ``component`` one of ``piston``, ``crankshaft``,
    ``camshaft``, ``timing_gear``, ``valve_train`` and ``quantity_unit`` one of
    ``accel_m_s2`` (acceleration [m/s^2]), ``accel_g`` (acceleration [g], 1 g =
    9.80665 m/s^2) or ``velocity_mm_s`` (velocity [mm/s]). Any subset of the components
    may be present, each at most once.
``rpm``
    optional engine speed [rev/min] per sample.
``tdc_pulse`` / ``rev_pulse``
    optional reference pulse: a once-per-cycle pulse at firing TDC (e.g. a camshaft
    sensor), or a once-per-revolution pulse at TDC (a flywheel mark). Rising edges mark
    TDC (see :mod:`enginehealth.measurement.processing`).

Any other name is refused with the closest valid name, so that a misspelt column never
goes unnoticed.

Channel maps
------------
Files whose channels carry no such names (a WAV file's numbered channels, a DAQ
system's ``"Group/Channel 1"``) need a *channel map*: a TOML file, by default beside the
record with the same stem (``run1.wav`` -> ``run1.toml``), or given with
``--channel-map``::

    [channels.1]                  # WAV: channel numbers count from 1
    column = "piston_accel_g"     # any column name above
    full_scale = 50.0             # WAV: value of a full-scale sample in the column's unit
    [channels."Vibration/Ch 2"]   # named formats: the channel's name in the file
    column = "tdc_pulse"

For the named formats (TDMS, UFF 58, MATLAB, HDF5) a channel whose name already is a
column name needs no entry; ``full_scale`` there is the acquisition's range in the
column's unit (optional: it sharpens the clipping check).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np

from enginehealth import COMPONENTS
from enginehealth.config import closest, parse_toml_file
from enginehealth.errors import ConfigError, InputError

#: Name of the time column [s].
TIME_COLUMN = "time_s"
#: Name of a time column in milliseconds (a logger's; converted to seconds on reading).
TIME_MS_COLUMN = "time_ms"
#: Name of the optional speed column [rev/min].
RPM_COLUMN = "rpm"
#: Reference-pulse columns and their pulses per 720-degree cycle.
PULSE_COLUMNS: dict[str, int] = {"tdc_pulse": 1, "rev_pulse": 2}
#: Allowed ``<quantity>_<unit>`` endings of a component column.
QUANTITY_UNITS: dict[str, tuple[str, ...]] = {"accel": ("m_s2", "g"), "velocity": ("mm_s",)}
#: Standard gravity [m/s^2] (ISO 80000-3), for columns in g.
STANDARD_GRAVITY_M_S2 = 9.80665
#: Unit strings a file may state for each column unit (lower case, spaces removed).
UNIT_SPELLINGS: dict[str, tuple[str, ...]] = {
    "m_s2": ("m/s^2", "m/s2", "m/s\u00b2", "m/s**2", "ms^-2", "m*s^-2", "m/(s^2)", "m_s2"),
    "g": ("g", "g0", "gn", "g's"),
    "mm_s": ("mm/s", "mm*s^-1", "mms^-1", "mm_s"),
    "rpm": ("rpm", "rev/min", "1/min", "r/min", "min^-1"),
    "s": ("s", "sec", "second", "seconds"),
    "ms": ("ms", "msec", "millisecond", "milliseconds"),
}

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
        ``"m_s2"``, ``"g"`` or ``"mm_s"`` as written in the name; ``"ms"`` for a time
        column in milliseconds (:data:`TIME_MS_COLUMN`).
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
    names = [TIME_COLUMN, TIME_MS_COLUMN, RPM_COLUMN, *PULSE_COLUMNS]
    for c in COMPONENTS:
        for q, units in QUANTITY_UNITS.items():
            names += [f"{c}_{q}_{u}" for u in units]
    return names


def allowed_text() -> str:
    endings = ", ".join(f"_{q}_{u}" for q, units in QUANTITY_UNITS.items() for u in units)
    return (f"columns are {TIME_COLUMN} (or {TIME_MS_COLUMN}), {RPM_COLUMN}, "
            f"{', '.join(PULSE_COLUMNS)} or "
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
    if name == TIME_MS_COLUMN:
        return ColumnSpec(name, "time", unit="ms")
    if name == RPM_COLUMN:
        return ColumnSpec(name, "rpm")
    if name in PULSE_COLUMNS:
        return ColumnSpec(name, "pulse", pulses_per_cycle=PULSE_COLUMNS[name])
    hint = closest(name, valid_column_names())
    comp = next((c for c in sorted(COMPONENTS, key=len, reverse=True)
                 if name.startswith(c + "_")), None)
    if comp is None:
        raise InputError(f"{where}: unknown column {name!r}{hint}; {allowed_text()}")
    rest = name[len(comp) + 1:]
    quantity, _, unit = rest.partition("_")
    if quantity not in QUANTITY_UNITS:
        raise InputError(f"{where}: column {name!r}: unknown quantity {quantity!r}{hint}; "
                         f"allowed: {', '.join(QUANTITY_UNITS)}")
    if unit not in QUANTITY_UNITS[quantity]:
        raise InputError(f"{where}: column {name!r}: unknown unit {unit!r} for {quantity}"
                         f"{hint}; allowed: {', '.join(QUANTITY_UNITS[quantity])}")
    return ColumnSpec(name, "vibration", comp, quantity, unit)


def check_specs(specs: Sequence[ColumnSpec], where: str, has_fs: bool) -> None:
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
        raise InputError(f"{where}: no vibration column; {allowed_text()}")
    pulses = [s.column for s in specs if s.kind == "pulse"]
    if len(pulses) > 1:
        raise InputError(f"{where}: give one reference pulse column, not {', '.join(pulses)}")
    times = [s.column for s in specs if s.kind == "time"]
    if len(times) > 1:
        raise InputError(f"{where}: give one time column, not {', '.join(times)}")
    if not times and not has_fs:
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
    source_format : str
        What the file was read as (``"csv"``, ``"wav"``, ``"tdms"``, ``"uff58"``,
        ``"mat"``, ``"hdf5"``), for the report's provenance.
    """

    path: str
    fs_hz: float
    t0_s: float
    channels: tuple[Channel, ...]
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    lines: bool = True
    source_format: str = "csv"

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


#: Most bytes of float64 samples a binary record (HDF5, MATLAB) may decode to per byte
#: of its file: an uncompressed int16 channel decodes to 4 bytes per byte, compressed
#: vibration records to 10-20; a file of zeros or of declared but never written samples
#: to thousands or millions.
MAX_EXPANSION = 64
#: Decoded size [bytes] a binary record may always reach, whatever its file's size.
MIN_DECODED_BYTES = 64 << 20


def size_text(n: float) -> str:
    """A byte count for messages (``1.5 GiB``)."""
    for unit, shift in (("GiB", 30), ("MiB", 20), ("kiB", 10)):
        if n >= 1 << shift:
            return f"{n / (1 << shift):.3g} {unit}"
    return f"{int(n)} bytes"


class DecodedBudget:
    """How many samples a binary record may declare, checked *before* any is allocated.

    A record costs 8 bytes per sample as float64; the samples all channels of a file
    declare together may cost at most :data:`MAX_EXPANSION` times the file's size (at
    least :data:`MIN_DECODED_BYTES`), so that a small file never expands to gigabytes
    (a compressed run of zeros, a dataset declared with 1e9 samples and never written).

    Parameters
    ----------
    where : str
        The file, for messages.
    file_bytes : int
        Its size [bytes].
    """

    def __init__(self, where: str, file_bytes: int) -> None:
        self.where = where
        self.file_bytes = int(file_bytes)
        self.limit = max(MAX_EXPANSION * self.file_bytes, MIN_DECODED_BYTES)
        self.samples = 0
        #: Bytes inflated so far (compressed formats), bounded by ``limit`` too.
        self.inflated = 0

    def take(self, n: int, what: str) -> None:
        """Count ``n`` samples of ``what`` (``"dataset 'vib/ch1'"``).

        Raises
        ------
        InputError
            The declared samples so far would take more than the limit as float64.
        """
        self.samples += int(n)
        if 8 * self.samples > self.limit:
            raise InputError(
                f"{self.where}: {what} declares {int(n)} samples; with the others that is "
                f"{self.samples} samples ({size_text(8.0 * self.samples)} as float64), more "
                f"than a file of {size_text(self.file_bytes)} may expand to (at most "
                f"{MAX_EXPANSION}x its size or {size_text(MIN_DECODED_BYTES)}); is this a "
                "record?")


def first_line(exc: BaseException) -> str:
    """First line of an exception's message (its type name when it has none)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def optional_module(module: str, package: str, what: str) -> ModuleType:
    """Import the library a reader needs, or refuse with the extra that installs it.

    Raises
    ------
    InputError
        The library is not installed; the message names the pip extra ``daq``.
    """
    try:
        return importlib.import_module(module)
    except ImportError:
        raise InputError(f"reading {what} needs the {package} package, which is not "
                         f"installed: pip install 'enginehealth[daq]' (or pip install "
                         f"{package})") from None


def unit_key(spec: ColumnSpec) -> str | None:
    """The :data:`UNIT_SPELLINGS` key of a column (None for pulse columns: any unit)."""
    if spec.kind == "vibration":
        return spec.unit
    if spec.kind == "rpm":
        return "rpm"
    if spec.kind == "time":
        return "ms" if spec.unit == "ms" else "s"
    return None


def check_unit(stated: str | None, spec: ColumnSpec, where: str) -> None:
    """Refuse a channel whose file states a unit other than its column's.

    Parameters
    ----------
    stated : str or None
        Unit string from the file (TDMS ``unit_string``, UFF ordinate label, HDF5
        ``unit`` attribute); None or empty when the file states none.
    spec : ColumnSpec
        The column the channel is read as.
    where : str
        File and channel, for the message.

    Raises
    ------
    InputError
        The stated unit is a known spelling of another unit, or unknown.
    """
    key = unit_key(spec)
    if key is None or stated is None:
        return
    text = str(stated).strip().lower().replace(" ", "")
    if not text or text in UNIT_SPELLINGS[key]:
        return
    other = next((k for k, spell in UNIT_SPELLINGS.items() if text in spell), None)
    hint = ""
    if other is not None and spec.kind == "vibration" and spec.quantity == "accel" \
            and other in QUANTITY_UNITS["accel"]:
        hint = f"; map it to {spec.component}_accel_{other}"
    raise InputError(f"{where}: the file states unit {stated!r}, but column "
                     f"{spec.column!r} is in {UNIT_SPELLINGS[key][0]}{hint}")


@dataclass(frozen=True)
class MapEntry:
    """One entry of a channel map.

    Attributes
    ----------
    spec : ColumnSpec
        The column the channel is read as.
    full_scale : float or None
        WAV: value of a full-scale sample in the column's unit (default 1.0); named
        formats: the acquisition's range in the column's unit, None when not given.
    """

    spec: ColumnSpec
    full_scale: float | None


def parse_channel_map(path: str | Path, numbered: bool) -> dict[str, MapEntry]:
    """Read a channel map (module docstring): channel key -> :class:`MapEntry`.

    Parameters
    ----------
    path : path
        TOML file (at most 1 MiB, :func:`enginehealth.config.parse_toml_file`).
    numbered : bool
        True for WAV files: keys must be channel numbers from 1, ``full_scale``
        defaults to 1.0 and a ``time_s`` column is refused (the rate is in the header).

    Raises
    ------
    ConfigError
        Unreadable file, invalid TOML, unknown keys, bad channel keys, column names or
        full-scale values; the message names the file and the key.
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
    out: dict[str, MapEntry] = {}
    for key, body in table.items():
        where = f"{path}: channels.{key}"
        if numbered and (not key.isdigit() or int(key) < 1):
            raise ConfigError(f"{where}: channel numbers are integers from 1, got {key!r}")
        if not key.strip():
            raise ConfigError(f"{where}: a channel name may not be empty")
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
        if numbered and spec.kind == "time":
            raise ConfigError(f"{where}.column: a WAV file has no time column; its sample "
                              "rate is in the file")
        scale = body.get("full_scale", 1.0 if numbered else None)
        if scale is not None and (isinstance(scale, bool) or not isinstance(scale, int | float)
                                  or not math.isfinite(scale) or scale <= 0):
            raise ConfigError(f"{where}.full_scale: expected a finite number > 0 (the value "
                              f"of a full-scale sample in the column's unit), got {scale!r}")
        key_out = str(int(key)) if numbered else key
        if key_out in out:
            raise ConfigError(f"{where}: channel {key!r} is mapped twice")
        out[key_out] = MapEntry(spec, None if scale is None else float(scale))
    return out


def load_channel_map(path: str | Path) -> dict[int, tuple[ColumnSpec, float]]:
    """Read a WAV channel map: channel number -> (column, full scale).

    See :func:`parse_channel_map` (``numbered=True``).
    """
    return {int(k): (e.spec, float(e.full_scale if e.full_scale is not None else 1.0))
            for k, e in parse_channel_map(path, numbered=True).items()}
