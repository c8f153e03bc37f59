"""Maximum-a-posteriori calibration of the model to a healthy engine's records.

The problem (Friswell & Mottershead 1995, regularised by priors as in Beck &
Katafygiotis 1998): find the parameters ``theta`` that minimise

    sum_i ((f_i - g_c(i) - m_i(theta)) / sigma_i)^2  +  sum_j z_j^2

* ``f_i``: the records' features (:mod:`enginehealth.calibration.features`: log levels
  of the synchronous part overall, per sector and per order band, per channel and
  record), ``sigma_i^2 = se_i^2 + d_i^2``: their cycle-to-cycle scatter and the model
  discrepancy ``d_i`` the fit allows (:class:`CalibrationSettings`);
* ``m_i(theta)``: the model's features at the record's speed and load from one steady
  cycle, with their derivatives from CVODES sensitivities
  (:mod:`enginehealth.model.sensitivity`);
* ``g_c``: the log gain of channel ``c``, the sum of its transmission path's gain (a model
  parameter, ``<component>_path_gain``) and its sensor's (the measuring chain: sensor
  calibration and mount), each with a prior; a level is linear in both, so they enter
  the features as ``+ log gain`` exactly and cost no simulation;
* ``z_j``: each parameter in prior-standard units (``log(v / v0) / sd`` for a log-normal
  prior, ``(v - v0) / sd`` for a normal one), so the prior is the sum of squares.

Which parameters are fitted (:func:`select_parameters`): those the records identify.
At the prior, the sensitivities of every feature to every parameter with a prior are
computed once (:data:`~enginehealth.model.sensitivity.DIRECTIONS` at a time), scaled by
the prior spread and the feature's sigma, the channel-gain directions projected out (a
parameter that only raises a channel's level is a gain), and a QR factorisation with
column pivoting orders the parameters by the information each adds to those before it;
those adding at least :attr:`CalibrationSettings.min_information` (one sigma of feature
change per prior sd, beyond the parameters before it) are fitted, at most
:attr:`CalibrationSettings.max_parameters`. The rest stay at their prior values: the
records do not tell them apart from what is fitted.

The solver is ``scipy.optimize.least_squares`` (trust-region reflective, the bounds in
prior units and inside each parameter's allowed range) with the analytic Jacobian. The
uncertainty is the Laplace approximation at the optimum: ``C = (J^T J)^-1`` in prior
units, so ``sqrt(C_jj)`` is the ratio of posterior to prior spread (below
:data:`IDENTIFIED_RATIO`: identified by the records), the 95 % interval ``z_j +- 1.96
sqrt(C_jj)`` mapped back to the parameter's unit, and the correlations from ``C``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.optimize

from enginehealth import COMPONENTS
from enginehealth.calibration.features import Features, feature_kinds, model_features
from enginehealth.errors import InputError, SolverError
from enginehealth.inference.diagnosis.synchronous import N_SECTORS
from enginehealth.model.parameters import ParameterSet, Prior
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import Scenario
from enginehealth.model.sensitivity import DIRECTIONS, cycle_sensitivities
from enginehealth.model.settings import SimulationSettings

#: Posterior over prior spread below which a parameter counts as identified.
IDENTIFIED_RATIO = 0.5
#: Correlations of the posterior reported (absolute value at least this).
CORRELATION_REPORTED = 0.7
#: z of the 95 % intervals.
Z95 = 1.959963984540054

__all__ = [
    "CORRELATION_REPORTED",
    "IDENTIFIED_RATIO",
    "CalibrationResult",
    "CalibrationSettings",
    "ChannelGain",
    "FittedParameter",
    "OperatingPoint",
    "calibrate_model",
    "near_spread",
    "predict",
    "select_parameters",
]


@dataclass(frozen=True)
class CalibrationSettings:
    """How a calibration weighs the records and what it may fit.

    Attributes
    ----------
    discrepancy_overall, discrepancy_sector, discrepancy_orders : float
        Model discrepancy ``d_i`` [log units] of the overall, sector and order-band
        features: what the model may miss on a real engine even with the right
        parameters (its form, the parameters not fitted). *Estimates*: 0.10 (10 %) on
        the overall level, 0.20 on sectors and order bands (the diagnosis's own margins
        against the model are 0.22 and 0.41, ``statistics.MODEL_MARGINS``).
    sensor_gain_sd : float
        Prior spread of each sensor's gain [log units]: 0.05, a calibration certificate's
        +-5 % (domain.md section 8; a magnet or adhesive mount: give more).
    max_parameters : int
        Most model parameters fitted (each costs a sensitivity direction per record and
        iteration).
    min_information : float
        Least information a parameter must add to be fitted (module docstring).
    max_iterations : int
        Most least-squares evaluations.
    simulation : SimulationSettings
        Grid and tolerances of the model runs (``warmup_cycles`` plain cycles precede
        the sensitivity cycles).
    """

    discrepancy_overall: float = 0.10
    discrepancy_sector: float = 0.20
    discrepancy_orders: float = 0.20
    sensor_gain_sd: float = 0.05
    max_parameters: int = DIRECTIONS
    min_information: float = 1.0
    max_iterations: int = 15
    simulation: SimulationSettings = field(
        default_factory=lambda: SimulationSettings(warmup_cycles=3))

    def __post_init__(self) -> None:
        for name in ("discrepancy_overall", "discrepancy_sector", "discrepancy_orders",
                     "sensor_gain_sd", "min_information"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0.0):
                raise InputError(f"calibration setting {name} = {v!r} must be a number > 0")
        for name, lo in (("max_parameters", 0), ("max_iterations", 1)):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= lo):
                raise InputError(f"calibration setting {name} = {v!r} must be an integer "
                                 f">= {lo}")

    def discrepancy(self, components: Sequence[str]) -> np.ndarray:
        """``d_i`` of every feature of ``components``, in feature order."""
        one = np.array([self.discrepancy_overall if k == "overall"
                        else self.discrepancy_sector if k.startswith("sector")
                        else self.discrepancy_orders for k in feature_kinds()])
        return np.tile(one, len(components))


@dataclass(frozen=True)
class OperatingPoint:
    """One healthy record to calibrate on: where it was taken and what it shows.

    Attributes
    ----------
    name : str
        The record (its file stem), for reports.
    source : str
        Its path.
    rpm, load : float
        Crank speed [rev/min] and load [fraction of full load] of the record.
    samples_per_cycle : int
        The record's analysis grid (the model's features are taken on it).
    features : Features
        The measured features with their standard errors.
    """

    name: str
    source: str
    rpm: float
    load: float
    samples_per_cycle: int
    features: Features

    @property
    def components(self) -> tuple[str, ...]:
        """The channels judged (passed their sensor checks)."""
        return self.features.components

    def scenario(self) -> Scenario:
        """The healthy engine at this operating point."""
        return Scenario(name=f"calibration-{self.name}",
                        description=f"healthy engine at {self.rpm:g} rpm, load {self.load:g} "
                                    "(calibration)", rpm=self.rpm, load=self.load)


@dataclass(frozen=True)
class FittedParameter:
    """The calibration's result for one model parameter.

    ``fitted`` is False for a parameter the records do not identify apart from the
    fitted ones (:func:`select_parameters`): it keeps its prior value and spread.
    """

    group: str
    name: str
    prior: Prior
    prior_value: float
    estimate: float
    lo95: float
    hi95: float
    spread_ratio: float
    fitted: bool
    information: float

    @property
    def identified(self) -> bool:
        """Whether the records narrowed the prior to at most :data:`IDENTIFIED_RATIO`."""
        return self.fitted and self.spread_ratio <= IDENTIFIED_RATIO

    @property
    def moved_sd(self) -> float:
        """How far the estimate moved from the prior value [prior sd]."""
        if self.prior.kind == "lognormal":
            return math.log(self.estimate / self.prior_value) / self.prior.sd
        return (self.estimate - self.prior_value) / self.prior.sd


@dataclass(frozen=True)
class ChannelGain:
    """A channel's gains: its transmission path (model) and its sensor (measuring chain)."""

    component: str
    path_prior: float
    path_estimate: float
    path_lo95: float
    path_hi95: float
    path_ratio: float
    sensor_estimate: float
    sensor_lo95: float
    sensor_hi95: float
    sensor_ratio: float


@dataclass(frozen=True)
class CalibrationResult:
    """Everything a calibration found (:func:`calibrate_model`).

    Attributes
    ----------
    params : ParameterSet
        The calibrated parameters (fitted values and path gains; the rest as given).
    parameters : tuple[FittedParameter, ...]
        Every parameter with a prior (fitted ones first, by information).
    gains : tuple[ChannelGain, ...]
        Per judged channel.
    sensor_gains : dict[str, float]
        Component -> sensor gain [-], for ``[sensors]`` of the config.
    points : tuple[OperatingPoint, ...]
        The records.
    nominal, calibrated : tuple[Features, ...]
        The model's features at each record before and after (gains included).
    sigma : tuple[ndarray, ...]
        The sigma of each record's features.
    correlations : tuple[tuple[str, str, float], ...]
        Posterior correlations of at least :data:`CORRELATION_REPORTED`.
    evaluations : int
        Model evaluations of the least-squares solver.
    cost_before, cost_after : float
        Half the sum of squared data residuals at the prior and at the estimate.
    message : str
        The solver's.
    spread : dict[str, ndarray]
        Component -> the twin's level spread [log units], overall and per sector
        (:func:`twin_spread`; empty when the parameters were given).
    near_spread : tuple[tuple[float, dict[str, ndarray]], ...]
        Per record (its speed), component -> the twin's spread at that speed, from how
        well it fits the record (:func:`near_spread`).
    """

    params: ParameterSet
    parameters: tuple[FittedParameter, ...]
    gains: tuple[ChannelGain, ...]
    sensor_gains: Mapping[str, float]
    points: tuple[OperatingPoint, ...]
    nominal: tuple[Features, ...]
    calibrated: tuple[Features, ...]
    sigma: tuple[np.ndarray, ...]
    correlations: tuple[tuple[str, str, float], ...]
    evaluations: int
    cost_before: float
    cost_after: float
    message: str
    spread: Mapping[str, np.ndarray] = field(default_factory=dict)
    near_spread: tuple[tuple[float, Mapping[str, np.ndarray]], ...] = ()

    def fitted(self) -> list[FittedParameter]:
        """The fitted parameters."""
        return [p for p in self.parameters if p.fitted]


# --------------------------------------------------------------------------------------
# parameters in prior units
# --------------------------------------------------------------------------------------

def _group_of(params: ParameterSet, name: str) -> str:
    return next(g for g, t in params.groups.items() if name in t)


def _candidates(params: ParameterSet) -> list[str]:
    """Model parameters with a prior, path gains left out (they are channel gains)."""
    return [n for g, t in params.groups.items() if g != "sensors"
            for n, p in t.items() if p.prior.kind != "none"]


def _seed(params: ParameterSet, name: str) -> float:
    """Seed of a direction of one prior sd: ``d value / d z``."""
    p = params.param(name)
    return p.prior.sd * (p.value if p.prior.kind == "lognormal" else 1.0)


def _value(params: ParameterSet, name: str, z: float) -> float:
    p = params.param(name)
    v = p.value * math.exp(p.prior.sd * z) if p.prior.kind == "lognormal" \
        else p.value + p.prior.sd * z
    return float(min(max(v, p.lo), p.hi))


def _z_bounds(params: ParameterSet, name: str, limit: float = 4.0) -> tuple[float, float]:
    """Bounds in prior units: +-``limit`` sd, inside the parameter's allowed range."""
    p = params.param(name)
    if p.prior.kind == "lognormal":
        lo = math.log(p.lo / p.value) / p.prior.sd if p.lo > 0 else -limit
        hi = math.log(p.hi / p.value) / p.prior.sd
    else:
        lo, hi = (p.lo - p.value) / p.prior.sd, (p.hi - p.value) / p.prior.sd
    return max(lo, -limit), min(hi, limit)


def _apply(params: ParameterSet, names: Sequence[str], z: np.ndarray) -> ParameterSet:
    table: dict[str, dict[str, float]] = {}
    for name, zj in zip(names, z, strict=True):
        table.setdefault(_group_of(params, name), {})[name] = _value(params, name, float(zj))
    return params.with_overrides(table) if table else params


# --------------------------------------------------------------------------------------
# model evaluations
# --------------------------------------------------------------------------------------

def _model_at(point: OperatingPoint, params: ParameterSet, names: Sequence[str],
              settings: CalibrationSettings, runtime: Runtime, jacobian: bool) -> Features:
    dirs = {n: _seed(params, n) for n in names} if jacobian else ()
    cycle = cycle_sensitivities(point.scenario(), params, dirs, settings.simulation, runtime)
    return model_features(cycle.velocity_mm_s, cycle.sensitivity_mm_s if jacobian else None,
                          point.samples_per_cycle, point.rpm, point.components)


def predict(params: ParameterSet, point: OperatingPoint, runtime: Runtime,
            settings: CalibrationSettings | None = None,
            sensor_gains: Mapping[str, float] | None = None) -> Features:
    """The model's features at ``point`` with ``params`` (and the sensors' gains)."""
    settings = settings or CalibrationSettings()
    f = _model_at(point, params, (), settings, runtime, jacobian=False)
    return _with_gains(f, sensor_gains or {})


def _with_gains(f: Features, gains: Mapping[str, float]) -> Features:
    k = len(feature_kinds())
    shift = np.repeat([math.log(gains.get(c, 1.0)) for c in f.components], k)
    return Features(f.components, f.values + shift, f.se, f.levels * np.exp(shift),
                    f.jacobian)


def _sigma(point: OperatingPoint, settings: CalibrationSettings) -> np.ndarray:
    d = settings.discrepancy(point.components)
    return np.sqrt(point.features.se ** 2 + d ** 2)


# --------------------------------------------------------------------------------------
# which parameters the records identify
# --------------------------------------------------------------------------------------

def _gain_columns(points: Sequence[OperatingPoint], sigmas: Sequence[np.ndarray]
                  ) -> np.ndarray:
    """Columns of the channel-gain directions (one per component) over all records'
    features, each divided by the features' sigma."""
    k = len(feature_kinds())
    cols = []
    for c in COMPONENTS:
        parts = [np.repeat([1.0 if x == c else 0.0 for x in p.components], k) / s
                 for p, s in zip(points, sigmas, strict=True)]
        col = np.concatenate(parts)
        if np.any(col):
            cols.append(col)
    return np.column_stack(cols)


def select_parameters(points: Sequence[OperatingPoint], params: ParameterSet,
                      settings: CalibrationSettings, runtime: Runtime
                      ) -> tuple[list[str], dict[str, float], dict[str, np.ndarray]]:
    """The parameters the records identify (module docstring), the information each
    candidate adds (``|R_kk|`` of the pivoted QR, 0 for those after the cut), and the
    spread the parameters left at their prior leave in the twin's prediction
    (:func:`twin_spread`)."""
    names = _candidates(params)
    sigmas = [_sigma(p, settings) for p in points]
    raw = [_model_at(point, params, names, settings, runtime, jacobian=True).jacobian
           for point in points]
    blocks = [J / s[:, None] for J, s in zip(raw, sigmas, strict=True)]
    A = np.vstack(blocks)
    G = _gain_columns(points, sigmas)
    Q, _ = np.linalg.qr(G)
    A_perp = A - Q @ (Q.T @ A)
    _, R, order = scipy.linalg.qr(A_perp, mode="economic", pivoting=True)
    info = np.abs(np.diag(R))
    information = dict.fromkeys(names, 0.0)
    chosen: list[str] = []
    for rank, j in enumerate(order[:info.size]):
        information[names[j]] = float(info[rank])
        if info[rank] >= settings.min_information and len(chosen) < settings.max_parameters:
            chosen.append(names[j])
    unfitted = [j for j, n in enumerate(names) if n not in chosen]
    return chosen, information, twin_spread(points, [J[:, unfitted] for J in raw])


#: Features of the level tests the twin's spread is given for: overall and 16 sectors.
LEVEL_FEATURES = 1 + N_SECTORS
#: Largest spread kept [log units]: a factor 20; a sector the sensitivities say may move
#: more (the gear's rattle, where the linearisation itself fails: 10.3 was computed) is
#: untestable against the twin either way.
MAX_TWIN_SPREAD = 3.0


def near_spread(point: OperatingPoint, twin: Features) -> dict[str, np.ndarray]:
    """Component -> the twin's level spread [log units] at a record's own speed (shape
    (17,): overall, then the 16 sectors alike): how far the calibrated twin misses the
    record beyond the record's own error, ``sqrt(max(r^2 - se^2, 0))`` of the overall
    level, and pooled over the sectors (their mean). Near a calibration point the records
    have pinned the twin down: this is what remains of :func:`twin_spread` there."""
    k = len(feature_kinds())
    out = {}
    r2 = (twin.values - point.features.values) ** 2 - point.features.se ** 2
    for i, c in enumerate(point.components):
        block = np.maximum(r2[i * k:i * k + LEVEL_FEATURES], 0.0)
        sectors = float(np.sqrt(np.mean(block[1:])))
        out[c] = np.minimum(np.concatenate([[np.sqrt(block[0])], np.full(N_SECTORS, sectors)]),
                            MAX_TWIN_SPREAD)
    return out


def twin_spread(points: Sequence[OperatingPoint], columns: Sequence[np.ndarray]
                ) -> dict[str, np.ndarray]:
    """Component -> the standard deviation [log units] of the twin's overall and sector
    levels (shape (17,)) that the parameters left at their prior leave: each such
    parameter's sensitivity per prior sd (``columns``: one matrix per record, features x
    parameters), less its part along the channel's gain (the fitted gain takes that
    part), summed in quadrature; the largest over the records. A parameter the records
    could not tell apart from the fitted ones still moves each sector by its own
    amount on the real engine: this is what the level tests against the twin must allow
    for, beside the record's own scatter."""
    k = len(feature_kinds())
    out: dict[str, np.ndarray] = {}
    for point, J in zip(points, columns, strict=True):
        for i, c in enumerate(point.components):
            block = J[i * k:(i + 1) * k, :]
            block = block - block.mean(axis=0, keepdims=True)  # the gain's part removed
            sd = np.minimum(np.sqrt(np.sum(block ** 2, axis=1))[:LEVEL_FEATURES],
                            MAX_TWIN_SPREAD)
            out[c] = np.maximum(out.get(c, sd), sd)
    return out


# --------------------------------------------------------------------------------------
# the fit
# --------------------------------------------------------------------------------------

class _Problem:
    """Residuals and Jacobian of the MAP problem in prior units ``x = (z_params,
    z_path, z_sensor)``, each model evaluation cached by ``x``."""

    def __init__(self, points: Sequence[OperatingPoint], params: ParameterSet,
                 names: Sequence[str], settings: CalibrationSettings, runtime: Runtime) -> None:
        self.points, self.params, self.names = tuple(points), params, tuple(names)
        self.settings, self.runtime = settings, runtime
        self.components = [c for c in COMPONENTS if any(c in p.components for p in points)]
        self.path_sd = [params.param(f"{c}_path_gain").prior.sd for c in self.components]
        self.sigmas = [_sigma(p, settings) for p in points]
        self.evaluations = 0
        self._cache: dict[tuple[bytes, bool], list[Features]] = {}

    @property
    def size(self) -> int:
        return len(self.names) + 2 * len(self.components)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, dict[str, float], dict[str, float]]:
        n, m = len(self.names), len(self.components)
        z = x[:n]
        path = {c: float(sd * x[n + i]) for i, (c, sd) in
                enumerate(zip(self.components, self.path_sd, strict=True))}
        sensor = {c: float(self.settings.sensor_gain_sd * x[n + m + i])
                  for i, c in enumerate(self.components)}
        return z, path, sensor

    def model(self, x: np.ndarray, jacobian: bool) -> list[Features]:
        key = (np.asarray(x, dtype=float).tobytes(), jacobian)
        if key not in self._cache and (key[0], True) in self._cache:
            return self._cache[(key[0], True)]
        if key not in self._cache:
            self.evaluations += 1
            ps = _apply(self.params, self.names, x[:len(self.names)])
            self._cache = {k: v for k, v in self._cache.items() if k[0] == key[0]}
            self._cache[key] = [_model_at(p, ps, self.names, self.settings, self.runtime,
                                          jacobian) for p in self.points]
        return self._cache[key]

    def features(self, x: np.ndarray, jacobian: bool = False) -> list[Features]:
        """The model's features at every record, the channel gains included."""
        _, path, sensor = self.split(x)
        logs = {c: path[c] + sensor[c] for c in self.components}
        return [_with_gains(f, {c: math.exp(v) for c, v in logs.items()})
                for f in self.model(x, jacobian)]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        parts = [(m.values - p.features.values) / s for p, m, s in
                 zip(self.points, self.features(x), self.sigmas, strict=True)]
        return np.concatenate(parts + [x])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        n = len(self.names)
        data = np.vstack([f.jacobian / s[:, None] for f, s in
                          zip(self.features(x, jacobian=True), self.sigmas, strict=True)])
        J = np.zeros((data.shape[0] + self.size, self.size))
        J[:data.shape[0], :n] = data
        J[:, n:] = self.jacobian_of_gains()
        J[data.shape[0]:, :n] = np.eye(self.size)[:, :n]  # the parameters' prior rows
        return J

    def data_cost(self, x: np.ndarray) -> float:
        r = self.residuals(x)[:-self.size]
        return 0.5 * float(r @ r)

    def with_best_gains(self, x: np.ndarray) -> np.ndarray:
        """``x`` with its gains replaced by their optimum for its model parameters: the
        features are linear in the log gains, so this is one linear least-squares solve
        (with their priors) on one model evaluation."""
        n = len(self.names)
        J = self.jacobian_of_gains()
        x = np.array(x, dtype=float)
        for _ in range(2):  # the second pass only removes round-off
            r = self.residuals(x)
            step = np.linalg.lstsq(J, -r, rcond=None)[0]
            x[n:] += step
        return x

    def jacobian_of_gains(self) -> np.ndarray:
        """The residuals' Jacobian along the gains alone (it does not depend on ``x``)."""
        n, m = len(self.names), len(self.components)
        k = len(feature_kinds())
        rows = []
        for p, s in zip(self.points, self.sigmas, strict=True):
            J = np.zeros((p.features.values.size, 2 * m))
            for i, c in enumerate(self.components):
                if c in p.components:
                    sl = slice(p.components.index(c) * k, (p.components.index(c) + 1) * k)
                    J[sl, i] = self.path_sd[i]
                    J[sl, m + i] = self.settings.sensor_gain_sd
            rows.append(J / s[:, None])
        prior = np.zeros((self.size, 2 * m))
        prior[n:, :] = np.eye(2 * m)
        return np.vstack(rows + [prior])


def calibrate_model(points: Sequence[OperatingPoint], params: ParameterSet,
                    settings: CalibrationSettings | None = None,
                    runtime: Runtime | None = None,
                    progress: Callable[[str], None] | None = None,
                    names: Sequence[str] | None = None) -> CalibrationResult:
    """Fit ``params`` to the healthy records ``points`` (module docstring); ``names``
    fixes the fitted parameters instead of choosing them (:func:`select_parameters`),
    as the held-out check does with the full calibration's choice.

    Raises
    ------
    InputError
        No record, or a record without a judged channel.
    SolverError
        When a model run fails.
    """
    settings = settings or CalibrationSettings()
    runtime = runtime if runtime is not None else Runtime()
    points = tuple(points)
    if not points:
        raise InputError("calibration: no record")
    for p in points:
        if not p.components:
            raise InputError(f"calibration: {p.source} has no channel that passed its sensor "
                             "checks")
    say = progress or (lambda text: None)
    spread: dict[str, np.ndarray] = {}
    if names is None:
        say("screening the parameters the records identify")
        names, information, spread = select_parameters(points, params, settings, runtime)
    else:
        names, information = list(names), {}
    problem = _Problem(points, params, names, settings, runtime)
    x0 = np.zeros(problem.size)
    bounds = np.array([_z_bounds(params, n) for n in names] + [(-4.0, 4.0)] * (
        problem.size - len(names))).T
    before = problem.data_cost(x0)
    if names:
        say(f"scanning {names[0]}, the most informative parameter, over its prior")
        # the gains solved freely may lie beyond their bounds: start inside them
        x0 = np.clip(_best_start(problem), bounds[0] + 1e-9, bounds[1] - 1e-9)
    say(f"fitting {len(names)} parameter(s) and {2 * len(problem.components)} gain(s)")
    sol = scipy.optimize.least_squares(problem.residuals, x0, jac=problem.jacobian,
                                       bounds=(bounds[0], bounds[1]), method="trf",
                                       x_scale=1.0, max_nfev=settings.max_iterations,
                                       # a 0.01 % change of the misfit, a step of 0.001
                                       # prior sd: nothing a judgement would notice
                                       ftol=1e-4, xtol=1e-3)
    if not np.all(np.isfinite(sol.x)):
        raise SolverError("calibration: the least-squares solver returned no finite estimate")
    x = sol.x
    J = problem.jacobian(x)
    cov = np.linalg.pinv(J.T @ J)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return _result(problem, x, sd, cov, information, before, sol, spread)




#: Starting values of the most informative parameter scanned before the fit [prior sd].
START_GRID = tuple(np.arange(-2.0, 2.01, 0.5))


def _best_start(problem: _Problem) -> np.ndarray:
    """Where the least squares starts: the best of :data:`START_GRID` for the first
    (most informative) parameter, the others at their prior and the gains at their
    optimum for each. Why: the gear's rattle makes the misfit of the backlash
    multi-modal; started at the prior on an engine with 0.78 x the backlash, the
    solver settled at a misfit of 189 (105 features) with the backlash at 0.94 x,
    while the engine's own values give 0.7 (measured, ``tests/test_calibration.py``'s
    engine)."""
    best, best_cost = np.zeros(problem.size), math.inf
    lo, hi = _z_bounds(problem.params, problem.names[0])
    for z in START_GRID:
        if not lo <= z <= hi:
            continue
        x = np.zeros(problem.size)
        x[0] = z
        x = problem.with_best_gains(x)
        cost = problem.data_cost(x) + 0.5 * float(x @ x)
        if cost < best_cost:
            best, best_cost = x, cost
    return best


def _result(problem: _Problem, x: np.ndarray, sd: np.ndarray, cov: np.ndarray,
            information: Mapping[str, float], before: float,
            sol: scipy.optimize.OptimizeResult,
            spread: Mapping[str, np.ndarray]) -> CalibrationResult:
    params, names = problem.params, problem.names
    z, path, sensor = problem.split(x)
    n, m = len(names), len(problem.components)
    rows = []
    for j, name in enumerate(names):
        p = params.param(name)
        rows.append(FittedParameter(
            _group_of(params, name), name, p.prior, p.value, _value(params, name, z[j]),
            _value(params, name, z[j] - Z95 * sd[j]), _value(params, name, z[j] + Z95 * sd[j]),
            float(sd[j]), True, float(information.get(name, 0.0))))
    for name in _candidates(params):
        if name in names:
            continue
        p = params.param(name)
        lo, hi = p.prior.interval(p.value, Z95)
        rows.append(FittedParameter(_group_of(params, name), name, p.prior, p.value, p.value,
                                    max(lo, p.lo), min(hi, p.hi), 1.0, False,
                                    float(information.get(name, 0.0))))
    gains = []
    path_values: dict[str, dict[str, float]] = {"sensors": {}}
    for i, c in enumerate(problem.components):
        g0 = params[f"{c}_path_gain"]
        psd, ssd = problem.path_sd[i], problem.settings.sensor_gain_sd
        zp, zs = x[n + i], x[n + m + i]
        sp, ss = sd[n + i], sd[n + m + i]
        gains.append(ChannelGain(
            c, g0, g0 * math.exp(psd * zp), g0 * math.exp(psd * (zp - Z95 * sp)),
            g0 * math.exp(psd * (zp + Z95 * sp)), float(sp), math.exp(ssd * zs),
            math.exp(ssd * (zs - Z95 * ss)), math.exp(ssd * (zs + Z95 * ss)), float(ss)))
        path_values["sensors"][f"{c}_path_gain"] = g0 * math.exp(psd * zp)
    calibrated = _apply(params, names, z).with_overrides(path_values)
    corr = []
    labels = list(names) + [f"{c}_path_gain" for c in problem.components] + [
        f"{c}_sensor_gain" for c in problem.components]
    d = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    rho = cov / np.outer(d, d)
    for a in range(len(labels)):
        for b in range(a + 1, len(labels)):
            if abs(rho[a, b]) >= CORRELATION_REPORTED:
                corr.append((labels[a], labels[b], float(rho[a, b])))
    x0 = np.zeros_like(x)
    return CalibrationResult(
        params=calibrated, parameters=tuple(rows), gains=tuple(gains),
        sensor_gains={c: float(math.exp(problem.settings.sensor_gain_sd * x[n + m + i]))
                      for i, c in enumerate(problem.components)},
        points=problem.points, nominal=tuple(problem.features(x0)),
        calibrated=tuple(problem.features(x)), sigma=tuple(problem.sigmas),
        correlations=tuple(corr), evaluations=problem.evaluations, cost_before=before,
        cost_after=problem.data_cost(x), message=str(sol.message), spread=dict(spread),
        near_spread=tuple((p.rpm, near_spread(p, f)) for p, f in
                          zip(problem.points, problem.features(x), strict=True)))
