"""Smooth (C-infinity) forms of one-sided contact and backlash laws.

Hard switches (``if_else``, ``sign``, ``fmax``) in a right-hand side can stall CVODES at
the switch (casadi/casadi issue #2669). Each law below tends to its exact, non-smooth
limit as the width ``eps`` -> 0 and has a closed-form potential, so the energy of the
undamped system can be checked. Every function accepts CasADi symbols or floats.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import casadi as ca


def ramp(z: Any, eps: Any) -> Any:
    """Smooth max(z, 0): 0.5 (z + sqrt(z^2 + eps^2)); error <= eps/2, at z = 0."""
    return 0.5 * (z + ca.sqrt(z * z + eps * eps))


def ramp_slope(z: Any, eps: Any) -> Any:
    """d ramp / dz in [0, 1]: the smooth contact indicator (0 apart, 1 in contact)."""
    return 0.5 * (1.0 + z / ca.sqrt(z * z + eps * eps))


def ramp_potential(z: Any, eps: Any) -> Any:
    """Integral of :func:`ramp` from 0 to z (so that ramp = d/dz of this)."""
    root = ca.sqrt(z * z + eps * eps)
    return 0.25 * (z * z + z * root + eps * eps * ca.asinh(z / eps))


def dead_zone(z: Any, half_gap: Any, eps: Any) -> Any:
    """Smooth backlash: 0 inside |z| < half_gap, z -/+ half_gap outside; odd in z."""
    return ramp(z - half_gap, eps) - ramp(-z - half_gap, eps)


def dead_zone_slope(z: Any, half_gap: Any, eps: Any) -> Any:
    """d dead_zone / dz in [0, 1]: 1 with the teeth in flank contact, 0 inside the gap."""
    return ramp_slope(z - half_gap, eps) + ramp_slope(-z - half_gap, eps)


def dead_zone_potential(z: Any, half_gap: Any, eps: Any) -> Any:
    """Integral of :func:`dead_zone` from 0 to z."""
    return (ramp_potential(z - half_gap, eps) - ramp_potential(-half_gap, eps)
            + ramp_potential(-z - half_gap, eps) - ramp_potential(-half_gap, eps))


class ContactLaw(NamedTuple):
    """Force and potential of a part crossing a clearance (:func:`clearance_contact`)."""

    force: Any
    """Contact force [N] (or a torque, in the units of ``stiffness * z``), odd in ``z``."""
    potential: Any
    """Potential energy of the contact spring [J]: ``d potential / dz`` = its elastic force."""


def clearance_contact(z: Any, z_dot: Any, gap: Any, stiffness: Any, contact_damping: Any,
                      oil_damping: Any, smoothing: Any) -> ContactLaw:
    """A part that moves freely across a clearance, then meets an oil-filmed wall on each side.

    The law of the piston skirt in its liner, the crank journal in its main bearings and
    the timing-gear teeth in their backlash::

        F = k D(z) + (c D'(z) + c_oil) z'        V = k integral_0^z D

    with ``D`` the smooth dead zone of half-width ``gap / 2`` and width ``eps =
    smoothing * gap`` (:func:`dead_zone`), ``D'`` in [0, 1] the contact indicator
    (:func:`dead_zone_slope`): the contact damping ``c`` acts only in contact, the oil
    film ``c_oil`` everywhere.

    Parameters
    ----------
    z, z_dot : float or casadi.SX
        Displacement from the centre of the clearance [m] and its rate [m/s].
    gap : float or casadi.SX
        Total clearance (both sides together) [m].
    stiffness : float or casadi.SX
        Contact (oil-film or tooth) stiffness ``k`` once the clearance is taken up [N/m].
    contact_damping : float or casadi.SX
        Damping ``c`` in contact [N s/m].
    oil_damping : float or casadi.SX
        Damping ``c_oil`` of the oil in the gap, everywhere [N s/m].
    smoothing : float or casadi.SX
        Width of the smooth transition as a fraction of ``gap`` [-] (a few %).

    Returns
    -------
    ContactLaw
        ``force`` [N] and ``potential`` [J].
    """
    half_gap = 0.5 * gap
    eps = smoothing * gap
    force = (stiffness * dead_zone(z, half_gap, eps)
             + (contact_damping * dead_zone_slope(z, half_gap, eps) + oil_damping) * z_dot)
    return ContactLaw(force, stiffness * dead_zone_potential(z, half_gap, eps))


def logistic(z: Any) -> Any:
    """Smooth step 1 / (1 + exp(-z)), written with tanh to avoid overflow."""
    return 0.5 * (1.0 + ca.tanh(0.5 * z))


def periodic_pulse(angle: Any, centre: Any, width: Any, period_turns: float) -> Any:
    """A smooth pulse of height 1 and standard deviation ``width`` [rad] at ``centre``.

    Periodic in ``angle`` with period ``period_turns`` x 2 pi (2 for the 720-degree cycle),
    written as a von Mises bump so that no modulo (and no switch) is needed.
    """
    k = 1.0 / period_turns
    kappa = 1.0 / (k * width) ** 2
    return ca.exp(kappa * (ca.cos(k * (angle - centre)) - 1.0))


def periodic_window(angle: Any, start: Any, end: Any, sharpness: Any,
                    period_turns: float) -> Any:
    """Smooth indicator of ``start < angle < end`` (mod period), edges about 1/sharpness rad."""
    k = 1.0 / period_turns
    centre = 0.5 * (start + end)
    half = 0.5 * (end - start)
    # inside when cos(k (angle - centre)) > cos(k half); scale so the edge slope ~ sharpness
    edge_slope = k * ca.sin(k * half) + 1e-12
    return logistic(sharpness / edge_slope
                    * (ca.cos(k * (angle - centre)) - ca.cos(k * half)))
