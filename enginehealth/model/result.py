"""The result of simulating one scenario: labelled arrays over the steady-state cycles."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import pandas as pd

from enginehealth import COMPONENTS
from enginehealth.cycle import cycles_per_s
from enginehealth.signals.record import VibrationRecord


@dataclass(frozen=True)
class SimulationResult:
    """Steady-state response of one scenario (warm-up cycles already discarded).

    Attributes
    ----------
    scenario : str
        Scenario name.
    rpm : float
        Governed crank speed [rev/min].
    fs_hz : float
        Output sample rate [Hz]; samples are uniform in time.
    t_s : ndarray
        Time since the start of the first kept cycle [s].
    crank_deg : ndarray
        Crank angle within the four-stroke cycle [deg], 0 <= angle < 720, 0 = firing TDC.
    velocity_mm_s, displacement_m, acceleration_m_s2 : dict[str, ndarray]
        Sensor-equivalent vibration of each component in ``COMPONENTS``: the deviation of
        its motion from the rigid, kinematic motion (see ``enginehealth.model.engine``
        for where each is "measured"). The acceleration is the derivative of the sampled
        velocity, band-limited to the Nyquist frequency as behind a logger's anti-alias
        filter (``simulate.sensor_acceleration``).
    pressure_pa : ndarray
        Cylinder gas pressure [Pa, absolute].
    seed : int
        Seed of the scenario's random fault excitation (recorded even when unused).
    info : dict
        Solver statistics and settings (steps, RHS evaluations, wall time [s], tolerances).
    """

    scenario: str
    rpm: float
    fs_hz: float
    t_s: np.ndarray
    crank_deg: np.ndarray
    velocity_mm_s: dict[str, np.ndarray]
    displacement_m: dict[str, np.ndarray]
    acceleration_m_s2: dict[str, np.ndarray]
    pressure_pa: np.ndarray
    seed: int
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_cycles(self) -> float:
        """Number of 720-degree cycles held in the arrays."""
        return float(self.t_s.size / self.fs_hz * cycles_per_s(self.rpm))

    @cached_property
    def record(self) -> VibrationRecord:
        """The vibration of all five components as the one record type the judgement
        reads (same arrays, no copy)."""
        return VibrationRecord(
            name=self.scenario, rpm=float(self.rpm), fs_hz=float(self.fs_hz),
            crank_deg=self.crank_deg, velocity_mm_s=dict(self.velocity_mm_s),
            periodic=bool(self.info.get("periodic", False)),
            provenance={"source": "simulation", "scenario": self.scenario,
                        "seed": self.seed})

    def to_frame(self) -> pd.DataFrame:
        """One row per sample: ``t_s``, ``crank_deg``, ``<component>_velocity_mm_s`` for the
        five components (the contract), then displacement, acceleration and pressure."""
        cols: dict[str, np.ndarray] = {"t_s": self.t_s, "crank_deg": self.crank_deg}
        for c in COMPONENTS:
            cols[f"{c}_velocity_mm_s"] = self.velocity_mm_s[c]
        for c in COMPONENTS:
            cols[f"{c}_displacement_m"] = self.displacement_m[c]
        for c in COMPONENTS:
            cols[f"{c}_accel_m_s2"] = self.acceleration_m_s2[c]
        cols["cylinder_pressure_bar"] = self.pressure_pa / 1e5
        return pd.DataFrame(cols)
