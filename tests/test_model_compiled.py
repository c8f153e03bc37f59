"""Compiled CasADi functions: same bits as the interpreter, cached, and never required.

Every compiled result is compared with the interpreter's with ``==`` (not a tolerance):
the compiled C performs the same IEEE operations in the same order (no fast-math, no
fused multiply-add), so any difference is a bug in how the code is built.
"""

from __future__ import annotations

import mmap
import os
import stat
import struct
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from enginehealth.model import compiled as comp
from enginehealth.model import simulate as sim
from enginehealth.model.engine import EngineModel
from enginehealth.model.runtime import build_cycle_integrator
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate

SHORT = SimulationSettings(cycles=1, warmup_cycles=1)
needs_compiler = pytest.mark.skipif(comp.find_compiler() is None, reason="no C compiler")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A private, empty cache; compilation on; no in-process Functions kept."""
    directory = tmp_path / "cache"
    monkeypatch.setenv(comp.ENV_CACHE_DIR, str(directory))
    monkeypatch.setenv(comp.ENV_JIT, "1")
    return directory


def _small_function(options: dict) -> ca.Function:
    x = ca.SX.sym("x", 3)
    y = ca.vertcat(ca.sin(x[0]) * ca.exp(x[1]), ca.sqrt(x[2] ** 2 + 1.0) / (1 + x[0] ** 2))
    return ca.Function("small", [x], [y], ["x"], ["y"], options)


class _Counter:
    """``build`` argument that counts compilations (calls with jit options) and
    interpreted builds. Compiling runs ``build`` in a forked child process, so the counts
    live in shared anonymous memory (``MAP_SHARED``: the child's increments are seen)."""

    def __init__(self) -> None:
        self._counts = mmap.mmap(-1, 16)

    def _get(self, slot: int) -> int:
        return struct.unpack_from("q", self._counts, 8 * slot)[0]

    @property
    def compiled(self) -> int:
        return self._get(0)

    @property
    def interpreted(self) -> int:
        return self._get(1)

    def __call__(self, options: dict) -> ca.Function:
        slot = 0 if options.get("jit") else 1
        struct.pack_into("q", self._counts, 8 * slot, self._get(slot) + 1)
        return _small_function(options)


X = np.array([0.3, -1.2, 2.5])


def _value(f: ca.Function) -> np.ndarray:
    return np.array(f(X)).ravel()


@needs_compiler
def test_simulation_is_bit_identical_compiled_and_interpreted(cache, monkeypatch):
    """Every preset, all outputs and the step count equal. piston-fault is the most
    sensitive (slap in rough contact: a changed last bit changes the step sequence)."""
    fast = {name: simulate(s, settings=SHORT) for name, s in PRESETS.items()}
    assert any(cache.glob("engine_cycles-*/function.casadi"))
    assert any(cache.glob("engine_outputs-*/function.casadi"))
    monkeypatch.setenv(comp.ENV_JIT, "0")
    for name, scenario in PRESETS.items():
        slow = simulate(scenario, settings=SHORT)
        assert fast[name].info["steps"] == slow.info["steps"] > 1000, name
        for c in slow.velocity_mm_s:
            assert np.array_equal(fast[name].velocity_mm_s[c], slow.velocity_mm_s[c]), (name, c)
            assert np.array_equal(fast[name].displacement_m[c], slow.displacement_m[c]), (name, c)
        assert np.array_equal(fast[name].pressure_pa, slow.pressure_pa), name


@needs_compiler
def test_second_process_loads_instead_of_compiling(cache):
    counter = _Counter()
    first = comp.compiled("small", "k1", counter)
    entry = next(cache.glob("small-*"))
    assert counter.compiled == 1 and (entry / comp.ENTRY_FILE).is_file()
    assert len(list(entry.glob("*.so"))) == 1 and not list(entry.glob("*.o"))
    again = comp.compiled("small", "k1", counter)  # as a new process would: from disk
    assert counter.compiled == 1 and counter.interpreted == 0
    reference = _small_function({})
    assert np.array_equal(_value(first), _value(reference))
    assert np.array_equal(_value(again), _value(reference))


@needs_compiler
def test_key_decides_the_entry(cache):
    counter = _Counter()
    comp.compiled("small", "k1", counter)
    comp.compiled("small", "k2", counter)
    assert counter.compiled == 2 and len(list(cache.glob("small-*"))) == 2


@needs_compiler
def test_nothing_written_to_the_working_directory(cache, tmp_path, monkeypatch):
    private_tmp = tmp_path / "tmp"  # /tmp is shared with other processes
    private_tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private_tmp))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    comp.compiled("small", "k1", _Counter())
    comp.compiled("small", "k1", _Counter())
    # an integrator's JIT writes its C source to the cwd whatever `directory` says
    build_cycle_integrator(EngineModel(), SimulationSettings(cycles=1, warmup_cycles=0))
    assert list(work.iterdir()) == []
    assert list(private_tmp.iterdir()) == []  # the compile directories are removed


@needs_compiler
def test_corrupt_entry_is_rebuilt(cache):
    counter = _Counter()
    comp.compiled("small", "k1", counter)
    saved = next(cache.glob("small-*")) / comp.ENTRY_FILE
    saved.write_text("not a casadi function")
    with pytest.warns(RuntimeWarning, match=r"small-\w+ failed its check \(function.casadi "
                      "does not match its SHA-256 digest"):
        again = comp.compiled("small", "k1", counter)
    assert counter.compiled == 2
    assert np.array_equal(_value(again), _value(_small_function({})))


_CHILD = """
import sys
sys.path.insert(0, {tests!r})
from test_model_compiled import _Counter, _value, _small_function
from enginehealth.model import compiled as comp
import numpy as np
counter = _Counter()
f = comp.compiled("small", "k1", counter)
assert np.array_equal(_value(f), _value(_small_function({{}})))
print(counter.compiled, counter.interpreted)
"""


def _child(cache: Path) -> str:
    env = {**os.environ, comp.ENV_CACHE_DIR: str(cache), comp.ENV_JIT: "1"}
    code = _CHILD.format(tests=str(Path(__file__).parent))
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=120, check=True)
    return done.stdout.strip()


@needs_compiler
def test_fresh_processes_load_and_rebuild_a_broken_entry(cache):
    """In a new process (no library already mapped): an entry is loaded without
    compiling; an entry whose library was removed is compiled again."""
    comp.compiled("small", "k1", _Counter())
    assert _child(cache) == "0 0"
    for library in cache.glob("small-*/*.so"):
        library.unlink()
    assert _child(cache) == "1 0"
    assert _child(cache) == "0 0"


def test_switched_off_means_interpreted_and_no_cache(cache, monkeypatch):
    monkeypatch.setenv(comp.ENV_JIT, "0")
    counter = _Counter()
    f = comp.compiled("small", "k1", counter)
    assert counter.interpreted == 1 and counter.compiled == 0
    assert not cache.exists()
    assert np.array_equal(_value(f), _value(_small_function({})))


def test_no_compiler_warns_and_interprets(cache, monkeypatch):
    monkeypatch.setattr(comp, "find_compiler", lambda: None)
    counter = _Counter()
    with pytest.warns(RuntimeWarning, match="no C compiler found"):
        f = comp.compiled("small", "k1", counter)
    assert counter.interpreted == 1 and counter.compiled == 0
    assert np.array_equal(_value(f), _value(_small_function({})))


def test_failing_compiler_warns_and_interprets(cache, tmp_path, monkeypatch):
    fake = tmp_path / "fakecc"
    fake.write_text('#!/bin/sh\n[ "$1" = --version ] && { echo "fakecc 1.0"; exit 0; }\n'
                    'echo "fakecc: cannot compile" >&2\nexit 1\n')
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("CC", str(fake))
    comp._compiler_identity.cache_clear()
    counter = _Counter()
    with pytest.warns(RuntimeWarning, match="compiling small with .*fakecc failed"):
        f = comp.compiled("small", "k1", counter)
    assert counter.interpreted == 1
    assert np.array_equal(_value(f), _value(_small_function({})))
    assert not list(cache.glob("small-*/function.casadi"))


@needs_compiler
@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_unwritable_cache_warns_and_interprets(cache, tmp_path, monkeypatch):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    monkeypatch.setenv(comp.ENV_CACHE_DIR, str(locked / "cache"))
    with pytest.warns(RuntimeWarning, match="cannot create the compiled-model cache"):
        f = comp.compiled("small", "k1", _Counter())
    assert np.array_equal(_value(f), _value(_small_function({})))


def test_cache_below_a_file_warns_and_interprets(cache, tmp_path, monkeypatch):
    """Works as root too: no directory can be made below a regular file."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv(comp.ENV_CACHE_DIR, str(blocker / "cache"))
    monkeypatch.setattr(comp, "find_compiler", lambda: "/usr/bin/cc")
    comp._compiler_identity.cache_clear()
    counter = _Counter()
    with pytest.warns(RuntimeWarning, match="cannot create the compiled-model cache"):
        f = comp.compiled("small", "k1", counter)
    assert counter.interpreted == 1
    assert np.array_equal(_value(f), _value(_small_function({})))


@needs_compiler
def test_prune_keeps_the_most_recently_used(cache, monkeypatch):
    """The manifest's time ranks the entries (``_prune``): set it, a older than b, so
    that loading a makes it the most recent whatever the clock's tick (the kernel stamps
    files with a coarse clock: b written and a touched within one tick tied, and the
    test failed now and then when it set the function file's time instead)."""
    monkeypatch.setattr(comp, "MAX_ENTRIES", 2)
    counter = _Counter()
    for i, key in enumerate(("a", "b")):
        comp.compiled("small", key, counter)
        entry = max(cache.glob("small-*"), key=lambda d: (d / comp.ENTRY_FILE).stat().st_mtime)
        os.utime(entry / comp.MANIFEST_FILE, (1000.0 + i, 1000.0 + i))  # a older than b
    comp.compiled("small", "a", counter)  # loaded: a becomes the most recent
    comp.compiled("small", "c", counter)  # third entry: b, the least recent, goes
    assert counter.compiled == 3
    assert len(list(cache.glob("small-*"))) == 2
    comp.compiled("small", "a", counter)
    assert counter.compiled == 3  # a survived
    comp.compiled("small", "b", counter)
    assert counter.compiled == 4  # b was pruned


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(comp.ENV_CACHE_DIR, str(tmp_path / "x"))
    assert comp.cache_dir() == tmp_path / "x"
    monkeypatch.delenv(comp.ENV_CACHE_DIR)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert comp.cache_dir() == tmp_path / "xdg" / "enginehealth"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert comp.cache_dir() == Path.home() / ".cache" / "enginehealth"


def test_user_jit_options_bypass_the_cache(cache):
    settings = SimulationSettings(cycles=1, warmup_cycles=0,
                                  cvodes_options={"jit_options": {"flags": ["-O1"]}})
    build_cycle_integrator(EngineModel(), settings)
    assert not list(cache.glob("engine_cycles-*"))


def test_evaluate_checks_input_sizes():
    f = _small_function({})
    with pytest.raises(ValueError, match="input 'x' has 2 entries, expected 3"):
        sim.evaluate(f, {"x": np.zeros(2)}, "y")
    value, _ = sim.evaluate(f, {"x": X}, "y")
    assert np.array_equal(value.ravel(), _value(f))


def test_warning_given_once(cache, monkeypatch):
    """Python's default action for a RuntimeWarning (what a user's process has) shows
    each message once."""
    monkeypatch.setattr(comp, "find_compiler", lambda: None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        comp.compiled("small", "k1", _Counter())
        comp.compiled("small", "k2", _Counter())
    assert len([w for w in caught if "no C compiler" in str(w.message)]) == 1


@needs_compiler
def test_bad_options_raise_instead_of_blaming_the_compiler(cache):
    """An option CasADi does not know fails the interpreted build as well: that error is
    the user's to see, not a warning about compilation."""
    def build(options: dict) -> ca.Function:
        return _small_function({**options, "no_such_option": 1})

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(RuntimeError, match="no_such_option"):
            comp.compiled("small", "k1", build)
    assert not [w for w in caught if "compiling" in str(w.message)]


def test_solver_statistics_are_per_call():
    """CasADi's own call counters accumulate over buffer evaluations; the statistics a
    SimulationResult reports must describe its own integration."""
    first = simulate(PRESETS["medium-rpm"], settings=SHORT)
    second = simulate(PRESETS["medium-rpm"], settings=SHORT)
    for key in ("steps", "rhs_evals", "jacobian_evals"):
        assert first.info[key] == second.info[key] > 0, key
    assert first.info["jacobian_evals"] < first.info["steps"]


@needs_compiler
def test_stale_sources_are_swept_on_load(cache):
    comp.compiled("small", "k1", _Counter())
    entry = next(cache.glob("small-*"))
    stale, fresh = entry / "jit_tmpSTALE1.c", entry / "jit_tmpFRESH1.c"
    stale_obj, fresh_obj = entry / "stale_build.o", entry / "fresh_build.o"
    for path in (stale, fresh, stale_obj, fresh_obj):
        path.write_text("/* left by a killed process */")
    old = time.time() - 2 * comp.STALE_SOURCE_S
    for path in (stale, stale_obj):
        os.utime(path, (old, old))
    comp.compiled("small", "k1", _Counter())
    assert not stale.exists() and fresh.exists()
    assert not stale_obj.exists() and fresh_obj.exists()  # fresh: a build in progress
