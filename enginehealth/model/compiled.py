"""Compiled CasADi functions, cached on disk, with the same bits as CasADi's interpreter.

CasADi evaluates SX functions in its virtual machine (VM). Just-in-time compilation turns
the same expression graph into C, compiled by the system C compiler, which halves the
cost of a CVODES step and cuts the output evaluation 2x (benchmarks/README.md). The
compiled code performs the same IEEE operations in the same order as the VM, so results
are bit-identical (tested): ``-O2`` without ``-ffast-math``, and ``-ffp-contract=off``
so that no multiply-add is fused where the target has FMA.

Compiling costs ~0.5-1.5 s, so each compiled Function is kept in a cache directory: one
entry per hash of everything that determines it (the caller's fingerprint of the
expressions and options, the CasADi version, the compiler and its flags), holding the
shared library and the Function serialised with a link to it (CasADi's
``jit_serialize='link'``). Later processes load it in ~0.1 s. A loaded integrator
regenerates its C source (~90 kB, ``jit_tmp*.c``) in the entry and CasADi deletes it when
the Function is destroyed; sources left by killed processes are swept after an hour.

Nothing here is required: without a C compiler, with ``ENGINEHEALTH_JIT=0``, or when
compiling fails, the interpreter is used (same numbers, slower) and the reason is given
once as a warning. The cache directory is ``$ENGINEHEALTH_CACHE_DIR``, else
``$XDG_CACHE_HOME/enginehealth``, else ``~/.cache/enginehealth``. The serialised
Function is written to a temporary name and renamed, so a crash or a concurrent process
never leaves an entry that points at a missing or half-written library.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import Any

import casadi as ca

_log = logging.getLogger(__name__)

ENV_JIT = "ENGINEHEALTH_JIT"
ENV_CACHE_DIR = "ENGINEHEALTH_CACHE_DIR"
# IEEE semantics kept: no -ffast-math, no fused multiply-add (the VM rounds each operation)
COMPILER_FLAGS = ("-O2", "-ffp-contract=off")
ENTRY_FILE = "function.casadi"
STALE_SOURCE_S = 3600.0  # a loaded integrator's source older than this has no owner
MAX_ENTRIES = 16  # one per settings and model version in use; an integrator entry is ~11 MB


def jit_enabled() -> bool:
    """False when the user switched compilation off (``ENGINEHEALTH_JIT=0``)."""
    return os.environ.get(ENV_JIT, "1").strip().lower() not in ("0", "false", "no", "off")


def cache_dir() -> Path:
    """Directory of the compiled-function cache (it may not exist yet)."""
    explicit = os.environ.get(ENV_CACHE_DIR)
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "enginehealth"


@cache
def _compiler_identity(compiler: str) -> str | None:
    """First line of ``<compiler> --version``, or None when it does not run."""
    try:
        done = subprocess.run([compiler, "--version"], capture_output=True, text=True,
                              timeout=30, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    lines = done.stdout.strip().splitlines()
    return lines[0] if lines else compiler


def find_compiler() -> str | None:
    """Path of the C compiler (``$CC``, else gcc, else cc), or None."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        path = shutil.which(name) if name else None
        if path and _compiler_identity(path):
            return path
    return None


def fingerprint(*parts: str) -> str:
    """Short stable hash of the given strings (serialised expressions, options ...)."""
    digest = hashlib.sha256()
    for part in parts:
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:20]


_warned: set[str] = set()


def _warn_once(message: str) -> None:
    if message not in _warned:
        _warned.add(message)
        warnings.warn(f"enginehealth: {message}", RuntimeWarning, stacklevel=3)


def _jit_options(compiler: str, directory: Path) -> dict[str, Any]:
    # the library stays in `directory` (cleanup off); CasADi removes its generated C
    return {"jit": True, "compiler": "shell", "jit_serialize": "link", "jit_cleanup": True,
            "jit_options": {"compiler": compiler, "linker": compiler, "cleanup": False,
                            "flags": list(COMPILER_FLAGS), "directory": f"{directory}{os.sep}"}}


@contextmanager
def _private_cwd() -> Iterator[None]:
    """Compile in a fresh temporary working directory, removed afterwards: CasADi writes
    an integrator's generated C to the working directory whatever ``directory`` says.
    Changes the process-wide cwd, so only from the main thread (enginehealth builds its
    Functions before it forks workers)."""
    previous = os.getcwd()
    workdir = tempfile.mkdtemp(prefix="enginehealth-jit-")
    os.chdir(workdir)
    try:
        yield
    finally:
        os.chdir(previous)
        shutil.rmtree(workdir, ignore_errors=True)


def compiled(name: str, key: str, build: Callable[[dict[str, Any]], ca.Function]
             ) -> ca.Function:
    """The Function ``build(options)`` makes, compiled and cached when possible.

    Parameters
    ----------
    name : str
        Readable prefix of the cache entry (letters, digits, ``_``).
    key : str
        Fingerprint of everything ``build`` depends on (see :func:`fingerprint`).
    build : callable
        ``build(extra_options)``: builds the Function with ``extra_options`` merged into
        its CasADi options (``{}`` = interpreted).
    """
    if not jit_enabled():
        return build({})
    compiler = find_compiler()
    if compiler is None:
        _warn_once("no C compiler found (set CC or install gcc); the model runs in CasADi's "
                   "interpreter (same results, about 2x slower)")
        return build({})
    options_text = json.dumps(_jit_options(compiler, Path("<entry>")), sort_keys=True)
    digest = fingerprint(key, ca.__version__, str(_compiler_identity(compiler)), options_text)
    entry = cache_dir() / f"{name}-{digest}"
    saved = entry / ENTRY_FILE
    if saved.is_file():
        try:
            function = ca.Function.load(str(saved))
            os.utime(saved)  # recently used: kept by _prune
            _sweep_sources(entry)
            return function
        except Exception:  # noqa: BLE001 - an unreadable entry (library gone?) is rebuilt
            shutil.rmtree(entry, ignore_errors=True)
    try:
        entry.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _warn_once(f"cannot create the compiled-model cache {entry.parent} ({exc}); set "
                   f"{ENV_CACHE_DIR} to a writable directory; the model runs in CasADi's "
                   "interpreter (same results, about 2x slower)")
        return build({})
    _log.info("compiling %s with %s (first run with these settings; kept in %s)", name,
              compiler, entry.parent)
    try:
        with _private_cwd():
            function = build(_jit_options(compiler, entry))
    except RuntimeError as exc:
        function = build({})  # raises by itself when the options, not the compiler, fail
        _warn_once(f"compiling {name} with {compiler} failed ({_last_line(exc)}); the "
                   "model runs in CasADi's interpreter (same results, about 2x slower)")
        return function
    # object files are only needed until their library is linked; another process may be
    # compiling into the same entry, so only those whose library exists go
    for obj in entry.glob("*.o"):
        if obj.with_suffix(".so").exists():
            obj.unlink(missing_ok=True)
    _save(function, saved)
    _prune(entry.parent)
    return function


def _save(function: ca.Function, path: Path) -> None:
    """Write the serialised ``function`` to ``path`` atomically (temporary name, rename)."""
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        function.save(tmp)
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:
        _warn_once(f"cannot write the compiled-model cache entry {path.parent} ({exc}); "
                   "the next run compiles again")
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _sweep_sources(entry: Path, older_than_s: float = STALE_SOURCE_S) -> None:
    """Remove generated C sources and objects that processes killed before exit (or
    before linking) left in ``entry``."""
    now = time.time()
    for source in [*entry.glob("jit_tmp*.c"), *entry.glob("*.o")]:
        with contextlib.suppress(OSError):
            if now - source.stat().st_mtime > older_than_s:
                source.unlink()


def _prune(directory: Path) -> None:
    """Keep the MAX_ENTRIES most recently used entries (others are rebuilt if needed).

    A process that already loaded a removed entry keeps its mapped library."""
    entries = sorted((d for d in directory.iterdir() if (d / ENTRY_FILE).is_file()),
                     key=_mtime, reverse=True)
    for stale in entries[MAX_ENTRIES:]:
        shutil.rmtree(stale, ignore_errors=True)


def _mtime(entry: Path) -> float:
    try:
        return (entry / ENTRY_FILE).stat().st_mtime
    except OSError:
        return 0.0


def _last_line(exc: Exception) -> str:
    lines = str(exc).strip().splitlines()
    return lines[-1] if lines else type(exc).__name__
