"""The hostile-input issue's item 4 end to end: `report tests --out <repo>` must not
replace the repository's own tests/ folder with a report folder."""

from __future__ import annotations

from click.testing import CliRunner

from enginehealth.cli import cli
from enginehealth.fileio import MANIFEST_NAME


def test_report_into_a_repository_refuses_to_replace_its_folder(tmp_path):
    repo = tmp_path / "repo"
    (repo / "tests").mkdir(parents=True)
    (repo / "tests" / "test_core.py").write_text("def test_core(): pass\n")
    cfg = tmp_path / "c.toml"
    cfg.write_text('[scenarios.tests]\nrpm = 1600\ndescription = "named like a folder"\n')
    res = CliRunner().invoke(cli, ["report", "tests", "--config", str(cfg), "--out",
                                   str(repo), "--quiet"])
    assert res.exit_code == 1, res.output
    assert f"{repo / 'tests'} exists and was not written by enginehealth" in res.output
    assert "Traceback" not in res.output and "internal error" not in res.output
    assert sorted(p.name for p in repo.iterdir()) == ["tests"]
    assert [p.name for p in (repo / "tests").iterdir()] == ["test_core.py"]
    # into a folder of its own it works, and a second run replaces its own output
    out = repo / "report"
    for _ in range(2):
        res = CliRunner().invoke(cli, ["report", "tests", "--config", str(cfg), "--out",
                                       str(out), "--quiet"])
        assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST_NAME, "fmea.md", "summary.csv",
                                                     "tests"]
