"""The one clearance-contact law (``smooth.clearance_contact``) on its own, and in the model.

Expected values come from the law's closed form, worked out by hand:

* ``ramp(a) = (a + sqrt(a^2 + eps^2)) / 2 = eps^2 / (2 (sqrt(a^2 + eps^2) - a))``, so for
  ``a < 0`` it is at most ``eps^2 / (4 |a|)``: a distance ``d`` inside a wall the elastic
  force is below ``k eps^2 / (4 d)``; ``ramp(a) - max(a, 0)`` lies in ``(0, eps / 2]``, so
  the whole law is within ``k eps / 2`` of the exact dead zone;
* its slope ``1 - ramp'(a) = (1 - a / sqrt(a^2 + eps^2)) / 2 ~ eps^2 / (4 a^2)`` for large
  ``a > 0``: in contact the stiffness is ``k`` up to that deficit;
* the potential's derivative (CasADi's derivative of the closed form, and central finite
  differences) is the elastic force; the force is odd and the potential even in ``z``;
* the model's skirt, main-bearing and mesh forces are this law with their own parameters.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from enginehealth.model import smooth
from enginehealth.model.engine import EngineModel
from enginehealth.model.parameters import ParameterSet

PS = ParameterSet.default()
#: the skirt's own numbers: 60 um clearance, 3 % smoothing (1.8 um), oil-film stiffness
GAP = PS["skirt_clearance_m"]
K = PS["skirt_stiffness_n_m"]
C = PS["skirt_damping_n_s_m"]
C_OIL = PS["skirt_oil_damping_n_s_m"]
FRAC = PS["backlash_smoothing"]
HALF, EPS = 0.5 * GAP, FRAC * GAP


def _law() -> ca.Function:
    """(z, z_dot) -> (force, potential, dF/dz, dF/dz_dot, dV/dz) with the skirt's numbers."""
    z, zd = ca.SX.sym("z"), ca.SX.sym("zd")
    law = smooth.clearance_contact(z, zd, GAP, K, C, C_OIL, FRAC)
    return ca.Function("law", [z, zd], [law.force, law.potential, ca.jacobian(law.force, z),
                                        ca.jacobian(law.force, zd),
                                        ca.jacobian(law.potential, z)])


LAW = _law()


def _eval(z: float, zd: float = 0.0) -> list[float]:
    return [float(v) for v in LAW(z, zd)]


def test_parameters_make_a_meaningful_case():
    """The smoothing is a few % of the gap, as the law is meant to be used."""
    assert 0.0 < EPS < 0.1 * HALF


@pytest.mark.parametrize("depth", [3.0, 8.0, 15.0])
def test_force_is_nearly_zero_deep_inside_the_gap(depth):
    """A distance d = depth x eps (or more) inside both walls: |F| <= k eps^2 / (4 d) at
    rest (a difference of two ramps, each below that), and the damping is the oil film's
    alone up to c eps^2 / (2 d^2)."""
    d = depth * EPS
    assert d < HALF
    for z in np.linspace(-(HALF - d), HALF - d, 41):
        force, _, _, damping, _ = _eval(float(z))
        assert abs(force) <= K * EPS ** 2 / (4.0 * d) * (1.0 + 1e-9)
        assert damping == pytest.approx(C_OIL, abs=C * EPS ** 2 / (2.0 * d ** 2))
    assert _eval(0.0)[0] == 0.0  # the centre exactly, by symmetry


@pytest.mark.parametrize("depth", [50.0, 200.0, 1000.0])
def test_slope_is_the_contact_stiffness_outside_the_gap(depth):
    """A distance d past the wall the slope is k (1 - eps^2 / 4 (1 / d^2 - 1 / (2 h + d)^2))
    to leading order (the far wall, 2 h + d away, gives back a little), and the damping
    c + c_oil; on both sides."""
    d = depth * EPS
    for sign in (1.0, -1.0):
        _, _, slope, damping, _ = _eval(sign * (HALF + d))
        deficit = 1.0 - slope / K
        expected = EPS ** 2 / 4.0 * (1.0 / d ** 2 - 1.0 / (2.0 * HALF + d) ** 2)
        assert deficit == pytest.approx(expected, rel=2e-2)
        assert abs(deficit) < 1e-3
        assert damping == pytest.approx(C + C_OIL, rel=EPS ** 2 / d ** 2)


def test_force_is_within_k_eps_over_two_of_the_exact_dead_zone():
    """|F - k (|z| - h)_+ sign z| <= k eps / 2 everywhere, reached at the wall (z = h)."""
    z = np.linspace(-3.0 * HALF, 3.0 * HALF, 2001)
    exact = K * np.sign(z) * np.maximum(np.abs(z) - HALF, 0.0)
    force = np.array([_eval(float(v))[0] for v in z])
    err = np.abs(force - exact)
    assert err.max() <= K * EPS / 2.0 * (1.0 + 1e-9)
    assert _eval(HALF)[0] == pytest.approx(K * EPS / 2.0, rel=EPS / HALF)


def test_potential_derivative_is_the_elastic_force():
    """dV/dz = F(z, 0): CasADi's derivative of the closed-form potential to 1e-12, and
    central differences (step 1e-3 eps: truncation ~ (h/eps)^2 ~ 1e-6) to 1e-5 of k eps."""
    step = 1e-3 * EPS
    for z in np.linspace(-2.0 * HALF, 2.0 * HALF, 37):
        force, _, _, _, dvdz = _eval(float(z))
        assert dvdz == pytest.approx(force, rel=1e-12, abs=1e-12 * K * EPS)
        fd = (_eval(float(z) + step)[1] - _eval(float(z) - step)[1]) / (2.0 * step)
        assert fd == pytest.approx(force, abs=1e-5 * K * EPS)


def test_force_is_odd_and_potential_even():
    """F(-z, -z') = -F(z, z') exactly (the same operations with the two walls swapped);
    V(-z) = V(z) to rounding, V(0) = 0 and V > 0 off the centre."""
    for z in np.linspace(0.0, 2.0 * HALF, 25):
        for zd in (0.0, 0.3, -1.7):
            f_plus, v_plus, *_ = _eval(float(z), zd)
            f_minus, v_minus, *_ = _eval(-float(z), -zd)
            assert f_minus == -f_plus
            assert v_minus == pytest.approx(v_plus, abs=1e-12 * K * GAP ** 2)
            if z > 0:
                assert v_plus > 0.0
    assert _eval(0.0)[1] == pytest.approx(0.0, abs=1e-15 * K * GAP ** 2)


def test_damping_force_is_linear_in_the_rate():
    """At any z the law is elastic + (c D' + c_oil) z': linear in z' with that slope."""
    for z in (0.0, HALF, 2.0 * HALF):
        f0 = _eval(z, 0.0)[0]
        f1, _, _, damping, _ = _eval(z, 0.01)
        assert f1 - f0 == pytest.approx(0.01 * damping, rel=1e-9)


# ----------------------------------------------------------------------------------------
# The model uses this law for the skirt, the main bearing and the gear mesh
# ----------------------------------------------------------------------------------------
def test_model_skirt_bearing_and_mesh_forces_are_the_contact_law():
    """Outputs ``skirt_force_n``, ``bearing_force_n`` and ``mesh_force_n`` at a state with
    every contact engaged equal the law with each part's own clearance, stiffness and
    damping; the mesh with ``delta = r_b1 th_c - 2 r_b1 th_m`` and ``k = k' b``."""
    model = EngineModel()
    y_l, v_l = 0.8 * PS["skirt_clearance_m"], 0.02
    z_j, v_j = -0.9 * PS["bearing_clearance_m"], -0.01
    th_c, w_c, th_m, w_m = 4e-3, 1.5, 1e-3, -0.4
    x = model.state_vector(piston_lateral_m=y_l, piston_lateral_m_s=v_l, journal_m=z_j,
                           journal_m_s=v_j, crank_twist_rad=th_c, crank_rate_rad_s=w_c,
                           cam_twist_rad=th_m, cam_rate_rad_s=w_m)
    p = model.parameter_vector(PS)
    y = np.array(model.outputs(0.0, x, p)).ravel()
    out = {name: y[i] for name, i in model.output_index.items()}
    frac = PS["backlash_smoothing"]
    skirt = smooth.clearance_contact(y_l, v_l, PS["skirt_clearance_m"], PS["skirt_stiffness_n_m"],
                                     PS["skirt_damping_n_s_m"], PS["skirt_oil_damping_n_s_m"],
                                     frac)
    bearing = smooth.clearance_contact(z_j, v_j, PS["bearing_clearance_m"],
                                       PS["bearing_stiffness_n_m"], PS["bearing_damping_n_s_m"],
                                       PS["bearing_oil_damping_n_s_m"], frac)
    r1 = PS["crank_gear_base_radius_m"]
    mesh = smooth.clearance_contact(r1 * th_c - 2 * r1 * th_m, r1 * w_c - 2 * r1 * w_m,
                                    PS["backlash_m"],
                                    PS["mesh_stiffness_per_width_n_m2"] * PS["face_width_m"],
                                    PS["mesh_damping_n_s_m"], PS["oil_squeeze_damping_n_s_m"],
                                    frac)
    for name, law in (("skirt_force_n", skirt), ("bearing_force_n", bearing),
                      ("mesh_force_n", mesh)):
        expected = float(law.force)
        assert abs(expected) > 1.0, name  # really in contact: not a trivial zero
        assert out[name] == pytest.approx(expected, rel=1e-9), name
