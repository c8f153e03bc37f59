"""Life models: two-parameter Weibull per component, defaults and fits to a history.

A component's time to failure ``T`` [running hours since its last renewal] is modelled as
a two-parameter Weibull, ``F(t) = 1 - exp(-(t / eta)^beta)``, shape ``beta`` (> 1 for
wear-out), scale ``eta`` (the age by which 63.2 % have failed). The likelihood of the risk
matrix reads the conditional probability of failure within a horizon ``h`` given survival
to the age ``t``::

    P(t < T <= t + h | T > t) = 1 - exp((t / eta)^beta - ((t + h) / eta)^beta)

(:func:`conditional_failure_probability`; evaluated from ``scipy.stats.weibull_min``'s
log-survival function so that it stays exact far into the tail).

Defaults
--------
No published Weibull parameters exist for the TF85's piston, crank train, camshaft,
timing gear or valve train, so :data:`DEFAULT_LIFE` holds *estimates*, each with its
reasoning; the published marine-diesel values behind them are the FBM Model 38 marine
diesel's scavenging-blower roller bearing, shape 6.17 and scale 9,435 h (Nnaji et al.,
J. Newviews Eng. Technol. 2(2), 2020), the two-parameter Weibull analysis of a Mitsubishi
S&U marine diesel crankshaft (Nwaoha et al., 2022: an increasing failure rate, i.e. shape
> 1) and the general finding that wear-out parts have shape > 1 (domain notes, section 7).
A user's maintenance history replaces them (:func:`fit_weibull`).

Uncertainty
-----------
Every model carries the standard deviations of ``ln beta`` and ``ln eta`` and their
correlation: for a fit, from the observed Fisher information of the censored
log-likelihood (the usual large-sample, log-parameter Wald intervals, Meeker & Escobar,
*Statistical Methods for Reliability Data*, 1998, section 8.3); for a default, a stated
*estimate* (:data:`DEFAULT_LOG_SD`). :meth:`WeibullLife.sample` draws parameters from that
log-normal for the Monte Carlo of the risk.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from enginehealth import COMPONENTS
from enginehealth.errors import InputError

#: Fewest observed failures a fit needs; with fewer the default is kept. Two failures
#: already give a finite MLE, but the shape's 90 % interval then spans more than a factor
#: of 10 (the log-sd of the shape is about 0.78 / sqrt(r) for r failures): *estimate*.
MIN_FAILURES = 3
#: Standard deviations of ln(shape) and ln(scale) of a default (estimate) model: a
#: factor of about 1.5 on the shape and 1.8 on the scale at 90 % (*estimate*: what a
#: judgement from analogous engines, not data, can claim).
DEFAULT_LOG_SD: tuple[float, float] = (0.25, 0.35)
#: Two-sided level of the intervals reported for the parameters.
INTERVAL_LEVEL = 0.90


@dataclass(frozen=True)
class WeibullLife:
    """A two-parameter Weibull life model of one component, with its uncertainty.

    Attributes
    ----------
    shape : float
        Weibull shape ``beta`` [-], > 0.
    scale_h : float
        Weibull scale ``eta`` [running hours], > 0.
    source : str
        Where the values come from (``estimate: ...``, ``fitted to ...``, ``user config``).
    log_sd : tuple of float
        Standard deviations of ``ln shape`` and ``ln scale``.
    correlation : float
        Correlation of ``ln shape`` and ``ln scale`` (in [-1, 1]).
    n_failures, n_censored : int
        Observed failures and right-censored lives behind a fit (0 for a default).
    """

    shape: float
    scale_h: float
    source: str
    log_sd: tuple[float, float] = DEFAULT_LOG_SD
    correlation: float = 0.0
    n_failures: int = 0
    n_censored: int = 0

    def __post_init__(self) -> None:
        for name, v in (("shape", self.shape), ("scale_h", self.scale_h)):
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"WeibullLife: {name} must be a finite number > 0, got {v!r}")
        if not all(math.isfinite(s) and s >= 0 for s in self.log_sd):
            raise InputError(f"WeibullLife: log_sd must be finite and >= 0, got {self.log_sd!r}")
        if not -1.0 <= self.correlation <= 1.0:
            raise InputError(f"WeibullLife: correlation must be in [-1, 1], got "
                             f"{self.correlation!r}")

    @property
    def fitted(self) -> bool:
        """Whether the model was fitted to a history."""
        return self.n_failures > 0

    def conditional_failure(self, age_h: Any, horizon_h: Any) -> np.ndarray:
        """:func:`conditional_failure_probability` with this model's parameters."""
        return conditional_failure_probability(self.shape, self.scale_h, age_h, horizon_h)

    def interval(self, level: float = INTERVAL_LEVEL) -> tuple[tuple[float, float],
                                                              tuple[float, float]]:
        """Two-sided intervals of (shape, scale_h) at ``level``, log-normal (Wald in the
        log parameters)."""
        from scipy.stats import norm

        z = float(norm.ppf(0.5 + level / 2.0))
        sb, se = self.log_sd
        return ((self.shape * math.exp(-z * sb), self.shape * math.exp(z * sb)),
                (self.scale_h * math.exp(-z * se), self.scale_h * math.exp(z * se)))

    def sample(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` (shape, scale_h) pairs from the log-normal of the parameters.

        Parameters
        ----------
        rng : numpy.random.Generator
            Seeded generator (the caller records the seed).
        n : int
            Number of samples.
        """
        sb, se = self.log_sd
        z1, z2 = rng.standard_normal((2, n))
        r = self.correlation
        ln_b = math.log(self.shape) + sb * z1
        ln_e = math.log(self.scale_h) + se * (r * z1 + math.sqrt(max(0.0, 1.0 - r * r)) * z2)
        return np.exp(ln_b), np.exp(ln_e)

    def describe(self) -> str:
        """One line: the parameters, their intervals and the source."""
        (b_lo, b_hi), (e_lo, e_hi) = self.interval()
        pct = round(100 * INTERVAL_LEVEL)
        return (f"Weibull shape {self.shape:.2f} ({b_lo:.2f}-{b_hi:.2f}), scale "
                f"{self.scale_h:,.0f} h ({e_lo:,.0f}-{e_hi:,.0f}), {pct} % intervals; "
                f"{self.source}")


def conditional_failure_probability(shape: Any, scale_h: Any, age_h: Any,
                                    horizon_h: Any) -> np.ndarray:
    """Probability of failure within ``horizon_h`` given survival to ``age_h``.

    ``1 - S(t + h) / S(t)`` with ``S`` the Weibull survival function, computed as
    ``-expm1(logsf(t + h) - logsf(t))`` (``scipy.stats.weibull_min``, ``loc = 0``).

    Parameters
    ----------
    shape : array_like
        Weibull shape [-], > 0.
    scale_h : array_like
        Weibull scale [running hours], > 0.
    age_h : array_like
        Running hours since the component's last renewal, >= 0.
    horizon_h : array_like
        Horizon [running hours], > 0.

    Returns
    -------
    ndarray
        Probability in [0, 1], the broadcast shape.

    Raises
    ------
    InputError
        For non-finite values or values outside the ranges above.
    """
    from scipy.stats import weibull_min

    arrays = []
    for name, v, lo_ok in (("shape", shape, lambda a: a > 0), ("scale_h", scale_h,
                                                                 lambda a: a > 0),
                           ("age_h", age_h, lambda a: a >= 0),
                           ("horizon_h", horizon_h, lambda a: a > 0)):
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"conditional_failure_probability: {name} must be numeric, "
                             f"got {v!r}") from None
        if not (np.isfinite(a).all() and lo_ok(a).all()):
            bound = ">= 0" if name == "age_h" else "> 0"
            raise InputError(f"conditional_failure_probability: {name} must be finite and "
                             f"{bound}, got {v!r}")
        arrays.append(a)
    b, e, t, h = np.broadcast_arrays(*arrays)
    p = -np.expm1(weibull_min.logsf(t + h, b, scale=e) - weibull_min.logsf(t, b, scale=e))
    return np.clip(p, 0.0, 1.0)


def _log_likelihood(theta: np.ndarray, failures: np.ndarray, censored: np.ndarray) -> float:
    """Censored Weibull log-likelihood at ``theta = (ln shape, ln scale)``."""
    from scipy.stats import weibull_min

    b, e = math.exp(theta[0]), math.exp(theta[1])
    return float(np.sum(weibull_min.logpdf(failures, b, scale=e))
                 + np.sum(weibull_min.logsf(censored, b, scale=e)))


def _observed_information(theta: np.ndarray, failures: np.ndarray,
                          censored: np.ndarray) -> np.ndarray:
    """Minus the Hessian of :func:`_log_likelihood` by central differences (step 1e-4 in
    the log parameters, where the log-likelihood is smooth and of order one per datum)."""
    step = 1e-4
    hess = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            di, dj = np.eye(2)[i] * step, np.eye(2)[j] * step
            hess[i, j] = (_log_likelihood(theta + di + dj, failures, censored)
                          - _log_likelihood(theta + di - dj, failures, censored)
                          - _log_likelihood(theta - di + dj, failures, censored)
                          + _log_likelihood(theta - di - dj, failures, censored)) / (4 * step ** 2)
    return -hess


def fit_weibull(failures_h: Sequence[float], censored_h: Sequence[float],
                default: WeibullLife, where: str = "history") -> tuple[WeibullLife, str]:
    """Fit a two-parameter Weibull to right-censored lives, or keep the default.

    The maximum-likelihood fit is ``scipy.stats.weibull_min.fit`` on a
    ``scipy.stats.CensoredData`` with ``floc=0``; the parameter uncertainty comes from the
    observed Fisher information at the optimum (module docstring).

    Parameters
    ----------
    failures_h : sequence of float
        Observed lives that ended in failure [running hours], > 0.
    censored_h : sequence of float
        Lives still running or ended by a preventive renewal [running hours], >= 0
        (right-censored: the component survived at least this long).
    default : WeibullLife
        The model kept when the data cannot support a fit.
    where : str
        What the data is (for the source text), e.g. the history file and component.

    Returns
    -------
    model : WeibullLife
        The fit, or ``default``.
    note : str
        Why the default was kept, or how the fit was made.
    """
    from scipy import stats

    f = np.asarray([float(x) for x in failures_h], dtype=float)
    c = np.asarray([float(x) for x in censored_h if float(x) > 0], dtype=float)
    if f.size and not (np.isfinite(f).all() and (f > 0).all()):
        raise InputError(f"fit_weibull: {where}: failure lives must be finite and > 0")
    if c.size and not np.isfinite(c).all():
        raise InputError(f"fit_weibull: {where}: censored lives must be finite")
    if f.size < MIN_FAILURES:
        return default, (f"{where}: {f.size} failure(s) and {c.size} censored li"
                         f"{'fe' if c.size == 1 else 'ves'}: fewer than {MIN_FAILURES} "
                         f"failures cannot determine a Weibull shape, so the default is kept")
    if np.unique(f).size < 2 and c.size == 0:
        return default, (f"{where}: all {f.size} failures at the same age and nothing "
                         "censored: no spread to fit a shape to, so the default is kept")
    data = stats.CensoredData(uncensored=f, right=c)
    with np.errstate(all="ignore"):
        shape, _, scale = stats.weibull_min.fit(data, floc=0)
    shape, scale = float(shape), float(scale)
    if not (math.isfinite(shape) and math.isfinite(scale) and shape > 0 and scale > 0):
        return default, f"{where}: the fit did not converge, so the default is kept"
    info = _observed_information(np.array([math.log(shape), math.log(scale)]), f, c)
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        cov = np.full((2, 2), np.nan)
    if not (np.isfinite(cov).all() and cov[0, 0] > 0 and cov[1, 1] > 0):
        return default, (f"{where}: the fit's information matrix is singular (the data do "
                         "not determine both parameters), so the default is kept")
    sd = (math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1]))
    corr = float(np.clip(cov[0, 1] / (sd[0] * sd[1]), -1.0, 1.0))
    model = WeibullLife(shape, scale,
                        f"fitted to {where} ({f.size} failures, {c.size} censored; "
                        "scipy.stats.weibull_min.fit on CensoredData, floc=0)",
                        log_sd=sd, correlation=corr, n_failures=int(f.size),
                        n_censored=int(c.size))
    return model, f"{where}: fitted ({f.size} failures, {c.size} censored)"


#: Default life models (*estimates*), one per component of ``enginehealth.COMPONENTS``.
DEFAULT_LIFE: dict[str, WeibullLife] = {
    "piston": WeibullLife(
        2.5, 12_000.0,
        "estimate: piston, rings and liner wear out (shape > 1, domain notes 7); shape "
        "2.5 a mid wear-out value; scale set so that about 10 % have failed by 5,000 h, "
        "the order of a small high-speed diesel's top-overhaul interval"),
    "crankshaft": WeibullLife(
        3.0, 20_000.0,
        "estimate: crank throw and main bearings fail by fatigue and bearing wear; "
        "anchored on the FBM Model 38 marine diesel blower roller bearing (shape 6.17, "
        "scale 9,435 h, Nnaji et al. 2020), with a plain oil-film main bearing taken as "
        "longer-lived and less steeply wearing (shape 3, scale 20,000 h)"),
    "camshaft": WeibullLife(
        2.5, 25_000.0,
        "estimate: cam lobes and followers wear slowly and are renewed at major "
        "overhauls; shape 2.5 (wear), scale about twice the piston's"),
    "timing_gear": WeibullLife(
        3.0, 30_000.0,
        "estimate: timing gears wear slowly while backlash stays within the service "
        "limit (0.14-0.3 mm, Yanmar manuals); shape 3 (wear and tooth fatigue), scale "
        "above the crank train's"),
    "valve_train": WeibullLife(
        2.0, 8_000.0,
        "estimate: valve seats, guides and rocker gear wear fastest (clearance checked "
        "every 300 h on small Yanmar marine engines); shape 2, scale 8,000 h"),
}
assert tuple(DEFAULT_LIFE) == COMPONENTS  # one entry per component, in report order


__all__ = [
    "DEFAULT_LIFE",
    "DEFAULT_LOG_SD",
    "INTERVAL_LEVEL",
    "MIN_FAILURES",
    "WeibullLife",
    "conditional_failure_probability",
    "fit_weibull",
]
