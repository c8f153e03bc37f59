"""The four-stroke engine cycle: the constants and small laws every layer shares.

A four-stroke engine fires once every two crank revolutions, so its cycle is 720 crank
degrees (domain notes, section 1). The firing frequency is ``rpm / 120`` Hz (engine
order 0.5), and one cycle lasts ``120 / rpm`` seconds. Crank angles are measured from
firing TDC, 0 <= angle < 720 deg.

The functions keep the arithmetic of the expressions they replace (``120.0 / rpm``,
``rpm / 120.0``), so results stay bit-identical wherever they are used.
"""

from __future__ import annotations

from typing import Any

#: Crank degrees of one four-stroke cycle (two revolutions).
CYCLE_DEG = 720.0
#: Crank revolutions per four-stroke cycle.
REVS_PER_CYCLE = 2
#: Seconds per cycle times rpm: one cycle lasts ``CYCLE_SECONDS_RPM / rpm`` seconds.
CYCLE_SECONDS_RPM = 60.0 * REVS_PER_CYCLE
#: Crank degrees per second per rpm (360 deg per revolution / 60 s per minute).
DEG_PER_S_PER_RPM = 6.0
#: Equal crank-angle sectors of the cycle in the sector tables (45 deg each).
N_SECTORS = 16


def cycle_period_s(rpm: Any) -> Any:
    """Duration of one 720-degree cycle [s] at ``rpm`` [rev/min] (floats or CasADi)."""
    return CYCLE_SECONDS_RPM / rpm


def cycles_per_s(rpm: Any) -> Any:
    """Cycle (firing) frequency [Hz] at ``rpm`` [rev/min]: engine order 0.5."""
    return rpm / CYCLE_SECONDS_RPM


def samples_per_cycle(fs_hz: float, rpm: float) -> int:
    """Whole samples per 720-degree cycle of a grid sampled at ``fs_hz`` [Hz]."""
    return int(round(fs_hz * CYCLE_SECONDS_RPM / rpm))


def sector_width_deg(n_sectors: int = N_SECTORS) -> float:
    """Width [deg] of each of ``n_sectors`` equal sectors of the cycle."""
    return CYCLE_DEG / n_sectors


__all__ = [
    "CYCLE_DEG",
    "CYCLE_SECONDS_RPM",
    "DEG_PER_S_PER_RPM",
    "N_SECTORS",
    "REVS_PER_CYCLE",
    "cycle_period_s",
    "cycles_per_s",
    "samples_per_cycle",
    "sector_width_deg",
]
