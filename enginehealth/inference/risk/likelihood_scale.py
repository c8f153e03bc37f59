"""The likelihood scale, 1 (Rare) .. 5 (Almost Certain), and the likelihood a component
has when nothing more is known: its default (:data:`DEFAULT_LIKELIHOOD`, an *estimate*)
or the value ``[inference.likelihood]`` sets (:func:`likelihood_for`).

Its own module because the layers that score with it sit below the one that derives a
likelihood from running hours and evidence (:mod:`enginehealth.inference.risk.likelihood`,
which re-scores a diagnosis): the risk matrix names its terms, the ``[inference]``
settings check against its range and the diagnosis scores with it.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from enginehealth import COMPONENTS
from enginehealth.config import closest
from enginehealth.errors import InputError

#: Likelihood terms, likelihood 1..5.
LIKELIHOOD_TERMS: tuple[str, ...] = ("Rare", "Unlikely", "Possible", "Likely", "Almost Certain")
#: Allowed range of a likelihood value.
LIKELIHOOD_RANGE: tuple[float, float] = (1.0, 5.0)


@dataclass(frozen=True)
class Likelihood:
    """Failure likelihood of one component.

    Attributes
    ----------
    value : float
        Likelihood on the 1 (Rare) .. 5 (Almost Certain) scale; non-integer values
        interpolate between the terms.
    reason : str
        Where the value comes from.
    """

    value: float
    reason: str


#: Default likelihoods (estimates), one per component of ``enginehealth.COMPONENTS``.
DEFAULT_LIKELIHOOD: dict[str, Likelihood] = {
    "piston": Likelihood(1.0, "estimate: piston/ring failures are rare on a well-maintained "
                              "auxiliary diesel run within rating; the source study's risk "
                              "level 1 for every scenario implies Rare"),
    "crankshaft": Likelihood(1.0, "estimate: crankshaft and main-bearing failures are rare "
                                  "with correct assembly torque, end-play checks and "
                                  "lubrication; consistent with the study's level-1 risk"),
    "camshaft": Likelihood(1.0, "estimate: camshaft lobe wear develops slowly and is caught "
                                "at routine overhauls; consistent with the study's level-1 "
                                "risk"),
    "timing_gear": Likelihood(1.0, "estimate: gear-train failures are rare while backlash "
                                   "stays within the service limit (0.14-0.3 mm); consistent "
                                   "with the study's level-1 risk"),
    "valve_train": Likelihood(1.0, "estimate: valve-train faults are rare with valve "
                                   "clearance set at scheduled maintenance; consistent with "
                                   "the study's level-1 risk"),
}
assert tuple(DEFAULT_LIKELIHOOD) == COMPONENTS  # one entry per component, in report order


def _check_component(func: str, component: Any) -> str:
    if not isinstance(component, str) or component not in COMPONENTS:
        hint = closest(component, COMPONENTS) if isinstance(component, str) else ""
        raise InputError(f"{func}: unknown component {component!r}{hint}; "
                         f"components: {', '.join(COMPONENTS)}")
    return component


def _check_value(where: str, value: Any) -> float:
    lo, hi = LIKELIHOOD_RANGE
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{where}: likelihood must be a number in [{lo:g}, {hi:g}], "
                         f"got {value!r}")
    v = float(value)
    if not math.isfinite(v) or not lo <= v <= hi:
        raise InputError(f"{where}: likelihood {value!r} is outside the allowed range "
                         f"[{lo:g}, {hi:g}] (1 Rare .. 5 Almost Certain)")
    return v


def likelihood_for(component: str, overrides: Mapping[str, float] | None = None) -> float:
    """Failure likelihood of a component.

    Parameters
    ----------
    component : str
        One of ``enginehealth.COMPONENTS``.
    overrides : mapping of str to float, optional
        Component -> likelihood (1..5) replacing the defaults (e.g.
        ``InferenceSettings.likelihood``); every key and value is checked.

    Returns
    -------
    float
        Likelihood, 1 (Rare) .. 5 (Almost Certain).

    Raises
    ------
    InputError
        For an unknown component (with a close-name hint) or a value outside 1..5.
    """
    func = "likelihood_for"
    _check_component(func, component)
    if overrides:
        for name, value in overrides.items():
            _check_component(f"{func}: overrides", name)
            _check_value(f"{func}: overrides[{name!r}]", value)
        if component in overrides:
            return float(overrides[component])
    return DEFAULT_LIKELIHOOD[component].value


__all__ = [
    "DEFAULT_LIKELIHOOD",
    "LIKELIHOOD_RANGE",
    "LIKELIHOOD_TERMS",
    "Likelihood",
    "likelihood_for",
]
