"""A record against the engine's own fingerprint: a calibration difference or a fault?

:func:`calibration_offset` tells a uniform level offset of every channel with an
unchanged shape - another sensor mount, another amplifier gain - from a fault (its method
is in its docstring), from the record's per-cycle level distributions
(:func:`record_levels`) and the fingerprint's
(:class:`~enginehealth.inference.diagnosis.fingerprint.LevelStats`). What is stored, and
how the file is written and read, is :mod:`~enginehealth.inference.diagnosis.fingerprint`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.fingerprint import (
    Fingerprint,
    LevelStats,
    level_stats,
    record_cycles,
)
from enginehealth.inference.diagnosis.statistics import (
    DEFAULT_ALPHA,
    SECTOR_FLOOR_FRACTION,
    SILENT_MM_S,
    sidak_threshold,
)
from enginehealth.inference.diagnosis.synchronous import CYCLE_DEG, N_SECTORS
from enginehealth.signals.record import VibrationRecord

#: Two channels whose level ratios to the baseline differ by more than this natural-log
#: amount (10 %, well below the 25 % overall anomaly ratio) do not share one calibration.
LEVEL_TOLERANCE_LOG = math.log(1.10)
#: A sector whose level relative to its channel's overall level changed by more than
#: this natural-log amount (20 %, below the 50 % sector anomaly ratio) is a shape change.
SHAPE_TOLERANCE_LOG = math.log(1.20)

__all__ = [
    "LEVEL_TOLERANCE_LOG",
    "SHAPE_TOLERANCE_LOG",
    "CalibrationOffset",
    "calibration_offset",
    "record_levels",
]


class CalibrationOffset(NamedTuple):
    """Outcome of :func:`calibration_offset`.

    Attributes
    ----------
    factor : float
        Common level factor record / fingerprint [-] (the geometric mean of the
        channels' factors, weighted by their precision).
    uniform : bool
        True when every channel carries that factor and its sector shape is unchanged:
        a calibration difference, not a fault.
    explanation : str
        One line for a human, with the per-channel factors.
    """

    factor: float
    uniform: bool
    explanation: str


def record_levels(record: VibrationRecord) -> dict[str, LevelStats]:
    """:func:`level_stats` of every component of a record (:func:`record_cycles`)."""
    return {c: level_stats(X, f"record {record.name!r}: {c}")
            for c, X in record_cycles(record).items()}


def _shape(lv: LevelStats) -> tuple[np.ndarray, np.ndarray]:
    """Sector shape ``ln((m_j + e) / M)`` and its standard error (see calibration_offset)."""
    mean = lv.cycle_rms_mean_mm_s
    e = SECTOR_FLOOR_FRACTION * mean
    m = np.asarray(lv.sector_mean_mm_s) + e
    shape = np.log(m / mean)
    n = max(lv.n_cycles, 1)
    se_sec = np.asarray(lv.sector_std_mm_s) / math.sqrt(n) / m
    se_all = lv.cycle_rms_std_mm_s / math.sqrt(n) / mean
    return shape, np.sqrt(se_sec * se_sec + se_all * se_all)


def calibration_offset(record_levels: Mapping[str, LevelStats], fingerprint: Fingerprint, *,
                       alpha: float = DEFAULT_ALPHA,
                       level_tolerance_log: float = LEVEL_TOLERANCE_LOG,
                       shape_tolerance_log: float = SHAPE_TOLERANCE_LOG) -> CalibrationOffset:
    """Is the record's difference from the fingerprint a uniform calibration offset?

    Another sensor mount or amplifier gain multiplies every cycle's level of a channel by
    one factor ``k``; a gain setting shared by the channels gives every channel the same
    ``k``, and leaves the crank-angle shape alone. So, over the components both hold:

    1. per channel the log level ratio ``d_c = mean ln(cycle RMS) - fingerprint's`` (exact
       ``ln k`` under a gain, whatever the distribution), standard error ``s_c =
       sqrt(sd^2 / N + sd_b^2 / N_b)`` from the per-cycle log scatter of both;
    2. the common factor ``exp(d)``, ``d`` the mean of ``d_c`` weighted by ``1 / (s_c^2 +
       (tol / 3)^2)``;
    3. the shape of each channel: ``h_j = ln((m_j + e) / M)``, ``m_j`` its mean sector
       RMS, ``M`` its mean cycle RMS, ``e`` = 5 % of ``M`` (the sector floor of
       :mod:`~enginehealth.inference.diagnosis.statistics`, so that a near-silent sector does not
       dominate) - unchanged by any gain; its change ``h_j - h_j,b`` with a delta-method
       standard error.

    The offset is *uniform* only when agreement is shown, not merely not refuted (an
    equivalence test: calling a change "calibration" must not hide a fault): every
    ``|d_c - d| + z s`` is within ``level_tolerance_log`` and every ``|h_j - h_j,b| + z
    s_j`` within ``shape_tolerance_log``, ``z`` the Sidak threshold of ``alpha`` over all
    those tests (:func:`~enginehealth.inference.diagnosis.statistics.sidak_threshold`). A single
    common channel is never called uniform: one channel cannot tell a gain from a level
    change.

    Parameters
    ----------
    record_levels : mapping of str to LevelStats
        The record's per-cycle level distributions (:func:`record_levels`).
    fingerprint : Fingerprint
        The engine's healthy baseline.
    alpha : float
        Probability of calling a non-uniform change uniform, over all tests [-].
    level_tolerance_log, shape_tolerance_log : float
        Largest channel-to-channel factor difference and sector shape change still
        counted as one calibration, natural log [-] (default 10 % and 20 %).

    Returns
    -------
    CalibrationOffset
        ``(factor, uniform, explanation)``.

    Raises
    ------
    InputError
        No component in common, a silent channel, or bad levels.
    """
    if not isinstance(fingerprint, Fingerprint):
        raise InputError(f"calibration_offset: expected a Fingerprint, got "
                         f"{type(fingerprint).__name__}")
    common = [c for c in fingerprint.component_names if c in record_levels]
    if not common:
        have = ", ".join(map(str, record_levels)) or "no component"
        raise InputError(f"calibration_offset: the record ({have}) and the fingerprint "
                         f"({', '.join(fingerprint.component_names)}) have no component "
                         "in common")
    for c in common:
        lv = record_levels[c]
        if not isinstance(lv, LevelStats):
            raise InputError(f"calibration_offset: {c}: expected LevelStats, got "
                             f"{type(lv).__name__}")
        for who, x in (("record", lv), ("fingerprint", fingerprint.components[c].levels)):
            if not x.cycle_rms_mean_mm_s > SILENT_MM_S:
                raise InputError(f"calibration_offset: {c}: the {who} is silent "
                                 f"({x.cycle_rms_mean_mm_s:.3g} mm/s); no level ratio")
    n_tests = len(common) * (1 + N_SECTORS)
    _, z = sidak_threshold(alpha, n_tests)
    d = np.empty(len(common))
    s = np.empty(len(common))
    for i, c in enumerate(common):
        r, b = record_levels[c], fingerprint.components[c].levels
        d[i] = r.cycle_rms_log_mean - b.cycle_rms_log_mean
        s[i] = math.sqrt(r.cycle_rms_log_std ** 2 / max(r.n_cycles, 1)
                         + b.cycle_rms_log_std ** 2 / max(b.n_cycles, 1))
    w = 1.0 / (s * s + (level_tolerance_log / 3.0) ** 2)
    dbar = float(np.sum(w * d) / np.sum(w))
    factor = math.exp(dbar)
    per = ", ".join(f"{c} x{math.exp(di):.2f}" for c, di in zip(common, d, strict=True))
    bound = np.abs(d - dbar) + z * np.sqrt(s * s + 1.0 / np.sum(w))
    worst_level = int(np.argmax(bound))
    width = CYCLE_DEG / N_SECTORS
    worst_shape: tuple[float, str, int, float] | None = None
    for c in common:
        hr, sr = _shape(record_levels[c])
        hb, sb = _shape(fingerprint.components[c].levels)
        dh = hr - hb
        sbound = np.abs(dh) + z * np.sqrt(sr * sr + sb * sb)
        j = int(np.argmax(sbound))
        if worst_shape is None or sbound[j] > worst_shape[0]:
            worst_shape = (float(sbound[j]), c, j, float(dh[j]))
    assert worst_shape is not None
    level_ok = bool(bound[worst_level] <= level_tolerance_log)
    shape_ok = worst_shape[0] <= shape_tolerance_log
    if len(common) < 2:
        return CalibrationOffset(factor, False, (
            f"one channel only ({per}): a uniform calibration offset cannot be told from a "
            "level change with one channel; judged as a level change"))
    if not level_ok:
        c = common[worst_level]
        return CalibrationOffset(factor, False, (
            f"not a uniform offset: {c} x{math.exp(d[worst_level]):.2f} against the common "
            f"x{factor:.2f} ({per}; channels must agree within "
            f"{math.exp(level_tolerance_log) - 1:.0%}): a level change of the {c}, not a "
            "calibration"))
    if not shape_ok:
        _, c, j, dh = worst_shape
        return CalibrationOffset(factor, False, (
            f"not a uniform offset: the {c}'s crank-angle shape changed (sector "
            f"{j * width:g}-{(j + 1) * width:g} deg x{math.exp(dh):.2f} relative to its "
            f"overall level; allowed {math.exp(shape_tolerance_log) - 1:.0%}), though the "
            f"levels share x{factor:.2f} ({per})"))
    what = ("levels match the fingerprint" if abs(dbar) <= level_tolerance_log
            else "a calibration difference (sensor mount or gain), not a fault")
    return CalibrationOffset(factor, True, (
        f"uniform level factor x{factor:.2f} on all {len(common)} channels ({per}) with "
        f"unchanged crank-angle shape: {what}"))
