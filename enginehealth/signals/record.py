"""The one record type for any vibration signal, simulated or measured.

A :class:`VibrationRecord` holds the sensor-equivalent vibration velocity [mm/s] of the
components it *has* on one uniform time grid aligned with the crank (``crank_deg``,
0 = firing TDC), and where it came from. A component a record does not measure is simply
absent; nothing downstream judges it. The model's
:class:`~enginehealth.model.result.SimulationResult` gives its record with
:attr:`~enginehealth.model.result.SimulationResult.record`; a measured file becomes one
in :mod:`enginehealth.jobs.assess`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from enginehealth import COMPONENTS
from enginehealth.cycle import cycles_per_s, samples_per_cycle


@dataclass(frozen=True)
class VibrationRecord:
    """Vibration velocity of the present components on a crank-aligned uniform grid.

    Attributes
    ----------
    name : str
        Name of the record in reports (scenario name or file stem); unique in a report.
    rpm : float
        Crank speed [rev/min] the grid is built for.
    fs_hz : float
        Sample rate [Hz]; samples are uniform in time.
    crank_deg : ndarray
        Crank angle of each sample within the 720-degree cycle [deg], 0 = firing TDC.
    velocity_mm_s : mapping of str to ndarray
        Vibration velocity [mm/s] of each component present, keys in
        :data:`~enginehealth.COMPONENTS` order; same length as ``crank_deg``.
    periodic : bool
        True when the samples are whole steady-state cycles (a simulation), so windowed
        metrics may wrap around the end; False for a measured record.
    provenance : mapping
        Where the signal comes from: ``source`` (``"simulation"`` or ``"measurement"``)
        and, for a simulation, ``scenario`` and ``seed``; for a measurement ``path``,
        ``speed_source``, ``columns``, ``source_fs_hz``, ``cycles``...
    """

    name: str
    rpm: float
    fs_hz: float
    crank_deg: np.ndarray
    velocity_mm_s: Mapping[str, np.ndarray]
    periodic: bool = False
    provenance: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = [c for c in self.velocity_mm_s if c not in COMPONENTS]
        if unknown:
            raise ValueError(f"record {self.name!r}: unknown component(s) {unknown}; "
                             f"known: {', '.join(COMPONENTS)}")
        n = np.shape(self.crank_deg)[0]
        for c, v in self.velocity_mm_s.items():
            if np.shape(v) != (n,):
                raise ValueError(f"record {self.name!r}: {c} has {np.shape(v)} samples, the "
                                 f"crank-angle grid {n}")

    @property
    def components(self) -> tuple[str, ...]:
        """The components present, in report order."""
        return tuple(c for c in COMPONENTS if c in self.velocity_mm_s)

    @property
    def n_samples(self) -> int:
        """Samples per channel."""
        return int(np.shape(self.crank_deg)[0])

    @property
    def t_s(self) -> np.ndarray:
        """Time of each sample since the first [s]."""
        return np.arange(self.n_samples) / self.fs_hz

    @property
    def samples_per_cycle(self) -> int:
        """Whole samples per 720-degree cycle."""
        return samples_per_cycle(self.fs_hz, self.rpm)

    @property
    def n_cycles(self) -> float:
        """Number of 720-degree cycles held."""
        return float(self.n_samples / self.fs_hz * cycles_per_s(self.rpm))


__all__ = ["VibrationRecord"]
