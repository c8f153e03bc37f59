"""The features a calibration fits: what the diagnosis compares, as log levels.

Per channel (component) of one record at one operating point, from the synchronous
part of the ISO-band velocity on the record's crank-angle grid
(:mod:`enginehealth.inference.diagnosis.synchronous`):

* ``overall``: the synchronous RMS over the 720-degree cycle;
* ``sector0`` .. ``sector15``: the synchronous RMS of each 45-degree sector;
* ``orders<a>-<b>``: the synchronous RMS of the engine orders in ``(a, b]`` (order 1 =
  once per revolution), :data:`ORDER_BANDS`.

Each feature is ``log(L + e)`` with ``L`` the level [mm/s] and ``e`` a floor, the fraction
:data:`OVERALL_FLOOR` / :data:`SECTOR_FLOOR` of the same channel's overall level (the
floors of :mod:`enginehealth.inference.diagnosis.statistics`), so that a quiet sector does not
weigh as a loud one. A measured record's levels are bias-corrected for the noise left in
the average and carry jackknife standard errors over cycles (its cycle-to-cycle
scatter); the model's come from one steady cycle and carry the derivative of every
feature along the sensitivity directions (:mod:`enginehealth.model.sensitivity`), by the
chain rule through the same linear band and resampling the model baseline takes
(:func:`~enginehealth.measurement.processing.resample_periodic` with the measurement
band, then the ISO 2954 band of :func:`~enginehealth.signals.metrics.band_limit`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from enginehealth.inference.diagnosis.statistics import (
    OVERALL_FLOOR_FRACTION,
    SECTOR_FLOOR_FRACTION,
)
from enginehealth.inference.diagnosis.synchronous import (
    N_SECTORS,
    as_cycles,
    sync_levels,
    synchronous_average,
)
from enginehealth.measurement.processing import taper_gain
from enginehealth.signals.band import iso_band_gain

#: Engine-order bands (lower, upper] of the order features: low orders (gas and inertia
#: forces), the valve events, the gear and valve-train resonances, the upper ISO band.
ORDER_BANDS: tuple[tuple[float, float], ...] = ((0.25, 2.0), (2.0, 6.0), (6.0, 18.0),
                                               (18.0, 200.0))
OVERALL_FLOOR = OVERALL_FLOOR_FRACTION
SECTOR_FLOOR = SECTOR_FLOOR_FRACTION
#: Fewest cycles a measured record needs for its scatter to be estimated.
MIN_CYCLES = 5

__all__ = [
    "MIN_CYCLES",
    "ORDER_BANDS",
    "Features",
    "feature_kinds",
    "model_features",
    "record_features",
]


def feature_kinds() -> tuple[str, ...]:
    """The feature names of one channel, in order."""
    return (("overall",) + tuple(f"sector{j}" for j in range(N_SECTORS))
            + tuple(f"orders{a:g}-{b:g}" for a, b in ORDER_BANDS))


@dataclass(frozen=True)
class Features:
    """Log-level features of the channels of one record (or model cycle).

    Attributes
    ----------
    components : tuple[str, ...]
        Channels, in order; each has :func:`feature_kinds` features.
    values : ndarray, shape (n,)
        ``log(L + e)`` [-], ``L`` in mm/s.
    se : ndarray, shape (n,)
        Standard errors of ``values`` from the cycle-to-cycle scatter (0 for a model).
    levels : ndarray, shape (n,)
        ``L`` [mm/s].
    jacobian : ndarray, shape (n, d) or None
        ``d values / d direction`` (model features with sensitivities).
    """

    components: tuple[str, ...]
    values: np.ndarray
    se: np.ndarray
    levels: np.ndarray
    jacobian: np.ndarray | None = None

    @property
    def names(self) -> list[str]:
        """``component:kind`` for each value."""
        return [f"{c}:{k}" for c in self.components for k in feature_kinds()]


def _harmonic_bands(n_harmonics: int) -> list[np.ndarray]:
    """Indices of the cycle harmonics in each order band (harmonic h = order h / 2)."""
    h = np.arange(n_harmonics)
    return [np.flatnonzero((h / 2.0 > a) & (h / 2.0 <= b)) for a, b in ORDER_BANDS]


def _one_sided(s: int) -> np.ndarray:
    """Weights of the ``s // 2 + 1`` rfft bins of ``s`` real samples by which the mean
    square is ``sum w |F|^2`` (``F = rfft / s``): 1 for DC and Nyquist, 2 between."""
    w = np.full(s // 2 + 1, 2.0)
    w[0] = 1.0
    if s % 2 == 0:
        w[-1] = 1.0
    return w


def _floored(levels: np.ndarray, overall: float) -> np.ndarray:
    floor = np.full(levels.shape, SECTOR_FLOOR * overall)
    floor[0] = OVERALL_FLOOR * overall
    return levels + floor


def record_features(band: Mapping[str, np.ndarray], samples_per_cycle: int,
                    what: str = "record") -> Features:
    """Features of a measured record from its ISO-band velocities on the crank grid.

    The levels are those of the synchronous average less the noise it still holds,
    read from the record's own spectrum between the cycle harmonics
    (:func:`~enginehealth.inference.diagnosis.evidence.harmonic_noise_variance`: integrated sensor
    noise peaks at the ISO band's 10-Hz edge, near the first cycle harmonics, and a
    background tone leaves ``1 / N`` of itself in the average, neither of which the
    white-noise correction of :mod:`~enginehealth.inference.diagnosis.synchronous` removes; a
    21-cycle record with 5 % sensor noise read its quiet sectors 1.4x too high, with
    background tones 2x). Their standard errors ``se`` combine the jackknife over cycles
    with that noise (its mean square, ``sqrt(se_jk^2 + noise)``), so a sector the noise
    dominates weighs little in a fit.

    Parameters
    ----------
    band : mapping of str to ndarray
        Component -> ISO-band velocity [mm/s] (``metrics.band_limited`` of a record
        starting at firing TDC).
    samples_per_cycle : int
        Grid samples per 720-degree cycle (a multiple of 16).
    what : str
        The record, for messages.
    """
    from enginehealth.inference.diagnosis.evidence import harmonic_noise_variance

    values, se, levels = [], [], []
    for c, x in band.items():
        avg = synchronous_average(x, samples_per_cycle, f"{what}: {c}")
        lv = sync_levels(avg)
        X = as_cycles(x, samples_per_cycle, f"{what}: {c}")
        s = samples_per_cycle
        noise_h = np.zeros(s // 2 + 1)
        if avg.n_cycles >= 3:
            noise_h[1:] = harmonic_noise_variance(avg)
        w = _one_sided(s)
        noise_ms = float(np.sum(w * noise_h)) / s ** 2  # stationary: the same in every sector
        band_noise = np.array([np.sum((w * noise_h)[i]) / s ** 2
                               for i in _harmonic_bands(noise_h.size)])
        raw_ms = np.concatenate([[avg.sync_rms_raw ** 2], avg.sector_sync_ms_raw])
        bands_raw, bands_se = _order_levels(X, corrected=False)
        L = np.sqrt(np.maximum(np.concatenate([raw_ms - noise_ms, bands_raw ** 2 - band_noise]),
                               0.0))
        noise = np.concatenate([np.full(1 + N_SECTORS, noise_ms), band_noise])
        L_se = np.sqrt(np.concatenate([[lv.overall_se], lv.sectors_se, bands_se]) ** 2 + noise)
        Le = _floored(L, L[0])
        levels.append(L)
        values.append(np.log(Le))
        se.append(L_se / Le)
    return Features(tuple(band), np.concatenate(values), np.concatenate(se),
                    np.concatenate(levels))


def _order_levels(X: np.ndarray, corrected: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Synchronous RMS per order band of cycles ``X`` (N, S), white-noise bias-corrected
    (``corrected``) or raw, and their jackknife standard errors (as
    :func:`~enginehealth.inference.diagnosis.synchronous.sync_levels` does for sectors)."""
    n, s = X.shape
    F = np.fft.rfft(X, axis=1) / s
    weight = _one_sided(s)
    P = np.abs(F) ** 2 * weight
    idx = _harmonic_bands(F.shape[1])

    def levels(A: np.ndarray, total: np.ndarray, m: int) -> np.ndarray:
        # A: average spectrum, total: mean of |F_k|^2 w over the m cycles, per bin
        sync_raw = np.abs(A) ** 2 * weight
        res = np.maximum(total - sync_raw, 0.0)
        corr = sync_raw - res / (m - 1.0) if corrected and m > 1 else sync_raw
        return np.sqrt(np.maximum(np.stack([corr[..., i].sum(axis=-1) for i in idx], -1), 0.0))

    full = levels(F.mean(axis=0), P.mean(axis=0), n)
    if n < 3:
        return full, np.zeros(len(idx))
    A_loo = (F.sum(axis=0)[None, :] - F) / (n - 1.0)
    T_loo = (P.sum(axis=0)[None, :] - P) / (n - 1.0)
    loo = levels(A_loo, T_loo, n - 1)
    dev = loo - loo.mean(axis=0)
    return full, np.sqrt((n - 1.0) / n * np.sum(dev * dev, axis=0))


def _band_operator(n_in: int, n_out: int, fs_in: float, rpm: float) -> np.ndarray:
    """Complex gains of the harmonics a cycle of ``n_in`` samples keeps on a grid of
    ``n_out``: the truncation of ``resample_periodic``, its measurement band and the
    ISO 2954 band (``band_limit``) together."""
    keep = min(n_in, n_out) // 2 + (min(n_in, n_out) % 2)
    f = np.arange(n_out // 2 + 1) * (fs_in / n_in)
    g = taper_gain(f, rpm) * iso_band_gain(f, rpm)
    g[keep:] = 0.0
    return g


def model_features(velocity: Mapping[str, np.ndarray],
                   sensitivity: Mapping[str, np.ndarray] | None, samples_per_cycle: int,
                   rpm: float, components: Sequence[str]) -> Features:
    """Features of one steady model cycle on a record's grid, with their derivatives.

    Parameters
    ----------
    velocity : mapping of str to ndarray
        Component -> velocity over one cycle from firing TDC, ``n`` samples [mm/s].
    sensitivity : mapping of str to ndarray, optional
        Component -> ``(n, d)`` derivatives along ``d`` directions.
    samples_per_cycle : int
        The record's grid (the features are those of the model on it).
    rpm : float
        Crank speed [rev/min] (the band's edges).
    components : sequence of str
        The channels, in the record's order.
    """
    s_out = int(samples_per_cycle)
    values, levels, jac = [], [], []
    for c in components:
        y = np.asarray(velocity[c], dtype=float)
        n = y.size
        fs_in = n * rpm / 120.0
        gain = _band_operator(n, s_out, fs_in, rpm)
        Y = np.fft.rfft(y)[:gain.size] * gain
        if Y.size < gain.size:
            Y = np.pad(Y, (0, gain.size - Y.size))
        z = np.fft.irfft(Y, n=s_out) * (s_out / n)
        m = s_out // N_SECTORS
        zs = z.reshape(N_SECTORS, m)
        Z = np.fft.rfft(z) / s_out
        weight = _one_sided(s_out)
        idx = _harmonic_bands(Z.size)
        overall = float(np.sqrt(np.mean(z * z)))
        sectors = np.sqrt(np.mean(zs * zs, axis=1))
        bands = np.array([np.sqrt(np.sum(np.abs(Z[i]) ** 2 * weight[i])) for i in idx])
        L = np.concatenate([[overall], sectors, bands])
        Le = _floored(L, overall)
        levels.append(L)
        values.append(np.log(Le))
        if sensitivity is not None:
            dy = np.asarray(sensitivity[c], dtype=float)
            dY = np.fft.rfft(dy, axis=0)[:gain.size] * gain[:, None]
            if dY.shape[0] < gain.size:
                dY = np.pad(dY, ((0, gain.size - dY.shape[0]), (0, 0)))
            dz = np.fft.irfft(dY, n=s_out, axis=0) * (s_out / n)
            dZ = np.fft.rfft(dz, axis=0) / s_out
            d_overall = (z @ dz) / s_out / max(overall, 1e-300)
            d_sectors = (np.einsum("jm,jmd->jd", zs, dz.reshape(N_SECTORS, m, -1)) / m
                         / np.maximum(sectors, 1e-300)[:, None])
            d_bands = np.stack([
                np.real(np.conj(Z[i]) * weight[i] @ dZ[i]) / max(b, 1e-300)
                for i, b in zip(idx, bands, strict=True)])
            dL = np.vstack([d_overall[None, :], d_sectors, d_bands])
            floor_d = np.full(L.shape, SECTOR_FLOOR)
            floor_d[0] = OVERALL_FLOOR
            jac.append((dL + floor_d[:, None] * d_overall[None, :]) / Le[:, None])
    return Features(tuple(components), np.concatenate(values), np.zeros(sum(map(len, values))),
                    np.concatenate(levels), np.vstack(jac) if jac else None)
