"""The Dask backend (``--scheduler``) and the fleet manifest (``assess --manifest``).

Every distributed result is compared with the default run (local processes, or this
process) byte for byte: the tasks are the same functions, the compiled model is built or
loaded from the compile cache on each worker, and results are written in input order.
A worker killed mid-run must leave the output complete and identical (the scheduler
re-runs its tasks, each result is taken once). A bad record fails its engine only.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from enginehealth.cli import cli
from enginehealth.errors import InputError
from enginehealth.jobs.assess import assess_records
from enginehealth.jobs.fleet import assess_fleet, parse_manifest, read_manifest
from enginehealth.jobs.sweep import SweepSpec, sweep
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate
from tests.test_assess_cli import SETTINGS, as_record

distributed = pytest.importorskip("distributed")

SHORT = SimulationSettings(cycles=1, warmup_cycles=1)
SPEC = dict(rpm=(1000.0, 1600.0), piston_damping_factor=(0.3, 0.6, 1.0))


@pytest.fixture(scope="module")
def client():
    """A LocalCluster of 2 single-threaded worker processes."""
    import logging

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0",
                                  silence_logs=logging.CRITICAL) as cluster, \
            distributed.Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    d = tmp_path_factory.mktemp("records")
    out = {}
    for n in ("medium-rpm", "piston-fault"):  # with the logger's rpm column
        path = as_record(simulate(PRESETS[n], settings=SETTINGS), d / f"{n}.csv")
        frame = pd.read_csv(path)
        frame.insert(1, "rpm", PRESETS[n].rpm)
        frame.to_csv(path, index=False, float_format="%.10g", lineterminator="\n")
        out[n] = path
    return out


def _bytes(path: Path) -> bytes:
    return path.read_bytes()


# ---------------------------------------------------------------------------------------
# same bytes as the local run
# ---------------------------------------------------------------------------------------

def test_sweep_on_a_cluster_writes_the_bytes_of_the_local_run(tmp_path, client):
    spec = SweepSpec(**SPEC)
    n_local = sweep(spec, tmp_path / "local.csv", settings=SHORT)
    n_dask = sweep(spec, tmp_path / "dask.csv", settings=SHORT, scheduler=client)
    assert n_local == n_dask == 6
    assert _bytes(tmp_path / "dask.csv") == _bytes(tmp_path / "local.csv")


def test_sweep_cli_scheduler_local_writes_the_bytes_of_the_default(tmp_path):
    args = ["sweep", "--rpm", "1000,1600", "--piston-damping", "0.5,1", "--cycles", "1",
            "--warmup", "1", "-q"]
    runner = CliRunner()
    a = runner.invoke(cli, [*args, "--out", str(tmp_path / "default.csv")])
    b = runner.invoke(cli, [*args, "--out", str(tmp_path / "local.csv"), "--scheduler",
                            "local"])
    assert a.exit_code == 0, a.output
    assert b.exit_code == 0, b.output
    assert _bytes(tmp_path / "local.csv") == _bytes(tmp_path / "default.csv")


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != ".enginehealth-manifest.json"}


def test_assess_cli_scheduler_local_writes_the_report_of_the_default(tmp_path, records):
    runner = CliRunner()
    paths = [str(p) for p in records.values()]
    a = runner.invoke(cli, ["assess", *paths, "--out", str(tmp_path / "a"), "-q"])
    b = runner.invoke(cli, ["assess", *paths, "--out", str(tmp_path / "b"), "-q",
                            "--scheduler", "local"])
    assert a.exit_code == 0, a.output
    assert b.exit_code == 0, b.output
    ta, tb = _tree(tmp_path / "a"), _tree(tmp_path / "b")
    assert "summary.csv" in ta and len(ta) > 5
    assert ta == tb


# ---------------------------------------------------------------------------------------
# a worker lost mid-run
# ---------------------------------------------------------------------------------------

def test_a_worker_killed_mid_sweep_leaves_the_output_complete_and_identical(tmp_path,
                                                                            client):
    spec = SweepSpec(rpm=(1000.0, 1600.0), piston_damping_factor=(0.3, 0.4, 0.5, 0.6,
                                                                    0.7, 0.8, 0.9, 1.0))
    sweep(spec, tmp_path / "local.csv", settings=SHORT)
    pids = client.run(os.getpid)
    killed: list[int] = []

    def kill_a_busy_worker(done: int) -> None:
        if killed:
            return
        busy = [w for w, keys in client.processing().items() if keys and w in pids]
        if busy:
            killed.append(pids[busy[0]])
            os.kill(pids[busy[0]], signal.SIGKILL)

    n = sweep(spec, tmp_path / "dask.csv", settings=SHORT, scheduler=client,
              progress=kill_a_busy_worker)
    assert killed, "no worker was busy when the first result came back"
    assert n == spec.size() == 16
    assert _bytes(tmp_path / "dask.csv") == _bytes(tmp_path / "local.csv")
    rows = pd.read_csv(tmp_path / "dask.csv")["run"]
    assert rows.is_unique and len(rows) == 16  # nothing written twice, nothing lost
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it for the next tests


# ---------------------------------------------------------------------------------------
# records where they are: fsspec URLs
# ---------------------------------------------------------------------------------------

def test_a_memory_url_is_read_like_the_file(records):
    fsspec = pytest.importorskip("fsspec")
    path = records["piston-fault"]
    fs = fsspec.filesystem("memory")
    fs.pipe("/fleet/ship1/piston-fault.csv", path.read_bytes())
    url = "memory://fleet/ship1/piston-fault.csv"
    try:
        by_url = assess_records([url])
        by_path = assess_records([path])
    finally:
        fs.rm("/fleet", recursive=True)
    pd.testing.assert_frame_equal(by_url.assessment.summary, by_path.assessment.summary)
    assert url in by_url.records["piston-fault"]
    assert str(path) not in by_url.records["piston-fault"]


def test_a_missing_url_is_an_input_error_naming_it():
    pytest.importorskip("fsspec")
    with pytest.raises(InputError, match="memory://nowhere/a.csv"):
        assess_records(["memory://nowhere/a.csv"])


# ---------------------------------------------------------------------------------------
# the fleet
# ---------------------------------------------------------------------------------------

def _manifest(tmp_path: Path, records: dict[str, Path]) -> Path:
    """Records inside the manifest's folder (issue 26 item 9: nothing outside it)."""
    records = {n: Path(shutil.copy(p, tmp_path / p.name)) for n, p in records.items()}
    bad = tmp_path / "garbled.csv"
    bad.write_text("time_s,piston_accel_m_s2\n0.0,1.0\nnot,a number\n")
    rows = ["engine_id,record,date,running_hours",
            f"aux-1,{records['medium-rpm']},2026-12-14,4100",
            f"aux-2,{bad.name},2026-12-14,880",         # relative to the manifest
            f"aux-3,{records['piston-fault']},2026-12-13,12000.5",
            f"aux-3,{records['piston-fault']},2026-12-14,12010"]
    path = tmp_path / "fleet.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def test_fleet_with_a_bad_record_in_the_middle(tmp_path, records, client):
    manifest = _manifest(tmp_path, records)
    result = assess_fleet(manifest, tmp_path / "out", scheduler=client)
    out = tmp_path / "out"
    table = pd.read_csv(out / "fleet.csv", keep_default_na=False)
    assert list(table["engine_id"]) == ["aux-3", "aux-1", "aux-2"]  # ranked by risk
    assert list(table["status"]) == ["ok", "ok", "error"]
    # the piston fault (the model's fault preset) is a higher risk than the healthy engine
    assert table.loc[0, "worst_component"] == "piston"
    assert float(table.loc[0, "risk_score"]) > float(table.loc[1, "risk_score"])
    assert "garbled.csv" in table.loc[2, "error"] and "garbled.csv" in result.errors["aux-2"]
    assert (out / "aux-1" / "summary.csv").is_file() and (out / "aux-3" / "fmea.md").is_file()
    assert not (out / "aux-2").exists()
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary["engine_id"]) == {"aux-1", "aux-3"}
    # one summary over all engines: each engine's rows as its own report has them
    own = pd.read_csv(out / "aux-3" / "summary.csv")
    pd.testing.assert_frame_equal(
        summary[summary["engine_id"] == "aux-3"].drop(columns="engine_id")
        .reset_index(drop=True), own)
    assert len(own) == 2 * 5  # two records of five components
    assert (out / "fleet.md").read_text().startswith("# Fleet assessment")
    # the same fleet in local processes: the same bytes
    assess_fleet(manifest, tmp_path / "local")
    assert _tree(tmp_path / "local") == _tree(out)


def test_fleet_cli(tmp_path, records):
    manifest = _manifest(tmp_path, records)
    res = CliRunner().invoke(cli, ["assess", "--manifest", str(manifest), "--out",
                                   str(tmp_path / "fleet")])
    assert res.exit_code == 0, res.output
    assert "aux-2: error" in res.output and "garbled.csv" in res.output
    res = CliRunner().invoke(cli, ["assess", "--manifest", str(manifest),
                                   str(records["medium-rpm"])])
    assert res.exit_code == 2 and "do not give RECORD" in res.output


# ---------------------------------------------------------------------------------------
# usage errors
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("command", [["sweep", "--rpm", "1600"], ["assess", "x.csv"]])
def test_without_dask_scheduler_says_how_to_install_it(command, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails
    res = CliRunner().invoke(cli, [*command, "--scheduler", "local"])
    assert res.exit_code == 2
    assert "pip install 'enginehealth[dask]'" in res.output
    assert "Traceback" not in res.output


def test_a_scheduler_that_is_no_address_is_a_usage_error():
    res = CliRunner().invoke(cli, ["sweep", "--rpm", "1600", "--scheduler", "not an address"])
    assert res.exit_code == 2 and "tcp://host:8786" in res.output


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr("enginehealth.distributed.CONNECT_TIMEOUT_S", 1.0)
    res = CliRunner().invoke(cli, ["sweep", "--rpm", "1600", "--cycles", "1", "--out",
                                   str(tmp_path / "s.csv"), "--scheduler",
                                   "tcp://127.0.0.1:9"])
    assert res.exit_code == 1, res.output
    assert "cannot reach the Dask scheduler" in res.output
    assert not (tmp_path / "s.csv").exists()


@pytest.fixture
def silent_peer():
    """A loopback server that accepts connections and never says a word."""
    server = socket.create_server(("127.0.0.1", 0))
    held: list[socket.socket] = []
    stop = threading.Event()

    def serve() -> None:
        server.settimeout(0.1)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])
            except TimeoutError:
                continue
            except OSError:
                return

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    stop.set()
    thread.join(5)
    for conn in held:
        conn.close()
    server.close()


def test_a_scheduler_that_accepts_and_never_answers_is_the_same_clear_error(
        tmp_path, monkeypatch, silent_peer):
    """Issue 26 item 5: the handshake was unbounded (103 s, until the peer closed, then
    ConnectionResetError); it now takes CONNECT_TIMEOUT_S, like a refused port."""
    monkeypatch.setattr("enginehealth.distributed.CONNECT_TIMEOUT_S", 1.0)
    start = time.monotonic()
    done: list[object] = []

    def run() -> None:
        done.append(CliRunner().invoke(cli, ["sweep", "--rpm", "1600", "--cycles", "1",
                                             "--out", str(tmp_path / "s.csv"),
                                             "--scheduler", silent_peer]))

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(30)
    assert done, "--scheduler at a silent peer still hangs after 30 s"
    res = done[0]
    assert time.monotonic() - start < 10
    assert res.exit_code == 1, res.output
    assert f"--scheduler {silent_peer}: cannot reach the Dask scheduler" in res.output
    assert "no handshake came in 1 s" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "s.csv").exists()


# ---------------------------------------------------------------------------------------
# the manifest reader
# ---------------------------------------------------------------------------------------

HEADER = "engine_id,record,date,running_hours\n"


@pytest.mark.parametrize("row, message", [
    ("aux 1,a.csv,2026-12-14,10", "line 2: engine_id 'aux 1'"),
    (",a.csv,2026-12-14,10", "line 2: engine_id ''"),
    ("summary.csv,a.csv,2026-12-14,10", "fleet report file"),
    ("aux-1,,2026-12-14,10", "line 2: column record is empty"),
    ("aux-1,a.csv,14.12.2026,10", "line 2: column date: '14.12.2026'"),
    ("aux-1,a.csv,2026-12-14,nan", "line 2: column running_hours: 'nan'"),
    ("aux-1,a.csv,2026-12-14,-1", "running_hours: '-1'"),
    ("aux-1,a.csv", "line 2: 2 fields, the header has 4"),
])
def test_a_bad_manifest_row_names_file_line_and_column(row, message):
    with pytest.raises(InputError, match=f"fleet.csv: {message}" if "line" in message
                       else message):
        parse_manifest(HEADER + row + "\n", "fleet.csv")


def test_a_manifest_without_a_column_or_rows_is_refused(tmp_path):
    with pytest.raises(InputError, match="no column running_hours"):
        parse_manifest("engine_id,record,date\n", "m.csv")
    with pytest.raises(InputError, match="lists no record"):
        parse_manifest(HEADER, "m.csv")
    (tmp_path / "m.csv").write_bytes(b"\xff\xfe" + HEADER.encode())
    with pytest.raises(InputError, match="not UTF-8"):
        read_manifest(tmp_path / "m.csv")


def test_manifest_paths_are_relative_to_the_manifest_and_urls_kept(tmp_path):
    (tmp_path / "m.csv").write_text(HEADER + "a,r/x.csv,2026-01-02,1.5\n"
                                    "b,s3://bucket/y.csv,2026-01-03,0\n")
    a, b = read_manifest(tmp_path / "m.csv")
    assert a.record == tmp_path / "r" / "x.csv" and a.running_hours == 1.5
    assert a.date.isoformat() == "2026-01-02" and a.line == 2
    assert b.record == "s3://bucket/y.csv"


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_the_manifest_parser_never_crashes(text):
    try:
        entries = parse_manifest(text, "m.csv")
    except InputError as exc:
        assert str(exc).startswith("m.csv")
    else:
        assert entries and all(0 <= e.running_hours <= 1e6 for e in entries)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_-]{0,10}", fullmatch=True),
                          st.dates(), st.floats(0, 1e6)), min_size=1, max_size=5,
                unique_by=lambda r: r[0].casefold()))  # one row an engine: always valid
def test_the_manifest_round_trip(rows):
    text = HEADER + "".join(f"{e},rec.csv,{d.isoformat()},{h!r}\n" for e, d, h in rows)
    entries = parse_manifest(text, "m.csv")
    assert [(e.engine_id, e.date, e.running_hours) for e in entries] == rows

