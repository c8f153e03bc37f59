"""Smooth forms of one-sided contact and backlash laws.

Hard switches (``if_else``, ``sign``) with a jump in the force or its slope in a
right-hand side can stall CVODES at the switch (casadi/casadi issue #2669).

Contact laws (:func:`contact_ramp`, :func:`dead_zone`, :func:`clearance_contact`) are
*exact outside a blend of half-width* ``eps`` *around the edge*: zero force inside the
clearance (``z <= -eps``), the full contact law ``z`` beyond ``z >= eps``, and between
them a quartic blend whose slope rises 0 -> 1 as the cubic smoothstep ``3 s^2 - 2 s^3``
(``s = (z + eps) / (2 eps)``), so the force is C2 (continuous force, stiffness and
stiffness rate). Nothing acts across the gap but the stated oil-film damping; the
smoothing is a rounding of the edge only, and the results converge as ``eps`` -> 0
(docs/contacts.md). Every law has a closed-form potential, so the energy of the
undamped system can be checked.

:func:`ramp` (the square-root smooth max, an algebraic tail ``eps^2 / (4 |z|)`` below
zero) stays for smooth *kinematic* switches (the combustion start); it is no contact law.
Every function accepts CasADi symbols or floats.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import casadi as ca


def _blend(z: Any, eps: Any) -> Any:
    """Position in the edge blend: ``s = (z + eps) / (2 eps)`` clipped to [0, 1]."""
    return ca.fmin(ca.fmax((z + eps) / (2.0 * eps), 0.0), 1.0)


def contact_ramp(z: Any, eps: Any) -> Any:
    """Compression of a one-sided contact: exactly 0 for ``z <= -eps``, ``z`` for ``z >= eps``.

    In between ``2 eps (s^3 - s^4 / 2)``, ``s = (z + eps) / (2 eps)``: C2, monotone,
    ``contact_ramp(0) = 3 eps / 16``, within ``3 eps / 16`` of ``max(z, 0)`` everywhere.

    Parameters
    ----------
    z : float or casadi.SX
        Overlap of the two bodies [m] (negative: apart).
    eps : float or casadi.SX
        Half-width of the edge blend [m], > 0.
    """
    s = _blend(z, eps)
    return 2.0 * eps * (s ** 3 - 0.5 * s ** 4) + ca.fmax(z - eps, 0.0)


def contact_ramp_slope(z: Any, eps: Any) -> Any:
    """d contact_ramp / dz = ``3 s^2 - 2 s^3`` in [0, 1]: exactly 0 apart, 1 in contact."""
    s = _blend(z, eps)
    return s * s * (3.0 - 2.0 * s)


def contact_ramp_potential(z: Any, eps: Any) -> Any:
    """Integral of :func:`contact_ramp` from -inf (or any z <= -eps) to z [m^2]."""
    s = _blend(z, eps)
    m = ca.fmax(z - eps, 0.0)
    return eps * eps * (s ** 4 - 0.4 * s ** 5) + 0.5 * m * m + eps * m


def ramp(z: Any, eps: Any) -> Any:
    """Smooth max(z, 0): 0.5 (z + sqrt(z^2 + eps^2)); error <= eps/2, at z = 0.

    Not a contact law: its tail ``eps^2 / (4 |z|)`` acts at any distance (use
    :func:`contact_ramp`).
    """
    return 0.5 * (z + ca.sqrt(z * z + eps * eps))


def ramp_slope(z: Any, eps: Any) -> Any:
    """d ramp / dz in [0, 1]: the smooth contact indicator (0 apart, 1 in contact)."""
    return 0.5 * (1.0 + z / ca.sqrt(z * z + eps * eps))


def ramp_potential(z: Any, eps: Any) -> Any:
    """Integral of :func:`ramp` from 0 to z (so that ramp = d/dz of this)."""
    root = ca.sqrt(z * z + eps * eps)
    return 0.25 * (z * z + z * root + eps * eps * ca.asinh(z / eps))


def dead_zone(z: Any, half_gap: Any, eps: Any) -> Any:
    """Backlash: exactly 0 for ``|z| <= half_gap - eps``, ``z -/+ half_gap`` for ``|z| >=
    half_gap + eps``, C2 in between (:func:`contact_ramp` at each wall); odd in z."""
    return contact_ramp(z - half_gap, eps) - contact_ramp(-z - half_gap, eps)


def dead_zone_slope(z: Any, half_gap: Any, eps: Any) -> Any:
    """d dead_zone / dz in [0, 1]: 1 with the teeth in flank contact, exactly 0 in the gap."""
    return contact_ramp_slope(z - half_gap, eps) + contact_ramp_slope(-z - half_gap, eps)


def dead_zone_potential(z: Any, half_gap: Any, eps: Any) -> Any:
    """Integral of :func:`dead_zone` from 0 to z (0 across the gap)."""
    return (contact_ramp_potential(z - half_gap, eps)
            + contact_ramp_potential(-z - half_gap, eps))


class ContactLaw(NamedTuple):
    """Force and potential of a part crossing a clearance (:func:`clearance_contact`)."""

    force: Any
    """Contact force [N] (or a torque, in the units of ``stiffness * z``), odd in ``z``."""
    potential: Any
    """Potential energy of the contact spring [J]: ``d potential / dz`` = its elastic force."""


def squeeze_factor(z: Any, half_gap: Any, eps: Any, film_min: Any) -> Any:
    """Reynolds squeeze-film damping across a clearance, relative to its centre value [-].

    Two parallel walls a film ``h`` apart, approaching at ``h'``, push the oil out with
    the force ``mu b L^3 h' / h^3`` (Reynolds equation for a long parallel strip of land
    ``L`` and length ``b``: Hamrock, Schmid and Jacobson, *Fundamentals of Fluid Film
    Lubrication*, 2nd ed., 2004, squeeze-film chapter; the law of the oil between
    meshing teeth in gear-rattle models: Brancati, Rocca and Russo, Proc. IMechE D 219,
    2005). A part at ``z`` in the clearance has the films ``h = film_min +
    contact_ramp(half_gap -/+ z)`` to the two walls (never below ``film_min``, the
    film at contact: surface roughness); the factor is the mean of ``((half_gap +
    film_min) / h)^3`` over both walls, 1 at the centre, steep near a wall.
    """
    ref = half_gap + film_min
    near = film_min + contact_ramp(half_gap - z, eps)
    far = film_min + contact_ramp(half_gap + z, eps)
    return 0.5 * ((ref / near) ** 3 + (ref / far) ** 3)


def clearance_contact(z: Any, z_dot: Any, gap: Any, stiffness: Any, contact_damping: Any,
                      oil_damping: Any, smoothing: Any, film_min: Any = None) -> ContactLaw:
    """A part that moves freely across a clearance, then meets an oil-filmed wall on each side.

    The law of the piston skirt in its liner, the crank journal in its main bearings and
    the timing-gear teeth in their backlash::

        F = k D(z) + (c D'(z) + c_oil) z'        V = k integral_0^z D

    with ``D`` the dead zone of half-width ``gap / 2`` whose edges are rounded over
    ``+-eps``, ``eps = smoothing * gap`` (:func:`dead_zone`), ``D'`` in [0, 1] the contact
    indicator (:func:`dead_zone_slope`). Inside the clearance (``|z| <= gap / 2 - eps``)
    the elastic force and the contact damping are exactly zero; the only force there is
    the oil film's linear squeeze damping ``c_oil z'`` (an *estimate* of the film's
    viscous resistance, the parameter's source); the contact damping ``c`` acts only in
    contact.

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
        Half-width of the rounded edge as a fraction of ``gap`` [-], below 1/2 (a small
        fraction: halving it must not move the results, docs/contacts.md).

    Returns
    -------
    ContactLaw
        ``force`` [N] and ``potential`` [J].
    """
    half_gap = 0.5 * gap
    eps = smoothing * gap
    engaged = dead_zone_slope(z, half_gap, eps)
    film = oil_damping
    if film_min is not None:
        film = oil_damping * squeeze_factor(z, half_gap, eps, film_min) * (1.0 - engaged)
    force = (stiffness * dead_zone(z, half_gap, eps)
             + (contact_damping * engaged + film) * z_dot)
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
