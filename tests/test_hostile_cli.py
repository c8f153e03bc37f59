"""Hostile use of the command line: signals during a run, non-finite and absurd option
values, leftovers of killed runs, huge sweep grids, names the report itself uses."""

from __future__ import annotations

import contextlib
import importlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from enginehealth.cli import FiniteFloat, cli
from enginehealth.fileio import STALE_AFTER_S, remove_stale
from tests.procs import alive, children

ROOT = Path(__file__).resolve().parents[1]
MAIN = "from enginehealth.cli import main; main()"
LINUX = sys.platform.startswith("linux")


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


def _start(args: list[str], cwd: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    env.pop("ENGINEHEALTH_DEBUG", None)
    return subprocess.Popen([sys.executable, "-c", MAIN, *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def warm_cache(tmp_path_factory) -> None:
    """The compiled model in the session's cache, so that a signal does not land in the
    first-run compile (an interrupted compile is only redone, with a warning, later):
    the simulations' integrator and the modes' one (report starts its crossings at once)."""
    where = tmp_path_factory.mktemp("warm")
    for args in (["simulate", "-q", "medium-rpm", "--out", "sim"],
                 ["modes", "-q", "--rpm", "1500:1600:2", "--out", "modes"]):
        with _start(args, where) as proc:
            proc.communicate(timeout=300)
        assert proc.returncode == 0


def _wait_for_workers(proc: subprocess.Popen[str], timeout: float = 60.0) -> None:
    """Until the run has forked its first workers (it is simulating)."""
    end = time.monotonic() + timeout
    while not children(proc.pid):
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
        workers = children(proc.pid)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == code
    assert err == "interrupted; no output was written\n"  # no "Aborted!", no CVODES noise
    assert not (tmp_path / "rep").exists()
    assert _leftovers(tmp_path) == []
    time.sleep(0.5)
    assert not [w for w in workers if alive(w)]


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


# --------------------------------------------------------------------------------------
# sweep grid size (item 9)
# --------------------------------------------------------------------------------------

def test_a_huge_sweep_grid_is_refused_at_once_with_its_size_and_the_option(runner, tmp_path,
                                                                           monkeypatch):
    """10^9 runs: refused before any simulation (no simulation may start), naming the
    size and --max-runs; a single axis of 10^9 values is refused before it is built."""
    sweep_mod = importlib.import_module("enginehealth.jobs.sweep")

    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated before the grid was checked")
    monkeypatch.setattr(sweep_mod, "map_with_runtime", no_simulation)
    out = tmp_path / "s.csv"
    start = time.monotonic()
    res = runner.invoke(cli, ["sweep", "--rpm", "1000:2200:1000", "--load", "0:1:100",
                              "--piston-damping", "0.1:1:10", "--bearing-clearance", "1:2:1000",
                              "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert "1,000,000,000 runs" in res.output and "--max-runs 1000000000" in res.output
    res = runner.invoke(cli, ["sweep", "--rpm", "1000:2200:1000000000", "--out", str(out)])
    assert res.exit_code == 2 and "1000000000 values" in res.output
    assert time.monotonic() - start < 10 and not out.exists()
    # the Python API refuses the same way
    spec = sweep_mod.SweepSpec(rpm=tuple(float(r) for r in range(1000, 2001)),
                               load=tuple(k / 200 for k in range(200)))
    with pytest.raises(sweep_mod.ConfigError, match=r"200,200 runs .*--max-runs 200200"):
        sweep_mod.sweep(spec, out)


def test_sweep_max_runs_lets_a_grid_through_and_streams_it(runner, tmp_path):
    """--max-runs sets the limit: a 2 x 2 grid is refused with 3 and runs with 4, giving
    the same rows as under the default limit, one per run in grid order."""
    out1, out2 = tmp_path / "a.csv", tmp_path / "b.csv"
    base = ["sweep", "--rpm", "1200,1600", "--piston-clearance", "1,2", "--cycles", "1",
            "--warmup", "1", "--jobs", "2", "-q"]
    res = runner.invoke(cli, [*base, "--max-runs", "3", "--out", str(out1)])
    assert res.exit_code == 2 and "4 runs" in res.output and "--max-runs 4" in res.output
    res = runner.invoke(cli, [*base, "--max-runs", "1", "--out", str(out1)])
    assert res.exit_code == 2 and "Invalid value for '--rpm': more than the 1" in res.output
    assert runner.invoke(cli, [*base, "--max-runs", "4", "--out", str(out1)]).exit_code == 0
    assert runner.invoke(cli, [*base, "--out", str(out2)]).exit_code == 0
    rows = out1.read_text().splitlines()
    assert out1.read_bytes() == out2.read_bytes() and len(rows) == 5
    assert [r.split(",")[0] for r in rows[1:]] == ["run-0001", "run-0002", "run-0003",
                                                   "run-0004"]


@pytest.mark.parametrize("value", ["nan", "inf", "1,nan", "1:inf:3"])
def test_sweep_axes_refuse_non_finite_values(runner, tmp_path, value):
    res = runner.invoke(cli, ["sweep", "--rpm", "1600", "--piston-damping", value,
                              "--out", str(tmp_path / "s.csv")])
    assert res.exit_code == 2 and "Invalid value for '--piston-damping'" in res.output


# --------------------------------------------------------------------------------------
# late failures moved before the first simulation (item 17)
# --------------------------------------------------------------------------------------

def _no_simulation(monkeypatch) -> None:
    report_mod = importlib.import_module("enginehealth.jobs.report")
    simulate_mod = importlib.import_module("enginehealth.jobs.simulate")

    def refuse(*args, **kwargs):
        raise AssertionError("simulated before the scenarios were checked")
    monkeypatch.setattr(report_mod, "simulate_many", refuse)
    monkeypatch.setattr(simulate_mod, "simulate_many", refuse)


@pytest.mark.parametrize(("table", "needle"), [
    ("[scenarios.{long}]\nrpm = 1600\n", "has 300 characters; at most 100"),
    ('[scenarios."fmea.md"]\nrpm = 1600\n', "name of a file the report writes"),
    ('[scenarios."summary.csv"]\nrpm = 1600\n', "name of a file the report writes"),
    ('[scenarios.".enginehealth-manifest.json"]\nrpm = 1600\n', "plain folder name"),
])
def test_bad_scenario_names_fail_when_the_config_is_read(runner, tmp_path, monkeypatch,
                                                          table, needle):
    _no_simulation(monkeypatch)
    cfg = tmp_path / "c.toml"
    cfg.write_text(table.format(long="a" * 300))
    for command in ("report", "simulate"):
        res = runner.invoke(cli, [command, "--config", str(cfg), "--out", str(tmp_path / "o")])
        assert res.exit_code == 1, res.output
        assert needle in res.output and str(cfg) in res.output
        assert "Traceback" not in res.output


def test_a_name_of_exactly_the_limit_is_accepted():
    from enginehealth.model.scenarios import MAX_NAME_LENGTH, Scenario
    s = Scenario("a" * MAX_NAME_LENGTH, "ok", rpm=1600.0, piston_damping_factor=0.5)
    assert len(s.healthy_twin().name) == MAX_NAME_LENGTH + len(".healthy")
    with pytest.raises(Exception, match="at most 100"):
        Scenario("a" * (MAX_NAME_LENGTH + 1), "too long", rpm=1600.0)


def test_report_writes_only_reserved_names_besides_its_scenarios(tmp_path):
    """RESERVED_NAMES must cover every top-level file the report writes (else a scenario
    of that name would collide with it at the very end of a run)."""
    from enginehealth.jobs.report import report
    from enginehealth.model.scenarios import RESERVED_NAMES
    from enginehealth.model.settings import SimulationSettings
    done = report(["medium-rpm"], out=tmp_path / "r",
                  settings=SimulationSettings(cycles=1, warmup_cycles=0))
    top = {p.name for p in (tmp_path / "r").iterdir() if not p.name.startswith(".")}
    assert top - {"medium-rpm"} <= RESERVED_NAMES and done.out is not None


def test_report_twice_the_same_name_is_refused(runner, tmp_path, monkeypatch):
    _no_simulation(monkeypatch)
    res = runner.invoke(cli, ["report", "medium-rpm", "medium-rpm", "--out", str(tmp_path / "o")])
    assert res.exit_code == 1 and "'medium-rpm' is given more than once" in res.output


def test_a_factor_pushing_a_parameter_out_of_range_names_field_parameter_and_file(
        runner, tmp_path, monkeypatch):
    """skirt clearance 3e-4 m (allowed up to 1e-3 m) x 4.5 = 1.35e-3 m: refused before
    any simulation, naming the field the user wrote, the parameter, its range, the file."""
    _no_simulation(monkeypatch)
    cfg = tmp_path / "hell.toml"
    cfg.write_text("[parameters.piston]\nskirt_clearance_m = 3e-4\n"
                   "[scenarios.hell]\nrpm = 1600\npiston_clearance_factor = 4.5\n")
    res = runner.invoke(cli, ["report", "hell", "--config", str(cfg),
                              "--out", str(tmp_path / "o")])
    assert res.exit_code == 1, res.output
    for part in (f"{cfg}: scenarios.hell", "piston_clearance_factor = 4.5",
                 "piston.skirt_clearance_m", "[1e-06, 0.001]", "from 0.5 to 3.33"):
        assert part in res.output, (part, res.output)
    # a preset the user's parameters make impossible: piston-fault doubles the clearance
    cfg.write_text("[parameters.piston]\nskirt_clearance_m = 6e-4\n")
    res = runner.invoke(cli, ["report", "piston-fault", "--config", str(cfg),
                              "--out", str(tmp_path / "o")])
    assert res.exit_code == 1 and "scenario 'piston-fault'" in res.output
    assert str(cfg) in res.output and "piston_clearance_factor = 2" in res.output
    # the sweep: one axis value over the edge is refused before any run
    res = runner.invoke(cli, ["sweep", "--rpm", "1600", "--piston-clearance", "1,2",
                              "--config", str(cfg), "--out", str(tmp_path / "s.csv")])
    assert res.exit_code == 1 and "sweep --piston-clearance 2" in res.output
    assert "skirt_clearance_m" in res.output and not (tmp_path / "s.csv").exists()


# --------------------------------------------------------------------------------------
# records: rpm column and paths (item 18)
# --------------------------------------------------------------------------------------

def _rpm_record(path: Path, rpm_value: float) -> Path:
    import numpy as np
    fs = 5000.0
    t = np.arange(int(fs * 1.0)) / fs
    v = np.sin(2 * np.pi * 80.0 * t)
    lines = ["time_s,piston_velocity_mm_s,rpm"]
    lines += [f"{a:.6f},{b:.6f},{rpm_value:g}" for a, b in zip(t, v, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("value", [0.0, -1600.0, 1e6])
def test_an_impossible_rpm_column_is_refused_even_with_rpm(tmp_path, value):
    from enginehealth.errors import InputError
    from enginehealth.measurement.processing import measure_speed
    from enginehealth.measurement.records import read_record
    rec = read_record(_rpm_record(tmp_path / "a.csv", value))
    for given in (None, 1600.0):
        with pytest.raises(InputError, match=r"column rpm: mean speed .* impossible"):
            measure_speed(rec, given)


def test_rpm_option_and_column_are_cross_checked(tmp_path):
    from enginehealth.measurement.processing import measure_speed
    from enginehealth.measurement.records import read_record
    rec = read_record(_rpm_record(tmp_path / "a.csv", 1600.0))
    assert measure_speed(rec, 1620.0).warnings == ()          # 1.25 % off: fine
    far = measure_speed(rec, 1000.0)                          # 37.5 % off: a warning
    assert far.rpm == 1000.0
    assert len(far.warnings) == 1 and "37.5%" in far.warnings[0]


def test_the_same_record_by_two_paths_is_assessed_once(tmp_path, monkeypatch):
    from enginehealth.measurement.records import expand_record_paths
    d = tmp_path / "logs"
    d.mkdir()
    a = _rpm_record(d / "a.csv", 1600.0)
    b = _rpm_record(d / "b.csv", 1600.0)
    (tmp_path / "link.csv").symlink_to(a)
    monkeypatch.chdir(tmp_path)
    got = expand_record_paths(["logs/a.csv", "./logs/a.csv", "logs", str(a), "link.csv",
                               "logs/../logs/b.csv"])
    assert got == [Path("logs/a.csv"), Path("logs/b.csv")]
    assert b.exists()


def test_sweep_chunks_give_the_same_bytes_as_one_chunk(tmp_path, monkeypatch):
    """The grid is streamed in chunks, each with its own baselines: chunks of 1 run and
    of the whole grid write the same bytes (a repeated speed too, whose baseline is
    simulated again in a later chunk: the same bits)."""
    sweep_mod = importlib.import_module("enginehealth.jobs.sweep")
    from enginehealth.model.settings import SimulationSettings
    spec = sweep_mod.SweepSpec(rpm=(1200.0, 1600.0, 1200.0), piston_clearance_factor=(1.0, 2.0))
    tiny = SimulationSettings(cycles=1, warmup_cycles=0)
    outs = []
    for chunk in (1, 4096):
        monkeypatch.setattr(sweep_mod, "CHUNK_RUNS", chunk)
        out = tmp_path / f"s{chunk}.csv"
        assert sweep_mod.sweep(spec, out, settings=tiny, jobs=2) == 6
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]


# --------------------------------------------------------------------------------------
# a signal while the model is integrated in this process (issue 26 item 1)
# --------------------------------------------------------------------------------------

def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _wait_for_integration(proc: subprocess.Popen[str], cpu_after_s: float,
                          timeout: float = 60.0) -> None:
    """Until the run has loaded the compiled model (its first simulation) and used
    ``cpu_after_s`` more seconds of CPU: then it integrates in this process (assess's
    model baseline, then the fault signatures and severity libraries, all ``jobs=1``)."""
    end = time.monotonic() + timeout
    start = None
    while True:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "the run never integrated"
        with contextlib.suppress(OSError):
            if start is None and "engine_cycles" in Path(f"/proc/{proc.pid}/maps").read_text():
                start = _cpu_s(proc.pid)
            if start is not None and _cpu_s(proc.pid) - start >= cpu_after_s:
                return
        time.sleep(0.02)


@pytest.fixture(scope="module")
def fault_record(warm_cache, tmp_path_factory) -> Path:
    """A 10-cycle record of the simulated piston fault: assess flags it, so its
    diagnosis simulates the fault signatures and severity libraries."""
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate
    from tests.test_assess_cli import as_record
    where = tmp_path_factory.mktemp("fault") / "piston.csv"
    return as_record(simulate(PRESETS["piston-fault"],
                              settings=SimulationSettings(cycles=10)), where)


@pytest.mark.skipif(not LINUX, reason="needs /proc")
@pytest.mark.parametrize(("command", "sig", "code"), [("assess", signal.SIGINT, 130),
                                                      ("assess", signal.SIGTERM, 143),
                                                      ("trend", signal.SIGTERM, 143)])
def test_a_signal_during_the_integration_in_process_is_an_interruption(fault_record, tmp_path,
                                                                       command, sig, code):
    """Issue 26 item 1: CasADi's integrators check Python's signals from their
    right-hand side; a handler that raised there was a CVODES failure (exit 1, "rhs
    failed: KeyboardInterrupt", "CVODES failed (CV_RHSFUNC_FAIL); hint: raise
    max_num_steps"). Now: the one line and the signal's exit code, nothing written."""
    if command == "assess":
        args = [str(fault_record)]
    else:  # a trend of three records, each assessed with its fault signatures
        rows = ["record,date,running_hours"]
        for k in range(3):
            shutil.copy(fault_record, tmp_path / f"r{k}.csv")
            rows.append(f"r{k}.csv,2024-0{k + 1}-01,{1000 + 500 * k}")
        (tmp_path / "m.csv").write_text("\n".join(rows) + "\n")
        args = ["m.csv"]
    with _start([command, *args, "--rpm", "1600", "--out", "o"], tmp_path) as proc:
        _wait_for_integration(proc, 1.5)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    assert (proc.returncode, err) == (code, "interrupted; no output was written\n")
    assert not (tmp_path / "o").exists() and _leftovers(tmp_path) == []
