"""The engine's own baseline fingerprint: what a known-healthy engine looks like.

A :class:`Fingerprint` is made once from a record of the engine when it is known to be
healthy (commissioning, after an overhaul) and kept in a small JSON file; later records
are then compared with the engine's *own* baseline rather than with the model, whose
levels are calibrated at one point only (docs/parameters.md, *Calibration*).

What it holds
-------------
* speed ``rpm`` [rev/min], samples per 720-degree cycle ``S`` (a multiple of 16), the
  number of cycles ``N`` it was made from, and the sensor set (component -> column,
  quantity, unit and a mounting note);
* per component, from the angle-domain cycles ``X`` ``(N, S)`` of the ISO-band velocity
  [mm/s] (:func:`enginehealth.inference.diagnosis.synchronous.as_cycles`):

  - the synchronous-average cycle ``a[i] = mean_k X[k, i]`` [mm/s], ``S`` samples from
    firing TDC, against which phase (:mod:`enginehealth.inference.diagnosis.phase`) and sector
    levels can be computed;
  - its bias-corrected synchronous levels with jackknife standard errors (overall and 16
    sectors, :func:`~enginehealth.inference.diagnosis.synchronous.sync_levels`) and the background
    levels, so that :func:`~enginehealth.inference.diagnosis.statistics.compare_levels` can test a
    record against it (:meth:`Fingerprint.sync_levels`);
  - the per-cycle level distributions (:class:`LevelStats`): mean and sample standard
    deviation (``ddof = 1``) over the ``N`` cycles of the RMS of each 45-degree sector in
    each cycle and of each cycle's RMS, in mm/s and in log units (natural log of the level
    in mm/s, a level below ``SILENT_MM_S`` = 1e-6 mm/s taken as 1e-6 mm/s);
  - the order spectrum of the average: amplitude [mm/s] of engine orders 0.5, 1.0, ...,
    ``K / 2`` (``K`` = :func:`order_count`: every half order up to the ISO band's top of
    1000 Hz and below the cycle's Nyquist order ``S / 4``); bin ``k`` of the FFT of one
    720-degree cycle is order ``k / 2``, so ``A_k = 2 |FFT(a)_k| / S`` is exact for every
    synchronous tone;
* provenance (:class:`Provenance`): the source record, the date it was recorded if known,
  the tool version and the creation time *given by the caller* (nothing here reads a
  clock, so the same inputs give the same bytes).

File format (version 1)
-----------------------
A UTF-8 JSON object, written by :func:`save_fingerprint` with keys in a fixed order,
floats as their shortest round-trip text, arrays wrapped 8 numbers per line, through a
temporary file renamed into place (:func:`enginehealth.fileio.atomic_file`)::

    {"format": "enginehealth-fingerprint", "version": 1, "units": {...},
     "rpm": 1600.0, "samples_per_cycle": 240, "n_cycles": 600, "n_sectors": 16,
     "provenance": {"source": ..., "recorded": ..., "created": ..., "tool_version": ...,
                    "notes": [...]},
     "sensors": {"piston": {"column": ..., "quantity": ..., "unit": ..., "mounting": ...}},
     "components": {"piston": {"sync_average_mm_s": [S values], ...}}}

``units`` states the unit of every field (:data:`UNITS`) and must be exactly that table
(version 1 fixes the units). :func:`load_fingerprint` trusts nothing: it reads at most
:data:`MAX_FINGERPRINT_BYTES` of a regular file, and checks the format tag, the version,
every key (missing, unknown, duplicate), every type, every array length (``S``, 16,
``K``), that levels are finite and non-negative, that the synchronous levels are those of
the file's own average and background and not silent, that ``S`` is a multiple of 16, the speed
is in :data:`RPM_RANGE`, the sample rate covers the ISO band, the components are known
(:data:`enginehealth.COMPONENTS`) and the sensors match them; an error names the file
and the key path, e.g. ``base.json: components.piston.sector_mean_mm_s[3]: -1.0 is
negative``.

How a record is compared with it
--------------------------------
This module is what is stored: the data, how it is made from a record, and the file
(writing, reading, checking). :meth:`Fingerprint.to_record` gives the baseline record
:func:`~enginehealth.inference.diagnosis.pipeline.diagnose` judges a record against and
:meth:`Fingerprint.sync_levels` the levels the statistics test;
:mod:`~enginehealth.inference.diagnosis.fingerprint_comparison` tells a calibration
difference from a fault.
"""

from __future__ import annotations

import datetime
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from enginehealth import COMPONENTS, __version__
from enginehealth.errors import InputError
from enginehealth.fileio import atomic_file, open_regular, read_limited
from enginehealth.inference.diagnosis.statistics import SILENT_MM_S
from enginehealth.inference.diagnosis.synchronous import (
    CYCLE_DEG,
    N_SECTORS,
    SyncLevels,
    as_cycles,
    sync_levels,
    synchronous_average,
)
from enginehealth.signals.band import ISO_BAND_HIGH_HZ
from enginehealth.signals.record import VibrationRecord

#: Format tag and version of the fingerprint file.
FORMAT = "enginehealth-fingerprint"
VERSION = 1
#: Largest fingerprint file read [bytes].
MAX_FINGERPRINT_BYTES = 64 << 20
#: Accepted engine speeds [rev/min]: well around the TF85's 775..2200 rpm, so that a
#: speed in rev/s or Hz (26.7 for 1600 rpm) or a typo is refused.
RPM_RANGE = (100.0, 5000.0)
#: Largest samples per cycle accepted (a 65536-sample cycle is 11 mdeg per sample).
MAX_SAMPLES_PER_CYCLE = 1 << 16
#: Fewest cycles a fingerprint is made from (a scatter, and a jackknife, need 3).
MIN_CYCLES = 3
#: Most cycles a file may claim.
MAX_CYCLES = 10**9
#: Longest text field [characters].
MAX_TEXT = 4096
#: Most provenance notes.
MAX_NOTES = 100
#: Sensor quantities and the units each may be written in (the record column names,
#: :data:`enginehealth.measurement.records.QUANTITY_UNITS`).
SENSOR_QUANTITY_UNITS: dict[str, tuple[str, ...]] = {"accel": ("m_s2", "g"),
                                                     "velocity": ("mm_s",)}
#: Bytes :func:`is_fingerprint` looks at.
SNIFF_BYTES = 4096
#: Numbers per line of an array in the file.
NUMBERS_PER_LINE = 8

#: The unit of every field of the file (the ``units`` object of version 1).
UNITS: dict[str, str] = {
    "rpm": "rev/min",
    "samples_per_cycle": "samples per 720-degree cycle, first at firing TDC",
    "n_sectors": "equal crank-angle sectors of the 720-degree cycle (45 deg each)",
    "sync_average_mm_s": "mm/s, ISO-band velocity, synchronous average over the cycles",
    "sync_rms_mm_s": "mm/s, bias-corrected synchronous RMS (and its jackknife _se_)",
    "sector_sync_rms_mm_s": "mm/s per sector (and its jackknife _se_)",
    "background_rms_mm_s": "mm/s, non-synchronous RMS (overall and per sector)",
    "cycle_rms_mean_mm_s": "mm/s, mean and sample std of the per-cycle RMS",
    "cycle_rms_log_mean": "natural log of mm/s, mean and sample std of ln(per-cycle RMS)",
    "sector_mean_mm_s": "mm/s, mean and sample std of the per-cycle sector RMS",
    "sector_log_mean": "natural log of mm/s, mean and sample std of ln(per-cycle sector RMS)",
    "order_amplitude_mm_s": "mm/s, amplitude of engine orders 0.5, 1.0, ... (step 0.5)",
}

__all__ = [
    "FORMAT",
    "MAX_FINGERPRINT_BYTES",
    "MIN_CYCLES",
    "RPM_RANGE",
    "SENSOR_QUANTITY_UNITS",
    "UNITS",
    "VERSION",
    "ComponentPrint",
    "Fingerprint",
    "LevelStats",
    "Provenance",
    "Sensor",
    "fingerprint_from_cycles",
    "fingerprint_from_record",
    "is_fingerprint",
    "level_stats",
    "load_fingerprint",
    "order_count",
    "record_cycles",
    "save_fingerprint",
    "sensors_from_columns",
]


# --------------------------------------------------------------------------------------
# the data
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Sensor:
    """One measurement point of the fingerprinted record.

    Attributes
    ----------
    column : str
        Column of the record (``piston_accel_g``).
    quantity : str
        ``"accel"`` or ``"velocity"``: what the sensor measured (the fingerprint itself
        always holds ISO-band velocity [mm/s]).
    unit : str
        Unit of the column as in its name: ``"m_s2"``, ``"g"`` or ``"mm_s"``.
    mounting : str
        Free note on where and how the sensor sits ("" when not stated).
    """

    column: str
    quantity: str
    unit: str
    mounting: str = ""


@dataclass(frozen=True)
class Provenance:
    """Where a fingerprint comes from.

    Attributes
    ----------
    source : str
        The healthy record it was made from (path or scenario name).
    recorded : str or None
        When that record was taken, if known (free text, e.g. ``"2026-03-01"``).
    created : str or None
        When the fingerprint was made, ISO 8601 (``datetime.fromisoformat``), given by the
        caller: nothing here reads the clock.
    tool_version : str
        enginehealth version that made it.
    notes : tuple of str
        Anything else worth keeping (load, operator, conditions).
    """

    source: str = ""
    recorded: str | None = None
    created: str | None = None
    tool_version: str = __version__
    notes: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class LevelStats:
    """Per-cycle level distribution of one channel over its ``N`` cycles.

    Attributes
    ----------
    n_cycles : int
        ``N``.
    cycle_rms_mean_mm_s, cycle_rms_std_mm_s : float
        Mean and sample standard deviation (``ddof = 1``; 0 for one cycle) of each cycle's
        RMS [mm/s].
    cycle_rms_log_mean, cycle_rms_log_std : float
        The same of its natural log [ln(mm/s)].
    sector_mean_mm_s, sector_std_mm_s : ndarray, shape (16,)
        Mean and sample standard deviation of each 45-degree sector's per-cycle RMS [mm/s].
    sector_log_mean, sector_log_std : ndarray, shape (16,)
        The same in log units [ln(mm/s)].
    """

    n_cycles: int
    cycle_rms_mean_mm_s: float
    cycle_rms_std_mm_s: float
    cycle_rms_log_mean: float
    cycle_rms_log_std: float
    sector_mean_mm_s: np.ndarray
    sector_std_mm_s: np.ndarray
    sector_log_mean: np.ndarray
    sector_log_std: np.ndarray


@dataclass(frozen=True, eq=False)
class ComponentPrint:
    """The fingerprint of one component.

    Attributes
    ----------
    sync_average_mm_s : ndarray, shape (S,)
        Synchronous-average cycle of the ISO-band velocity [mm/s], from firing TDC.
    sync_rms_mm_s, sync_rms_se_mm_s : float
        Bias-corrected synchronous RMS and its jackknife standard error [mm/s].
    sector_sync_rms_mm_s, sector_sync_se_mm_s : ndarray, shape (16,)
        The same per 45-degree sector [mm/s].
    background_rms_mm_s : float
        Non-synchronous (background) RMS [mm/s].
    sector_background_rms_mm_s : ndarray, shape (16,)
        The same per sector [mm/s].
    levels : LevelStats
        Per-cycle level distributions.
    order_amplitude_mm_s : ndarray, shape (K,)
        Amplitude of engine orders 0.5, 1.0, ..., K / 2 of the average [mm/s].
    """

    sync_average_mm_s: np.ndarray
    sync_rms_mm_s: float
    sync_rms_se_mm_s: float
    sector_sync_rms_mm_s: np.ndarray
    sector_sync_se_mm_s: np.ndarray
    background_rms_mm_s: float
    sector_background_rms_mm_s: np.ndarray
    levels: LevelStats
    order_amplitude_mm_s: np.ndarray


#: Scalar and array fields of a component in the file, in file order: name -> length
#: ("S", "16", "K" or None for a scalar), whether it must be >= 0.
_FIELDS: tuple[tuple[str, str | None, bool], ...] = (
    ("sync_average_mm_s", "S", False),
    ("sync_rms_mm_s", None, True),
    ("sync_rms_se_mm_s", None, True),
    ("sector_sync_rms_mm_s", "16", True),
    ("sector_sync_se_mm_s", "16", True),
    ("background_rms_mm_s", None, True),
    ("sector_background_rms_mm_s", "16", True),
    ("cycle_rms_mean_mm_s", None, True),
    ("cycle_rms_std_mm_s", None, True),
    ("cycle_rms_log_mean", None, False),
    ("cycle_rms_log_std", None, True),
    ("sector_mean_mm_s", "16", True),
    ("sector_std_mm_s", "16", True),
    ("sector_log_mean", "16", False),
    ("sector_log_std", "16", True),
    ("order_amplitude_mm_s", "K", True),
)
_LEVEL_FIELDS = ("cycle_rms_mean_mm_s", "cycle_rms_std_mm_s", "cycle_rms_log_mean",
                 "cycle_rms_log_std", "sector_mean_mm_s", "sector_std_mm_s",
                 "sector_log_mean", "sector_log_std")


def _frozen(a: Any) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


def _component_fields(cp: ComponentPrint) -> dict[str, Any]:
    """The file fields of a component, arrays as lists of float, in file order."""
    out: dict[str, Any] = {}
    for name, length, _ in _FIELDS:
        v = getattr(cp.levels, name) if name in _LEVEL_FIELDS else getattr(cp, name)
        out[name] = [float(x) for x in np.asarray(v, dtype=float)] if length else float(v)
    return out


def order_count(rpm: float, samples_per_cycle: int) -> int:
    """``K``, the engine half-orders a fingerprint's order spectrum holds.

    Orders ``k / 2`` for ``k = 1..K``: every one at or below the ISO band's top
    (1000 Hz, order ``1000 * 60 / rpm``) and strictly below the Nyquist order of a cycle
    of ``S`` samples (``S / 4``).

    Parameters
    ----------
    rpm : float
        Crank speed [rev/min], > 0.
    samples_per_cycle : int
        ``S``, samples per 720-degree cycle.

    Returns
    -------
    int
        ``min(floor(2 * 1000 * 60 / rpm), S / 2 - 1)`` (at least 0).
    """
    k_band = math.floor(2.0 * ISO_BAND_HIGH_HZ * 60.0 / rpm + 1e-9)
    return max(0, min(k_band, samples_per_cycle // 2 - 1))


def _resample_cycle(a: np.ndarray, n_out: int) -> np.ndarray:
    """One periodic cycle resampled to ``n_out`` samples by truncating or zero-padding its
    spectrum below both Nyquist frequencies (exact for a band-limited cycle)."""
    n = a.size
    if n_out == n:
        return a.copy()
    X = np.fft.rfft(a)
    keep = min(n, n_out) // 2 + (min(n, n_out) % 2)
    Y = np.zeros(n_out // 2 + 1, dtype=complex)
    Y[:keep] = X[:keep]
    return np.fft.irfft(Y, n=n_out) * (n_out / n)


@dataclass(frozen=True, eq=False)
class Fingerprint:
    """What a known-healthy engine looks like (module docstring).

    Build one with :func:`fingerprint_from_cycles` or :func:`fingerprint_from_record`;
    read one with :func:`load_fingerprint`. Two fingerprints are equal when their files
    would be byte-identical.

    Attributes
    ----------
    rpm : float
        Crank speed [rev/min] of the healthy record.
    samples_per_cycle : int
        ``S``, samples per 720-degree cycle (a multiple of 16).
    n_cycles : int
        ``N``, whole cycles it was made from.
    sensors : mapping of str to Sensor
        The sensor of each component.
    components : mapping of str to ComponentPrint
        Per component, keys in :data:`~enginehealth.COMPONENTS` order.
    provenance : Provenance
        Where it comes from.
    """

    rpm: float
    samples_per_cycle: int
    n_cycles: int
    sensors: Mapping[str, Sensor]
    components: Mapping[str, ComponentPrint]
    provenance: Provenance = field(default_factory=Provenance)

    __hash__ = None  # type: ignore[assignment]  # holds arrays

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Fingerprint):
            return NotImplemented
        return self.to_document() == other.to_document()

    @property
    def component_names(self) -> tuple[str, ...]:
        """The components held, in report order."""
        return tuple(c for c in COMPONENTS if c in self.components)

    @property
    def orders(self) -> np.ndarray:
        """Engine orders of :attr:`ComponentPrint.order_amplitude_mm_s`: 0.5, 1.0, ..."""
        return 0.5 * np.arange(1, order_count(self.rpm, self.samples_per_cycle) + 1)

    def sync_levels(self, component: str) -> SyncLevels:
        """A component's synchronous levels, for
        :func:`~enginehealth.inference.diagnosis.statistics.compare_levels`.

        Raises
        ------
        InputError
            A component the fingerprint does not hold.
        """
        cp = self._component(component)
        return SyncLevels(cp.sync_rms_mm_s, cp.sync_rms_se_mm_s,
                          np.array(cp.sector_sync_rms_mm_s), np.array(cp.sector_sync_se_mm_s),
                          self.n_cycles)

    def _component(self, component: str) -> ComponentPrint:
        if component not in self.components:
            raise InputError(f"fingerprint of {self.provenance.source or 'unknown source'}: "
                             f"no {component!r}; it holds {', '.join(self.component_names)}")
        return self.components[component]

    def to_record(self, rpm: float, fs_hz: float, n_cycles: int, *,
                  name: str = "fingerprint", speed_tolerance: float = 0.05) -> VibrationRecord:
        """The synchronous cycles repeated as a record, for the diagnosis that compares
        records.

        The average cycle of each component is resampled (spectrum truncated or
        zero-padded, exact below both Nyquist orders) to the ``S' = fs_hz * 120 / rpm``
        samples per cycle of the record it is compared with and repeated ``n_cycles``
        times: a comparison in the crank-angle domain (order normalisation), as for an
        earlier record re-timed to the record's speed. The record holds only the
        *synchronous* part: its RMS is the average's, without the background
        (``background_rms_mm_s``) that a measured record also carries.

        Parameters
        ----------
        rpm : float
            Speed of the record to compare with [rev/min]; within ``speed_tolerance`` of
            the fingerprint's.
        fs_hz : float
            Its sample rate [Hz]; ``fs_hz * 120 / rpm`` must be a whole number >= 16.
        n_cycles : int
            Cycles to repeat, >= 1.
        name : str
            Record name.
        speed_tolerance : float
            Largest relative speed difference accepted [-].

        Returns
        -------
        VibrationRecord
            ``periodic=True`` (whole identical cycles), ``crank_deg`` from 0 at firing
            TDC, provenance ``source = "fingerprint"``.

        Raises
        ------
        InputError
            Bad or too distant speed, a sample rate that is not whole samples per cycle,
            or a bad cycle count.
        """
        where = f"fingerprint of {self.provenance.source or 'unknown source'}"
        if not (isinstance(rpm, int | float) and math.isfinite(rpm) and rpm > 0):
            raise InputError(f"{where}: speed must be a finite number > 0 rpm, got {rpm!r}")
        if not (isinstance(fs_hz, int | float) and math.isfinite(fs_hz) and fs_hz > 0):
            raise InputError(f"{where}: sample rate must be a finite number > 0 Hz, "
                             f"got {fs_hz!r}")
        if isinstance(n_cycles, bool) or not isinstance(n_cycles, int | np.integer) \
                or n_cycles < 1:
            raise InputError(f"{where}: n_cycles must be an integer >= 1, got {n_cycles!r}")
        ratio = rpm / self.rpm
        if abs(ratio - 1.0) > speed_tolerance:
            raise InputError(f"{where}: made at {self.rpm:g} rpm, the record runs at {rpm:g} "
                             f"rpm ({abs(ratio - 1.0):.1%} apart, more than "
                             f"{speed_tolerance:.0%}); make a fingerprint at this speed")
        s_exact = fs_hz * 120.0 / rpm
        s_out = int(round(s_exact))
        if s_out < N_SECTORS or abs(s_exact - s_out) > 1e-6 * s_exact:
            raise InputError(f"{where}: {fs_hz:g} Hz at {rpm:g} rpm is {s_exact:.6g} samples "
                             f"per cycle; a record needs a whole number of at least "
                             f"{N_SECTORS}")
        n = s_out * int(n_cycles)
        k = np.arange(n)
        crank = (k % s_out) * (CYCLE_DEG / s_out)
        vel = {c: np.tile(_resample_cycle(np.asarray(cp.sync_average_mm_s), s_out),
                          int(n_cycles))
               for c, cp in self.components.items()}
        prov = {"source": "fingerprint", "path": self.provenance.source,
                "fingerprint_rpm": self.rpm, "fingerprint_cycles": self.n_cycles,
                "samples_per_cycle": s_out, "cycles": int(n_cycles),
                "created": self.provenance.created, "recorded": self.provenance.recorded}
        return VibrationRecord(name=name, rpm=float(rpm), fs_hz=float(fs_hz), crank_deg=crank,
                               velocity_mm_s=vel, periodic=True, provenance=prov)

    def to_document(self) -> dict[str, Any]:
        """The JSON document of the file (plain dicts, lists, floats, ints, strings)."""
        p = self.provenance
        return {
            "format": FORMAT,
            "version": VERSION,
            "units": dict(UNITS),
            "rpm": float(self.rpm),
            "samples_per_cycle": int(self.samples_per_cycle),
            "n_cycles": int(self.n_cycles),
            "n_sectors": N_SECTORS,
            "provenance": {"source": p.source, "recorded": p.recorded, "created": p.created,
                           "tool_version": p.tool_version, "notes": list(p.notes)},
            "sensors": {c: {"column": s.column, "quantity": s.quantity, "unit": s.unit,
                            "mounting": s.mounting}
                        for c in COMPONENTS if c in self.sensors
                        for s in [self.sensors[c]]},
            "components": {c: _component_fields(self.components[c])
                           for c in self.component_names},
        }


# --------------------------------------------------------------------------------------
# making one
# --------------------------------------------------------------------------------------

def level_stats(cycles: np.ndarray, what: str = "channel") -> LevelStats:
    """Per-cycle level distribution of one channel (module docstring).

    Parameters
    ----------
    cycles : ndarray, shape (N, S)
        Angle-domain cycles of the ISO-band velocity [mm/s], ``S`` a multiple of 16, each
        row from firing TDC.
    what : str
        Name for error messages.

    Returns
    -------
    LevelStats

    Raises
    ------
    InputError
        Not a finite 2-D array of at least one cycle of a multiple of 16 samples.
    """
    X = np.asarray(cycles, dtype=float)
    if X.ndim != 2 or X.shape[0] < 1:
        raise InputError(f"{what}: expected cycles of shape (n_cycles, S), got {X.shape}")
    n, s = X.shape
    if s < N_SECTORS or s % N_SECTORS:
        raise InputError(f"{what}: {s} samples per cycle is not a positive multiple of "
                         f"{N_SECTORS}")
    if not np.all(np.isfinite(X)):
        raise InputError(f"{what}: the cycles hold values that are not finite")
    sec = np.sqrt(np.mean(X.reshape(n, N_SECTORS, s // N_SECTORS) ** 2, axis=2))  # (N, 16)
    cyc = np.sqrt(np.mean(X * X, axis=1))  # (N,)
    ddof = 1 if n > 1 else 0

    def log(v: np.ndarray) -> np.ndarray:
        return np.log(np.maximum(v, SILENT_MM_S))

    return LevelStats(
        n_cycles=int(n),
        cycle_rms_mean_mm_s=float(np.mean(cyc)), cycle_rms_std_mm_s=float(np.std(cyc, ddof=ddof)),
        cycle_rms_log_mean=float(np.mean(log(cyc))),
        cycle_rms_log_std=float(np.std(log(cyc), ddof=ddof)),
        sector_mean_mm_s=_frozen(np.mean(sec, axis=0)),
        sector_std_mm_s=_frozen(np.std(sec, axis=0, ddof=ddof)),
        sector_log_mean=_frozen(np.mean(log(sec), axis=0)),
        sector_log_std=_frozen(np.std(log(sec), axis=0, ddof=ddof)),
    )


def _where(provenance: Provenance) -> str:
    return f"fingerprint of {provenance.source or 'unnamed record'}"


def _check_sensor(c: str, s: Any, where: str) -> None:
    if not isinstance(s, Sensor):
        raise InputError(f"{where}: sensors.{c} must be a Sensor, got {type(s).__name__}")
    for key in ("column", "quantity", "unit", "mounting"):
        v = getattr(s, key)
        if not isinstance(v, str) or len(v) > MAX_TEXT:
            raise InputError(f"{where}: sensors.{c}.{key} must be text of at most "
                             f"{MAX_TEXT} characters, got {v!r:.60}")
    if not s.column:
        raise InputError(f"{where}: sensors.{c}.column is empty")
    if s.quantity not in SENSOR_QUANTITY_UNITS:
        raise InputError(f"{where}: sensors.{c}.quantity: {s.quantity!r} is not one of "
                         f"{', '.join(SENSOR_QUANTITY_UNITS)}")
    if s.unit not in SENSOR_QUANTITY_UNITS[s.quantity]:
        raise InputError(f"{where}: sensors.{c}.unit: {s.unit!r} is not a unit of "
                         f"{s.quantity} ({', '.join(SENSOR_QUANTITY_UNITS[s.quantity])})")


def fingerprint_from_cycles(cycles: Mapping[str, np.ndarray], rpm: float, *,
                            sensors: Mapping[str, Sensor] | None = None,
                            provenance: Provenance | None = None) -> Fingerprint:
    """A fingerprint from the angle-domain cycles of a healthy record.

    Parameters
    ----------
    cycles : mapping of str to ndarray, shape (N, S)
        Per component (in :data:`~enginehealth.COMPONENTS`), its ISO-band velocity
        [mm/s] as ``N`` whole cycles of ``S`` samples from firing TDC
        (:func:`~enginehealth.inference.diagnosis.synchronous.as_cycles`); the same ``(N, S)`` for
        every component, ``S`` a multiple of 16, ``N >= MIN_CYCLES``.
    rpm : float
        Crank speed [rev/min], in :data:`RPM_RANGE`.
    sensors : mapping of str to Sensor, optional
        The sensor of each component (same keys as ``cycles``); by default a velocity
        column ``<component>_velocity_mm_s`` with no mounting note.
    provenance : Provenance, optional
        Source, dates and notes (empty by default; no clock is read).

    Returns
    -------
    Fingerprint

    Raises
    ------
    InputError
        Unknown components, inconsistent shapes, too few cycles, non-finite values, a
        speed outside :data:`RPM_RANGE`, a grid too coarse for the ISO band, or sensors
        that do not match the components.
    """
    provenance = provenance if provenance is not None else Provenance()
    if not isinstance(provenance, Provenance):
        raise InputError(f"fingerprint: provenance must be a Provenance, got "
                         f"{type(provenance).__name__}")
    where = _where(provenance)
    _check_provenance_fields(provenance, where)
    if not isinstance(cycles, Mapping) or not cycles:
        raise InputError(f"{where}: no component cycles given")
    unknown = [c for c in cycles if c not in COMPONENTS]
    if unknown:
        raise InputError(f"{where}: unknown component(s) {unknown}; known: "
                         f"{', '.join(COMPONENTS)}")
    if isinstance(rpm, bool) or not isinstance(rpm, int | float | np.floating) \
            or not RPM_RANGE[0] <= float(rpm) <= RPM_RANGE[1]:
        raise InputError(f"{where}: speed {rpm!r} rpm is outside {RPM_RANGE[0]:g}.."
                         f"{RPM_RANGE[1]:g} rpm")
    rpm = float(rpm)
    names = [c for c in COMPONENTS if c in cycles]
    arrays = {c: np.asarray(cycles[c], dtype=float) for c in names}
    shapes = {a.shape for a in arrays.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise InputError(f"{where}: every component needs cycles of one shape (n_cycles, S); "
                         f"got {', '.join(f'{c} {a.shape}' for c, a in arrays.items())}")
    n, s = next(iter(shapes))
    if n < MIN_CYCLES:
        raise InputError(f"{where}: {n} cycles; a fingerprint needs at least {MIN_CYCLES}")
    if s < N_SECTORS or s % N_SECTORS:
        raise InputError(f"{where}: {s} samples per cycle is not a positive multiple of "
                         f"{N_SECTORS}")
    if s > MAX_SAMPLES_PER_CYCLE:
        raise InputError(f"{where}: {s} samples per cycle is more than "
                         f"{MAX_SAMPLES_PER_CYCLE}")
    _check_grid(rpm, s, where)
    if sensors is None:
        sensors = {c: Sensor(f"{c}_velocity_mm_s", "velocity", "mm_s") for c in names}
    if not isinstance(sensors, Mapping) or set(sensors) != set(names):
        got = sorted(sensors) if isinstance(sensors, Mapping) else type(sensors).__name__
        raise InputError(f"{where}: sensors must be given for exactly the components "
                         f"{', '.join(names)}; got {got}")
    for c in names:
        _check_sensor(c, sensors[c], where)
    k_orders = order_count(rpm, s)
    prints: dict[str, ComponentPrint] = {}
    for c in names:
        X = arrays[c]
        flat = X.reshape(-1)
        avg = synchronous_average(flat, s, what=f"{where}: {c}")  # checks finiteness
        lv = sync_levels(avg)
        spec = np.abs(np.fft.rfft(avg.average)) * (2.0 / s)
        prints[c] = ComponentPrint(
            sync_average_mm_s=_frozen(avg.average),
            sync_rms_mm_s=float(lv.overall), sync_rms_se_mm_s=float(lv.overall_se),
            sector_sync_rms_mm_s=_frozen(lv.sectors), sector_sync_se_mm_s=_frozen(lv.sectors_se),
            background_rms_mm_s=float(avg.background_rms),
            sector_background_rms_mm_s=_frozen(avg.sector_background_rms),
            levels=level_stats(X, f"{where}: {c}"),
            order_amplitude_mm_s=_frozen(spec[1:k_orders + 1]),
        )
    return Fingerprint(rpm=rpm, samples_per_cycle=int(s), n_cycles=int(n),
                       sensors={c: sensors[c] for c in names}, components=prints,
                       provenance=provenance)


def record_cycles(record: VibrationRecord) -> dict[str, np.ndarray]:
    """The whole angle-domain cycles ``(N, S)`` of every component of a record.

    Parameters
    ----------
    record : VibrationRecord
        On a crank-angle grid whose first sample is at firing TDC (``crank_deg[0] = 0``)
        with a whole number ``S`` of samples per cycle, a multiple of 16 (as the records
        of :mod:`enginehealth.jobs.assess` and the model's are).

    Returns
    -------
    dict of str to ndarray
        Component -> its whole cycles [mm/s] (trailing samples of a partial cycle
        dropped).

    Raises
    ------
    InputError
        A grid that does not start at firing TDC or has no whole multiple-of-16 samples
        per cycle.
    """
    where = f"record {record.name!r}"
    s_exact = record.fs_hz * 120.0 / record.rpm
    s = record.samples_per_cycle
    if abs(s_exact - s) > 1e-6 * s_exact:
        raise InputError(f"{where}: {record.fs_hz:g} Hz at {record.rpm:g} rpm is "
                         f"{s_exact:.6g} samples per cycle, not a whole number")
    if record.n_samples == 0 or abs(float(record.crank_deg[0])) > 1e-9:
        first = float(record.crank_deg[0]) if record.n_samples else float("nan")
        raise InputError(f"{where}: its first sample is at crank angle {first:g} deg; a "
                         "fingerprint needs cycles that start at firing TDC (0 deg)")
    return {c: as_cycles(record.velocity_mm_s[c], s, f"{where}: {c}")
            for c in record.components}


def fingerprint_from_record(record: VibrationRecord, *,
                            sensors: Mapping[str, Sensor] | None = None,
                            provenance: Provenance | None = None) -> Fingerprint:
    """A fingerprint of a healthy record (:func:`record_cycles`, then
    :func:`fingerprint_from_cycles` at the record's speed).

    Raises
    ------
    InputError
        As :func:`record_cycles` and :func:`fingerprint_from_cycles`.
    """
    if provenance is None:
        provenance = Provenance(source=str(record.provenance.get("path", record.name)))
    return fingerprint_from_cycles(record_cycles(record), record.rpm, sensors=sensors,
                                   provenance=provenance)


def sensors_from_columns(columns: Mapping[str, str],
                         mounting: Mapping[str, str] | None = None) -> dict[str, Sensor]:
    """Sensors from a record's columns (``component -> "<component>_<quantity>_<unit>"``,
    e.g. :attr:`enginehealth.measurement.processing.Analysed.columns`).

    Raises
    ------
    InputError
        A column that is not ``<component>_<quantity>_<unit>`` of its component.
    """
    out: dict[str, Sensor] = {}
    for c, col in columns.items():
        rest = col[len(c) + 1:] if isinstance(col, str) and col.startswith(c + "_") else ""
        quantity, _, unit = rest.partition("_")
        if quantity not in SENSOR_QUANTITY_UNITS or unit not in SENSOR_QUANTITY_UNITS[quantity]:
            raise InputError(f"sensor of {c}: column {col!r} is not "
                             f"{c}_<quantity>_<unit>")
        out[c] = Sensor(col, quantity, unit, (mounting or {}).get(c, ""))
    return out


# --------------------------------------------------------------------------------------
# the file
# --------------------------------------------------------------------------------------

def _dump(value: Any, indent: int = 0) -> str:
    """Deterministic JSON text: objects one key a line, arrays of numbers wrapped."""
    pad = "  " * (indent + 1)
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{pad}{json.dumps(k)}: {_dump(v, indent + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + "  " * indent + "}"
    if isinstance(value, list):
        if not value:
            return "[]"
        if all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            texts = [json.dumps(v, allow_nan=False) for v in value]
            if len(texts) <= NUMBERS_PER_LINE:
                return "[" + ", ".join(texts) + "]"
            lines = [", ".join(texts[i:i + NUMBERS_PER_LINE])
                     for i in range(0, len(texts), NUMBERS_PER_LINE)]
            return "[\n" + ",\n".join(pad + line for line in lines) + "\n" + "  " * indent + "]"
        return "[" + ", ".join(_dump(v, indent + 1) for v in value) + "]"
    return json.dumps(value, allow_nan=False)


def save_fingerprint(fp: Fingerprint, path: str | Path) -> Path:
    """Write a fingerprint file (module docstring), atomically and byte-deterministically.

    The document is checked with the loader's rules before anything is written, so a
    saved file always loads.

    Parameters
    ----------
    fp : Fingerprint
        What to save.
    path : path
        Target file; written through a temporary file renamed onto it.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        ``fp`` breaks the file's rules (naming the key path).
    ConfigError
        The file cannot be written (naming the path; an existing file is left as it was).
    """
    if not isinstance(fp, Fingerprint):
        raise InputError(f"save_fingerprint: expected a Fingerprint, got {type(fp).__name__}")
    doc = fp.to_document()
    _from_document(doc, "fingerprint to save")
    text = _dump(doc) + "\n"
    with atomic_file(path) as fh:
        fh.write(text)
    return Path(path)


def is_fingerprint(path: str | Path) -> bool:
    """Whether ``path`` is meant as a fingerprint rather than a record: a regular file
    named ``*.json`` or whose first non-blank character (after a UTF-8 byte-order mark)
    is ``{`` or ``[`` (JSON; a CSV record starts with its header, a WAV file with
    ``RIFF``). Cheap: reads at most :data:`SNIFF_BYTES`; never raises.

    Returns
    -------
    bool
        True: read it with :func:`load_fingerprint` (which then says what is wrong with
        it, if anything); False: a missing, unreadable or special file, or anything else,
        which the record reader judges.
    """
    try:
        with open_regular(path, "file", InputError) as fh:
            head = fh.read(SNIFF_BYTES)
    except (InputError, OSError):
        return False
    head = head.removeprefix(b"\xef\xbb\xbf").lstrip(b" \t\r\n")
    return head.startswith((b"{", b"[")) or Path(path).suffix.lower() == ".json"


class _FieldError(Exception):
    """A problem at a key path (turned into an InputError naming the file)."""

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(f"{path}: {problem}" if path else problem)


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _FieldError("", f"key {k!r} appears twice in one object")
        out[k] = v
    return out


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _type_name(v: Any) -> str:
    return {dict: "an object", list: "an array", str: "text", bool: "true/false",
            type(None): "null", int: "a number", float: "a number"}.get(type(v), type(v).__name__)


def _obj(v: Any, path: str, keys: Sequence[str]) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise _FieldError(path, f"expected an object, got {_type_name(v)}")
    missing = [k for k in keys if k not in v]
    if missing:
        raise _FieldError(path, f"missing key {missing[0]!r}")
    extra = [k for k in v if k not in keys]
    if extra:
        raise _FieldError(path, f"unknown key {_short(extra[0])} (allowed: {', '.join(keys)})")
    return v


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _num(v: Any, path: str, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _FieldError(path, f"expected a number, got {_type_name(v)} {_short(v)}")
    try:
        x = float(v)
    except OverflowError:
        raise _FieldError(path, f"{_short(v)} is too large") from None
    if not math.isfinite(x):
        raise _FieldError(path, f"{x!r} is not finite")
    if nonneg and x < 0.0:
        raise _FieldError(path, f"{x!r} is negative")
    return x


def _int(v: Any, path: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise _FieldError(path, f"expected a whole number, got {_type_name(v)} {_short(v)}")
    if not lo <= v <= hi:
        raise _FieldError(path, f"{_short(v)} is outside {lo}..{hi}")
    return v


def _text(v: Any, path: str, allow_none: bool = False) -> str | None:
    if v is None and allow_none:
        return None
    if not isinstance(v, str):
        raise _FieldError(path, f"expected text{' or null' if allow_none else ''}, got "
                         f"{_type_name(v)}")
    if len(v) > MAX_TEXT:
        raise _FieldError(path, f"text of {len(v)} characters is longer than {MAX_TEXT}")
    return v


def _array(v: Any, path: str, n: int, nonneg: bool) -> np.ndarray:
    if not isinstance(v, list):
        raise _FieldError(path, f"expected an array of {n} numbers, got {_type_name(v)}")
    if len(v) != n:
        raise _FieldError(path, f"{len(v)} values, expected {n}")
    return _frozen([_num(x, f"{path}[{i}]", nonneg) for i, x in enumerate(v)])


def _check_grid(rpm: float, s: int, where: str) -> None:
    fs = s * rpm / 120.0
    if fs < 2.0 * ISO_BAND_HIGH_HZ:
        raise InputError(f"{where}: {s} samples per cycle at {rpm:g} rpm is {fs:g} Hz, "
                         f"too coarse for the ISO band up to {ISO_BAND_HIGH_HZ:g} Hz "
                         f"(needs at least {2.0 * ISO_BAND_HIGH_HZ:g} Hz)")


def _check_created(created: str | None, path: str) -> None:
    if created is None:
        return
    try:
        datetime.datetime.fromisoformat(created)
    except ValueError:
        raise _FieldError(path, f"{_short(created)} is not an ISO 8601 date and time") from None


def _check_provenance_fields(p: Provenance, where: str) -> None:
    try:
        _text(p.source, "provenance.source")
        _text(p.recorded, "provenance.recorded", allow_none=True)
        _text(p.created, "provenance.created", allow_none=True)
        _check_created(p.created, "provenance.created")
        _text(p.tool_version, "provenance.tool_version")
        if not isinstance(p.notes, tuple | list) or len(p.notes) > MAX_NOTES:
            raise _FieldError("provenance.notes", f"expected at most {MAX_NOTES} notes")
        for i, note in enumerate(p.notes):
            _text(note, f"provenance.notes[{i}]")
    except _FieldError as exc:
        raise InputError(f"{where}: {exc}") from None


_TOP_KEYS = ("format", "version", "units", "rpm", "samples_per_cycle", "n_cycles",
             "n_sectors", "provenance", "sensors", "components")


def _parse(doc: Any) -> Fingerprint:
    """Check a JSON document and build the fingerprint; ``_FieldError`` names the key path."""
    if not isinstance(doc, dict):
        raise _FieldError("", f"expected a JSON object, got {_type_name(doc)}")
    if doc.get("format") != FORMAT:
        got = _short(doc["format"]) if "format" in doc else "missing"
        raise _FieldError("format", f"{got} is not {FORMAT!r}: not an enginehealth fingerprint")
    version = doc.get("version")
    if isinstance(version, bool) or version != VERSION or not isinstance(version, int):
        raise _FieldError("version", f"{_short(version)} is not supported (this enginehealth reads "
                              f"version {VERSION})")
    _obj(doc, "", _TOP_KEYS)
    units = _obj(doc["units"], "units", tuple(UNITS))
    for k, want in UNITS.items():
        if units[k] != want:
            raise _FieldError(f"units.{k}", f"{_short(units[k])} is not {want!r} (version "
                                     f"{VERSION} fixes the units)")
    rpm = _num(doc["rpm"], "rpm")
    if not RPM_RANGE[0] <= rpm <= RPM_RANGE[1]:
        raise _FieldError("rpm", f"{rpm!r} is outside {RPM_RANGE[0]:g}..{RPM_RANGE[1]:g} rev/min")
    s = _int(doc["samples_per_cycle"], "samples_per_cycle", N_SECTORS, MAX_SAMPLES_PER_CYCLE)
    if s % N_SECTORS:
        raise _FieldError("samples_per_cycle", f"{s} is not a multiple of {N_SECTORS}")
    try:
        _check_grid(rpm, s, "")
    except InputError as exc:
        raise _FieldError("samples_per_cycle", str(exc).removeprefix(": ")) from None
    n = _int(doc["n_cycles"], "n_cycles", MIN_CYCLES, MAX_CYCLES)
    if _int(doc["n_sectors"], "n_sectors", N_SECTORS, N_SECTORS) != N_SECTORS:
        raise _FieldError("n_sectors", "must be 16")  # pragma: no cover - _int bounds it
    pv = _obj(doc["provenance"], "provenance",
              ("source", "recorded", "created", "tool_version", "notes"))
    notes = pv["notes"]
    if not isinstance(notes, list):
        raise _FieldError("provenance.notes", f"expected an array of text, got {_type_name(notes)}")
    if len(notes) > MAX_NOTES:
        raise _FieldError("provenance.notes", f"{len(notes)} notes, at most {MAX_NOTES}")
    created = _text(pv["created"], "provenance.created", allow_none=True)
    _check_created(created, "provenance.created")
    prov = Provenance(
        source=_text(pv["source"], "provenance.source") or "",
        recorded=_text(pv["recorded"], "provenance.recorded", allow_none=True),
        created=created,
        tool_version=_text(pv["tool_version"], "provenance.tool_version") or "",
        notes=tuple(_text(x, f"provenance.notes[{i}]") or "" for i, x in enumerate(notes)))
    comps = doc["components"]
    if not isinstance(comps, dict):
        raise _FieldError("components", f"expected an object, got {_type_name(comps)}")
    if not comps:
        raise _FieldError("components", "holds no component")
    for c in comps:
        if c not in COMPONENTS:
            raise _FieldError("components", f"unknown component {_short(c)} (known: "
                                     f"{', '.join(COMPONENTS)})")
    order = [c for c in COMPONENTS if c in comps]
    if list(comps) != order:
        raise _FieldError("components", f"components must be in the order {', '.join(order)}")
    sens = _obj(doc["sensors"], "sensors", order)
    sensors: dict[str, Sensor] = {}
    for c in order:
        p = f"sensors.{c}"
        sd = _obj(sens[c], p, ("column", "quantity", "unit", "mounting"))
        column = _text(sd["column"], f"{p}.column") or ""
        if not column:
            raise _FieldError(f"{p}.column", "is empty")
        quantity = _text(sd["quantity"], f"{p}.quantity") or ""
        if quantity not in SENSOR_QUANTITY_UNITS:
            raise _FieldError(f"{p}.quantity", f"{_short(quantity)} is not one of "
                                        f"{', '.join(SENSOR_QUANTITY_UNITS)}")
        unit = _text(sd["unit"], f"{p}.unit") or ""
        if unit not in SENSOR_QUANTITY_UNITS[quantity]:
            raise _FieldError(f"{p}.unit", f"{_short(unit)} is not a unit of {quantity} "
                                    f"({', '.join(SENSOR_QUANTITY_UNITS[quantity])})")
        sensors[c] = Sensor(column, quantity, unit, _text(sd["mounting"], f"{p}.mounting") or "")
    k_orders = order_count(rpm, s)
    lengths = {"S": s, "16": N_SECTORS, "K": k_orders}
    prints: dict[str, ComponentPrint] = {}
    for c in order:
        p = f"components.{c}"
        cd = _obj(comps[c], p, tuple(f for f, _, _ in _FIELDS))
        vals: dict[str, Any] = {}
        for name, length, nonneg in _FIELDS:
            kp = f"{p}.{name}"
            vals[name] = (_array(cd[name], kp, lengths[length], nonneg) if length
                          else _num(cd[name], kp, nonneg))
        _check_levels(vals, n, p)
        levels = LevelStats(n_cycles=n, **{k: vals.pop(k) for k in _LEVEL_FIELDS})
        prints[c] = ComponentPrint(levels=levels, **vals)
    return Fingerprint(rpm=rpm, samples_per_cycle=s, n_cycles=n, sensors=sensors,
                       components=prints, provenance=prov)


#: Largest difference between a stored synchronous level's square and the one its own
#: average and background give, as a fraction of the average's mean square [-]: the
#: rounding of a hand-written file, far below any real difference (1e308 was accepted).
LEVEL_CONSISTENCY = 1e-6


def _check_levels(vals: Mapping[str, Any], n: int, p: str) -> None:
    """The synchronous levels of component ``p`` are those of its own average and
    background (``sync^2 = mean(a^2) - background^2 / N``, :mod:`synchronous`), and not
    silent (nothing can be compared with a silent baseline)."""
    a = np.asarray(vals["sync_average_mm_s"])
    k = 1.0 / n if n >= 2 else 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        a2 = a * a
        if not np.isfinite(a2).all():
            raise _FieldError(f"{p}.sync_average_mm_s", "values so large that their square "
                              "is not a finite number")
        for name, raw, bg in (
                ("sync_rms_mm_s", np.mean(a2, keepdims=True), vals["background_rms_mm_s"]),
                ("sector_sync_rms_mm_s", np.mean(a2.reshape(N_SECTORS, -1), axis=1),
                 vals["sector_background_rms_mm_s"])):
            level = np.atleast_1d(np.asarray(vals[name], dtype=float))
            want = np.maximum(raw - np.square(bg) * k, 0.0)
            off = ~(np.abs(np.square(level) - want) <= LEVEL_CONSISTENCY * raw + 1e-300)
            if off.any():
                i = int(np.argmax(off))
                key = f"{p}.{name}" + (f"[{i}]" if name.startswith("sector") else "")
                raise _FieldError(key, f"{level[i]:.6g} mm/s is not the level of the "
                                  "fingerprint's own average and background "
                                  f"({math.sqrt(want[i]):.6g} mm/s)")
    if vals["sync_rms_mm_s"] <= SILENT_MM_S:
        raise _FieldError(f"{p}.sync_rms_mm_s", f"{vals['sync_rms_mm_s']:.3g} mm/s: the "
                          f"baseline is silent (at most {SILENT_MM_S:g} mm/s); nothing can be "
                          "compared with it")


def _from_document(doc: Any, where: str) -> Fingerprint:
    try:
        return _parse(doc)
    except _FieldError as exc:
        raise InputError(f"{where}: {exc}") from None
    except RecursionError:
        raise InputError(f"{where}: not a fingerprint: nested too deeply") from None


def load_fingerprint(path: str | Path) -> Fingerprint:
    """Read and check a fingerprint file (module docstring: everything is checked).

    Parameters
    ----------
    path : path
        A file written by :func:`save_fingerprint` (or by hand, to the same rules).

    Returns
    -------
    Fingerprint

    Raises
    ------
    InputError
        Missing, unreadable, non-regular or larger than :data:`MAX_FINGERPRINT_BYTES`;
        not UTF-8 JSON; or any field wrong: the message names the file and the key path,
        e.g. ``base.json: components.piston.sector_mean_mm_s[3]: -1.0 is negative``.
    """
    where = str(path)
    raw = read_limited(path, MAX_FINGERPRINT_BYTES, "fingerprint", InputError)
    try:
        text = raw.decode("utf-8-sig")  # an editor's byte-order mark is no error
    except UnicodeDecodeError as exc:
        raise InputError(f"{where}: not a fingerprint: not UTF-8 text (byte {exc.start})") \
            from None
    try:
        doc = json.loads(text, object_pairs_hook=_no_duplicates)
    except _FieldError as exc:
        raise InputError(f"{where}: not valid fingerprint JSON: {exc}") from None
    except RecursionError:
        raise InputError(f"{where}: not a fingerprint: JSON nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError, and integers too long to convert
        raise InputError(f"{where}: not valid JSON ({exc})") from None
    return _from_document(doc, where)
