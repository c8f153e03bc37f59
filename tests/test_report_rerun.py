"""Re-running `report` into an existing --out: the scenario folders the previous run
wrote (its manifest lists them) and the new run does not write are removed; nothing the
manifest does not list is touched, even inside the report directory."""

from __future__ import annotations

import json

from enginehealth.fileio import MANIFEST_NAME
from enginehealth.jobs.report import report
from enginehealth.model.settings import SimulationSettings

SHORT = SimulationSettings(cycles=1, warmup_cycles=1)


def test_rerun_removes_the_folders_it_wrote_before_and_keeps_the_users(tmp_path):
    out = tmp_path / "rep"
    assert report(["medium-rpm", "low-rpm"], out=out, settings=SHORT).removed == ()
    assert (out / "low-rpm" / "report.md").is_file()
    (out / "notes.txt").write_text("mine\n")               # the user's, beside the report
    (out / "my-analysis").mkdir()                          # a folder of the user's
    (out / "my-analysis" / "plot.py").write_text("x = 1\n")
    done = report(["medium-rpm"], out=out, settings=SHORT)
    assert done.removed == ("low-rpm",)                    # and the job says so
    assert not (out / "low-rpm").exists()                  # written by run 1 only: removed
    assert (out / "medium-rpm" / "report.md").is_file()
    assert (out / "notes.txt").read_text() == "mine\n"
    assert (out / "my-analysis" / "plot.py").read_text() == "x = 1\n"
    listed = json.loads((out / MANIFEST_NAME).read_text())["entries"]
    assert set(listed) == {"summary.csv", "fmea.md", "medium-rpm"}
    assert "low-rpm" not in (out / "summary.csv").read_text()
    # nothing put aside or staged is left behind
    assert not [p for p in out.iterdir()
                if p.name.startswith(".enginehealth-") and p.name != MANIFEST_NAME]
