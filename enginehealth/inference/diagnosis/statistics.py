"""Level changes against a baseline judged by statistics with a stated false-alarm rate.

The fixed ratios of :mod:`enginehealth.inference.diagnosis.anomaly` (overall 1.25, sector 1.5) say
nothing about how often a healthy engine crosses them: a simulated baseline has no
cycle-to-cycle scatter, a real record has. This module tests each level of the
*synchronous* part of a record (:mod:`enginehealth.inference.diagnosis.synchronous`; the
non-synchronous background is removed and its bias corrected, so sensor noise does not
read as a rise) against the baseline's, with the record's own scatter as the yardstick.

Test statistic
--------------
For one component there are 17 tests: the overall synchronous level and the 16 sector
levels (45 deg each). For each, with ``L`` the record's level and ``L_b`` the baseline's
[mm/s], their jackknife standard errors ``se``, ``se_b`` (:func:`sync_levels`) and a floor
``e`` (``OVERALL_FLOOR_FRACTION = 0.01`` / ``SECTOR_FLOOR_FRACTION = 0.05`` times the
baseline's overall level, so that a sector rising from almost nothing does not count; the
same regularisation as ``anomaly``)::

    d   = ln((L + e) / (L_b + e))                               log-level change
    s_d = sqrt((se / (L + e))^2 + (se_b / (L_b + e))^2)          its standard error
    t   = (|d| - m) / s_d                                        m: minimum effect size

``m`` is the model-uncertainty margin (:class:`Margins`): the change must exceed ``m``
*and* be significant, i.e. the null hypothesis is ``|true d| <= m`` (an interval null),
with the two-sided p-value at its boundary ``p = F(-t) + F(-(|d| + m) / s_d)``, ``F`` the
Student t distribution with Welch-Satterthwaite degrees of freedom (``n - 1`` per side).
The t distribution matters: with 10 cycles, ``P(|t_9| > 3.85)`` is 33 times the normal
tail. For a model baseline, which has no scatter, ``MODEL_MARGINS`` are ``ln 1.25`` on
the overall level and ``ln 1.5`` on sectors: the fixed thresholds of ``anomaly``, now a
floor under a statistical test; a scatter-free comparison (both errors 0) reduces to
exactly those thresholds. Against an earlier record of the same engine ``RECORD_MARGINS``
are 0 (pure statistics); a caller who knows the session-to-session variation of a
measurement point passes it as a margin.

Both directions are tested: a level far *below* the baseline is flagged as a
``decrease`` (a dead or detached sensor, or a wrong channel map; :mod:`sensor_check` says
which).

False-alarm rate
----------------
Sidak correction over all tests of a record: per-test level ``alpha_1 = 1 - (1 -
alpha)^(1 / n_tests)``, reported as the equivalent two-sided normal threshold ``z_crit =
Phi^-1(1 - alpha_1 / 2)`` (3.85 for ``alpha = 0.01`` and 85 tests: 5 components x 17).
Each test's p-value is reported as the normal-equivalent ``z = Phi^-1(1 - p / 2)``, so
``z > z_crit`` is the flag. Sidak is exact for independent tests and conservative for
positively dependent ones (sectors of one cycle share its amplitude scatter).

Measured (``tests/test_statistics.py``, seeded; synthetic 5-component records on a grid of
96 samples per cycle, 10-100 cycles, 4 % random per-cycle amplitude scatter, white noise
at 20-50 % of the level, a background tone at least a quarter order off every engine
order, phase aligned; ``alpha = 0.01`` over 85 tests):

* false alarms against an earlier healthy record (``RECORD_MARGINS``): 1 of 500 records
  (0.2 %), 1 of 2500 components (0.04 %): below the stated 1 % (Sidak and the jackknife,
  which over-states the error of quiet sectors by up to 1.4x, are conservative);
* false alarms against the scatter-free model (``MODEL_MARGINS``), the record's true level
  10 % above the model's: 0 of 1000 components;
* detection against an earlier record: one sector 1.5x in 94.7 % of 150 records, the
  overall level 1.3x in 100 %; no other component flagged in those records;
* detection against the model (margins are the floor): one sector 2.0x 98 %, overall
  1.5x 100 %, overall 1.3x 72 %, one sector exactly 1.5x 0 % (at the margin by
  construction, of 60 records each).

A background tone within ``1 / N`` orders of an engine order looks synchronous over ``N``
cycles and counts as engine vibration (in the measurement above such tones gave 21 % of
records flagged, hence the quarter-order restriction); a record with one should be
checked in its order spectrum.

Assumptions: cycles independent (no slow drift within a record: check
``trend_per_cycle``); record and baseline phase-aligned (:mod:`phase`); levels
log-normal enough for a t test (jackknife errors measured against the between-record
scatter in ``tests/test_synchronous.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special

from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.synchronous import CYCLE_DEG, N_SECTORS, SyncLevels

#: Family-wise false-alarm rate of one record (all its components together) [-].
DEFAULT_ALPHA = 0.01
#: Tests per component: the overall level and 16 sector levels.
TESTS_PER_COMPONENT = 1 + N_SECTORS
#: Tests of a record of all five components (the default Sidak family).
DEFAULT_N_TESTS = 5 * TESTS_PER_COMPONENT
#: Level floors as fractions of the baseline's overall level (module docstring).
OVERALL_FLOOR_FRACTION = 0.01
SECTOR_FLOOR_FRACTION = 0.05
#: Below this level [mm/s] a baseline is silent: no ratio against it is defined.
SILENT_MM_S = 1e-6

__all__ = [
    "DEFAULT_ALPHA",
    "DEFAULT_N_TESTS",
    "MODEL_MARGINS",
    "OVERALL_FLOOR_FRACTION",
    "RECORD_MARGINS",
    "SECTOR_FLOOR_FRACTION",
    "TESTS_PER_COMPONENT",
    "LevelTest",
    "LevelVerdict",
    "Margins",
    "compare_levels",
    "sidak_threshold",
]


@dataclass(frozen=True)
class Margins:
    """Minimum log-level changes that count (model uncertainty), natural log [-].

    Attributes
    ----------
    overall_log : float
        Margin on the overall level (``ln 1.25`` = a 25 % change).
    sector_log : float
        Margin on each sector level.
    """

    overall_log: float
    sector_log: float

    def __post_init__(self) -> None:
        for name in ("overall_log", "sector_log"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0.0):
                raise InputError(f"statistics: margin {name} must be a finite number >= 0, "
                                 f"got {v!r}")


#: For a simulated baseline (no scatter): the fixed ratios of ``anomaly`` as minimum effect.
MODEL_MARGINS = Margins(math.log(1.25), math.log(1.5))
#: For an earlier record of the same engine: statistics only.
RECORD_MARGINS = Margins(0.0, 0.0)


def sidak_threshold(alpha: float = DEFAULT_ALPHA,
                    n_tests: int = DEFAULT_N_TESTS) -> tuple[float, float]:
    """Per-test level and two-sided normal threshold for a family-wise rate ``alpha``.

    Parameters
    ----------
    alpha : float
        Family-wise false-alarm probability, 0 < alpha < 1 [-].
    n_tests : int
        Number of tests in the family (>= 1).

    Returns
    -------
    (alpha_1, z_crit) : tuple of float
        ``1 - (1 - alpha)^(1 / n_tests)`` and ``Phi^-1(1 - alpha_1 / 2)``.

    Raises
    ------
    InputError
        ``alpha`` outside (0, 1) or ``n_tests`` < 1.
    """
    if not (isinstance(alpha, int | float) and 0.0 < alpha < 1.0):
        raise InputError(f"statistics: alpha must be in (0, 1), got {alpha!r}")
    if isinstance(n_tests, bool) or not isinstance(n_tests, int | np.integer) or n_tests < 1:
        raise InputError(f"statistics: n_tests must be an integer >= 1, got {n_tests!r}")
    a1 = -math.expm1(math.log1p(-alpha) / n_tests)
    return a1, float(-special.ndtri(a1 / 2.0))


@dataclass(frozen=True)
class LevelTest:
    """One level tested against the baseline.

    Attributes
    ----------
    label : str
        ``"overall"`` or ``"sector 135-180 deg"``.
    lo_deg, hi_deg : float
        Crank-angle range [deg] (0 and 720 for the overall level).
    ratio : float
        ``(L + e) / (L_b + e)`` [-].
    log_ratio, se_log, margin_log : float
        ``d``, its standard error ``s_d`` and the margin ``m`` [-].
    z : float
        Normal-equivalent of the p-value, ``Phi^-1(1 - p / 2)`` (inf when ``s_d = 0`` and
        ``|d| > m``) [-].
    p_value : float
        At the boundary of the interval null ``|d| <= m`` [-].
    flag : bool
        ``p < alpha_1`` (equivalently ``z > z_crit``).
    direction : str
        ``"increase"`` or ``"decrease"`` (the sign of ``d``; ``"none"`` for ``d = 0``).
    """

    label: str
    lo_deg: float
    hi_deg: float
    ratio: float
    log_ratio: float
    se_log: float
    margin_log: float
    z: float
    p_value: float
    flag: bool
    direction: str


@dataclass(frozen=True)
class LevelVerdict:
    """A component's synchronous levels against the baseline, with a stated false-alarm rate.

    Attributes
    ----------
    component : str
        What was tested.
    flag : bool
        Any of the 17 tests flagged.
    direction : str
        ``"increase"``, ``"decrease"``, ``"mixed"`` (both among the flagged) or ``"none"``.
    statistic : float
        ``z`` of the strongest test (smallest p) [-].
    threshold : float
        ``z_crit`` [-].
    p_value : float
        p of the strongest test [-].
    effect_size : float
        Ratio of the strongest test [-].
    sectors : tuple of (float, float)
        Crank-angle ranges [deg] of the flagged sectors.
    overall : LevelTest
        The overall-level test.
    sector_tests : tuple of LevelTest
        The 16 sector tests, 0-45 deg first.
    alpha, n_tests : float, int
        Family-wise rate and family size behind ``threshold``.
    explanation : str
        One line for a human.
    """

    component: str
    flag: bool
    direction: str
    statistic: float
    threshold: float
    p_value: float
    effect_size: float
    sectors: tuple[tuple[float, float], ...]
    overall: LevelTest
    sector_tests: tuple[LevelTest, ...]
    alpha: float
    n_tests: int
    explanation: str


def _tests(L: np.ndarray, se: np.ndarray, n: int, Lb: np.ndarray, seb: np.ndarray, nb: int,
           e: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, ...]:
    """Vectorised tests: (d, s_d, p, z) for levels ``L`` against ``Lb`` (module docstring)."""
    d = np.log((L + e) / (Lb + e))
    v1 = (se / (L + e)) ** 2
    v2 = (seb / (Lb + e)) ** 2
    var = v1 + v2
    sd = np.sqrt(var)
    # Welch-Satterthwaite degrees of freedom; inf where no side has scatter
    den = np.zeros_like(var)
    if n > 1:
        den = den + v1 * v1 / (n - 1.0)
    if nb > 1:
        den = den + v2 * v2 / (nb - 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        df = np.where(den > 0.0, var * var / np.where(den > 0.0, den, 1.0), np.inf)
        safe = np.where(sd > 0.0, sd, 1.0)
        p = special.stdtr(df, -(np.abs(d) - m) / safe) + special.stdtr(df, -(np.abs(d) + m) / safe)
    p = np.where(sd > 0.0, p, np.where(np.abs(d) > m, 0.0, 1.0))
    p = np.clip(p, 0.0, 1.0)
    with np.errstate(divide="ignore"):
        z = np.maximum(-special.ndtri(p / 2.0), 0.0)
    return d, sd, p, z


def _levels_ok(lv: SyncLevels, what: str) -> None:
    if not isinstance(lv, SyncLevels):
        raise InputError(f"statistics: {what} must be SyncLevels (synchronous.sync_levels), "
                         f"got {type(lv).__name__}")
    vals = np.concatenate(([lv.overall, lv.overall_se], lv.sectors, lv.sectors_se))
    if lv.sectors.shape != (N_SECTORS,) or lv.sectors_se.shape != (N_SECTORS,):
        raise InputError(f"statistics: {what} must have {N_SECTORS} sector levels")
    if not np.all(np.isfinite(vals)) or np.any(vals < 0.0):
        raise InputError(f"statistics: {what} levels must be finite and >= 0")


def _fmt_z(z: float) -> str:
    return "inf" if math.isinf(z) else f"{z:.1f}"


def compare_levels(record: SyncLevels, baseline: SyncLevels, component: str = "channel", *,
                   margins: Margins = MODEL_MARGINS, alpha: float = DEFAULT_ALPHA,
                   n_tests: int = DEFAULT_N_TESTS) -> LevelVerdict:
    """Test a component's synchronous levels against its baseline's (module docstring).

    Parameters
    ----------
    record, baseline : SyncLevels
        Levels [mm/s] and jackknife standard errors [mm/s] of the record and the baseline,
        phase-aligned, from :func:`enginehealth.inference.diagnosis.synchronous.sync_levels`.
    component : str
        Name used in the result and the explanation.
    margins : Margins
        Minimum log-level effects: ``MODEL_MARGINS`` for a simulated baseline,
        ``RECORD_MARGINS`` for an earlier record.
    alpha : float
        Family-wise false-alarm probability over ``n_tests`` [-].
    n_tests : int
        Size of the family: 17 per component tested in the record (85 for five).

    Returns
    -------
    LevelVerdict
        Flag, direction, the strongest test's z, p and ratio, the threshold, flagged
        sectors, all 17 tests and a one-line explanation.

    Raises
    ------
    InputError
        Bad levels, a silent baseline, or bad ``alpha`` / ``n_tests`` / ``margins``.
    """
    _levels_ok(record, "record")
    _levels_ok(baseline, "baseline")
    if not isinstance(margins, Margins):
        raise InputError(f"statistics: margins must be Margins, got {type(margins).__name__}")
    a1, zc = sidak_threshold(alpha, n_tests)
    if baseline.overall <= SILENT_MM_S:
        raise InputError(f"statistics: {component}: the baseline is silent "
                         f"({baseline.overall:.3g} mm/s); no ratio against it is defined")
    width = CYCLE_DEG / N_SECTORS
    L = np.concatenate(([record.overall], record.sectors))
    se = np.concatenate(([record.overall_se], record.sectors_se))
    Lb = np.concatenate(([baseline.overall], baseline.sectors))
    seb = np.concatenate(([baseline.overall_se], baseline.sectors_se))
    e = np.full(TESTS_PER_COMPONENT, SECTOR_FLOOR_FRACTION * baseline.overall)
    e[0] = OVERALL_FLOOR_FRACTION * baseline.overall
    m = np.full(TESTS_PER_COMPONENT, margins.sector_log)
    m[0] = margins.overall_log
    d, sd, p, z = _tests(L, se, record.n_cycles, Lb, seb, baseline.n_cycles, e, m)
    labels = ["overall"] + [f"sector {j * width:g}-{(j + 1) * width:g} deg"
                            for j in range(N_SECTORS)]
    ranges = [(0.0, CYCLE_DEG)] + [(j * width, (j + 1) * width) for j in range(N_SECTORS)]
    all_tests = tuple(
        LevelTest(labels[k], ranges[k][0], ranges[k][1], float(np.exp(d[k])), float(d[k]),
                  float(sd[k]), float(m[k]), float(z[k]), float(p[k]), bool(p[k] < a1),
                  "increase" if d[k] > 0 else "decrease" if d[k] < 0 else "none")
        for k in range(TESTS_PER_COMPONENT))
    overall, secs = all_tests[0], all_tests[1:]
    tests = (overall, *secs)
    strongest = min(tests, key=lambda t: (t.p_value, -abs(t.log_ratio)))
    flagged = [t for t in tests if t.flag]
    dirs = {t.direction for t in flagged}
    direction = "none" if not flagged else dirs.pop() if len(dirs) == 1 else "mixed"
    level = f"({alpha * 100:g} % false-alarm level over {n_tests} tests)"
    if flagged:
        more = len(flagged) - 1
        extra = f"; {more} more test{'s' if more > 1 else ''} flagged" if more else ""
        text = (f"{strongest.label} {strongest.ratio:.2f}x baseline, z = "
                f"{_fmt_z(strongest.z)} > {zc:.1f} {level}{extra}")
    else:
        text = (f"no departure: largest {strongest.label} {strongest.ratio:.2f}x baseline, "
                f"z = {_fmt_z(strongest.z)} <= {zc:.1f} {level}")
    return LevelVerdict(
        component=component, flag=bool(flagged), direction=direction,
        statistic=strongest.z, threshold=zc, p_value=strongest.p_value,
        effect_size=strongest.ratio,
        sectors=tuple((t.lo_deg, t.hi_deg) for t in secs if t.flag),
        overall=overall, sector_tests=secs, alpha=float(alpha), n_tests=int(n_tests),
        explanation=f"{component}: {text}")
