"""Golden regression of ``enginehealth report --all`` plus the independent reasons it is right.

The full presets run once per test session (module fixture). The golden files in
``tests/golden/`` are compared:

* CSV numerically: absolute 2e-4 + relative 1e-4. The summary is rounded to 4 decimals,
  so a value on a rounding boundary may move by one unit in the last place between
  machines (CVODES and libm differ in the last bits); anything larger is a real change.
* markdown: text exactly after dropping the lines that carry package versions, numbers
  to one unit in their last printed place;
* figures by existence and a minimum size (PNG bytes depend on the matplotlib build).

Regenerate after an intended change (and say why in the commit message)::

    ENGINEHEALTH_REGENERATE_GOLDEN=1 python3 -m pytest tests/test_golden.py

Beside the regression, the assertions at the bottom pin *why* the golden results are
right: what the source study reports for each scenario (domain notes §6), independent of
the files.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from enginehealth import COMPONENTS
from enginehealth.cli import cli

GOLDEN = Path(__file__).parent / "golden"
PRESETS = ("high-rpm", "medium-rpm", "low-rpm", "piston-fault", "crankshaft-fault")
HEALTHY = ("high-rpm", "medium-rpm", "low-rpm")
REGENERATE = os.environ.get("ENGINEHEALTH_REGENERATE_GOLDEN") == "1"
VERSION_LINE = re.compile(r"(version|versions)\b", re.IGNORECASE)

pytestmark = pytest.mark.golden


def _golden_files(root: Path) -> list[Path]:
    files = [root / "summary.csv", root / "fmea.md"]
    for s in PRESETS:
        files += [root / s / "sectors.csv", root / s / "report.md",
                  root / s / "performance.csv"]
    return files


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("golden") / "report"
    res = CliRunner().invoke(cli, ["report", "--all", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    if REGENERATE:
        for f in _golden_files(out):
            target = GOLDEN / f.relative_to(out)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(f, target)
    return out


@pytest.fixture(scope="module")
def summary(report_dir: Path) -> pd.DataFrame:
    return pd.read_csv(report_dir / "summary.csv")


NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def _normalise(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if not VERSION_LINE.search(ln)]


def _compare_markdown(new: str, old: str, relpath: str) -> None:
    """Text exactly; the numbers in it to one unit in the last printed place.

    Markdown prints 2-4 decimals; a value on a rounding boundary may flip its last digit
    between machines, so each number is compared with a tolerance of one unit in its
    last printed place (and 1e-4 relative), everything else character by character."""
    a, b = _normalise(new), _normalise(old)
    assert len(a) == len(b), f"{relpath}: {len(a)} lines, golden has {len(b)}"
    for i, (la, lb) in enumerate(zip(a, b, strict=True)):
        assert NUMBER.sub("#", la) == NUMBER.sub("#", lb), f"{relpath}:{i + 1}: {la!r}"
        for na, nb in zip(NUMBER.findall(la), NUMBER.findall(lb), strict=True):
            # integers (levels, severities, angles, counts) must match exactly
            decimals = len(nb.split(".")[1].split("e")[0]) if "." in nb else None
            ulp = 10.0 ** -decimals if decimals is not None else 0.0
            assert abs(float(na) - float(nb)) <= ulp + 1e-4 * abs(float(nb)), (
                f"{relpath}:{i + 1}: {na} vs golden {nb}")


def _compare_csv(new: Path, old: Path) -> None:
    a, b = pd.read_csv(new), pd.read_csv(old)
    assert list(a.columns) == list(b.columns), new.name
    assert a.shape == b.shape, new.name
    for col in a.columns:
        if pd.api.types.is_numeric_dtype(b[col]) and not pd.api.types.is_bool_dtype(b[col]):
            np.testing.assert_allclose(a[col].to_numpy(float), b[col].to_numpy(float),
                                       rtol=1e-4, atol=2e-4, err_msg=f"{new}: {col}")
        else:
            assert a[col].astype(str).tolist() == b[col].astype(str).tolist(), f"{new}: {col}"


@pytest.mark.parametrize("relpath", [str(p.relative_to(GOLDEN)) for p in _golden_files(GOLDEN)])
def test_matches_golden(report_dir: Path, relpath: str) -> None:
    new, old = report_dir / relpath, GOLDEN / relpath
    assert new.is_file(), f"report did not write {relpath}"
    assert old.is_file(), f"golden file {relpath} missing: regenerate (see module docstring)"
    if relpath.endswith(".csv"):
        _compare_csv(new, old)
    else:
        _compare_markdown(new.read_text(), old.read_text(), relpath)


def test_figures_and_timeseries_exist(report_dir: Path) -> None:
    for s in PRESETS:
        pngs = sorted((report_dir / s).glob("*.png"))
        assert len(pngs) >= 4, f"{s}: expected the study's four views, got {pngs}"
        assert all(p.stat().st_size > 10_000 for p in pngs)
        with (report_dir / s / "timeseries.csv").open() as fh:
            head = fh.readline().strip().split(",")
        assert head[:7] == ["t_s", "crank_deg"] + [f"{c}_velocity_mm_s" for c in COMPONENTS]


def test_summary_contract(summary: pd.DataFrame) -> None:
    assert list(summary.columns) == [
        "scenario", "component", "rpm", "vrms_mm_s", "zone", "impact", "likelihood",
        "risk_score", "risk_level", "risk_label", "baseline_vrms_mm_s", "deviation_ratio",
        "anomaly", "failure_mode", "action", "sensor_check",
        "likelihood_reason", "failure_probability", "risk_score_low", "risk_score_high",
        "risk_level_low", "risk_level_high", "risk_level_probability",
        "fault_parameter", "fault_factor", "fault_factor_low", "fault_factor_high"]
    assert len(summary) == len(PRESETS) * len(COMPONENTS)


def test_fault_size_only_where_a_source_is_flagged_and_near_the_preset(summary):
    """Severity (calibration/severity.py) on the presets. Independent reasons: the presets'
    own fault fields. piston-fault widens the skirt clearance x2.0 (and lowers damping,
    adds rough-contact noise, both of which raise the piston's vibration in the same
    direction), so the clearance fitted alone must cover 2.0 and not fall below it by
    more than the interval; crankshaft-fault widens the bearing clearance x2.5 and
    lowers the crankshaft damping to 0.3, which raises the crankshaft's levels further
    (x1.1 alone at 1600 rpm), so the bearing clearance fitted alone must be above 2.5
    and at most the model's range end 5."""
    sized = summary[summary["fault_parameter"].fillna("") != ""]
    assert set(zip(sized["scenario"], sized["component"], strict=True)) == {
        ("piston-fault", "piston"), ("crankshaft-fault", "crankshaft")}
    p = _rows(summary, "piston-fault").loc["piston"]
    assert p["fault_parameter"] == "piston_clearance_factor"
    assert p["fault_factor_low"] <= 2.0 <= p["fault_factor_high"]
    assert p["fault_factor_low"] < p["fault_factor"] < p["fault_factor_high"]
    c = _rows(summary, "crankshaft-fault").loc["crankshaft"]
    assert c["fault_parameter"] == "bearing_clearance_factor"
    # the interval may reach the field's range end (clipped there, never beyond it)
    assert 2.5 < c["fault_factor_low"] < c["fault_factor"] < c["fault_factor_high"] <= 5.0


# ---- why the golden results are right (domain notes §6) -----------------------------

def _rows(summary: pd.DataFrame, scenario: str) -> pd.DataFrame:
    return summary[summary["scenario"] == scenario].set_index("component")


def _flag(value: object) -> bool:
    return str(value).strip().lower() in ("true", "yes", "1")


@pytest.mark.parametrize("scenario", HEALTHY)
def test_healthy_is_good_or_satisfactory_level_1_no_flag(summary, scenario):
    rows = _rows(summary, scenario)
    assert set(rows["zone"]) <= {"Good", "Satisfactory"}
    assert (rows["risk_level"] == 1).all()
    assert not any(_flag(v) for v in rows["anomaly"])
    assert np.allclose(rows["deviation_ratio"], 1.0)  # a healthy scenario is its own baseline


def test_vibration_grows_with_rpm(summary):
    low, med, high = (_rows(summary, s)["vrms_mm_s"] for s in ("low-rpm", "medium-rpm",
                                                                  "high-rpm"))
    assert (low < med).all() and (med < high).all()


def test_piston_fault_flags_the_piston_within_the_standard(summary):
    rows = _rows(summary, "piston-fault")
    piston = rows.loc["piston"]
    assert _flag(piston["anomaly"]) and piston["deviation_ratio"] >= 1.25
    assert piston["zone"] in ("Good", "Satisfactory")       # inside the standard
    assert piston["risk_level"] == 1                          # likelihood is low
    assert "piston" in str(piston["action"]).lower()          # inspect / recalibrate it
    # the piston fault changes the piston's amplitude most and stays local: the lateral
    # slap goes into the liner, not through the rod (others within 5 %, the steadiness
    # bound of a healthy run)
    assert rows["deviation_ratio"].idxmax() == "piston"
    assert ((rows.drop("piston")["deviation_ratio"] - 1.0).abs() < 0.05).all()


def test_crankshaft_fault_flags_the_crankshaft_with_a_lubrication_check(summary):
    """The crankshaft is the source (largest change, above the 1.25 flag threshold) and
    the fault spreads through the system along its transmission path: through the rod to
    the piston most, through the gear mesh to the camshaft and the timing gear by more
    than the 5 % cycle-to-cycle steadiness of a healthy run (test_model_invariants), and
    on through the cam to the valve train least (the squeeze film in the backlash and the
    valve train's own cam-driven motion attenuate it), but still up."""
    rows = _rows(summary, "crankshaft-fault")
    crank = rows.loc["crankshaft"]
    assert _flag(crank["anomaly"]) and crank["deviation_ratio"] >= 1.25
    assert rows["deviation_ratio"].idxmax() == "crankshaft"
    ratio = rows["deviation_ratio"]
    assert (ratio[["piston", "camshaft", "timing_gear"]] > 1.05).all()
    assert ratio["piston"] > min(ratio["camshaft"], ratio["timing_gear"]) > ratio["valve_train"]
    assert ratio["valve_train"] > 1.0
    assert all(str(m).startswith("transmitted from crankshaft")
               for m in rows.drop("crankshaft")["failure_mode"] if m != "none")
    assert crank["risk_level"] == 1
    action = str(crank["action"]).lower()
    assert "lubric" in action or "bearing" in action


def test_comparators_catch_real_changes(tmp_path: Path) -> None:
    """Negative control: the tolerances admit a last-digit flip, not a real change."""
    old = "| piston | 1.095 | Good |\n- enginehealth version: 0.1.0"
    _compare_markdown("| piston | 1.096 | Good |\n- enginehealth version: 9.9", old, "x.md")
    for changed in ("| piston | 1.105 | Good |", "| piston | 1.095 | Satisfactory |"):
        with pytest.raises(AssertionError):
            _compare_markdown(changed, old, "x.md")
    with pytest.raises(AssertionError):  # an integer (severity, level) changed by one
        _compare_markdown("| 7 |", "| 6 |", "x.md")
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    b.write_text("c,v\npiston,1.000000\n")
    a.write_text("c,v\npiston,1.000100\n")
    _compare_csv(a, b)
    a.write_text("c,v\npiston,1.010000\n")
    with pytest.raises(AssertionError):
        _compare_csv(a, b)
