"""The coupled TF85 engine: one multi-degree-of-freedom state-space model in CasADi SX.

States (all are deviations from the rigid, kinematic motion at the governed speed)
-------------------------------------------------------------------------------------
=========  =========================================================  ======  ========
index      state                                                      unit    scale
=========  =========================================================  ======  ========
0, 1       piston: bore-axis deviation u and its rate                  m, m/s  1e-6, 1e-3
2, 3       crank throw twist relative to the flywheel, and its rate    rad     1e-6, 1e-3
4, 5       camshaft twist relative to half crank angle, and its rate   rad     1e-6, 1e-3
6..11      intake valve train: tappet, rocker (pushrod side), valve    m, m/s  1e-6, 1e-3
12..17     exhaust valve train, same order                             m, m/s  1e-6, 1e-3
18, 19     piston lateral (secondary) motion across the skirt clearance m, m/s 1e-6, 1e-3
20, 21     crank journal motion along the bore axis in its bearings    m, m/s  1e-6, 1e-3
=========  =========================================================  ======  ========

The integrator works on scaled states ``x_phys = scale * x`` so that one absolute
tolerance means the same (nm, um/s) for every state.

Equations
---------
crank angle ``phi = omega t + phi0``, ``omega = 2 pi rpm / 60`` (flywheel at governed speed).

* piston: ``m_p u'' = F_p - F_rod``, ``F_rod = k_p e + c_p e'`` with the con-rod/oil-film
  deformation ``e = u - g(phi) th_c - z_j - tan(beta) y`` and ``F_p = (p_cyl - p_in) A_p +
  F_inertia``; ``g(phi)`` is the exact crank-slider factor (``cylinder.torque_arm``),
  ``beta`` the con-rod angle.
* piston secondary motion: ``m_p y'' = tan(beta) F_rod - F_skirt(y, y') + F_fault``, the
  skirt crossing its clearance (smooth dead zone): the thrust reversal near TDC makes the
  piston slap; rough-contact noise and slap pulses of a fault act here.
* crank journal: ``m_j z_j'' = F_rod - F_bearing(z_j, z_j')`` in the main-bearing
  clearance (smooth dead zone): load reversals make a loosened bearing knock.
* crankshaft: ``J_c th_c'' + c_c th_c' + k_c th_c = g(phi) F_rod - r_b1 F_mesh + T_fault``.

The couplings through ``e`` are symmetric (``F_rod`` acts on every coordinate with the
lever ``de/dq``), so the undamped, unforced system conserves energy.
* timing gear (2:1): ``delta = r_b1 th_c - r_b2 th_m`` along the line of action,
  ``F_mesh = k_g D(delta) + (c_g D'(delta) + c_oil) delta'`` with ``D`` the smooth
  backlash dead zone and ``D'`` in [0, 1] the contact indicator.
* camshaft: ``J_m th_m'' = r_b2 F_mesh - sum_valves F_cam h'(psi) - c_m th_m' - T_drag``,
  cam angle ``psi = phi / 2 + th_m``.
* valve trains: ``valvetrain.valve_train_forces`` (cam contact, pushrod, rocker contact,
  preloaded spring, seat).

With ``couple_* = 0`` a subsystem is cut loose: the piston alone is the textbook
``m_p x'' + c_p x' + k_p x = F_p``, the crank alone is driven by ``g(phi) F_p`` (the
source paper's form), the cam alone by the mesh, and the valve trains by the
kinematic cam.

Outputs: sensor-equivalent vibration
------------------------------------
Each component's vibration is the deviation from kinematic motion, times a calibrated
transmission-path gain to the point a casing accelerometer would sit (README,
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
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from enginehealth import COMPONENTS
from enginehealth.model import cylinder, smooth, valvetrain
from enginehealth.model.parameters import ParameterSet

DEG = math.pi / 180.0
SQRT2 = math.sqrt(2.0)

#: Number of tones in the seeded multi-tone "rough contact" noise of the piston fault.
N_NOISE_TONES = 24
#: Slots for sharp crankshaft torque spikes (crank angles in the 720-degree cycle).
N_CRANK_SPIKES = 4
#: Slots for piston slap impacts (crank angles in the 720-degree cycle).
N_PISTON_SLAPS = 2

STATE_NAMES: tuple[str, ...] = (
    "piston_u_m", "piston_v_m_s",
    "crank_twist_rad", "crank_rate_rad_s",
    "cam_twist_rad", "cam_rate_rad_s",
    "intake_tappet_m", "intake_tappet_m_s", "intake_rocker_m", "intake_rocker_m_s",
    "intake_valve_m", "intake_valve_m_s",
    "exhaust_tappet_m", "exhaust_tappet_m_s", "exhaust_rocker_m", "exhaust_rocker_m_s",
    "exhaust_valve_m", "exhaust_valve_m_s",
    "piston_lateral_m", "piston_lateral_m_s",
    "journal_m", "journal_m_s",
)
STATE_SCALES = np.array([1e-6 if i % 2 == 0 else 1e-3 for i in range(len(STATE_NAMES))])

#: Operating point, test switches and fault excitation: numbers that enter through p
#: next to the ParameterSet, with their defaults.
OPERATING_DEFAULTS: dict[str, float] = {
    "rpm": 1600.0,                      # governed crank speed [rev/min]
    "load": 0.75,                       # fuel fraction of full load [-]
    "crank_angle0_deg": 0.0,            # crank angle at t = 0 [deg from firing TDC]
    "couple_piston_crank": 1.0,         # 1 = coupled, 0 = cut loose (tests)
    "couple_crank_cam": 1.0,
    "couple_cam_valves": 1.0,
    "gas_force_scale": 1.0,             # multiplies the gas force (tests)
    "inertia_force_scale": 1.0,         # multiplies the reciprocating inertia force
    "test_force_amplitude_n": 0.0,      # sine force on the piston (analytic tests) [N]
    "test_force_frequency_hz": 0.0,
    "piston_noise_rms_n": 0.0,          # rough piston/liner contact noise [N RMS]
    "piston_noise_start_deg": 135.0,    # noise window within each revolution [deg]
    "piston_noise_end_deg": 360.0,
    "piston_slap_force_n": 0.0,         # peak of each slap pulse [N]
    "piston_slap_width_deg": 1.5,
    "crank_spike_torque_n_m": 0.0,      # peak of each bearing-knock torque spike [N m]
    "crank_spike_width_deg": 1.0,
}
for _k in range(N_NOISE_TONES):
    OPERATING_DEFAULTS[f"noise_tone{_k}_hz"] = 1000.0
    OPERATING_DEFAULTS[f"noise_tone{_k}_phase_rad"] = 0.0
for _k in range(N_PISTON_SLAPS):
    OPERATING_DEFAULTS[f"piston_slap{_k}_deg"] = 0.0
for _k in range(N_CRANK_SPIKES):
    OPERATING_DEFAULTS[f"crank_spike{_k}_deg"] = 0.0
del _k


@dataclass(frozen=True)
class _Symbols:
    t: ca.SX
    x: ca.SX
    p: ca.SX
    pv: dict[str, ca.SX]


class EngineModel:
    """The coupled engine, built once as CasADi SX and frozen.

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
        Order of ``p``: the ParameterSet's names, then ``OPERATING_DEFAULTS``.
    """

    def __init__(self) -> None:
        self.parameter_names: tuple[str, ...] = (
            tuple(ParameterSet.default().names()) + tuple(OPERATING_DEFAULTS))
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
        """Numeric ``p`` from a ParameterSet and operating values (unknown keys rejected)."""
        params = params or ParameterSet.default()
        unknown = set(operating) - set(OPERATING_DEFAULTS)
        if unknown:
            raise KeyError(f"unknown operating parameter(s): {', '.join(sorted(unknown))}")
        op = {**OPERATING_DEFAULTS, **operating}
        values = [params[n] for n in params.names()] + [float(op[n]) for n in OPERATING_DEFAULTS]
        return np.asarray(values, dtype=float)

    def index(self, parameter: str) -> int:
        """Position of ``parameter`` in ``p``."""
        return self.parameter_names.index(parameter)

    # ------------------------------------------------------------------------------
    def _equations(self, s: _Symbols) -> tuple[ca.SX, ca.SX, list[str], ca.SX]:
        pv, t = s.pv, s.t
        xs = s.x * ca.DM(STATE_SCALES)  # physical states
        (u, v_u, th_c, w_c, th_m, w_m) = (xs[i] for i in range(6))
        (y_l, v_l, z_j, v_j) = (xs[i] for i in range(18, 22))
        trains = {
            "intake": dict(zip(("zt", "vt", "zr", "vr", "zv", "vv"),
                               (xs[i] for i in range(6, 12)), strict=True)),
            "exhaust": dict(zip(("zt", "vt", "zr", "vr", "zv", "vv"),
                                (xs[i] for i in range(12, 18)), strict=True)),
        }
        c_pc = pv["couple_piston_crank"]
        c_cc = pv["couple_crank_cam"]
        c_cv = pv["couple_cam_valves"]

        omega = 2.0 * math.pi * pv["rpm"] / 60.0
        phi = omega * t + pv["crank_angle0_deg"] * DEG
        r = pv["stroke_m"] / 2.0
        l_rod = pv["conrod_length_m"]
        area = math.pi / 4.0 * pv["bore_m"] ** 2

        # ---- excitation ---------------------------------------------------------
        p_cyl = cylinder.cylinder_pressure(phi, pv["load"], pv, pv["rpm"])
        f_gas = pv["gas_force_scale"] * (p_cyl - pv["intake_pressure_pa"]) * area
        f_inertia = pv["inertia_force_scale"] * cylinder.reciprocating_inertia_force(
            phi, omega, pv["reciprocating_mass_kg"], r, l_rod)
        f_test = pv["test_force_amplitude_n"] * ca.sin(2.0 * math.pi
                                                       * pv["test_force_frequency_hz"] * t)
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
        f_piston = f_gas + f_inertia + f_test

        # ---- piston, its secondary motion, crank journal --------------------------------
        g = cylinder.torque_arm(phi, r, l_rod)
        g_dot = ca.jacobian(g, t)
        tan_b = cylinder.rod_angle_tangent(phi, r, l_rod)
        tan_b_dot = ca.jacobian(tan_b, t)
        k_p, c_p = pv["piston_stiffness_n_m"], pv["piston_damping_n_s_m"]
        m_p = pv["piston_mass_kg"]
        e = u - c_pc * (g * th_c + z_j + tan_b * y_l)
        e_dot = v_u - c_pc * (g * w_c + g_dot * th_c + v_j + tan_b * v_l + tan_b_dot * y_l)
        f_rod = k_p * e + c_p * e_dot
        a_u = (f_piston - f_rod) / m_p
        frac = pv["backlash_smoothing"]
        half_s, eps_s = 0.5 * pv["skirt_clearance_m"], frac * pv["skirt_clearance_m"]
        f_skirt = (pv["skirt_stiffness_n_m"] * smooth.dead_zone(y_l, half_s, eps_s)
                   + (pv["skirt_damping_n_s_m"] * smooth.dead_zone_slope(y_l, half_s, eps_s)
                      + pv["skirt_oil_damping_n_s_m"]) * v_l)
        a_l = (c_pc * tan_b * f_rod - f_skirt + f_fault) / m_p
        half_b, eps_b = 0.5 * pv["bearing_clearance_m"], frac * pv["bearing_clearance_m"]
        f_bearing = (pv["bearing_stiffness_n_m"] * smooth.dead_zone(z_j, half_b, eps_b)
                     + (pv["bearing_damping_n_s_m"] * smooth.dead_zone_slope(z_j, half_b, eps_b)
                        + pv["bearing_oil_damping_n_s_m"]) * v_j)
        a_j = (c_pc * f_rod - f_bearing) / pv["journal_mass_kg"]

        # ---- timing gear -----------------------------------------------------------
        r_b1 = pv["crank_gear_base_radius_m"]
        r_b2 = 2.0 * r_b1
        k_g = pv["mesh_stiffness_per_width_n_m2"] * pv["face_width_m"]
        half_gap = 0.5 * pv["backlash_m"]
        eps_g = pv["backlash_smoothing"] * pv["backlash_m"]
        delta = r_b1 * th_c - r_b2 * th_m
        delta_dot = r_b1 * w_c - r_b2 * w_m
        f_mesh = c_cc * (k_g * smooth.dead_zone(delta, half_gap, eps_g)
                         + (pv["mesh_damping_n_s_m"]
                            * smooth.dead_zone_slope(delta, half_gap, eps_g)
                            + pv["oil_squeeze_damping_n_s_m"]) * delta_dot)

        # ---- camshaft and valve trains -------------------------------------------------
        psi0 = phi / 2.0
        psi = psi0 + c_cv * th_m
        psi_rate0 = omega / 2.0
        psi_rate = psi_rate0 + c_cv * w_m
        q = ca.SX.sym("q")
        lift_max = pv["max_valve_lift_m"] / pv["rocker_ratio"]
        cam_load_torque = 0.0
        accel: dict[str, dict[str, ca.SX]] = {}
        potential = 0.0
        extra: dict[str, ca.SX] = {}
        for name, (o, c) in {"intake": ("ivo_deg", "ivc_deg"),
                             "exhaust": ("evo_deg", "evc_deg")}.items():
            h_q = valvetrain.cam_lift(q, pv[o], pv[c], lift_max)
            dh_q = ca.jacobian(h_q, q)
            ddh_q = ca.jacobian(dh_q, q)
            h = ca.Function(f"{name}_lift", [q, s.p], [h_q, dh_q, ddh_q])
            h0, dh0, ddh0 = h(psi0, s.p)
            h1, dh1, _ = h(psi, s.p)
            cam = {"h0": h0, "h0_dot": dh0 * psi_rate0, "h0_ddot": ddh0 * psi_rate0 ** 2,
                   "h": h1, "h_dot": dh1 * psi_rate}
            res = valvetrain.valve_train_forces(name, trains[name], cam, pv)
            accel[name] = res
            cam_load_torque += res["cam_force"] * dh1
            potential += res["potential"]
            extra[f"{name}_valve_lift_m"] = res["valve_lift"]
            extra[f"{name}_cam_force_n"] = res["cam_force"]
            extra[f"{name}_valve_vibration_m_s"] = trains[name]["vv"]

        j_c, k_c, c_c = (pv["crank_inertia_kg_m2"], pv["crank_stiffness_n_m_rad"],
                         pv["crank_damping_n_m_s_rad"])
        drive = g * (c_pc * f_rod + (1.0 - c_pc) * f_piston)
        a_c = (drive - k_c * th_c - c_c * w_c - r_b1 * f_mesh + t_fault) / j_c
        a_m = (r_b2 * f_mesh - c_cv * cam_load_torque - pv["cam_bearing_damping_n_m_s_rad"] * w_m
               - c_cc * pv["cam_drag_torque_n_m"]) / pv["cam_inertia_kg_m2"]

        xdot = ca.vertcat(v_u, a_u, w_c, a_c, w_m, a_m,
                          *[accel["intake"][k] if k.startswith("a") else trains["intake"][k]
                            for k in ("vt", "at", "vr", "ar", "vv", "av")],
                          *[accel["exhaust"][k] if k.startswith("a") else trains["exhaust"][k]
                            for k in ("vt", "at", "vr", "ar", "vv", "av")],
                          v_l, a_l, v_j, a_j)

        # ---- sensor-equivalent outputs ---------------------------------------------------
        rb = pv["cam_base_radius_m"]
        raw = {
            "piston": ((u + y_l) / SQRT2, (v_u + v_l) / SQRT2, (a_u + a_l) / SQRT2),
            "crankshaft": ((th_c * r + z_j) / SQRT2, (w_c * r + v_j) / SQRT2,
                           (a_c * r + a_j) / SQRT2),
            "camshaft": (th_m * rb, w_m * rb, a_m * rb),
            "timing_gear": (delta, delta_dot, r_b1 * a_c - r_b2 * a_m),
            "valve_train": (trains["intake"]["zv"] + trains["exhaust"]["zv"],
                            trains["intake"]["vv"] + trains["exhaust"]["vv"],
                            accel["intake"]["av"] + accel["exhaust"]["av"]),
        }
        names: list[str] = []
        ys: list[ca.SX] = []
        for comp in COMPONENTS:
            gain = pv[f"{comp}_path_gain"]
            d, vel, acc = raw[comp]
            names += [f"{comp}_velocity_mm_s", f"{comp}_displacement_m", f"{comp}_accel_m_s2"]
            ys += [1e3 * gain * vel, gain * d, gain * acc]
        names += ["cylinder_pressure_pa", "crank_deg", "gas_torque_n_m", "mesh_force_n"]
        ys += [p_cyl, ca.fmod(phi / DEG + 720.0 * 8, 720.0), g * f_piston, f_mesh]
        extra.update({
            "piston_axial_velocity_m_s": v_u, "piston_lateral_velocity_m_s": v_l,
            "crank_torsion_velocity_m_s": w_c * r, "journal_velocity_m_s": v_j,
            "skirt_force_n": f_skirt, "bearing_force_n": f_bearing, "rod_force_n": f_rod,
        })
        for k, val in extra.items():
            names.append(k)
            ys.append(val)

        kinetic = 0.5 * (m_p * v_u ** 2 + m_p * v_l ** 2 + pv["journal_mass_kg"] * v_j ** 2
                         + j_c * w_c ** 2 + pv["cam_inertia_kg_m2"] * w_m ** 2)
        for name in ("intake", "exhaust"):
            z = trains[name]
            kinetic += 0.5 * (pv["tappet_mass_kg"] * z["vt"] ** 2
                              + pv["rocker_mass_kg"] * z["vr"] ** 2
                              + pv["valve_mass_kg"] * z["vv"] ** 2)
        potential += (0.5 * k_p * e ** 2 + 0.5 * k_c * th_c ** 2
                      + c_cc * k_g * smooth.dead_zone_potential(delta, half_gap, eps_g)
                      + pv["skirt_stiffness_n_m"] * smooth.dead_zone_potential(y_l, half_s, eps_s)
                      + pv["bearing_stiffness_n_m"]
                      * smooth.dead_zone_potential(z_j, half_b, eps_b))
        return xdot, ca.vertcat(*ys), names, kinetic + potential

    # ------------------------------------------------------------------------------
    @cached_property
    def output_index(self) -> dict[str, int]:
        """Output name -> row of :attr:`outputs`."""
        return {n: i for i, n in enumerate(self.output_names)}


_MODEL: EngineModel | None = None


def engine_model() -> EngineModel:
    """The process-wide model, built on first use (building takes about a second)."""
    global _MODEL
    if _MODEL is None:
        _MODEL = EngineModel()
    return _MODEL
