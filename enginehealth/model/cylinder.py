"""Crank-slider kinematics and cylinder pressure over the true 720-degree cycle.

Crank angle ``phi`` [rad] counts from firing TDC; the four-stroke cycle is 4 pi
(expansion 0..pi, exhaust pi..2pi, intake 2pi..3pi, compression 3pi..4pi). All
functions take CasADi symbols (or floats) and SI parameters.

Cycle-to-cycle combustion scatter (:func:`cycle_scatter`): every cycle burns a little
more or less fuel and starts burning a little earlier or later, as every real diesel
does (Heywood, *Internal Combustion Engine Fundamentals*, 2nd ed., McGraw-Hill 2018,
ch. 9, cyclic variability: COV of IMEP typically 1-3 %, diesels below spark-ignition
engines). The per-cycle values are seeded draws held in ``p``; with zero CoV and zero
timing spread the pressure is bit for bit that of the engine without scatter.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import casadi as ca

from enginehealth.cycle import CYCLE_DEG
from enginehealth.model.smooth import logistic, ramp

DEG = math.pi / 180.0


def piston_position(phi: Any, r: Any, l_rod: Any) -> Any:
    """Exact piston distance from TDC [m].

    ``r (1 - cos phi) + l (1 - sqrt(1 - lambda^2 sin^2 phi))``.
    """
    lam = r / l_rod
    return r * (1.0 - ca.cos(phi)) + l_rod * (1.0 - ca.sqrt(1.0 - (lam * ca.sin(phi)) ** 2))


def torque_arm(phi: Any, r: Any, l_rod: Any) -> Any:
    """Crank-slider factor d(piston position)/d(phi) [m/rad]: torque = axial force x this.

    Exactly ``r (sin phi + lambda sin 2 phi / (2 sqrt(1 - lambda^2 sin^2 phi)))``; the
    source paper's ``T_c = F_p r`` keeps only the amplitude ``r``.
    """
    lam = r / l_rod
    return r * (ca.sin(phi)
                + lam * ca.sin(2.0 * phi) / (2.0 * ca.sqrt(1.0 - (lam * ca.sin(phi)) ** 2)))


def rod_angle_tangent(phi: Any, r: Any, l_rod: Any) -> Any:
    """tan(beta) of the con-rod angle: lambda sin phi / sqrt(1 - lambda^2 sin^2 phi) [-].

    The rod force times this is the side (thrust) force on the piston; its sign change
    near the dead centres is the thrust reversal that makes a loose piston slap.
    """
    lam = r / l_rod
    return lam * ca.sin(phi) / ca.sqrt(1.0 - (lam * ca.sin(phi)) ** 2)


def reciprocating_inertia_force(phi: Any, omega: Any, m_rec: Any, r: Any, l_rod: Any) -> Any:
    """d'Alembert force of the reciprocating mass along the bore, towards BDC positive [N].

    ``-m_rec r omega^2 (cos phi + lambda cos 2 phi)`` (second-order expansion of the
    exact crank-slider acceleration, as in domain.md §1).
    """
    lam = r / l_rod
    return -m_rec * r * omega ** 2 * (ca.cos(phi) + lam * ca.cos(2.0 * phi))


def wiebe(theta: Any, start: Any, duration: Any, a: Any, m: Any) -> Any:
    """Mass fraction burned 1 - exp(-a ((theta - start)/duration)^(m+1)), smooth at the start."""
    z = ramp((theta - start) / duration, 1e-3)
    return 1.0 - ca.exp(-a * z ** (m + 1.0))


def cycle_angle(phi: Any) -> Any:
    """Map crank angle phi >= -2 pi to theta in [-2 pi, 2 pi) (0 = firing TDC)."""
    return ca.fmod(phi + 6.0 * math.pi, 4.0 * math.pi) - 2.0 * math.pi


#: Speed at which the burn durations are given [rev/min] (maximum-torque speed).
REFERENCE_RPM = 1600.0
#: Rated speed [rev/min] (datasheet: 6.3 kW at 2200 rpm).
RATED_RPM = 2200.0


def full_load_fuel_factor(rpm: Any, pv: dict[str, Any]) -> Any:
    """Full-load fuel per cycle relative to that at maximum-torque speed [-].

    1 at :data:`REFERENCE_RPM` (1600 rpm), falling linearly with the speed difference
    either way, to ``rated_speed_fuel_fraction`` at :data:`RATED_RPM` (2200 rpm) and by
    the same amount 600 rpm below (never below 0): the full-load fuel-limit curve of a
    governed diesel, which peaks at the maximum-torque speed (the datasheet gives the
    maximum torque at 1600 rpm, so the brake torque must fall on both sides; the slope
    below 1600 rpm is an *estimate*, the same as above it, as no datasheet point exists
    there). ``rpm`` is a parameter of a run, not a state, so the kink at 1600 rpm is no
    switch in time for the integrator.
    """
    off = ca.fabs(rpm - REFERENCE_RPM) / (RATED_RPM - REFERENCE_RPM)
    return ca.fmax(1.0 - (1.0 - pv["rated_speed_fuel_fraction"]) * off, 0.0)


def start_of_combustion_deg(rpm: Any, pv: dict[str, Any]) -> Any:
    """Start of combustion [deg from firing TDC]: injection timing plus the ignition delay,
    which is about constant in time and so spans ``6 rpm t_delay`` crank degrees."""
    return pv["injection_timing_deg"] + 6.0 * rpm * pv["ignition_delay_ms"] * 1e-3


#: Cycles whose own scatter values ``p`` holds; cycle ``n`` takes the values of cycle
#: ``n mod 64`` (a record of up to 64 cycles, warm-up included, never repeats one; the
#: diagnosis benchmark's longest simulation is 58 cycles).
N_SCATTER_CYCLES = 64
#: Logistic scale of the blend from one cycle's scatter values to the next [crank deg],
#: centred on the gas-exchange TDC (360 deg): 10-90 % over about 9 deg, 220 deg from
#: the nearest valve event that closes or opens the cylinder (IVC 580, EVO 135 deg).
SCATTER_BLEND_DEG = 2.0
#: The scatter entries of ``p`` and their defaults (no scatter): the CoV of the heat
#: released per cycle [-], the standard deviation of the start of combustion [crank
#: deg], and per cycle slot ``k`` a standardised draw for each (``combustion_dev{k}``,
#: ``combustion_shift{k}``: mean 0, standard deviation 1 over the 64 slots).
SCATTER_DEFAULTS: Mapping[str, float] = MappingProxyType({
    "combustion_cov": 0.0,
    "combustion_timing_sd_deg": 0.0,
    **{f"combustion_dev{k}": 0.0 for k in range(N_SCATTER_CYCLES)},
    **{f"combustion_shift{k}": 0.0 for k in range(N_SCATTER_CYCLES)},
})


def cycle_scatter(phi: Any, pv: Mapping[str, Any]) -> tuple[Any, Any]:
    """This cycle's relative change of the heat released [-] and its start-of-combustion
    shift [crank deg], blended smoothly from one cycle to the next.

    Cycle ``n`` runs from the gas-exchange TDC before firing TDC ``n`` (``phi = 4 pi n``)
    to the one after it, i.e. ``n = floor(u)`` with ``u = (phi + 2 pi) / (4 pi)``; it takes
    slot ``k = n mod N_SCATTER_CYCLES`` and gives ``delta = combustion_cov x
    combustion_dev{k}`` and ``shift = combustion_timing_sd_deg x combustion_shift{k}``.

    Smooth in time: even and odd cycles read two interleaved half-tables, weighted by
    ``w_even`` (1 on even cycles, 0 on odd ones, a product of two logistic steps of
    scale :data:`SCATTER_BLEND_DEG` at the gas-exchange TDCs) and ``1 - w_even``. Each
    half-table's slot index (a ``floor``) moves on in the middle of the cycles where its
    weight is zero: 360 deg = 180 logistic scales from the blend, where the logistic
    (written with ``tanh``) is exactly 0.0 in floating point, so the right-hand side is
    C-infinity and has no jump at all, not even one in the last bit. The blend itself
    lies where the cylinder is open (the closed-cycle weight in
    :func:`cylinder_pressure` is below 1e-11 there) and the burn of the cycle before has
    ended, so the pressure does not depend on it.

    Why this form: a table lookup by the cycle index is one comparison and one product
    per slot, no transcendental function (a sum of 64 smooth bumps would cost 64
    exponentials per right-hand-side call, a ``casadi.interpolant`` a call node in the
    SX graph that the compiled integrator and its Jacobian must carry); the index does
    not depend on the states, so the Jacobian in ``x`` is unchanged; and ``0 x`` a
    finite draw is exactly 0, so no scatter gives the old pressure bit for bit.
    """
    half = N_SCATTER_CYCLES // 2
    u = (phi + 2.0 * math.pi) / (4.0 * math.pi)
    q = u + 0.5 - 2.0 * ca.floor(0.5 * (u + 0.5))  # in [0, 2): even cycles in [0.5, 1.5)
    w = SCATTER_BLEND_DEG / CYCLE_DEG  # logistic scale [cycles]
    w_even = logistic((q - 0.5) / w) * logistic((1.5 - q) / w)
    a = ca.floor(0.5 * (u + 0.5))   # even cycle 2a holds slot 2a (mod N)
    b = ca.floor(0.5 * (u - 0.5))   # odd cycle 2b + 1 holds slot 2b + 1 (mod N)
    a = a - half * ca.floor(a / half)
    b = b - half * ca.floor(b / half)
    dev_a = dev_b = shift_a = shift_b = 0.0
    for i in range(half):
        in_a, in_b = a == i, b == i
        dev_a += in_a * pv[f"combustion_dev{2 * i}"]
        dev_b += in_b * pv[f"combustion_dev{2 * i + 1}"]
        shift_a += in_a * pv[f"combustion_shift{2 * i}"]
        shift_b += in_b * pv[f"combustion_shift{2 * i + 1}"]
    delta = pv["combustion_cov"] * (w_even * dev_a + (1.0 - w_even) * dev_b)
    shift = pv["combustion_timing_sd_deg"] * (w_even * shift_a + (1.0 - w_even) * shift_b)
    return delta, shift


def cylinder_pressure(phi: Any, load: Any, pv: Mapping[str, Any], rpm: Any = REFERENCE_RPM,
                      scatter: tuple[Any, Any] | None = None) -> Any:
    """Absolute cylinder pressure [Pa] over the 720-degree cycle.

    Closed cycle (IVC..EVO): polytropic compression/expansion from the intake pressure
    at IVC, ``p_mot = p_in (V_ivc / V)^n``, multiplied by the pressure ratio of
    combustion ``1 + (PR - 1) x_b`` (Matekunas' pressure-ratio form), with x_b a double
    Wiebe function and PR - 1 proportional to the fuel per cycle: ``load`` times the
    full-load fuel curve :func:`full_load_fuel_factor`. Gas exchange: intake pressure.
    The two are blended with smooth logistic valve events, so the force is C-infinity.

    Speed enters through the combustion timing: the start of combustion moves later with
    speed (:func:`start_of_combustion_deg`) and the burn durations in crank degrees grow
    as ``(rpm / 1600)^duration_speed_exponent``. At full load the indicated torque minus
    the Chen-Flynn friction (:mod:`enginehealth.model.friction`) gives the datasheet's
    brake torque at 1600 rpm and brake power at 2200 rpm.

    Cycle-to-cycle scatter (``scatter``, from :func:`cycle_scatter`): ``(delta,
    shift_deg)`` multiplies the combustion pressure rise ``PR - 1`` (the heat released)
    by ``1 + delta`` and moves the start of combustion by ``shift_deg`` crank degrees,
    the burn durations unchanged. The pressure rise above the motored pressure,
    ``p - p_mot``, is then ``(1 + delta)`` times that of the mean cycle at every angle,
    so ``combustion_cov`` is the CoV of the cycle's heat release and, as the net work of
    the motored cycle is near zero, about that of its IMEP (Heywood's measure); the peak
    pressure scatters less, by the factor ``(p_max - p_mot) / p_max`` at the peak. None
    (the default, used for the mean cycle, e.g. by the friction model) is no scatter.

    ``pv`` maps parameter names (see ``parameters.py``) to symbols or floats; ``load`` is
    the fuel fraction of full load in [0, 1]; ``rpm`` the crank speed [rev/min].
    """
    theta = cycle_angle(phi)
    r = pv["stroke_m"] / 2.0
    area = math.pi / 4.0 * pv["bore_m"] ** 2
    v_d = area * pv["stroke_m"]
    v_c = v_d / (pv["compression_ratio"] - 1.0)

    def volume(angle: Any) -> Any:
        return v_c + area * piston_position(angle, r, pv["conrod_length_m"])

    ivc = (pv["ivc_deg"] - CYCLE_DEG) * DEG  # valve timing is given on the 0..720 scale
    evo = pv["evo_deg"] * DEG
    p_in = pv["intake_pressure_pa"]
    p_motored = p_in * (volume(ivc) / volume(theta)) ** pv["polytropic_exponent"]
    soc_deg = start_of_combustion_deg(rpm, pv)
    if scatter is not None:
        soc_deg = soc_deg + scatter[1]
    soc = soc_deg * DEG
    stretch = ca.fmax(rpm / REFERENCE_RPM, 0.05) ** pv["duration_speed_exponent"]
    beta = pv["premixed_fraction"]
    x_b = (beta * wiebe(theta, soc, pv["premixed_duration_deg"] * DEG * stretch,
                        pv["wiebe_a"], pv["wiebe_m_premixed"])
           + (1.0 - beta) * wiebe(theta, soc, pv["diffusion_duration_deg"] * DEG * stretch,
                                  pv["wiebe_a"], pv["wiebe_m_diffusion"]))
    fuel = load * full_load_fuel_factor(rpm, pv)
    rise = (pv["full_load_pressure_ratio"] - 1.0) * fuel * x_b
    if scatter is not None:
        rise = rise * (1.0 + scatter[0])
    ratio = 1.0 + rise
    width = pv["gas_exchange_width_deg"] * DEG
    closed = logistic((theta - ivc) / width) * logistic((evo - theta) / width)
    return p_in + closed * (p_motored * ratio - p_in)
