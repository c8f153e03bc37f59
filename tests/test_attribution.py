"""Source attribution: in a record where several components depart from their baseline,
the largest relative change is the source and clearly smaller ones are transmitted."""

from __future__ import annotations

import dataclasses

import pytest

from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.anomaly import (
    TRANSMITTED_FRACTION,
    UNFLAGGED_SOURCE_CHANGE,
    Anomaly,
    attribute_sources,
)


def _anomaly(component: str, ratio: float, flag: bool = True) -> Anomaly:
    fields = {f.name: None for f in dataclasses.fields(Anomaly)}
    fields.update(component=component, flag=flag, kind="amplitude" if flag else "none",
                  deviation_ratio=ratio)
    return Anomaly(**{k: v for k, v in fields.items()
                      if k in {f.name for f in dataclasses.fields(Anomaly) if f.init}})


def test_single_flag_is_its_own_source():
    found = {"piston": _anomaly("piston", 1.9), "crankshaft": _anomaly("crankshaft", 1.0,
                                                                       flag=False)}
    assert attribute_sources(found) == {"piston": None, "crankshaft": None}


def test_smaller_changes_are_transmitted_from_the_largest():
    # crankshaft +47 %, gear +35 % (0.74 of it) -> transmitted; nothing flagged stays None
    found = {"crankshaft": _anomaly("crankshaft", 1.47), "timing_gear": _anomaly(
        "timing_gear", 1.35), "camshaft": _anomaly("camshaft", 1.0, flag=False)}
    assert attribute_sources(found) == {"crankshaft": None, "timing_gear": "crankshaft",
                                        "camshaft": None}


def test_a_comparable_change_stays_an_independent_source():
    # +45 % against +50 %: 0.9 of the largest, above the 0.8 fraction
    assert TRANSMITTED_FRACTION == pytest.approx(0.8)
    found = {"piston": _anomaly("piston", 1.50), "valve_train": _anomaly("valve_train", 1.45)}
    assert attribute_sources(found) == {"piston": None, "valve_train": None}


def test_bad_fraction_is_refused():
    with pytest.raises(InputError, match="fraction"):
        attribute_sources({}, fraction=0.0)


def test_exactly_at_the_fraction_stays_a_source():
    # +80 % against +100 %: 0.8 x 1.0 == 0.8 exactly in floating point; "below" is strict
    found = {"crankshaft": _anomaly("crankshaft", 2.0), "piston": _anomaly("piston", 1.8)}
    assert attribute_sources(found) == {"crankshaft": None, "piston": None}


def test_measured_changes_replace_the_whole_band_ratio():
    # whole band: piston 1.30 (sensor noise on its channel) vs crankshaft 1.35 -> two
    # sources; the synchronous levels (1.06 vs 1.35) show the piston's rise is passed on
    found = {"crankshaft": _anomaly("crankshaft", 1.35), "piston": _anomaly("piston", 1.30)}
    assert attribute_sources(found) == {"crankshaft": None, "piston": None}
    assert attribute_sources(found, changes={"crankshaft": 1.35, "piston": 1.06}) == {
        "crankshaft": None, "piston": "crankshaft"}


def test_an_unflagged_larger_change_is_the_source_of_a_flagged_neighbour():
    # a worn bearing: crankshaft +10 % over the cycle (inside the level test's margin),
    # piston +5 % overall but flagged in one sector -> the crankshaft is the source
    found = {"crankshaft": _anomaly("crankshaft", 1.10, flag=False),
             "piston": _anomaly("piston", 1.05), "camshaft": _anomaly("camshaft", 1.0,
                                                                     flag=False)}
    assert UNFLAGGED_SOURCE_CHANGE == pytest.approx(0.05)
    assert attribute_sources(found) == {"crankshaft": None, "piston": None, "camshaft": None}
    got = attribute_sources(found, unflagged_min_change=UNFLAGGED_SOURCE_CHANGE)
    assert got == {"crankshaft": None, "piston": "crankshaft", "camshaft": None}


def test_an_unflagged_change_below_the_minimum_or_comparable_is_not_a_source():
    small = {"crankshaft": _anomaly("crankshaft", 1.04, flag=False),
             "piston": _anomaly("piston", 1.01)}
    assert attribute_sources(small, unflagged_min_change=0.05) == {
        "crankshaft": None, "piston": None}
    comparable = {"crankshaft": _anomaly("crankshaft", 1.10, flag=False),
                  "piston": _anomaly("piston", 1.09)}
    assert attribute_sources(comparable, unflagged_min_change=0.05) == {
        "crankshaft": None, "piston": None}
    nothing_flagged = {"crankshaft": _anomaly("crankshaft", 1.50, flag=False),
                       "piston": _anomaly("piston", 1.0, flag=False)}
    assert attribute_sources(nothing_flagged, unflagged_min_change=0.05) == {
        "crankshaft": None, "piston": None}
