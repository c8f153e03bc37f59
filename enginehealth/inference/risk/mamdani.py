"""A vectorised Mamdani fuzzy engine: the arithmetic of :mod:`skfuzzy.control` on arrays.

Why it exists
-------------
``skfuzzy.control.ControlSystemSimulation`` evaluates one sample at a time (about 2 ms
per sample for the one-input impact system and 24 ms for the 25-rule risk matrix on the
benchmark machine; an array input is accepted but still walks the rule graph in Python
and builds the output curve per sample). The impact and risk traces of a report score
tens of thousands of samples, so this module does the *same arithmetic* on whole arrays:
measured 2,400x (impact) and 9,300x (risk) faster per sample, equal to skfuzzy.control
within 1e-13 (``benchmarks/README.md``, section 2; ``tests/test_impact.py`` and
``tests/test_risk.py`` check >= 1000 random samples each against skfuzzy.control).

What it computes (scikit-fuzzy 0.5.0 semantics)
-----------------------------------------------
A system is a set of input :class:`Variable`\\ s and one output :class:`Variable`, each a
universe with named membership arrays on it (build them with ``skfuzzy.trimf`` /
``skfuzzy.trapmf``), and :class:`Rule`\\ s ``IF a is A AND b is B ... THEN out is C``:

1. fuzzification: each crisp input is clipped to its universe and its membership in a
   term is the linear interpolation of the term's array (``skfuzzy.interp_membership``,
   i.e. ``np.interp``), :func:`fuzzify`;
2. rule firing strength: the AND of the rule's antecedent memberships, the algebraic
   product (``and_func="product"``, ``np.multiply``) or the minimum (``"min"``,
   ``np.fmin``, skfuzzy's default), :meth:`MamdaniSystem.rule_strengths`;
3. implication and aggregation: every output term is cut (min) at the largest strength
   of the rules that conclude it, the cut terms are combined by max;
4. defuzzification: the centroid of the aggregated curve, evaluated on the output
   universe upsampled with the points where each term crosses its own cut, exactly as
   skfuzzy does (:class:`CentroidEngine`). No rule fired -> NaN (skfuzzy raises).

:meth:`MamdaniSystem.control_system` builds the equivalent
``skfuzzy.control.ControlSystem`` from the same arrays, and
:meth:`MamdaniSystem.evaluate_skfuzzy` runs it sample by sample, for cross-checks.

Example
-------
>>> import numpy as np, skfuzzy as fuzz
>>> x = np.linspace(0.0, 10.0, 101)
>>> temp = Variable("temp", x, {"cold": fuzz.trimf(x, [0, 0, 10]),
...                             "hot": fuzz.trimf(x, [0, 10, 10])})
>>> y = np.linspace(0.0, 4.0, 81)
>>> fan = Variable("fan", y, {"slow": fuzz.trimf(y, [0, 1, 2]),
...                           "fast": fuzz.trimf(y, [2, 3, 4])})
>>> system = MamdaniSystem([temp], fan, [Rule((("temp", "cold"),), "slow"),
...                                      Rule((("temp", "hot"),), "fast")])
>>> system.evaluate([0.0, 10.0])
array([1., 3.])
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from enginehealth.errors import InputError

if TYPE_CHECKING:  # imported where used: skfuzzy.control pulls in pyplot (0.3 s)
    from skfuzzy import control as ctrl

#: The AND operators a rule may use: name -> numpy ufunc (as ``skfuzzy.control.Rule``'s
#: ``and_func``).
AND_FUNCS: dict[str, np.ufunc] = {"product": np.multiply, "min": np.fmin}

#: Elements per evaluation chunk and array (keeps memory bounded and arrays in cache).
_CHUNK_ELEMENTS = 1 << 20

__all__ = [
    "AND_FUNCS",
    "CentroidEngine",
    "MamdaniSystem",
    "Rule",
    "Variable",
    "checked_array",
    "fuzzify",
]


def checked_array(func: str, name: str, value: Any,
                  valid: Callable[[np.ndarray], np.ndarray] | None = None,
                  requirement: str = "finite") -> np.ndarray:
    """``value`` as a float array, refused with a clear message if any entry is bad.

    Parameters
    ----------
    func : str
        Name of the public function the value was given to (starts the message).
    name : str
        Name of the argument.
    value : array_like
        The input, any shape.
    valid : callable, optional
        Elementwise test on the float array (True = acceptable); NaN and infinite
        values are always refused. None: finiteness only.
    requirement : str
        What a valid value is, for the message (e.g. ``"a finite velocity RMS >= 0 mm/s"``).

    Returns
    -------
    ndarray
        ``np.asarray(value, dtype=float)``.

    Raises
    ------
    InputError
        For a non-numeric value, or quoting the first bad value with its (flat) index and
        the count of bad values.
    """
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{func}: {name} must be numeric, got "
                         f"{type(value).__name__} {value!r}") from None
    ok = np.isfinite(v)
    if valid is not None:
        ok &= valid(v)
    bad = ~ok
    if bad.any():
        flat = np.flatnonzero(bad.ravel())
        raise InputError(
            f"{func}: {name} must be {requirement}, got "
            f"{float(v.ravel()[flat[0]])!r} at index {flat[0]} ({flat.size} bad value(s) of "
            f"{v.size})"
        )
    return v


def fuzzify(universe: np.ndarray, mfs: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Membership of each value in each term, shape ``(n_terms, n_values)``.

    The linear interpolation of ``np.interp`` (which ``skfuzzy.interp_membership`` calls)
    with one node search shared by all terms.

    Parameters
    ----------
    universe : ndarray, shape (N,)
        Strictly increasing universe nodes.
    mfs : ndarray, shape (n_terms, N)
        Membership arrays on the universe.
    values : ndarray, shape (n_values,)
        Crisp values; they must lie in ``[universe[0], universe[-1]]`` (clip first).

    Returns
    -------
    ndarray, shape (n_terms, n_values)
    """
    j = np.clip(np.searchsorted(universe, values, side="right") - 1, 0, universe.size - 2)
    x0 = universe[j]
    frac = (values - x0) / (universe[j + 1] - x0)
    lo = mfs[:, j]
    return lo + (mfs[:, j + 1] - lo) * frac


class CentroidEngine:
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

    Parameters
    ----------
    universe : array_like, shape (N,)
        Output universe, strictly increasing, >= 2 nodes.
    mfs : array_like, shape (K, N)
        Output term membership arrays in [0, 1]; each unimodal with strictly monotone
        flanks (triangles, trapezoids).

    Attributes
    ----------
    x : ndarray
        The universe.
    T : ndarray
        The term arrays, shape (K, N).
    n_terms : int
        K.
    chunk : int
        Samples per internal evaluation chunk.

    Raises
    ------
    InputError
        For a universe or term arrays that break the requirements above.
    """

    def __init__(self, universe: np.ndarray, mfs: np.ndarray) -> None:
        x = np.asarray(universe, dtype=float)
        T = np.atleast_2d(np.asarray(mfs, dtype=float))
        if x.ndim != 1 or x.size < 2 or np.any(np.diff(x) <= 0):
            raise InputError("CentroidEngine: universe must be strictly increasing with "
                             ">= 2 nodes")
        if T.ndim != 2 or T.shape[1] != x.size or not np.all(np.isfinite(T)) \
                or T.min() < 0.0 or T.max() > 1.0:
            raise InputError("CentroidEngine: membership arrays must match the universe "
                             f"({x.size} nodes) and lie in [0, 1], got shape {T.shape}")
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
                raise InputError(f"CentroidEngine: output term {k} is not unimodal")
            for (tt, xx), xp, fp in ((self._flank(k, t[:p1 + 1], x[:p1 + 1]), rise_xp,
                                      rise_fp),
                                     (self._flank(k, t[p2:][::-1], x[p2:][::-1]), fall_xp,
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

    def __repr__(self) -> str:
        return (f"CentroidEngine({self.n_terms} terms on [{self.x[0]:g}, {self.x[-1]:g}], "
                f"{self.x.size} nodes)")

    @staticmethod
    def _flank(k: int, t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One monotone flank as (levels, positions) for inverse interpolation, leading
        zeros but the last dropped so that the levels strictly increase."""
        nz = np.flatnonzero(t > 0.0)
        start = max(0, nz[0] - 1) if nz.size else t.size - 1
        t, x = t[start:], x[start:]
        if np.any(np.diff(t) <= 0):
            raise InputError(f"CentroidEngine: the flanks of output term {k} must be "
                             "strictly monotone")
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
        """Centroid of the aggregated output for each column of ``cuts``.

        Parameters
        ----------
        cuts : ndarray, shape (K, M)
            Activation (cut level, 0..1) of each output term for each of M samples.

        Returns
        -------
        ndarray, shape (M,)
            The centroid on the output universe; NaN for a column with no area (no rule
            fired).
        """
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
        """The aggregated output curve on the universe nodes (for plots; the centroid
        also uses the crossing points).

        Parameters
        ----------
        cuts : ndarray, shape (K, M) or (K,)
            Activation of each output term.

        Returns
        -------
        ndarray, shape (N, M)
        """
        cuts = np.asarray(cuts, dtype=float).reshape(self.n_terms, -1)
        return self._clipped_max(cuts, self.x.size, self._support)


# ---------------------------------------------------------------------------------------
# the system: variables and rules on top of the output stage
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Variable:
    """A fuzzy variable: a universe and named membership arrays on it.

    Parameters
    ----------
    name : str
        Label (the ``skfuzzy.control`` Antecedent / Consequent label; also the index name
        of :meth:`MamdaniSystem.rule_strengths`).
    universe : array_like, shape (N,)
        Strictly increasing nodes, in the variable's unit.
    terms : mapping of str to array_like
        Term name -> membership array (0..1) on ``universe``, e.g. from
        ``skfuzzy.trimf`` / ``skfuzzy.trapmf``. Copied and made read-only.

    Raises
    ------
    InputError
        For a universe that is not strictly increasing, no terms, or a term array of the
        wrong length or outside [0, 1].
    """

    name: str
    universe: np.ndarray
    terms: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        x = np.array(self.universe, dtype=float)
        if x.ndim != 1 or x.size < 2 or not np.all(np.isfinite(x)) or np.any(np.diff(x) <= 0):
            raise InputError(f"Variable {self.name!r}: universe must be a strictly increasing "
                             f"1-D array of >= 2 finite nodes")
        if not self.terms:
            raise InputError(f"Variable {self.name!r}: no terms")
        x.setflags(write=False)
        terms = {}
        for term, mf in self.terms.items():
            m = np.array(mf, dtype=float)
            if m.shape != x.shape or not np.all(np.isfinite(m)) or m.min() < 0.0 \
                    or m.max() > 1.0:
                raise InputError(f"Variable {self.name!r}: term {term!r} must be {x.size} "
                                 f"membership values in [0, 1] (one per universe node), got "
                                 f"shape {m.shape}")
            m.setflags(write=False)
            terms[str(term)] = m
        object.__setattr__(self, "universe", x)
        object.__setattr__(self, "terms", terms)

    @property
    def term_names(self) -> tuple[str, ...]:
        """The term names, in definition order."""
        return tuple(self.terms)


@dataclass(frozen=True)
class Rule:
    """``IF var_1 is term_1 AND var_2 is term_2 ... THEN output is consequent``.

    Parameters
    ----------
    antecedents : tuple of (variable name, term name)
        The ANDed conditions, at most one per input variable (order as written; the AND
        operators offered are commutative, so it does not change the strength).
    consequent : str
        Output term name.
    label : str, optional
        Display name; default ``"term_1 & term_2 -> consequent"``.
    """

    antecedents: tuple[tuple[str, str], ...]
    consequent: str
    label: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "antecedents",
                           tuple((str(v), str(t)) for v, t in self.antecedents))
        if not self.label:
            object.__setattr__(self, "label", " & ".join(t for _, t in self.antecedents)
                               + f" -> {self.consequent}")


class MamdaniSystem:
    """A Mamdani fuzzy system evaluated on whole arrays (see the module docstring).

    Parameters
    ----------
    inputs : sequence of Variable
        Input variables, in the order :meth:`evaluate` takes them.
    output : Variable
        The output variable; its terms must be unimodal with strictly monotone flanks.
    rules : sequence of Rule
        At least one; every antecedent names an input variable and one of its terms,
        every consequent a term of ``output``.
    and_func : {"min", "product"}
        AND of the antecedents of a rule (default "min", skfuzzy's ``np.fmin``).

    Attributes
    ----------
    inputs : tuple of Variable
    output : Variable
    rules : tuple of Rule
    rule_names : tuple of str
        The rule labels, in rule order.
    engine : CentroidEngine
        The output stage (aggregation and centroid).

    Raises
    ------
    InputError
        For an unknown variable or term, a variable used twice in one rule, duplicate
        input names, no rules, or an unknown ``and_func``.
    """

    def __init__(self, inputs: Sequence[Variable], output: Variable, rules: Sequence[Rule],
                 and_func: str = "min") -> None:
        if and_func not in AND_FUNCS:
            raise InputError(f"MamdaniSystem: and_func must be one of {sorted(AND_FUNCS)}, "
                             f"got {and_func!r}")
        self.inputs = tuple(inputs)
        self.output = output
        self.rules = tuple(rules)
        self.and_func = and_func
        self._and = AND_FUNCS[and_func]
        names = [v.name for v in self.inputs]
        if not self.inputs or len(set(names)) != len(names):
            raise InputError(f"MamdaniSystem: inputs must be one or more variables with "
                             f"distinct names, got {names}")
        if not self.rules:
            raise InputError("MamdaniSystem: no rules")
        pos = {n: i for i, n in enumerate(names)}
        # per input: the term row each rule reads (the extra row n_terms = always 1, for
        # a rule that does not mention that input)
        idx = np.zeros((len(self.inputs), len(self.rules)), dtype=np.intp)
        for i, v in enumerate(self.inputs):
            idx[i] = len(v.terms)
        for r, rule in enumerate(self.rules):
            if not rule.antecedents:
                raise InputError(f"MamdaniSystem: rule {rule.label!r} has no antecedent")
            seen = set()
            for var, term in rule.antecedents:
                if var not in pos:
                    raise InputError(f"MamdaniSystem: rule {rule.label!r} names unknown input "
                                     f"{var!r} (inputs: {names})")
                if var in seen:
                    raise InputError(f"MamdaniSystem: rule {rule.label!r} uses input {var!r} "
                                     "twice")
                seen.add(var)
                v = self.inputs[pos[var]]
                if term not in v.terms:
                    raise InputError(f"MamdaniSystem: rule {rule.label!r}: input {var!r} has "
                                     f"no term {term!r} (terms: {list(v.terms)})")
                idx[pos[var], r] = v.term_names.index(term)
            if rule.consequent not in output.terms:
                raise InputError(f"MamdaniSystem: rule {rule.label!r}: output {output.name!r} "
                                 f"has no term {rule.consequent!r} "
                                 f"(terms: {list(output.terms)})")
        self.rule_names = tuple(rule.label for rule in self.rules)
        # Per input: the membership rows to interpolate, and how rules read them (None:
        # the rows are the rules, in order; then no gather is needed).
        self._fuzz: list[tuple[np.ndarray, np.ndarray | None]] = []
        for i, v in enumerate(self.inputs):
            rows = np.vstack(list(v.terms.values()))
            if np.any(idx[i] == len(v.terms)):
                rows = np.vstack([rows, np.ones(v.universe.size)])
            gather = None if np.array_equal(idx[i], np.arange(rows.shape[0])) else idx[i]
            self._fuzz.append((rows, gather))
        out_names = output.term_names
        self._rule_out = np.array([out_names.index(rule.consequent) for rule in self.rules])
        # one rule per output term: aggregation is a row assignment
        self._one_rule_per_term = np.unique(self._rule_out).size == self._rule_out.size
        self.engine = CentroidEngine(output.universe, np.vstack(list(output.terms.values())))

    def __repr__(self) -> str:
        ins = ", ".join(v.name for v in self.inputs)
        return (f"MamdaniSystem(({ins}) -> {self.output.name}, {len(self.rules)} rules, "
                f"and_func={self.and_func!r})")

    def _prepare(self, func: str, arrays: tuple[Any, ...],
                 clip: bool = True) -> list[np.ndarray]:
        """Checked inputs, broadcast against each other and (``clip``) clipped to their
        universes, as skfuzzy.control clips them."""
        if len(arrays) != len(self.inputs):
            raise InputError(f"{func}: expected {len(self.inputs)} input array(s) "
                             f"({', '.join(v.name for v in self.inputs)}), got {len(arrays)}")
        values = [checked_array(func, v.name, a) for v, a in zip(self.inputs, arrays,
                                                                 strict=True)]
        try:
            values = list(np.broadcast_arrays(*values))
        except ValueError:
            raise InputError(f"{func}: the shapes of the inputs do not broadcast: "
                             f"{[a.shape for a in values]}") from None
        if not clip:
            return values
        return [np.clip(a, v.universe[0], v.universe[-1])
                for v, a in zip(self.inputs, values, strict=True)]

    def _strengths(self, flats: list[np.ndarray]) -> np.ndarray:
        """Rule strengths, shape (n_rules, n), for flat inputs inside their universes."""
        strength = None
        for v, (rows, gather), x in zip(self.inputs, self._fuzz, flats, strict=True):
            m = fuzzify(v.universe, rows, x)
            if gather is not None:
                m = m[gather]
            strength = m if strength is None else self._and(strength, m, out=strength)
        assert strength is not None
        return strength

    def _cuts(self, strength: np.ndarray) -> np.ndarray:
        """Activation of each output term: the max of the strengths of its rules."""
        cuts = np.zeros((self.engine.n_terms, strength.shape[1]))
        if self._one_rule_per_term:  # strengths are >= 0: max with 0 is the strength
            cuts[self._rule_out] = strength
        else:
            for r, k in enumerate(self._rule_out):
                np.maximum(cuts[k], strength[r], out=cuts[k])
        return cuts

    def evaluate(self, *arrays: Any) -> np.ndarray:
        """The crisp (centroid) output for each sample.

        Parameters
        ----------
        *arrays : array_like
            One array per input variable, in the order of ``inputs``, in that variable's
            unit; finite; broadcast against each other; values beyond a universe are
            clipped to it.

        Returns
        -------
        ndarray
            The output in the output variable's unit, the broadcast shape (0-d for
            scalars); NaN where no rule fires.

        Raises
        ------
        InputError
            For a wrong number of arrays, non-numeric or non-finite values, or shapes that
            do not broadcast.
        """
        values = self._prepare("evaluate", arrays)
        shape = values[0].shape
        flats = [a.ravel() for a in values]
        n = flats[0].size
        out = np.empty(n)
        step = self.engine.chunk
        for start in range(0, n, step):
            strength = self._strengths([f[start:start + step] for f in flats])
            out[start:start + step] = self.engine.centroid(self._cuts(strength))
        return out.reshape(shape)

    __call__ = evaluate

    def rule_strengths(self, *arrays: Any) -> pd.DataFrame:
        """Firing strength (0..1) of every rule for each sample.

        Parameters
        ----------
        *arrays : array_like
            As for :meth:`evaluate`.

        Returns
        -------
        DataFrame
            One row per (broadcast, flattened) sample, indexed by the input values as
            given (a MultiIndex for several inputs, level names = variable names); one
            column per rule, named by its label, in rule order.
        """
        given = [a.ravel() for a in self._prepare("rule_strengths", arrays, clip=False)]
        flats = [np.clip(a, v.universe[0], v.universe[-1])
                 for v, a in zip(self.inputs, given, strict=True)]
        if len(given) == 1:
            index: pd.Index = pd.Index(given[0], name=self.inputs[0].name)
        else:
            index = pd.MultiIndex.from_arrays(given, names=[v.name for v in self.inputs])
        return pd.DataFrame(self._strengths(flats).T, columns=list(self.rule_names),
                            index=index)

    def control_system(self) -> ctrl.ControlSystem:
        """The equivalent ``skfuzzy.control.ControlSystem``, built from the same universes,
        membership arrays, rules and AND (centroid defuzzification)."""
        from skfuzzy import control as ctrl

        ante = {}
        for v in self.inputs:
            a = ctrl.Antecedent(v.universe, v.name)
            for term, mf in v.terms.items():
                a[term] = mf
            ante[v.name] = a
        out = ctrl.Consequent(self.output.universe, self.output.name,
                              defuzzify_method="centroid")
        for term, mf in self.output.terms.items():
            out[term] = mf
        rules = []
        for rule in self.rules:
            cond = None
            for var, term in rule.antecedents:
                cond = ante[var][term] if cond is None else cond & ante[var][term]
            rules.append(ctrl.Rule(cond, out[rule.consequent], label=rule.label,
                                   and_func=self._and))
        return ctrl.ControlSystem(rules)

    def evaluate_skfuzzy(self, *arrays: Any) -> np.ndarray:
        """Reference evaluation with ``skfuzzy.control.ControlSystemSimulation``, one
        sample at a time (slow: milliseconds per sample; for cross-checks and benchmarks).

        Parameters
        ----------
        *arrays : array_like
            As for :meth:`evaluate`.

        Returns
        -------
        ndarray
            The output, the broadcast shape.
        """
        from skfuzzy import control as ctrl

        values = self._prepare("evaluate_skfuzzy", arrays)
        sim = ctrl.ControlSystemSimulation(self.control_system(), cache=False)
        flats = [a.ravel() for a in values]
        out = np.empty(flats[0].size)
        for k in range(out.size):
            for v, f in zip(self.inputs, flats, strict=True):
                sim.input[v.name] = float(f[k])
            sim.compute()
            out[k] = sim.output[self.output.name]
        return out.reshape(values[0].shape)
