"""write_report: every file, byte-identical reruns, atomic failure, readable content."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from enginehealth import COMPONENTS
from enginehealth.errors import ConfigError, InputError
from enginehealth.inference.settings import InferenceSettings
from enginehealth.jobs.scoring import assess_results
from enginehealth.reports import figures, writer
from enginehealth.reports.assessment import sector_columns
from enginehealth.reports.writer import write_report

SCENARIOS = ("medium-rpm", "piston-fault", "crankshaft-fault")
PER_SCENARIO = ("sectors.csv", "timeseries.csv", "report.md", "vibration.png",
                "sectors.png", "orders.png", "zones.png")
META = {
    "version": "0.1.0",
    "package_versions": {"numpy": "9.9.9", "pandas": "8.8.8"},
    "parameter_sources": [
        {"group": "piston", "parameter": "bore [m]", "value": 0.085, "source": "dealer listing"},
        {"group": "combustion", "parameter": "peak pressure [bar]", "value": 75,
         "source": "estimate"},
    ],
    "config": "defaults",
}


@pytest.fixture(scope="module")
def synthetic_report_inputs(synthetic_result):
    medium = synthetic_result("medium-rpm", n_cycles=3)
    piston = synthetic_result("piston-fault", n_cycles=3, seed=7,
                              sector_gain={"piston": (135.0, 360.0, 2.0)})
    crank = synthetic_result("crankshaft-fault", n_cycles=3, seed=8,
                             bursts={"crankshaft": [(0, 30.0), (1, 200.0), (2, 400.0)]})
    results = [medium, piston, crank]
    baselines = {"medium-rpm": medium, "piston-fault": medium, "crankshaft-fault": medium}
    assessment = assess_results(results, baselines, InferenceSettings.default())
    return assessment, results, baselines


@pytest.fixture(scope="module")
def synthetic_report_dir(tmp_path_factory, synthetic_report_inputs):
    out = tmp_path_factory.mktemp("report") / "out"
    write_report(out, *synthetic_report_inputs, META)
    return out


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_every_file_is_written(synthetic_report_dir):
    expected = {"summary.csv", "fmea.md", ".enginehealth-manifest.json"} \
        | {f"{s}/{f}" for s in SCENARIOS for f in PER_SCENARIO}
    assert set(_digest(synthetic_report_dir)) == expected
    for s in SCENARIOS:
        for f in PER_SCENARIO:
            if f.endswith(".png"):
                data = (synthetic_report_dir / s / f).read_bytes()
                assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_second_run_is_byte_identical(tmp_path, synthetic_report_dir, synthetic_report_inputs):
    out = tmp_path / "again"
    write_report(out, *synthetic_report_inputs, META)
    assert _digest(out) == _digest(synthetic_report_dir)


def test_summary_csv_reads_back_with_the_contract(synthetic_report_dir, synthetic_report_inputs):
    assessment = synthetic_report_inputs[0]
    df = pd.read_csv(synthetic_report_dir / "summary.csv")
    assert list(df.columns) == list(assessment.summary.columns)
    assert df["anomaly"].dtype == bool
    pd.testing.assert_frame_equal(df, assessment.summary, check_dtype=False, atol=1e-9)


def test_timeseries_and_sectors_csv(synthetic_report_dir, synthetic_report_inputs):
    _, results, _ = synthetic_report_inputs
    for r in results:
        ts = pd.read_csv(synthetic_report_dir / r.scenario / "timeseries.csv")
        assert list(ts.columns[:7]) == ["t_s", "crank_deg"] + \
            [f"{c}_velocity_mm_s" for c in COMPONENTS]
        assert len(ts) == r.t_s.size
        # 7 significant digits
        np.testing.assert_allclose(ts["piston_velocity_mm_s"], r.velocity_mm_s["piston"],
                                   rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(ts["t_s"], r.t_s, rtol=1e-6, atol=1e-9)
        sec = pd.read_csv(synthetic_report_dir / r.scenario / "sectors.csv")
        assert list(sec.columns) == sector_columns()
        assert len(sec) == 16


def _flat(text: str) -> str:
    """Text with its line wrapping undone (prose is wrapped at tables.WRAP)."""
    return " ".join(text.split())


def test_fmea_markdown_content(synthetic_report_dir):
    text = (synthetic_report_dir / "fmea.md").read_text(encoding="utf-8")
    flat = _flat(text)
    for s in SCENARIOS:
        assert f"### Scenario {s}" in text
        assert f"### Fired rules: {s}" in text
        # the glance links each scenario's report and its figures
        assert f"[report]({s}/report.md)" in flat and f"[figures]({s}/report.md#figures)" in flat
    # the ISO scope caveat, domain.md section 3
    assert "15 kW" in flat and "100 kW" in flat and "10816-6" in flat
    assert "convention" in flat
    assert "valve and piston faults may not show" in flat
    # meta is printed in recognisable lines
    lines = text.splitlines()
    assert "- enginehealth version: 0.1.0" in lines
    assert "- package versions: numpy 9.9.9, pandas 8.8.8" in lines
    assert "- seeds: medium-rpm 0, piston-fault 7, crankshaft-fault 8" in lines
    assert "- config: defaults" in lines
    assert "dealer listing" in flat and "peak pressure [bar]" in flat
    # github tables through tabulate, rules and the study's failure modes
    assert any(line.startswith("|--") or line.startswith("| --") or line.startswith("|:-")
               for line in lines)
    assert "Good -> Very Low" in text
    assert "Piston slap" in text and "Crankshaft loosened" in text
    assert "inspect and recalibrate the piston installation" in flat.lower()


def test_fmea_sections_come_in_the_order_a_reader_acts_on(synthetic_report_dir):
    """Findings first, the worksheet next, the scenarios, then the appendix: parameters,
    fired rules, assumptions (issue 14)."""
    text = (synthetic_report_dir / "fmea.md").read_text(encoding="utf-8")
    heads = [ln for ln in text.splitlines() if ln.startswith("## ")]
    assert heads == ["## Findings at a glance", "## FMEA worksheet", "## Scenarios",
                     "## Appendix A — Parameters", "## Appendix B — Fired rules",
                     "## Appendix C — Assumptions"]
    glance = text.split("## Findings at a glance", 1)[1].split("\n## ", 1)[0]
    items = [ln for ln in glance.splitlines() if ln.startswith("- ")]
    assert [ln.split("**")[1] for ln in items] == list(SCENARIOS)  # one item per scenario
    piston = _flat(glance.split("**piston-fault**", 1)[1].split("\n- ", 1)[0])
    assert "worst zone Good" in piston and "flagged: piston" in piston
    assert "Top action (piston):" in piston
    medium = _flat(glance.split("**medium-rpm**", 1)[1].split("\n- ", 1)[0])
    assert "the healthy reference" in medium and "nothing flagged" in medium


@pytest.mark.parametrize("name", ["fmea.md", "piston-fault/report.md", "medium-rpm/report.md"])
def test_no_line_is_longer_than_the_limit(synthetic_report_dir, name):
    from enginehealth.reports.tables import LINE_LIMIT

    lines = (synthetic_report_dir / name).read_text(encoding="utf-8").splitlines()
    too_long = [(i + 1, len(ln)) for i, ln in enumerate(lines)
                if len(ln) > LINE_LIMIT and "version" not in ln]
    assert too_long == []


def test_scenario_report_content(synthetic_report_dir):
    text = (synthetic_report_dir / "piston-fault" / "report.md").read_text(encoding="utf-8")
    flat = _flat(text)
    assert text.startswith("# Scenario piston-fault")
    assert "baseline: medium-rpm" in flat
    assert ("Anomaly against the healthy baseline: piston: a level rise at 135–360° of the "
            "720° cycle.") in flat
    assert "3 whole 720° cycles scored" in flat  # the synthetic results hold 3 cycles
    for f in ("vibration.png", "sectors.png", "orders.png", "zones.png"):
        assert f"]({f})" in text
    assert "trend.png" not in text  # a simulation has no per-cycle trend
    healthy = (synthetic_report_dir / "medium-rpm" / "report.md").read_text(encoding="utf-8")
    assert "This is the healthy reference at 1600 rpm" in _flat(healthy)
    assert "ratio 1.00" not in healthy


def _boom(*args, **kwargs):
    raise RuntimeError("disk full (simulated)")


def test_failure_midway_leaves_no_output(tmp_path, monkeypatch, synthetic_report_inputs):
    real = figures.write_figures
    assessment = synthetic_report_inputs[0]
    second = assessment.scenarios[1]

    def second_fails(directory, data, *args, **kwargs):
        # figures run in worker processes: fail by scenario, not by a call counter
        if data.result.scenario == second:
            _boom()
        return real(directory, data, *args, **kwargs)

    monkeypatch.setattr(writer.figures, "write_figures", second_fails)
    out = tmp_path / "new"
    with pytest.raises(RuntimeError, match="simulated"):
        write_report(out, *synthetic_report_inputs, META)
    assert len(assessment.scenarios) >= 2  # it did fail midway, after another scenario
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # no staging directory left behind


def test_failure_leaves_an_existing_report_untouched(tmp_path, monkeypatch,
                                                     synthetic_report_inputs):
    out = tmp_path / "existing"
    out.mkdir()
    (out / "summary.csv").write_text("old summary\n", encoding="utf-8")
    (out / "notes.txt").write_text("keep me\n", encoding="utf-8")
    (out / "medium-rpm").mkdir()
    (out / "medium-rpm" / "report.md").write_text("old report\n", encoding="utf-8")
    before = _digest(out)
    monkeypatch.setattr(writer.tables, "fmea_markdown", _boom)
    with pytest.raises(RuntimeError):
        write_report(out, *synthetic_report_inputs, META)
    assert _digest(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["existing"]


def test_out_that_is_a_file_is_refused(tmp_path, synthetic_report_inputs):
    f = tmp_path / "a_file"
    f.write_text("x", encoding="utf-8")
    with pytest.raises(ConfigError, match="not a directory"):
        write_report(f, *synthetic_report_inputs, META)
    assert f.read_text(encoding="utf-8") == "x"


def test_results_must_match_the_assessment(tmp_path, synthetic_report_inputs):
    assessment, results, baselines = synthetic_report_inputs
    with pytest.raises(InputError, match="do not match"):
        write_report(tmp_path / "o", assessment, results[:1], baselines, META)
    assert not (tmp_path / "o").exists()


def test_meta_may_be_minimal(tmp_path, monkeypatch, synthetic_report_inputs):
    assessment, results, baselines = synthetic_report_inputs
    # figures do not read meta; skip drawing them to keep the test fast
    monkeypatch.setattr(writer.figures, "write_figures",
                        lambda *a, **k: list(figures.FIGURE_NAMES))
    out = tmp_path / "minimal"
    write_report(out, assessment, results[:1] + results[1:], baselines, {})
    text = (out / "fmea.md").read_text(encoding="utf-8")
    assert "- enginehealth version: unknown" in text.splitlines()
    assert "Not recorded for this run." in text
    assert "- seeds: medium-rpm 0, piston-fault 7, crankshaft-fault 8" in text.splitlines()


def test_a_text_writer_that_dies_fails_the_report(tmp_path, monkeypatch, synthetic_report_inputs):
    import os

    from enginehealth.batching import default_jobs

    if default_jobs(2) <= 1:
        pytest.skip("one core: the text files are written in this process")
    monkeypatch.setattr(writer, "_write_texts", lambda *a, **k: os._exit(3))
    out = tmp_path / "died"
    with pytest.raises(RuntimeError, match="exit code 3"):
        write_report(out, *synthetic_report_inputs, META)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_run_section_records_how_each_result_was_integrated(synthetic_report_inputs):
    """Reproducibility: the solver settings a result carries are printed with the seeds;
    results without them (synthetic, measured records) print no simulation line."""
    from dataclasses import replace

    from enginehealth.reports import tables

    assessment, results = synthetic_report_inputs[0], list(synthetic_report_inputs[1])
    assert "- simulation:" not in tables.assumptions(assessment, results, META)
    info = {"method": "bdf", "reltol": 1e-8, "abstol": 1e-5, "warmup_cycles": 2,
            "cycles": 4, "samples_per_cycle": 1200}
    results[0] = replace(results[0], info=info)
    text = tables.assumptions(assessment, results, META)
    assert ("- simulation: CVODES bdf, reltol 1e-08, abstol 1e-05 on the scaled states, "
            "2 warm-up + 4 kept cycles of 1200 samples") in " ".join(text.split())
