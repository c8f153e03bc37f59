"""Hostile use of the command line: signals during a run, non-finite and absurd option
values, leftovers of killed runs, huge sweep grids, names the report itself uses."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from enginehealth.cli import FiniteFloat, cli
from enginehealth.fileio import STALE_AFTER_S, remove_stale

ROOT = Path(__file__).resolve().parents[1]
MAIN = "from enginehealth.cli import main; main()"
LINUX = sys.platform.startswith("linux")


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(entry))
    return out


def _start(args: list[str], cwd: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    env.pop("ENGINEHEALTH_DEBUG", None)
    return subprocess.Popen([sys.executable, "-c", MAIN, *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def warm_cache(tmp_path_factory) -> None:
    """The compiled model in the session's cache, so that a signal does not land in the
    first-run compile (an interrupted compile is only redone, with a warning, later)."""
    where = tmp_path_factory.mktemp("warm")
    with _start(["simulate", "-q", "medium-rpm", "--out", "sim"], where) as proc:
        proc.communicate(timeout=300)
    assert proc.returncode == 0


def _wait_for_workers(proc: subprocess.Popen[str], timeout: float = 60.0) -> None:
    """Until the run has forked its first workers (it is simulating)."""
    end = time.monotonic() + timeout
    while not _children(proc.pid):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "no worker started"
        time.sleep(0.02)


def _leftovers(where: Path) -> list[str]:
    return sorted(p.name for p in where.rglob(".*") if "enginehealth" in p.name
                  and p.name != ".enginehealth-manifest.json")


@pytest.mark.skipif(not LINUX or (os.cpu_count() or 1) < 2, reason="needs /proc, 2 cores")
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_report_is_one_line_and_its_exit_code(warm_cache, tmp_path, sig,
                                                               code):
    with _start(["report", "--out", "rep"], tmp_path) as proc:
        _wait_for_workers(proc)
        workers = _children(proc.pid)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == code
    assert err == "interrupted; no output was written\n"  # no "Aborted!", no CVODES noise
    assert not (tmp_path / "rep").exists()
    assert _leftovers(tmp_path) == []
    time.sleep(0.5)
    assert not [w for w in workers if os.path.exists(f"/proc/{w}")
                and open(f"/proc/{w}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]


@pytest.mark.skipif(not LINUX or (os.cpu_count() or 1) < 2, reason="needs /proc, 2 cores")
def test_a_sigkilled_report_leaves_staging_that_the_next_run_removes(warm_cache, tmp_path):
    """SIGKILL during the writing leaves the staging directory (nothing can run then);
    the next run into the same --out removes it, and keeps what is not its own."""
    with _start(["report", "--out", "rep"], tmp_path) as proc:
        end = time.monotonic() + 60
        while not any(p.name.startswith(".rep.enginehealth-staging.")
                      for p in tmp_path.iterdir()):
            assert proc.poll() is None and time.monotonic() < end
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    assert _leftovers(tmp_path), "expected the killed run's staging directory"
    foreign = tmp_path / ".rep.enginehealth-staging.mine-keep"  # not the tool's pattern
    foreign.mkdir()
    with _start(["report", "-q", "medium-rpm", "--out", "rep"], tmp_path) as proc:
        proc.communicate(timeout=120)
    assert proc.returncode == 0
    assert _leftovers(tmp_path) == [foreign.name]


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_remove_stale_takes_only_its_own_pattern_of_dead_or_old_owners(tmp_path):
    dead, alive = _dead_pid(), os.getppid()
    made = {}
    for label, name in [("dead", f".x.enginehealth-staging.{dead}-ab1_c"),
                        ("alive", f".x.enginehealth-staging.{alive}-ab1_c"),
                        ("legacy-new", ".x.enginehealth-staging.ab1_c"),
                        ("legacy-old", ".x.enginehealth-staging.zz9"),
                        ("other-out", f".y.enginehealth-staging.{dead}-ab1_c"),
                        ("user", "x.enginehealth-staging.1-a")]:
        (tmp_path / name).mkdir()
        made[label] = tmp_path / name
    old = time.time() - STALE_AFTER_S - 60
    os.utime(made["legacy-old"], (old, old))
    link = tmp_path / f".x.enginehealth-staging.{dead}-lnk"
    link.symlink_to(made["user"])
    pattern = re.compile(re.escape(".x.enginehealth-staging.")
                         + r"(?:(?P<pid>[0-9]+)-)?[a-z0-9_]+")
    removed = remove_stale(tmp_path, pattern, "dir")
    assert sorted(p.name for p in removed) == sorted([made["dead"].name,
                                                      made["legacy-old"].name])
    assert made["alive"].is_dir() and made["legacy-new"].is_dir()
    assert made["other-out"].is_dir() and made["user"].is_dir() and link.is_symlink()


# --------------------------------------------------------------------------------------
# float options
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("args", [
    ["--rpm", "inf"], ["--rpm", "-inf"], ["--rpm", "nan"], ["--rpm", "1e300"],
    ["--rpm", "0"], ["--rpm", "-1600"], ["--rpm", "fast"],
    ["--fs", "nan"], ["--fs", "inf"], ["--fs", "0.5"], ["--fs", "1e12"],
])
def test_float_options_refuse_non_finite_and_absurd_values(runner, tmp_path, args):
    rec = tmp_path / "a.csv"
    rec.write_text("time_s,piston_velocity_mm_s\n0,0\n")
    res = runner.invoke(cli, ["assess", str(rec), *args, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert f"Invalid value for '{args[0]}'" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "o").exists()


def test_finite_float_accepts_its_range_inclusive():
    t = FiniteFloat(1.0, 20000.0, "rpm")
    assert t.convert("1", None, None) == 1.0
    assert t.convert("20000", None, None) == 20000.0
    assert t.convert(1600.0, None, None) == 1600.0
