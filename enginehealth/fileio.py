"""Safe input and output: bounded reads of regular files, and output that replaces only
what enginehealth itself wrote, all at once or not at all.

Reading
-------
:func:`open_regular` and :func:`read_limited` refuse what is not a regular file (a
directory, a FIFO, a character device such as ``/dev/zero``, a socket) *before* reading
from it, so that a hostile path neither blocks for ever nor streams without end, and
bound how much is read.

Output directories (``--out DIR``)
----------------------------------
The output is built in full in a staging directory, then swapped in
(:func:`staged_directory`):

* ``DIR`` does not exist: the staging directory is made beside it and renamed to ``DIR``
  in one atomic rename.
* ``DIR`` exists: the staging directory is made inside it (so only ``DIR`` itself has to
  be writable, not its parent: ``--out .`` works), and each entry of the new output is
  swapped in by renames inside ``DIR``: the old entry is renamed aside (same folder,
  ``.enginehealth-old.*``), the new one moved into place. If any rename fails, every
  step done is undone in reverse order and a :class:`~enginehealth.errors.ConfigError`
  says which path failed and that the previous output is unchanged. The old entries are
  deleted last, once everything new is in place.

Ownership: every run writes ``DIR/.enginehealth-manifest.json`` (:data:`MANIFEST_NAME`),
a JSON object ``{"format": "enginehealth-output/1", "entries": {name: "file" | "dir"}}``
listing what it wrote. A later run replaces an existing entry **only if that manifest
lists it** (with the same kind); anything else of the same name, and everything in a
non-empty ``DIR`` without a manifest, is refused with an error naming the path, before
anything is changed. Entries the previous manifest lists that the new output no longer
has (e.g. the folder of a scenario no longer run) are removed with the old output;
other files in ``DIR`` are never touched. While the swap runs the manifest lists the
old and the new entries together, so even after a crash mid-swap (power loss, ``kill
-9``) the next run may replace everything of either run; leftover ``.enginehealth-*``
entries of such a crash may be deleted by hand. Two runs into the same ``DIR`` take
turns for the swap (an advisory ``flock`` on ``DIR``).

Leftovers of a killed run: the staging directory, the entries renamed aside and the
temporary file of :func:`atomic_file` carry the id of the process that made them
(``.enginehealth-staging.<pid>-<random>``, ``.<DIR name>.enginehealth-staging.<pid>-...``
beside ``DIR``, ``.enginehealth-old.<pid>-<random>.<entry>``, ``.<file>.<pid>-<random>.tmp``).
Every later run into the same ``DIR`` or file first removes those of its own naming
pattern whose process is gone or that are older than :data:`STALE_AFTER_S`
(:func:`remove_stale`); nothing else is touched.

Output files
------------
:func:`atomic_file` writes a temporary file beside the target and renames it onto the
target; an existing target must be a regular file (a FIFO, a device such as
``/dev/null`` or a directory is refused). The file gets the mode a plain ``open()``
would give: that of the file it replaces, else ``0o666`` less the umask.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import stat
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import BinaryIO, TextIO

from enginehealth.errors import ConfigError, EngineHealthError

#: Name of the manifest of what a run wrote, inside the output directory.
MANIFEST_NAME = ".enginehealth-manifest.json"
#: Format tag of the manifest.
MANIFEST_FORMAT = "enginehealth-output/1"
#: Largest manifest read [bytes].
MANIFEST_MAX_BYTES = 1 << 20
#: Prefix of a staging directory inside an existing output directory.
STAGING_PREFIX = ".enginehealth-staging."
#: Prefix of old entries renamed aside during a swap.
ASIDE_PREFIX = ".enginehealth-old."
#: Age [s] after which a leftover staging entry is removed even if its process id is
#: in use (by a later process that reused the id).
STALE_AFTER_S = 3600.0

__all__ = [
    "ASIDE_PREFIX",
    "MANIFEST_FORMAT",
    "MANIFEST_MAX_BYTES",
    "MANIFEST_NAME",
    "STAGING_PREFIX",
    "STALE_AFTER_S",
    "atomic_file",
    "check_output_dir",
    "check_output_file",
    "open_regular",
    "read_limited",
    "read_manifest",
    "remove_stale",
    "staged_directory",
]


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------

def _kind_text(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def open_regular(path: str | Path, what: str,
                 error: type[EngineHealthError] = ConfigError) -> BinaryIO:
    """Open a regular file for binary reading; refuse anything else without blocking.

    Parameters
    ----------
    path : path
        File to open (symbolic links are followed).
    what : str
        What the file is, for messages (e.g. ``"config file"``, ``"record"``).
    error : type
        Package error raised (:class:`ConfigError` or :class:`InputError`).

    Returns
    -------
    file object
        Opened in ``"rb"`` mode; the caller closes it.

    Raises
    ------
    EngineHealthError
        ``error`` for a missing or unreadable path, or one that is a directory, FIFO,
        device or socket (opened non-blocking, so a FIFO never blocks).
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)
                     | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise error(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise error(f"{path}: cannot read {what}: it is {_kind_text(mode)}, "
                        "not a regular file")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_limited(path: str | Path, limit: int, what: str,
                 error: type[EngineHealthError] = ConfigError) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes.

    Raises
    ------
    EngineHealthError
        ``error`` as :func:`open_regular`, or for a file larger than ``limit`` bytes.
    """
    with open_regular(path, what, error) as fh:
        try:
            data = fh.read(limit + 1)
        except OSError as exc:
            raise error(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    if len(data) > limit:
        raise error(f"{path}: {what} is larger than {_size_text(limit)}, the most "
                    "enginehealth reads for it")
    return data


def _size_text(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 and n % (1 << 20) == 0 else f"{n} bytes"


# --------------------------------------------------------------------------------------
# modes
# --------------------------------------------------------------------------------------

def _umask() -> int:
    """The process umask, read without changing it where the system tells it."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    old = os.umask(0o022)  # no /proc: the classic read-and-restore
    os.umask(old)
    return old


# --------------------------------------------------------------------------------------
# output files
# --------------------------------------------------------------------------------------

def check_output_file(path: str | Path, option: str = "--out",
                      follow_links: bool = True) -> Path:
    """Refuse an output file path that :func:`atomic_file` could not replace safely.

    Call it before a long run so that a bad path fails at once.

    Parameters
    ----------
    follow_links : bool
        False for a file the tool names itself: a symbolic link there is not followed
        (it is replaced by the file), so what it points to does not matter.

    Raises
    ------
    ConfigError
        The path is a directory, a FIFO, a device or a socket; or its directory is
        missing or not writable. The message starts with ``option`` and the path.
    """
    path = Path(path)
    try:
        st = path.stat() if follow_links else os.lstat(path)
        if stat.S_ISLNK(st.st_mode):
            st = None  # replaced, never followed
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise ConfigError(f"{option} {path}: cannot inspect it ({exc.strerror or exc})") \
            from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{option} {path}: is a directory; give a file name")
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{option} {path}: is {_kind_text(st.st_mode)}; enginehealth "
                          "replaces only regular files, so give a file name")
    parent = Path(os.path.realpath(path if follow_links else path.parent))
    parent = parent.parent if follow_links else parent
    if not parent.is_dir():
        raise ConfigError(f"{option} {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {path}: directory {parent} is not writable")
    return path


@contextlib.contextmanager
def atomic_file(path: str | Path, follow_links: bool = True) -> Iterator[TextIO]:
    """A text file handle on a temporary file beside ``path``, renamed onto ``path`` when
    the block ends without error and removed otherwise (rows may be streamed into it).

    A symbolic link is followed (the file it points to is replaced, the link kept), as
    for a ``--out FILE`` the user names; with ``follow_links=False`` (files the tool
    names itself inside an output folder, where anyone who can write the folder may
    plant a link) the link itself is replaced and what it points to is never opened,
    written or inspected. The new file has the mode of the file it replaces, or
    ``0o666`` less the umask.

    Raises
    ------
    ConfigError
        As :func:`check_output_file`; or the file cannot be created, written or renamed
        (disk full, permissions), naming the path.
    """
    path = check_output_file(path, follow_links=follow_links)
    real = Path(os.path.realpath(path)) if follow_links \
        else Path(os.path.realpath(path.parent)) / path.name
    try:
        st = real.stat() if follow_links else os.lstat(real)
        mode = stat.S_IMODE(st.st_mode) if stat.S_ISREG(st.st_mode) else 0o666 & ~_umask()
    except OSError:
        mode = 0o666 & ~_umask()
    try:
        remove_stale(real.parent, re.compile(re.escape(f".{real.name}.") + _OWNER + r"\.tmp"),
                     "file")
        fd, tmp = tempfile.mkstemp(dir=real.parent, prefix=f".{real.name}.{os.getpid()}-",
                                   suffix=".tmp")
    except OSError as exc:
        raise ConfigError(f"--out {path}: cannot create a file in {real.parent} "
                          f"({exc.strerror or exc})") from None
    try:
        try:
            os.fchmod(fd, mode)
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
                yield fh
            os.replace(tmp, real)
        except OSError as exc:
            raise ConfigError(f"--out {path}: cannot write the file "
                              f"({exc.strerror or exc}); it was left as it was") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


# --------------------------------------------------------------------------------------
# output directories
# --------------------------------------------------------------------------------------

def _valid_name(name: object) -> bool:
    return (isinstance(name, str) and name not in ("", ".", "..") and "/" not in name
            and "\\" not in name and "\0" not in name and name != MANIFEST_NAME)


def read_manifest(out: str | Path) -> dict[str, str] | None:
    """What the previous run wrote into ``out``: entry name -> ``"file"`` or ``"dir"``.

    Returns
    -------
    dict or None
        None when ``out`` holds no manifest.

    Raises
    ------
    ConfigError
        A manifest that is not a regular file, too large, not JSON or not of
        :data:`MANIFEST_FORMAT` (the directory's contents are then not guessed at).
    """
    path = Path(out) / MANIFEST_NAME
    if not os.path.lexists(path):
        return None
    hint = ("; enginehealth cannot tell what in this directory it wrote: remove "
            f"{MANIFEST_NAME} and what enginehealth wrote, or choose another --out")
    if path.is_symlink():
        raise ConfigError(f"--out {out}: {path} is a symbolic link, not a manifest{hint}")
    raw = read_limited(path, MANIFEST_MAX_BYTES, "output manifest")
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ConfigError(f"--out {out}: {path} is not valid JSON ({exc}){hint}") from None
    entries = data.get("entries") if isinstance(data, dict) else None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT \
            or not isinstance(entries, dict) \
            or not all(_valid_name(k) and v in ("file", "dir") for k, v in entries.items()):
        raise ConfigError(f"--out {out}: {path} is not an enginehealth manifest of format "
                          f"{MANIFEST_FORMAT!r}{hint}")
    return dict(entries)


def _kind(path: Path) -> str | None:
    """``"file"``, ``"dir"`` or ``"other"`` (symlink, device, ...) without following
    links; None when nothing is there."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISDIR(mode):
        return "dir"
    return "other"


def _check_ownership(out: Path, names: Iterable[str], owned: dict[str, str] | None) -> None:
    for name in names:
        target = out / name
        kind = _kind(target)
        if kind is None:
            continue
        if owned is None or name not in owned:
            why = (f"not listed in {out / MANIFEST_NAME}" if owned is not None
                   else f"the directory has no {MANIFEST_NAME}")
            raise ConfigError(
                f"--out {out}: {target} exists and was not written by enginehealth ({why}); "
                "refusing to replace it: move it away or choose another --out")
        if kind != owned[name]:
            raise ConfigError(
                f"--out {out}: {target} was written by enginehealth as a {owned[name]} but "
                f"is now {'a symbolic link or special file' if kind == 'other' else 'a ' + kind}"
                "; refusing to replace it: move it away or choose another --out")


def check_output_dir(out: str | Path, entries: Iterable[str] = ()) -> Path:
    """Refuse an ``--out`` the report could not be written to; call it before a long run.

    Parameters
    ----------
    out : path
        Output directory.
    entries : iterable of str
        Names the run will write into it (e.g. ``summary.csv``, scenario folders), if
        known: each that exists must have been written by enginehealth (module
        docstring).

    Raises
    ------
    ConfigError
        ``out`` is a file; it exists and is not writable; it does not exist and its
        parent is missing or not writable; its manifest is invalid; or one of
        ``entries`` exists and is not enginehealth's.
    """
    out = Path(out)
    if out.is_dir():
        if not os.access(out, os.W_OK | os.X_OK):
            raise ConfigError(f"--out {out}: directory is not writable")
        _check_ownership(out, entries, read_manifest(out))
        return out
    if os.path.lexists(out):
        what = "a dangling symbolic link" if out.is_symlink() and not out.exists() \
            else "not a directory"
        raise ConfigError(f"--out {out}: exists and is {what}")
    parent = out.resolve().parent
    if not parent.is_dir():
        raise ConfigError(f"--out {out}: parent directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {out}: cannot create it: parent directory {parent} is "
                          "not writable")
    return out


def _write_manifest(directory: Path, entries: dict[str, str]) -> None:
    """Write the manifest into ``directory`` by a rename (never half-written)."""
    text = json.dumps({"format": MANIFEST_FORMAT, "entries": dict(sorted(entries.items()))},
                      indent=1) + "\n"
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f"{MANIFEST_NAME}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, directory / MANIFEST_NAME)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _remove(path: Path) -> None:
    """Delete a file or tree the tool owns, making read-only folders of it writable."""
    if _kind(path) != "dir":
        with contextlib.suppress(OSError):
            path.unlink()
        return

    def retry(func: Callable[[str], object], name: str, _exc: object) -> None:
        with contextlib.suppress(OSError):
            os.chmod(os.path.dirname(name), 0o700)
            if os.path.isdir(name) and not os.path.islink(name):
                os.chmod(name, 0o700)
            func(name)

    with contextlib.suppress(OSError):
        os.chmod(path, 0o700)
    if sys.version_info >= (3, 12):
        shutil.rmtree(path, onexc=retry)  # type: ignore[call-arg]
    else:
        shutil.rmtree(path, onerror=retry)


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    """An exclusive advisory lock on ``directory`` (no lock where flock is missing)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    fd = os.open(directory, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _error_text(exc: OSError) -> str:
    where = f" ({exc.filename})" if exc.filename else ""
    return f"{exc.strerror or exc}{where}"


def _swap_into(stage: Path, out: Path, entries: dict[str, str]) -> None:
    """Move the staged ``entries`` into the existing ``out``: all of them or none."""
    with _locked(out):
        owned = read_manifest(out)
        _check_ownership(out, entries, owned)
        stale = sorted(n for n, k in (owned or {}).items()
                       if n not in entries and _kind(out / n) == k)
        token = stage.name.rsplit(".", 1)[-1]
        manifest = out / MANIFEST_NAME
        old_manifest = manifest.read_bytes() if owned is not None else None
        try:
            _write_manifest(out, {**(owned or {}), **entries})
        except OSError as exc:
            raise ConfigError(f"--out {out}: cannot write {manifest}: {_error_text(exc)}; "
                              "the previous output is unchanged") from None
        done: list[tuple[Path, Path]] = []  # renames made, in order: (from, to)
        try:
            for name in sorted(entries) + stale:
                target = out / name
                if _kind(target) is not None:
                    aside = out / f"{ASIDE_PREFIX}{token}.{name}"
                    os.rename(target, aside)
                    done.append((target, aside))
                if name in entries:
                    os.rename(stage / name, target)
                    done.append((stage / name, target))
        except OSError as exc:
            failed = []
            for src, dst in reversed(done):
                try:
                    os.rename(dst, src)
                except OSError:
                    failed.append(str(dst))
            try:
                if old_manifest is None:
                    manifest.unlink()
                else:
                    _restore_bytes(manifest, old_manifest)
            except OSError:
                failed.append(str(manifest))
            state = ("the previous output is unchanged" if not failed else
                     "the previous output could not be fully restored: see "
                     f"{', '.join(failed)}")
            raise ConfigError(f"--out {out}: cannot move the new output into place: "
                              f"{_error_text(exc)}; {state}") from None
        with contextlib.suppress(OSError):
            _write_manifest(out, entries)  # else the manifest still lists old + new
        for _, dst in done:
            if dst.name.startswith(ASIDE_PREFIX):
                _remove(dst)  # best effort: the new output is complete already


#: The owner part of a staging name: ``<pid>-<random>`` (the pid is missing in names of
#: older versions); ``tempfile``'s random part is lower-case letters, digits and ``_``.
_OWNER = r"(?:(?P<pid>[0-9]+)-)?[a-z0-9_]+"


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return pid > 0  # another user's process, or not a process id at all
    return True


def remove_stale(directory: str | Path, pattern: re.Pattern[str],
                 kind: str | None = None) -> list[Path]:
    """Remove leftovers of killed runs from ``directory``: entries whose whole name
    matches ``pattern`` (with a ``pid`` group) and, when ``kind`` is given, are of that
    kind (``"file"`` or ``"dir"``; symbolic links never), whose process is no longer
    running or that are older than :data:`STALE_AFTER_S`. Best effort: what cannot be
    removed stays.

    Returns
    -------
    list of Path
        What was removed.
    """
    directory = Path(directory)
    removed: list[Path] = []
    try:
        names = os.listdir(directory)
    except OSError:
        return removed
    now = time.time()
    for name in names:
        m = pattern.fullmatch(name)
        path = directory / name
        found = _kind(path) if m else None
        if not m or found not in ("file", "dir") or (kind and found != kind):
            continue
        pid = m.groupdict().get("pid")
        if pid is not None and int(pid) == os.getpid():
            continue
        try:
            old = now - os.lstat(path).st_mtime > STALE_AFTER_S
        except OSError:
            continue
        if old or (pid is not None and not _process_alive(int(pid))):
            _remove(path)
            if not os.path.lexists(path):
                removed.append(path)
    return removed


def _restore_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".restore.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _staged_kinds(stage: Path) -> dict[str, str]:
    entries = {}
    for entry in sorted(stage.iterdir()):
        kind = _kind(entry)
        if kind not in ("file", "dir") or not _valid_name(entry.name):
            raise ConfigError(f"--out: the staged output holds {entry}, which is not a "
                              "plain file or folder; nothing was written")
        entries[entry.name] = kind
    return entries


@contextlib.contextmanager
def staged_directory(out: str | Path) -> Iterator[Path]:
    """Yield an empty staging directory; on success its entries are swapped into ``out``.

    How, and what may be replaced, is in the module docstring: all entries of the new
    output appear or none does; an existing entry of ``out`` is replaced only if the
    manifest of a previous enginehealth run lists it; entries that manifest lists and
    the new output lacks are removed; other entries of ``out`` are kept. On any
    exception the staging directory is removed and ``out`` is left as it was.

    Raises
    ------
    ConfigError
        As :func:`check_output_dir`; an entry not written by enginehealth is in the
        way; or the output cannot be written or moved into place (naming the path and
        what failed; the previous output is then unchanged).
    """
    out = check_output_dir(out)
    existed = out.is_dir()
    where = out if existed else out.resolve().parent
    beside = f".{out.name}{STAGING_PREFIX[:-1]}."
    remove_stale(out.resolve().parent, re.compile(re.escape(beside) + _OWNER), "dir")
    if existed:
        remove_stale(out, re.compile(re.escape(STAGING_PREFIX) + _OWNER), "dir")
        with _locked(out):  # not while another run swaps
            remove_stale(out, re.compile(re.escape(ASIDE_PREFIX) + _OWNER + r"\..+"))
    prefix = (STAGING_PREFIX if existed else beside) + f"{os.getpid()}-"
    try:
        stage = Path(tempfile.mkdtemp(dir=where, prefix=prefix))
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create files in {where} "
                          f"({exc.strerror or exc})") from None
    try:
        try:
            yield stage
            entries = _staged_kinds(stage)
            if not existed and not os.path.lexists(out):
                _write_manifest(stage, entries)
                os.chmod(stage, 0o777 & ~_umask())
                try:
                    os.rename(stage, out)
                    return
                except OSError:
                    if not out.is_dir():  # not just created by another process meanwhile
                        raise
                    (stage / MANIFEST_NAME).unlink()
        except OSError as exc:  # disk full, permissions changed under us, ...
            raise ConfigError(f"--out {out}: cannot write the output: {_error_text(exc)}; "
                              "nothing was written") from None
        if not out.is_dir():
            raise ConfigError(f"--out {out}: is no longer a directory; nothing was written")
        try:
            _swap_into(stage, out, entries)
        except OSError as exc:  # before the first rename (those are undone in place)
            raise ConfigError(f"--out {out}: cannot replace the output: {_error_text(exc)}; "
                              "the previous output is unchanged") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
