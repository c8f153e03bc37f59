"""Failure likelihood per component (1 Rare .. 5 Almost Certain) from running hours, life
models and vibration evidence: a diagnosis re-scored.

Without running hours or a maintenance history the likelihood is the constant of
:data:`~enginehealth.inference.risk.likelihood_scale.DEFAULT_LIKELIHOOD` (1, Rare, an
*estimate* consistent with the source study's level-1 risk in every scenario), or what the
``[inference.likelihood]`` table of a config sets. With running hours (``--hours``,
``[engine] running_hours``, hours since each component's overhaul) or a history
(``--history``), :func:`assess_likelihood` derives it from two pieces of evidence by rules
a reader can follow:

1. *Life model.* The probability ``P`` that the component fails within the horizon
   (default :data:`DEFAULT_HORIZON_H` = 500 running hours) given that it has survived to
   its age (hours since its last renewal), from its Weibull life model
   (:mod:`enginehealth.inference.risk.reliability`: a default *estimate*, a ``[reliability]``
   model from the config, or a fit to the history). ``P`` gives a class by
   :data:`PROBABILITY_BANDS`:

   ========================  =====================
   P within the horizon      class
   ========================  =====================
   below 1 %                 1 Rare
   1 % to below 5 %          2 Unlikely
   5 % to below 20 %         3 Possible
   20 % to below 50 %        4 Likely
   50 % or more              5 Almost Certain
   ========================  =====================

2. *Vibration evidence* from the diagnosis raises the class (:func:`evidence_step`):
   +2 for a source anomaly against the healthy baseline that is strong (whole-band RMS at
   least :data:`STRONG_RATIO` x the baseline's, or the level in zone C/D), +1 for a
   weaker source anomaly or a level in zone C/D without one, +0 without an anomaly or for
   a rise transmitted from another component. The likelihood is the class plus the step,
   at most 5.

The bands are an *estimate*: over 500 h (two to three months of an auxiliary's duty), a
1 % chance is what a planner treats as rare, 50 % as to be expected. A healthy record
therefore never becomes more likely to fail than its life model says.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, ClassVar, Generic, Protocol, TypeVar

import numpy as np

from enginehealth import COMPONENTS
from enginehealth.config import check_keys, number
from enginehealth.errors import ConfigError, InputError
from enginehealth.inference.risk.knowledge import AnomalyLike, Match, action_for
from enginehealth.inference.risk.likelihood_scale import (
    DEFAULT_LIKELIHOOD,
    LIKELIHOOD_TERMS,
    likelihood_for,
)
from enginehealth.inference.risk.reliability import DEFAULT_LIFE, WeibullLife, fit_weibull
from enginehealth.measurement.history import HOURS_RANGE, MaintenanceHistory

if TYPE_CHECKING:
    import pandas as pd

    from enginehealth.inference.risk.matrix import RiskSpread
    from enginehealth.inference.settings import InferenceSettings
    from enginehealth.signals.record import VibrationRecord

__all__ = [
    "DEFAULT_HORIZON_H",
    "DEFAULT_HOURS_SD",
    "DEFAULT_SAMPLES",
    "DEFAULT_SEED",
    "ENGINE_KEYS",
    "EVIDENCE_RULES",
    "PROBABILITY_BANDS",
    "RELIABILITY_KEYS",
    "STRONG_RATIO",
    "ComponentLife",
    "DiagnosisLike",
    "JudgementLike",
    "LifeSettings",
    "LikelihoodAssessment",
    "LikelihoodJudgement",
    "RatedAnomaly",
    "assess_likelihood",
    "evidence_step",
    "life_class",
    "lives",
]


# --------------------------------------------------------------------------------------
# likelihood from running hours, history and vibration evidence
# --------------------------------------------------------------------------------------

#: Default horizon of the failure probability [running hours].
DEFAULT_HORIZON_H = 500.0
#: Upper edges of the classes 1..4 of the failure probability within the horizon
#: (class 5 from 0.5 up); *estimate*, see the module docstring.
PROBABILITY_BANDS: tuple[float, float, float, float] = (0.01, 0.05, 0.20, 0.50)
#: Whole-band RMS ratio to the baseline from which a source anomaly is strong: one step
#: of the ISO severity-grade series (2.8, 4.5, 7.1, 11.2 mm/s: a ratio of about 1.6),
#: i.e. the fault has moved the level by a full grade.
STRONG_RATIO = 1.6
#: The evidence rules, in the order they are tried: (condition, class step).
EVIDENCE_RULES: tuple[tuple[str, int], ...] = (
    (f"source anomaly, whole-band RMS >= {STRONG_RATIO:g} x baseline or zone "
     "Unsatisfactory/Unacceptable", 2),
    ("source anomaly, weaker", 1),
    ("no anomaly, level in zone Unsatisfactory/Unacceptable", 1),
    ("no anomaly, or a rise transmitted from another component", 0),
)
#: Relative standard deviation of the running hours (hour-meter readings and overhaul
#: logs are approximate): *estimate*.
DEFAULT_HOURS_SD = 0.05
#: Monte Carlo samples per judgement and the default seed.
DEFAULT_SAMPLES = 1000
DEFAULT_SEED = 20240512
#: Keys of the ``[engine]`` and ``[reliability]`` config tables.
ENGINE_KEYS: tuple[str, ...] = ("running_hours", "hours_since_overhaul", "hours_sd_fraction")
RELIABILITY_KEYS: tuple[str, ...] = ("horizon_hours", "samples", "seed", "weibull")
WEIBULL_KEYS: tuple[str, ...] = ("shape", "scale_hours", "source")
_ZONE_CD = ("Unsatisfactory", "Unacceptable")


# --------------------------------------------------------------------------------------
# what is read of a diagnosis: protocols, so that risk never imports the diagnosis
# --------------------------------------------------------------------------------------

class RatedAnomaly(AnomalyLike, Protocol):
    """What :func:`evidence_step` reads of an anomaly besides its flag and kind: the
    whole-band RMS ratio to the baseline."""

    @property
    def deviation_ratio(self) -> float: ...


class JudgementLike(Protocol):
    """What is read of one judgement of a diagnosis
    (:class:`enginehealth.inference.diagnosis.judgement.Judgement` is one): a frozen
    dataclass, re-scored with :func:`dataclasses.replace` (``likelihood``, ``risk_score``,
    ``risk_level``, ``risk_label``, ``action``, ``fired_rules``)."""

    __dataclass_fields__: ClassVar[dict[str, Any]]

    @property
    def record(self) -> str: ...

    @property
    def component(self) -> str: ...

    @property
    def vrms_mm_s(self) -> float: ...

    @property
    def zone(self) -> str: ...

    @property
    def impact(self) -> float: ...

    @property
    def likelihood(self) -> float: ...

    @property
    def risk_level(self) -> int: ...

    @property
    def anomaly(self) -> RatedAnomaly: ...

    @property
    def transmitted_from(self) -> str | None: ...

    @property
    def match(self) -> Match | None: ...

    @property
    def failure_mode(self) -> str: ...

    @property
    def action(self) -> str: ...

    @property
    def fired_rules(self) -> tuple[tuple[str, str, float], ...]: ...


class DiagnosisLike(Protocol):
    """What :func:`assess_likelihood` reads of a diagnosis
    (:class:`enginehealth.inference.diagnosis.judgement.Diagnosis` is one): a frozen
    dataclass whose ``judgements`` and ``traces`` are replaced by the re-scored ones."""

    __dataclass_fields__: ClassVar[dict[str, Any]]

    @property
    def judgements(self) -> tuple[JudgementLike, ...]: ...

    @property
    def traces(self) -> Mapping[str, pd.DataFrame]: ...

    @property
    def settings(self) -> InferenceSettings: ...

    @property
    def aligned(self) -> Mapping[str, VibrationRecord]: ...


#: A diagnosis type (:class:`DiagnosisLike`): what :func:`assess_likelihood` is given
#: is what its assessment holds, re-scored.
D = TypeVar("D", bound=DiagnosisLike)
#: A judgement type (:class:`JudgementLike`).
J = TypeVar("J", bound=JudgementLike)


def life_class(probability: Any) -> np.ndarray:
    """Likelihood class 1..5 of failure probabilities by :data:`PROBABILITY_BANDS`
    (an edge value belongs to the upper class)."""
    p = np.asarray(probability, dtype=float)
    return 1 + np.searchsorted(np.asarray(PROBABILITY_BANDS), p, side="right")


def evidence_step(judgement: JudgementLike) -> tuple[int, str]:
    """The class step the vibration evidence of a judgement adds, and why
    (:data:`EVIDENCE_RULES`)."""
    an = judgement.anomaly
    zone_cd = judgement.zone in _ZONE_CD
    if an.flag and judgement.transmitted_from is None:
        ratio = an.deviation_ratio
        kind = {"amplitude": "level", "spread": "spread", "both": "level and spread"}.get(
            an.kind, an.kind)
        what = f"source anomaly ({kind}) against the baseline, RMS x{ratio:.2f}"
        if (math.isfinite(ratio) and ratio >= STRONG_RATIO) or zone_cd:
            why = (f">= {STRONG_RATIO:g}" if math.isfinite(ratio) and ratio >= STRONG_RATIO
                   else f"zone {judgement.zone}")
            return 2, f"{what} ({why}: strong) +2"
        return 1, f"{what} (below {STRONG_RATIO:g}) +1"
    if zone_cd:
        return 1, f"no baseline anomaly but zone {judgement.zone} +1"
    if an.flag:
        return 0, f"rise transmitted from {judgement.transmitted_from} +0"
    return 0, "no anomaly +0"


def lives(history: MaintenanceHistory, component: str, current_hours: float
          ) -> tuple[list[float], list[float], float]:
    """A component's lives from a maintenance history (event meanings:
    :mod:`enginehealth.measurement.history`).

    Parameters
    ----------
    history : MaintenanceHistory
        The validated history.
    component : str
        The component.
    current_hours : float
        The engine's running hours now [h]: the life since the last renewal is running
        and counts as right-censored at its present age.

    Returns
    -------
    failures : list of float
        Lives that ended in failure [h].
    censored : list of float
        Lives ended by a preventive renewal, and the present one [h] (zero-length lives
        are left out).
    last_renewal : float
        Running hours of the last renewal (0 without one) [h].

    Raises
    ------
    InputError
        When ``current_hours`` is below the history's latest event of the component.
    """
    events = history.of(component)
    if events and current_hours < events[-1].running_hours:
        e = events[-1]
        raise InputError(f"{history.source}: line {e.line}: {component} {e.event} at "
                         f"{e.running_hours:g} h is later than the engine's running hours "
                         f"{current_hours:g} h; give --hours at least {e.running_hours:g}")
    start, failed_at = 0.0, None
    failures: list[float] = []
    censored: list[float] = []
    for e in events:
        h = e.running_hours
        if e.event == "failure":
            if h > start:
                failures.append(h - start)
            start, failed_at = h, h
        elif e.event in ("repair", "replacement"):
            if failed_at is not None and h == failed_at:
                continue  # the restoration of that failure
            if h > start:
                censored.append(h - start)
            start = h
    if current_hours > start:
        censored.append(current_hours - start)
    return failures, censored, start


def _config_hours(value: Any, where: str) -> float:
    lo, hi = HOURS_RANGE
    return number(value, where, lo=lo, hi=hi)


@dataclass(frozen=True)
class LifeSettings:
    """What the likelihood is derived from: hours, history, life models, horizon, Monte Carlo.

    Attributes
    ----------
    running_hours : float or None
        Engine running hours now [h] (``--hours``, ``[engine] running_hours``); None if
        not given.
    hours_since_overhaul : dict[str, float]
        Component -> running hours since its last overhaul or renewal [h]
        (``[engine.hours_since_overhaul]``); a component not listed is as old as the
        engine, or as its last renewal in the history.
    hours_sd_fraction : float
        Relative standard deviation of the hours in the Monte Carlo.
    horizon_h : float
        Horizon of the failure probability [running hours].
    weibull : dict[str, WeibullLife]
        Life model per component (defaults, or ``[reliability.weibull.<component>]``).
    history : MaintenanceHistory or None
        The maintenance history, when given.
    samples, seed : int
        Monte Carlo samples per judgement and the seed.
    overrides : dict[str, float]
        Likelihoods set in ``[inference.likelihood]``: they win over the life model.
    source : str
        Where the settings come from (the config file, or ``"defaults"``).
    """

    running_hours: float | None = None
    hours_since_overhaul: dict[str, float] = field(default_factory=dict)
    hours_sd_fraction: float = DEFAULT_HOURS_SD
    horizon_h: float = DEFAULT_HORIZON_H
    weibull: dict[str, WeibullLife] = field(default_factory=lambda: dict(DEFAULT_LIFE))
    history: MaintenanceHistory | None = None
    samples: int = DEFAULT_SAMPLES
    seed: int = DEFAULT_SEED
    overrides: dict[str, float] = field(default_factory=dict)
    source: str = "defaults"

    @property
    def has_hours(self) -> bool:
        """Whether any running hours are known (engine, component or history)."""
        return (self.running_hours is not None or bool(self.hours_since_overhaul)
                or self.history is not None)

    def with_inputs(self, hours: float | None = None,
                    history: MaintenanceHistory | None = None) -> LifeSettings:
        """These settings with ``--hours`` and ``--history`` applied (None keeps the
        config's).

        Raises
        ------
        InputError
            Hours outside 0 .. 1e6 or below an hours-since-overhaul value.
        """
        out = self
        if hours is not None:
            lo, hi = HOURS_RANGE
            if not (isinstance(hours, int | float) and math.isfinite(hours)
                    and lo <= hours <= hi):
                raise InputError(f"--hours: {hours!r} is outside the allowed range "
                                 f"{lo:g} .. {hi:g} h")
            out = replace(out, running_hours=float(hours))
        if history is not None:
            out = replace(out, history=history)
        out.check("--hours" if hours is not None else out.source)
        return out

    def check(self, where: str) -> None:
        """Refuse hours since overhaul above the engine's running hours."""
        if self.running_hours is None:
            return
        for c, h in self.hours_since_overhaul.items():
            if h > self.running_hours:
                raise InputError(f"{where}: engine running hours {self.running_hours:g} h "
                                 f"are below the {c}'s hours since overhaul {h:g} h "
                                 f"([engine.hours_since_overhaul] {c})")

    @classmethod
    def from_config(cls, config: Mapping[str, Any], where: str,
                    overrides: Mapping[str, float] | None = None) -> LifeSettings:
        """Settings from the ``[engine]`` and ``[reliability]`` tables of a config::

            [engine]
            running_hours = 9000              # 0 .. 1e6 h
            hours_sd_fraction = 0.05          # 0 .. 0.5, relative sd of the hours
            [engine.hours_since_overhaul]     # 0 .. 1e6 h per component
            piston = 3000
            [reliability]
            horizon_hours = 500               # 1 .. 1e5 h
            samples = 1000                    # 100 .. 100000 Monte Carlo samples
            seed = 20240512                   # 0 .. 2**32 - 1
            [reliability.weibull.piston]      # replaces the default life model
            shape = 2.5                       # 0.1 .. 20
            scale_hours = 12000               # 1 .. 1e7 h
            source = "fleet records 2019-2024"

        Raises
        ------
        ConfigError
            Unknown keys, wrong types, values out of range (the message names ``where``,
            the key, the value and the range).
        """
        engine = config.get("engine", {})
        rel = config.get("reliability", {})
        for name, table in (("engine", engine), ("reliability", rel)):
            if not isinstance(table, Mapping):
                raise ConfigError(f"{where}: [{name}] must be a table, got "
                                  f"{type(table).__name__} {table!r}")
        check_keys(engine, ENGINE_KEYS, f"{where}: engine")
        check_keys(rel, RELIABILITY_KEYS, f"{where}: reliability")
        hours = (None if "running_hours" not in engine else
                 _config_hours(engine["running_hours"], f"{where}: engine.running_hours"))
        since: dict[str, float] = {}
        table = engine.get("hours_since_overhaul", {})
        tw = f"{where}: engine.hours_since_overhaul"
        if not isinstance(table, Mapping):
            raise ConfigError(f"{tw}: expected a table of component = hours, got "
                              f"{type(table).__name__} {table!r}")
        check_keys(table, COMPONENTS, tw)
        for c, v in table.items():
            since[c] = _config_hours(v, f"{tw}.{c}")
        sd = (DEFAULT_HOURS_SD if "hours_sd_fraction" not in engine else
              number(engine["hours_sd_fraction"], f"{where}: engine.hours_sd_fraction",
                     lo=0.0, hi=0.5))
        horizon = (DEFAULT_HORIZON_H if "horizon_hours" not in rel else
                   number(rel["horizon_hours"], f"{where}: reliability.horizon_hours",
                          lo=1.0, hi=1e5))
        samples, seed = DEFAULT_SAMPLES, DEFAULT_SEED
        for key, lo, hi in (("samples", 100, 100_000), ("seed", 0, 2**32 - 1)):
            if key in rel:
                v = rel[key]
                if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                    raise ConfigError(f"{where}: reliability.{key}: expected an integer in "
                                      f"[{lo}, {hi}], got {v!r}")
                if key == "samples":
                    samples = int(v)
                else:
                    seed = int(v)
        models = dict(DEFAULT_LIFE)
        wt = rel.get("weibull", {})
        ww = f"{where}: reliability.weibull"
        if not isinstance(wt, Mapping):
            raise ConfigError(f"{ww}: expected a table of component tables, got {wt!r}")
        check_keys(wt, COMPONENTS, ww)
        for c, m in wt.items():
            if not isinstance(m, Mapping):
                raise ConfigError(f"{ww}.{c}: expected a table with shape and scale_hours, "
                                  f"got {m!r}")
            check_keys(m, WEIBULL_KEYS, f"{ww}.{c}")
            for key in ("shape", "scale_hours"):
                if key not in m:
                    raise ConfigError(f"{ww}.{c}: missing key {key!r} (a Weibull model "
                                      "needs shape and scale_hours)")
            shape = number(m["shape"], f"{ww}.{c}.shape", lo=0.1, hi=20.0)
            scale = number(m["scale_hours"], f"{ww}.{c}.scale_hours", lo=1.0, hi=1e7)
            text = m.get("source", "")
            if not isinstance(text, str):
                raise ConfigError(f"{ww}.{c}.source: expected a string, got {text!r}")
            models[c] = WeibullLife(shape, scale, f"user config {where}"
                                    + (f": {text}" if text else ""))
        out = cls(running_hours=hours, hours_since_overhaul=since, hours_sd_fraction=sd,
                  horizon_h=horizon, weibull=models, samples=samples, seed=seed,
                  overrides=dict(overrides or {}), source=where)
        try:
            out.check(f"{where}: engine.running_hours")
        except InputError as exc:
            raise ConfigError(str(exc)) from None
        return out

    def component(self, component: str) -> ComponentLife:
        """The resolved life of one component (:class:`ComponentLife`)."""
        model = self.weibull.get(component, DEFAULT_LIFE[component])
        notes: list[str] = []
        now = self.running_hours
        last_renewal = None
        if self.history is not None:
            if now is None:
                now = self.history.last_hours
                notes.append(f"engine hours taken as the history's latest, {now:,.0f} h")
            failures, censored, last_renewal = lives(self.history, component, now)
            model, note = fit_weibull(failures, censored, model,
                                      f"{self.history.source} ({component})")
            notes.append(note)
        if component in self.hours_since_overhaul:
            age: float | None = self.hours_since_overhaul[component]
            notes.append(f"age {age:,.0f} h since overhaul (config)")
        elif last_renewal:
            age = (now or 0.0) - last_renewal
            notes.append(f"age {age:,.0f} h since the renewal at {last_renewal:,.0f} h "
                         "(history)")
        elif now is not None:
            age = now
            notes.append(f"age {age:,.0f} h: the engine's hours (no overhaul recorded)")
        else:
            age = None
        return ComponentLife(component, model, age, "; ".join(notes))


@dataclass(frozen=True)
class ComponentLife:
    """A component's life model and age, resolved from :class:`LifeSettings`.

    Attributes
    ----------
    component : str
        The component.
    model : WeibullLife
        Its life model (default, config or fit).
    age_h : float or None
        Running hours since its last renewal [h]; None when no hours are known.
    note : str
        How the model and age were obtained.
    """

    component: str
    model: WeibullLife
    age_h: float | None
    note: str


@dataclass(frozen=True)
class LikelihoodJudgement:
    """How the likelihood of one (record, component) was reached.

    Attributes
    ----------
    record, component : str
        Which judgement.
    value : float
        The likelihood used (1..5; NaN for a channel that failed its sensor check).
    probability : float
        Failure probability within the horizon given survival to the age (NaN without
        hours).
    life_class : int
        The class of ``probability`` (0 without hours).
    step : int
        The class step of the vibration evidence.
    reason : str
        The rule chain in words (the ``likelihood_reason`` column).
    spread : RiskSpread or None
        The Monte Carlo spread of the risk (None for a channel not judged).
    """

    record: str
    component: str
    value: float
    probability: float
    life_class: int
    step: int
    reason: str
    spread: RiskSpread | None


@dataclass(frozen=True)
class LikelihoodAssessment(Generic[D]):
    """A diagnosis re-scored with the likelihood from life and evidence.

    Attributes
    ----------
    diagnosis : Diagnosis
        The diagnosis given (a :class:`DiagnosisLike`) with each judgement's likelihood,
        risk score, level, label, risk rules and (where the level changed) action
        replaced, and its traces' risk.
    judged : dict[tuple[str, str], LikelihoodJudgement]
        Per (record, component).
    lives : dict[str, ComponentLife]
        Per component judged.
    settings : LifeSettings
        What it was derived from.
    """

    diagnosis: D
    judged: dict[tuple[str, str], LikelihoodJudgement]
    lives: dict[str, ComponentLife]
    settings: LifeSettings


def _term(value: float) -> str:
    return f"{value:g} {LIKELIHOOD_TERMS[int(round(value)) - 1]}"


def _likelihood(j: JudgementLike, life: ComponentLife, settings: LifeSettings
                ) -> tuple[float, float, int, int, str]:
    """(value, probability, class, step, reason) of one judgement."""
    c = j.component
    if c in settings.overrides:
        v = float(settings.overrides[c])
        return v, math.nan, 0, 0, (f"set to {v:g} in [inference.likelihood] of "
                                   f"{settings.source}; life model and evidence not used")
    if life.age_h is None:
        d = DEFAULT_LIKELIHOOD[c].value
        return d, math.nan, 0, 0, (
            f"default {_term(d)}: no running hours or history given (--hours, "
            "[engine] running_hours, [engine.hours_since_overhaul], --history), so neither "
            "the life model nor the vibration evidence is used")
    p = float(life.model.conditional_failure(life.age_h, settings.horizon_h))
    cls = int(life_class(p))
    step, why = evidence_step(j)
    v = float(min(5, cls + step))
    m = life.model
    kind = "fitted" if m.fitted else ("user" if m.source.startswith("user") else "default")
    reason = (f"P(failure within {settings.horizon_h:,.0f} h | {life.age_h:,.0f} h) = "
              f"{100 * p:.2g} % (Weibull shape {m.shape:.2f}, scale {m.scale_h:,.0f} h, "
              f"{kind}) -> {_term(cls)}; {why} -> {_term(v)}")
    return v, p, cls, step, reason


def _likelihood_samples(life: ComponentLife, settings: LifeSettings, step: int,
                        rng: np.random.Generator, n: int) -> np.ndarray:
    """Monte Carlo samples of the likelihood: life-model parameters from their
    log-normal, age with its relative sd, the same evidence step."""
    from enginehealth.inference.risk.reliability import conditional_failure_probability

    shape, scale = life.model.sample(rng, n)
    age = np.maximum(0.0, float(life.age_h or 0.0)
                     * (1.0 + settings.hours_sd_fraction * rng.standard_normal(n)))
    p = conditional_failure_probability(shape, scale, age, settings.horizon_h)
    return np.minimum(5, life_class(p) + step).astype(float)


def _rescored_action(j: JudgementLike, level: int) -> str:
    from enginehealth.inference.risk.matrix import RISK_LEVELS

    if level == j.risk_level:
        return j.action
    if j.failure_mode.startswith(("not matched", "not judged")):  # a withheld verdict
        old = RISK_LEVELS[j.risk_level].action
        tail = j.action[len(old):] if j.action.startswith(old) else " " + j.action
        return RISK_LEVELS[level].action + tail
    return action_for(j.component, j.anomaly, j.transmitted_from, j.match, level)[1]


def _rescored(j: J, value: float) -> tuple[J, int]:
    """A judgement at another likelihood: risk score, level, label, risk rules, action."""
    from enginehealth.inference.risk.matrix import RISK_LEVELS, risk, risk_system

    score_a, level_a = risk(np.array([j.impact]), np.array([value]))
    score, level = float(np.asarray(score_a)[0]), int(np.asarray(level_a)[0])
    fired = [r for r in j.fired_rules if r[0] != "risk"]
    strengths = risk_system().rule_strengths(np.array([j.impact]), np.array([value]))
    fired += [("risk", str(name), float(s)) for name, s in strengths.iloc[0].items()
              if float(s) > 0.0]
    return replace(j, likelihood=value, risk_score=score, risk_level=level,
                   risk_label=RISK_LEVELS[level].label, action=_rescored_action(j, level),
                   fired_rules=tuple(fired)), level


def _stream(seed: int, record: str, component: str) -> np.random.Generator:
    """The judgement's own random stream: independent of the order of judgement."""
    return np.random.default_rng([seed, zlib.crc32(record.encode("utf-8")),
                                  COMPONENTS.index(component)])


def assess_likelihood(diagnosis: D, settings: LifeSettings,
                      level_samples: Mapping[tuple[str, str], Any] | None = None
                      ) -> LikelihoodAssessment[D]:
    """Re-score a diagnosis with the likelihood from life model and vibration evidence,
    and give each judgement's risk its Monte Carlo spread.

    Parameters
    ----------
    diagnosis : Diagnosis
        From :func:`enginehealth.inference.diagnosis.pipeline.diagnose` (what is read of
        it: :class:`DiagnosisLike`).
    settings : LifeSettings
        Hours, history, life models, horizon and Monte Carlo settings.
    level_samples : mapping of (record, component) to array_like, optional
        Samples of the ISO-band level [mm/s] that replace the bootstrap over the
        record's cycles in the impact's Monte Carlo, e.g. the levels the model predicts
        over a fault-severity interval; they are drawn from with replacement
        (``settings.samples`` draws). Finite and >= 0.

    Returns
    -------
    LikelihoodAssessment

    Raises
    ------
    InputError
        A history event later than the engine's running hours.
    """
    from enginehealth.inference.risk.impact import impact
    from enginehealth.inference.risk.matrix import cycle_levels, risk, risk_spread
    from enginehealth.signals.metrics import band_limited

    present = sorted({j.component for j in diagnosis.judgements}, key=COMPONENTS.index)
    life = {c: settings.component(c) for c in present}
    judged: dict[tuple[str, str], LikelihoodJudgement] = {}
    out: list[JudgementLike] = []
    bands: dict[str, dict[str, np.ndarray]] = {}
    n = settings.samples
    for j in diagnosis.judgements:
        key = (j.record, j.component)
        if j.risk_level == 0:  # a channel that failed its sensor check: not judged
            judged[key] = LikelihoodJudgement(j.record, j.component, math.nan, math.nan, 0,
                                              0, "not judged: sensor check failed", None)
            out.append(j)
            continue
        lc = life[j.component]
        value, p, cls, step, reason = _likelihood(j, lc, settings)
        if value == j.likelihood:  # the diagnosis already scored this likelihood
            rescored, level = j, j.risk_level
        else:
            rescored, level = _rescored(j, value)
        out.append(rescored)
        rng = _stream(settings.seed, j.record, j.component)
        record = diagnosis.aligned.get(j.record)
        given = None if level_samples is None else level_samples.get(key)
        if given is not None:
            given = np.asarray(given, dtype=float).ravel()
            if given.size == 0 or not (np.isfinite(given).all() and (given >= 0).all()):
                raise InputError(f"assess_likelihood: level_samples[{key!r}] must be a "
                                 "non-empty array of finite levels >= 0 [mm/s]")
            levels = rng.choice(given, size=n, replace=True)
        elif record is not None and j.component in record.velocity_mm_s:
            if j.record not in bands:
                bands[j.record] = band_limited(record)
            levels = cycle_levels(bands[j.record][j.component], record.samples_per_cycle,
                                  j.vrms_mm_s, rng, n)
        else:
            levels = np.full(n, j.vrms_mm_s)
        imp = np.asarray(impact(levels, zones=diagnosis.settings.zone_table), dtype=float)
        if lc.age_h is None or j.component in settings.overrides:
            like = np.full(n, value)
        else:
            like = _likelihood_samples(lc, settings, step, rng, n)
        spread = risk_spread(imp, like, level, settings.seed)
        judged[key] = LikelihoodJudgement(j.record, j.component, value, p, cls, step,
                                          reason, spread)
    traces = {}
    for name, trace in diagnosis.traces.items():
        t = trace.copy()
        for c in present:
            jk = judged.get((name, c))
            if jk is not None and not math.isfinite(jk.value):
                continue
            if jk is not None:
                value = jk.value
            else:  # a baseline that is not itself judged: its life alone
                value = _likelihood_of_life(life[c], settings, c)
            if value == likelihood_for(c, diagnosis.settings.likelihood):
                continue  # the traces were scored with this likelihood
            imp = t[f"{c}_impact"].to_numpy(dtype=float)
            ok = np.isfinite(imp)
            if not ok.any():
                continue
            score_t, level_t = risk(imp[ok], np.full(int(ok.sum()), value))
            sc = t[f"{c}_risk_score"].to_numpy(dtype=float).copy()
            lv = t[f"{c}_risk_level"].to_numpy().copy()
            sc[ok], lv[ok] = np.asarray(score_t, dtype=float), np.asarray(level_t)
            t[f"{c}_risk_score"], t[f"{c}_risk_level"] = sc, lv
        traces[name] = t
    return LikelihoodAssessment(
        diagnosis=replace(diagnosis, judgements=tuple(out), traces=traces),
        judged=judged, lives=life, settings=settings)


def _likelihood_of_life(life: ComponentLife, settings: LifeSettings, component: str
                        ) -> float:
    """The likelihood a component's life alone gives (no vibration evidence)."""
    if component in settings.overrides:
        return float(settings.overrides[component])
    if life.age_h is None:
        return DEFAULT_LIKELIHOOD[component].value
    return float(life_class(life.model.conditional_failure(life.age_h, settings.horizon_h)))
