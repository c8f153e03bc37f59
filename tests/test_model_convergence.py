"""Numerical choices that must not decide the result (issue 13, findings 1 and 4).

* The rounded edges of the contact laws: halving every edge half-width (the clearance
  laws' ``backlash_smoothing`` and the valve train's ``contact_smoothing_m`` together)
  moves no component's ISO RMS by 2 % (docs/contacts.md: the full runs move by
  0.12 % at most).
* The tolerances: the default run is within 1e-3 of a run at reltol 1e-10
  (docs/integration.md: 3.2e-4 at most over the presets' 11 cycles).

Short runs (2 warm-up + 2 kept cycles) of the presets where the contacts work hardest:
the crankshaft fault (journal knock, largest tolerance deviation) and the piston fault
(slap in the doubled skirt clearance).
"""

from __future__ import annotations

import pytest

from enginehealth import COMPONENTS
from enginehealth.model.engine import scripted_excitations
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate
from enginehealth.signals.metrics import velocity_rms

SHORT = SimulationSettings(cycles=2, warmup_cycles=2)
PS = ParameterSet.default()


def _levels(name: str, params: ParameterSet, settings: SimulationSettings) -> dict[str, float]:
    res = simulate(PRESETS[name], params, settings)
    return {c: velocity_rms(res.velocity_mm_s[c], res.fs_hz, res.rpm) for c in COMPONENTS}


@pytest.mark.parametrize("name", ["crankshaft-fault", "piston-fault"])
def test_halving_the_contact_smoothing_moves_no_level_by_2_percent(name):
    halved = PS.with_overrides({
        "timing_gear": {"backlash_smoothing": 0.5 * PS["backlash_smoothing"]},
        "valve_train": {"contact_smoothing_m": 0.5 * PS["contact_smoothing_m"]}})
    base, half = _levels(name, PS, SHORT), _levels(name, halved, SHORT)
    for c in COMPONENTS:
        assert half[c] == pytest.approx(base[c], rel=0.02), c


def test_default_tolerances_are_within_1e_3_of_a_tight_run():
    tight = SimulationSettings(cycles=2, warmup_cycles=2, reltol=1e-10, abstol=1e-7)
    base, ref = _levels("crankshaft-fault", PS, SHORT), _levels("crankshaft-fault", PS, tight)
    for c in COMPONENTS:
        assert base[c] == pytest.approx(ref[c], rel=1e-3), c


def test_scripted_inputs_are_listed_for_the_scenarios_that_use_them():
    """The piston fault's rough-contact noise and its window are scripted (named with
    their values); the healthy and crankshaft-fault presets script nothing (their knock
    emerges from the bearing clearance)."""
    (line,) = scripted_excitations(PRESETS["piston-fault"].operating())
    assert "150 N RMS" in line and "135-360 deg" in line
    for name in ("medium-rpm", "crankshaft-fault"):
        assert scripted_excitations(PRESETS[name].operating()) == ()
