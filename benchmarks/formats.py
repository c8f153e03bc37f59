"""Section 6: ``assess`` of a long record in each binary format against CSV (issue 14).

One synthetic record, 10 minutes of 3 vibration channels (piston, crankshaft, valve
train, in g) at 25.6 kHz and 1600 rpm (15.36 million samples per channel), engine-order
harmonics plus seeded Gaussian noise (seed 14, recorded here), is written once per
format with that format's own library: CSV (pandas, ``%.9g``: 7 digits would make
the time column non-uniform, issue 14),
HDF5 (:func:`enginehealth.measurement.formats.hdf5.write_hdf5_record`, float32 and
float64), NI TDMS (npTDMS, float32 with ``wf_increment``) and MATLAB v5 (scipy.io,
float64). UFF 58 is an ASCII exchange format (about 3x the CSV) and is left out.

For each file the benchmark times, in this process and with the compiled model loaded
from its cache (a warm-up ``assess`` of a short record first):

* ``read``: :func:`enginehealth.measurement.records.read_record` alone;
* ``assess``: the whole ``assess`` job with ``--rpm 1600`` and ``out=None`` (read,
  angle-domain processing, model baseline, diagnosis; no report files), reported as
  x real time = 600 s / wall time. Target: >= 300x real time for the binary formats.
  The model baseline and the fault signatures at 1600 rpm are simulated once (by the
  warm-up) and then taken from a :class:`~enginehealth.jobs.assess.BaselineCache` and
  a :class:`~enginehealth.inference.diagnosis.signatures.SignatureLibrary` the benchmark owns, as
  a monitor or a notebook that assesses records repeatedly would; a ``no cache`` row
  times the job as one ``enginehealth assess`` command runs it (simulating both).

Where the time goes: each stage of one HDF5 float64 ``assess`` timed alone, in the
order the job runs them, as wall time and as CPU time of this process (all threads; on
a shared machine the CPU time is what carries over), with its share of the job; then a
cProfile of the job (top functions by cumulative time within enginehealth).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.machine import Section, Table, fmt_s, run_section, say, verdict

TITLE = "6. Record formats: assess of a 10-minute, 3-channel, 25.6 kHz record"
#: Seed of the synthetic record's noise.
SEED = 14
#: Target of the binary formats [x real time] (issue 14).
TARGET_X = 300.0
COLUMNS = ("piston_accel_g", "crankshaft_accel_g", "valve_train_accel_g")


@dataclass(frozen=True)
class Config:
    """Record length [s], sample rate [Hz], speed [rev/min], repetitions."""

    duration_s: float
    fs_hz: float
    rpm: float
    reps: int


FULL = Config(600.0, 25600.0, 1600.0, 2)
QUICK = Config(4.0, 25600.0, 1600.0, 1)


def synthetic(cfg: Config) -> dict[str, np.ndarray]:
    """Engine-order harmonics (orders 0.5 to 40) plus noise, per channel, in g."""
    rng = np.random.default_rng(SEED)
    n = int(round(cfg.duration_s * cfg.fs_hz))
    t = np.arange(n, dtype=np.float64) / cfg.fs_hz
    f0 = cfg.rpm / 120.0  # firing frequency [Hz], order 0.5
    out = {}
    for k, name in enumerate(COLUMNS):
        x = np.zeros(n)
        for h in range(1, 81, 3 + k):
            x += (0.2 / h) * np.sin(2 * np.pi * h * f0 * t + rng.uniform(0, 2 * np.pi))
        x += 0.02 * rng.standard_normal(n)
        out[name] = x
    return out


def write_all(cfg: Config, cols: dict[str, np.ndarray], d: Path) -> dict[str, Path]:
    """The record in every format; returns label -> path."""
    import pandas as pd
    import scipy.io
    from nptdms import ChannelObject, TdmsWriter

    from enginehealth.measurement.formats.hdf5 import write_hdf5_record

    n = next(iter(cols.values())).size
    paths = {}
    frame = pd.DataFrame({"time_s": np.arange(n) / cfg.fs_hz, **cols})
    paths["CSV (%.9g)"] = d / "rec.csv"
    frame.to_csv(paths["CSV (%.9g)"], index=False, float_format="%.9g")
    del frame
    paths["HDF5 float32"] = write_hdf5_record(d / "rec32.h5", cols, cfg.fs_hz,
                                              dtype="float32")
    paths["HDF5 float64"] = write_hdf5_record(d / "rec64.h5", cols, cfg.fs_hz)
    paths["TDMS float32"] = d / "rec.tdms"
    with TdmsWriter(str(paths["TDMS float32"])) as w:
        w.write_segment([ChannelObject("vib", c, v.astype(np.float32),
                                       properties={"wf_increment": 1.0 / cfg.fs_hz})
                         for c, v in cols.items()])
    paths["MAT v5 float64"] = d / "rec.mat"
    scipy.io.savemat(paths["MAT v5 float64"], {**cols, "fs_hz": cfg.fs_hz})
    return paths


def _profile(path: Path, cfg: Config, runtime: Any, cache: Any,  # noqa: ANN401
             library: Any) -> list[str]:  # noqa: ANN401
    from enginehealth.jobs.assess import assess

    prof = cProfile.Profile()
    prof.enable()
    assess([path], rpm=cfg.rpm, out=None, runtime=runtime, baseline_cache=cache,
           signatures=library)
    prof.disable()
    buf = io.StringIO()
    stats = pstats.Stats(prof, stream=buf)
    rows = []
    for (file, line, func), (_cc, _nc, tt, ct, _callers) in stats.stats.items():  # type: ignore
        if "enginehealth" in file:
            short = file.split("enginehealth/", 1)[-1]
            rows.append((ct, tt, f"{short}:{line} {func}"))
    rows.sort(reverse=True)
    return [f"{ct:.2f} s cumulative ({tt:.2f} s own): {name}" for ct, tt, name in rows[:12]]


def _stages(path: Path, cfg: Config, runtime: Any, cache: Any) -> Table:  # noqa: ANN401
    """Each stage of one ``assess`` timed alone (module docstring)."""
    from enginehealth.inference.diagnosis.pipeline import diagnose
    from enginehealth.inference.settings import InferenceSettings
    from enginehealth.jobs.assess import raw_sensor_checks, record_of
    from enginehealth.measurement import processing
    from enginehealth.measurement.records import read_record

    rows: list[tuple[str, float, float]] = []

    def timed(name: str, f: Any) -> Any:  # noqa: ANN401
        t0, c0 = time.perf_counter(), time.process_time()
        out = f()
        rows.append((name, time.perf_counter() - t0, time.process_time() - c0))
        return out

    rec = timed("read (HDF5 float64)", lambda: read_record(path))
    speed = processing.measure_speed(rec, cfg.rpm)
    S = processing.analysis_samples_per_cycle(speed.rpm)
    fs_w = processing.TRACKING_OVERSAMPLING * S * speed.rpm / 120.0
    pos = np.arange(0.0, rec.n_samples - 1.0, rec.fs_hz / fs_w)
    chans = [(c.values, c.spec.quantity or "") for c in rec.vibration]
    sig = timed(f"band integration at {processing.TRACKING_OVERSAMPLING}x the grid rate "
                "(order tracking)",
                lambda: processing.band_velocities(chans, rec.fs_hz, speed.rpm, pos))
    from enginehealth.measurement import tracking
    band_top = processing.taper_band_hz(speed.rpm)[3]
    found = timed("order tracking (comb speed + cycle timing)",
                  lambda: tracking.track_cycles(sig, fs_w, speed.rpm, S,
                                                processing.TRACKING_MIN_CYCLES,
                                                band_top_hz=band_top))
    adopted = found is not None and found.max_shift_samples > tracking.ADOPT_SAMPLES
    tracked = processing.track_speed(rec, speed, S) if adopted else speed
    grid = processing.crank_grid(rec, tracked, S)
    timed("band integration on the grid" + (" (tracked timing)" if adopted else
                                           " (skipped: the tracking signal is reused)"),
          lambda: processing.band_velocities(chans, rec.fs_hz, tracked.rpm, grid.positions)
          if adopted else None)
    a = processing.analyse_record(rec, rpm=cfg.rpm)
    timed("sensor checks (dead, flat, mains)", lambda: raw_sensor_checks(rec, a))
    _, base = timed("model baseline (cached)", lambda: cache.get(
        a.rpm, a.samples_per_cycle, None, None, "bench", runtime))
    record = record_of("rec", a)
    timed("diagnosis", lambda: diagnose([record], {"rec": base.record},
                                        InferenceSettings.default()))
    total_w = sum(r[1] for r in rows)
    total_c = sum(r[2] for r in rows)
    body = [[name, fmt_s(w), fmt_s(c), f"{c / total_c:.0%}", f"{cfg.duration_s / w:.0f}x"]
            for name, w, c in rows]
    body.append(["sum", fmt_s(total_w), fmt_s(total_c), "100%",
                 f"{cfg.duration_s / total_w:.0f}x"])
    return Table(f"stages of one assess of the {cfg.duration_s:g} s HDF5 float64 record "
                 "(each timed alone)", ["stage", "wall", "CPU", "CPU share",
                                        "x real time (wall)"], body)


def _body(section: Section, cfg: Config) -> None:
    from enginehealth.inference.diagnosis.signatures import SignatureLibrary
    from enginehealth.jobs.assess import BaselineCache, assess
    from enginehealth.measurement.records import read_record
    from enginehealth.model.runtime import Runtime

    runtime = Runtime()
    cache = BaselineCache()
    library = SignatureLibrary(runtime=runtime)
    with tempfile.TemporaryDirectory(prefix="bench_formats_") as tmp:
        d = Path(tmp)
        say(f"formats: writing a {cfg.duration_s:g} s record in each format")
        cols = synthetic(cfg)
        paths = write_all(cfg, cols, d)
        del cols
        short = Config(2.0, cfg.fs_hz, cfg.rpm, 1)
        (d / "warm").mkdir()
        warm = write_all(short, synthetic(short), d / "warm")
        assess([warm["HDF5 float64"]], rpm=cfg.rpm, out=None, runtime=runtime,
               baseline_cache=cache, signatures=library)  # compile/load, the baseline
        # and the fault signatures at this speed
        rows = []
        best_binary = 0.0
        for label, path in paths.items():
            reads, runs = [], []
            for _ in range(cfg.reps):
                t0 = time.perf_counter()
                rec = read_record(path)
                reads.append(time.perf_counter() - t0)
                del rec
                t0 = time.perf_counter()
                assess([path], rpm=cfg.rpm, out=None, runtime=runtime, baseline_cache=cache,
                       signatures=library)
                runs.append(time.perf_counter() - t0)
            r, a = min(reads), min(runs)
            x = cfg.duration_s / a
            if not label.startswith("CSV"):
                best_binary = max(best_binary, x)
            mb = path.stat().st_size / 1e6
            rows.append([label, f"{mb:.0f} MB", fmt_s(r), f"{cfg.duration_s / r:.0f}x",
                         fmt_s(a), f"{x:.0f}x"])
            say(f"formats: {label}: read {r:.2f} s, assess {a:.2f} s ({x:.0f}x real time)")
        t0 = time.perf_counter()
        assess([paths["HDF5 float64"]], rpm=cfg.rpm, out=None, runtime=runtime)
        cold = time.perf_counter() - t0
        p64 = paths["HDF5 float64"]
        rows.append(["HDF5 float64, no cache", f"{p64.stat().st_size / 1e6:.0f} MB", "", "",
                     fmt_s(cold), f"{cfg.duration_s / cold:.0f}x"])
        section.tables.append(Table(
            f"assess --rpm {cfg.rpm:g} of {cfg.duration_s:g} s, 3 channels at "
            f"{cfg.fs_hz:g} Hz (best of {cfg.reps})",
            ["file", "size", "read", "read x real time", "assess", "assess x real time"],
            rows))
        ok = best_binary >= TARGET_X
        section.target(f"assess of a binary record >= {TARGET_X:.0f}x real time",
                       f"{best_binary:.0f}x (best binary format)", ok)
        say("formats: stages of one assess")
        section.tables.append(_stages(paths["HDF5 float64"], cfg, runtime, cache))
        section.notes += _profile(paths["HDF5 float64"], cfg, runtime, cache, library)
    section.notes.append(f"noise seed {SEED}; {verdict(ok)}")


def run(quick: bool = False) -> Section:
    """Run the section (``quick``: a 4 s record, one repetition)."""
    cfg = QUICK if quick else FULL
    return run_section(TITLE, lambda s: _body(s, cfg))


def main(argv: list[str] | None = None) -> None:
    """``python -m benchmarks.formats [--quick]``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seconds", type=float, default=None,
                    help="record length [s] instead of 600 (one repetition)")
    args = ap.parse_args(argv)
    if args.seconds:
        cfg = Config(args.seconds, FULL.fs_hz, FULL.rpm, 1)
        print(run_section(TITLE, lambda s: _body(s, cfg)).to_markdown())
        return
    print(run(args.quick).to_markdown())


if __name__ == "__main__":
    main()
