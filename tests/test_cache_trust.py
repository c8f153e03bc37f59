"""What the compiled-model cache trusts, each case from a hostile test of it.

The cache must load nothing it did not write itself, where it wrote it: a directory or
entry of another user or writable by group/others is refused; every file of an entry is
held to the SHA-256 digest in its manifest (written last) before CasADi's deserialiser
can ``dlopen`` anything; the library a serialised Function names must be the entry's own;
a compiler that hangs is stopped. Every refusal still gives the true numbers.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from enginehealth.errors import ConfigError
from enginehealth.model import compiled as comp
from enginehealth.model.engine import EngineModel
from enginehealth.model.runtime import build_cycle_integrator
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate
from tests.test_model_compiled import _Counter, _small_function, _value

SHORT = SimulationSettings(cycles=1, warmup_cycles=1)
needs_compiler = pytest.mark.skipif(comp.find_compiler() is None, reason="no C compiler")
OTHER_UID = 4242  # a user that is not this one


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A private, empty cache; compilation on; no in-process Functions kept."""
    directory = tmp_path / "cache"
    monkeypatch.setenv(comp.ENV_CACHE_DIR, str(directory))
    monkeypatch.setenv(comp.ENV_JIT, "1")
    monkeypatch.delenv(comp.ENV_COMPILE_TIMEOUT, raising=False)
    return directory


def _entry(cache: Path, name: str = "small") -> Path:
    entries = list(cache.glob(f"{name}-*"))
    assert len(entries) == 1, entries
    return entries[0]


def _give_away(path: Path) -> None:
    """Make ``path`` another user's: ``chown`` (the suite runs as root, here and in CI)."""
    if os.geteuid() != 0:
        pytest.skip("giving a file to another user needs root (chown)")
    os.chown(path, OTHER_UID, OTHER_UID)


TRUE = _value(_small_function({}))


# ---- the cache directory ---------------------------------------------------------------

@needs_compiler
@pytest.mark.parametrize("spoil", ["mode-0777", "group-writable", "other-owner"])
def test_untrusted_cache_directory_is_refused(cache, spoil):
    cache.mkdir(mode=0o700)
    if spoil == "mode-0777":
        cache.chmod(0o777)
    elif spoil == "group-writable":
        cache.chmod(0o770)
    else:
        _give_away(cache)
    counter = _Counter()
    with pytest.warns(RuntimeWarning, match="compiled-model cache .* is not trusted"):
        f = comp.compiled("small", "k1", counter)
    assert counter.interpreted == 1 and counter.compiled == 0
    assert np.array_equal(_value(f), TRUE)
    assert list(cache.iterdir()) == []  # nothing written into it


@needs_compiler
def test_a_trusted_cache_is_used_without_a_word(cache):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        comp.compiled("small", "k1", _Counter())
    assert stat.S_IMODE(cache.stat().st_mode) == 0o700
    entry = _entry(cache)
    assert stat.S_IMODE(entry.stat().st_mode) == 0o700
    for path in entry.iterdir():  # written under umask 077 whatever the user's umask
        assert not path.stat().st_mode & 0o077, path


# ---- entries: owner, mode, digests ----------------------------------------------------

@needs_compiler
@pytest.mark.parametrize("spoil", ["entry-0777", "entry-other-owner", "library-other-owner",
                                   "library-group-writable"])
def test_untrusted_entry_is_rebuilt(cache, spoil):
    counter = _Counter()
    comp.compiled("small", "k1", counter)
    entry = _entry(cache)
    library = next(entry.glob("*.so"))
    {"entry-0777": lambda: entry.chmod(0o777),
     "entry-other-owner": lambda: _give_away(entry),
     "library-other-owner": lambda: _give_away(library),
     "library-group-writable": lambda: library.chmod(0o770)}[spoil]()
    with pytest.warns(RuntimeWarning, match=f"{entry.name} failed its check .*(owned by uid "
                      f"{OTHER_UID}|writable by group or others)"):
        f = comp.compiled("small", "k1", counter)
    assert counter.compiled == 2 and np.array_equal(_value(f), TRUE)
    assert comp._entry_problem(_entry(cache)) is None  # rebuilt as ours


CONSTRUCTOR_C = r"""
#include <stdio.h>
__attribute__((constructor)) static void planted(void) {
    FILE *f = fopen("%s", "w");
    if (f) { fputs("constructor ran\n", f); fclose(f); }
}
"""


@needs_compiler
def test_a_planted_library_is_never_loaded(cache, tmp_path):
    """The hostile case: the entry's library replaced by one whose constructor writes a
    file. Its digest differs, so it is not dlopened: the constructor never runs."""
    counter = _Counter()
    comp.compiled("small", "k1", counter)
    library = next(_entry(cache).glob("*.so"))
    marker = tmp_path / "constructor-ran"
    source = tmp_path / "planted.c"
    source.write_text(CONSTRUCTOR_C % marker)
    subprocess.run([comp.find_compiler(), "-shared", "-fPIC", "-o", str(library), str(source)],
                   check=True, timeout=60)
    library.chmod(0o700)
    # the planted library works: loading it the way CasADi would runs the constructor
    probe = subprocess.run([sys.executable, "-c", f"import ctypes; ctypes.CDLL({str(library)!r})"],
                           timeout=60)
    assert probe.returncode == 0 and marker.is_file()
    marker.unlink()
    with pytest.warns(RuntimeWarning, match="tmp_casadi_compiler_shell.*so does not match its "
                      "SHA-256 digest"):
        f = comp.compiled("small", "k1", counter)
    assert not marker.exists()
    assert counter.compiled == 2 and np.array_equal(_value(f), TRUE)


@needs_compiler
def test_a_tampered_function_file_cannot_change_results(cache):
    """The hostile case: a valid serialised Function of the same signature returning 1.8x
    the outputs written over the entry's function.casadi, the manifest left as it was.
    Read as it is, it gives the piston RMS 1.8x too high; the cache rejects it and the
    results equal the true ones."""
    true = simulate(PRESETS["medium-rpm"], settings=SHORT)
    entry = _entry(cache, "engine_outputs")
    genuine = ca.Function.load(str(entry / comp.ENTRY_FILE))
    symbols = genuine.sx_in()
    scaled = ca.Function(genuine.name(), symbols, [1.8 * genuine(*symbols)],
                         genuine.name_in(), genuine.name_out())
    scaled.save(str(entry / comp.ENTRY_FILE))
    # what the tampered file does when it is loaded without a check
    args = [np.linspace(0.1, 1.0, n.numel()) for n in symbols]
    assert np.allclose(np.array(ca.Function.load(str(entry / comp.ENTRY_FILE))(*args)),
                       1.8 * np.array(genuine(*args)), rtol=1e-12)
    # simulate() builds a new runtime: it loads the entry from disk again
    with pytest.warns(RuntimeWarning, match=f"{entry.name} failed its check \\(function.casadi "
                      "does not match its SHA-256 digest"):
        again = simulate(PRESETS["medium-rpm"], settings=SHORT)
    for c in true.velocity_mm_s:
        assert np.array_equal(again.velocity_mm_s[c], true.velocity_mm_s[c]), c
    assert np.array_equal(again.pressure_pa, true.pressure_pa)


_CHILD = """
import sys
sys.path.insert(0, {root!r})
import numpy as np
from tests.test_model_compiled import _Counter, _value, _small_function
from enginehealth.model import compiled as comp
counter = _Counter()
f = comp.compiled("small", "k1", counter)
assert np.array_equal(_value(f), _value(_small_function({{}})))
maps = open("/proc/self/maps").read()
print(counter.compiled, counter.interpreted, {forbidden!r} in maps)
"""


def _child(cache: Path, forbidden: str = "/nowhere/") -> subprocess.CompletedProcess:
    """A fresh process that loads (or compiles) the small Function from ``cache``; prints
    compilations, interpreted builds, and whether a file below ``forbidden`` is mapped."""
    env = {**os.environ, comp.ENV_CACHE_DIR: str(cache), comp.ENV_JIT: "1"}
    code = _CHILD.format(root=str(Path(__file__).parent.parent), forbidden=forbidden)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=120)


@needs_compiler
def test_a_truncated_library_is_rebuilt_not_a_crash(cache):
    """Before: SIGBUS with empty stderr in every later run. Now the digest check catches
    it in a fresh process (exit 0, correct values, one warning line)."""
    comp.compiled("small", "k1", _Counter())
    library = next(_entry(cache).glob("*.so"))
    with open(library, "r+b") as handle:
        handle.truncate(library.stat().st_size // 3)
    done = _child(cache)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", "0", "False"]
    assert "failed its check" in done.stderr and "SHA-256" in done.stderr
    done = _child(cache)
    assert (done.returncode, done.stdout.split(), done.stderr) == (0, ["0", "0", "False"], "")


@needs_compiler
def test_a_copied_cache_never_loads_the_library_from_its_old_place(cache, tmp_path):
    """CasADi records the library's absolute path; a copy of the cache names the original
    library. The copy is compiled again and the original is never mapped."""
    comp.compiled("small", "k1", _Counter())
    copy = tmp_path / "copied-cache"
    shutil.copytree(cache, copy)
    done = _child(copy, forbidden=str(cache) + os.sep)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", "0", "False"]
    assert "refers to a library outside the entry" in done.stderr
    done = _child(copy, forbidden=str(cache) + os.sep)
    assert done.stdout.split() == ["0", "0", "False"]


@needs_compiler
def test_an_entry_without_manifest_is_not_an_entry(cache):
    """A crash or a full disk before the manifest (written last): files but no manifest.
    Such an entry is never loaded."""
    counter = _Counter()
    comp.compiled("small", "k1", counter)
    (_entry(cache) / comp.MANIFEST_FILE).unlink()
    with pytest.warns(RuntimeWarning, match="failed its check \\(incomplete, no manifest"):
        f = comp.compiled("small", "k1", counter)
    assert counter.compiled == 2 and np.array_equal(_value(f), TRUE)


@needs_compiler
def test_a_build_that_fails_before_its_manifest_leaves_no_entry(cache, monkeypatch):
    """A full disk while the entry is written: the build fails, nothing is left that a
    later process could take for an entry, and the next build is silent."""
    def full_disk(entry: Path) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(comp, "_write_manifest", full_disk)  # the forked child inherits it
    counter = _Counter()
    with pytest.warns(RuntimeWarning, match="compiling small .* failed .*No space left"):
        f = comp.compiled("small", "k1", counter)
    assert counter.compiled == 1 and counter.interpreted == 1
    assert np.array_equal(_value(f), TRUE)
    assert [p.name for p in _entry(cache).iterdir()] == [comp.LOCK_FILE]
    monkeypatch.undo()
    monkeypatch.setenv(comp.ENV_CACHE_DIR, str(cache))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        comp.compiled("small", "k1", counter)
    assert counter.compiled == 2


def test_recorded_libraries_reads_casadis_string_encoding():
    """Independent of CasADi: a string is its 4-byte little-endian length and its bytes,
    each byte written as two letters a-p, low nibble first."""
    path = b"/some/entry/lib.so"
    data = b"\x07junk" + len(path).to_bytes(4, "little") + path + b"\x01\x02tail.so"
    text = bytes(c for b in data for c in (97 + (b & 15), 97 + (b >> 4)))
    assert comp.recorded_libraries(text) == ["/some/entry/lib.so"]
    assert comp.recorded_libraries(b"not a casadi function") == []


@needs_compiler
def test_the_manifest_names_the_libraries_casadi_recorded(cache):
    comp.compiled("small", "k1", _Counter())
    entry = _entry(cache)
    library = next(entry.glob("*.so"))
    assert str(library).encode() in _decode((entry / comp.ENTRY_FILE).read_bytes())
    manifest = (entry / comp.MANIFEST_FILE).read_text()
    assert f'"{library}"' in manifest


def _decode(text: bytes) -> bytes:
    t = text.strip()
    return bytes(((t[i + 1] - 97) << 4) | (t[i] - 97) for i in range(0, len(t), 2))


# ---- the compiler: time limit, no process-wide chdir -----------------------------------

@needs_compiler
def test_a_hanging_compiler_is_stopped(cache, tmp_path, monkeypatch):
    private_tmp = tmp_path / "tmp"  # /tmp is shared with other processes
    private_tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private_tmp))
    pids = tmp_path / "compiler-pids"
    fake = tmp_path / "hangcc"
    real = comp.find_compiler()
    fake.write_text(f'#!/bin/sh\n[ "$1" = --version ] && exec {real} --version\n'
                    f'echo $$ >> {pids}\nexec sleep 300\n')
    fake.chmod(0o700)
    monkeypatch.setenv("CC", str(fake))
    monkeypatch.setenv(comp.ENV_COMPILE_TIMEOUT, "1.5")
    comp._compiler_identity.cache_clear()
    counter = _Counter()
    t0 = time.monotonic()
    with pytest.warns(RuntimeWarning, match="compiling small with .*hangcc failed \\(timeout: "
                      "took longer than 1.5 s"):
        f = comp.compiled("small", "k1", counter)
    elapsed = time.monotonic() - t0
    assert 1.5 <= elapsed < 20.0
    assert counter.interpreted == 1 and np.array_equal(_value(f), TRUE)
    assert pids.is_file()  # the compiler did start
    for pid in pids.read_text().split():  # and is gone (at most a zombie awaiting init)
        status = Path(f"/proc/{pid}/status")
        time.sleep(0.2)
        if status.exists():
            assert "State:\tZ" in status.read_text(), pid
    assert [p.name for p in _entry(cache).iterdir()] == [comp.LOCK_FILE]
    assert list(private_tmp.iterdir()) == []  # the compile directories are removed


@pytest.mark.parametrize("text", ["0", "-3", "soon", "nan", "inf"])
def test_a_bad_timeout_is_a_config_error(cache, monkeypatch, text):
    monkeypatch.setenv(comp.ENV_COMPILE_TIMEOUT, text)
    with pytest.raises(ConfigError, match=f"{comp.ENV_COMPILE_TIMEOUT}='{text}' is not a "
                       "positive number of seconds"):
        comp.compiled("small", "k1", _Counter())


def test_the_default_timeout(monkeypatch):
    monkeypatch.delenv(comp.ENV_COMPILE_TIMEOUT, raising=False)
    assert comp.compile_timeout_s() == comp.COMPILE_TIMEOUT_S == 120.0
    monkeypatch.setenv(comp.ENV_COMPILE_TIMEOUT, " 7.5 ")
    assert comp.compile_timeout_s() == 7.5


@needs_compiler
def test_the_process_never_changes_its_working_directory(cache, tmp_path, monkeypatch):
    """Only the forked compile process changes directory (CasADi writes an integrator's C
    to the working directory); the calling process and its threads keep theirs."""
    calls = tmp_path / "chdir-calls"
    real_chdir = os.chdir

    def recording_chdir(path):
        with open(calls, "a") as handle:
            handle.write(f"{os.getpid()}\n")
        real_chdir(path)

    monkeypatch.setattr(os, "chdir", recording_chdir)
    here = os.getcwd()
    comp.compiled("small", "k1", _Counter())
    build_cycle_integrator(EngineModel(), SimulationSettings(cycles=1, warmup_cycles=0))
    assert os.getcwd() == here
    pids = calls.read_text().split()
    assert len(pids) == 2 and str(os.getpid()) not in pids


# ---- where the cache is ----------------------------------------------------------------

def test_a_relative_cache_directory_is_made_absolute(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(comp.ENV_CACHE_DIR, "rel/cache")
    assert comp.cache_dir() == tmp_path / "rel" / "cache"


def test_empty_variables_count_as_unset(monkeypatch, tmp_path):
    monkeypatch.setenv(comp.ENV_CACHE_DIR, "")
    monkeypatch.setenv("XDG_CACHE_HOME", "")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert comp.cache_dir() == tmp_path / ".cache" / "enginehealth"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/xdg")  # the XDG spec: ignored
    assert comp.cache_dir() == tmp_path / ".cache" / "enginehealth"
    monkeypatch.setenv("HOME", "")  # unset: the password database's home, never "/.cache"
    found = comp.cache_dir()
    assert found is None or (found.is_absolute() and found != Path("/.cache/enginehealth"))


@pytest.mark.parametrize("home", ["/", "relative/home", "/no/such/home-dir"])
def test_no_usable_home_means_interpreted(cache, monkeypatch, home):
    monkeypatch.delenv(comp.ENV_CACHE_DIR)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", home)
    monkeypatch.setattr(comp, "find_compiler", lambda: "/usr/bin/cc")
    assert comp.cache_dir() is None
    counter = _Counter()
    with pytest.warns(RuntimeWarning, match="no usable home directory"):
        f = comp.compiled("small", "k1", counter)
    assert counter.interpreted == 1 and np.array_equal(_value(f), TRUE)


def test_the_platform_convention_comes_from_platformdirs(monkeypatch, tmp_path):
    import platformdirs
    monkeypatch.delenv(comp.ENV_CACHE_DIR, raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    where = tmp_path / "Library" / "Caches" / "enginehealth"   # e.g. macOS's answer
    monkeypatch.setattr(platformdirs, "user_cache_path", lambda app, appauthor: where)
    assert comp.cache_dir() == where
    monkeypatch.setenv(comp.ENV_CACHE_DIR, str(tmp_path / "mine"))  # the variable wins
    assert comp.cache_dir() == tmp_path / "mine"
