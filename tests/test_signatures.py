"""The model's fault signatures name the part whose fault explains a record's pattern of
level changes (enginehealth.inference.diagnosis.signatures).

The fits are checked on signatures built by hand, where the answer is known by
construction; the library itself on the model's own runs at one speed: every fault
preset changes its own part the most except where the physics says otherwise (a fatigued
spring quietens the timing gear more than the valve train), and a piston fault leaves
the crankshaft within 1 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from enginehealth.inference.diagnosis.signatures import (
    GAIN_MIN_PARTS,
    GAIN_PRIOR_SD,
    MIN_IMPROVEMENT,
    MODEL_SD,
    SEVERITIES,
    FaultType,
    Signature,
    SignatureLibrary,
    explain,
    fault_types,
    field_component,
)
from enginehealth.model.scenarios import fault_fields

PARTS = ("piston", "crankshaft", "camshaft", "timing_gear", "valve_train")


def _signature(name: str, part: str, at_preset: dict[str, float]) -> Signature:
    fault = FaultType(name, part, {})
    logs = {c: np.array([s * at_preset.get(c, 0.0) for s in SEVERITIES]) for c in PARTS}
    return Signature(fault, 1600.0, 0.75, SEVERITIES, logs)


BEARING = _signature("bearing", "crankshaft", {"crankshaft": 0.47, "piston": 0.30})
PISTON = _signature("piston", "piston", {"piston": 0.31})
GEAR = _signature("gear", "timing_gear", {"timing_gear": 0.98, "camshaft": 0.79,
                                          "valve_train": 0.55})
ALL = (PISTON, BEARING, GEAR)


def test_every_fault_field_acts_on_a_part():
    for f in fault_fields():
        assert field_component(f.name) in PARTS


def test_the_fault_presets_are_the_fault_types_with_their_parts():
    got = {t.name: t.component for t in fault_types()}
    assert got == {"piston-fault": "piston", "crankshaft-fault": "crankshaft",
                   "gear-backlash-wear": "timing_gear", "valve-clearance": "valve_train",
                   "spring-fatigue": "valve_train"}
    bearing = next(t for t in fault_types() if t.name == "crankshaft-fault")
    half = bearing.scenario_fields(0.5)
    assert half == pytest.approx({"crankshaft_damping_factor": 0.65,
                                  "bearing_clearance_factor": 1.75})


def test_a_record_on_a_signature_is_that_fault_at_its_size():
    # a bearing fault at 0.45 of the preset (between the library's 0.3 and 0.6): the
    # piston rises more than the crankshaft's share rule would allow a transmitted part
    u = {c: 0.45 * {"crankshaft": 0.47, "piston": 0.30}.get(c, 0.0) for c in PARTS}
    se = {c: 0.01 for c in PARTS}
    got = explain(u, se, ALL)
    assert got.component == "crankshaft" and got.fault == "bearing"
    assert got.severity == pytest.approx(0.45, abs=0.01)
    assert got.misfit == pytest.approx(0.0, abs=1e-9)


def test_no_change_and_changes_no_signature_explains_name_nothing():
    se = {c: 0.02 for c in PARTS}
    quiet = explain({c: 0.0 for c in PARTS}, se, ALL)
    assert quiet.component is None and "no fault type" in quiet.text
    # within the model's discrepancy: a 5 % rise on one part is not decisive
    small = explain({**{c: 0.0 for c in PARTS}, "piston": 0.05}, se, ALL)
    assert small.component is None
    assert small.healthy_misfit - small.misfit < MIN_IMPROVEMENT


def test_two_parts_fitting_alike_leave_the_largest_change_rule():
    # a piston-only signature and a crankshaft signature that moves the piston as much:
    # a piston rise alone fits both equally
    twin = _signature("twin", "crankshaft", {"piston": 0.31})
    got = explain({**{c: 0.0 for c in PARTS}, "piston": 0.31}, {c: 0.01 for c in PARTS},
                  (PISTON, twin))
    assert got.component is None and "fit alike" in got.text


def test_too_few_parts_name_nothing():
    got = explain({"piston": 0.3}, {"piston": 0.01}, ALL)
    assert got.component is None and math.isnan(got.misfit)


def test_the_models_signatures_at_one_speed(tmp_path):
    from enginehealth.model.runtime import Runtime

    lib = SignatureLibrary(runtime=Runtime())
    sigs = {s.fault.name: s for s in lib.at(1610.0)}
    assert {s.rpm for s in sigs.values()} == {1600.0}  # rounded to SPEED_STEP_RPM
    assert lib.at(1590.0) is lib.at(1610.0)            # one set of runs per step
    at_preset = {n: {c: s.log_ratios[c][-1] for c in PARTS} for n, s in sigs.items()}
    # each fault raises its own part more than any other, but for the spring (below)
    for name, part in (("piston-fault", "piston"), ("crankshaft-fault", "crankshaft"),
                       ("gear-backlash-wear", "timing_gear"),
                       ("valve-clearance", "valve_train")):
        own = at_preset[name][part]
        assert own > 0.2 and all(own > v for c, v in at_preset[name].items() if c != part)
    # a piston fault leaves the crankshaft within 1 %, a bearing fault raises the piston
    assert abs(at_preset["piston-fault"]["crankshaft"]) < 0.01
    assert at_preset["crankshaft-fault"]["piston"] > 0.1
    # a fatigued spring at 1600 rpm quietens the valve train, the cam and the gear
    spring = at_preset["spring-fatigue"]
    assert spring["valve_train"] < -0.5 and spring["camshaft"] < -0.2
    assert spring["timing_gear"] < spring["valve_train"]
    assert MODEL_SD > 0.0


def test_one_severity_predicts_as_the_array_form_and_interpolates_linearly():
    # 0 at no fault, the simulated points exactly, linear in between
    assert GEAR.predict_one(0.0, "timing_gear") == 0.0
    assert GEAR.predict_one(1.0, "timing_gear") == pytest.approx(0.98)
    mid = 0.5 * (SEVERITIES[0] + SEVERITIES[1])
    assert GEAR.predict_one(mid, "camshaft") == pytest.approx(0.79 * mid)
    assert GEAR.predict_one(0.45, "valve_train") == GEAR.predict(np.array([0.45]),
                                                                 "valve_train")[0]


def test_a_fault_seen_through_another_gain_is_that_fault_and_the_gain():
    # a gear fault at 0.6 of the preset on a record whose every channel reads x1.3
    # (another mount): the fit names the gear and takes the gain out; the prior shrinks
    # it by w_prior / (sum w + w_prior), about 2 % here
    g = math.log(1.3)
    u = {c: g + 0.6 * {"timing_gear": 0.98, "camshaft": 0.79, "valve_train": 0.55}.get(c, 0.0)
         for c in PARTS}
    got = explain(u, {c: 0.01 for c in PARTS}, ALL)
    assert got.component == "timing_gear"
    # the gain is the median part's residual (shrunk), not the least-squares one, so the
    # misfit's minimum moves a few grid steps from the true size
    assert got.severity == pytest.approx(0.6, abs=0.025)
    assert got.gain_log == pytest.approx(g, rel=0.06)
    assert f"x{math.exp(got.gain_log):.2f} (another mount or gain)" in got.text


def test_a_gain_alone_is_no_fault_and_with_few_parts_the_gain_is_not_free():
    g = math.log(1.3)
    se = {c: 0.01 for c in PARTS}
    alone = explain({c: g for c in PARTS}, se, ALL)
    assert alone.component is None
    # all that is left is the price of the shrunk gain: with W = sum of the weights and
    # P = 1 / GAIN_PRIOR_SD^2, g' = g W / (W + P) and W (g - g')^2 + P g'^2 = g^2 W P / (W + P)
    W = len(PARTS) / (0.01 ** 2 + MODEL_SD ** 2)
    P = 1.0 / GAIN_PRIOR_SD ** 2
    assert alone.healthy_misfit == pytest.approx(g ** 2 * W * P / (W + P), rel=1e-9)
    few = ("piston", "crankshaft", "camshaft")
    assert GAIN_MIN_PARTS > len(few)
    got = explain({c: g for c in few}, {c: 0.01 for c in few}, ALL)
    assert got.gain_log == 0.0


def test_the_gain_is_taken_only_when_it_pays_for_itself():
    # a gear fault that quietens two of four judged parts and leaves two unchanged: the
    # fault alone fits, and a gain (which a free fit would pull towards the quiet parts)
    # does not improve it by GAIN_MIN_IMPROVEMENT, so it stays 0
    quiet = {"piston": 0.0, "crankshaft": 0.0, "camshaft": -0.43, "valve_train": -0.67}
    drop = _signature("drop", "valve_train", {"camshaft": -0.43, "valve_train": -0.67})
    got = explain(quiet, {c: 0.01 for c in quiet}, (PISTON, BEARING, drop))
    assert got.component == "valve_train" and got.gain_log == 0.0
    assert "another mount" not in got.text
