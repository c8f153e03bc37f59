"""Fuzzy risk matrix: (impact 1..5, likelihood 1..5) -> risk score 1..25 and level 1..5.

The matrix is the source study's (domain notes, section 4; :data:`RISK_MATRIX`). Like
:mod:`enginehealth.inference.risk.impact`, the system is defined with scikit-fuzzy membership
functions and rules and evaluated by :class:`enginehealth.inference.risk.mamdani.MamdaniSystem`,
the vectorised replica of :mod:`skfuzzy.control` (checked against it to 1e-12); this
module defines only the system (terms, rules, level cuts).

Design
------
Inputs: impact and likelihood on ``[1, 5]`` (step 0.01), five triangles each centred on
1..5 (``trimf(k - 1, k, k + 1)`` cut to the universe, so the end terms are shoulders).
They form a partition of unity, so at an integer cell exactly one rule fires, fully.

Rules: one per cell, ``Likelihood i & Impact j -> rank RISK_MATRIX[i-1, j-1]``, 25 in all.
The AND is the algebraic product (``and_func=np.multiply``), not the minimum. With the
minimum, no choice of output terms keeps the score monotone in likelihood, because the
matrix rows are not ordered cell by cell (rank 5 at (L1, I2) exceeds rank 2 at
(L2, I1)): near impact 1.1, lowering likelihood from 2 to 1.95 gives the (L1, I1) and
(L1, I2) rules the *same* small strength 0.05 under min, and the rank-5 rule pulls the
score up (2.42 -> 2.47 with these output terms) although likelihood fell. With the
product, rule strengths are the bilinear weights ``mu_i(L) mu_j(I)`` and the score is
within 0.04 of the bilinear interpolation of the matrix between cells, which is monotone
in each input because the matrix increases along its rows and columns.
``tests/test_risk.py`` checks both statements.

Output: the risk score on ``[0.5, 25.5]`` (step 0.05) with one narrow, singleton-like
trapezoid per rank ``r``: ``trapmf(r - 0.45, r - 0.40, r + 0.40, r + 0.45)``. The terms do
not overlap, each is symmetric about its rank, and its clipped area is almost linear in
its activation, so the centroid is the strength-weighted mean of the firing ranks: at an
integer cell the score is the rank itself (to round-off), and it never leaves [1, 25].

Levels: the score is banded 1-5, 6-11, 12-15, 16-19, 20-25 with the cuts at the
half-integers 5.5, 11.5, 15.5, 19.5 (a cut value belongs to the upper level). A score
within 0.5 of a cell's rank therefore always gets that rank's level.

Uncertainty
-----------
:func:`risk_spread` propagates samples of impact and likelihood (a seeded Monte Carlo,
vectorised through the same system) and reports the level with its spread: the level
of the point judgement, the central 90 % range of the sampled levels
(:data:`SPREAD_QUANTILES`) and the share of samples at the point level, written like
"level 2 (1-3), 80 %". :func:`cycle_levels` gives the impact's input samples: the record's
ISO-band RMS re-estimated on bootstrap resamples of its cycles (the sampling
distribution of the level that the record's own cycle-to-cycle scatter implies).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import skfuzzy as fuzz

from enginehealth.errors import InputError
from enginehealth.inference.risk.impact import IMPACT_TERMS
from enginehealth.inference.risk.likelihood_scale import LIKELIHOOD_TERMS
from enginehealth.inference.risk.mamdani import MamdaniSystem, Rule, Variable, checked_array

if TYPE_CHECKING:  # imported where used: skfuzzy.control pulls in pyplot (0.3 s)
    from skfuzzy import control as ctrl

#: The study's risk matrix: rows likelihood 1 (Rare) .. 5 (Almost Certain), columns
#: impact 1 (Very Low) .. 5 (Very High); entries are ranks 1..25.
RISK_MATRIX: np.ndarray = np.array(
    [
        [1, 5, 10, 15, 20],
        [2, 6, 11, 16, 21],
        [3, 8, 13, 18, 23],
        [4, 9, 14, 19, 24],
        [7, 12, 17, 22, 25],
    ],
    dtype=int,
)
RISK_MATRIX.setflags(write=False)

#: Input universe of impact and likelihood.
SCALE_UNIVERSE = (100 + np.arange(401)) / 100.0
#: Output universe of the risk score: 0.5 .. 25.5 in steps of 0.05.
SCORE_UNIVERSE = (50 + 5 * np.arange(501)) / 100.0
#: Half-widths of the plateau and of the foot of each rank's output term.
TERM_PLATEAU, TERM_FOOT = 0.40, 0.45
#: Score cuts between the levels (the one definition: figures and reports read it here).
LEVEL_CUTS: tuple[float, ...] = (5.5, 11.5, 15.5, 19.5)

__all__ = [
    "LEVEL_CUTS",
    "RISK_LEVELS",
    "SPREAD_QUANTILES",
    "RISK_MATRIX",
    "FuzzyRisk",
    "RiskLevel",
    "RiskSpread",
    "cycle_levels",
    "risk",
    "risk_level",
    "risk_rule_label",
    "risk_spread",
    "risk_system",
]


@dataclass(frozen=True)
class RiskLevel:
    """One level of the risk ladder.

    Attributes
    ----------
    level : int
        1 (lowest) .. 5.
    label : str
        Name of the level.
    score_range : tuple of int
        Matrix ranks in the level (inclusive).
    action : str
        The maintenance action the level calls for.
    """

    level: int
    label: str
    score_range: tuple[int, int]
    action: str


#: The risk levels and their actions (domain notes, section 4).
RISK_LEVELS: dict[int, RiskLevel] = {
    1: RiskLevel(1, "Low", (1, 5), "Monitor performance"),
    2: RiskLevel(2, "Low–Moderate", (6, 11), "Schedule an inspection"),
    3: RiskLevel(3, "Moderate", (12, 15), "Plan corrective maintenance"),
    4: RiskLevel(4, "High", (16, 19), "Act soon: reduce load and repair at the first "
                                      "opportunity"),
    5: RiskLevel(5, "Very High", (20, 25), "Stop the engine and repair"),
}


def risk_rule_label(likelihood: int, impact: int) -> str:
    """Display name of the rule of a cell, e.g.
    ``"Likelihood 2 (Unlikely) & Impact 1 (Very Low) -> 2"``."""
    rank = RISK_MATRIX[likelihood - 1, impact - 1]
    return (f"Likelihood {likelihood} ({LIKELIHOOD_TERMS[likelihood - 1]}) & "
            f"Impact {impact} ({IMPACT_TERMS[impact - 1]}) -> {rank}")


def _check_scale(func: str, name: str, value: Any) -> np.ndarray:
    """A finite array on the 1..5 scale (1e-9 of round-off outside is clipped)."""
    v = checked_array(func, name, value, lambda v: (v >= 1.0 - 1e-9) & (v <= 5.0 + 1e-9),
                       "finite and within the scale [1, 5]")
    return np.clip(v, 1.0, 5.0)


def risk_level(score: Any) -> np.ndarray:
    """Risk level 1..5 of risk scores by the bands 1-5, 6-11, 12-15, 16-19, 20-25.

    Parameters
    ----------
    score : array_like
        Risk score(s) on [1, 25] (finite).

    Returns
    -------
    ndarray of int
        Level per score (cuts at 5.5, 11.5, 15.5, 19.5; a cut value is in the upper level).
    """
    try:
        s = np.asarray(score, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"risk_level: score must be numeric, got {score!r}") from None
    bad = ~(np.isfinite(s) & (s >= 1.0 - 1e-9) & (s <= 25.0 + 1e-9))
    if bad.any():
        first = np.flatnonzero(bad.ravel())[0]
        raise InputError(f"risk_level: score must be finite and within [1, 25], got "
                         f"{float(s.ravel()[first])!r} at index {first}")
    return 1 + np.searchsorted(np.asarray(LEVEL_CUTS), s, side="right")


class FuzzyRisk:
    """The fuzzy risk matrix (see the module docstring for the design).

    Parameters
    ----------
    and_method : {"product", "min"}
        AND of the two antecedents. "product" (default) is the design; "min" is kept
        only to show why it is not used (it breaks monotonicity in likelihood).

    Attributes
    ----------
    universe : ndarray
        Universe of both inputs (1..5).
    impact_mf, likelihood_mf : dict[str, ndarray]
        Input membership arrays on ``universe``.
    score_universe : ndarray
        Output universe (0.5..25.5).
    score_mf : dict[str, ndarray]
        Output membership arrays, keys ``"rank 1"`` .. ``"rank 25"``.
    rule_names : tuple[str, ...]
        One per cell, likelihood-major (L1 I1, L1 I2, ..., L5 I5).
    system : MamdaniSystem
        The engine that evaluates it (inputs ``impact``, ``likelihood``; output
        ``risk_score``; AND = ``and_method``).
    """

    def __init__(self, and_method: str = "product") -> None:
        if and_method not in ("product", "min"):
            raise InputError(f"FuzzyRisk: and_method must be 'product' or 'min', "
                             f"got {and_method!r}")
        self.and_method = and_method
        x = SCALE_UNIVERSE.copy()
        self.universe = x
        tri = [fuzz.trimf(x, [max(1.0, k - 1.0), float(k), min(5.0, k + 1.0)])
               for k in range(1, 6)]
        self.impact_mf = dict(zip(IMPACT_TERMS, tri, strict=True))
        self.likelihood_mf = dict(zip(LIKELIHOOD_TERMS, tri, strict=True))
        self.score_universe = SCORE_UNIVERSE.copy()
        self.score_mf = {
            f"rank {r}": fuzz.trapmf(self.score_universe,
                                     [(100 * r - 45) / 100, (100 * r - 40) / 100,
                                      (100 * r + 40) / 100, (100 * r + 45) / 100])
            for r in range(1, 26)
        }
        self.cells = tuple((li, ii) for li in range(1, 6) for ii in range(1, 6))
        self.rule_names = tuple(risk_rule_label(li, ii) for li, ii in self.cells)
        rules = [Rule((("likelihood", LIKELIHOOD_TERMS[li - 1]), ("impact", IMPACT_TERMS[ii - 1])),
                      f"rank {RISK_MATRIX[li - 1, ii - 1]}", label)
                 for (li, ii), label in zip(self.cells, self.rule_names, strict=True)]
        self.system = MamdaniSystem(
            [Variable("impact", x, self.impact_mf), Variable("likelihood", x, self.likelihood_mf)],
            Variable("risk_score", self.score_universe, self.score_mf),
            rules, and_func=and_method)

    def __repr__(self) -> str:
        return f"FuzzyRisk(and_method={self.and_method!r})"

    def _inputs(self, func: str, impact: Any, likelihood: Any) -> tuple[np.ndarray, ...]:
        i = _check_scale(func, "impact", impact)
        li = _check_scale(func, "likelihood", likelihood)
        i, li = np.broadcast_arrays(i, li)
        return i, li

    def evaluate(self, impact: Any, likelihood: Any) -> tuple[np.ndarray, np.ndarray]:
        """Risk score and level.

        Parameters
        ----------
        impact, likelihood : array_like
            Impact and likelihood on [1, 5]; broadcast against each other.

        Returns
        -------
        score : ndarray of float
            Risk score on [1, 25], the broadcast shape.
        level : ndarray of int
            Risk level 1..5 (:data:`RISK_LEVELS`), same shape.
        """
        score = self.system.evaluate(*self._inputs("risk", impact, likelihood))
        np.clip(score, 1.0, 25.0, out=score)  # analytically inside; clip round-off
        return score, risk_level(score)

    __call__ = evaluate

    def rule_strengths(self, impact: Any, likelihood: Any) -> pd.DataFrame:
        """Firing strength (0..1) of the 25 rules for each (impact, likelihood) pair.

        Returns
        -------
        DataFrame
            One row per (broadcast, flattened) input pair with a (impact, likelihood)
            MultiIndex; one column per rule, named like
            ``"Likelihood 2 (Unlikely) & Impact 1 (Very Low) -> 2"``.
        """
        return self.system.rule_strengths(*self._inputs("rule_strengths", impact, likelihood))

    def control_system(self) -> ctrl.ControlSystem:
        """The equivalent ``skfuzzy.control.ControlSystem`` (inputs ``impact`` and
        ``likelihood``, output ``risk_score``), built from the same arrays."""
        return self.system.control_system()

    def evaluate_skfuzzy(self, impact: Any, likelihood: Any) -> np.ndarray:
        """Reference score with ``skfuzzy.control.ControlSystemSimulation``, one pair at a
        time (slow; for cross-checks and benchmarks). Returns the score only."""
        return self.system.evaluate_skfuzzy(*self._inputs("evaluate_skfuzzy", impact,
                                                          likelihood))


@functools.lru_cache(maxsize=1)
def _system() -> FuzzyRisk:
    return FuzzyRisk()


def risk_system() -> FuzzyRisk:
    """The :class:`FuzzyRisk` that :func:`risk` evaluates (built once and shared: do not
    modify it)."""
    return _system()


def risk(impact: Any, likelihood: Any) -> tuple[np.ndarray, np.ndarray]:
    """Fuzzy risk score and level, vectorised and broadcastable.

    Parameters
    ----------
    impact : array_like
        Impact 1 (Very Low) .. 5 (Very High), e.g. from :func:`impact`.
    likelihood : array_like
        Likelihood 1 (Rare) .. 5 (Almost Certain), e.g. from :func:`likelihood_for`.

    Returns
    -------
    score : ndarray of float
        Risk score 1..25 (the matrix rank at integer cells).
    level : ndarray of int
        Risk level 1..5; see :data:`RISK_LEVELS` for labels and actions.

    Raises
    ------
    InputError
        For NaN, infinite or out-of-scale inputs.
    """
    return _system().evaluate(impact, likelihood)


#: Quantiles of the sampled risk score and level reported as the spread (central 90 %).
SPREAD_QUANTILES: tuple[float, float] = (0.05, 0.95)


@dataclass(frozen=True)
class RiskSpread:
    """The risk of one judgement with its Monte Carlo spread.

    Attributes
    ----------
    level : int
        Risk level of the point judgement (1..5).
    level_low, level_high : int
        Central 90 % range of the sampled levels.
    probability : float
        Share of the samples at ``level`` (0..1).
    score_low, score_high : float
        Central 90 % range of the sampled risk scores (1..25).
    samples : int
        Number of Monte Carlo samples.
    seed : int
        Seed of the run (each judgement draws from its own stream derived from it).
    """

    level: int
    level_low: int
    level_high: int
    probability: float
    score_low: float
    score_high: float
    samples: int
    seed: int

    def text(self) -> str:
        """E.g. ``"level 2 (1-3), 80 %"``: the level, its 90 % range, the share at it."""
        rng = (f"{self.level_low}" if self.level_low == self.level_high
               else f"{self.level_low}-{self.level_high}")
        return f"level {self.level} ({rng}), {100 * self.probability:.0f} %"


def risk_spread(impact_samples: Any, likelihood_samples: Any, level: int, seed: int
                ) -> RiskSpread:
    """The spread of the risk over samples of impact and likelihood.

    Parameters
    ----------
    impact_samples, likelihood_samples : array_like
        Samples on [1, 5] (broadcast against each other; one Monte Carlo draw per
        element).
    level : int
        Risk level of the point judgement (1..5), whose share of the samples is given.
    seed : int
        The seed the samples were drawn with (recorded, not used).

    Returns
    -------
    RiskSpread

    Raises
    ------
    InputError
        For samples off the scale, NaN, or an empty sample.
    """
    score, levels = risk(impact_samples, likelihood_samples)
    score, levels = np.ravel(score), np.ravel(levels)
    if score.size == 0:
        raise InputError("risk_spread: no samples")
    lo, hi = SPREAD_QUANTILES
    q_levels = np.quantile(levels, [lo, hi], method="inverted_cdf")
    q_score = np.quantile(score, [lo, hi])
    return RiskSpread(level=int(level), level_low=int(q_levels[0]), level_high=int(q_levels[1]),
                      probability=float(np.mean(levels == level)),
                      score_low=float(q_score[0]), score_high=float(q_score[1]),
                      samples=int(score.size), seed=int(seed))


def cycle_levels(band_mm_s: Any, samples_per_cycle: int, vrms_mm_s: float,
                 rng: np.random.Generator, n: int) -> np.ndarray:
    """Bootstrap samples of a record's ISO-band RMS level over its cycles [mm/s].

    The record's whole cycles are resampled with replacement ``n`` times; each sample is
    the RMS of the resampled cycles, scaled so that the record's own cycles give
    ``vrms_mm_s`` exactly (the judgement's level; a trailing part cycle is left out of
    the scatter only).

    Parameters
    ----------
    band_mm_s : array_like
        The ISO-band velocity of the record [mm/s].
    samples_per_cycle : int
        Samples per 720-degree cycle.
    vrms_mm_s : float
        The judged level [mm/s].
    rng : numpy.random.Generator
        Seeded generator.
    n : int
        Number of samples.

    Returns
    -------
    ndarray
        ``n`` levels [mm/s]; all equal to ``vrms_mm_s`` for a record of one cycle.
    """
    x = np.asarray(band_mm_s, dtype=float)
    k = x.size // int(samples_per_cycle)
    if k < 2 or not np.isfinite(x).all():
        return np.full(n, float(vrms_mm_s))
    ms = np.mean(x[:k * samples_per_cycle].reshape(k, samples_per_cycle) ** 2, axis=1)
    mean = float(ms.mean())
    if mean <= 0.0:
        return np.full(n, float(vrms_mm_s))
    idx = rng.integers(0, k, size=(n, k))
    return float(vrms_mm_s) * np.sqrt(ms[idx].mean(axis=1) / mean)
