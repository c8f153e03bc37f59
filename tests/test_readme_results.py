"""The results table ("What the report finds") says what the golden report says, in the
README and on the documentation site's home page, docs/index.md (it is copied by hand, so
a regenerated golden file must not leave either behind)."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parent.parent
COMPONENTS = ("piston", "crankshaft", "camshaft", "timing_gear", "valve_train")


def _readme_rows(page: str = "README.md") -> dict[str, list[str]]:
    text = (ROOT / page).read_text()
    section = text.split("## What the report finds", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        match = re.match(r"\|\s*`([\w-]+)`\s*\|(.*)\|\s*$", line)
        if match:
            rows[match.group(1)] = [cell.strip() for cell in match.group(2).split("|")]
    return rows


@pytest.mark.parametrize("page", ["README.md", "docs/index.md"])
def test_readme_table_matches_the_golden_summary(page):
    golden = pd.read_csv(ROOT / "tests" / "golden" / "summary.csv")
    rows = _readme_rows(page)
    assert set(rows) == set(golden["scenario"])
    for scenario, group in golden.groupby("scenario"):
        by_component = group.set_index("component")
        cells = rows[scenario]
        for i, component in enumerate(COMPONENTS):
            cell = cells[i]
            row = by_component.loc[component]
            assert cell.split()[0] == f"{row['vrms_mm_s']:.2f}", (scenario, component, cell)
            ratio = re.search(r"x(\d+\.\d+)", cell)
            if ratio:  # printed only where the component departs from its baseline
                assert ratio.group(1) == f"{row['deviation_ratio']:.2f}", (scenario, component)
            else:
                assert abs(row["deviation_ratio"] - 1.0) < 0.05, (scenario, component)
        assert cells[5] == str(int(group["risk_level"].max())), scenario
