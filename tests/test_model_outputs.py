"""The sensor-equivalent outputs are the documented combinations of the states.

docs/model.md ("Where each vibration is measured") and docs/parameters.md give the formulas and the
five path gains; here they are checked on a random state against the states themselves
(scaled by the documented STATE_SCALES), independently of the output expressions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from enginehealth.model.engine import STATE_NAMES, STATE_SCALES, EngineModel
from enginehealth.model.parameters import ParameterSet

#: docs/parameters.md, Calibration: the transmission-path gains (camshaft, timing gear and
#: valve train re-set at 1600 rpm with the contact laws of issue 13, CHANGELOG.md).
GAINS = {"piston": 0.04, "crankshaft": 0.055, "camshaft": 0.17, "timing_gear": 0.065,
         "valve_train": 0.11}


def test_path_gains_are_the_documented_calibration():
    ps = ParameterSet.default()
    for c, g in GAINS.items():
        assert ps[f"{c}_path_gain"] == g


@pytest.mark.parametrize("seed", [0, 1])
def test_velocity_outputs_are_the_documented_state_combinations(seed):
    model = EngineModel()
    ps = ParameterSet.default()
    rng = np.random.default_rng(seed)
    x = rng.normal(size=len(STATE_NAMES))          # scaled states
    v = dict(zip(STATE_NAMES, x * STATE_SCALES, strict=True))  # physical states
    p = model.parameter_vector(ps, rpm=1600.0)
    y = np.array(model.outputs(0.0123, x, p)).ravel()
    out = {n: y[i] for n, i in model.output_index.items()}
    r = ps["stroke_m"] / 2.0
    r_b1 = ps["crank_gear_base_radius_m"]
    expected_m_s = {
        "piston": (v["piston_v_m_s"] + v["piston_lateral_m_s"]) / math.sqrt(2.0),
        "crankshaft": (v["crank_rate_rad_s"] * r + v["journal_m_s"]) / math.sqrt(2.0),
        "camshaft": v["cam_rate_rad_s"] * ps["cam_base_radius_m"],
        "timing_gear": r_b1 * v["crank_rate_rad_s"] - 2.0 * r_b1 * v["cam_rate_rad_s"],
        "valve_train": v["intake_valve_m_s"] + v["exhaust_valve_m_s"],
    }
    for c, vel in expected_m_s.items():
        assert out[f"{c}_velocity_mm_s"] == pytest.approx(1e3 * GAINS[c] * vel, rel=1e-12)
    assert out["piston_axial_velocity_m_s"] == pytest.approx(v["piston_v_m_s"], rel=1e-12)
    assert out["journal_velocity_m_s"] == pytest.approx(v["journal_m_s"], rel=1e-12)
