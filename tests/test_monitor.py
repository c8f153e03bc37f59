"""Live monitoring (issue 17): ``enginehealth monitor`` on a stream of the model's signals.

Streams are the model's own accelerations with 2 % white sensor noise and a TDC pulse, as
a logger would send them. Independent expectations: a fault spliced in at a known cycle
boundary is where the piston fault starts (by construction), and the piston preset is the
piston's fault (x1.98 its healthy level); the healthy part is the model's healthy
engine, so nothing about it may raise an event; a channel that reads exactly zero is a
dead sensor (``sensor_check.check_dead``); the hysteresis rules are stated in
``enginehealth.jobs.monitor`` and checked on values placed around a limit.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enginehealth import COMPONENTS
from enginehealth.jobs.monitor import (
    Debounced,
    MonitorSettings,
    line_schema,
    monitor,
    past_limit,
)
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = SimulationSettings(cycles=12)
RPM = 1600.0
CYCLE_S = 120.0 / RPM
WINDOW = 12


@pytest.fixture(scope="module")
def runtime():
    return Runtime()


@pytest.fixture(scope="module")
def sims(runtime):
    return {n: simulate(PRESETS[n], settings=SETTINGS, runtime=runtime)
            for n in ("medium-rpm", "piston-fault")}


def stream_columns(parts, seed: int = 1, change=None) -> tuple[list[str], np.ndarray]:
    """Concatenate whole simulated records (each starts at firing TDC, so the joins are
    cycle boundaries) as a logger's columns: time, accelerations + 2 % noise, tdc_pulse."""
    rng = np.random.default_rng(seed)
    names, cols = ["time_s"], []
    fs = parts[0].fs_hz
    n = sum(p.t_s.size for p in parts)
    cols.append(np.arange(n) / fs)
    for c in COMPONENTS:
        x = np.concatenate([p.acceleration_m_s2[c] for p in parts])
        x = x + 0.02 * np.sqrt(np.mean(parts[0].acceleration_m_s2[c] ** 2)) \
            * rng.standard_normal(n)
        if change is not None:
            x = change(c, x, cols[0])
        names.append(f"{c}_accel_m_s2")
        cols.append(x)
    angle = np.concatenate([p.crank_deg for p in parts])
    names.append("tdc_pulse")
    cols.append((angle < 5.0).astype(float))
    return names, np.column_stack(cols)


def csv_bytes(names, data) -> bytes:
    lines = [",".join(names)]
    lines += [",".join(f"{v:.9g}" for v in row) for row in data]
    return ("\n".join(lines) + "\n").encode()


def validate(lines):
    schema = line_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    v = jsonschema.Draft202012Validator(schema)
    for line in lines:
        v.validate(line)


STATE_KINDS = ("zone", "risk_level", "anomaly", "sensor")


def run_cli(args, data: bytes, timeout: float = 240.0):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "enginehealth", "monitor", *args],
                          input=data, capture_output=True, timeout=timeout, env=env)


def test_fault_spliced_in_the_middle_is_an_event_within_two_windows(sims, tmp_path):
    healthy, fault = sims["medium-rpm"], sims["piston-fault"]
    parts = [healthy] * 3 + [fault] * 2           # 36 healthy cycles, then 24 faulty
    names, data = stream_columns(parts)
    onset_s = 3 * healthy.t_s.size / healthy.fs_hz
    # through a pipe, as fast as the monitor reads (faster than real time: 4.5 s of stream)
    t0 = time.monotonic()
    res = run_cli(["-", "--out", str(tmp_path / "watch")], csv_bytes(names, data))
    wall = time.monotonic() - t0
    assert res.returncode == 0, res.stderr.decode()
    lines = [json.loads(t) for t in res.stdout.decode().splitlines()]
    validate(lines)
    updates = [x for x in lines if x["type"] == "update"]
    events = [x for x in lines if x["type"] == "event" and x["kind"] in STATE_KINDS]
    assert len(updates) >= 6
    assert all(set(u["components"]) == set(COMPONENTS) for u in updates)
    # no event on the healthy part; the first event is the piston's anomaly
    assert events, "the fault gave no event"
    assert all(e["time_s"] > onset_s for e in events)
    first = events[0]
    assert (first["kind"], first["component"], first["to"]) == ("anomaly", "piston", True)
    window_s = WINDOW * CYCLE_S
    assert first["time_s"] - onset_s <= 2 * window_s
    assert not [e for e in events if e["component"] != "piston"]
    # the healthy updates read the healthy model: zone Good, no anomaly
    for u in updates:
        if u["window"]["end_s"] < onset_s:
            assert all(not v["anomaly"] and v["zone"] == "Good"
                       for v in u["components"].values())
    # the event log and the rolling record hold the same lines, and end with the stop
    logged = [json.loads(t) for t in (tmp_path / "watch" / "events.jsonl").read_text()
              .splitlines()]
    assert [x for x in logged if x["kind"] in STATE_KINDS] == events
    assert logged[-1]["kind"] == "stop" and "stream ended" in logged[-1]["reason"]
    (segment,) = (tmp_path / "watch").glob("updates-*.jsonl")
    assert len(segment.read_text().splitlines()) == len(lines)
    assert wall < 120


def test_a_sensor_that_dies_is_a_sensor_event_not_a_part_verdict(sims, runtime, tmp_path):
    healthy = sims["medium-rpm"]
    die_s = 2.0 * healthy.t_s.size / healthy.fs_hz

    def dies(c, x, t):
        return np.where(t >= die_s, 0.0, x) if c == "camshaft" else x

    names, data = stream_columns([healthy] * 4, change=dies)
    path = tmp_path / "live.csv"
    path.write_bytes(csv_bytes(names, data))
    lines: list[dict] = []
    monitor(str(path), rpm=RPM, runtime=runtime, idle_timeout_s=0.3, emit=lines.append)
    validate(lines)
    events = [x for x in lines if x["type"] == "event" and x["kind"] in STATE_KINDS]
    assert events
    sensor = [e for e in events if e["kind"] == "sensor"]
    assert sensor and sensor[0]["component"] == "camshaft" and sensor[0]["to"] == "fault"
    assert "dead" in sensor[0]["reason"]
    assert sensor[0]["time_s"] - die_s <= 2 * (WINDOW + 2) * CYCLE_S
    # no component verdict from a dead sensor, and no event before it died
    assert all(e["time_s"] > die_s for e in events)
    assert not [e for e in events if e["kind"] == "anomaly" and e["to"] is True]
    last = [u for u in lines if u["type"] == "update"][-1]["components"]["camshaft"]
    assert last["zone"] == "not judged" and last["failure_mode"] == "sensor fault"


def test_gaps_and_malformed_lines_are_counted_and_the_monitor_keeps_going(sims, runtime,
                                                                          tmp_path):
    healthy = sims["medium-rpm"]
    names, data = stream_columns([healthy] * 4)
    fs = healthy.fs_hz
    n = data.shape[0]
    short = np.arange(int(1.0 * fs), int(1.0 * fs) + 100)       # 3 ms dropped: filled
    long_ = np.arange(int(1.6 * fs), int(1.6 * fs) + int(0.2 * fs))  # 0.2 s: a gap
    keep = np.setdiff1d(np.arange(n), np.concatenate([short, long_]))
    text = csv_bytes(names, data[keep]).decode().splitlines()
    bad_lines = {10: "1,2,3", 500: "0.1,abc,1,1,1,1,1", 2000: ""}
    for k in sorted(bad_lines):           # line k of the stream (1 = header)
        text.insert(k - 1, bad_lines[k])
    path = tmp_path / "live.csv"
    path.write_text("\n".join(text) + "\n")
    lines: list[dict] = []
    summary = monitor(str(path), runtime=runtime, idle_timeout_s=0.3, emit=lines.append)
    validate(lines)
    malformed = [x for x in lines if x["type"] == "event" and x["kind"] == "malformed"]
    assert [m["to"] for m in malformed] == sorted(bad_lines)
    assert summary.malformed_lines == 3
    gaps = [x for x in lines if x["type"] == "event" and x["kind"] == "gap"]
    assert len(gaps) == 1 and gaps[0]["to"] == long_.size
    assert summary.dropped_samples == short.size + long_.size
    assert abs(gaps[0]["time_s"] - (long_[-1] + 1) / fs) < 1e-9
    ups = [u for u in lines if u["type"] == "update"]
    assert any(u["window"]["start_s"] >= gaps[0]["time_s"] for u in ups)
    assert not [x for x in lines if x["type"] == "event" and x["kind"] in STATE_KINDS]
    assert ups[-1]["malformed_lines"] == 3


def _serve(data: bytes) -> tuple[socket.socket, threading.Thread]:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)

    def send() -> None:
        conn, _ = srv.accept()
        with conn:
            for k in range(0, len(data), 65536):
                conn.sendall(data[k:k + 65536])
        srv.close()

    th = threading.Thread(target=send, daemon=True)
    th.start()
    return srv, th


def test_raw_float32_frames_over_tcp_by_channel_map(sims, runtime, tmp_path):
    healthy = sims["medium-rpm"]
    names, data = stream_columns([healthy] * 2)
    scale = 200.0  # full scale [m/s^2]: the logger sends value / full_scale
    cmap = tmp_path / "logger.toml"
    body = []
    for k, name in enumerate(names[1:], 1):
        fsc = scale if name != "tdc_pulse" else 1.0
        body.append(f'[channels.{k}]\ncolumn = "{name}"\nfull_scale = {fsc}\n')
    cmap.write_text("\n".join(body))
    frames = data[:, 1:].copy()
    frames[:, :-1] /= scale
    srv, th = _serve(frames.astype("<f4").tobytes())
    lines: list[dict] = []
    port = srv.getsockname()[1]
    monitor(f"tcp://127.0.0.1:{port}", fs_hz=healthy.fs_hz, channel_map=str(cmap),
            runtime=runtime, emit=lines.append)
    th.join(5)
    validate(lines)
    ups = [u for u in lines if u["type"] == "update"]
    assert ups and all(not v["anomaly"] for u in ups for v in u["components"].values())
    # the level of the CSV path of the same samples: windows lie on the stream's sample
    # grid whatever the reads, so only float32 rounding (1e-7 relative) differs
    path = tmp_path / "same.csv"
    path.write_bytes(csv_bytes(names, data))
    csv_lines: list[dict] = []
    monitor(str(path), runtime=runtime, idle_timeout_s=0.3, emit=csv_lines.append)
    csv_up = [u for u in csv_lines if u["type"] == "update"]
    a = ups[0]["components"]["piston"]["vrms_mm_s"]
    b = csv_up[0]["components"]["piston"]["vrms_mm_s"]
    assert abs(a / b - 1) < 1e-5
    assert len(ups) == len(csv_up)
    # the golden report's piston at medium-rpm (a window of 12 cycles, not the report's)
    golden = pd.read_csv(Path(__file__).parent / "golden" / "summary.csv")
    ref = float(golden.query("scenario == 'medium-rpm' and component == 'piston'")
                ["vrms_mm_s"].iloc[0])
    assert abs(a / ref - 1) < 0.02


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_ends_cleanly_with_the_event_log_complete(sims, tmp_path, sig, code):
    names, data = stream_columns([sims["medium-rpm"]] * 2)
    path = tmp_path / "live.csv"
    path.write_bytes(csv_bytes(names, data))    # followed: the stream never ends by itself
    out = tmp_path / "watch"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "enginehealth", "monitor", str(path),
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env)
    try:
        first = json.loads(proc.stdout.readline())
        while first["type"] != "update":
            first = json.loads(proc.stdout.readline())
        proc.send_signal(sig)
        rest, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == code, err.decode()
    assert b"Traceback" not in err and b"the event log is complete" in err
    logged = [json.loads(t) for t in (out / "events.jsonl").read_text().splitlines()]
    validate(logged)
    assert logged[0]["kind"] == "start" and logged[-1]["kind"] == "stop"
    assert f"signal {int(sig)}" in logged[-1]["reason"]
    printed = [json.loads(t) for t in rest.decode().splitlines()]
    assert printed[-1] == logged[-1]


# --------------------------------------------------------------------------------------
# hysteresis
# --------------------------------------------------------------------------------------

CUTS = (2.3, 4.5, 7.1)  # ISO 10816-3 group 2 flexible [mm/s]


def _zone(v: float) -> int:
    return int(np.searchsorted(CUTS, v, side="right"))


def _run(values, margin=0.05, confirm=2):
    deb, changes = Debounced(), []
    for k, v in enumerate(values):
        old = deb.state
        new = _zone(v)
        clear = old is not None and past_limit(v, old, new, CUTS, margin)
        if deb.update(new, clear, confirm):
            changes.append((k, old, new))
    return changes


def test_a_value_on_a_limit_does_not_flap():
    # alternating just above and below 2.3 mm/s (within 5 %): no change at all
    assert _run([2.28, 2.32, 2.29, 2.31, 2.27, 2.33, 2.29]) == []
    # without hysteresis the same values would change state six times
    assert _run([2.28, 2.32, 2.29, 2.31, 2.27, 2.33, 2.29], margin=0.0, confirm=1) != []


def test_a_change_is_taken_past_the_margin_at_once_or_after_two_windows():
    assert _run([2.0, 2.45]) == [(1, 0, 1)]          # 2.45 >= 2.3 x 1.05: at once
    assert _run([2.0, 2.35, 2.36]) == [(2, 0, 1)]     # over, not by 5 %: the second window
    assert _run([2.0, 2.35, 2.2, 2.36]) == []         # interrupted: not confirmed
    assert _run([3.0, 2.2, 2.0]) == [(2, 1, 0)]       # down: 2.2 > 2.3 x 0.95, then held
    assert _run([3.0, 2.1]) == [(1, 1, 0)]            # 2.1 <= 2.185: at once
    assert _run([1.0, 8.0]) == [(1, 0, 3)]            # across several limits


def test_settings_are_checked():
    from enginehealth.errors import ConfigError

    with pytest.raises(ConfigError, match="--window 5"):
        MonitorSettings(window_cycles=5)
    with pytest.raises(ConfigError, match="--hop 13"):
        MonitorSettings(window_cycles=12, hop_cycles=13)


def test_a_monitor_behind_the_stream_judges_every_hop_from_the_right_samples(runtime):
    """One large read (a monitor that fell behind) is judged window after window: each
    window's RMS is that of its own samples — a 137 Hz sine of amplitude 1 mm/s, then 2
    from 2.5 s on: RMS A / sqrt 2 (0.707, then 1.414 mm/s) wherever a window lies wholly
    on one side."""
    from enginehealth.jobs.monitor import StreamMonitor
    from enginehealth.jobs.project import Project
    from enginehealth.measurement.records import parse_column
    from enginehealth.measurement.stream import Block, Layout

    fs = 32_000.0
    layout = Layout((parse_column("piston_velocity_mm_s", "t"),), (None,), fs, False)
    got: list[dict] = []
    mon = StreamMonitor(layout, fs, Project.load(), rpm=RPM, runtime=runtime, emit=got.append)
    n = int(5 * fs)
    t = np.arange(n) / fs
    x = np.sin(2 * np.pi * 137.0 * t) * np.where(t < 2.5, 1.0, 2.0)
    k = int(1.2 * fs)
    mon.feed(Block(x[:k, None], np.arange(k), (), 0.0))
    mon.feed(Block(x[k:, None], np.arange(k, n), (), 0.0))
    ups = [u for u in got if u["type"] == "update"]
    starts = [u["window"]["start_s"] for u in ups]
    hop = 6 * CYCLE_S
    assert np.allclose(np.diff(starts[:-1]), hop, atol=1e-4)
    for u in ups:
        w, v = u["window"], u["components"]["piston"]["vrms_mm_s"]
        if w["end_s"] <= 2.5:
            assert abs(v - 1 / np.sqrt(2)) < 2e-3
        elif w["start_s"] >= 2.5:
            assert abs(v - 2 / np.sqrt(2)) < 4e-3
    validate(got)


def _row(v: float, anomaly: bool = False, sensor: str = "ok", base: float = 1.15) -> dict:
    from enginehealth.inference.risk.zones import zone_of

    return {"vrms_mm_s": v, "zone": zone_of(v), "impact": 1.0, "risk_score": 1.0,
            "risk_level": 1, "anomaly": anomaly, "anomaly_kind": "amplitude" if anomaly
            else "none", "deviation_ratio": v / base, "sensor_check": sensor,
            "failure_mode": "Piston slap" if anomaly else "none"}


def test_the_monitor_reports_each_state_change_once_with_its_rule(runtime):
    from enginehealth.jobs.monitor import StreamMonitor
    from enginehealth.jobs.project import Project
    from enginehealth.measurement.records import parse_column
    from enginehealth.measurement.stream import Layout

    layout = Layout((parse_column("piston_velocity_mm_s", "t"),), (None,), 32000.0, False)
    got: list[dict] = []
    mon = StreamMonitor(layout, 32000.0, Project.load(), rpm=RPM, runtime=runtime,
                        emit=got.append)
    for k, v in enumerate([1.1, 2.28, 2.32, 2.29, 2.31, 2.27, 2.33, 2.29]):  # on 2.3 mm/s
        mon.observe("piston", _row(v), float(k))
    assert got == []
    mon.observe("piston", _row(2.5), 8.0)            # past 2.3 x 1.05: at once
    (zone,) = got
    assert (zone["kind"], zone["from"], zone["to"]) == ("zone", "Good", "Satisfactory")
    assert "at once" in zone["reason"] and "2.5 mm/s" in zone["reason"]
    # an anomaly at x1.25 of the baseline (not past 1.25 x 1.05): one window is not enough
    mon.observe("piston", _row(2.5, anomaly=True, base=2.0), 9.0)
    assert len(got) == 1
    state = mon.observe("piston", _row(2.5, anomaly=True, base=2.0), 10.0)
    assert got[-1]["kind"] == "anomaly" and "held for 2 windows" in got[-1]["reason"]
    assert state == {"zone": "Satisfactory", "risk_level": 1, "anomaly": True, "sensor": "ok"}
    mon.observe("piston", _row(2.5, base=2.5), 10.5)   # its end: always two windows
    assert got[-1]["kind"] == "anomaly"
    mon.observe("piston", _row(2.5, base=2.5), 10.6)
    assert got[-1]["to"] is False and "held for 2 windows" in got[-1]["reason"]
    mon.observe("piston", _row(2.5, anomaly=True, base=1.15), 10.7)  # x2.17: at once
    assert got[-1]["to"] is True and "at once" in got[-1]["reason"]
    mon.observe("piston", _row(0.0, sensor="piston: dead (all samples zero)"), 11.0)
    mon.observe("piston", _row(0.0, sensor="piston: dead (all samples zero)"), 12.0)
    assert got[-1]["kind"] == "sensor" and "dead" in got[-1]["reason"]
    validate(got)


def test_the_rolling_record_keeps_the_last_hours_and_the_whole_event_log(tmp_path):
    from enginehealth.jobs.monitor import RollingLog

    now = [1_800_000_000.0]
    log = RollingLog(tmp_path, MonitorSettings(segment_minutes=10, keep_hours=0.5),
                     clock=lambda: now[0])
    for k in range(60):                      # 60 updates, one a minute: 6 segments made
        log.add({"type": "update"}, json.dumps({"type": "update", "k": k}))
        if k % 20 == 0:
            log.add({"type": "event"}, json.dumps({"type": "event", "k": k}))
        now[0] += 60.0
    log.flush()
    segments = sorted(tmp_path.glob("updates-*.jsonl"))
    assert len(segments) == 3                # 30 minutes of 10-minute segments
    kept = [json.loads(t)["k"] for p in segments for t in p.read_text().splitlines()
            if json.loads(t)["type"] == "update"]
    assert kept == list(range(30, 60))
    events = [json.loads(t)["k"] for t in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert events == [0, 20, 40]
    assert not list(tmp_path.glob(".*tmp"))  # nothing half-written left behind


@pytest.mark.parametrize("target", ["file", "dangling", "fifo"])
def test_the_rolling_record_replaces_planted_links_never_follows_them(tmp_path, target):
    """Issue 26 item 6: a symbolic link planted as events.jsonl (or as the next segment,
    whose name is the UTC start) made the monitor write its log into the file it points
    to, outside --out, and keep the link; the tool names these files itself, so the
    links are replaced and what they point to is never opened."""
    from enginehealth.jobs.monitor import RollingLog

    out, outside = tmp_path / "out", tmp_path / "outside"
    out.mkdir()
    outside.mkdir()
    victim = outside / "victim"
    if target == "file":
        victim.write_text("precious\n")
        victim.chmod(0o600)
    elif target == "fifo":
        os.mkfifo(victim)
    now = [1_800_000_000.0]
    segment = out / f"updates-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime(now[0]))}.jsonl"
    for name in (out / "events.jsonl", segment):
        name.symlink_to(victim)
    log = RollingLog(out, MonitorSettings(), clock=lambda: now[0])
    log.add({"type": "event"}, json.dumps({"type": "event", "k": 1}))
    log.flush()
    for name in (out / "events.jsonl", segment):
        assert not name.is_symlink() and name.is_file()
        assert json.loads(name.read_text())["k"] == 1
    if target == "file":
        assert victim.read_text() == "precious\n" and not victim.is_symlink()
    assert sorted(p.name for p in outside.iterdir()) == ([] if target == "dangling"
                                                          else ["victim"])


def test_live_table_shows_the_debounced_states():
    from enginehealth.jobs.monitor import live_table

    row = {**_row(2.5, anomaly=True), "state": {"zone": "Satisfactory", "risk_level": 1,
                                                 "anomaly": True, "sensor": "ok"}}
    up = {"time_s": 3.0, "seq": 7, "latency_s": 0.2, "malformed_lines": 0,
          "dropped_samples": 0, "window": {"rpm": 1600.0, "speed_source": "tdc_pulse"},
          "components": {"piston": row}}
    ev = {"time_s": 3.0, "kind": "anomaly", "reason": "piston: amplitude anomaly"}
    text = live_table(up, [ev])
    assert "piston" in text and "ANOMALY" in text and "Satisfactory" in text
    assert "amplitude anomaly" in text


def test_an_earlier_record_as_baseline(sims, runtime, tmp_path):
    healthy = sims["medium-rpm"]
    names, data = stream_columns([healthy] * 2, seed=5)
    base = tmp_path / "commissioning.csv"
    base.write_bytes(csv_bytes(names, data))
    names, data = stream_columns([healthy] * 2, seed=6)
    live = tmp_path / "live.csv"
    live.write_bytes(csv_bytes(names, data))
    lines: list[dict] = []
    monitor(str(live), baseline=str(base), runtime=runtime, idle_timeout_s=0.3,
            emit=lines.append)
    validate(lines)
    (b,) = [x for x in lines if x["type"] == "event" and x["kind"] == "baseline"]
    assert "commissioning.csv" in b["reason"]
    ups = [x for x in lines if x["type"] == "update"]
    assert ups and not [x for x in lines if x["type"] == "event" and x["kind"] in STATE_KINDS]
    for u in ups:   # the same engine: every level within 5 % of its baseline
        assert all(abs(v["deviation_ratio"] - 1) < 0.05 for v in u["components"].values())


def test_a_dead_pulse_is_reported_per_window_and_the_monitor_keeps_going(sims, runtime,
                                                                        tmp_path):
    names, data = stream_columns([sims["medium-rpm"]] * 2)
    data[:, -1] = 0.0                       # the TDC pulse sensor gives nothing
    path = tmp_path / "live.csv"
    path.write_bytes(csv_bytes(names, data))
    lines: list[dict] = []
    summary = monitor(str(path), rpm=RPM, runtime=runtime, idle_timeout_s=0.3,
                      emit=lines.append)
    validate(lines)
    windows = [x for x in lines if x["type"] == "event" and x["kind"] == "window"]
    assert windows and all("tdc_pulse is constant" in w["reason"] for w in windows)
    assert summary.stopped.startswith("stalled: no data for")   # the idle timeout ends it


def test_the_engines_own_fingerprint_as_baseline(sims, runtime, tmp_path):
    from enginehealth.jobs.assess import assess_records, save_baseline

    healthy = sims["medium-rpm"]
    names, data = stream_columns([healthy] * 2, seed=5)
    rec = tmp_path / "commissioning.csv"
    rec.write_bytes(csv_bytes(names, data))
    fp = save_baseline(assess_records([rec], settings=SETTINGS, runtime=runtime),
                       tmp_path / "engine1.json")
    names, data = stream_columns([healthy] * 2, seed=6)
    live = tmp_path / "live.csv"
    live.write_bytes(csv_bytes(names, data))
    lines: list[dict] = []
    monitor(str(live), baseline=str(fp), runtime=runtime, idle_timeout_s=0.3,
            emit=lines.append)
    validate(lines)
    (b,) = [x for x in lines if x["type"] == "event" and x["kind"] == "baseline"]
    assert "fingerprint" in b["reason"] and "engine1.json" in b["reason"]
    assert [x for x in lines if x["type"] == "update"]
    assert not [x for x in lines if x["type"] == "event" and x["kind"] in STATE_KINDS]


@pytest.mark.parametrize("args, data, code, text", [
    (["-"], b"time_s,piston_acel_g\n0,1\n", 1, "piston_accel_g"),
    (["-"], b"", 1, "ended before any sample"),
    (["-", "--channel-map", "missing.toml", "--fs", "1000"], b"", 1, "missing.toml"),
    (["-", "--window", "5"], b"", 2, "--window"),
    (["tcp://localhost:0"], b"", 1, "tcp://"),
])
def test_bad_streams_and_options_are_one_clear_line(args, data, code, text):
    res = run_cli(args, data, timeout=120)
    err = res.stderr.decode()
    assert res.returncode == code, err
    assert text in err and "Traceback" not in err


def test_updates_do_not_depend_on_how_the_stream_arrives(sims, runtime):
    """The same samples in reads of 1,000 or of 20,000 samples give the same updates
    (windows lie on the stream's sample grid; only the latency differs)."""
    from enginehealth.jobs.monitor import StreamMonitor
    from enginehealth.jobs.project import Project
    from enginehealth.measurement.records import parse_column
    from enginehealth.measurement.stream import Block, Layout

    names, data = stream_columns([sims["medium-rpm"]] * 2)
    fs = sims["medium-rpm"].fs_hz
    layout = Layout(tuple(parse_column(n, "t") for n in names[1:]), (None,) * 6, fs, True)
    project = Project.load()

    def run(step: int) -> list[dict]:
        got: list[dict] = []
        mon = StreamMonitor(layout, fs, project, runtime=runtime, emit=got.append)
        for k in range(0, data.shape[0], step):
            mon.feed(Block(data[k:k + step, 1:], np.arange(k, min(k + step, data.shape[0])),
                           (), 0.0))
        return [{**u, "latency_s": 0} for u in got if u["type"] == "update"]

    small, large = run(1000), run(20_000)
    assert small and small == large


def test_a_terminal_gets_the_live_table_and_a_pipe_the_json_lines(sims, tmp_path):
    import pty

    names, data = stream_columns([sims["medium-rpm"]] * 2)
    path = tmp_path / "live.csv"
    path.write_bytes(csv_bytes(names, data))
    master, slave = pty.openpty()
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "enginehealth", "monitor", str(path),
                             "--idle-timeout", "0.3"], stdout=slave, stderr=subprocess.PIPE,
                            env=env)
    os.close(slave)
    chunks = []
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:      # the child closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    _, err = proc.communicate(timeout=120)
    os.close(master)
    screen = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0, err.decode()
    assert "component" in screen and "valve_train" in screen and "events:" in screen
    assert '{"type"' not in screen
    assert b"monitoring" in err   # status on stderr


def test_a_logger_that_restarts_is_a_gap_not_a_stall(sims, runtime, tmp_path):
    """The stream starts over (header again, time from 0): a new time base, the window
    starts again, and the samples after it are judged."""
    names, data = stream_columns([sims["medium-rpm"]] * 2)
    text = csv_bytes(names, data)
    path = tmp_path / "live.csv"
    path.write_bytes(text + text)                      # the whole stream twice
    lines: list[dict] = []
    monitor(str(path), runtime=runtime, idle_timeout_s=0.3, emit=lines.append)
    validate(lines)
    gaps = [x for x in lines if x["type"] == "event" and x["kind"] == "gap"]
    assert len(gaps) == 1 and "restarted" in gaps[0]["reason"]
    ups = [u for u in lines if u["type"] == "update"]
    n = data.shape[0] / sims["medium-rpm"].fs_hz
    assert [u for u in ups if u["window"]["start_s"] >= n - 1e-9]   # judged after it
    assert not [x for x in lines if x["type"] == "event" and x["kind"] in STATE_KINDS]


# --------------------------------------------------------------------------------------
# stalled sources (issue 26 item 2)
# --------------------------------------------------------------------------------------

def _hold(data: bytes) -> tuple[int, threading.Event]:
    """A loopback TCP peer that accepts, sends ``data`` and then holds the connection,
    silent, until the returned event is set."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    release = threading.Event()

    def serve() -> None:
        conn, _ = srv.accept()
        with conn:
            conn.sendall(data)
            release.wait(60)
        srv.close()

    threading.Thread(target=serve, daemon=True).start()
    return srv.getsockname()[1], release


def _events(stdout: bytes) -> list[dict]:
    lines = [json.loads(t) for t in stdout.decode().splitlines()]
    validate(lines)
    return lines


def test_a_silent_tcp_peer_is_a_stall_then_the_end_not_a_freeze():
    """The peer accepts and never sends: before, no line for as long as it lived and
    --idle-timeout ignored; now a stall event, the stop, exit 1 within seconds."""
    port, release = _hold(b"")
    t0 = time.monotonic()
    try:
        res = run_cli([f"tcp://127.0.0.1:{port}", "--idle-timeout", "0.5"], b"", timeout=20)
    finally:
        release.set()
    err = res.stderr.decode()
    assert res.returncode == 1 and "no data for" in err and "Traceback" not in err, err
    assert [x["kind"] for x in _events(res.stdout)] == ["stall", "stop"]
    assert time.monotonic() - t0 < 15


def test_a_stdin_that_stops_is_a_stall_then_the_end(tmp_path):
    """stdin stays open and sends nothing (a logger that hangs): the same as a silent
    peer."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    out, err = tmp_path / "out", tmp_path / "err"
    with out.open("wb") as o, err.open("wb") as e:
        proc = subprocess.Popen([sys.executable, "-m", "enginehealth", "monitor", "-",
                                 "--idle-timeout", "0.5"], stdin=subprocess.PIPE, stdout=o,
                                stderr=e, env=env)
        try:
            proc.wait(timeout=20)      # stdin is still open: only the timeout ends it
        finally:
            proc.kill()
            proc.stdin.close()
    assert proc.returncode == 1 and b"stdin: no data for" in err.read_bytes()
    assert [x["kind"] for x in _events(out.read_bytes())] == ["stall", "stop"]


def test_a_tcp_peer_that_sends_part_of_a_stream_and_holds_is_judged_then_a_stall(sims,
                                                                                 runtime):
    """80 % of a 24-cycle stream, cut inside a line (after its time stamp and one
    digit more), then silence on an open connection: the windows in it are judged, the
    cut line is dropped (its last number may be cut short), then a stall event and the
    stop."""
    names, data = stream_columns([sims["medium-rpm"]] * 2)
    text = csv_bytes(names, data)
    start = text.index(b"\n", int(len(text) * 0.8)) + 1
    part = text[:text.index(b",", start) + 2]
    port, release = _hold(part)
    lines: list[dict] = []
    done: dict = {}

    def run() -> None:
        done["summary"] = monitor(f"tcp://127.0.0.1:{port}", runtime=runtime,
                                  idle_timeout_s=0.5, emit=lines.append)

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(20)
    release.set()
    assert not worker.is_alive(), "the monitor froze on the stalled peer"
    validate(lines)
    kinds = [x["kind"] for x in lines if x["type"] == "event"]
    assert [x for x in lines if x["type"] == "update"] and kinds[-2:] == ["stall", "stop"]
    stall = next(x for x in lines if x.get("kind") == "stall")
    assert stall["to"] >= 0.5 and "no data for" in stall["reason"]
    cut = [x for x in lines if x.get("kind") == "malformed"]
    assert [x["to"] for x in cut] == [part.count(b"\n") + 1]
    assert "stopped inside this line" in cut[0]["reason"]
    assert done["summary"].stalled_s >= 0.5 and "stalled" in lines[-1]["reason"]


def test_a_tcp_source_has_keepalive_on():
    import socket as sockets

    from enginehealth.measurement.stream import open_source
    port, release = _hold(b"")
    src = open_source(f"tcp://127.0.0.1:{port}")
    try:
        sock = sockets.socket(fileno=os.dup(src.fd))
        with sock:
            assert sock.getsockopt(sockets.SOL_SOCKET, sockets.SO_KEEPALIVE) == 1
            if hasattr(sockets, "TCP_KEEPIDLE"):
                assert sock.getsockopt(sockets.IPPROTO_TCP, sockets.TCP_KEEPIDLE) == 10
    finally:
        src.close()
        release.set()


# --------------------------------------------------------------------------------------
# the sample rate of rounded time stamps; nothing judged (issue 25 item 10)
# --------------------------------------------------------------------------------------

def _rounded_stream(cycles: float, decimals: int = 8, fs: float = 25_600.0) -> bytes:
    """A piston channel of engine orders at 1600 rpm, time_s printed with ``decimals``
    decimals (8: 3.906e-5 or 3.907e-5 s for the 3.90625e-5 s step)."""
    n = int(cycles * CYCLE_S * fs)
    t = np.arange(n) / fs
    f1 = RPM / 60.0
    v = np.sin(2 * np.pi * 4 * f1 * t) + 0.4 * np.sin(2 * np.pi * 12 * f1 * t + 1.0)
    v = v + 0.02 * np.random.default_rng(3).standard_normal(n)
    rows = "\n".join(f"{a:.{decimals}f},{b:.6f}" for a, b in zip(t, v, strict=True))
    return f"time_s,piston_velocity_mm_s\n{rows}\n".encode()


def test_time_stamps_rounded_to_8_decimals_at_25_6_khz_are_on_the_grid():
    """Before: 25601.6 Hz from the first lines' median step, every line after the
    first ~4,000 samples off that grid, 0 updates, exit 0. assess takes the same
    stamps; now the rate comes from the longest span (25600 Hz) and every line is used."""
    res = run_cli(["-", "--rpm", "1600"], _rounded_stream(24), timeout=120)
    assert res.returncode == 0, res.stderr.decode()
    lines = _events(res.stdout)
    start = next(x for x in lines if x.get("kind") == "start")
    assert "at 25600 Hz" in start["reason"]
    ups = [x for x in lines if x["type"] == "update"]
    assert len(ups) == 2 and ups[-1]["malformed_lines"] == 0
    assert ups[-1]["dropped_samples"] == 0


def test_a_stream_with_nothing_judged_exits_1_and_says_why():
    """0.8 s of stream, less than one 12-cycle window at 1600 rpm (0.9 s): exit 1 with
    the reason, also in the stop event (before: exit 0)."""
    res = run_cli(["-", "--rpm", "1600"], _rounded_stream(10.5), timeout=120)
    err = res.stderr.decode()
    assert res.returncode == 1, err
    assert "stdin: nothing was judged" in err and "a window needs" in err
    stop = _events(res.stdout)[-1]
    assert stop["kind"] == "stop" and "nothing was judged" in stop["reason"]


# --------------------------------------------------------------------------------------
# a followed file truncated or replaced (issue 26 item 7)
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("how", ["in place", "replaced"])
def test_a_followed_file_rewritten_is_a_restart_event_and_judged_again(sims, runtime,
                                                                      tmp_path, how):
    """The logger rewrites the file the monitor follows (in place and longer, or a new
    file by rename) after the monitor judged the first: a restart event naming the file,
    the window starts again, and the new file's windows are judged (before: nothing of
    it read, or its rows spliced on at the old position with no event)."""
    names, data = stream_columns([sims["medium-rpm"]] * 2)
    path = tmp_path / "live.csv"
    path.write_bytes(csv_bytes(names, data))
    lines: list[dict] = []
    worker = threading.Thread(target=lambda: monitor(
        str(path), runtime=runtime, rpm=RPM, idle_timeout_s=1.5, emit=lines.append),
        daemon=True)
    worker.start()
    deadline = time.monotonic() + 60
    while not [x for x in lines if x["type"] == "update"] and time.monotonic() < deadline:
        time.sleep(0.05)
    n_first = len([x for x in lines if x["type"] == "update"])
    assert n_first
    second = csv_bytes(*stream_columns([sims["medium-rpm"]] * 2, seed=2))  # other noise
    if how == "in place":
        path.write_bytes(second)
    else:
        (tmp_path / "next.csv").write_bytes(second)
        (tmp_path / "next.csv").replace(path)
    worker.join(60)
    assert not worker.is_alive()
    validate(lines)
    kinds = [x["kind"] for x in lines if x["type"] == "event"]
    restart = [x for x in lines if x.get("kind") == "restart"]
    assert len(restart) == 1 and str(path) in restart[0]["reason"], kinds
    assert "gap" not in kinds and "malformed" not in kinds, kinds
    after = [x for x in lines[lines.index(restart[0]):] if x["type"] == "update"]
    # the whole second file is judged from its start: the windows of a fresh run of it
    assert len(after) == 2 and after[0]["window"]["start_s"] == restart[0]["time_s"]
    assert not [x for x in lines if x["type"] == "event" and x["kind"] in STATE_KINDS]


# --------------------------------------------------------------------------------------
# memory bounded whatever the stream says (issue 26 item 10)
# --------------------------------------------------------------------------------------

def _monitor_of(columns: str, fs: float, runtime, settings=None, rpm=None):
    from enginehealth.jobs.monitor import StreamMonitor
    from enginehealth.jobs.project import Project
    from enginehealth.measurement.records import parse_column
    from enginehealth.measurement.stream import Layout

    specs = tuple(parse_column(c, "test") for c in columns.split(","))
    lines: list[dict] = []
    mon = StreamMonitor(Layout(specs, (None,) * len(specs), fs, False), fs, Project.load(),
                        rpm=rpm, settings=settings, runtime=runtime, emit=lines.append)
    return mon, lines


def _feed_rows(mon, values: np.ndarray, start: int, block: int) -> None:
    from enginehealth.measurement.stream import Block

    for lo in range(0, values.shape[0], block):
        v = values[lo:lo + block]
        mon.feed(Block(v, np.arange(start + lo, start + lo + v.shape[0]), (), 0.0))


@settings(max_examples=20, deadline=None)
@given(speed=st.floats(1.0, 299.0) | st.floats(2601.0, 20_000.0),
       fs=st.sampled_from([2_000.0, 10_000.0]), seconds=st.floats(20.0, 29.0))
def test_an_implausible_speed_is_one_event_and_the_buffer_stays_bounded(runtime, speed, fs,
                                                                        seconds):
    """An rpm channel reading 1 rpm made a 12-cycle window of 24 minutes buffered and
    growing (651 MB, no event); now the speed is refused at once with one event, and no
    more than a window at the slowest judged speed (300 rpm) is kept."""
    mon, lines = _monitor_of("piston_accel_m_s2,rpm", fs, runtime)
    n = int(seconds * fs)
    rng = np.random.default_rng(0)
    _feed_rows(mon, np.column_stack([rng.standard_normal(n), np.full(n, speed)]), 0, 4096)
    bound = mon._sizes(300.0)[0]
    assert mon.buf.shape[0] <= bound
    events = [x for x in lines if x["type"] == "event"]
    assert len(events) == 1 and events[0]["kind"] == "window", events
    assert "outside 300..2600 rpm" in events[0]["reason"]
    assert not [x for x in lines if x["type"] == "update"]
    validate(lines)


def test_a_window_too_large_for_memory_is_refused_at_once(runtime):
    """--window 10000 at 51.2 kHz and 1600 rpm: 38 million samples a column; one event at
    the first read (before: buffered until the memory ran out)."""
    mon, lines = _monitor_of("piston_accel_m_s2,crankshaft_accel_m_s2", 51_200.0, runtime,
                             settings=MonitorSettings(window_cycles=10_000, hop_cycles=6),
                             rpm=RPM)
    _feed_rows(mon, np.zeros((200_000, 2)), 0, 50_000)
    events = [x for x in lines if x["type"] == "event" and x["kind"] == "window"]
    assert len(events) == 1 and "--window" in events[0]["reason"]
    assert mon.buf.shape[0] <= mon._sizes(300.0)[0]


def test_a_channel_map_with_a_huge_channel_number_is_refused_before_reading(tmp_path):
    """[channels.500000000] made a 2 GB frame that was buffered for ever."""
    cmap = tmp_path / "map.toml"
    cmap.write_text('[channels.500000000]\ncolumn = "piston_accel_m_s2"\nfull_scale = 1.0\n')
    res = run_cli(["-", "--channel-map", str(cmap), "--fs", "1000"], b"\0" * 4096, timeout=60)
    err = res.stderr.decode()
    assert res.returncode == 1 and "channels.500000000" in err and "at most 1024" in err, err
    assert "Traceback" not in err and len([x for x in err.splitlines() if "Error" in x]) == 1


@settings(max_examples=60, deadline=None)
@given(ops=st.lists(st.tuples(st.booleans(), st.integers(0, 3000)), max_size=40))
def test_the_sample_buffer_is_a_queue_of_rows(ops):
    """The buffer that replaced a concatenation per read (quadratic): rows come out in
    the order they went in, whatever the appends and drops."""
    from enginehealth.jobs.monitor import _Samples

    buf, model, k = _Samples(2), np.empty((0, 2)), 0
    for add, n in ops:
        if add:
            rows = np.arange(k, k + 2 * n, dtype=float).reshape(n, 2)
            k += 2 * n
            buf.append(rows)
            model = np.concatenate([model, rows])
        else:
            buf.drop(n)
            model = model[n:]
        np.testing.assert_array_equal(buf.rows, model)


def test_a_window_mostly_filled_in_is_never_judged(runtime):
    """Every 40th sample missing (2.5 % of each window filled in over one-sample gaps,
    each within the 10 ms that is filled): no window is judged, each says why (before: the
    made-up samples were judged)."""
    fs = 10_000.0
    mon, lines = _monitor_of("piston_velocity_mm_s", fs, runtime, rpm=RPM)
    n = int(30 * CYCLE_S * fs)
    t = np.arange(n) / fs
    v = np.sin(2 * np.pi * 4 * RPM / 60.0 * t)
    keep = np.arange(n) % 40 != 39
    from enginehealth.measurement.stream import Block
    idx, vals = np.arange(n)[keep], v[keep][:, None]
    for lo in range(0, idx.size, 5000):
        mon.feed(Block(vals[lo:lo + 5000], idx[lo:lo + 5000], (), 0.0))
    assert not [x for x in lines if x["type"] == "update"]
    refused = [x for x in lines if x.get("kind") == "window"]
    assert refused and all("2.5% of its samples were filled in" in x["reason"]
                           for x in refused)
    assert mon.summary.dropped_samples == n - idx.size


@pytest.mark.parametrize(("share", "said"), [
    (0.014, "1.4% of the window's samples are not finite (more than 1% are not filled in)"),
    (0.03, "3.0% of the window's samples are not finite"),
    (1.0, "no valid samples from the sensor")])
def test_a_sensor_with_some_samples_not_finite_says_how_many(runtime, share, said):
    """With 97-99 % of the samples valid the sensor state said "no valid samples from the
    sensor (1% of the window not finite)" (issue 26 item 15)."""
    mon, _ = _monitor_of("piston_velocity_mm_s", 10_000.0, runtime, rpm=RPM)
    win = np.column_stack([np.ones(10_000), np.zeros(10_000)])
    win[:int(round(share * 10_000)), 0] = np.nan
    _, unusable = mon._window_record(win, 0)
    assert unusable["piston"].startswith(f"stream: piston_velocity_mm_s: {said}")


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_before_the_header_still_writes_the_stop_event(tmp_path, sig, code):
    """Interrupted before the stream's header arrived: "the event log is complete", and
    it held 0 lines (issue 26 item 17); now the stop event, printed and logged."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    out = tmp_path / "watch"
    proc = subprocess.Popen([sys.executable, "-m", "enginehealth", "monitor", "-", "--out",
                             str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env)
    try:
        assert b"monitoring" in proc.stderr.readline()   # started, reading stdin
        time.sleep(0.3)
        proc.send_signal(sig)
        printed, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == code, err.decode()
    lines = _events(printed)
    assert [x["kind"] for x in lines] == ["stop"] and f"signal {int(sig)}" in lines[0]["reason"]
    logged = [json.loads(t) for t in (out / "events.jsonl").read_text().splitlines()]
    assert logged == lines


def test_the_rolling_record_prunes_only_the_segments_it_wrote(tmp_path):
    """40 files named like segments (older and newer than the run's) planted in --out:
    pruning deleted 5 of them (issue 26 item 16); now only the run's own old segments go."""
    from enginehealth.jobs.monitor import RollingLog

    now = [1_800_000_000.0]
    planted = [tmp_path / time.strftime("updates-%Y%m%dT%H%M%SZ.jsonl",
                                        time.gmtime(now[0] + k * 600.0 - 12_000.0))
               for k in range(40)]
    for p in planted:
        p.write_text("not the monitor's\n")
    log = RollingLog(tmp_path, MonitorSettings(segment_minutes=10, keep_hours=0.5),
                     clock=lambda: now[0] + 1.0)   # never the name of a planted file
    for k in range(60):
        log.add({"type": "update"}, json.dumps({"type": "update", "k": k}))
        now[0] += 60.0
    log.flush()
    assert all(p.read_text() == "not the monitor's\n" for p in planted)
    mine = sorted(set(tmp_path.glob("updates-*.jsonl")) - set(planted))
    assert len(mine) == 3


# --------------------------------------------------------------------------------------
# event floods (issue 26 item 11)
# --------------------------------------------------------------------------------------

@settings(max_examples=15, deadline=None)
@given(every=st.integers(30, 400), seconds=st.floats(61.0, 200.0))
def test_a_flood_of_gaps_is_rate_limited_and_every_one_is_counted(runtime, every, seconds):
    """A 20 ms gap every ``every`` samples (a header repeated every 50 lines gave 1151 gap
    events): at most EVENT_BURST gap events per minute of stream, and the ones only
    counted are said, so that shown + said = every gap."""
    import re

    burst, period = 10, 60.0   # the stated limits (EVENT_BURST, EVENT_PERIOD_S)
    fs = 1000.0
    mon, lines = _monitor_of("piston_velocity_mm_s", fs, runtime, rpm=RPM)
    n = int(seconds * fs)
    idx = np.arange(n)
    idx = idx[(idx % (every + 20)) < every]          # 20 samples (20 ms) dropped each time
    vals = np.ones((idx.size, 1))
    from enginehealth.measurement.stream import Block
    for lo in range(0, idx.size, 4096):
        mon.feed(Block(vals[lo:lo + 4096], idx[lo:lo + 4096], (), 0.0))
    mon.close("stream ended")
    validate(lines)
    gaps = [x for x in lines if x.get("kind") == "gap"]
    assert len(gaps) <= burst * math.ceil(seconds / period) + 1
    said = sum(int(m) for x in gaps for m in re.findall(r"(\d+) more gap events since",
                                                         x["reason"]))
    assert len(gaps) - (1 if said and "were only counted (the last" in gaps[-1]["reason"]
                        else 0) + said == mon.summary.gaps
    assert lines[-1]["kind"] == "stop"


def test_the_event_log_keeps_its_first_event(tmp_path, monkeypatch):
    """events.jsonl kept the last 10,000 events, so a flood pushed the start out."""
    import importlib

    m = importlib.import_module("enginehealth.jobs.monitor")
    monkeypatch.setattr(m, "MAX_LOGGED_EVENTS", 5)
    log = m.RollingLog(tmp_path, MonitorSettings())
    for k in range(20):
        log.add({"type": "event"}, json.dumps({"type": "event", "k": k}))
    log.flush()
    kept = [json.loads(t)["k"] for t in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert kept == [0, 16, 17, 18, 19]
