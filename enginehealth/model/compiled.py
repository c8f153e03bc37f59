"""Compiled CasADi functions, cached on disk, with the same bits as CasADi's interpreter.

CasADi evaluates SX functions in its virtual machine (VM). Just-in-time compilation turns
the same expression graph into C, compiled by the system C compiler, which halves the
cost of a CVODES step and cuts the output evaluation 2x (benchmarks/README.md). The
compiled code performs the same IEEE operations in the same order as the VM, so results
are bit-identical (tested): ``-O2`` without ``-ffast-math``, and ``-ffp-contract=off``
so that no multiply-add is fused where the target has FMA.

Compiling costs ~0.2-1 s, so each compiled Function is kept in a cache directory: one
entry per hash of everything that determines it (the caller's fingerprint of the
expressions and options, the CasADi version, the compiler and its flags, the entry
format), holding the shared library, the Function serialised with a link to it (CasADi's
``jit_serialize='link'``) and a manifest. Later processes load it in ~0.1 s.

Compiling runs in a forked child process: it alone changes its working directory (CasADi
writes an integrator's generated C to the working directory; the child's is a fresh
temporary directory, removed afterwards), it runs under a time limit
(:data:`COMPILE_TIMEOUT_S`, ``$ENGINEHEALTH_COMPILE_TIMEOUT_S``; on expiry the child and
the compiler it started are killed as one process group) and a crash in the compiler or
CasADi cannot take the tool down. The parent then loads the entry like any later process.

What the cache trusts (checked before anything is loaded, i.e. before CasADi's
deserialiser ``dlopen``\\ s a library):

* the cache directory and each entry: a real directory owned by the current user and not
  writable by group or others; otherwise the cache is refused (one warning, interpreter);
  an entry that fails is removed and compiled again when the cache directory itself passes;
* the manifest ``manifest.json`` of the entry, written last (temporary name, ``fsync``,
  rename, ``fsync`` of the directory) by the process that compiled it: every file it lists
  must be a regular file of the current user, not writable by group or others, with the
  listed SHA-256 digest; no manifest (a crash or a full disk before the end) means no
  entry;
* the library the serialised Function refers to: CasADi records its absolute path. The
  process that compiled the entry lists every library path recorded in ``function.casadi``
  (:func:`recorded_libraries`) in the manifest; the digest holds the file to that list,
  and each path must be the entry's own library (a moved or copied entry names its old
  place and is compiled again).

Manifest format (JSON, one object)::

    {"format": "enginehealth-compiled-1",
     "function": "function.casadi",
     "libraries": ["tmp_casadi_compiler_shellXXXXXX.so"],
     "recorded": ["/abs/path/of/the/entry/tmp_casadi_compiler_shellXXXXXX.so"],
     "files": {"function.casadi": "<sha256 hex>",
               "tmp_casadi_compiler_shellXXXXXX.so": "<sha256 hex>"}}

File names are plain names inside the entry. Besides these, an entry holds ``.lock``
(``flock``: shared while loading, exclusive while compiling, so concurrent processes
never see a half-built entry) and C sources a loaded integrator regenerates
(``jit_tmp*.c``, deleted by CasADi when the Function is destroyed; sources left by killed
processes are swept after an hour).

Nothing here is required: without a C compiler, with ``ENGINEHEALTH_JIT=0``, when the
cache is not trusted, or when compiling fails or times out, the interpreter is used (same
numbers, slower) and the reason is given as a warning, once per reason and process
(Python's own ``warnings`` registry: every warning is issued from one place, and the
default action shows a message once per place). The cache directory is
``$ENGINEHEALTH_CACHE_DIR`` (a relative path is taken relative to the working directory
at lookup), else the platform's user cache directory through ``platformdirs``
(``$XDG_CACHE_HOME/enginehealth`` if absolute, else ``~/.cache/enginehealth`` on Linux);
empty variables count as unset; with no usable home directory (not absolute, missing, or
``/``) there is no cache and the interpreter is used.
"""

from __future__ import annotations

import contextlib
import fcntl
import gc
import hashlib
import json
import logging
import os
import pwd
import select
import shutil
import signal
import stat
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
import numpy as np

from enginehealth.errors import ConfigError
from enginehealth.parallel import signals_deferred

_log = logging.getLogger(__name__)

ENV_JIT = "ENGINEHEALTH_JIT"
ENV_CACHE_DIR = "ENGINEHEALTH_CACHE_DIR"
ENV_COMPILE_TIMEOUT = "ENGINEHEALTH_COMPILE_TIMEOUT_S"
#: Application name of the platform's cache directory (:func:`cache_dir`).
CACHE_APP_NAME = "enginehealth"
# IEEE semantics kept: no -ffast-math, no fused multiply-add (the VM rounds each operation)
COMPILER_FLAGS = ("-O2", "-ffp-contract=off")
ENTRY_FILE = "function.casadi"
MANIFEST_FILE = "manifest.json"
LOCK_FILE = ".lock"
MANIFEST_FORMAT = "enginehealth-compiled-1"  # part of every entry's hash
LIBRARY_SUFFIXES = (".so", ".dylib", ".dll")
#: Time limit of one compilation [s]: generating the C, compiling, linking and saving.
#: The engine integrator takes ~1 s on a 2-core Xeon; a limit 100x that only stops a
#: compiler that hangs.
COMPILE_TIMEOUT_S = 120.0
STALE_SOURCE_S = 3600.0  # a loaded integrator's source older than this has no owner
MAX_ENTRIES = 16  # one per integrator settings and model version in use; ~1.4 MB each (one cycle)
_MAX_MANIFEST_BYTES = 65536
_INTERPRETED = "the model runs in CasADi's interpreter (same results, about 2x slower)"


def jit_enabled() -> bool:
    """False when the user switched compilation off (``ENGINEHEALTH_JIT=0``)."""
    return os.environ.get(ENV_JIT, "1").strip().lower() not in ("0", "false", "no", "off")


def compile_timeout_s() -> float:
    """Time limit of one compilation [s]: ``$ENGINEHEALTH_COMPILE_TIMEOUT_S`` or
    :data:`COMPILE_TIMEOUT_S`.

    Raises
    ------
    ConfigError
        When the variable is set but is not a positive, finite number of seconds.
    """
    text = os.environ.get(ENV_COMPILE_TIMEOUT, "").strip()
    if not text:
        return COMPILE_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0.0):
        raise ConfigError(f"{ENV_COMPILE_TIMEOUT}={text!r} is not a positive number of "
                          f"seconds (default {COMPILE_TIMEOUT_S:g})")
    return value


def _home() -> Path | None:
    """The user's home directory if usable: ``$HOME`` (empty = unset), else the password
    database; None when it is not absolute, not a directory, or ``/``."""
    home = os.environ.get("HOME", "").strip()
    if not home:
        try:
            home = pwd.getpwuid(os.getuid()).pw_dir
        except KeyError:
            return None
    path = Path(home)
    if not path.is_absolute() or not path.is_dir() or path == Path(path.anchor):
        return None
    return path


def cache_dir() -> Path | None:
    """Directory of the compiled-function cache (it may not exist yet), always absolute;
    None when no cache can be placed (no usable home directory and no explicit choice).

    ``$ENGINEHEALTH_CACHE_DIR`` first; else the platform's user cache directory
    (``platformdirs.user_cache_path``: ``$XDG_CACHE_HOME/enginehealth`` or
    ``~/.cache/enginehealth`` on Linux, ``~/Library/Caches/enginehealth`` on macOS,
    ``%LOCALAPPDATA%\\enginehealth\\Cache`` on Windows); without an absolute
    ``$XDG_CACHE_HOME`` the home directory must be usable (absolute, a directory, not
    ``/``); a relative ``$XDG_CACHE_HOME`` is ignored, as the XDG specification says.
    """
    explicit = os.environ.get(ENV_CACHE_DIR, "").strip()
    if explicit:
        return Path(os.path.abspath(explicit))
    import platformdirs  # imported here: only a first compile or load needs it

    found = platformdirs.user_cache_path(CACHE_APP_NAME, appauthor=False)
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    explicit_xdg = bool(xdg) and os.path.isabs(xdg) and found.is_relative_to(xdg)
    if explicit_xdg:
        return found
    home = _home()
    if home is None:
        return None
    return found if found.is_absolute() else home / ".cache" / CACHE_APP_NAME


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


def _warn(message: str) -> None:
    # one place for every warning: Python's default action shows each message once
    warnings.warn(f"enginehealth: {message}", RuntimeWarning, stacklevel=1)


def _jit_options(compiler: str, directory: Path) -> dict[str, Any]:
    # the library stays in `directory` (cleanup off); CasADi removes its generated C
    return {"jit": True, "compiler": "shell", "jit_serialize": "link", "jit_cleanup": True,
            "jit_options": {"compiler": compiler, "linker": compiler, "cleanup": False,
                            "flags": list(COMPILER_FLAGS), "directory": f"{directory}{os.sep}"}}


def trust_problem(path: Path, directory: bool) -> str | None:
    """Why ``path`` is not to be trusted (None: it is): it must be a real directory
    (``directory``) or regular file, owned by the current user, not writable by group or
    others."""
    try:
        info = os.lstat(path)
    except OSError as exc:
        return f"{path.name}: {exc.strerror or exc}"
    kind_ok = stat.S_ISDIR(info.st_mode) if directory else stat.S_ISREG(info.st_mode)
    if not kind_ok:
        return f"{path.name} is not a {'directory' if directory else 'regular file'}"
    if info.st_uid != os.getuid():
        return f"{path.name} is owned by uid {info.st_uid}, not by this user ({os.getuid()})"
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return (f"{path.name} is writable by group or others "
                f"(mode {stat.S_IMODE(info.st_mode):04o})")
    return None


def cache_root(warn: bool = True) -> Path | None:
    """The cache directory, created (mode 0700) and checked; None (warned, unless
    ``warn`` is false) when there is none or it is not trusted."""
    say = _warn if warn else (lambda message: None)
    directory = cache_dir()
    if directory is None:
        say(f"no usable home directory (HOME={os.environ.get('HOME', '')!r}) for the "
            f"compiled-model cache; set {ENV_CACHE_DIR}; {_INTERPRETED}")
        return None
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        root = Path(os.path.realpath(directory))
    except OSError as exc:
        say(f"cannot create the compiled-model cache {directory} ({exc}); set "
            f"{ENV_CACHE_DIR} to a writable directory; {_INTERPRETED}")
        return None
    problem = trust_problem(root, directory=True)
    if problem:
        say(f"the compiled-model cache {root} is not trusted ({problem}); use a directory "
            f"of your own (chmod go-w, or set {ENV_CACHE_DIR}); {_INTERPRETED}")
        return None
    return root


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _decode_serialised(text: bytes) -> bytes | None:
    """Bytes of (part of) a file CasADi's ``Function.save`` wrote: each byte as two letters
    ``a``-``p``, low nibble first; None when ``text`` is not in that form."""
    letters = np.frombuffer(text, dtype=np.uint8)
    if letters.size % 2 or (letters.size and (letters.min() < 97 or letters.max() > 112)):
        return None
    nibbles = letters - np.uint8(97)
    return ((nibbles[1::2] << np.uint8(4)) | nibbles[0::2]).astype(np.uint8).tobytes()


def _encode_serialised(data: bytes) -> bytes:
    return bytes(c for byte in data for c in (97 + (byte & 15), 97 + (byte >> 4)))


def recorded_libraries(serialised: bytes) -> list[str]:
    """Library paths recorded in the contents of a file CasADi's ``Function.save`` wrote.

    CasADi serialises a string as its length (4 bytes, little-endian) and its bytes; every
    such string that ends in a shared-library suffix (:data:`LIBRARY_SUFFIXES`, at most
    4096 bytes long) is returned, in order. Only the neighbourhood of each suffix is
    decoded (a serialised one-cycle integrator is ~1.4 MB, most of it its grid).
    """
    found: list[tuple[int, str]] = []
    for suffix in LIBRARY_SUFFIXES:
        pattern = _encode_serialised(suffix.encode())
        at = serialised.find(pattern)
        while at >= 0:
            if at % 2 == 0:
                end = (at + len(pattern)) // 2  # byte offset just after the suffix
                low = max(0, end - 4096 - 4)
                data = _decode_serialised(serialised[2 * low:2 * end])
                path = None if data is None else _length_prefixed_tail(data)
                if path is not None:
                    found.append((end, path))
            at = serialised.find(pattern, at + 1)
    return [path for _, path in sorted(found)]


def _length_prefixed_tail(data: bytes) -> str | None:
    """The printable string that ends ``data`` and is preceded by its 4-byte length."""
    start = len(data)
    while start > 0 and 0x20 <= data[start - 1] < 0x7f:
        start -= 1
    for s in range(max(start, 4), len(data)):
        if int.from_bytes(data[s - 4:s], "little") == len(data) - s:
            return data[s:].decode("ascii")
    return None


def _plain_name(name: Any) -> bool:
    return (isinstance(name, str) and bool(name) and name == os.path.basename(name)
            and not name.startswith(".") and "\0" not in name)


def _entry_problem(entry: Path) -> str | None:
    """Why the entry cannot be loaded (None: it can); ``"absent"`` for an entry with no
    manifest and nothing but what a loaded or fresh entry holds besides it."""
    problem = trust_problem(entry, directory=True)
    if problem:
        return problem
    manifest_path = entry / MANIFEST_FILE
    if not os.path.lexists(manifest_path):
        left = [p.name for p in entry.iterdir()
                if p.name != LOCK_FILE and not p.name.startswith("jit_tmp")]
        return f"incomplete, no manifest ({', '.join(sorted(left))})" if left else "absent"
    problem = trust_problem(manifest_path, directory=False)
    if problem:
        return problem
    try:
        with open(manifest_path, "rb") as handle:
            manifest = json.loads(handle.read(_MAX_MANIFEST_BYTES + 1))
        files = manifest["files"]
        libraries = manifest["libraries"]
        recorded = manifest["recorded"]
        ok = (manifest["format"] == MANIFEST_FORMAT and manifest["function"] == ENTRY_FILE
              and isinstance(files, dict) and ENTRY_FILE in files and isinstance(libraries, list)
              and libraries and all(_plain_name(n) for n in files)
              and all(n in files and n.endswith(LIBRARY_SUFFIXES) for n in libraries)
              and isinstance(recorded, list) and all(isinstance(p, str) for p in recorded))
    except (OSError, ValueError, KeyError, TypeError):
        ok = False
    if not ok:
        return f"{MANIFEST_FILE} is not a manifest of format {MANIFEST_FORMAT}"
    for name, digest in files.items():
        path = entry / name
        problem = trust_problem(path, directory=False)
        if problem:
            return problem
        try:
            data = path.read_bytes()
        except OSError as exc:
            return f"{name}: {exc.strerror or exc}"
        if _sha256(data) != digest:
            return f"{name} does not match its SHA-256 digest in {MANIFEST_FILE}"
    # the digest holds function.casadi to what it was when the manifest was written, and
    # its writer listed the library paths CasADi recorded in it (recorded_libraries)
    allowed = {str(entry / name) for name in libraries}
    if not recorded:
        return f"{ENTRY_FILE} names no library"
    outside = [p for p in recorded if p not in allowed]
    if outside:
        return f"{ENTRY_FILE} refers to a library outside the entry ({outside[0]})"
    return None


def _write_manifest(entry: Path) -> None:
    """Digest the saved Function and the libraries it refers to, then write the manifest
    (all files synced first; temporary name, sync, rename, sync of the directory)."""
    data = (entry / ENTRY_FILE).read_bytes()
    recorded = recorded_libraries(data)
    inside = [p for p in recorded if os.path.dirname(p) == str(entry) and os.path.isfile(p)]
    if not recorded or len(inside) != len(recorded):
        raise RuntimeError(f"the serialised Function refers to libraries {recorded} that are "
                           f"not in the entry {entry}")
    libraries = sorted({os.path.basename(p) for p in inside})
    files = {ENTRY_FILE: _sha256(data)}
    for name in libraries:
        files[name] = _sha256((entry / name).read_bytes())
    for name in files:
        with open(entry / name, "rb") as handle:
            os.fsync(handle.fileno())
    text = json.dumps({"format": MANIFEST_FORMAT, "function": ENTRY_FILE,
                       "libraries": libraries, "recorded": recorded, "files": files},
                      indent=1, sort_keys=True)
    fd, tmp = tempfile.mkstemp(prefix=MANIFEST_FILE + ".", suffix=".tmp", dir=entry)
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text + "\n")
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, entry / MANIFEST_FILE)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    directory_fd = os.open(entry, os.O_RDONLY)
    try:
        os.fsync(directory_fd)
    finally:
        os.close(directory_fd)


@contextmanager
def _locked(entry: Path, exclusive: bool) -> Iterator[None]:
    """``flock`` of the entry's lock file: shared to load, exclusive to compile."""
    fd = os.open(entry / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # releases the lock


def _clear(entry: Path) -> None:
    """Remove what a failed or old build left (manifest first), keeping the lock and the
    fresh sources of integrators other processes have loaded."""
    with contextlib.suppress(OSError):
        (entry / MANIFEST_FILE).unlink()
    now = time.time()
    for path in entry.iterdir():
        if path.name == MANIFEST_FILE or path.name == LOCK_FILE:
            continue
        with contextlib.suppress(OSError):
            if path.name.startswith("jit_tmp") and now - path.lstat().st_mtime < STALE_SOURCE_S:
                continue
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink()


def _load(entry: Path) -> tuple[ca.Function | None, str | None]:
    """The entry's Function after its checks (None and why not)."""
    problem = _entry_problem(entry)
    if problem:
        return None, problem
    try:
        # signals held while CasADi loads: it polls for Ctrl-C inside and turns the
        # handler's exception into a RuntimeError, which would read here as a bad entry
        # (the interrupt lost, the entry compiled again); held, it lands after the load
        with signals_deferred():
            function = ca.Function.load(str(entry / ENTRY_FILE))
    except RuntimeError as exc:
        return None, f"CasADi cannot load it ({_last_line(exc)})"
    with contextlib.suppress(OSError):
        os.utime(entry / MANIFEST_FILE)  # recently used: kept by _prune
    _sweep_sources(entry)
    return function, None


def _build_in_child(entry: Path, compiler: str,
                    build: Callable[[dict[str, Any]], ca.Function],
                    timeout_s: float) -> str | None:
    """Compile ``build``'s Function into ``entry`` in a forked child process, in a fresh
    temporary working directory, within ``timeout_s``; write its manifest. None on
    success, else why it failed (child and compiler killed on timeout, directory
    removed)."""
    workdir = tempfile.mkdtemp(prefix="enginehealth-jit-")
    sources_before = set(entry.glob("jit_tmp*.c"))  # of integrators others have loaded
    read_fd, write_fd = os.pipe()  # neither is inherited by the compiler (close-on-exec)
    try:
        pid = os.fork()
    except OSError as exc:
        os.close(read_fd)
        os.close(write_fd)
        shutil.rmtree(workdir, ignore_errors=True)
        return f"cannot start a compile process ({exc})"
    if pid == 0:  # the child: never returns
        status = 1
        try:
            os.close(read_fd)
            os.setpgid(0, 0)
            os.umask(0o077)
            os.chdir(workdir)
            log = os.open("compile.log", os.O_WRONLY | os.O_CREAT, 0o600)
            os.dup2(log, 1)
            os.dup2(log, 2)
            function = build(_jit_options(compiler, entry))
            for obj in entry.glob("*.o"):  # only needed until the library is linked
                obj.unlink()
            function.save(str(entry / ENTRY_FILE))
            del function  # CasADi removes the C it generated
            gc.collect()
            for source in set(entry.glob("jit_tmp*.c")) - sources_before:
                source.unlink(missing_ok=True)
            _write_manifest(entry)
            status = 0
        except BaseException as exc:  # noqa: BLE001 - reported to the parent
            with contextlib.suppress(BaseException):
                text = _last_line(exc)
                if not isinstance(exc, RuntimeError):
                    text = f"{type(exc).__name__}: {text}"
                os.write(write_fd, text[:4000].encode())
        finally:
            os._exit(status)
    os.close(write_fd)
    with contextlib.suppress(OSError):
        os.setpgid(pid, pid)  # also from here: no window before the child sets it
    deadline = time.monotonic() + timeout_s
    message = b""
    finished = False
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([read_fd], [], [], left)[0]:
                break
            chunk = os.read(read_fd, 4096)
            if not chunk:  # the child exited
                finished = True
                break
            message += chunk
    finally:
        if not finished:
            with contextlib.suppress(OSError):
                os.killpg(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        if finished:  # a compiler the child left behind goes with it
            with contextlib.suppress(OSError):
                os.killpg(pid, signal.SIGKILL)
        os.close(read_fd)
        shutil.rmtree(workdir, ignore_errors=True)
    if not finished or os.waitstatus_to_exitcode(status) != 0:
        for source in set(entry.glob("jit_tmp*.c")) - sources_before:
            source.unlink(missing_ok=True)
    if not finished:
        _clear(entry)
        return (f"timeout: took longer than {timeout_s:g} s (set {ENV_COMPILE_TIMEOUT} to "
                "allow more)")
    if os.waitstatus_to_exitcode(status) != 0:
        _clear(entry)
        text = message.decode(errors="replace").strip()
        return text or f"the compile process ended with status {os.waitstatus_to_exitcode(status)}"
    return None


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
        its CasADi options (``{}`` = interpreted). Called in a forked child process to
        compile; it must not depend on state the parent changes meanwhile.

    Returns
    -------
    casadi.Function
        Loaded from a checked cache entry (compiled first if needed), else interpreted.

    Raises
    ------
    ConfigError
        When ``$ENGINEHEALTH_COMPILE_TIMEOUT_S`` is not a positive number.
    """
    if not jit_enabled():
        return build({})
    timeout_s = compile_timeout_s()
    compiler = find_compiler()
    if compiler is None:
        _warn(f"no C compiler found (set CC or install gcc); {_INTERPRETED}")
        return build({})
    if not hasattr(os, "fork"):
        _warn(f"compiling needs os.fork, which this platform lacks; {_INTERPRETED}")
        return build({})
    root = cache_root()
    if root is None:
        return build({})
    options_text = json.dumps(_jit_options(compiler, Path("<entry>")), sort_keys=True)
    digest = fingerprint(key, ca.__version__, str(_compiler_identity(compiler)), options_text,
                         MANIFEST_FORMAT)
    entry = root / f"{name}-{digest}"
    try:
        entry.mkdir(mode=0o700, exist_ok=True)
        problem = trust_problem(entry, directory=True)
        if problem:  # the cache directory is ours, so the entry can go
            _warn(f"compiled-model cache entry {entry} failed its check ({problem}); "
                  "compiling it again")
            shutil.rmtree(entry)
            entry.mkdir(mode=0o700)
        with _locked(entry, exclusive=False):
            function, problem = _load(entry)
        if function is not None:
            return function
        with _locked(entry, exclusive=True):
            function, problem = _load(entry)  # another process may have compiled it
            if function is not None:
                return function
            if problem != "absent":
                _warn(f"compiled-model cache entry {entry} failed its check ({problem}); "
                      "compiling it again")
            _clear(entry)
            _log.info("compiling %s with %s (first run with these settings; kept in %s)",
                      name, compiler, root)
            failure = _build_in_child(entry, compiler, build, timeout_s)
            if failure is None:
                function, problem = _load(entry)
                if function is None:
                    failure = f"the new entry {entry} failed its check ({problem})"
    except OSError as exc:
        _warn(f"cannot use the compiled-model cache entry {entry} ({exc}); {_INTERPRETED}")
        return build({})
    if function is None:
        function = build({})  # raises by itself when the options, not the compiler, fail
        _warn(f"compiling {name} with {compiler} failed ({failure}); {_INTERPRETED}")
        return function
    _prune(root)
    return function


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

    Entries are ranked by their manifest's time (touched at every load), entries without
    one by the directory's. A process that already loaded a removed entry keeps its
    mapped library."""
    entries = sorted((d for d in directory.iterdir() if d.is_dir() and not d.is_symlink()
                      and "-" in d.name), key=_mtime, reverse=True)
    for stale in entries[MAX_ENTRIES:]:
        shutil.rmtree(stale, ignore_errors=True)


def _mtime(entry: Path) -> float:
    for path in (entry / MANIFEST_FILE, entry):
        with contextlib.suppress(OSError):
            return path.stat().st_mtime
    return 0.0


def _last_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return lines[-1] if lines else type(exc).__name__
