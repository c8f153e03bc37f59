"""What the report says about a measured record (issue 14): the cycles scored are counted
one way everywhere, no seed and no ``nan`` cells are printed for a measurement, and the
layout limits hold for the longer texts a measured record carries.

The record is the medium-rpm simulation written as a logger would (acceleration with
seeded sensor noise) without the camshaft channel and starting 90° after firing TDC:
11.875 cycles recorded, processed into the 11 whole cycles from its first sample; the
judgement trims that to start at the next firing TDC (630° in), so 10 whole cycles are
scored.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from enginehealth import COMPONENTS
from enginehealth.jobs.assess import assess
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate
from enginehealth.reports.tables import LINE_LIMIT

CYCLES = 12
SHIFT_DEG = 90.0


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    sim = simulate(PRESETS["medium-rpm"], settings=SimulationSettings(cycles=CYCLES))
    skip = int(round(SHIFT_DEG / 720.0 * sim.t_s.size / CYCLES))
    rng = np.random.default_rng(3)
    cols: dict[str, np.ndarray] = {"time_s": sim.t_s[skip:] - sim.t_s[skip]}
    for c in COMPONENTS:
        if c == "camshaft":
            continue
        x = sim.acceleration_m_s2[c][skip:]
        cols[f"{c}_accel_m_s2"] = x + 0.01 * np.sqrt(np.mean(x ** 2)) * rng.standard_normal(
            x.size)
    d = tmp_path_factory.mktemp("measured")
    pd.DataFrame(cols).to_csv(d / "run1.csv", index=False, float_format="%.10g")
    assess([d / "run1.csv"], rpm=1600.0, out=d / "report")
    return d / "report"


def _flat(path: Path) -> str:
    return " ".join(path.read_text(encoding="utf-8").split())


def test_cycles_scored_are_counted_one_way(out):
    """Whole 720° cycles of the record as judged (module docstring: 10); report.md and
    fmea.md say the same, and so does the synchronous average the verdicts rest on."""
    fmea, report = _flat(out / "fmea.md"), _flat(out / "run1" / "report.md")
    counts = re.findall(r"(\d+) whole 720° cycles scored", fmea + report)
    assert len(counts) == 2 and {int(n) for n in counts} == {CYCLES - 2}
    assert f"over {CYCLES - 2} cycles" in report
    assert "cycles scored at 1600 rpm" not in fmea  # no second count with its own rule


def test_measured_record_prints_no_seed_and_no_nan(out):
    for path in (out / "fmea.md", out / "run1" / "report.md"):
        text = path.read_text(encoding="utf-8")
        assert "seed 0" not in text and "run1 0" not in text
        assert not re.search(r"\bnan\b", text, re.IGNORECASE), path
    report = _flat(out / "run1" / "report.md")
    assert "measured record" in report and "—: not measured in this record (camshaft)" in report
    sectors = pd.read_csv(out / "run1" / "sectors.csv")
    assert sectors["camshaft_vrms_mm_s"].isna().all()  # empty in the CSV, not "nan"
    assert "nan" not in (out / "run1" / "sectors.csv").read_text().lower()


@pytest.mark.parametrize("name", ["fmea.md", "run1/report.md"])
def test_measured_report_lines_stay_short(out, name):
    lines = (out / name).read_text(encoding="utf-8").splitlines()
    assert [len(ln) for ln in lines if len(ln) > LINE_LIMIT and "version" not in ln] == []


def test_a_part_whose_only_sensor_failed_is_not_judged_in_the_worksheet(tmp_path):
    """A dead timing-gear channel (all zero) is a sensor fault with no risk level; the
    FMEA worksheet says its modes were not judged instead of failing to find an action
    for risk level 0 (the report of such a record used to stop with a ConfigError)."""
    sim = simulate(PRESETS["medium-rpm"], settings=SimulationSettings(cycles=11))
    rng = np.random.default_rng(5)
    cols: dict[str, np.ndarray] = {"time_s": sim.t_s}
    for c in COMPONENTS:
        x = sim.acceleration_m_s2[c]
        x = x + 0.01 * np.sqrt(np.mean(x ** 2)) * rng.standard_normal(x.size)
        cols[f"{c}_accel_m_s2"] = np.zeros_like(x) if c == "timing_gear" else x
    pd.DataFrame(cols).to_csv(tmp_path / "dead.csv", index=False, float_format="%.10g")
    assess([tmp_path / "dead.csv"], rpm=1600.0, out=tmp_path / "report")
    fmea = _flat(tmp_path / "report" / "fmea.md")
    assert "Not judged: the sensor on this part failed its checks in every record" in fmea
    summary = pd.read_csv(tmp_path / "report" / "summary.csv").set_index("component")
    assert summary.loc["timing_gear", "sensor_check"] != "ok"
