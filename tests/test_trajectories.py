"""The trajectory cache (:mod:`enginehealth.model.trajectories`): a kept run is read back
bit for bit instead of integrated again, under a key that changes with everything the
run depends on; whatever is found on disk is checked before it is used, and a file that
fails a check is a miss (computed again), never an error and never trusted."""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from enginehealth import COMPONENTS
from enginehealth.model import compiled as comp
from enginehealth.model import simulate as sim
from enginehealth.model import trajectories as tr
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings

ONE = SimulationSettings(cycles=1, warmup_cycles=0)
COUNTERS = sim.CVODES_COUNTERS
SHAPE = (3, 7)


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    """A private, empty cache directory (the session's compiled entries are not in it:
    the model compiles or runs interpreted, the same bits)."""
    monkeypatch.setenv(comp.ENV_CACHE_DIR, str(tmp_path / "cache"))
    monkeypatch.delenv(tr.ENV_TRAJECTORY_CACHE, raising=False)
    return tmp_path / "cache"


def _integrations(monkeypatch) -> list[int]:
    """Counts the integrator's calls (the one-cycle CVODES calls of integrate_cycles)."""
    calls = [0]
    real = sim.evaluate

    def counting(f, args, out):  # noqa: ANN001, ANN202 - a thin spy
        if "x0" in args:
            calls[0] += 1
        return real(f, args, out)

    monkeypatch.setattr(sim, "evaluate", counting)
    return calls


def _same(a, b) -> None:  # noqa: ANN001
    for c in COMPONENTS:
        assert np.array_equal(a.velocity_mm_s[c], b.velocity_mm_s[c]), c
        assert np.array_equal(a.displacement_m[c], b.displacement_m[c]), c
    assert np.array_equal(a.pressure_pa, b.pressure_pa)
    assert a.info["steps"] == b.info["steps"]


def test_a_kept_run_is_read_back_bit_for_bit_and_not_integrated_again(cache, monkeypatch):
    calls = _integrations(monkeypatch)
    first = sim.simulate(PRESETS["piston-fault"], settings=ONE)
    assert calls[0] == 1
    again = sim.simulate(PRESETS["piston-fault"], settings=ONE, runtime=Runtime())
    assert calls[0] == 1  # read from disk by a new runtime, as a new process would
    _same(first, again)
    entries = sorted(p.suffix for p in (cache / tr.FOLDER).iterdir())
    assert entries == [".json", ".npy"]
    # and the cache off: integrated, the same bits
    monkeypatch.setenv(tr.ENV_TRAJECTORY_CACHE, "0")
    fresh = sim.simulate(PRESETS["piston-fault"], settings=ONE)
    assert calls[0] == 2
    _same(first, fresh)


def test_the_cache_off_writes_nothing(cache, monkeypatch):
    monkeypatch.setenv(tr.ENV_TRAJECTORY_CACHE, "0")
    sim.simulate(PRESETS["low-rpm"], settings=ONE)
    assert not (cache / tr.FOLDER).exists()


def test_the_key_changes_with_everything_the_run_depends_on(monkeypatch):
    p, x0 = np.linspace(0.1, 1.0, 5), np.zeros(3)
    base = tr.trajectory_key("m", ONE.integrator_key(), 1, p, x0)
    bumped = p.copy()
    bumped[2] = np.nextafter(bumped[2], 2.0)  # one bit of one parameter
    others = [
        tr.trajectory_key("m2", ONE.integrator_key(), 1, p, x0),
        tr.trajectory_key("m", replace(ONE, reltol=1e-7).integrator_key(), 1, p, x0),
        tr.trajectory_key("m", replace(ONE, samples_per_cycle=1200).integrator_key(), 1,
                          p, x0),
        tr.trajectory_key("m", ONE.integrator_key(), 2, p, x0),
        tr.trajectory_key("m", ONE.integrator_key(), 1, bumped, x0),
        tr.trajectory_key("m", ONE.integrator_key(), 1, p, x0 + 1e-300),
    ]
    monkeypatch.setenv(comp.ENV_JIT, "0")
    others.append(tr.trajectory_key("m", ONE.integrator_key(), 1, p, x0))
    assert len({base, *others}) == len(others) + 1
    # the run's length is the key's, not the integrator's: one compiled entry serves both
    assert ONE.integrator_key() == replace(ONE, cycles=5, warmup_cycles=2).integrator_key()


def test_a_changed_parameter_is_integrated_not_read(cache, monkeypatch):
    calls = _integrations(monkeypatch)
    rt = Runtime()
    sim.simulate(PRESETS["medium-rpm"], settings=ONE, runtime=rt)
    base = ParameterSet.default()
    group = next(g for g, table in base.groups.items() if "piston_mass_kg" in table)
    params = base.with_overrides({group: {"piston_mass_kg": 1.05 * base["piston_mass_kg"]}})
    sim.simulate(PRESETS["medium-rpm"], params, settings=ONE, runtime=rt)
    assert calls[0] == 2


def _entry(cache: Path, key: str = "k" * 20) -> tuple[Path, Path]:
    states = np.arange(21, dtype=float).reshape(SHAPE)
    tr.save(key, states, dict.fromkeys(COUNTERS, 3))
    return cache / tr.FOLDER / f"{key}.npy", cache / tr.FOLDER / f"{key}.json"


def test_save_then_load_round_trips(cache):
    _entry(cache)
    xf, stats = tr.load("k" * 20, SHAPE, COUNTERS)
    assert np.array_equal(xf, np.arange(21, dtype=float).reshape(SHAPE))
    assert stats == dict.fromkeys(COUNTERS, 3) and xf.flags.writeable


def _tampered(cache: Path, how: str) -> None:
    data, side = _entry(cache)
    if how == "shape":
        np.save(data, np.zeros((3, 8)))
    elif how == "dtype":
        np.save(data, np.zeros(SHAPE, dtype=np.float32))
    elif how == "object":  # a pickle inside: must never be unpickled
        np.save(data, np.array([{"a": 1}] * 21, dtype=object).reshape(SHAPE),
                allow_pickle=True)
    elif how == "nan":
        bad = np.zeros(SHAPE)
        bad[1, 2] = np.nan
        np.save(data, bad)
    elif how == "truncated":
        data.write_bytes(data.read_bytes()[:-8])
    elif how == "key":
        side.write_text(json.dumps({"key": "other", "stats": dict.fromkeys(COUNTERS, 3)}))
    elif how == "stats":
        side.write_text(json.dumps({"key": "k" * 20, "stats": {"nsteps": "3"}}))
    elif how == "huge side":
        side.write_text(" " * 100_000 + "{}")
    elif how == "group-writable":
        os.chmod(data, 0o664)
    elif how == "symlink":
        target = cache / "elsewhere.npy"
        np.save(target, np.arange(21, dtype=float).reshape(SHAPE))
        data.unlink()
        data.symlink_to(target)
    else:
        raise AssertionError(how)


@pytest.mark.parametrize("how", ["shape", "dtype", "object", "nan", "truncated", "key",
                                 "stats", "huge side", "group-writable", "symlink"])
def test_an_entry_that_fails_a_check_is_a_miss_and_removed(cache, how):
    _tampered(cache, how)
    assert tr.load("k" * 20, SHAPE, COUNTERS) is None
    assert not list((cache / tr.FOLDER).glob("k*"))  # computed and kept again next time


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=400), side=st.binary(max_size=200))
def test_any_bytes_on_disk_are_a_miss_never_an_error(cache, data, side):
    folder = cache / tr.FOLDER
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    (folder / "h.npy").write_bytes(data)
    (folder / "h.json").write_bytes(side)
    assert tr.load("h", SHAPE, COUNTERS) is None


def test_the_cache_keeps_within_its_bytes_the_least_recently_used_out(cache, monkeypatch):
    one = sum(p.stat().st_size for p in _entry(cache, "a" * 20))
    monkeypatch.setattr(tr, "MAX_BYTES", 3 * one + one // 2)  # room for three entries
    for k, key in enumerate(("a" * 20, "b" * 20, "c" * 20)):
        _entry(cache, key)
        for path in (cache / tr.FOLDER).glob(f"{key}.*"):
            os.utime(path, (1000.0 + k, 1000.0 + k))
    tr.load("a" * 20, SHAPE, COUNTERS)  # used: now the most recent
    _entry(cache, "d" * 20)
    kept = {p.stem for p in (cache / tr.FOLDER).glob("*.json")}
    assert "a" * 20 in kept and "d" * 20 in kept and "b" * 20 not in kept
    assert sum(p.stat().st_size for p in (cache / tr.FOLDER).iterdir()) <= tr.MAX_BYTES


def test_a_cache_folder_writable_by_others_is_not_used(cache):
    _entry(cache)
    os.chmod(cache / tr.FOLDER, 0o777)
    assert tr.load("k" * 20, SHAPE, COUNTERS) is None
    tr.save("z" * 20, np.zeros(SHAPE), dict.fromkeys(COUNTERS, 0))
    assert not (cache / tr.FOLDER / ("z" * 20 + ".json")).exists()


def test_a_killed_writers_temporary_file_is_removed_by_the_next_save(cache):
    import subprocess
    import sys

    _entry(cache)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    leftover = cache / tr.FOLDER / f".tmp-{dead}-abc123_x"
    leftover.write_bytes(b"half an entry")
    mine = cache / tr.FOLDER / f".tmp-{os.getpid()}-being_written"
    mine.write_bytes(b"this process is writing it")
    tr.save("z" * 20, np.zeros(SHAPE), dict.fromkeys(COUNTERS, 0))
    assert not leftover.exists() and mine.exists()
