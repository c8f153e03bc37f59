"""Output that replaces only what enginehealth wrote, all at once or not at all
(hostile-input issue items 4, 5, 6, 13, 18), and bounded reads of regular files."""

from __future__ import annotations

import hashlib
import json
import os
import stat
from pathlib import Path

import pytest

from enginehealth import fileio
from enginehealth.errors import ConfigError, InputError
from enginehealth.fileio import (
    MANIFEST_FORMAT,
    MANIFEST_NAME,
    atomic_file,
    check_output_dir,
    check_output_file,
    open_regular,
    read_limited,
    read_manifest,
    staged_directory,
)


def _tree(root: Path) -> dict[str, str]:
    """Every path under ``root`` (dot entries too) -> content hash, or 'dir'."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _write(out: Path, files: dict[str, str]) -> None:
    """One 'run': write ``files`` (relative path -> text) through staged_directory."""
    with staged_directory(out) as stage:
        for rel, text in files.items():
            (stage / rel).parent.mkdir(parents=True, exist_ok=True)
            (stage / rel).write_text(text, encoding="utf-8")


RUN1 = {"summary.csv": "one\n", "fmea.md": "# one\n", "high-rpm/report.md": "h1\n",
        "low-rpm/report.md": "l1\n", "medium-rpm/report.md": "m1\n"}
RUN2 = {"summary.csv": "two\n", "fmea.md": "# two\n", "high-rpm/report.md": "h2\n",
        "medium-rpm/report.md": "m2\n", "piston-fault/report.md": "p2\n"}


# ---------------------------------------------------------------------------------------
# item 4: only what the tool wrote is replaced
# ---------------------------------------------------------------------------------------

def test_a_new_directory_gets_a_manifest_of_what_was_written(tmp_path):
    out = tmp_path / "rep"
    _write(out, RUN1)
    assert read_manifest(out) == {"fmea.md": "file", "summary.csv": "file",
                                  "high-rpm": "dir", "low-rpm": "dir", "medium-rpm": "dir"}
    data = json.loads((out / MANIFEST_NAME).read_text())
    assert data["format"] == MANIFEST_FORMAT
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]  # no staging left


def test_a_rerun_replaces_its_own_entries_removes_stale_ones_and_keeps_the_users(tmp_path):
    out = tmp_path / "rep"
    _write(out, RUN1)
    (out / "notes.txt").write_text("mine\n")
    _write(out, RUN2)
    assert (out / "summary.csv").read_text() == "two\n"
    assert (out / "high-rpm" / "report.md").read_text() == "h2\n"
    assert not (out / "low-rpm").exists()          # listed by run 1, not written by run 2
    assert (out / "notes.txt").read_text() == "mine\n"
    assert set(read_manifest(out)) == {"summary.csv", "fmea.md", "high-rpm", "medium-rpm",
                                       "piston-fault"}
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [MANIFEST_NAME]


def test_a_same_named_folder_of_the_user_is_never_replaced(tmp_path):
    """Item 4: `report tests --out <repo>` deleted the repository's tests/."""
    repo = tmp_path / "repo"
    (repo / "tests").mkdir(parents=True)
    (repo / "tests" / "test_x.py").write_text("def test(): pass\n")
    (repo / "README.md").write_text("readme\n")
    before = _tree(repo)
    with pytest.raises(ConfigError) as err:
        _write(repo, {"summary.csv": "s\n", "tests/report.md": "r\n"})
    msg = str(err.value)
    assert f"{repo / 'tests'} exists and was not written by enginehealth" in msg
    assert f"has no {MANIFEST_NAME}" in msg
    assert _tree(repo) == before
    with pytest.raises(ConfigError, match="was not written by enginehealth"):
        check_output_dir(repo, entries=["summary.csv", "tests"])   # the early check
    assert check_output_dir(repo, entries=["summary.csv", "high-rpm"]) == repo


def test_an_entry_the_manifest_does_not_list_is_refused(tmp_path):
    out = tmp_path / "rep"
    _write(out, RUN1)
    (out / "piston-fault").mkdir()
    (out / "piston-fault" / "mine.txt").write_text("mine\n")
    before = _tree(out)
    with pytest.raises(ConfigError, match=rf"piston-fault exists .*not listed in "
                                          rf".*{MANIFEST_NAME}"):
        _write(out, RUN2)
    assert _tree(out) == before


def test_an_entry_replaced_by_a_symlink_is_refused(tmp_path):
    out = tmp_path / "rep"
    _write(out, RUN1)
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "data").write_text("keep\n")
    (out / "high-rpm" / "report.md").unlink()
    (out / "high-rpm").rmdir()
    (out / "high-rpm").symlink_to(precious)
    with pytest.raises(ConfigError, match="written by enginehealth as a dir but is now a "
                                          "symbolic link"):
        _write(out, RUN2)
    assert (precious / "data").read_text() == "keep\n"


@pytest.mark.parametrize("text", ["not json", '{"format": "other/1", "entries": {}}',
                                  '{"format": "enginehealth-output/1", "entries": '
                                  '{"../x": "dir"}}', "[]"])
def test_an_invalid_manifest_is_refused_not_guessed_at(tmp_path, text):
    out = tmp_path / "rep"
    out.mkdir()
    (out / "summary.csv").write_text("old\n")
    (out / MANIFEST_NAME).write_text(text)
    before = _tree(out)
    with pytest.raises(ConfigError, match=rf"{MANIFEST_NAME} is not"):
        _write(out, RUN1)
    assert _tree(out) == before


# ---------------------------------------------------------------------------------------
# item 5: all or nothing, a true message
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("fail_at", [1, 2, 5, 8])
def test_a_failing_rename_rolls_back_to_the_old_output(tmp_path, monkeypatch, fail_at):
    """Item 5: a rename failing midway left a mix of old and new and a false message.
    Now every step is undone: the old output is byte for byte as it was."""
    out = tmp_path / "rep"
    _write(out, RUN1)
    (out / "notes.txt").write_text("mine\n")
    before = _tree(out)
    real = os.rename
    calls = []

    def flaky(src, dst, *args, **kwargs):
        calls.append(src)
        if len(calls) == fail_at:
            raise PermissionError(13, "Permission denied", str(src))
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(fileio.os, "rename", flaky)
    with pytest.raises(ConfigError) as err:
        _write(out, RUN2)
    monkeypatch.setattr(fileio.os, "rename", real)
    msg = str(err.value)
    assert "cannot move the new output into place: Permission denied" in msg
    assert str(calls[fail_at - 1]) in msg and "the previous output is unchanged" in msg
    assert _tree(out) == before                  # no .enginehealth-* leftovers either
    _write(out, RUN2)                            # and the next run works
    assert (out / "summary.csv").read_text() == "two\n"


def test_a_read_only_old_folder_is_replaced_and_removed(tmp_path):
    """Item 5's trigger: an old scenario folder that is not writable. It is renamed aside
    within its own parent (which needs no write permission on it) and deleted last."""
    out = tmp_path / "rep"
    _write(out, RUN1)
    (out / "high-rpm").chmod(0o555)
    try:
        _write(out, RUN2)
    finally:
        for p in out.iterdir():
            if p.is_dir():
                p.chmod(0o755)
    assert (out / "high-rpm" / "report.md").read_text() == "h2\n"
    assert not [p for p in out.iterdir() if p.name.startswith(".enginehealth-old")]


def test_a_failure_while_writing_leaves_everything_as_it_was(tmp_path):
    out = tmp_path / "rep"
    _write(out, RUN1)
    before = _tree(out)
    with pytest.raises(ConfigError, match="simulated disk full; nothing was written"), \
            staged_directory(out) as stage:
        (stage / "summary.csv").write_text("half\n")
        raise OSError(28, "simulated disk full")
    assert _tree(out) == before


# ---------------------------------------------------------------------------------------
# item 13: --out . with an unwritable parent
# ---------------------------------------------------------------------------------------

def test_out_dot_needs_only_itself_writable(tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    real = os.access
    monkeypatch.setattr(fileio.os, "access",
                        lambda p, mode: False if Path(p) == tmp_path else real(p, mode))
    monkeypatch.chdir(work)
    assert check_output_dir(".") == Path(".")
    _write(Path("."), RUN1)
    assert (work / "summary.csv").read_text() == "one\n"
    with pytest.raises(ConfigError, match=r"cannot create it: parent directory .* is not "
                                          "writable"):
        check_output_dir(tmp_path / "new")


def test_out_that_is_a_file_or_dangling_link_is_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("keep\n")
    with pytest.raises(ConfigError, match="exists and is not a directory"):
        check_output_dir(f)
    link = tmp_path / "l"
    link.symlink_to(tmp_path / "nowhere")
    with pytest.raises(ConfigError, match="dangling symbolic link"):
        check_output_dir(link)


def test_new_output_directory_respects_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        _write(tmp_path / "rep", RUN1)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "rep").stat().st_mode) == 0o750
    assert stat.S_IMODE((tmp_path / "rep" / MANIFEST_NAME).stat().st_mode) == 0o640


# ---------------------------------------------------------------------------------------
# item 6 and 18: atomic_file
# ---------------------------------------------------------------------------------------

@pytest.mark.skipif(not os.path.exists("/dev/null"), reason="no /dev/null")
def test_atomic_file_refuses_a_device():
    """Item 6: `sweep --out /dev/null` replaced the device with a regular file."""
    with pytest.raises(ConfigError, match="/dev/null: is a character device"):
        check_output_file("/dev/null")
    with pytest.raises(ConfigError, match="character device"), atomic_file("/dev/null"):
        pass
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs")
def test_atomic_file_refuses_a_fifo_and_a_directory(tmp_path):
    fifo = tmp_path / "s.csv"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match=r"s\.csv: is a FIFO"), atomic_file(fifo):
        pass
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    with pytest.raises(ConfigError, match="is a directory"), atomic_file(tmp_path):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.csv"]


def test_atomic_file_gives_the_mode_open_would(tmp_path):
    """Item 18: output files were 0600; a new file gets 0666 less the umask, a replaced
    one keeps its mode, as open() would."""
    old = os.umask(0o022)
    try:
        with atomic_file(tmp_path / "new.csv") as fh:
            fh.write("a\n")
        existing = tmp_path / "old.csv"
        existing.write_text("x\n")
        existing.chmod(0o640)
        with atomic_file(existing) as fh:
            fh.write("b\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "new.csv").stat().st_mode) == 0o644
    assert stat.S_IMODE(existing.stat().st_mode) == 0o640 and existing.read_text() == "b\n"


def test_atomic_file_follows_a_symlink_and_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "real.csv"
    target.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    with atomic_file(link) as fh:
        fh.write("new\n")
    assert link.is_symlink() and target.read_text() == "new\n"
    with pytest.raises(RuntimeError), atomic_file(target) as fh:
        fh.write("half")
        raise RuntimeError("stop")
    assert target.read_text() == "new\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.csv", "real.csv"]


# ---------------------------------------------------------------------------------------
# bounded reads
# ---------------------------------------------------------------------------------------

def test_read_limited_and_open_regular(tmp_path):
    f = tmp_path / "c.toml"
    f.write_bytes(b"x" * 100)
    assert read_limited(f, 100, "config file") == b"x" * 100
    with pytest.raises(ConfigError, match=r"c\.toml: config file is larger than 99 bytes"):
        read_limited(f, 99, "config file")
    with pytest.raises(InputError, match="cannot read record: it is a directory"):
        open_regular(tmp_path, "record", InputError)
    with pytest.raises(InputError, match="No such file"):
        open_regular(tmp_path / "none", "record", InputError)
