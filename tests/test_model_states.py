"""The model's interface as data: named states, the production parameter vector, and the
test-only overlay ``EngineModel(test_knobs=True)``.

* every state is declared once (name, unit, scale, subsystem), the unit is the one its
  name carries, and the module docstring's table lists exactly that declaration;
* each position's time derivative is its rate state (the pairing the names promise);
* named access (``state_index``, ``state_vector``, ``state_values``) agrees with the
  declared order and rejects unknown names with a package error;
* the production ``p`` has no test switch; the overlay model appends them, and at their
  neutral defaults it gives the production numbers bit for bit (IEEE: ``1.0 * x == x`` and
  ``x + 0.0 == x`` exactly), while a non-neutral knob really changes the equations.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from enginehealth import COMPONENTS
from enginehealth.errors import InputError
from enginehealth.model import engine
from enginehealth.model.engine import (
    OPERATING_DEFAULTS,
    STATE_NAMES,
    STATE_SCALES,
    STATES,
    TEST_KNOB_DEFAULTS,
    EngineModel,
)
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.scenarios import PRESETS

PS = ParameterSet.default()
UNIT_OF_SUFFIX = {"_m": "m", "_m_s": "m/s", "_rad": "rad", "_rad_s": "rad/s"}


@pytest.fixture(scope="module")
def knob_model():
    return EngineModel(test_knobs=True)


def _suffix_unit(name: str) -> str:
    # the longest matching suffix decides (``_m_s`` before ``_m``)
    for suffix in sorted(UNIT_OF_SUFFIX, key=len, reverse=True):
        if name.endswith(suffix):
            return UNIT_OF_SUFFIX[suffix]
    raise AssertionError(f"state {name!r} carries no unit in its name")


def test_states_are_declared_once_with_units_in_their_names():
    assert len(set(STATE_NAMES)) == len(STATES) == 22
    assert STATE_NAMES == tuple(s.name for s in STATES)
    assert np.array_equal(STATE_SCALES, [s.scale for s in STATES])
    for s in STATES:
        assert _suffix_unit(s.name) == s.unit, s.name
        # positions in um, rates in mm/s (or urad, mrad/s): abstol 1e-3 = 1 nm, 1 um/s
        assert s.scale == (1e-3 if s.unit.endswith("/s") else 1e-6), s.name
        assert s.subsystem in COMPONENTS, s.name
    # positions and their rates alternate: (position, rate) pairs of the same unit
    for pos, rate in zip(STATES[::2], STATES[1::2], strict=True):
        assert rate.unit == pos.unit + "/s" and pos.subsystem == rate.subsystem, pos.name


def test_declaration_is_read_only():
    with pytest.raises(ValueError):
        STATE_SCALES[0] = 1.0
    with pytest.raises(TypeError):
        OPERATING_DEFAULTS["rpm"] = 1.0  # type: ignore[index]
    with pytest.raises(TypeError):
        TEST_KNOB_DEFAULTS["gas_force_scale"] = 0.0  # type: ignore[index]


def test_module_docstring_table_lists_the_declared_states():
    doc = engine.__doc__ or ""
    rows = re.findall(r"^(\d+)\s+(\w+)\s+(\S+)\s+(\S+)\s+(\w+)\s+\S", doc, flags=re.M)
    assert [(int(i), n, u, float(sc), sub) for i, n, u, sc, sub in rows] == [
        (i, s.name, s.unit, s.scale, s.subsystem) for i, s in enumerate(STATES)]


def test_each_position_moves_at_its_rate_state():
    """d(position)/dt = the next state (its rate), in physical units, at a random state."""
    model = EngineModel()
    x = np.random.default_rng(7).normal(size=len(STATES))
    p = model.parameter_vector(PS)
    xdot = model.state_values(np.array(model.rhs(0.013, x, p)).ravel())
    values = model.state_values(x)
    for pos, rate in zip(STATES[::2], STATES[1::2], strict=True):
        assert xdot[pos.name] == pytest.approx(values[rate.name], rel=1e-15), pos.name


def test_named_access_agrees_with_the_declared_order():
    model = EngineModel()
    for i, name in enumerate(STATE_NAMES):
        assert model.state_index(name) == i
    x = model.state_vector(journal_m=2e-6, cam_rate_rad_s=-3e-3)
    expected = np.zeros(len(STATES))
    expected[20], expected[5] = 2.0, -3.0  # 2 um / 1e-6, -3 mrad/s / 1e-3 (table above)
    assert np.allclose(x, expected, rtol=1e-15, atol=0.0)
    values = model.state_values(np.stack([x, 2 * x], axis=1))
    assert values["journal_m"] == pytest.approx([2e-6, 4e-6], rel=1e-15)
    assert values["piston_u_m"].tolist() == [0.0, 0.0]


def test_unknown_state_names_are_package_errors():
    model = EngineModel()
    with pytest.raises(InputError, match=r"unknown state 'jornal_m'.*journal_m"):
        model.state_index("jornal_m")
    with pytest.raises(InputError, match="piston_x_m"):
        model.state_vector(piston_x_m=1.0)
    with pytest.raises(InputError, match=r"shape \(3,\).*22 rows"):
        model.state_values(np.zeros(3))


def test_production_parameter_vector_has_no_test_switch(knob_model):
    model = EngineModel()
    assert not set(TEST_KNOB_DEFAULTS) & set(model.parameter_names)
    assert len(model.parameter_names) == len(PS.names()) + len(OPERATING_DEFAULTS)
    assert model.parameter_vector(PS).size == model.rhs.size1_in(2)
    for knob in TEST_KNOB_DEFAULTS:
        with pytest.raises(InputError, match=rf"{knob}.*test_knobs=True"):
            model.parameter_vector(PS, **{knob: 1.0})
    with pytest.raises(InputError, match=r"'rmp'.*'rpm'"):
        model.parameter_vector(PS, rmp=1600.0)
    # the overlay appends the switches after the production entries
    assert knob_model.parameter_names == model.parameter_names + tuple(TEST_KNOB_DEFAULTS)
    assert knob_model.output_names == model.output_names
    p_prod = model.parameter_vector(PS, rpm=1234.0)
    p_knob = knob_model.parameter_vector(PS, rpm=1234.0)
    assert np.array_equal(p_knob[:p_prod.size], p_prod)
    assert p_knob[p_prod.size:].tolist() == list(TEST_KNOB_DEFAULTS.values())


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_neutral_knobs_give_the_production_numbers_bit_for_bit(knob_model, name):
    """Right-hand side, outputs and energy at 200 random states and times on each preset
    (random states put every contact somewhere between apart and engaged)."""
    model = EngineModel()
    scenario = PRESETS[name]
    params, op = scenario.parameters(PS), scenario.operating()
    rng = np.random.default_rng(11)
    n = 200
    t = rng.uniform(0.0, 0.2, n)
    x = rng.normal(size=(len(STATES), n)) * rng.choice([1.0, 30.0, 3e3], size=(1, n))
    p_prod = model.parameter_vector(params, **op)
    p_knob = knob_model.parameter_vector(params, **op)
    for f in ("rhs", "outputs", "energy"):
        a = np.array(getattr(model, f).map(n)(t, x, p_prod))
        b = np.array(getattr(knob_model, f).map(n)(t, x, p_knob))
        assert np.all(np.isfinite(a)), f
        assert np.array_equal(a, b), f


@pytest.mark.parametrize("knob, value, state, crank_deg", [
    ("couple_piston_crank", 0.0, "crank_rate_rad_s", 20.0),
    ("couple_crank_cam", 0.0, "cam_rate_rad_s", 20.0),
    ("couple_cam_valves", 0.0, "cam_rate_rad_s", 460.0),  # intake valve open: cam loaded
    ("gas_force_scale", 0.5, "piston_v_m_s", 20.0),       # 20 deg after firing TDC
    ("inertia_force_scale", 0.5, "piston_v_m_s", 20.0),
    ("test_force_amplitude_n", 100.0, "piston_v_m_s", 20.0),
])
def test_each_knob_acts_where_it_says(knob_model, knob, value, state, crank_deg):
    """A non-neutral switch changes the acceleration it should (not vacuous)."""
    x = knob_model.state_vector(crank_twist_rad=4e-3, intake_tappet_m=-5e-6)
    rpm = 1600.0
    t = crank_deg / (6.0 * rpm)
    ops = {"rpm": rpm, "test_force_frequency_hz": 100.0}
    i = knob_model.state_index(state)
    neutral = np.array(knob_model.rhs(t, x, knob_model.parameter_vector(PS, **ops))).ravel()
    changed = np.array(knob_model.rhs(t, x, knob_model.parameter_vector(
        PS, **ops, **{knob: value}))).ravel()
    assert abs(changed[i] - neutral[i]) > 1e-6 * abs(neutral[i]), (knob, state)
