"""Fuzzy ISO 10816-3 impact: velocity RMS [mm/s] -> impact 1 (Very Low) .. 5 (Very High).

A one-input Mamdani system defined with scikit-fuzzy membership functions and evaluated
by a vectorised numpy replica of :mod:`skfuzzy.control` (min implication, max
aggregation, centroid defuzzification on the same upsampled universe), so whole arrays
are scored in one call; :meth:`FuzzyImpact.control_system` builds the equivalent
``skfuzzy.control.ControlSystem`` and the tests check the two agree to 1e-9.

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
(matching :func:`enginehealth.inference.zones.zone_of`, where a value equal to a limit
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
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import skfuzzy as fuzz

from enginehealth.errors import InputError
from enginehealth.inference.zones import ZoneTable, get_zone_table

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

#: Elements per evaluation chunk and array (keeps memory bounded and arrays in cache).
_CHUNK_ELEMENTS = 1 << 20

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
# vectorised Mamdani output stage (shared with enginehealth.inference.risk)
# ---------------------------------------------------------------------------------------

def _fuzzify(universe: np.ndarray, mfs: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Membership of each value in each term, shape ``(n_terms, n_values)``.

    The linear interpolation of ``np.interp`` (which ``skfuzzy.interp_membership`` calls)
    with one node search shared by all terms; ``values`` must lie in the universe.
    """
    j = np.clip(np.searchsorted(universe, values, side="right") - 1, 0, universe.size - 2)
    x0 = universe[j]
    frac = (values - x0) / (universe[j + 1] - x0)
    lo = mfs[:, j]
    return lo + (mfs[:, j + 1] - lo) * frac


class _CentroidEngine:
    """Vectorised replica of :mod:`skfuzzy.control`'s output stage for one consequent.

    For each sample, skfuzzy (0.5.0, ``CrispValueCalculator.find_memberships``) clips
    every output term at its rule activation ``c_k``, adds to the universe the points
    where each term crosses its own cut (``_interp_universe_fast``), takes the max of
    the clipped terms on that upsampled universe and defuzzifies by the centroid of the
    piecewise-linear curve through those points (``skfuzzy.defuzzify.centroid``). This
    class computes the same centroid for a whole ``(K, M)`` array of cuts (terms by
    samples):

    * the area and first moment of the curve through the universe nodes are weighted
      sums of ``max_k min(c_k, T_k)`` over the nodes. Where most nodes are shared by
      two or more terms (overlapping terms) the whole curve is built; otherwise the
      contribution of the nodes where only one term is non-zero is, per term, a
      piecewise-linear function of its cut alone, tabulated once and read with one
      ``np.interp``, and only the shared nodes are evaluated;
    * the crossing points of the terms that fired (two per term; a cut of 0 adds only
      nodes) then split the segments they fall in; each split segment's contribution
      is replaced by those of its pieces.

    Inserting a point where the curve is already linear changes nothing, so where this
    crossing search differs from skfuzzy's (only in degenerate cases: a cut of 0 or 1,
    which skfuzzy resolves to nodes) the result is unchanged.

    Terms must be unimodal with strictly monotone flanks (triangles, trapezoids).
    """

    def __init__(self, universe: np.ndarray, mfs: np.ndarray) -> None:
        x = np.asarray(universe, dtype=float)
        T = np.atleast_2d(np.asarray(mfs, dtype=float))
        if x.ndim != 1 or x.size < 2 or np.any(np.diff(x) <= 0):
            raise ValueError("universe must be strictly increasing with >= 2 nodes")
        if T.shape[1] != x.size or T.min() < 0.0 or T.max() > 1.0:
            raise ValueError("membership arrays must match the universe and lie in [0, 1]")
        self.x, self.T = x, T
        K, N = T.shape
        self.n_terms = K
        h = np.diff(x)
        # centroid integrals of a curve through the nodes: area = wa @ y, moment = wm @ y
        wa = np.zeros(N)
        wa[:-1] += 0.5 * h
        wa[1:] += 0.5 * h
        wm = np.zeros(N)
        wm[:-1] += h / 6.0 * (2.0 * x[:-1] + x[1:])
        wm[1:] += h / 6.0 * (x[:-1] + 2.0 * x[1:])
        active = T > 0.0
        shared = active.sum(axis=0) >= 2
        # Lookup tables read as np.interp(4 k + level, XP, FP): term k owns [4k - 1, 4k + 2].
        rise_xp, rise_fp, fall_xp, fall_fp = [], [], [], []
        exc_xp, exc_area, exc_moment = [], [], []
        for k in range(K):
            t = T[k]
            top = np.flatnonzero(t == t.max())
            p1, p2 = top[0], top[-1]
            if np.any(t[p1:p2 + 1] != t.max()) or np.any(np.diff(t[:p1 + 1]) < 0) \
                    or np.any(np.diff(t[p2:]) > 0):
                raise ValueError(f"output term {k} is not unimodal")
            for (tt, xx), xp, fp in ((self._flank(t[:p1 + 1], x[:p1 + 1]), rise_xp, rise_fp),
                                     (self._flank(t[p2:][::-1], x[p2:][::-1]), fall_xp,
                                      fall_fp)):
                xp.append(np.concatenate(([4 * k - 1.0], 4 * k + tt, [4 * k + 2.0])))
                fp.append(np.concatenate(([xx[0]], xx, [xx[-1]])))
            # exclusive nodes of term k: sum_i w_i min(c, t_i) is piecewise linear in c
            own = active[k] & ~shared
            levels = np.unique(np.concatenate(([0.0], t[own], [1.0])))
            mins = np.minimum(levels[:, None], t[own][None, :])
            exc_xp.append(np.concatenate((4 * k + levels, [4 * k + 2.0])))
            exc_area.append(np.concatenate((mins @ wa[own], [(mins @ wa[own])[-1]])))
            exc_moment.append(np.concatenate((mins @ wm[own], [(mins @ wm[own])[-1]])))
        self._rise = (np.concatenate(rise_xp), np.concatenate(rise_fp))
        self._fall = (np.concatenate(fall_xp), np.concatenate(fall_fp))
        self._exc = (np.concatenate(exc_xp), np.concatenate(exc_area),
                     np.concatenate(exc_moment))
        # Dense evaluation (the whole node curve) when most nodes are shared; otherwise
        # the exclusive nodes come from the tables above and only shared nodes are built.
        self._dense = 2 * int(shared.sum()) >= N
        nodes = np.arange(N) if self._dense else np.flatnonzero(shared)
        self._n_nodes = nodes.size
        self._wa, self._wm = wa[nodes], wm[nodes]
        # where each term is non-zero among those nodes: a contiguous range (unimodal)
        self._slices = []
        for k in range(K):
            on = np.flatnonzero(active[k, nodes])
            a, b = (on[0], on[-1] + 1) if on.size else (0, 0)
            self._slices.append((a, b, T[k, nodes[a:b]][:, None]))
        self._support = []
        for k in range(K):
            on = np.flatnonzero(active[k])
            a, b = (on[0], on[-1] + 1) if on.size else (0, 0)
            self._support.append((a, b, T[k, a:b][:, None]))
        # the terms non-zero at each node / at either end of each segment, padded with
        # the dummy term K whose cut is always 0
        self._node_idx, self._node_val, _ = self._table(active, T, T)
        seg_active = active[:, :-1] | active[:, 1:]
        self._seg_idx, self._seg_lo, self._seg_hi = self._table(seg_active, T[:, :-1], T[:, 1:])
        per_sample = 2 * nodes.size + 24 * K
        self.chunk = int(np.clip(_CHUNK_ELEMENTS // per_sample, 256, 8192))
        # the centroid of each term fired alone at 1, computed as a one-column call would
        self._alone = np.array([self._centroid_chunk(np.eye(K)[:, [k]])[0] for k in range(K)])

    @staticmethod
    def _flank(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One monotone flank as (levels, positions) for inverse interpolation, leading
        zeros but the last dropped so that the levels strictly increase."""
        nz = np.flatnonzero(t > 0.0)
        start = max(0, nz[0] - 1) if nz.size else t.size - 1
        t, x = t[start:], x[start:]
        if np.any(np.diff(t) <= 0):
            raise ValueError("output term flanks must be strictly monotone")
        return t, x

    @staticmethod
    def _table(active: np.ndarray, lo: np.ndarray,
               hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per column, the active terms (padded with the dummy K) and their values."""
        K, n = active.shape
        P = max(1, int(active.sum(axis=0).max()))
        idx = np.full((n, P), K, dtype=np.intp)
        vlo, vhi = np.zeros((n, P)), np.zeros((n, P))
        for i in range(n):
            ks = np.flatnonzero(active[:, i])
            idx[i, :ks.size] = ks
            vlo[i, :ks.size] = lo[ks, i]
            vhi[i, :ks.size] = hi[ks, i]
        return idx, vlo, vhi

    def centroid(self, cuts: np.ndarray) -> np.ndarray:
        """Centroid of the aggregated output for each column of ``cuts`` (shape (K, M));
        NaN for a column with no area (no rule fired)."""
        cuts = np.asarray(cuts, dtype=float)
        out = np.empty(cuts.shape[1])
        # Where one term fires fully and no other (an input plateau: most samples of a
        # trace) the centroid is that term's own, known from the constructor.
        full = cuts == 1.0
        alone = full.any(axis=0) & (np.count_nonzero(cuts, axis=0) == 1)
        out[alone] = self._alone[np.argmax(full[:, alone], axis=0)]
        rest = np.flatnonzero(~alone)
        for start in range(0, rest.size, self.chunk):
            cols = rest[start:start + self.chunk]
            out[cols] = self._centroid_chunk(cuts[:, cols])
        return out

    @staticmethod
    def _segments(x1: np.ndarray, x2: np.ndarray, y1: np.ndarray,
                  y2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Area and first moment of the linear pieces (x1, y1) -> (x2, y2)."""
        h = x2 - x1
        return 0.5 * h * (y1 + y2), h / 6.0 * (y1 * (2.0 * x1 + x2) + y2 * (x1 + 2.0 * x2))

    def _centroid_chunk(self, cuts: np.ndarray) -> np.ndarray:
        K, M = cuts.shape
        x = self.x
        cp = np.concatenate([cuts, np.zeros((1, M))], axis=0)  # row K: the dummy term
        # the terms that fired (at most P per sample), as lookup-table arguments
        P = max(1, int(np.count_nonzero(cuts > 0.0, axis=0).max()))
        top = np.argsort(-cuts, axis=0, kind="stable")[:P]
        arg = np.take_along_axis(cuts, top, axis=0) + 4.0 * top
        # 1. curve through the (dense: all, sparse: shared) nodes, term by term
        y = self._clipped_max(cuts, self._n_nodes, self._slices)
        area, moment = self._wa @ y, self._wm @ y
        if not self._dense:  # exclusive nodes: a term that did not fire adds nothing
            xp, fa, fm = self._exc
            area += np.interp(arg, xp, fa).sum(axis=0)
            moment += np.interp(arg, xp, fm).sum(axis=0)
        # 2. crossing points of the terms that fired (rising and falling flank)
        q = np.concatenate([np.interp(arg, *self._rise), np.interp(arg, *self._fall)], axis=0)
        q.sort(axis=0)
        s = np.clip(np.searchsorted(x, q, side="right") - 1, 0, x.size - 2)
        xs, xs1 = x[s], x[s + 1]
        frac = (q - xs) / (xs1 - xs)
        idx, lo, hi = self._seg_idx[s], self._seg_lo[s], self._seg_hi[s]
        yq = np.minimum(np.take_along_axis(cp, idx[..., 0], axis=0),
                        lo[..., 0] + (hi[..., 0] - lo[..., 0]) * frac)
        for p in range(1, idx.shape[-1]):
            np.maximum(yq, np.minimum(np.take_along_axis(cp, idx[..., p], axis=0),
                                      lo[..., p] + (hi[..., p] - lo[..., p]) * frac), out=yq)
        if self._dense:
            ys = np.take_along_axis(y, s, axis=0)
            ys1 = np.take_along_axis(y, s + 1, axis=0)
        else:
            ys, ys1 = self._node_curve(cp, s), self._node_curve(cp, s + 1)
        # 3. replace each split segment by its pieces
        first = np.ones(q.shape, dtype=bool)
        first[1:] = s[1:] != s[:-1]
        last = np.ones(q.shape, dtype=bool)
        last[:-1] = first[1:]
        left_x = np.where(first, xs, np.roll(q, 1, axis=0))
        left_y = np.where(first, ys, np.roll(yq, 1, axis=0))
        a1, m1 = self._segments(left_x, q, left_y, yq)
        a2, m2 = self._segments(q, xs1, yq, ys1)
        a0, m0 = self._segments(xs, xs1, ys, ys1)
        area += a1.sum(0) + np.where(last, a2, 0.0).sum(0) - np.where(first, a0, 0.0).sum(0)
        moment += m1.sum(0) + np.where(last, m2, 0.0).sum(0) - np.where(first, m0, 0.0).sum(0)
        result = np.full(M, np.nan)
        np.divide(moment, area, out=result, where=area > 0.0)
        return result

    def _node_curve(self, cp: np.ndarray, nodes: np.ndarray) -> np.ndarray:
        """The aggregated curve at universe nodes ``nodes`` (an index array (Q, M))."""
        idx, val = self._node_idx[nodes], self._node_val[nodes]
        y = np.minimum(np.take_along_axis(cp, idx[..., 0], axis=0), val[..., 0])
        for p in range(1, idx.shape[-1]):
            np.maximum(y, np.minimum(np.take_along_axis(cp, idx[..., p], axis=0), val[..., p]),
                       out=y)
        return y

    @staticmethod
    def _clipped_max(cuts: np.ndarray, n: int,
                     slices: list[tuple[int, int, np.ndarray]]) -> np.ndarray:
        """``max_k min(c_k, T_k)`` on ``n`` nodes, each term on its own node range."""
        y = np.zeros((n, cuts.shape[1]))
        for k, (a, b, tk) in enumerate(slices):
            part = y[a:b]
            np.maximum(part, np.minimum(cuts[k], tk), out=part)
        return y

    def aggregate(self, cuts: np.ndarray) -> np.ndarray:
        """The aggregated output curve on the universe nodes, shape (N, M), for cuts of
        shape (K, M) (for plots; the centroid also uses the crossing points)."""
        cuts = np.asarray(cuts, dtype=float).reshape(self.n_terms, -1)
        return self._clipped_max(cuts, self.x.size, self._support)


# ---------------------------------------------------------------------------------------
# the impact system
# ---------------------------------------------------------------------------------------

def _checked_array(func: str, name: str, value: Any,
                   valid: Callable[[np.ndarray], np.ndarray], requirement: str) -> np.ndarray:
    """``value`` as a float array; the first value failing ``valid`` is quoted with its
    index and the count of bad values (shared by the impact and risk inputs)."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{func}: {name} must be numeric, got "
                         f"{type(value).__name__} {value!r}") from None
    bad = ~(np.isfinite(v) & valid(v))
    if bad.any():
        flat = np.flatnonzero(bad.ravel())
        raise InputError(
            f"{func}: {name} must be {requirement}, got "
            f"{float(v.ravel()[flat[0]])!r} at index {flat[0]} ({flat.size} bad value(s) of "
            f"{v.size})"
        )
    return v


def _check_vrms(func: str, vrms_mm_s: Any) -> np.ndarray:
    return _checked_array(func, "vrms_mm_s", vrms_mm_s, lambda v: v >= 0.0,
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
        self._in = np.vstack([self.input_mf[a] for a, _ in self.rules])
        self._rule_out = np.array([IMPACT_TERMS.index(c) for _, c in self.rules])
        self._engine = _CentroidEngine(self.output_universe,
                                       np.vstack([self.output_mf[t] for t in IMPACT_TERMS]))

    def __repr__(self) -> str:
        return (f"FuzzyImpact(zones={self.zone_table.name!r}, limits="
                f"{self.zone_table.limits_mm_s}, next grade {self.next_grade_mm_s:g} mm/s)")

    def _strengths(self, v: np.ndarray) -> np.ndarray:
        """Rule firing strengths, shape (n_rules, n), for flat valid inputs (clipped to
        the universe, as skfuzzy.control does)."""
        v = np.clip(v, self.universe_mm_s[0], self.universe_mm_s[-1])
        return _fuzzify(self.universe_mm_s, self._in, v)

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
        v = _check_vrms("impact", vrms_mm_s)
        flat = v.ravel()
        out = np.empty(flat.size)
        step = self._engine.chunk
        for start in range(0, flat.size, step):
            strength = self._strengths(flat[start:start + step])
            cuts = np.zeros((self._engine.n_terms, strength.shape[1]))
            for r, k in enumerate(self._rule_out):  # max aggregation per output term
                np.maximum(cuts[k], strength[r], out=cuts[k])
            out[start:start + step] = self._engine.centroid(cuts)
        # the centroid lies in [1, 5] analytically; clip the last-digit round-off
        np.clip(out, 1.0, 5.0, out=out)
        return out.reshape(v.shape)

    __call__ = evaluate

    def rule_strengths(self, vrms_mm_s: Any) -> pd.DataFrame:
        """Firing strength (0..1) of every rule for each input.

        Returns
        -------
        DataFrame
            One row per input (flattened; index ``vrms_mm_s``), one column per rule,
            named like ``"Good -> Very Low"``.
        """
        v = _check_vrms("rule_strengths", vrms_mm_s).ravel()
        return pd.DataFrame(self._strengths(v).T, columns=list(self.rule_names),
                            index=pd.Index(v, name="vrms_mm_s"))

    def control_system(self) -> ctrl.ControlSystem:
        """The equivalent ``skfuzzy.control.ControlSystem`` (input ``vrms_mm_s``, output
        ``impact``), built from the same universe and membership arrays."""
        from skfuzzy import control as ctrl

        vrms = ctrl.Antecedent(self.universe_mm_s, "vrms_mm_s")
        for name, mf in self.input_mf.items():
            vrms[name] = mf
        out = ctrl.Consequent(self.output_universe, "impact", defuzzify_method="centroid")
        for name, mf in self.output_mf.items():
            out[name] = mf
        rules = [ctrl.Rule(vrms[a], out[c], label=rule_label(a, c)) for a, c in self.rules]
        return ctrl.ControlSystem(rules)

    def evaluate_skfuzzy(self, vrms_mm_s: Any) -> np.ndarray:
        """Reference evaluation with ``skfuzzy.control.ControlSystemSimulation``, one
        sample at a time (slow, about 1-2 ms per sample; for cross-checks and benchmarks)."""
        from skfuzzy import control as ctrl

        v = _check_vrms("evaluate_skfuzzy", vrms_mm_s)
        sim = ctrl.ControlSystemSimulation(self.control_system(), cache=False)
        out = np.empty(v.size)
        for i, value in enumerate(v.ravel()):
            sim.input["vrms_mm_s"] = float(value)
            sim.compute()
            out[i] = sim.output["impact"]
        return out.reshape(v.shape)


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
