"""Fault severity: how large a flagged fault is, in the model's own terms.

A diagnosis says *that* a component departs from its healthy baseline and *which*
failure mode fits; this module says *how much*: the value of the model's fault field
(:func:`enginehealth.model.scenarios.fault_fields`, e.g. the piston skirt clearance
factor) whose predicted vibration matches the record's, with an interval.

Method
------
1. **Features** (:func:`record_features`). For one component, per 720-degree cycle of the
   ISO-band velocity (:func:`~enginehealth.signals.metrics.band_limit`): the natural
   log of the overall RMS, of the 16 sector RMS values (45° each, the diagnosis'
   sectors, same definition as :func:`~enginehealth.signals.metrics.sector_rms`) and
   of the RMS in three engine-order bands (orders 0.25-3, 3-10, above 10: the order
   spectrum coarsened). Their mean over the cycles is the record's feature vector; their
   standard deviation over the cycles its cycle-to-cycle scatter.
2. **Library** (:func:`build_library`). The model at the record's speed and load,
   simulated over a geometric grid of the fault field (the other fields healthy; short
   runs, :data:`LIBRARY_CYCLES`), gives the same features at each grid point. Between grid
   points they are interpolated in the log of the field with a monotone cubic
   (``scipy.interpolate.PchipInterpolator``). One library per (speed, load, field)
   serves every component and record of a job (:class:`Libraries`).
3. **Fit** (:func:`fit_severity`). Features are compared as *log ratios to the
   baseline* (record minus its healthy baseline, prediction minus the model's healthy
   run), so a calibration gain between the model and a real engine cancels. The misfit
   is ``J(f) = sum_i (y_i - m_i(f))^2 / s_i^2`` with ``s_i^2`` the variance of the
   record's mean difference (cycle scatter of record and baseline over their cycles)
   plus the library's own: its cycle scatter and its interpolation error, estimated by
   leave-one-out on the grid (each interior point predicted from the others: the error
   of a grid twice as coarse, taken whole, :data:`LOO_DIVISOR`). The point estimate is the
   field value with the least misfit on a fine grid; the interval is every value with
   ``J(f) - J_min <= chi2_1(0.95) * max(1, J_min / (k - 1))`` (the profile-likelihood
   interval, widened by the Birge ratio when the misfit exceeds what the scatter
   explains: model error), its hull when the set is not contiguous, clipped to the
   library's span. The fit works on the log of the field throughout (the grid is
   geometric), so the interval's leave-one-out widening is a ratio too: the interval is
   widened on both sides by the largest miss of leave-one-out fits of the interior grid
   points (:func:`interpolation_error`).

Which field is fitted follows the failure mode the diagnosis matched
(:data:`MODE_FIELDS`); for a flagged component without a mapped mode every fault field
of the component is fitted and the best one kept. Components without a fault field in the
model (camshaft, timing gear, valve train today) get no severity. Only the multiplicative
*factor* fields (fault fields that are also sweep axes) are fitted: the scripted
excitations (rough-contact noise, slap and knock pulses) stand for mechanisms, not a
size of a part.

Validated on simulated records at severities that are not grid points, for every factor
field at two speeds (``tests/test_severity.py``; the thorough version in
``benchmarks/severity.py``): the interval contains the truth and the point is within
25 % of it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.stats import chi2

from enginehealth.cycle import CYCLE_DEG, N_SECTORS
from enginehealth.errors import InputError
from enginehealth.model.scenarios import (
    SCALED_PARAMETERS,
    Scenario,
    fault_fields,
    field_range,
    sweep_fields,
)
from enginehealth.signals.metrics import band_limit
from enginehealth.signals.record import VibrationRecord

#: Engine-order bands of the coarse order spectrum [orders]: firing and its first
#: harmonics, the mid orders, the high orders (structural modes, impacts).
ORDER_BANDS: tuple[tuple[float, float], ...] = ((0.25, 3.0), (3.0, 10.0), (10.0, math.inf))
#: Names of the features, in the order of the vectors.
FEATURE_NAMES: tuple[str, ...] = (("overall",) + tuple(f"sector{k + 1}" for k in range(N_SECTORS))
                                  + tuple(f"orders {a:g}-{b:g}" for a, b in ORDER_BANDS))
#: Floor of a level before its log is taken [mm/s]: far below any sensor's noise.
LEVEL_FLOOR_MM_S = 1e-9
#: Floor of a feature's variance [log units^2]: 0.1 % level repeatability.
VARIANCE_FLOOR = 1e-6
#: Confidence of the interval.
CONFIDENCE = 0.95
#: Points of the fine grid the misfit is evaluated on.
FINE_POINTS = 2001
#: Leave-one-out interpolation error / this = the interpolation error assumed on the
#: full grid. 1: the error of a grid twice as coarse, conservative; it also has to stand
#: for the end intervals, which leave-one-out cannot probe (an *estimate*; with 2 the
#: benchmark's damping factors below 0.11 were missed in 7 of 90 cases, with 1 in 1).
LOO_DIVISOR = 1.0
#: Default number of library grid points per field.
GRID_POINTS = 6
#: Smallest damping-like factor the default grid reaches, as a fraction of healthy: the
#: model's lower range limits (0.01) make CVODES slow and are far past any action limit.
MIN_GRID_FRACTION = 0.05

#: Failure mode (FMEA knowledge id) -> the model's fault field that sizes it. Slap and
#: ring wear are wear of the piston-liner clearance, a loosened crankshaft and bearing
#: wear grow the main-bearing clearance, lubrication failure is lost oil-film damping.
MODE_FIELDS: dict[str, str] = {
    "piston_slap": "piston_clearance_factor",
    "ring_liner_wear": "piston_clearance_factor",
    "piston_lubrication_failure": "piston_damping_factor",
    "crankshaft_loosened": "bearing_clearance_factor",
    "main_bearing_wear": "bearing_clearance_factor",
    "crankshaft_lubrication_failure": "crankshaft_damping_factor",
}

#: Fault size at which to act (plan corrective maintenance), per field: (value, source).
ACT_THRESHOLDS: dict[str, tuple[float, str]] = {
    "piston_clearance_factor": (
        2.0, "estimate: a service limit about twice the new clearance, the ratio of the "
             "service limit to the new value of the timing-gear backlash in Yanmar small "
             "marine diesel manuals (0.05-0.15 mm new, 0.14-0.3 mm limit; domain notes "
             "section 2); FMEA piston slap, level 3: measure skirt clearance"),
    "bearing_clearance_factor": (
        2.0, "estimate: a service limit about twice the new clearance, as for the "
             "timing-gear backlash of Yanmar small marine diesels (domain notes section "
             "2); FMEA main bearing wear: renew if beyond the service limit"),
    "piston_damping_factor": (
        0.5, "estimate: half the healthy oil-film damping lost; FMEA piston lubrication "
             "failure, level 3: oil and filter change, check cooling"),
    "crankshaft_damping_factor": (
        0.5, "estimate: half the healthy oil-film damping lost; FMEA crankshaft "
             "lubrication failure: use a lubricant that suits the engine"),
}


#: The fault factors whose fit is validated off-grid (``tests/test_severity.py``,
#: ``benchmarks/severity.py``). The fault types added later (timing-gear backlash, valve
#: lash, valve-spring rate and preload) are not sized until they are validated the same
#: way: the lash is additive (healthy 0, not a factor on a log axis) and a weaker spring
#: shows only as float above some speed.
SIZED_FIELDS: tuple[str, ...] = ("piston_damping_factor", "piston_clearance_factor",
                                 "crankshaft_damping_factor", "bearing_clearance_factor")


def severity_fields() -> tuple[str, ...]:
    """The fault fields a severity is fitted for: the validated multiplicative factors
    (:data:`SIZED_FIELDS`, fault fields that are also sweep axes), in
    :class:`~enginehealth.model.scenarios.Scenario` order."""
    sweep = {f.name for f in sweep_fields()}
    return tuple(f.name for f in fault_fields() if f.name in sweep and f.name in SIZED_FIELDS)


def component_fields(component: str) -> tuple[str, ...]:
    """The severity fields that act on ``component``'s parameters (the parameter group
    a field scales, :data:`~enginehealth.model.scenarios.SCALED_PARAMETERS`)."""
    fields_ = severity_fields()
    out = [f for group, _, f in SCALED_PARAMETERS if group == component and f in fields_]
    return tuple(dict.fromkeys(out))


def healthy_value(name: str) -> float:
    """The healthy value of fault field ``name``."""
    for f in fault_fields():
        if f.name == name:
            return float(f.metadata["healthy"])
    raise KeyError(f"Scenario has no fault field {name!r}")


def default_grid(name: str, n: int = GRID_POINTS) -> tuple[float, ...]:
    """``n`` values of field ``name`` in geometric progression from its healthy value to
    the end of its range farther from healthy (by ratio): wear grows a clearance,
    degradation lowers a damping. The low end is at least :data:`MIN_GRID_FRACTION` of
    healthy. Geometric, because the response goes with the ratio (a damping of 0.1 is
    as far from 0.2 as 0.5 from 1), and the fit works on the log of the field."""
    lo, hi = field_range(name)
    h = healthy_value(name)
    lo = max(lo, MIN_GRID_FRACTION * h)
    far = hi if math.log(hi / h) >= math.log(h / lo) else lo
    return tuple(float(v) for v in np.geomspace(h, far, n))


def _axis(grid: np.ndarray) -> np.ndarray:
    """The interpolation axis of a grid: the log of the field (all factors are > 0)."""
    return np.log(grid)


@dataclass(frozen=True)
class FeatureSample:
    """One component's features over a record's cycles.

    Attributes
    ----------
    mean : ndarray, shape (k,)
        Mean over cycles of each log feature (:data:`FEATURE_NAMES`) [log mm/s].
    sd : ndarray, shape (k,)
        Standard deviation over cycles [log units] (0 with one cycle).
    n_cycles : int
        Cycles used.
    """

    mean: np.ndarray
    sd: np.ndarray
    n_cycles: int

    @property
    def variance_of_mean(self) -> np.ndarray:
        """Squared standard error of :attr:`mean`."""
        return self.sd ** 2 / max(self.n_cycles, 1)


def record_features(record: VibrationRecord, component: str) -> FeatureSample:
    """The severity features of ``component`` in ``record`` (module docstring, step 1).

    The record must start at firing TDC (a simulation does; a measured record as the
    diagnosis aligns it, :attr:`Diagnosis.aligned
    <enginehealth.inference.diagnosis.judgement.Diagnosis.aligned>`) and hold at least one whole
    cycle.

    Raises
    ------
    InputError
        The component is missing or the record holds less than one cycle.
    """
    if component not in record.velocity_mm_s:
        raise InputError(f"record {record.name!r}: no {component} channel to size a fault on")
    S = record.samples_per_cycle
    n = record.n_samples // S if S > 0 else 0
    if n < 1:
        raise InputError(f"record {record.name!r}: less than one 720-degree cycle "
                         f"({record.n_samples} samples, {S} per cycle)")
    band = band_limit(record.velocity_mm_s[component], record.fs_hz, record.rpm)
    X = band[:n * S].reshape(n, S)
    overall = np.sqrt(np.mean(X * X, axis=1))
    ang = np.mod(np.asarray(record.crank_deg[:S], dtype=float), CYCLE_DEG)
    idx = np.clip((ang // (CYCLE_DEG / N_SECTORS)).astype(int), 0, N_SECTORS - 1)
    onehot = np.zeros((S, N_SECTORS))
    onehot[np.arange(S), idx] = 1.0
    counts = np.maximum(onehot.sum(axis=0), 1.0)
    sectors = np.sqrt((X * X) @ onehot / counts)
    spec = np.fft.rfft(X, axis=1)
    orders = np.arange(spec.shape[1]) * 0.5  # bin k of one 720-degree cycle = order k/2
    power = 2.0 * np.abs(spec) ** 2 / S ** 2
    power[:, 0] = 0.0
    if S % 2 == 0:
        power[:, -1] *= 0.5
    bands = np.column_stack([np.sqrt(power[:, (orders >= a) & (orders < b)].sum(axis=1))
                             for a, b in ORDER_BANDS])
    F = np.log(np.maximum(np.column_stack([overall, sectors, bands]), LEVEL_FLOOR_MM_S))
    sd = F.std(axis=0, ddof=1) if n > 1 else np.zeros(F.shape[1])
    return FeatureSample(mean=F.mean(axis=0), sd=sd, n_cycles=int(n))


@dataclass(frozen=True)
class Library:
    """Simulated features over a grid of one fault field at one speed and load.

    Attributes
    ----------
    field : str
        The fault field varied (the others healthy).
    rpm, load : float
        Operating point [rev/min], [fraction of full load].
    grid : tuple of float
        Field values simulated, increasing; the healthy value is one of them.
    features : dict[str, list of FeatureSample]
        Component -> features at each grid point.
    """

    field: str
    rpm: float
    load: float
    grid: tuple[float, ...]
    features: Mapping[str, Sequence[FeatureSample]]

    def healthy_index(self) -> int:
        """Index of the healthy value in :attr:`grid`."""
        return int(np.argmin(np.abs(np.asarray(self.grid) - healthy_value(self.field))))


#: Simulation settings of the library runs: short (4 kept cycles after the default 3
#: warm-up cycles); the features are cycle means, which a steady state gives in few cycles.
LIBRARY_CYCLES = 4


def library_settings(settings: Any = None) -> Any:
    """``settings`` (the defaults) with :data:`LIBRARY_CYCLES` kept cycles."""
    import dataclasses

    from enginehealth.model.settings import SimulationSettings

    base = settings or SimulationSettings()
    return dataclasses.replace(base, cycles=min(base.cycles, LIBRARY_CYCLES))


def build_library(field_name: str, rpm: float, *, grid: Sequence[float] | None = None,
                  load: float = 0.75, params: Any = None, settings: Any = None,
                  runtime: Any = None, jobs: int | None = 1) -> Library:
    """Simulate the model over a grid of ``field_name`` at ``rpm`` and ``load``.

    Parameters
    ----------
    field_name : str
        A field of :func:`severity_fields`.
    rpm : float
        Crank speed [rev/min] (the record's).
    grid : sequence of float, optional
        Field values (:func:`default_grid` by default); the healthy value is added if
        missing.
    load : float
        Fraction of full load [-] (the scenarios' default 0.75).
    params : ParameterSet, optional
        Engine parameters (defaults).
    settings : SimulationSettings, optional
        Simulation settings; the kept cycles are cut to :data:`LIBRARY_CYCLES`.
    runtime : Runtime, optional
        Built model to reuse.
    jobs : int, optional
        Worker processes (1: serial, this process).

    Raises
    ------
    ConfigError
        An unknown field, or a grid value outside its range.
    SolverError
        CVODES failed.
    """
    from enginehealth.model.simulate import simulate_many

    values, scenarios = _library_scenarios(field_name, rpm, load, grid)
    results = simulate_many(scenarios, params, library_settings(settings), jobs=jobs,
                            runtime=runtime)
    return _library_of(field_name, rpm, load, values, results)


def _library_scenarios(field_name: str, rpm: float, load: float,
                       grid: Sequence[float] | None) -> tuple[list[float], list[Scenario]]:
    """The grid (healthy value included) and one scenario per grid value."""
    from enginehealth.errors import ConfigError

    if field_name not in severity_fields():
        raise ConfigError(f"severity: {field_name!r} is not a fault factor of the model; "
                          f"known: {', '.join(severity_fields())}")
    values = sorted({float(v) for v in (grid if grid is not None else default_grid(field_name))}
                    | {healthy_value(field_name)})
    scenarios = [Scenario(f"severity-{field_name}-{k}", f"severity library {field_name}={v:g}",
                          rpm=float(rpm), load=float(load), **{field_name: v})
                 for k, v in enumerate(values)]
    return values, scenarios


def _library_of(field_name: str, rpm: float, load: float, values: Sequence[float],
                results: Sequence[Any]) -> Library:
    comps = results[0].record.components
    feats = {c: [record_features(r.record, c) for r in results] for c in comps}
    return Library(field=field_name, rpm=float(rpm), load=float(load), grid=tuple(values),
                   features=feats)


@dataclass
class Libraries:
    """Libraries built within one job, by (speed, load, field): pass one to every
    :func:`estimate` call of a job so each library is simulated once. Not shared
    between jobs (no module state)."""

    params: Any = None
    settings: Any = None
    runtime: Any = None
    jobs: int | None = 1
    grids: Mapping[str, Sequence[float]] = field(default_factory=dict)
    built: dict[tuple[float, float, str], Library] = field(default_factory=dict)

    def prefetch(self, wanted: Iterable[tuple[str, float, float]]) -> None:
        """Build every library of ``wanted`` (field, rpm, load) not built yet in one batch
        of simulations: one set of worker processes for all of them, and one healthy run
        per speed and load shared by its libraries (every field at its healthy value is
        the same engine; the run's name enters nothing it computes)."""
        from enginehealth.model.simulate import simulate_many

        todo = {}
        for field_name, rpm, load in wanted:
            key = self._key(field_name, rpm, load)
            if key not in self.built and key not in todo:
                todo[key] = _library_scenarios(field_name, rpm, load,
                                               self.grids.get(field_name))
        if not todo:
            return
        runs: list[Scenario] = []
        where: dict[tuple[float, float, str], list[int]] = {}
        healthy: dict[tuple[float, float], int] = {}
        for key, (values, scenarios) in todo.items():
            h = int(np.argmin(np.abs(np.asarray(values) - healthy_value(key[2]))))
            where[key] = []
            for k, sc in enumerate(scenarios):
                if k == h and key[:2] in healthy:  # this speed and load's healthy run
                    where[key].append(healthy[key[:2]])
                    continue
                if k == h:
                    healthy[key[:2]] = len(runs)
                where[key].append(len(runs))
                runs.append(sc)
        results = simulate_many(runs, self.params, library_settings(self.settings),
                                jobs=self.jobs, runtime=self.runtime)
        for key, (values, _) in todo.items():
            self.built[key] = _library_of(key[2], key[0], key[1], values,
                                          [results[i] for i in where[key]])

    @staticmethod
    def _key(field_name: str, rpm: float, load: float) -> tuple[float, float, str]:
        return (round(float(rpm), 9), round(float(load), 9), field_name)

    def get(self, field_name: str, rpm: float, load: float = 0.75) -> Library:
        """The library of ``field_name`` at ``rpm`` and ``load`` (built on first use)."""
        self.prefetch([(field_name, rpm, load)])
        return self.built[self._key(field_name, rpm, load)]


@dataclass(frozen=True)
class Severity:
    """The fitted size of a fault.

    Attributes
    ----------
    component, field : str
        The component and the model's fault field fitted.
    factor, low, high : float
        Point estimate and interval (:data:`CONFIDENCE`) of the field [its unit, e.g.
        "x healthy"].
    healthy : float
        The field's healthy value.
    misfit : float
        Reduced misfit ``J_min / (k - 1)`` [-]: about 1 when the scatter explains the
        residual, much more when the model does not fit the record.
    span : (float, float)
        The library's range of the field; the interval is clipped to it.
    n_cycles : int
        Record cycles behind the scatter.
    """

    component: str
    field: str
    factor: float
    low: float
    high: float
    healthy: float
    misfit: float
    span: tuple[float, float]
    n_cycles: int

    def describe(self) -> str:
        """One line, e.g. ``"piston_clearance_factor 2.1 (1.7-2.6)"``."""
        return f"{self.field} {self.factor:.3g} ({self.low:.3g}-{self.high:.3g})"


def _interpolation_variance(grid: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Per feature: (largest leave-one-out interpolation error / LOO_DIVISOR)^2."""
    if grid.size < 4:
        return np.zeros(delta.shape[1])
    errs = []
    x = _axis(grid)
    for k in range(1, grid.size - 1):
        keep = np.arange(grid.size) != k
        pred = PchipInterpolator(x[keep], delta[keep], axis=0)(x[k])
        errs.append(np.abs(pred - delta[k]))
    return (np.max(errs, axis=0) / LOO_DIVISOR) ** 2


def _misfit(y: np.ndarray, var: np.ndarray, grid: np.ndarray, delta: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """The fine grid (uniform in the log of the field) and the misfit ``J`` on it for
    features ``y`` with variances ``var``."""
    x = _axis(grid)
    fine = np.linspace(x[0], x[-1], FINE_POINTS)
    pred = PchipInterpolator(x, delta, axis=0)(fine)
    return np.exp(fine), np.sum((y - pred) ** 2 / var, axis=1)


def interpolation_error(grid: np.ndarray, delta: np.ndarray, var: np.ndarray) -> float:
    """Interpolation error of a library as a log ratio of the field (module docstring):
    each interior grid point's features fitted with that point left out; the largest
    miss ``|log(fitted / true)|`` divided by :data:`LOO_DIVISOR`. 0 for a grid of fewer
    than 4 points."""
    if grid.size < 4:
        return 0.0
    misses = []
    for k in range(1, grid.size - 1):
        keep = np.arange(grid.size) != k
        fine, J = _misfit(delta[k], var, grid[keep], delta[keep])
        misses.append(abs(math.log(float(fine[int(np.argmin(J))]) / float(grid[k]))))
    return max(misses) / LOO_DIVISOR


def fit_severity(record: FeatureSample, baseline: FeatureSample, library: Library,
                 component: str) -> Severity:
    """Fit the library's field to a record's features (module docstring, step 3).

    Parameters
    ----------
    record, baseline : FeatureSample
        :func:`record_features` of the record and of its healthy baseline.
    library : Library
        At the record's speed and load.
    component : str
        The component the features belong to.
    """
    grid = np.asarray(library.grid, dtype=float)
    lib = library.features[component]
    h = library.healthy_index()
    means = np.array([f.mean for f in lib])
    delta = means - means[h]
    lib_var = np.max([f.variance_of_mean for f in lib], axis=0) * 2.0
    var = (record.variance_of_mean + baseline.variance_of_mean + lib_var
           + _interpolation_variance(grid, delta) + VARIANCE_FLOOR)
    y = record.mean - baseline.mean
    fine, J = _misfit(y, var, grid, delta)
    best = int(np.argmin(J))
    k = y.size
    birge = max(1.0, float(J[best]) / (k - 1))
    inside = np.flatnonzero(J - J[best] <= chi2.ppf(CONFIDENCE, 1) * birge)
    err = interpolation_error(grid, delta, var)
    low = max(float(grid[0]), float(fine[inside[0]]) * math.exp(-err))
    high = min(float(grid[-1]), float(fine[inside[-1]]) * math.exp(err))
    return Severity(component=component, field=library.field, factor=float(fine[best]),
                    low=low, high=high, healthy=healthy_value(library.field),
                    misfit=float(J[best]) / (k - 1),
                    span=(float(grid[0]), float(grid[-1])), n_cycles=record.n_cycles)


def candidate_fields(component: str, mode_id: str | None) -> tuple[str, ...]:
    """The fields to fit for a component whose anomaly matched ``mode_id``: the mode's
    field (:data:`MODE_FIELDS`) when it has one, else every field of the component."""
    mapped = MODE_FIELDS.get(mode_id or "")
    if mapped and mapped in severity_fields():
        return (mapped,)
    return component_fields(component)


def estimate(record: VibrationRecord, baseline: VibrationRecord, component: str,
             libraries: Libraries, *, mode_id: str | None = None, load: float = 0.75,
             fields_: Sequence[str] | None = None) -> Severity | None:
    """The fault size of ``component`` in ``record`` against its healthy ``baseline``.

    Parameters
    ----------
    record, baseline : VibrationRecord
        Aligned at firing TDC, same speed (the diagnosis' record and baseline).
    component : str
        The component to size.
    libraries : Libraries
        The job's libraries (built on demand at the record's speed).
    mode_id : str, optional
        The matched failure mode (selects the field, :func:`candidate_fields`).
    load : float
        The record's load, fraction of full load.
    fields_ : sequence of str, optional
        Fields to try instead of :func:`candidate_fields`.

    Returns
    -------
    Severity or None
        The best-fitting field's severity (least reduced misfit); None when the model
        has no fault field for the component.
    """
    names = tuple(fields_) if fields_ is not None else candidate_fields(component, mode_id)
    if not names:
        return None
    rec, base = record_features(record, component), record_features(baseline, component)
    fits = [fit_severity(rec, base, libraries.get(f, record.rpm, load), component)
            for f in names]
    return min(fits, key=lambda s: s.misfit)


def estimate_diagnosis(diagnosis: Any, baselines: Mapping[str, VibrationRecord],
                       libraries: Libraries, load: float | Mapping[str, float] = 0.75
                       ) -> dict[tuple[str, str], Severity]:
    """Severities of every flagged source component of a diagnosis.

    A component is sized when its anomaly is flagged, it is the source (not transmitted
    from another component), its sensor passed its checks and its crank phase is known.

    Parameters
    ----------
    diagnosis : Diagnosis
        From :func:`~enginehealth.inference.diagnosis.pipeline.diagnose`.
    baselines : mapping of str to VibrationRecord
        Record name -> the baseline it was judged against.
    libraries : Libraries
        The job's libraries.
    load : float or mapping of str to float
        Load of the records, fraction of full load (one for all, or per record).

    Returns
    -------
    dict
        (record, component) -> Severity, for the sized components only.
    """
    out: dict[tuple[str, str], Severity] = {}
    todo = []
    for j in diagnosis.judgements:
        if (not j.anomaly.flag or j.transmitted_from or j.sensor_check != "ok"
                or not diagnosis.phase[j.record].reliable):
            continue
        mode = j.match.mode.id if j.match is not None else None
        at = load.get(j.record, 0.75) if isinstance(load, Mapping) else load
        todo.append((j, mode, at))
    # every library the judgements need, simulated in one batch
    libraries.prefetch((f, diagnosis.aligned[j.record].rpm, at) for j, mode, at in todo
                       for f in candidate_fields(j.component, mode))
    for j, mode, at in todo:
        sev = estimate(diagnosis.aligned[j.record], baselines[j.record], j.component,
                       libraries, mode_id=mode, load=at)
        if sev is not None:
            out[(j.record, j.component)] = sev
    return out


__all__ = [
    "ACT_THRESHOLDS",
    "CONFIDENCE",
    "FEATURE_NAMES",
    "LIBRARY_CYCLES",
    "MODE_FIELDS",
    "ORDER_BANDS",
    "FeatureSample",
    "Libraries",
    "Library",
    "Severity",
    "build_library",
    "candidate_fields",
    "component_fields",
    "default_grid",
    "estimate",
    "estimate_diagnosis",
    "fit_severity",
    "healthy_value",
    "library_settings",
    "record_features",
    "severity_fields",
]
