"""Time-synchronous averaging in the crank-angle domain.

A measured record on the analysis grid (``S`` samples per 720-degree four-stroke cycle,
``S`` a multiple of 16, see
:func:`enginehealth.measurement.processing.analysis_samples_per_cycle`) is the sum of a
part that repeats every cycle - the engine orders: gas and inertia forces, valve events,
mesh - and a part that does not - combustion scatter, background machinery, sensor
noise. Averaging the record over its cycles at the same crank angle keeps the first and
suppresses the second.

Method
------
The whole cycles of ``x`` (the trailing samples of an incomplete cycle are ignored) are
reshaped to ``X`` of shape ``(N, S)``, ``N`` cycles. Then

* synchronous average ``a[i] = mean_k X[k, i]`` (one cycle, [mm/s]);
* non-synchronous residual ``R[k, i] = X[k, i] - a[i]`` (the record minus its average);
* RMS of each part over the grid: ``total^2 = mean(X^2)``, ``sync_raw^2 = mean(a^2)``,
  ``residual_raw^2 = mean(R^2)``. Because ``sum_k R[k, i] = 0`` the cross term vanishes and
  ``total^2 = sync_raw^2 + residual_raw^2`` holds exactly (to round-off) for whole
  cycles.

Bias of the averaged estimate and its correction
------------------------------------------------
Model ``X[k, i] = s[i] + n[k, i]`` with ``s`` periodic and ``n`` of zero mean, power
``sigma^2`` and independent from cycle to cycle (white noise; a background tone whose
frequency is not a multiple of the cycle rate behaves alike once averaged over many
cycles). Then ``a = s + mean_k n``, and

* ``E[sync_raw^2] = mean(s^2) + sigma^2 / N``: the average still carries ``1/N`` of the
  noise power, so it over-states the synchronous level;
* ``E[residual_raw^2] = sigma^2 (1 - 1/N)``: the residual lacks that same share.

The unbiased estimates used here are ``background^2 = residual_raw^2 N / (N - 1)`` and
``sync^2 = max(sync_raw^2 - background^2 / N, 0)``. They keep the identity
``sync^2 + background^2 = total^2`` exactly (as long as the ``max`` does not bite), since
``sync_raw^2 - residual_raw^2 / (N - 1) + residual_raw^2 N / (N - 1) = total^2``. With
``N = 1`` nothing can be separated: the background is reported as 0 and the sync level is
the total (a one-cycle model baseline is periodic by construction).

Accuracy (used by ``tests/test_synchronous.py``): with white noise of power ``sigma^2``
over ``S`` independent samples per cycle, the error of ``sync^2`` is dominated by the
cross term ``2 mean(s mean_k n)``, of standard deviation ``2 s_rms sigma / sqrt(N S)``;
so the sync RMS scatters by ``sigma / sqrt(N S)`` [mm/s]. An incommensurate tone of
amplitude ``b`` whose phase advances by ``theta`` per cycle leaves ``b / (N |sin(theta/2)|)``
of its amplitude in the average (a geometric sum of ``N`` unit phasors), i.e. it decays as
``1/N``, not ``1/sqrt(N)``.

Per-cycle quantities for statistics
-----------------------------------
``cycle_sector_rms`` ``(N, 16)``: RMS of each 45-degree sector in each cycle (total
signal); ``cycle_rms`` ``(N,)`` and its relative linear trend per cycle; and
``sync_gain`` ``(N, 16)`` / ``cycle_gain`` ``(N,)``: the least-squares amplitude of each
cycle's sector (or cycle) along the synchronous template, ``<X_k, a> / <a, a>``, whose mean
over cycles is exactly 1; its scatter is the cycle-to-cycle amplitude modulation of the
*synchronous* part. :func:`sync_levels` gives the levels with jackknife standard errors
over cycles, which :mod:`enginehealth.inference.diagnosis.statistics` uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from enginehealth.cycle import CYCLE_DEG
from enginehealth.errors import InputError

#: Crank-angle sectors of the analysis: 16 of 45 degrees over the 720-degree cycle.
N_SECTORS = 16

__all__ = [
    "CYCLE_DEG",
    "N_SECTORS",
    "SyncLevels",
    "SynchronousAverage",
    "as_cycles",
    "sync_levels",
    "synchronous_average",
]


def as_cycles(x: np.ndarray, samples_per_cycle: int, what: str = "record") -> np.ndarray:
    """The whole cycles of a crank-angle-domain record as a ``(n_cycles, S)`` array.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Record on the crank-angle grid, first sample at the grid's angle 0 [any unit].
    samples_per_cycle : int
        ``S``, samples per 720-degree cycle; a positive multiple of 16.
    what : str
        Name of the record for error messages.

    Returns
    -------
    ndarray, shape (n // S, S)
        A view of the whole cycles (trailing samples of an incomplete cycle dropped).

    Raises
    ------
    InputError
        ``x`` not 1-D, not finite, shorter than one cycle, or a bad ``S``.
    """
    s = samples_per_cycle
    if isinstance(s, bool) or not isinstance(s, int | np.integer) or s <= 0 or s % N_SECTORS:
        raise InputError(f"{what}: samples_per_cycle must be a positive multiple of "
                         f"{N_SECTORS}, got {samples_per_cycle!r}")
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise InputError(f"{what}: expected a 1-D record, got shape {a.shape}")
    if a.size < s:
        raise InputError(f"{what}: {a.size} samples are less than one cycle of {s}")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.isfinite(a))[0])
        raise InputError(f"{what}: sample {bad} is not finite ({a[bad]!r})")
    n = a.size // s
    return a[: n * s].reshape(n, s)


def _gain(X: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Per-row least-squares amplitude of ``X[..., k, :]`` along ``a`` (last axis)."""
    aa = np.einsum("...i,...i->...", a, a)
    xa = np.einsum("...ki,...i->...k", X, a)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = xa / aa[..., None]
    return np.where(aa[..., None] > 0.0, g, 1.0)


def _trend(y: np.ndarray) -> float:
    """Least-squares slope of ``y`` against its index, relative to its mean [1/cycle]."""
    n = y.size
    m = float(np.mean(y))
    if n < 2 or m <= 0.0:
        return 0.0
    k = np.arange(n, dtype=float) - (n - 1) / 2.0
    return float(np.dot(k, y - m) / np.dot(k, k) / m)


@dataclass(frozen=True)
class SynchronousAverage:
    """A record split into its synchronous (cycle-repeating) and non-synchronous parts.

    Attributes
    ----------
    average : ndarray, shape (S,)
        Synchronous average over the cycles [unit of the record, mm/s for velocity].
    residual : ndarray, shape (N, S)
        Record minus its average, cycle by cycle [same unit].
    n_cycles : int
        ``N``, whole cycles used.
    total_rms : float
        RMS of the whole cycles [same unit].
    sync_rms_raw, residual_rms_raw : float
        RMS of the average and of the residual; ``total^2 = sync_raw^2 + residual_raw^2``.
    sync_rms : float
        Synchronous level with the ``sigma^2 / N`` noise bias removed (module docstring).
    background_rms : float
        Non-synchronous (background) level, residual corrected by ``N / (N - 1)``.
    sector_sync_rms, sector_background_rms : ndarray, shape (16,)
        The same two corrected levels per 45-degree sector.
    sector_sync_ms_raw : ndarray, shape (16,)
        Mean square of the average in each sector, before the bias correction [unit^2].
    cycle_sector_rms : ndarray, shape (N, 16)
        RMS of each sector in each cycle (total signal).
    cycle_rms : ndarray, shape (N,)
        RMS of each cycle (total signal).
    sync_gain : ndarray, shape (N, 16)
        Amplitude of each cycle's sector along the average's sector, mean 1 over cycles.
    cycle_gain : ndarray, shape (N,)
        The same over the whole cycle.
    trend_per_cycle : float
        Least-squares slope of ``cycle_rms`` over the cycle index divided by its mean
        [1/cycle] (0.01 = the level grows by 1 % of its mean per cycle).
    """

    average: np.ndarray
    residual: np.ndarray
    n_cycles: int
    total_rms: float
    sync_rms_raw: float
    residual_rms_raw: float
    sync_rms: float
    background_rms: float
    sector_sync_rms: np.ndarray
    sector_background_rms: np.ndarray
    sector_sync_ms_raw: np.ndarray
    cycle_sector_rms: np.ndarray
    cycle_rms: np.ndarray
    sync_gain: np.ndarray
    cycle_gain: np.ndarray
    trend_per_cycle: float

    @property
    def samples_per_cycle(self) -> int:
        """``S``, samples per 720-degree cycle."""
        return int(self.average.size)


def _corrected(sync_ms: np.ndarray, res_ms: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Bias-corrected (sync, background) RMS from raw mean squares over ``n`` cycles."""
    if n < 2:
        return np.sqrt(sync_ms), np.zeros_like(res_ms)
    bg = res_ms * (n / (n - 1.0))
    return np.sqrt(np.maximum(sync_ms - bg / n, 0.0)), np.sqrt(bg)


def synchronous_average(x: np.ndarray, samples_per_cycle: int,
                        what: str = "record") -> SynchronousAverage:
    """Time-synchronous average of a crank-angle-domain record, with its residual.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Record on the crank-angle grid (e.g. ISO-band velocity [mm/s]), first sample at
        the grid's crank angle 0, ``S`` samples per 720-degree cycle.
    samples_per_cycle : int
        ``S``, a positive multiple of 16 (so every 45-degree sector has ``S / 16`` samples).
    what : str
        Name of the record for error messages.

    Returns
    -------
    SynchronousAverage
        Average, residual, raw and bias-corrected levels, per-cycle sector levels and
        gains, and the level trend (see the module docstring for the definitions).

    Raises
    ------
    InputError
        Bad record or grid (see :func:`as_cycles`).
    """
    X = as_cycles(x, samples_per_cycle, what)
    n, s = X.shape
    a = X.mean(axis=0)
    R = X - a
    m = s // N_SECTORS
    Xs = X.reshape(n, N_SECTORS, m)
    As = a.reshape(N_SECTORS, m)
    Rs = R.reshape(n, N_SECTORS, m)
    sync_ms = float(np.mean(a * a))
    res_ms = float(np.mean(R * R))
    sync, bg = _corrected(np.array(sync_ms), np.array(res_ms), n)
    sec_sync_ms = np.mean(As * As, axis=1)
    sec_sync, sec_bg = _corrected(sec_sync_ms, np.mean(Rs * Rs, axis=(0, 2)), n)
    cycle_rms = np.sqrt(np.mean(X * X, axis=1))
    sync_gain = _gain(Xs.transpose(1, 0, 2), As).T  # (16, N) -> (N, 16)
    return SynchronousAverage(
        average=a, residual=R, n_cycles=n,
        total_rms=float(np.sqrt(np.mean(X * X))),
        sync_rms_raw=float(np.sqrt(sync_ms)), residual_rms_raw=float(np.sqrt(res_ms)),
        sync_rms=float(sync), background_rms=float(bg),
        sector_sync_rms=sec_sync, sector_background_rms=sec_bg, sector_sync_ms_raw=sec_sync_ms,
        cycle_sector_rms=np.sqrt(np.mean(Xs * Xs, axis=2)), cycle_rms=cycle_rms,
        sync_gain=sync_gain, cycle_gain=_gain(X, a),
        trend_per_cycle=_trend(cycle_rms),
    )


@dataclass(frozen=True)
class SyncLevels:
    """Synchronous levels of one channel with their standard errors, for statistics.

    Attributes
    ----------
    overall : float
        Bias-corrected synchronous RMS over the cycle [mm/s].
    overall_se : float
        Its standard error from the cycle-to-cycle scatter [mm/s] (0 for fewer than 3
        cycles or a scatter-free record, e.g. a simulated baseline).
    sectors : ndarray, shape (16,)
        Bias-corrected synchronous RMS per 45-degree sector [mm/s].
    sectors_se : ndarray, shape (16,)
        Their standard errors [mm/s].
    n_cycles : int
        Cycles behind the estimate (degrees of freedom of the scatter: ``n_cycles - 1``).
    """

    overall: float
    overall_se: float
    sectors: np.ndarray
    sectors_se: np.ndarray
    n_cycles: int


def _jackknife_levels(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leave-one-cycle-out corrected sync levels: (overall (N,), sectors (N, 16))."""
    n, s = X.shape
    m = s // N_SECTORS
    total = X.sum(axis=0)
    A = (total[None, :] - X) / (n - 1.0)  # average without cycle k, (N, S)
    sq = X * X
    tot_sec = (sq.reshape(n, N_SECTORS, m).sum(axis=(0, 2))[None, :]
               - sq.reshape(n, N_SECTORS, m).sum(axis=2)) / ((n - 1.0) * m)  # (N, 16)
    sync_sec = np.mean((A * A).reshape(n, N_SECTORS, m), axis=2)
    sec, _ = _corrected(sync_sec, np.maximum(tot_sec - sync_sec, 0.0), n - 1)
    tot_all = tot_sec.mean(axis=1)
    sync_all = sync_sec.mean(axis=1)
    overall, _ = _corrected(sync_all, np.maximum(tot_all - sync_all, 0.0), n - 1)
    return overall, sec


def _jackknife_se(values: np.ndarray) -> np.ndarray:
    """Jackknife standard error from leave-one-out values along axis 0."""
    n = values.shape[0]
    dev = values - values.mean(axis=0)
    return np.sqrt((n - 1.0) / n * np.sum(dev * dev, axis=0))


def sync_levels(avg: SynchronousAverage) -> SyncLevels:
    """Synchronous levels and their standard errors from a :class:`SynchronousAverage`.

    The levels are the bias-corrected synchronous RMS of the whole cycle and of each
    sector. Their standard errors are jackknife estimates over cycles (Efron and Stein
    1981): the levels are recomputed ``N`` times, each time leaving one cycle out (with the
    correction for ``N - 1`` cycles), and ``se^2 = (N - 1) / N sum_k (L_(k) - mean L)^2``.
    This holds amplitude modulation from cycle to cycle and the noise left in the average,
    and stays meaningful where a sector's synchronous part is near zero (where a delta
    method through the template gain ``sync_gain`` would give zero). Computed in
    ``O(N S)`` from running sums. With ``N < 3`` the errors are 0 (no scatter can be
    judged from fewer cycles; a simulated baseline has none).

    Parameters
    ----------
    avg : SynchronousAverage
        Output of :func:`synchronous_average`.

    Returns
    -------
    SyncLevels
        Levels [mm/s] and standard errors [mm/s].
    """
    n = avg.n_cycles
    if n < 3:
        return SyncLevels(avg.sync_rms, 0.0, avg.sector_sync_rms.copy(),
                          np.zeros(N_SECTORS), n)
    X = avg.residual + avg.average[None, :]
    overall, sec = _jackknife_levels(X)
    return SyncLevels(avg.sync_rms, float(_jackknife_se(overall)), avg.sector_sync_rms.copy(),
                      _jackknife_se(sec), n)
