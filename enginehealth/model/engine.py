"""The coupled TF85 engine: one multi-degree-of-freedom state-space model in CasADi SX.

States (all are deviations from the rigid, kinematic motion at the governed speed)
-------------------------------------------------------------------------------------
Declared once, by name, in :data:`STATES` (the order of ``x``); read back by name, in the
equations (``x["piston_u_m"]``) and by callers (:meth:`EngineModel.state_index`,
:meth:`EngineModel.state_vector`, :meth:`EngineModel.state_values`).

=====  ====================  ======  =====  ===========  ================================
index  name                  unit    scale  subsystem    meaning
=====  ====================  ======  =====  ===========  ================================
0      piston_u_m            m       1e-6   piston       bore-axis deviation u
1      piston_v_m_s          m/s     1e-3   piston       its rate u'
2      crank_twist_rad       rad     1e-6   crankshaft   throw twist th_c vs the flywheel
3      crank_rate_rad_s      rad/s   1e-3   crankshaft   its rate th_c'
4      cam_twist_rad         rad     1e-6   camshaft     twist th_m vs half crank angle
5      cam_rate_rad_s        rad/s   1e-3   camshaft     its rate th_m'
6      intake_tappet_m       m       1e-6   valve_train  intake tappet deviation
7      intake_tappet_m_s     m/s     1e-3   valve_train  its rate
8      intake_rocker_m       m       1e-6   valve_train  intake rocker, pushrod side
9      intake_rocker_m_s     m/s     1e-3   valve_train  its rate
10     intake_valve_m        m       1e-6   valve_train  intake valve deviation
11     intake_valve_m_s      m/s     1e-3   valve_train  its rate
12     exhaust_tappet_m      m       1e-6   valve_train  exhaust tappet deviation
13     exhaust_tappet_m_s    m/s     1e-3   valve_train  its rate
14     exhaust_rocker_m      m       1e-6   valve_train  exhaust rocker, pushrod side
15     exhaust_rocker_m_s    m/s     1e-3   valve_train  its rate
16     exhaust_valve_m       m       1e-6   valve_train  exhaust valve deviation
17     exhaust_valve_m_s     m/s     1e-3   valve_train  its rate
18     piston_lateral_m      m       1e-6   piston       secondary motion y (skirt gap)
19     piston_lateral_m_s    m/s     1e-3   piston       its rate y'
20     journal_m             m       1e-6   crankshaft   journal z_j along the bore
21     journal_m_s           m/s     1e-3   crankshaft   its rate z_j'
=====  ====================  ======  =====  ===========  ================================

The integrator works on scaled states ``x_phys = scale * x`` so that one absolute
tolerance means the same (nm, um/s, nrad, urad/s) for every state.

Equations
---------
crank angle ``phi = omega t + phi0``, ``omega = 2 pi rpm / 60`` (flywheel at governed speed).
Each subsystem is one function below, whose docstring states its balance:

* excitation (:func:`_excitation`): gas and reciprocating inertia force on the piston
  ``F_p = (p_cyl - p_in) A_p + F_inertia``; fault forces (rough-contact noise, slap
  pulses) and bearing-knock torque spikes;
* piston, skirt and journal (:func:`_piston_and_journal`): ``m_p u'' = F_p - F_rod``,
  ``F_rod = k_p e + c_p e'`` with the con-rod/oil-film deformation ``e = u - g(phi) th_c -
  z_j - tan(beta) y``; ``m_p y'' = tan(beta) F_rod - F_skirt(y, y') + F_fault``;
  ``m_j z_j'' = F_rod - F_bearing(z_j, z_j')``; ``g(phi)`` is the exact crank-slider factor
  (``cylinder.torque_arm``), ``beta`` the con-rod angle;
* timing gear 2:1 (:func:`_timing_gear`): ``delta = r_b1 th_c - r_b2 th_m`` along the line
  of action, ``F_mesh`` the backlash contact law;
* camshaft and valve trains (:func:`_valve_trains`, :func:`_torsion`):
  ``valvetrain.valve_train_forces`` (cam contact, pushrod, rocker contact, preloaded
  spring, seat) at cam angle ``psi = phi / 2 + th_m``;
* torsion (:func:`_torsion`): ``J_c th_c'' + c_c th_c' + k_c th_c = g(phi) F_rod - r_b1
  F_mesh + T_fault`` and ``J_m th_m'' = r_b2 F_mesh - sum_valves F_cam h'(psi) - c_m th_m'
  - T_drag``.

Skirt, main bearing and gear mesh share one law, :func:`smooth.clearance_contact`:
``F = k D(z) + (c D'(z) + c_oil) z'`` with ``D`` the smooth dead zone of the clearance.
The couplings through ``e`` are symmetric (``F_rod`` acts on every coordinate with the
lever ``de/dq``), so the undamped, unforced system conserves energy (:func:`_energy`).

Test-only switches
------------------
``EngineModel(test_knobs=True)`` adds :data:`TEST_KNOB_DEFAULTS` to ``p`` (never part of
the production model): ``couple_* = 0`` cuts a subsystem loose -- the piston alone is the
textbook ``m_p x'' + c_p x' + k_p x = F_p``, the crank alone is driven by ``g(phi) F_p``
(the source paper's form), the cam alone by the mesh, and the valve trains by the
kinematic cam; ``gas_force_scale`` and ``inertia_force_scale`` scale those forces and
``test_force_*`` adds a sine force on the piston. At their defaults the knob model gives
the production numbers bit for bit (multiplying by 1.0 and adding 0.0 are exact).

Outputs: sensor-equivalent vibration
------------------------------------
Each component's vibration is the deviation from kinematic motion, times a calibrated
transmission-path gain to the point a casing accelerometer would sit (docs/parameters.md,
"Calibration"):

* ``piston``: ``(u' + y') / sqrt 2`` -- cylinder block, sensor axis at 45 deg between the
  bore axis and the thrust side, seeing the axial and the secondary (slap) motion;
* ``crankshaft``: ``(th_c' r + z_j') / sqrt 2`` -- main bearing housing, seeing the twist
  at crank radius and the journal's motion in its clearance;
* ``camshaft``: camshaft twist rate times base-circle radius -- cam bearing;
* ``timing_gear``: mesh transmission-error rate delta' -- gear case;
* ``valve_train``: sum of both valves' deviation velocities -- cylinder head / rocker cover.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from enginehealth import COMPONENTS
from enginehealth.config import closest
from enginehealth.cycle import CYCLE_DEG
from enginehealth.errors import InputError
from enginehealth.model import cylinder, friction, smooth, valvetrain
from enginehealth.model.parameters import ParameterSet

DEG = math.pi / 180.0
SQRT2 = math.sqrt(2.0)

#: Number of tones in the seeded multi-tone "rough contact" noise of the piston fault.
N_NOISE_TONES = 24
#: Slots for sharp crankshaft torque spikes (crank angles in the 720-degree cycle).
N_CRANK_SPIKES = 4
#: Slots for piston slap impacts (crank angles in the 720-degree cycle).
N_PISTON_SLAPS = 2


@dataclass(frozen=True)
class State:
    """One state of the model: its name (unit in the name), unit, scale and subsystem.

    Attributes
    ----------
    name : str
        Name used to read it back (``x[name]``, :meth:`EngineModel.state_index`).
    unit : str
        Physical unit of the (unscaled) state.
    scale : float
        ``x_phys = scale * x_scaled``, in ``unit`` (1e-6 for positions, 1e-3 for rates).
    subsystem : str
        The component the state belongs to (one of ``enginehealth.COMPONENTS``).
    meaning : str
        What the state is, in a few words.
    """

    name: str
    unit: str
    scale: float
    subsystem: str
    meaning: str


def _valve_train_states(train: str) -> tuple[State, ...]:
    parts = (("tappet", "tappet deviation"), ("rocker", "rocker, pushrod side"),
             ("valve", "valve deviation"))
    states: list[State] = []
    for part, meaning in parts:
        states += [State(f"{train}_{part}_m", "m", 1e-6, "valve_train", f"{train} {meaning}"),
                   State(f"{train}_{part}_m_s", "m/s", 1e-3, "valve_train", "its rate")]
    return tuple(states)


#: The states, in the order of ``x`` (the order is part of the compiled model: append only).
STATES: tuple[State, ...] = (
    State("piston_u_m", "m", 1e-6, "piston", "bore-axis deviation u"),
    State("piston_v_m_s", "m/s", 1e-3, "piston", "its rate u'"),
    State("crank_twist_rad", "rad", 1e-6, "crankshaft", "throw twist th_c vs the flywheel"),
    State("crank_rate_rad_s", "rad/s", 1e-3, "crankshaft", "its rate th_c'"),
    State("cam_twist_rad", "rad", 1e-6, "camshaft", "twist th_m vs half crank angle"),
    State("cam_rate_rad_s", "rad/s", 1e-3, "camshaft", "its rate th_m'"),
    *_valve_train_states("intake"),
    *_valve_train_states("exhaust"),
    State("piston_lateral_m", "m", 1e-6, "piston", "secondary motion y (skirt gap)"),
    State("piston_lateral_m_s", "m/s", 1e-3, "piston", "its rate y'"),
    State("journal_m", "m", 1e-6, "crankshaft", "journal z_j along the bore"),
    State("journal_m_s", "m/s", 1e-3, "crankshaft", "its rate z_j'"),
)
STATE_NAMES: tuple[str, ...] = tuple(s.name for s in STATES)
STATE_SCALES = np.array([s.scale for s in STATES])
STATE_SCALES.setflags(write=False)

#: Operating point and fault excitation: numbers that enter through p next to the
#: ParameterSet, with their defaults.
OPERATING_DEFAULTS: Mapping[str, float] = MappingProxyType({
    "rpm": 1600.0,                      # governed crank speed [rev/min]
    "load": 0.75,                       # fuel fraction of full load [-]
    "crank_angle0_deg": 0.0,            # crank angle at t = 0 [deg from firing TDC]
    "piston_noise_rms_n": 0.0,          # rough piston/liner contact noise [N RMS]
    "piston_noise_start_deg": 135.0,    # noise window within each revolution [deg]
    "piston_noise_end_deg": 360.0,
    "piston_slap_force_n": 0.0,         # peak of each slap pulse [N]
    "piston_slap_width_deg": 1.5,
    "crank_spike_torque_n_m": 0.0,      # peak of each bearing-knock torque spike [N m]
    "crank_spike_width_deg": 1.0,
    "friction_torque_n_m": 0.0,         # friction on the crank throw (friction.py) [N m]
    **{f"noise_tone{k}_{q}": v for k in range(N_NOISE_TONES)
       for q, v in (("hz", 1000.0), ("phase_rad", 0.0))},
    **{f"piston_slap{k}_deg": 0.0 for k in range(N_PISTON_SLAPS)},
    **{f"crank_spike{k}_deg": 0.0 for k in range(N_CRANK_SPIKES)},
    # cycle-to-cycle combustion scatter (cylinder.cycle_scatter), none by default
    **cylinder.SCATTER_DEFAULTS,
})

#: The model's *scripted* inputs: excitations written as given functions of the crank
#: angle and time (a seeded noise, fixed pulses), not produced by the model's physics.
#: Keyed by the operating entry of their amplitude; a scenario whose amplitude is nonzero
#: carries them, and every report lists them (:func:`scripted_excitations`). Emergent,
#: not scripted: the piston slap at thrust reversal (the skirt crossing its clearance),
#: the journal knock where the bearing load reverses, the gear rattle in the backlash.
SCRIPTED: Mapping[str, str] = MappingProxyType({
    "piston_noise_rms_n": (
        "rough piston/liner contact noise: a seeded multi-tone lateral force (24 tones, "
        "150-2500 Hz) of {piston_noise_rms_n:g} N RMS, switched on by a smooth window over "
        "{piston_noise_start_deg:g}-{piston_noise_end_deg:g} deg of each revolution; the "
        "window, not the physics, sets where the rise starts"),
    "piston_slap_force_n": (
        "extra slap pulses of {piston_slap_force_n:g} N at fixed crank angles"),
    "crank_spike_torque_n_m": (
        "bearing-knock torque spikes of {crank_spike_torque_n_m:g} N m at fixed crank "
        "angles"),
})


def scripted_excitations(operating: Mapping[str, float]) -> tuple[str, ...]:
    """Descriptions of the scripted inputs (:data:`SCRIPTED`) a scenario switches on.

    Parameters
    ----------
    operating : mapping of str to float
        Operating entries of ``p`` (``Scenario.operating()``; missing ones take
        :data:`OPERATING_DEFAULTS`).

    Returns
    -------
    tuple of str
        One sentence per scripted input with a nonzero amplitude, with its values.
    """
    op = {**OPERATING_DEFAULTS, **operating}
    return tuple(text.format(**op) for key, text in SCRIPTED.items() if op[key] != 0.0)


#: Test-only switches, in ``p`` only of ``EngineModel(test_knobs=True)`` (after
#: OPERATING_DEFAULTS). The defaults are neutral: they give the production numbers.
TEST_KNOB_DEFAULTS: Mapping[str, float] = MappingProxyType({
    "couple_piston_crank": 1.0,         # 0 = piston cut loose from crank and journal
    "couple_crank_cam": 1.0,            # 0 = no mesh force and no cam drag
    "couple_cam_valves": 1.0,           # 0 = valve trains driven by the kinematic cam
    "gas_force_scale": 1.0,             # multiplies the gas force [-]
    "inertia_force_scale": 1.0,         # multiplies the reciprocating inertia force [-]
    "test_force_amplitude_n": 0.0,      # sine force on the piston along the bore [N]
    "test_force_frequency_hz": 0.0,     # its frequency [Hz]
})


@dataclass(frozen=True)
class _Knobs:
    """Symbols of the test knobs; all None in the production model (no term is built)."""

    couple_piston_crank: Any = None
    couple_crank_cam: Any = None
    couple_cam_valves: Any = None
    gas_force_scale: Any = None
    inertia_force_scale: Any = None
    test_force_amplitude_n: Any = None
    test_force_frequency_hz: Any = None


def _scaled(knob: Any, expr: Any) -> Any:
    """``knob * expr`` in a test-knob model, ``expr`` itself in production."""
    return expr if knob is None else knob * expr


@dataclass(frozen=True)
class _Symbols:
    t: ca.SX
    x: ca.SX
    p: ca.SX
    pv: dict[str, ca.SX]


@dataclass(frozen=True)
class _Kinematics:
    """Rigid crank-slider motion at the governed speed (SI: rad, rad/s, m, m/rad)."""

    omega: Any      # crank speed [rad/s]
    phi: Any        # crank angle [rad]
    r: Any          # crank radius [m]
    l_rod: Any      # con-rod length [m]
    g: Any          # torque arm d(piston position)/d(phi) [m/rad]
    g_dot: Any      # its time derivative [m/(rad s)]
    tan_b: Any      # tan of the con-rod angle [-]
    tan_b_dot: Any  # its time derivative [1/s]


@dataclass(frozen=True)
class _Excitation:
    p_cyl: Any      # cylinder pressure [Pa]
    f_piston: Any   # gas + inertia force on the piston along the bore [N]
    f_fault: Any    # lateral fault force on the piston (noise, slaps) [N]
    t_fault: Any    # bearing-knock torque spikes on the crank [N m]


@dataclass(frozen=True)
class _Piston:
    e: Any          # con-rod / oil-film deformation [m]
    f_rod: Any      # rod force [N]
    a_u: Any        # piston axial deviation acceleration [m/s^2]
    a_l: Any        # piston lateral acceleration [m/s^2]
    a_j: Any        # journal acceleration [m/s^2]
    skirt: smooth.ContactLaw
    bearing: smooth.ContactLaw


@dataclass(frozen=True)
class _Mesh:
    r_b1: Any       # crank gear base radius [m]
    r_b2: Any       # cam gear base radius [m]
    delta: Any      # transmission error along the line of action [m]
    delta_dot: Any  # its rate [m/s]
    f_mesh: Any     # mesh force [N]
    potential: Any  # tooth-spring energy [J]


@dataclass(frozen=True)
class _ValveTrains:
    forces: dict[str, dict[str, Any]]  # per train: valvetrain.valve_train_forces
    cam_load_torque: Any               # sum F_cam h'(psi) [N m]
    potential: Any                     # contact and spring energy of both trains [J]
    outputs: dict[str, Any]            # lifts, cam forces, valve vibration per train


#: The valve trains: name (state prefix) and the parameters of their opening and closing.
VALVE_TRAINS: tuple[tuple[str, str, str], ...] = (
    ("intake", "ivo_deg", "ivc_deg"), ("exhaust", "evo_deg", "evc_deg"))


# ---- the subsystems --------------------------------------------------------------------
def _kinematics(pv: Mapping[str, Any], t: Any) -> _Kinematics:
    """Rigid crank-slider kinematics: ``phi = omega t + phi0``, ``omega = 2 pi rpm / 60``.

    ``g(phi) = r (sin phi + lambda sin 2phi / (2 sqrt(1 - lambda^2 sin^2 phi)))`` [m/rad]
    and ``tan(beta)`` [-] of the con-rod, with their time derivatives (CasADi Jacobian in t).
    """
    omega = 2.0 * math.pi * pv["rpm"] / 60.0
    phi = omega * t + pv["crank_angle0_deg"] * DEG
    r = pv["stroke_m"] / 2.0
    l_rod = pv["conrod_length_m"]
    g = cylinder.torque_arm(phi, r, l_rod)
    tan_b = cylinder.rod_angle_tangent(phi, r, l_rod)
    return _Kinematics(omega, phi, r, l_rod, g, ca.jacobian(g, t), tan_b,
                       ca.jacobian(tan_b, t))


def _excitation(pv: Mapping[str, Any], t: Any, kin: _Kinematics, kn: _Knobs) -> _Excitation:
    """Forces that drive the model [N, N m].

    Piston along the bore: ``F_p = (p_cyl - p_in) A_p + F_inertia`` with ``F_inertia =
    -m_rec r omega^2 (cos phi + lambda cos 2 phi)`` (exact crank-slider form).
    Piston across the bore (fault): ``F_fault = F_noise w(phi) n(t) + F_slap sum_k
    pulse(phi - phi_k)``, ``n`` a multi-tone noise of unit RMS, ``w`` a smooth window.
    Crank (fault): ``T_fault = T_spike sum_k pulse(phi - phi_k)``.
    """
    phi = kin.phi
    area = math.pi / 4.0 * pv["bore_m"] ** 2
    p_cyl = cylinder.cylinder_pressure(phi, pv["load"], pv, pv["rpm"],
                                       scatter=cylinder.cycle_scatter(phi, pv))
    f_gas = _scaled(kn.gas_force_scale, p_cyl - pv["intake_pressure_pa"]) * area
    f_inertia = _scaled(kn.inertia_force_scale, cylinder.reciprocating_inertia_force(
        phi, kin.omega, pv["reciprocating_mass_kg"], kin.r, kin.l_rod))
    f_piston = f_gas + f_inertia
    if kn.test_force_amplitude_n is not None:
        f_piston += kn.test_force_amplitude_n * ca.sin(
            2.0 * math.pi * kn.test_force_frequency_hz * t)
    noise = 0.0
    for k in range(N_NOISE_TONES):
        noise += ca.sin(2.0 * math.pi * pv[f"noise_tone{k}_hz"] * t
                        + pv[f"noise_tone{k}_phase_rad"])
    noise *= math.sqrt(2.0 / N_NOISE_TONES)  # unit RMS for incommensurate tones
    window = smooth.periodic_window(phi, pv["piston_noise_start_deg"] * DEG,
                                    pv["piston_noise_end_deg"] * DEG, 20.0, 1.0)
    f_fault = pv["piston_noise_rms_n"] * window * noise  # lateral: rough skirt/liner
    for k in range(N_PISTON_SLAPS):
        f_fault += pv["piston_slap_force_n"] * smooth.periodic_pulse(
            phi, pv[f"piston_slap{k}_deg"] * DEG, pv["piston_slap_width_deg"] * DEG, 2.0)
    t_fault = 0.0
    for k in range(N_CRANK_SPIKES):
        t_fault += pv["crank_spike_torque_n_m"] * smooth.periodic_pulse(
            phi, pv[f"crank_spike{k}_deg"] * DEG, pv["crank_spike_width_deg"] * DEG, 2.0)
    return _Excitation(p_cyl, f_piston, f_fault, t_fault)


def _piston_and_journal(x: Mapping[str, Any], pv: Mapping[str, Any], kin: _Kinematics,
                        exc: _Excitation, kn: _Knobs) -> _Piston:
    """Piston along and across the bore, and the crank journal in its bearings [m/s^2].

    ``e = u - (g th_c + z_j + tan(beta) y)``, ``F_rod = k_p e + c_p e'`` [N];
    ``m_p u'' = F_p - F_rod``; ``m_p y'' = tan(beta) F_rod - F_skirt + F_fault``;
    ``m_j z_j'' = F_rod - F_bearing``. Skirt and bearing: :func:`smooth.clearance_contact`
    with their clearances, oil-film stiffness and damping.
    """
    u, v_u = x["piston_u_m"], x["piston_v_m_s"]
    th_c, w_c = x["crank_twist_rad"], x["crank_rate_rad_s"]
    y_l, v_l = x["piston_lateral_m"], x["piston_lateral_m_s"]
    z_j, v_j = x["journal_m"], x["journal_m_s"]
    g, tan_b = kin.g, kin.tan_b
    c_pc = kn.couple_piston_crank
    k_p, c_p = pv["piston_stiffness_n_m"], pv["piston_damping_n_s_m"]
    m_p = pv["piston_mass_kg"]
    e = u - _scaled(c_pc, g * th_c + z_j + tan_b * y_l)
    e_dot = v_u - _scaled(c_pc, g * w_c + kin.g_dot * th_c + v_j + tan_b * v_l
                          + kin.tan_b_dot * y_l)
    f_rod = k_p * e + c_p * e_dot
    a_u = (exc.f_piston - f_rod) / m_p
    frac = pv["backlash_smoothing"]
    skirt = smooth.clearance_contact(y_l, v_l, pv["skirt_clearance_m"],
                                     pv["skirt_stiffness_n_m"], pv["skirt_damping_n_s_m"],
                                     pv["skirt_oil_damping_n_s_m"], frac,
                                     pv["skirt_film_min_m"])
    a_l = (_scaled(c_pc, tan_b) * f_rod - skirt.force + exc.f_fault) / m_p
    bearing = smooth.clearance_contact(z_j, v_j, pv["bearing_clearance_m"],
                                       pv["bearing_stiffness_n_m"],
                                       pv["bearing_damping_n_s_m"],
                                       pv["bearing_oil_damping_n_s_m"], frac)
    a_j = (_scaled(c_pc, f_rod) - bearing.force) / pv["journal_mass_kg"]
    return _Piston(e, f_rod, a_u, a_l, a_j, skirt, bearing)


def _timing_gear(x: Mapping[str, Any], pv: Mapping[str, Any], kn: _Knobs) -> _Mesh:
    """Timing-gear mesh (2:1) along the line of action.

    ``delta = r_b1 th_c - r_b2 th_m`` [m], ``r_b2 = 2 r_b1``; ``F_mesh = k_g D(delta) +
    (c_g D'(delta) + c_oil) delta'`` [N] (:func:`smooth.clearance_contact` with the
    backlash as gap), ``k_g`` = ISO 6336-1 stiffness per face width x face width [N/m].
    """
    r_b1 = pv["crank_gear_base_radius_m"]
    r_b2 = 2.0 * r_b1
    k_g = pv["mesh_stiffness_per_width_n_m2"] * pv["face_width_m"]
    delta = r_b1 * x["crank_twist_rad"] - r_b2 * x["cam_twist_rad"]
    delta_dot = r_b1 * x["crank_rate_rad_s"] - r_b2 * x["cam_rate_rad_s"]
    mesh = smooth.clearance_contact(delta, delta_dot, pv["backlash_m"], k_g,
                                    pv["mesh_damping_n_s_m"], pv["oil_squeeze_damping_n_s_m"],
                                    pv["backlash_smoothing"], pv["mesh_film_min_m"])
    return _Mesh(r_b1, r_b2, delta, delta_dot, _scaled(kn.couple_crank_cam, mesh.force),
                 _scaled(kn.couple_crank_cam, mesh.potential))


def _valve_trains(x: Mapping[str, Any], pv: Mapping[str, Any], p: ca.SX, kin: _Kinematics,
                  kn: _Knobs) -> _ValveTrains:
    """Both valve trains, driven by the cam at ``psi = phi / 2 + th_m`` [rad].

    The tappet sees the lift ``h(psi)`` (cycloidal events, ``valvetrain.cam_lift``); the
    states are deviations from the kinematic lift ``h(phi / 2)`` (tappet, rocker) and
    ``R h(phi / 2)`` (valve). Forces and accelerations: ``valvetrain.valve_train_forces``.
    The cam load torque on the camshaft is ``sum F_cam h'(psi)`` [N m].
    """
    psi0 = kin.phi / 2.0
    psi = psi0 + _scaled(kn.couple_cam_valves, x["cam_twist_rad"])
    psi_rate0 = kin.omega / 2.0
    psi_rate = psi_rate0 + _scaled(kn.couple_cam_valves, x["cam_rate_rad_s"])
    q = ca.SX.sym("q")
    lift_max = pv["max_valve_lift_m"] / pv["rocker_ratio"]
    cam_load_torque = 0.0
    potential = 0.0
    forces: dict[str, dict[str, Any]] = {}
    outputs: dict[str, Any] = {}
    for name, opens, closes in VALVE_TRAINS:
        h_q = valvetrain.cam_lift(q, pv[opens], pv[closes], lift_max)
        dh_q = ca.jacobian(h_q, q)
        ddh_q = ca.jacobian(dh_q, q)
        h = ca.Function(f"{name}_lift", [q, p], [h_q, dh_q, ddh_q])
        h0, dh0, ddh0 = h(psi0, p)
        h1, dh1, _ = h(psi, p)
        cam = {"h0": h0, "h0_dot": dh0 * psi_rate0, "h0_ddot": ddh0 * psi_rate0 ** 2,
               "h": h1, "h_dot": dh1 * psi_rate}
        res = valvetrain.valve_train_forces(name, _train_states(x, name), cam, pv)
        forces[name] = res
        cam_load_torque += res["cam_force"] * dh1
        potential += res["potential"]
        outputs[f"{name}_valve_lift_m"] = res["valve_lift"]
        outputs[f"{name}_cam_force_n"] = res["cam_force"]
        outputs[f"{name}_valve_vibration_m_s"] = x[f"{name}_valve_m_s"]
    return _ValveTrains(forces, cam_load_torque, potential, outputs)


def _train_states(x: Mapping[str, Any], name: str) -> dict[str, Any]:
    """One valve train's states under the short names of ``valvetrain.valve_train_forces``."""
    return {"zt": x[f"{name}_tappet_m"], "vt": x[f"{name}_tappet_m_s"],
            "zr": x[f"{name}_rocker_m"], "vr": x[f"{name}_rocker_m_s"],
            "zv": x[f"{name}_valve_m"], "vv": x[f"{name}_valve_m_s"]}


def _torsion(x: Mapping[str, Any], pv: Mapping[str, Any], kin: _Kinematics, exc: _Excitation,
             piston: _Piston, mesh: _Mesh, trains: _ValveTrains, kn: _Knobs
             ) -> tuple[Any, Any]:
    """Crank-throw and camshaft twist accelerations [rad/s^2].

    ``J_c th_c'' = g F_rod - k_c th_c - c_c th_c' - r_b1 F_mesh + T_fault - T_f`` (with the
    piston cut loose, ``g F_p`` drives the crank instead of ``g F_rod``), ``T_f`` the
    friction torque, smooth in the absolute crank speed ``omega + th_c'``
    (:func:`friction.crank_friction_torque`);
    ``J_m th_m'' = r_b2 F_mesh - sum F_cam h'(psi) - c_m th_m' - T_drag``.
    """
    th_c, w_c = x["crank_twist_rad"], x["crank_rate_rad_s"]
    c_pc = kn.couple_piston_crank
    if c_pc is None:
        drive = kin.g * piston.f_rod
    else:
        drive = kin.g * (c_pc * piston.f_rod + (1.0 - c_pc) * exc.f_piston)
    t_friction = friction.crank_friction_torque(pv["friction_torque_n_m"], kin.omega + w_c,
                                                pv["friction_smoothing_speed_rad_s"])
    a_c = (drive - pv["crank_stiffness_n_m_rad"] * th_c - pv["crank_damping_n_m_s_rad"] * w_c
           - mesh.r_b1 * mesh.f_mesh + exc.t_fault - t_friction) / pv["crank_inertia_kg_m2"]
    a_m = (mesh.r_b2 * mesh.f_mesh - _scaled(kn.couple_cam_valves, trains.cam_load_torque)
           - pv["cam_bearing_damping_n_m_s_rad"] * x["cam_rate_rad_s"]
           - _scaled(kn.couple_crank_cam, pv["cam_drag_torque_n_m"])) / pv["cam_inertia_kg_m2"]
    return a_c, a_m


def _state_rates(x: Mapping[str, Any], piston: _Piston, a_c: Any, a_m: Any,
                 trains: _ValveTrains) -> dict[str, Any]:
    """``dx/dt`` by state name (physical units): each position's rate is its velocity state."""
    rates = {
        "piston_u_m": x["piston_v_m_s"], "piston_v_m_s": piston.a_u,
        "crank_twist_rad": x["crank_rate_rad_s"], "crank_rate_rad_s": a_c,
        "cam_twist_rad": x["cam_rate_rad_s"], "cam_rate_rad_s": a_m,
        "piston_lateral_m": x["piston_lateral_m_s"], "piston_lateral_m_s": piston.a_l,
        "journal_m": x["journal_m_s"], "journal_m_s": piston.a_j,
    }
    for name, _, _ in VALVE_TRAINS:
        res = trains.forces[name]
        for part, accel in (("tappet", "at"), ("rocker", "ar"), ("valve", "av")):
            rates[f"{name}_{part}_m"] = x[f"{name}_{part}_m_s"]
            rates[f"{name}_{part}_m_s"] = res[accel]
    if set(rates) != set(STATE_NAMES):
        raise RuntimeError(f"engine equations: rates of {sorted(set(rates) ^ set(STATE_NAMES))}"
                           " do not match the declared states")
    return rates


def _outputs(x: Mapping[str, Any], pv: Mapping[str, Any], kin: _Kinematics,
             exc: _Excitation, piston: _Piston, mesh: _Mesh, trains: _ValveTrains,
             a_c: Any, a_m: Any) -> tuple[list[str], list[Any]]:
    """Sensor-equivalent outputs (module docstring), then diagnostics, by name.

    Per component: ``velocity_mm_s = 1e3 G v``, ``displacement_m = G d``, ``accel_m_s2 =
    G a`` with ``G`` its transmission-path gain [-] and ``(d, v, a)`` the deviation motion
    at the sensor point [m, m/s, m/s^2].
    """
    r, rb = kin.r, pv["cam_base_radius_m"]
    th_c, w_c = x["crank_twist_rad"], x["crank_rate_rad_s"]
    z_j, v_j = x["journal_m"], x["journal_m_s"]
    acc = {name: trains.forces[name]["av"] for name, _, _ in VALVE_TRAINS}
    raw = {
        "piston": ((x["piston_u_m"] + x["piston_lateral_m"]) / SQRT2,
                   (x["piston_v_m_s"] + x["piston_lateral_m_s"]) / SQRT2,
                   (piston.a_u + piston.a_l) / SQRT2),
        "crankshaft": ((th_c * r + z_j) / SQRT2, (w_c * r + v_j) / SQRT2,
                       (a_c * r + piston.a_j) / SQRT2),
        "camshaft": (x["cam_twist_rad"] * rb, x["cam_rate_rad_s"] * rb, a_m * rb),
        "timing_gear": (mesh.delta, mesh.delta_dot, mesh.r_b1 * a_c - mesh.r_b2 * a_m),
        "valve_train": (x["intake_valve_m"] + x["exhaust_valve_m"],
                        x["intake_valve_m_s"] + x["exhaust_valve_m_s"],
                        acc["intake"] + acc["exhaust"]),
    }
    names: list[str] = []
    ys: list[Any] = []
    for comp in COMPONENTS:
        gain = pv[f"{comp}_path_gain"]
        d, vel, a = raw[comp]
        names += [f"{comp}_velocity_mm_s", f"{comp}_displacement_m", f"{comp}_accel_m_s2"]
        ys += [1e3 * gain * vel, gain * d, gain * a]
    names += ["cylinder_pressure_pa", "crank_deg", "gas_torque_n_m", "mesh_force_n"]
    ys += [exc.p_cyl, ca.fmod(kin.phi / DEG + CYCLE_DEG * 8, CYCLE_DEG), kin.g * exc.f_piston,
           mesh.f_mesh]
    extra = {
        **trains.outputs,
        "piston_axial_velocity_m_s": x["piston_v_m_s"],
        "piston_lateral_velocity_m_s": x["piston_lateral_m_s"],
        "crank_torsion_velocity_m_s": w_c * r, "journal_velocity_m_s": v_j,
        "skirt_force_n": piston.skirt.force, "bearing_force_n": piston.bearing.force,
        "rod_force_n": piston.f_rod,
        "friction_torque_n_m": friction.crank_friction_torque(
            pv["friction_torque_n_m"], kin.omega + w_c, pv["friction_smoothing_speed_rad_s"]),
    }
    for k, val in extra.items():
        names.append(k)
        ys.append(val)
    return names, ys


def _energy(x: Mapping[str, Any], pv: Mapping[str, Any], piston: _Piston, mesh: _Mesh,
            trains: _ValveTrains) -> Any:
    """Kinetic plus potential energy of the vibration states [J].

    ``E = 1/2 (m_p u'^2 + m_p y'^2 + m_j z_j'^2 + J_c th_c'^2 + J_m th_m'^2 + sum m v^2
    of the valve trains) + 1/2 k_p e^2 + 1/2 k_c th_c^2 + V_mesh + V_skirt + V_bearing +
    V_valve trains``; conserved when ``rpm = 0`` and every damping and force is zero.
    """
    m_p = pv["piston_mass_kg"]
    kinetic = 0.5 * (m_p * x["piston_v_m_s"] ** 2 + m_p * x["piston_lateral_m_s"] ** 2
                     + pv["journal_mass_kg"] * x["journal_m_s"] ** 2
                     + pv["crank_inertia_kg_m2"] * x["crank_rate_rad_s"] ** 2
                     + pv["cam_inertia_kg_m2"] * x["cam_rate_rad_s"] ** 2)
    for name, _, _ in VALVE_TRAINS:
        kinetic += 0.5 * (pv["tappet_mass_kg"] * x[f"{name}_tappet_m_s"] ** 2
                          + pv["rocker_mass_kg"] * x[f"{name}_rocker_m_s"] ** 2
                          + pv["valve_mass_kg"] * x[f"{name}_valve_m_s"] ** 2)
    potential = trains.potential + (
        0.5 * pv["piston_stiffness_n_m"] * piston.e ** 2
        + 0.5 * pv["crank_stiffness_n_m_rad"] * x["crank_twist_rad"] ** 2
        + mesh.potential + piston.skirt.potential + piston.bearing.potential)
    return kinetic + potential


class EngineModel:
    """The coupled engine, built once as CasADi SX and frozen.

    Parameters
    ----------
    test_knobs : bool
        Add the test-only switches :data:`TEST_KNOB_DEFAULTS` to ``p`` (cut subsystems
        loose, scale the gas and inertia forces, a sine test force). Never in production;
        at their defaults the numbers equal the production model's bit for bit.

    Attributes
    ----------
    rhs : casadi.Function
        ``(t, x, p) -> xdot`` on scaled states: the one set of equations every
        integrator (CVODES, scipy) uses.
    outputs : casadi.Function
        ``(t, x, p) -> y``; names in :attr:`output_names`.
    energy : casadi.Function
        ``(t, x, p) -> E`` [J], kinetic plus potential energy of the vibration states
        (conserved when ``rpm = 0`` and every damping and excitation is zero).
    parameter_names : tuple[str, ...]
        Order of ``p``: the ParameterSet's names, then ``OPERATING_DEFAULTS`` (then
        ``TEST_KNOB_DEFAULTS`` with ``test_knobs``).
    states : tuple[State, ...]
        The state declaration :data:`STATES`; ``state_names`` and ``state_scales`` its
        names and scales.
    """

    def __init__(self, *, test_knobs: bool = False) -> None:
        self.test_knobs = bool(test_knobs)
        self.operating_defaults: Mapping[str, float] = MappingProxyType(
            {**OPERATING_DEFAULTS, **(TEST_KNOB_DEFAULTS if self.test_knobs else {})})
        self.parameter_names: tuple[str, ...] = (
            tuple(ParameterSet.default().names()) + tuple(self.operating_defaults))
        self.states = STATES
        self.state_names = STATE_NAMES
        self.state_scales = STATE_SCALES.copy()
        sym = self._symbols()
        xdot_phys, y, names, energy = self._equations(sym)
        scales = ca.DM(self.state_scales)
        self.rhs = ca.Function("engine_rhs", [sym.t, sym.x, sym.p], [xdot_phys / scales],
                               ["t", "x", "p"], ["xdot"])
        self.outputs = ca.Function("engine_outputs", [sym.t, sym.x, sym.p], [y],
                                   ["t", "x", "p"], ["y"])
        self.energy = ca.Function("engine_energy", [sym.t, sym.x, sym.p], [energy],
                                  ["t", "x", "p"], ["E"])
        self.output_names: tuple[str, ...] = tuple(names)

    # ------------------------------------------------------------------------------
    def _symbols(self) -> _Symbols:
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", len(STATE_NAMES))
        p = ca.SX.sym("p", len(self.parameter_names))
        pv = {name: p[i] for i, name in enumerate(self.parameter_names)}
        return _Symbols(t, x, p, pv)

    def parameter_vector(self, params: ParameterSet | None = None,
                         **operating: float) -> np.ndarray:
        """Numeric ``p`` from a ParameterSet and operating values.

        Raises
        ------
        InputError
            For a name that is not an operating parameter of this model (a test knob
            given to the production model included).
        """
        params = params or ParameterSet.default()
        for name in operating:
            if name not in self.operating_defaults:
                hint = (" (a test knob: build EngineModel(test_knobs=True))"
                        if name in TEST_KNOB_DEFAULTS else closest(name, self.operating_defaults))
                raise InputError(f"unknown operating parameter {name!r}{hint}")
        op = {**self.operating_defaults, **operating}
        values = ([params[n] for n in params.names()]
                  + [float(op[n]) for n in self.operating_defaults])
        return np.asarray(values, dtype=float)

    def index(self, parameter: str) -> int:
        """Position of ``parameter`` in ``p``."""
        return self.parameter_names.index(parameter)

    def state_index(self, name: str) -> int:
        """Position of state ``name`` in ``x`` (:data:`STATES`).

        Raises
        ------
        InputError
            For an unknown state name.
        """
        try:
            return STATE_NAMES.index(name)
        except ValueError:
            raise InputError(f"unknown state {name!r}{closest(name, STATE_NAMES)}") from None

    def state_vector(self, **physical: float) -> np.ndarray:
        """Scaled ``x`` with the named states at the given physical values, the rest zero.

        ``state_vector(piston_u_m=1e-6)`` puts 1 um of piston deviation in ``x`` (scaled:
        1.0). Units are the states' (m, m/s, rad, rad/s).
        """
        x = np.zeros(len(STATE_NAMES))
        for name, value in physical.items():
            i = self.state_index(name)
            x[i] = float(value) / STATE_SCALES[i]
        return x

    def state_values(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Physical values by state name from scaled ``x`` of shape (n_states, ...).

        Raises
        ------
        InputError
            When ``x`` does not have one row per state.
        """
        arr = np.asarray(x, dtype=float)
        if arr.ndim == 0 or arr.shape[0] != len(STATE_NAMES):
            raise InputError(f"state array of shape {arr.shape}: expected {len(STATE_NAMES)} "
                             "rows, one per state")
        return {s.name: arr[i] * s.scale for i, s in enumerate(STATES)}

    # ------------------------------------------------------------------------------
    def _equations(self, s: _Symbols) -> tuple[ca.SX, ca.SX, list[str], ca.SX]:
        pv = s.pv
        x = dict(zip(STATE_NAMES, ca.vertsplit(s.x * ca.DM(STATE_SCALES)), strict=True))
        kn = (_Knobs(**{name: pv[name] for name in TEST_KNOB_DEFAULTS}) if self.test_knobs
              else _Knobs())
        kin = _kinematics(pv, s.t)
        exc = _excitation(pv, s.t, kin, kn)
        piston = _piston_and_journal(x, pv, kin, exc, kn)
        mesh = _timing_gear(x, pv, kn)
        trains = _valve_trains(x, pv, s.p, kin, kn)
        a_c, a_m = _torsion(x, pv, kin, exc, piston, mesh, trains, kn)
        rates = _state_rates(x, piston, a_c, a_m, trains)
        xdot = ca.vertcat(*(rates[name] for name in STATE_NAMES))
        names, ys = _outputs(x, pv, kin, exc, piston, mesh, trains, a_c, a_m)
        return xdot, ca.vertcat(*ys), names, _energy(x, pv, piston, mesh, trains)

    # ------------------------------------------------------------------------------
    @cached_property
    def output_index(self) -> dict[str, int]:
        """Output name -> row of :attr:`outputs`."""
        return {n: i for i, n in enumerate(self.output_names)}
