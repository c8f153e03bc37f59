"""The numbers in the golden report files pinned by reasons independent of the code that
wrote them (issue 14: the report layout changed, the numbers must not).

Reads ``tests/golden/`` only (no simulation), so it runs in well under a second:

* ``summary.csv``: ``deviation_ratio`` is ``vrms_mm_s / baseline_vrms_mm_s`` to its
  printed 4 decimals, and each faulty scenario's ``baseline_vrms_mm_s`` is its healthy
  reference's own ``vrms_mm_s``;
* ``sectors.csv``: the 16 equal 45° sectors combine to the overall RMS (mean of the
  squares of equal-length parts), the baseline columns are the reference scenario's own
  sector levels, and the ratio is the documented regularised ratio
  ``(v + f) / (b + f)``, ``f`` = 5 % of the baseline's overall RMS (+1e-6 mm/s);
* the markdown prints the CSV's numbers (to its fewer decimals), so report.md and the
  CSV files cannot drift apart;
* the CSV floats are in the one documented format (no ``2200.000000``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from enginehealth import COMPONENTS
from enginehealth.inference.diagnosis.anomaly import DEFAULT_THRESHOLDS, SILENT_MM_S
from enginehealth.reports.assessment import sector_columns

GOLDEN = Path(__file__).parent / "golden"
PRESETS = ("high-rpm", "medium-rpm", "low-rpm", "piston-fault", "crankshaft-fault")
#: Baseline of each preset (docs/scenarios.md: healthy presets are their own reference,
#: the faults run at 1600 rpm against medium-rpm).
BASELINE = {"high-rpm": "high-rpm", "medium-rpm": "medium-rpm", "low-rpm": "low-rpm",
            "piston-fault": "medium-rpm", "crankshaft-fault": "medium-rpm"}


@pytest.fixture(scope="module")
def summary() -> pd.DataFrame:
    return pd.read_csv(GOLDEN / "summary.csv").set_index(["scenario", "component"])


def _sectors(scenario: str) -> pd.DataFrame:
    return pd.read_csv(GOLDEN / scenario / "sectors.csv")


def test_summary_ratio_is_vrms_over_baseline(summary):
    ratio = summary["vrms_mm_s"] / summary["baseline_vrms_mm_s"]
    np.testing.assert_allclose(summary["deviation_ratio"], ratio, atol=0.5e-4 + 1e-9)
    for (s, c), row in summary.iterrows():
        assert row["baseline_vrms_mm_s"] == summary.loc[(BASELINE[s], c), "vrms_mm_s"]


@pytest.mark.parametrize("scenario", PRESETS)
def test_sector_columns_and_order(scenario):
    assert list(_sectors(scenario).columns) == sector_columns()


@pytest.mark.parametrize("scenario", PRESETS)
def test_sectors_combine_to_the_overall_rms(summary, scenario):
    """Equal sectors hold equal sample counts, so the overall mean square is the mean of
    the sector mean squares; 1e-4 relative covers the crank-angle binning of the sampled
    grid (one sample may fall on the other side of a sector edge; measured: up to 1.2e-4
    at low-rpm, where the smooth ISO 2954 band keeps more content near the edges): 3e-4."""
    sec = _sectors(scenario)
    for c in COMPONENTS:
        combined = float(np.sqrt(np.mean(sec[f"{c}_vrms_mm_s"] ** 2)))
        assert combined == pytest.approx(summary.loc[(scenario, c), "vrms_mm_s"], rel=3e-4)


@pytest.mark.parametrize("scenario", PRESETS)
def test_sector_baseline_and_ratio(summary, scenario):
    sec, base = _sectors(scenario), _sectors(BASELINE[scenario])
    th = DEFAULT_THRESHOLDS
    for c in COMPONENTS:
        np.testing.assert_array_equal(sec[f"{c}_baseline_vrms_mm_s"], base[f"{c}_vrms_mm_s"])
        f = th.sector_floor_fraction * summary.loc[(scenario, c), "baseline_vrms_mm_s"] \
            + SILENT_MM_S
        expected = (sec[f"{c}_vrms_mm_s"] + f) / (sec[f"{c}_baseline_vrms_mm_s"] + f)
        # printed to 4 decimals, inputs to 6
        np.testing.assert_allclose(sec[f"{c}_ratio"], expected, atol=0.5e-4 + 1e-5)
        if scenario == BASELINE[scenario]:
            assert (sec[f"{c}_ratio"] == 1.0).all()


def _table(text: str, first_header: str) -> list[list[str]]:
    """Rows of every markdown table whose first header is ``first_header``, joined on
    the key column(s)."""
    rows: list[list[str]] = []
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith(f"| {first_header} "):
            for body in lines[i + 2:]:
                if not body.startswith("|"):
                    break
                rows.append([cell.strip() for cell in body.strip("|").split("|")])
    return rows


@pytest.mark.parametrize("scenario", PRESETS)
def test_report_prints_the_csv_numbers(summary, scenario):
    text = (GOLDEN / scenario / "report.md").read_text(encoding="utf-8")
    for row in _table(text, "component"):
        if len(row) > 2 and re.fullmatch(r"\d+\.\d{3}", row[1]):
            assert float(row[1]) == pytest.approx(summary.loc[(scenario, row[0]), "vrms_mm_s"],
                                                  abs=0.5e-3 + 1e-9)
    sec = _sectors(scenario).set_index("sector")
    printed = {}
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("| sector "):
            heads = [h.strip() for h in line.strip("|").split("|")]
            for body in lines[i + 2:]:
                if not body.startswith("|"):
                    break
                cells = [v.strip() for v in body.strip("|").split("|")]
                for h, v in zip(heads[2:], cells[2:], strict=True):
                    printed[(int(cells[0]), h)] = v
    assert printed, "no sector table in report.md"
    for (k, head), value in printed.items():
        comp = head.split(" ")[0]
        col = (f"{comp}_ratio" if head.endswith("ratio") else
               f"{comp}_baseline_vrms_mm_s" if "baseline" in head else f"{comp}_vrms_mm_s")
        decimals = len(value.split(".")[1])
        assert float(value) == pytest.approx(sec.loc[k, col], abs=0.5 * 10.0 ** -decimals
                                             + 1e-9), (k, head)


@pytest.mark.parametrize("name", ["summary.csv"] + [f"{s}/sectors.csv" for s in PRESETS])
def test_csv_floats_in_the_documented_format(name):
    """At most 6 decimals, no padding zeros, a float keeps its decimal point."""
    text = (GOLDEN / name).read_text(encoding="utf-8")
    floats = re.findall(r"(?<![\w.])-?\d+\.\d+(?![\w.])", text)
    assert floats
    for f in floats:
        decimals = f.split(".")[1]
        assert len(decimals) <= 6 and (decimals == "0" or not decimals.endswith("0")), f
    if name == "summary.csv":
        assert ",2200.0," in text and ",1600.0," in text  # rpm as a plain number
