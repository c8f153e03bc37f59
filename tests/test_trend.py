"""``enginehealth trend``: the manifest reader (checked lines, fuzzed) and the projection on
simulated records whose fault grows at a known rate.

Independent reason of the projection test: the records are simulated with the piston
skirt clearance factor growing linearly, ``1 + h / 1000`` per running hour ``h``, so it
reaches the action threshold 2.0 at exactly 1000 h; the projected hours left after the
last record must bracket ``1000 - h_last``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from enginehealth.calibration.severity import ACT_THRESHOLDS
from enginehealth.cli import cli
from enginehealth.errors import InputError
from enginehealth.jobs.trend import fit_line, read_manifest
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import Scenario
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate

HEADER = "record,date,running_hours\n"


def _manifest(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "manifest.csv"
    p.write_text(HEADER + body, encoding="utf-8")
    return p


def test_manifest_reads_rows_relative_to_its_folder(tmp_path: Path) -> None:
    rows = read_manifest(_manifest(tmp_path, "a.csv,2026-01-01,0\nb.csv,2026-02-01,100\n"
                                             "c.csv,2026-03-01T08:00,250.5\n"))
    assert [r.path for r in rows] == [tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"]
    assert [r.running_hours for r in rows] == [0.0, 100.0, 250.5]
    assert [r.line for r in rows] == [2, 3, 4]


@pytest.mark.parametrize(("body", "needle"), [
    ("a.csv,2026-01-01,0\nb.csv,2026-01-01,10\nc.csv,2026-02-01,20\n",
     "line 3: date 2026-01-01 repeats"),
    ("a.csv,2026-02-01,0\nb.csv,2026-01-01,10\nc.csv,2026-03-01,20\n",
     "line 3: date 2026-01-01 is before"),
    ("a.csv,2026-01-01,0\nb.csv,2026-02-01,10\nc.csv,2026-03-01,5\n",
     "line 4: running_hours 5 is below"),
    ("a.csv,01/02/2026,0\n", "line 2: column date"),
    ("a.csv,2026-01-01,nan\n", "line 2: column running_hours"),
    ("a.csv,2026-01-01\n", "line 2: expected 3 fields"),
    ("a.csv,2026-01-01,0\nb.csv,2026-02-01,10\n", "at least 3"),
])
def test_manifest_refuses_with_file_and_line(tmp_path: Path, body: str, needle: str) -> None:
    path = _manifest(tmp_path, body)
    with pytest.raises(InputError, match=str(path).replace("\\", "\\\\")) as exc:
        read_manifest(path)
    assert needle in str(exc.value)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=400))
def test_manifest_fuzzed_bytes_give_rows_or_a_clean_error(tmp_path: Path, data: bytes) -> None:
    p = tmp_path / "fuzz.csv"
    p.write_bytes(HEADER.encode() + data)
    try:
        rows = read_manifest(p)
    except InputError as exc:
        assert str(p) in str(exc)
    else:
        assert len(rows) >= 3
        assert all(a.date < b.date for a, b in zip(rows, rows[1:], strict=False))


def test_line_fit_crossing_of_an_exact_line() -> None:
    # y = 1 + h/1000 with tiny symmetric noise: crosses 2.0 at 1000 h, 400 h after 600 h
    h = np.array([0.0, 200.0, 400.0, 600.0])
    y = 1.0 + h / 1000.0 + np.array([1e-4, -1e-4, -1e-4, 1e-4])
    line = fit_line(h, y)
    c = line.crossing(2.0, True, 600.0)
    assert c.hours == pytest.approx(400.0, abs=2.0)
    assert c.low <= 400.0 <= c.high


def _write_record(path: Path, rec: object) -> None:
    n = rec.n_samples  # type: ignore[attr-defined]
    S = rec.samples_per_cycle  # type: ignore[attr-defined]
    pulse = np.zeros(n)
    pulse[(np.arange(n) % S) < 5] = 1.0
    cols = {"time_s": rec.t_s, "rpm": np.full(n, rec.rpm)}  # type: ignore[attr-defined]
    for c in ("piston", "crankshaft"):
        cols[f"{c}_velocity_mm_s"] = rec.velocity_mm_s[c]  # type: ignore[attr-defined]
    cols["tdc_pulse"] = pulse
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.9g")


def test_trend_brackets_the_known_growth_of_a_fault(tmp_path: Path) -> None:
    rt = Runtime()
    st_ = SimulationSettings(cycles=12)
    hours = (0.0, 200.0, 400.0, 600.0)
    lines = []
    for k, h in enumerate(hours):
        s = Scenario(f"r{k}", "", rpm=1600.0, piston_clearance_factor=1.0 + h / 1000.0)
        _write_record(tmp_path / f"r{k}.csv", simulate(s, settings=st_, runtime=rt).record)
        lines.append(f"r{k}.csv,2026-0{k + 1}-01,{h:g}")
    manifest = tmp_path / "manifest.csv"
    manifest.write_text(HEADER + "\n".join(lines) + "\n", encoding="utf-8")
    out = tmp_path / "trend"
    res = CliRunner().invoke(cli, ["trend", str(manifest), "--out", str(out)])
    assert res.exit_code == 0, res.output
    table = pd.read_csv(out / "trend.csv")
    act = table[(table.component == "piston") & (table.metric == "fault_factor")]
    assert list(act.fault_parameter) == ["piston_clearance_factor"]
    threshold = ACT_THRESHOLDS["piston_clearance_factor"][0]
    truth = (threshold - 1.0) * 1000.0 - hours[-1]  # 400 h after the last record
    row = act.iloc[0]
    assert row.low <= truth <= row.high, row.to_dict()
    assert row.slope_low <= 1e-3 <= row.slope_high
    level = table[(table.component == "piston") & (table.metric == "vrms_mm_s")]
    assert set(level.limit) == {"zone C", "zone D"}
    assert (level.slope_per_h > 0).all()
    assert (out / "piston_trend.png").stat().st_size > 5000
    points = pd.read_csv(out / "records.csv")
    assert len(points) == 2 * len(hours)
    assert math.isclose(points.running_hours.max(), hours[-1])


def test_assess_sizes_a_measured_fault_and_no_severity_leaves_it_empty(tmp_path: Path) -> None:
    """A record of the model with the skirt clearance x2.3 (off the default grid 1, 1.8,
    2.6, ...), written as a CSV and read back through the measured path (angle-domain
    processing on 240 samples per cycle, the model baseline): the fitted clearance
    covers the truth and is within 25 % of it."""
    truth = 2.3
    rec = simulate(Scenario("worn", "", rpm=1600.0, piston_clearance_factor=truth),
                   settings=SimulationSettings(cycles=12), runtime=Runtime()).record
    _write_record(tmp_path / "worn.csv", rec)
    out = tmp_path / "a"
    res = CliRunner().invoke(cli, ["assess", str(tmp_path / "worn.csv"), "--out", str(out),
                                   "-q"])
    assert res.exit_code == 0, res.output
    s = pd.read_csv(out / "summary.csv").set_index("component")
    assert s.loc["piston", "anomaly"]
    assert s.loc["piston", "fault_parameter"] == "piston_clearance_factor"
    assert s.loc["piston", "fault_factor_low"] <= truth <= s.loc["piston", "fault_factor_high"]
    assert abs(s.loc["piston", "fault_factor"] - truth) <= 0.25 * truth
    assert s["fault_parameter"].isna().sum() == len(s) - 1  # empty where not sized
    out2 = tmp_path / "b"
    res = CliRunner().invoke(cli, ["assess", str(tmp_path / "worn.csv"), "--out", str(out2),
                                   "-q", "--no-severity"])
    assert res.exit_code == 0, res.output
    assert pd.read_csv(out2 / "summary.csv")["fault_parameter"].isna().all()


def test_trend_cli_refuses_a_duplicate_date_with_file_and_line(tmp_path: Path) -> None:
    path = _manifest(tmp_path, "a.csv,2026-01-01,0\nb.csv,2026-01-01,10\nc.csv,2026-02-01,20\n")
    out = tmp_path / "never"
    res = CliRunner().invoke(cli, ["trend", str(path), "--out", str(out)])
    assert res.exit_code == 1
    assert f"{path}: line 3: date 2026-01-01 repeats" in res.output
    assert "Traceback" not in res.output
    assert not out.exists()
