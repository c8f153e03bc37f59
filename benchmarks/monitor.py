"""Section 6: live monitoring — sustained throughput, load on one core, and latency.

The stream is the model's healthy engine at 1600 rpm (``medium-rpm``), resampled to
51.2 kHz (spectrum truncation of whole cycles, exact in the ISO band), five acceleration
channels with 2 % white noise plus a TDC pulse, as raw interleaved float32 frames (the
channel-map format of ``enginehealth monitor``). ``enginehealth monitor -`` runs as a
child process pinned to one core (``sched_setaffinity``) with its default window (12
cycles) and hop (6 cycles: an update every 0.45 s).

* *Real time*: the frames are written to the child's stdin in 20 ms blocks at the
  stream's own rate. Load = the child's CPU seconds (``wait4``) less those of a run
  with a stream too short for any update (start-up: imports, the model baseline), over
  the stream's duration. Latency: each update's ``latency_s``, from the arrival of the
  first sample no earlier update held to the update line (so it includes the wait for
  the window to complete, at most one hop, and the judgement).
* *As fast as possible*: the same frames written without pacing; sustained throughput =
  channels x samples / (wall time less start-up), as a ratio to the target 5 x 51.2 kHz.
* *Where the time goes*: one in-process run under cProfile, the cumulative share of
  the judgement's stages.

Target (issue 17): 5 channels at 51.2 kHz on one core at <= 30 % load, latency below
one window plus 100 ms.
"""

from __future__ import annotations

import cProfile
import json
import os
import pstats
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from benchmarks.machine import Section, Table, run_section, say, section_main

TITLE = "6. Live monitoring: throughput, load on one core, latency"
FS_HZ = 51_200.0
CHANNELS = 5
LOAD_TARGET = 0.30
LATENCY_MARGIN_S = 0.1
RPM = 1600.0
ROOT = Path(__file__).resolve().parents[1]


def _frames(seconds: float) -> tuple[bytes, str, float]:
    """(frames, channel map text, window seconds) of ``seconds`` of stream."""
    from enginehealth import COMPONENTS
    from enginehealth.measurement.processing import resample_periodic
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate

    st = SimulationSettings(cycles=8)
    sim = simulate(PRESETS["medium-rpm"], settings=st)
    per = int(round(FS_HZ * 120.0 / RPM))
    n_cyc = int(np.ceil(seconds * RPM / 120.0))
    rng = np.random.default_rng(17)
    cols = []
    for c in COMPONENTS:
        x = resample_periodic(sim.acceleration_m_s2[c], st.cycles * per, sim.fs_hz, None)
        x = np.tile(x, int(np.ceil(n_cyc / st.cycles)))[:n_cyc * per]
        cols.append(x + 0.02 * np.sqrt(np.mean(x ** 2)) * rng.standard_normal(x.size))
    k = np.arange(n_cyc * per) % per
    cols.append((k < per * 5 / 720).astype(float))
    full = 500.0
    data = np.column_stack(cols)
    data[:, :CHANNELS] /= full
    cmap = "".join(f'[channels.{i + 1}]\ncolumn = "{c}_accel_m_s2"\nfull_scale = {full}\n'
                   for i, c in enumerate(COMPONENTS))
    cmap += f'[channels.{CHANNELS + 1}]\ncolumn = "tdc_pulse"\nfull_scale = 1.0\n'
    return data.astype("<f4").tobytes(), cmap, 12 * 120.0 / RPM


def _run_child(frames: bytes, cmap: Path | None, paced: bool
               ) -> tuple[float, float, list[dict]]:
    """(CPU seconds, wall seconds, lines) of one ``monitor`` child on one core (raw frames
    with ``cmap``, CSV lines without; CSV is never paced)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    core = sorted(os.sched_getaffinity(0))[-1]
    fmt = ["--channel-map", str(cmap), "--fs", f"{FS_HZ:g}"] if cmap is not None else []
    proc = subprocess.Popen(
        [sys.executable, "-m", "enginehealth", "monitor", "-", *fmt, "--json", "-q"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env,
        preexec_fn=lambda: os.sched_setaffinity(0, {core}))
    out: list[bytes] = []
    reader = threading.Thread(target=lambda: out.append(proc.stdout.read()), daemon=True)
    reader.start()
    frame = (CHANNELS + 1) * 4
    step = int(FS_HZ * 0.02) * frame
    start = time.monotonic()
    assert proc.stdin is not None
    for k, off in enumerate(range(0, len(frames), step)):
        if paced:
            delay = start + k * 0.02 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        proc.stdin.write(frames[off:off + step])
        proc.stdin.flush()
    proc.stdin.close()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    reader.join(10)
    proc.stdout.close()
    lines = [json.loads(t) for t in b"".join(out).decode().splitlines() if t.strip()]
    return usage.ru_utime + usage.ru_stime, wall, lines


def _csv_text(raw: np.ndarray) -> bytes:
    """The frames as CSV lines of the ``assess`` grammar (accelerations in m/s^2)."""
    from enginehealth import COMPONENTS

    t = np.arange(raw.shape[0]) / FS_HZ
    cols = np.column_stack([t, raw[:, :CHANNELS] * 500.0, raw[:, CHANNELS]])
    head = ",".join(["time_s", *(f"{c}_accel_m_s2" for c in COMPONENTS), "tdc_pulse"])
    body = "\n".join(",".join(f"{v:.7g}" for v in row) for row in cols)
    return (head + "\n" + body + "\n").encode()


def _profile(frames: bytes, cmap: Path, sink: Path) -> list[list[str]]:
    from enginehealth.jobs.monitor import monitor

    sink.write_bytes(frames)
    pr = cProfile.Profile()
    pr.enable()
    monitor(str(sink), fs_hz=FS_HZ, channel_map=str(cmap), idle_timeout_s=0.2)
    pr.disable()
    stats = pstats.Stats(pr).stats  # type: ignore[attr-defined]
    total = max(v[3] for k, v in stats.items() if k[2] == "_run_updates")
    stages = {"analyse_record (integration, grid, order tracking)": "analyse_record",
              "raw_sensor_checks (dead/flat/clipped/mains)": "raw_sensor_checks",
              "diagnose (features, statistics, fuzzy, traces)": "diagnose",
              "of which level_traces (report traces, unused live)": "level_traces",
              "load_knowledge (FMEA file; once per run, not per update)": "load_knowledge",
              "model baseline (once)": "model_baseline"}
    rows = []
    for label, fn in stages.items():
        t = sum(v[3] for k, v in stats.items() if k[2] == fn)
        rows.append([label, f"{t:.2f} s", f"{t / total:.0%}"])
    return rows


def _body(s: Section, quick: bool) -> None:
    seconds = 3.0 if quick else 30.0
    say(f"monitor: building {seconds:g} s of 5-channel stream at {FS_HZ:g} Hz")
    frames, cmap_text, window_s = _frames(seconds)
    tmp = Path(tempfile.mkdtemp(prefix="bench_monitor_"))
    cmap = tmp / "map.toml"
    cmap.write_text(cmap_text)
    short = frames[:int(FS_HZ * 0.3) * (CHANNELS + 1) * 4]
    say("monitor: start-up run (no update)")
    cpu0, wall0, _ = _run_child(short, cmap, paced=False)
    say("monitor: real-time run")
    cpu_rt, wall_rt, lines = _run_child(frames, cmap, paced=True)
    ups = [x for x in lines if x["type"] == "update"]
    # the first update also simulates the model baseline (once per speed): apart
    lat = np.array([u["latency_s"] for u in ups[1:]]) if len(ups) > 1 else np.array([np.nan])
    lat_first = ups[0]["latency_s"] if ups else float("nan")
    load = (cpu_rt - cpu0) / seconds
    say("monitor: as-fast-as-possible run")
    cpu_f, wall_f, lines_f = _run_child(frames, cmap, paced=False)
    n = len(frames) // ((CHANNELS + 1) * 4)
    rate = CHANNELS * n / max(wall_f - wall0, 1e-9)
    say("monitor: CSV lines, as fast as possible")
    n_csv = min(n, int(FS_HZ * (1.5 if quick else 10.0)))
    raw = np.frombuffer(frames[:n_csv * (CHANNELS + 1) * 4], dtype="<f4").reshape(n_csv, -1)
    text = _csv_text(raw)
    _, wall_c0, _ = _run_child(text[:text.index(b"\n", 200_000) + 1], None, paced=False)
    cpu_c, wall_c, _ = _run_child(text, None, paced=False)
    rate_csv = CHANNELS * n_csv / max(wall_c - wall_c0, 1e-9)
    need = CHANNELS * FS_HZ
    per_update = (cpu_rt - cpu0) / max(len(ups), 1)
    s.tables.append(Table("Monitor on one core (5 channels x 51.2 kHz, window 12 cycles, "
                          "hop 6 cycles = 0.45 s at 1600 rpm)", ["what", "measured"], [
        ["stream", f"{seconds:g} s, {n} frames, {len(frames) / 1e6:.1f} MB"],
        ["start-up CPU (imports; subtracted)", f"{cpu0:.2f} s"],
        ["updates (real time)", f"{len(ups)}"],
        ["CPU per update", f"{per_update * 1e3:.0f} ms"],
        ["load at real time (CPU s / stream s)", f"{load:.0%}"],
        ["latency median / max (after the first update)",
         f"{np.median(lat) * 1e3:.0f} / {np.max(lat) * 1e3:.0f} ms"],
        ["latency of the first update (simulates the model baseline once)",
         f"{lat_first * 1e3:.0f} ms"],
        ["latency bound (window + 100 ms)", f"{(window_s + LATENCY_MARGIN_S) * 1e3:.0f} ms"],
        ["sustained throughput (as fast as possible)",
         f"{rate / 1e6:.2f} M samples/s = {rate / need:.2f}x the 5 x 51.2 kHz target"],
        ["updates (as fast as possible)", f"{sum(x['type'] == 'update' for x in lines_f)}"],
        [f"CSV lines as fast as possible ({n_csv / FS_HZ:g} s, {len(text) / 1e6:.0f} MB)",
         f"{rate_csv / 1e6:.2f} M samples/s = {rate_csv / need:.2f}x the target"],
    ]))
    s.target("5 x 51.2 kHz on one core at <= 30 % load", f"{load:.0%}", load <= LOAD_TARGET)
    s.target("latency < window + 100 ms", f"max {np.max(lat) * 1e3:.0f} ms",
             bool(np.max(lat) <= window_s + LATENCY_MARGIN_S))
    if not quick:
        say("monitor: profile")
        s.tables.append(Table("Where the time of the updates goes (cProfile, in process)",
                              ["stage", "cumulative", "share of updates"],
                              _profile(frames, cmap, tmp / "stream.f32")))
    s.notes.append("the load includes the one model-baseline simulation of the first "
                   "update (about 1 CPU-second), so a short run overstates it")
    s.notes.append("load counts the child's user + system CPU time on its one core; on a "
                   "shared host it also counts cache and memory contention")


def run(quick: bool = False) -> Section:
    """Run the section (``quick``: 3 s of stream, no profile)."""
    return run_section(TITLE, lambda s: _body(s, quick))


def main(argv: list[str] | None = None) -> None:
    """``python -m benchmarks.monitor [--quick]``."""
    section_main(__doc__, run, argv)


if __name__ == "__main__":
    main()
