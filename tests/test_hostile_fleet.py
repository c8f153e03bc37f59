"""Issue 26 item 9: fleet manifest records that lead out of the manifest's folder, and
foreign files whose bytes landed in fleet.csv / fleet.md through the error column."""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from enginehealth.cli import cli
from enginehealth.errors import InputError
from enginehealth.jobs.fleet import assess_fleet, read_manifest

HEADER = "engine_id,record,date,running_hours\n"
SECRET = "root:x:0:0:root:/root:/bin/bash\nalice:$6$saltsalt$hash:19000:0:99999:7:::\n"


@pytest.fixture
def fleet(tmp_path: Path) -> tuple[Path, Path]:
    """A manifest folder and, beside it, a folder with someone else's file."""
    folder, other = tmp_path / "fleet", tmp_path / "other"
    folder.mkdir()
    other.mkdir()
    (other / "shadow.csv").write_text(SECRET)
    return folder, other / "shadow.csv"


def _manifest(folder: Path, record: str) -> Path:
    path = folder / "m.csv"
    path.write_text(HEADER + f"aux-1,{record},2026-12-14,100\n")
    return path


@pytest.mark.parametrize("how", ["dotdot", "absolute", "link", "linked folder"])
def test_a_record_out_of_the_manifests_folder_is_refused(fleet, how):
    folder, secret = fleet
    if how == "link":
        (folder / "r.csv").symlink_to(secret)
    if how == "linked folder":
        (folder / "logs").symlink_to(secret.parent, target_is_directory=True)
    record = {"dotdot": "../other/shadow.csv", "absolute": str(secret), "link": "r.csv",
              "linked folder": "logs/shadow.csv"}[how]
    path = _manifest(folder, record)
    with pytest.raises(InputError) as err:
        read_manifest(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: line 2: column record: ")
    assert "outside the manifest's folder" in msg and "--records-anywhere" in msg
    (entry,) = read_manifest(path, anywhere=True)  # the option allows it
    assert os.path.realpath(entry.record) == os.path.realpath(secret)


def test_records_inside_the_folder_and_below_are_read(fleet):
    folder, _ = fleet
    (folder / "ship").mkdir()
    path = folder / "m.csv"
    path.write_text(HEADER + "aux-1,ship/a.csv,2026-12-14,100\n"
                    "aux-2,./ship/../b.csv,2026-12-14,100\n"
                    f"aux-3,{folder / 'c.csv'},2026-12-14,100\n")
    assert [e.record for e in read_manifest(path)] == [
        folder / "ship" / "a.csv", folder / "ship/../b.csv", folder / "c.csv"]


def test_the_cli_refuses_before_writing_anything(fleet, tmp_path):
    folder, _ = fleet
    path = _manifest(folder, "../other/shadow.csv")
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["assess", "--manifest", str(path), "--out", str(out)])
    assert res.exit_code == 1 and "outside the manifest's folder" in res.output
    assert "root:" not in res.output and not out.exists()
    res = CliRunner().invoke(cli, ["assess", "x.csv", "--records-anywhere"])
    assert res.exit_code == 2 and "--records-anywhere is for --manifest" in res.output


def test_a_foreign_file_as_a_record_is_named_never_quoted_in_the_report(fleet, tmp_path):
    """A file that is not a record (here a copy of a password file, inside the folder)
    fails its engine; the error column used to quote its first line ("unknown column
    'root:x:0:0:...'"), which then stood in fleet.csv and fleet.md."""
    folder, secret = fleet
    (folder / "shadow.csv").write_text(SECRET)
    out = tmp_path / "out"
    result = assess_fleet(_manifest(folder, "shadow.csv"), out, jobs=1)
    assert result.errors["aux-1"].startswith(f"{folder / 'shadow.csv'}: line 1 is not a "
                                             "record's header")
    for name in ("fleet.csv", "fleet.md"):
        text = (out / name).read_text()
        assert "is not a record's header" in text
        assert "root:x" not in text and "alice" not in text and "$6$" not in text


# --------------------------------------------------------------------------------------
# one validation of an engine's records for fleet and trend (issue 26 item 13)
# --------------------------------------------------------------------------------------

@settings(max_examples=150, deadline=None)
@given(rows=st.lists(st.tuples(st.integers(0, 6), st.integers(0, 30), st.sampled_from(
    [0.0, 100.0, 200.0, 300.0])), min_size=1, max_size=6))
def test_the_fleet_refuses_exactly_what_trend_s_rules_refuse(rows):
    """(record number, day, running hours) rows of one engine in any order: refused iff a
    row is listed twice (a record on the same day) or a later date has fewer running
    hours (a duplicated row and an earlier date with more hours were accepted by the
    fleet, refused by trend)."""
    from enginehealth.jobs.fleet import parse_manifest

    text = HEADER + "".join(f"aux-1,r{k}.csv,{dt.date(2026, 1, 1) + dt.timedelta(d)},{h}\n"
                            for k, d, h in rows)
    keys = [(k, d) for k, d, _ in rows]
    bad = len(set(keys)) < len(keys) or any(
        d1 < d2 and h1 > h2 for _, d1, h1 in rows for _, d2, h2 in rows)
    if bad:
        with pytest.raises(InputError, match=r"^m\.csv: engine aux-1: line \d+: "):
            parse_manifest(text, "m.csv")
    else:
        assert len(parse_manifest(text, "m.csv")) == len(rows)


def test_a_manifest_whose_every_record_is_missing_exits_1(fleet, tmp_path):
    folder, _ = fleet
    path = folder / "m.csv"
    path.write_text(HEADER + "".join(f"aux-{k},missing-{k}.csv,2026-12-14,100\n"
                                     for k in range(50)))
    res = CliRunner().invoke(cli, ["assess", "--manifest", str(path), "--out",
                                   str(tmp_path / "out"), "-q"])
    assert res.exit_code == 1 and "no engine was assessed: all 50" in res.output


@settings(max_examples=60, deadline=None)
@given(name=st.from_regex(r"[A-Za-z][A-Za-z0-9_-]{0,8}", fullmatch=True), data=st.data())
def test_engine_ids_that_differ_only_in_case_are_refused(name, data):
    """'Aux-1' and 'aux-1' were two engines whose report folders are one on macOS
    (issue 26 item 19); the same spelling twice is one engine."""
    from enginehealth.jobs.fleet import parse_manifest

    other = "".join(data.draw(st.sampled_from([c.lower(), c.upper()])) for c in name)
    text = HEADER + f"{name},a.csv,2026-01-01,1\n{other},b.csv,2026-01-02,2\n"
    if other == name:
        assert {e.engine_id for e in parse_manifest(text, "m.csv")} == {name}
    else:
        with pytest.raises(InputError, match=rf"^m\.csv: line 3: engine_id '{other}' differs "
                                             rf"from '{name}' \(line 2\) only in case"):
            parse_manifest(text, "m.csv")
