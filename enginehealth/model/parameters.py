"""The TF85 parameter set: every value with its unit, its allowed range and its source.

Parameters are grouped by subsystem. Each entry is a :class:`Param`; the unit is part of
the key (``"crank_radius_m"``), SI throughout. Sources follow ``shared/domain.md``:

* ``datasheet`` -- Yanmar TF85 dealer listing,
* ``derived``   -- computed from datasheet values (see the small functions below),
* ``standard``  -- ISO 6336-1 or the Yanmar service manuals,
* ``literature``-- a published correlation, named in the note (Chen-Flynn friction),
* ``estimate``  -- engineering judgement (domain.md §2), to be replaced by better data,
* ``calibrated``-- chosen so that the model reproduces the source study's qualitative
  results (docs/parameters.md, "Calibration").

A :class:`ParameterSet` is immutable; :meth:`ParameterSet.with_overrides` returns a new,
validated set, and :meth:`ParameterSet.from_toml_table` reads ``[parameters.<group>]``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any

from enginehealth.config import check_keys, closest, number
from enginehealth.errors import ConfigError

#: Prior distributions of a parameter: what is known of it before an engine's records.
PRIOR_KINDS = ("lognormal", "normal", "none")


@dataclass(frozen=True)
class Prior:
    """What is known of a parameter's value on a particular engine before calibration.

    Attributes
    ----------
    kind : str
        ``lognormal`` (a positive physical quantity: ``log value`` is normal),
        ``normal`` (an angle or a signed quantity) or ``none`` (a datasheet or derived
        value, a numerical setting, or a fault field: not calibrated).
    sd : float
        Spread at one standard deviation: of ``log value`` for ``lognormal`` (0.10 = a
        factor 1.105), in the parameter's own unit for ``normal``; 0 for ``none``.
    note : str
        Why this spread (domain.md section 8 and the parameter's source).
    """

    kind: str = "none"
    sd: float = 0.0
    note: str = ""

    def __post_init__(self) -> None:
        if self.kind not in PRIOR_KINDS:
            raise ConfigError(f"prior kind {self.kind!r} must be one of {', '.join(PRIOR_KINDS)}")
        if not (math.isfinite(self.sd) and self.sd >= 0.0) or (self.kind == "none") != (
                self.sd == 0.0):
            raise ConfigError(f"prior sd {self.sd!r} must be finite and > 0 (0 for 'none')")

    def interval(self, value: float, z: float = 1.96) -> tuple[float, float]:
        """The central interval of ``z`` standard deviations about ``value``."""
        if self.kind == "lognormal":
            return value * math.exp(-z * self.sd), value * math.exp(z * self.sd)
        return value - z * self.sd, value + z * self.sd

    def describe(self) -> str:
        """``lognormal, x/÷1.22`` / ``normal, ±1 deg``-style text for tables."""
        if self.kind == "lognormal":
            return f"lognormal, x/÷{math.exp(self.sd):.3g}"
        if self.kind == "normal":
            return f"normal, ±{self.sd:g}"
        return "none"


NO_PRIOR = Prior()


@dataclass(frozen=True)
class Param:
    """One physical parameter.

    Attributes
    ----------
    value : float
        Value in the SI unit named by the key's suffix.
    lo, hi : float
        Allowed closed range (physical or plausibility bounds).
    source : str
        ``datasheet``, ``derived``, ``standard``, ``literature``, ``estimate`` or
        ``calibrated``.
    note : str
        What it is and where the number comes from.
    prior : Prior
        Its uncertainty on a particular engine (:data:`PRIORS`).
    """

    value: float
    lo: float
    hi: float
    source: str
    note: str
    prior: Prior = NO_PRIOR


def _p(value: float, lo: float, hi: float, source: str, note: str) -> Param:
    return Param(float(value), float(lo), float(hi), source, note)


# --------------------------------------------------------------------------------------
# Default TF85 values. Group names double as TOML table names: [parameters.<group>].
# --------------------------------------------------------------------------------------
_DEFAULTS: dict[str, dict[str, Param]] = {
    "crank_slider": {
        "bore_m": _p(0.085, 0.03, 0.3, "datasheet", "cylinder bore, 85 mm"),
        "stroke_m": _p(0.087, 0.03, 0.4, "datasheet", "piston stroke, 87 mm"),
        "conrod_length_m": _p(0.145, 0.05, 1.0, "estimate",
                              "con-rod centre distance; lambda = r/l about 0.30"),
        "reciprocating_mass_kg": _p(1.9, 0.1, 50.0, "estimate",
                                    "piston+pin+rings 0.9 kg plus con-rod share 1.0 kg"),
    },
    "combustion": {
        "compression_ratio": _p(19.0, 12.0, 25.0, "estimate",
                                "17.5-20 on similar single-cylinder marine diesels"),
        "intake_pressure_pa": _p(1.0e5, 0.5e5, 4.0e5, "estimate",
                                 "naturally aspirated: ambient, 1 bar"),
        "polytropic_exponent": _p(1.35, 1.1, 1.45, "estimate",
                                  "compression/expansion polytropic index n"),
        "full_load_pressure_ratio": _p(3.54, 1.0, 5.0, "calibrated",
                                       "fired/motored pressure ratio after combustion at full "
                                       "load and 1600 rpm; with the Chen-Flynn friction it "
                                       "gives the datasheet's 33.8 N m brake torque at "
                                       "1600 rpm"),
        "rated_speed_fuel_fraction": _p(0.914, 0.3, 1.0, "calibrated",
                                        "full-load fuel per cycle at rated speed (2200 rpm) "
                                        "over that at maximum-torque speed (1600 rpm); "
                                        "linear in between and beyond, flat below 1600 rpm "
                                        "(the fuel-limit curve of the governor); gives the "
                                        "datasheet's 6.3 kW brake power at 2200 rpm"),
        "injection_timing_deg": _p(-9.76, -30.0, 0.0, "estimate",
                                   "static start of injection (0 = firing TDC); with the "
                                   "ignition delay it puts the start of combustion at "
                                   "-4 deg at 1600 rpm"),
        "ignition_delay_ms": _p(0.6, 0.1, 3.0, "estimate",
                                "ignition delay of a DI diesel, about constant in time, so "
                                "combustion starts later in crank degrees at higher speed"),
        "duration_speed_exponent": _p(0.25, 0.0, 1.0, "estimate",
                                      "burn durations in crank degrees grow as "
                                      "(rpm / 1600)^this (faster mixing does not keep up)"),
        "premixed_fraction": _p(0.15, 0.0, 1.0, "estimate", "double Wiebe premixed share"),
        "premixed_duration_deg": _p(10.0, 2.0, 40.0, "estimate",
                                    "premixed burn duration at 1600 rpm"),
        "diffusion_duration_deg": _p(60.0, 10.0, 120.0, "estimate",
                                     "diffusion burn duration at 1600 rpm"),
        "wiebe_a": _p(6.9, 1.0, 10.0, "estimate", "Wiebe efficiency factor, 99.9 % burned"),
        "wiebe_m_premixed": _p(2.0, 0.0, 5.0, "estimate", "Wiebe form factor, premixed"),
        "wiebe_m_diffusion": _p(1.0, 0.0, 5.0, "estimate", "Wiebe form factor, diffusion"),
        "gas_exchange_width_deg": _p(8.0, 1.0, 30.0, "estimate",
                                     "smooth width of the valve events in the pressure model"),
    },
    "friction": {
        "fmep_constant_pa": _p(0.137e5, 0.0, 2.0e5, "literature",
                               "Chen-Flynn FMEP constant A, 0.137 bar (Chen & Flynn, SAE "
                               "650733, single-cylinder DI diesel)"),
        "fmep_peak_pressure_factor": _p(0.005, 0.0, 0.05, "literature",
                                        "Chen-Flynn FMEP factor B on the peak cylinder "
                                        "pressure, 1/200 (SAE 650733)"),
        "fmep_piston_speed_pa_s_m": _p(0.162e5, 0.0, 1.0e5, "literature",
                                       "Chen-Flynn FMEP factor C on the mean piston speed, "
                                       "0.162 bar s/m (SAE 650733)"),
        "fmep_piston_speed_sq_pa_s2_m2": _p(0.0, 0.0, 1.0e4, "literature",
                                            "Chen-Flynn FMEP factor D on the squared mean "
                                            "piston speed; 0 in SAE 650733's fit"),
        "friction_smoothing_speed_rad_s": _p(1.0, 1e-3, 10.0, "estimate",
                                             "speed of the smooth tanh sign of the friction "
                                             "torque (about 10 rev/min): tanh = 1 to double "
                                             "precision at any running speed"),
    },
    "piston": {
        "piston_mass_kg": _p(0.9, 0.1, 20.0, "estimate", "piston, pin and rings"),
        "piston_stiffness_n_m": _p(2.0e8, 1.0e6, 1.0e11, "estimate",
                                   "axial stiffness of con-rod, pin and bearing oil films; "
                                   "steel rod EA/L about 4e8 N/m in series with oil films"),
        "piston_damping_n_s_m": _p(4.0e3, 0.0, 1.0e6, "calibrated",
                                   "piston/liner and bearing damping, about 15 % critical"),
        "skirt_clearance_m": _p(6.0e-5, 1e-6, 1e-3, "estimate",
                                "diametral skirt-to-liner clearance: lateral free play of the "
                                "piston (0.04-0.08 mm for an 85 mm aluminium piston)"),
        "skirt_stiffness_n_m": _p(5.0e7, 1e5, 1e10, "estimate",
                                  "oil film and liner wall once the skirt touches a side"),
        "skirt_damping_n_s_m": _p(2.0e3, 0.0, 1e6, "estimate",
                                  "skirt oil-film squeeze damping in contact, about 15 % "
                                  "critical"),
        "skirt_oil_damping_n_s_m": _p(100.0, 0.0, 1e5, "estimate",
                                      "oil squeeze damping with the skirt centred in the "
                                      "clearance; it grows as (h_c / h)^3 towards the liner "
                                      "(Reynolds squeeze film, smooth.squeeze_factor)"),
        "skirt_film_min_m": _p(1.0e-5, 1e-8, 1e-3, "estimate",
                               "film between skirt and liner where the squeeze-film law "
                               "gives way to the skirt contact: the machined striations of "
                               "an aluminium diesel piston skirt (10-20 um deep), below "
                               "which the skirt is no smooth plate"),
    },
    "crankshaft": {
        "crank_inertia_kg_m2": _p(0.015, 1e-4, 1.0, "estimate", "crank throw, J_c"),
        "crank_stiffness_n_m_rad": _p(1.2e5, 1e3, 1e8, "estimate",
                                      "torsional stiffness throw-flywheel, G*Ip/L for a "
                                      "40 mm journal over 150 mm"),
        "crank_damping_n_m_s_rad": _p(4.0, 0.0, 1e4, "calibrated",
                                      "main-bearing oil film and material damping, about "
                                      "5 % critical"),
        "journal_mass_kg": _p(6.0, 0.5, 100.0, "estimate",
                              "crankshaft mass moving in the main-bearing clearance"),
        "bearing_clearance_m": _p(6.0e-5, 1e-6, 1e-3, "estimate",
                                  "diametral main-bearing clearance (0.04-0.1 mm typical)"),
        "bearing_stiffness_n_m": _p(4.0e8, 1e6, 1e11, "estimate",
                                    "oil-film stiffness of the loaded main bearings"),
        "bearing_damping_n_s_m": _p(1.5e4, 0.0, 1e7, "estimate",
                                    "main-bearing oil-film squeeze damping, about 15 % "
                                    "critical"),
        "bearing_oil_damping_n_s_m": _p(300.0, 0.0, 1e6, "estimate",
                                        "oil damping while the journal crosses the clearance"),
    },
    "timing_gear": {
        "crank_gear_base_radius_m": _p(0.025, 0.005, 0.2, "estimate",
                                       "crank gear base radius; the cam gear is twice as "
                                       "large (ratio 2:1)"),
        "mesh_stiffness_per_width_n_m2": _p(1.75e10, 1e9, 1e11, "standard",
                                            "ISO 6336-1 c_gamma_alpha, 17.5 N/(mm um)"),
        "face_width_m": _p(0.015, 0.002, 0.1, "estimate", "gear face width"),
        "mesh_damping_n_s_m": _p(400.0, 0.0, 1e5, "estimate",
                                 "mesh damping incl. lubrication losses, about 1.4 % "
                                 "critical for the mesh mode (2.9 kHz)"),
        "oil_squeeze_damping_n_s_m": _p(100.0, 0.0, 1e4, "estimate",
                                        "oil squeeze damping with the teeth centred in the "
                                        "backlash; it grows as (h_c / h)^3 towards a flank "
                                        "(Reynolds squeeze film, smooth.squeeze_factor): "
                                        "2 mu b L^3 / (gap/2)^3 with mu 0.01 Pa s (SAE 30 "
                                        "hot), face b 15 mm, land L 3.5 mm"),
        "backlash_m": _p(1.0e-4, 1e-6, 1e-3, "standard",
                         "0.05-0.15 mm new (Yanmar service manuals)"),
        "mesh_film_min_m": _p(5.0e-6, 1e-8, 1e-4, "estimate",
                              "film between the flanks where the Reynolds squeeze-film law "
                              "of the backlash oil gives way to the flank contact: the "
                              "profile form deviation of hobbed timing gears (ISO 1328-1 "
                              "grade 8, module ~2 mm: 5-10 um), below which the flanks are "
                              "no parallel plates"),
        "backlash_smoothing": _p(5.0e-4, 1e-4, 0.2, "estimate",
                                 "half-width of the rounded edge of the clearance laws as a "
                                 "fraction of the gap (backlash, skirt and bearing; 0.05 um "
                                 "of backlash): halving it moves no ISO RMS by 0.3 % "
                                 "(README, Contact laws)"),
    },
    "camshaft": {
        "cam_inertia_kg_m2": _p(2.0e-3, 1e-5, 0.1, "estimate",
                                "camshaft with gear and lobes"),
        "cam_bearing_damping_n_m_s_rad": _p(0.05, 0.0, 100.0, "estimate",
                                            "camshaft journal oil damping"),
        "cam_drag_torque_n_m": _p(0.3, 0.0, 20.0, "estimate",
                                  "mean friction torque of camshaft and accessories"),
        "cam_base_radius_m": _p(0.015, 0.005, 0.05, "estimate",
                                "base circle radius; sensor-equivalent radius"),
    },
    "valve_train": {
        "tappet_mass_kg": _p(0.08, 0.005, 1.0, "estimate", "tappet plus half the pushrod"),
        "rocker_mass_kg": _p(0.06, 0.005, 1.0, "estimate",
                             "rocker inertia over the pushrod arm squared plus half the "
                             "pushrod"),
        "valve_mass_kg": _p(0.07, 0.005, 1.0, "estimate",
                            "valve 0.05 kg plus a third of the spring and the retainer"),
        "rocker_ratio": _p(1.4, 1.0, 2.5, "estimate", "valve lift over pushrod lift"),
        "max_valve_lift_m": _p(8.5e-3, 1e-3, 0.03, "estimate", "maximum valve lift"),
        "cam_contact_stiffness_n_m": _p(8.0e7, 1e6, 1e10, "estimate",
                                        "Hertzian line contact cam/tappet"),
        "pushrod_stiffness_n_m": _p(3.0e7, 1e6, 1e10, "estimate",
                                    "steel pushrod EA/L with end cups"),
        "rocker_contact_stiffness_n_m": _p(3.0e7, 1e6, 1e10, "estimate",
                                           "rocker tip / valve stem contact and bending"),
        "seat_stiffness_n_m": _p(1.0e8, 1e6, 1e10, "estimate", "valve / seat contact"),
        "valve_lash_m": _p(0.0, 0.0, 2.0e-3, "estimate",
                           "running valve clearance between rocker tip and valve stem "
                           "beyond the correct setting: 0 for a correctly adjusted valve "
                           "(the hot running clearance is small against the excess a "
                           "fault adds; analogues 0.15-0.25 mm intake, 0.45-0.55 mm "
                           "exhaust cold, Yanmar 6LY3)"),
        "valve_spring_stiffness_n_m": _p(3.0e4, 1e3, 1e6, "estimate", "about 30 N/mm"),
        "valve_spring_preload_n": _p(200.0, 0.0, 2000.0, "estimate", "installed preload"),
        "contact_damping_ratio": _p(0.08, 0.0, 1.0, "estimate",
                                    "damping ratio of each contact and the pushrod"),
        "contact_smoothing_m": _p(1.0e-8, 1e-9, 1e-5, "estimate",
                                  "half-width of the rounded edge of the one-sided "
                                  "valve-train contact laws (cam, rocker tip, seat), far "
                                  "below their static compressions (2-10 um)"),
        "ivo_deg": _p(345.0, 300.0, 380.0, "estimate", "intake opens 15 deg bTDC (gas exchange)"),
        "ivc_deg": _p(580.0, 540.0, 620.0, "estimate", "intake closes 40 deg aBDC"),
        "evo_deg": _p(135.0, 90.0, 180.0, "estimate", "exhaust opens 45 deg bBDC"),
        "evc_deg": _p(372.0, 340.0, 400.0, "estimate", "exhaust closes 12 deg aTDC"),
    },
    "sensors": {
        "piston_path_gain": _p(0.04, 1e-4, 10.0, "calibrated",
                               "transmission from piston secondary motion to the block "
                               "sensor (README, Calibration)"),
        "crankshaft_path_gain": _p(0.055, 1e-4, 10.0, "calibrated",
                                   "transmission from crank-pin torsional velocity to the "
                                   "main-bearing sensor"),
        "camshaft_path_gain": _p(0.17, 1e-4, 10.0, "calibrated",
                                 "transmission from cam base-circle velocity to the "
                                 "cam-bearing sensor"),
        "timing_gear_path_gain": _p(0.065, 1e-4, 10.0, "calibrated",
                                    "transmission from mesh transmission-error rate to the "
                                    "gear-case sensor"),
        "valve_train_path_gain": _p(0.11, 1e-4, 10.0, "calibrated",
                                    "transmission from valve vibration to the cylinder-head "
                                    "sensor"),
    },
}

SOURCES = ("datasheet", "derived", "standard", "literature", "estimate", "calibrated")

# --------------------------------------------------------------------------------------
# Priors: how far a particular TF85 may sit from each value (domain.md section 8). The
# spreads are one standard deviation; log-normal spreads are of log(value).
# --------------------------------------------------------------------------------------
_MASS = Prior("lognormal", 0.10, "mass or inertia of a cast or forged part from drawings: "
              "known to about 10 % (a few % once weighed)")
_GEOMETRY = Prior("lognormal", 0.03, "a dimension from drawings of similar engines: a few %")
_STRUCTURE = Prior("lognormal", 0.20, "structural stiffness estimated from geometry and "
                   "material: about 20 %")
_CONTACT = Prior("lognormal", 0.30, "Hertzian, flank or oil-film contact stiffness: depends "
                 "on geometry and surface finish, tens of percent")
_OIL = Prior("lognormal", 0.35, "oil-film damping scales with viscosity, which halves "
             "between 80 and 100 degC for an SAE 30 oil: uncertain by a factor")
_DAMPING = Prior("lognormal", 0.30, "structural and contact damping estimated as a share of "
                 "critical: about 30 %")
_CLEARANCE = Prior("lognormal", 0.18, "a new engine's clearance lies anywhere in the "
                   "manual's range (0.045-0.08 mm about 0.06 mm: x/÷1.2 at one sd)")
_FILM = Prior("lognormal", 0.30, "surface finish (machined striations, gear form deviation) "
              "of a particular part: tens of percent")
_COMBUSTION = Prior("lognormal", 0.15, "shape of the heat release of a DI diesel, from "
                    "analogues: about 15 %")
_LITERATURE = Prior("lognormal", 0.25, "scatter of a published correlation about its fit")
_TIMING = Prior("normal", 2.0, "valve event from analogues, deg: a cam ground to a few deg")
_NUMERICAL = Prior("none", 0.0, "numerical regularisation of a contact or friction law, not a "
                   "property of the engine (converged: README, Contact laws)")
_PATH = Prior("lognormal", 0.50, "transmission from the part to a casing sensor on this "
              "engine: set so that the model reproduces the source study's levels, not "
              "measured; a factor 1.65 at one sd")

#: The prior of every parameter that has one (the rest: datasheet and derived values).
PRIORS: Mapping[str, Prior] = MappingProxyType({
    "conrod_length_m": _GEOMETRY,
    "reciprocating_mass_kg": _MASS,
    "compression_ratio": Prior("lognormal", 0.04, "17.5-20 on similar engines: 19 +- 0.8"),
    "intake_pressure_pa": Prior("lognormal", 0.03, "ambient pressure and intake losses: 3 %"),
    "polytropic_exponent": Prior("normal", 0.03, "1.32-1.38 for a warm DI diesel"),
    "full_load_pressure_ratio": Prior("lognormal", 0.03, "fitted to the datasheet's torque, "
                                      "which is itself given to a few %"),
    "rated_speed_fuel_fraction": Prior("lognormal", 0.03, "fitted to the datasheet's rated "
                                       "power, given to a few %"),
    "injection_timing_deg": Prior("normal", 1.0, "static injection timing is set within "
                                  "about a degree"),
    "ignition_delay_ms": Prior("lognormal", 0.25, "ignition delay of a DI diesel: "
                               "0.4-0.9 ms with fuel and temperature"),
    "duration_speed_exponent": Prior("normal", 0.1, "0.1-0.4 in published burn-rate fits"),
    "premixed_fraction": Prior("lognormal", 0.30, "premixed share varies with load and "
                               "ignition delay"),
    "premixed_duration_deg": _COMBUSTION,
    "diffusion_duration_deg": _COMBUSTION,
    "wiebe_a": Prior("lognormal", 0.05, "6.9 is 99.9 % burned by definition; 5-7 in fits"),
    "wiebe_m_premixed": _COMBUSTION,
    "wiebe_m_diffusion": _COMBUSTION,
    "gas_exchange_width_deg": Prior("lognormal", 0.25, "smoothing of the valve events in "
                                    "the pressure model, from analogues"),
    "fmep_constant_pa": _LITERATURE,
    "fmep_peak_pressure_factor": _LITERATURE,
    "fmep_piston_speed_pa_s_m": _LITERATURE,
    "fmep_piston_speed_sq_pa_s2_m2": Prior("none", 0.0, "0 in SAE 650733's fit: no "
                                           "quadratic term to calibrate"),
    "friction_smoothing_speed_rad_s": _NUMERICAL,
    "piston_mass_kg": _MASS,
    "piston_stiffness_n_m": _STRUCTURE,
    "piston_damping_n_s_m": _OIL,
    "skirt_clearance_m": _CLEARANCE,
    "skirt_stiffness_n_m": _CONTACT,
    "skirt_damping_n_s_m": _OIL,
    "skirt_oil_damping_n_s_m": _OIL,
    "skirt_film_min_m": _FILM,
    "crank_inertia_kg_m2": _MASS,
    "crank_stiffness_n_m_rad": _STRUCTURE,
    "crank_damping_n_m_s_rad": _OIL,
    "journal_mass_kg": _MASS,
    "bearing_clearance_m": _CLEARANCE,
    "bearing_stiffness_n_m": _CONTACT,
    "bearing_damping_n_s_m": _OIL,
    "bearing_oil_damping_n_s_m": _OIL,
    "crank_gear_base_radius_m": _GEOMETRY,
    "mesh_stiffness_per_width_n_m2": Prior("lognormal", 0.15, "ISO 6336-1's mean value; "
                                           "single pairs scatter about 15 %"),
    "face_width_m": _GEOMETRY,
    "mesh_damping_n_s_m": _DAMPING,
    "oil_squeeze_damping_n_s_m": _OIL,
    "backlash_m": Prior("lognormal", 0.25, "0.05-0.15 mm new (Yanmar service manuals): a "
                        "particular gear pair anywhere in it"),
    "mesh_film_min_m": _FILM,
    "backlash_smoothing": _NUMERICAL,
    "cam_inertia_kg_m2": _MASS,
    "cam_bearing_damping_n_m_s_rad": _OIL,
    "cam_drag_torque_n_m": Prior("lognormal", 0.30, "friction of the camshaft and its "
                                 "accessories: tens of percent"),
    "cam_base_radius_m": _GEOMETRY,
    "tappet_mass_kg": _MASS,
    "rocker_mass_kg": _MASS,
    "valve_mass_kg": _MASS,
    "rocker_ratio": _GEOMETRY,
    "max_valve_lift_m": _GEOMETRY,
    "cam_contact_stiffness_n_m": _CONTACT,
    "pushrod_stiffness_n_m": _STRUCTURE,
    "rocker_contact_stiffness_n_m": _CONTACT,
    "seat_stiffness_n_m": _CONTACT,
    "valve_lash_m": Prior("none", 0.0, "a fault field: 0 on a correctly adjusted valve; its "
                          "excess is the valve-clearance fault, sized by the severity fit"),
    "valve_spring_stiffness_n_m": Prior("lognormal", 0.10, "spring rates are made to about "
                                        "10 %"),
    "valve_spring_preload_n": Prior("lognormal", 0.15, "installed length and spring "
                                    "tolerance: about 15 %"),
    "contact_damping_ratio": _DAMPING,
    "contact_smoothing_m": _NUMERICAL,
    "ivo_deg": _TIMING,
    "ivc_deg": _TIMING,
    "evo_deg": _TIMING,
    "evc_deg": _TIMING,
    "piston_path_gain": _PATH,
    "crankshaft_path_gain": _PATH,
    "camshaft_path_gain": _PATH,
    "timing_gear_path_gain": _PATH,
    "valve_train_path_gain": _PATH,
})


def _with_priors(groups: Mapping[str, Mapping[str, Param]]) -> dict[str, dict[str, Param]]:
    return {g: {n: replace(p, prior=PRIORS.get(n, NO_PRIOR)) for n, p in t.items()}
            for g, t in groups.items()}


_DEFAULTS = _with_priors(_DEFAULTS)


@dataclass(frozen=True)
class ParameterSet:
    """An immutable, validated set of engine parameters grouped by subsystem."""

    groups: Mapping[str, Mapping[str, Param]]

    def __post_init__(self) -> None:
        frozen = {g: MappingProxyType(dict(v)) for g, v in self.groups.items()}
        object.__setattr__(self, "groups", MappingProxyType(frozen))
        self.validate()

    def __reduce__(self) -> tuple[Any, ...]:
        # mapping proxies do not pickle; worker processes receive plain dicts
        return (ParameterSet, ({g: dict(t) for g, t in self.groups.items()},))

    # -- construction -------------------------------------------------------------
    @classmethod
    def default(cls) -> ParameterSet:
        """The TF85 defaults (sources in each :class:`Param`)."""
        return cls(_DEFAULTS)

    def with_overrides(self, overrides: Mapping[str, Mapping[str, Any]],
                       where: str = "parameters") -> ParameterSet:
        """A new set with ``{group: {name: value}}`` replaced; validates names and ranges."""
        if not isinstance(overrides, Mapping):
            raise ConfigError(f"{where}: expected a table of [parameters.<group>] tables, got "
                              f"{type(overrides).__name__} {overrides!r}")
        check_keys(overrides, self.groups.keys(), where)
        new = {g: dict(v) for g, v in self.groups.items()}
        for group, table in overrides.items():
            if not isinstance(table, Mapping):
                raise ConfigError(f"{where}.{group}: expected a table of parameters, got "
                                  f"{type(table).__name__} {table!r}")
            check_keys(table, new[group].keys(), f"{where}.{group}")
            for name, value in table.items():
                old = new[group][name]
                v = number(value, f"{where}.{group}.{name}", old.lo, old.hi)
                new[group][name] = replace(old, value=v, source="user")
        return ParameterSet(new)

    def with_sources(self, sources: Mapping[str, str]) -> ParameterSet:
        """A new set with the ``source`` of each named parameter replaced (a calibration
        names where its values come from)."""
        new = {g: {n: (replace(p, source=sources[n]) if n in sources else p)
                   for n, p in t.items()} for g, t in self.groups.items()}
        return ParameterSet(new)

    @classmethod
    def from_toml_table(cls, table: Mapping[str, Any], where: str) -> ParameterSet:
        """Defaults overridden by a ``[parameters]`` TOML table."""
        return cls.default().with_overrides(table, where)

    # -- access ---------------------------------------------------------------------
    def __getitem__(self, name: str) -> float:
        for table in self.groups.values():
            if name in table:
                return table[name].value
        raise KeyError(f"unknown parameter {name!r}{closest(name, self.names())}")

    def names(self) -> list[str]:
        """All parameter names in group order."""
        return [n for table in self.groups.values() for n in table]

    def param(self, name: str) -> Param:
        """The :class:`Param` record of ``name``."""
        for table in self.groups.values():
            if name in table:
                return table[name]
        raise KeyError(f"unknown parameter {name!r}{closest(name, self.names())}")

    def table(self, priors: bool = False) -> list[dict[str, Any]]:
        """Rows (group, name, value, source, note) for reports; with ``priors`` also each
        prior's kind, spread (``prior_sd``: of log value for log-normal), its 95 %
        interval and why (``prior_note``)."""
        rows = []
        for g, t in self.groups.items():
            for n, p in t.items():
                row: dict[str, Any] = {"group": g, "name": n, "value": p.value,
                                       "source": p.source, "note": p.note}
                if priors:
                    lo, hi = p.prior.interval(p.value)
                    row.update(prior=p.prior.kind, prior_sd=p.prior.sd,
                               prior_lo=lo, prior_hi=hi, prior_note=p.prior.note)
                rows.append(row)
        return rows

    # -- validation -------------------------------------------------------------------
    def validate(self) -> None:
        """Check every value against its range and the cross-parameter constraints."""
        names = self.names()
        if len(names) != len(set(names)):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ConfigError(f"parameter names must be unique across groups: {dup}")
        for group, table in self.groups.items():
            for name, p in table.items():
                if not (p.lo <= p.value <= p.hi) or not math.isfinite(p.value):
                    raise ConfigError(f"parameter {group}.{name} = {p.value:g} is outside "
                                      f"the allowed range [{p.lo:g}, {p.hi:g}]")
        lam = crank_ratio(self)
        if lam >= 0.5:
            raise ConfigError(f"crank_slider: crank radius / con-rod length = {lam:.3f} must be "
                              "below 0.5 (stroke_m / 2 < conrod_length_m / 2)")
        vt = self.groups["valve_train"]
        if not vt["ivo_deg"].value < vt["ivc_deg"].value:
            raise ConfigError("valve_train: ivo_deg must come before ivc_deg")
        if not vt["evo_deg"].value < vt["evc_deg"].value:
            raise ConfigError("valve_train: evo_deg must come before evc_deg")


# --------------------------------------------------------------------------------------
# Derived quantities: small pure functions of named parameters.
# --------------------------------------------------------------------------------------
def crank_radius_m(ps: ParameterSet) -> float:
    """Crank radius r = stroke / 2 [m] (43.5 mm for the TF85)."""
    return ps["stroke_m"] / 2.0


def crank_ratio(ps: ParameterSet) -> float:
    """lambda = r / l [-]."""
    return crank_radius_m(ps) / ps["conrod_length_m"]


def piston_area_m2(ps: ParameterSet) -> float:
    """A_p = pi bore^2 / 4 [m^2] (5.675e-3 m^2 for the TF85)."""
    return math.pi * ps["bore_m"] ** 2 / 4.0


def displacement_m3(ps: ParameterSet) -> float:
    """Swept volume A_p * stroke [m^3] (493 cm^3 for the TF85)."""
    return piston_area_m2(ps) * ps["stroke_m"]


def clearance_volume_m3(ps: ParameterSet) -> float:
    """V_c = V_d / (CR - 1) [m^3]."""
    return displacement_m3(ps) / (ps["compression_ratio"] - 1.0)


def mesh_stiffness_n_m(ps: ParameterSet) -> float:
    """Mesh stiffness k_g = c_gamma_alpha * face width [N/m] (ISO 6336-1)."""
    return ps["mesh_stiffness_per_width_n_m2"] * ps["face_width_m"]


def cam_gear_base_radius_m(ps: ParameterSet) -> float:
    """Cam gear base radius = 2 x crank gear base radius [m] (2:1 timing ratio)."""
    return 2.0 * ps["crank_gear_base_radius_m"]


def max_cam_lift_m(ps: ParameterSet) -> float:
    """Tappet (cam) lift = valve lift / rocker ratio [m]."""
    return ps["max_valve_lift_m"] / ps["rocker_ratio"]
