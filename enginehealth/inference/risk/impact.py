"""Fuzzy ISO 10816-3 impact: velocity RMS [mm/s] -> impact 1 (Very Low) .. 5 (Very High).

A one-input Mamdani system defined with scikit-fuzzy membership functions and evaluated
by :class:`enginehealth.inference.risk.mamdani.MamdaniSystem`, the vectorised replica of
:mod:`skfuzzy.control` (min implication, max aggregation, centroid defuzzification on the
same upsampled universe), so whole arrays are scored in one call; this module defines
only the system (terms, rules, limits). :meth:`FuzzyImpact.control_system` builds the
equivalent ``skfuzzy.control.ControlSystem`` and the tests check the two agree to 1e-12.

Input terms (zone table limits ``L1 < L2 < L3`` = A/B, B/C, C/D, next severity grade
``G``, transition width ``w`` = 10 % by default; all built with ``skfuzzy.trapmf``)::

    Good            trap(0,   0,   t1,  L1)     t1 = max(0,  (1 - w) L1)
    Satisfactory    trap(t1,  L1,  t2,  L2)     t2 = max(L1, (1 - w) L2)
    Unsatisfactory  trap(t2,  L2,  t3,  L3)     t3 = max(L2, (1 - w) L3)
    Unacceptable    trap(t3,  L3,  L3,  G)      zone D at its lower limit
    Severe          trap(L3,  G,   U,   U)      zone D at and beyond the next grade

with the input universe ``[0, U]``, ``U = 1.25 G`` (14 mm/s for the default table);
larger inputs are clipped to ``U``, where the impact is 5. Each transition lies in the
``w`` just *below* a limit, so the upper zone's term is fully true at the limit itself
(matching :func:`enginehealth.inference.risk.zones.zone_of`, where a value equal to a limit
belongs to the upper zone) and the impact starts to rise as a limit is approached. The
terms form a partition of unity: at most two neighbours are non-zero and they sum to 1.
Zone D is split in two so that the impact rises from High at ``L3`` to Very High at
``G`` (11.2 mm/s for the default table) across the zone.

Rules (one per input term)::

    Good -> Very Low, Satisfactory -> Low, Unsatisfactory -> Moderate,
    Unacceptable -> High, Severe -> Very High

Output terms and defuzzification: five triangles ``trimf(k - 1, k, k + 1)`` centred on
``k = 1..5`` on the output universe ``[0, 6]`` (step 0.05). The universe extends one unit
beyond 1..5 so that Very Low and Very High are whole symmetric triangles: when only one
term fires, the centroid is exactly its centre, so well inside Good the impact is 1.0
(the source study's steady 1) and beyond ``G`` it is 5.0. A Very Low shoulder on
``[1, 2]`` would defuzzify to 4/3 instead. No combination of firing terms can move the
centroid outside ``[1, 5]`` (mass left of 1 only comes from the Very Low triangle, whose
mirror image right of 1 is always present), so scores stay on the 1..5 scale. Key
values for the default table: 1.0 up to 2.07 mm/s, 2.0 at 2.3-4.05, 3.0 at 4.5-6.39,
4.0 at 7.1, 5.0 from 11.2 mm/s.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import skfuzzy as fuzz

from enginehealth.errors import InputError
from enginehealth.inference.risk.mamdani import MamdaniSystem, Rule, Variable, checked_array
from enginehealth.inference.risk.zones import ZoneTable, get_zone_table

if TYPE_CHECKING:  # imported where used: skfuzzy.control pulls in pyplot (0.3 s)
    from skfuzzy import control as ctrl

#: Output terms of the impact scale, impact 1..5.
IMPACT_TERMS: tuple[str, ...] = ("Very Low", "Low", "Moderate", "High", "Very High")
#: Input terms: the four ISO zones, zone D split at the next severity grade.
VELOCITY_TERMS: tuple[str, ...] = (
    "Good", "Satisfactory", "Unsatisfactory", "Unacceptable", "Severe",
)
#: The rules, as (input term, output term).
IMPACT_RULES: tuple[tuple[str, str], ...] = tuple(zip(VELOCITY_TERMS, IMPACT_TERMS, strict=True))
#: Default width of each transition, as a fraction of the limit it leads up to.
DEFAULT_TRANSITION = 0.10
#: The input universe ends at this multiple of the next severity grade.
UNIVERSE_FACTOR = 1.25
#: Input universe step [mm/s] (the term breakpoints are added as extra nodes).
VELOCITY_STEP_MM_S = 0.01
#: Output universe: 0..6 in steps of 0.05.
IMPACT_UNIVERSE = np.arange(121) / 20.0

__all__ = [
    "DEFAULT_TRANSITION",
    "IMPACT_RULES",
    "IMPACT_TERMS",
    "IMPACT_UNIVERSE",
    "VELOCITY_TERMS",
    "FuzzyImpact",
    "impact",
    "impact_system",
    "rule_label",
]


def rule_label(antecedent: str, consequent: str) -> str:
    """The display name of a rule, e.g. ``"Good -> Very Low"``."""
    return f"{antecedent} -> {consequent}"


# ---------------------------------------------------------------------------------------
# the impact system
# ---------------------------------------------------------------------------------------

def _check_vrms(func: str, vrms_mm_s: Any) -> np.ndarray:
    return checked_array(func, "vrms_mm_s", vrms_mm_s, lambda v: v >= 0.0,
                          "a finite velocity RMS >= 0 mm/s")


class FuzzyImpact:
    """Mamdani impact system for one zone table (see the module docstring for the design).

    Parameters
    ----------
    zones : ZoneTable or str or None
        Zone table or preset name; None selects the default (group 2, flexible).
    transition : float
        Width of each fuzzy transition below a limit, as a fraction of that limit,
        0 < transition < 1 (default 0.10); clipped so it never reaches below the
        previous limit.

    Attributes
    ----------
    zone_table : ZoneTable
    breakpoints_mm_s : dict[str, tuple[float, float, float, float]]
        ``trapmf`` parameters of each input term [mm/s].
    universe_mm_s : ndarray
        Input universe [mm/s].
    input_mf : dict[str, ndarray]
        Input membership arrays on ``universe_mm_s``.
    output_universe : ndarray
        Output universe (impact, 0..6).
    output_mf : dict[str, ndarray]
        Output membership arrays on ``output_universe``.
    rule_names : tuple[str, ...]
        ``"<input term> -> <output term>"``, in rule order.
    system : MamdaniSystem
        The engine that evaluates it (input ``vrms_mm_s``, output ``impact``).
    """

    def __init__(self, zones: ZoneTable | str | None = None,
                 transition: float = DEFAULT_TRANSITION) -> None:
        self.zone_table = get_zone_table(zones)
        if isinstance(transition, bool) or not isinstance(transition, int | float) \
                or not 0.0 < transition < 1.0:
            raise InputError(f"FuzzyImpact: transition must be a fraction in (0, 1), "
                             f"got {transition!r}")
        self.transition = float(transition)
        L1, L2, L3 = self.zone_table.limits_mm_s
        G = self.zone_table.next_grade_mm_s
        U = UNIVERSE_FACTOR * G
        w = self.transition
        t1 = max(0.0, (1.0 - w) * L1)
        t2 = max(L1, (1.0 - w) * L2)
        t3 = max(L2, (1.0 - w) * L3)
        self.next_grade_mm_s = G
        self.breakpoints_mm_s: dict[str, tuple[float, float, float, float]] = {
            "Good": (0.0, 0.0, t1, L1),
            "Satisfactory": (t1, L1, t2, L2),
            "Unsatisfactory": (t2, L2, t3, L3),
            "Unacceptable": (t3, L3, L3, G),
            "Severe": (L3, G, U, U),
        }
        knots = np.unique([p for bp in self.breakpoints_mm_s.values() for p in bp])
        grid = np.arange(int(np.ceil(U / VELOCITY_STEP_MM_S)) + 1) * VELOCITY_STEP_MM_S
        grid = grid[grid < U]
        near = np.min(np.abs(grid[:, None] - knots[None, :]), axis=1) < 1e-6 * VELOCITY_STEP_MM_S
        self.universe_mm_s = np.union1d(grid[~near], knots)
        self.input_mf = {name: fuzz.trapmf(self.universe_mm_s, list(bp))
                         for name, bp in self.breakpoints_mm_s.items()}
        self.output_universe = IMPACT_UNIVERSE.copy()
        self.output_mf = {name: fuzz.trimf(self.output_universe, [k, k + 1.0, k + 2.0])
                          for k, name in enumerate(IMPACT_TERMS)}
        self.rules = IMPACT_RULES
        self.rule_names = tuple(rule_label(a, c) for a, c in self.rules)
        self.system = MamdaniSystem(
            [Variable("vrms_mm_s", self.universe_mm_s, self.input_mf)],
            Variable("impact", self.output_universe, self.output_mf),
            [Rule((("vrms_mm_s", a),), c, label) for (a, c), label
             in zip(self.rules, self.rule_names, strict=True)],
        )

    def __repr__(self) -> str:
        return (f"FuzzyImpact(zones={self.zone_table.name!r}, limits="
                f"{self.zone_table.limits_mm_s}, next grade {self.next_grade_mm_s:g} mm/s)")

    def evaluate(self, vrms_mm_s: Any) -> np.ndarray:
        """Impact 1..5 of each velocity RMS.

        Parameters
        ----------
        vrms_mm_s : array_like
            Velocity RMS [mm/s], finite, >= 0; values beyond the universe are clipped.

        Returns
        -------
        ndarray
            Impact [-], same shape as the input (0-d for a scalar).
        """
        out = self.system.evaluate(_check_vrms("impact", vrms_mm_s))
        # the centroid lies in [1, 5] analytically; clip the last-digit round-off
        np.clip(out, 1.0, 5.0, out=out)
        return out

    __call__ = evaluate

    def rule_strengths(self, vrms_mm_s: Any) -> pd.DataFrame:
        """Firing strength (0..1) of every rule for each input.

        Returns
        -------
        DataFrame
            One row per input (flattened; index ``vrms_mm_s``), one column per rule,
            named like ``"Good -> Very Low"``.
        """
        return self.system.rule_strengths(_check_vrms("rule_strengths", vrms_mm_s).ravel())

    def control_system(self) -> ctrl.ControlSystem:
        """The equivalent ``skfuzzy.control.ControlSystem`` (input ``vrms_mm_s``, output
        ``impact``), built from the same universe and membership arrays."""
        return self.system.control_system()

    def evaluate_skfuzzy(self, vrms_mm_s: Any) -> np.ndarray:
        """Reference evaluation with ``skfuzzy.control.ControlSystemSimulation``, one
        sample at a time (slow, about 1-2 ms per sample; for cross-checks and benchmarks)."""
        return self.system.evaluate_skfuzzy(_check_vrms("evaluate_skfuzzy", vrms_mm_s))


@functools.lru_cache(maxsize=16)
def _system(table: ZoneTable) -> FuzzyImpact:
    return FuzzyImpact(table)


def impact_system(zones: ZoneTable | str | None = None) -> FuzzyImpact:
    """The :class:`FuzzyImpact` that :func:`impact` evaluates for a zone table (built once
    per table and shared: do not modify it)."""
    return _system(get_zone_table(zones))


def impact(vrms_mm_s: Any, zones: ZoneTable | str | None = None) -> np.ndarray:
    """Fuzzy ISO 10816-3 impact of velocity RMS values, vectorised.

    Parameters
    ----------
    vrms_mm_s : array_like
        Velocity RMS [mm/s], finite, >= 0 (any shape).
    zones : ZoneTable or str or None
        Zone table or preset name; None selects the default (group 2, flexible). The
        fuzzy system is built once per table and cached.

    Returns
    -------
    ndarray
        Impact 1 (Very Low) .. 5 (Very High) [-], same shape as the input.

    Raises
    ------
    InputError
        For NaN, infinite or negative RMS values.
    ConfigError
        For an unknown zone table name.
    """
    return _system(get_zone_table(zones)).evaluate(vrms_mm_s)
