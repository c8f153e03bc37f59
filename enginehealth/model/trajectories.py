"""The model's trajectories kept on disk: a simulation run before is read, not run again.

Every judgement of a record simulates the model: its healthy baseline at the record's
speed, the fault-signature library, the fault-size library (about 20 runs and 8 s of
CVODES for one record on a 2-core machine). For one engine these are the same runs
day after day: the same speeds, parameters and settings. The integration's result, the
scaled states at every sample (:func:`enginehealth.model.simulate.integrate_cycles`), is
a pure function of the compiled model, the integrator settings, the run length, the
parameter vector and the initial state, and the integrator is deterministic (compiled
and interpreted give the same bits), so it is kept on disk under a hash of exactly
those and read back bit for bit: the reports made from it are byte-identical.

Where: ``trajectories/`` in the compiled-model cache directory
(:func:`enginehealth.model.compiled.cache_root`: ``$ENGINEHEALTH_CACHE_DIR`` or the
user's cache; private, owned by the user, checked before use), at most
:data:`MAX_BYTES`, the least recently used entries removed first.
``$ENGINEHEALTH_TRAJECTORY_CACHE=0`` turns it off (every run integrates).

What is loaded is checked before it is trusted: a regular file owned by this user and
writable by no one else, a ``.npy`` of float64 (no pickles) whose shape is the one the
key implies, finite values, and a side file whose key echoes the file's name; anything
else is a miss, removed and computed again. An entry is written to a temporary file and
renamed into place (a reader sees a whole entry or none), the side file last.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from enginehealth.fileio import remove_stale
from enginehealth.model.compiled import cache_root, fingerprint, jit_enabled, trust_problem

#: Environment variable: ``0`` turns the trajectory cache off.
ENV_TRAJECTORY_CACHE = "ENGINEHEALTH_TRAJECTORY_CACHE"
#: Folder of the entries inside the cache directory.
FOLDER = "trajectories"
#: Part of every key: bump when what an entry holds changes.
FORMAT = "enginehealth-trajectory-1"
#: Most bytes kept (a report's 5 presets and 12 signature runs: ~60 MB).
MAX_BYTES = 1 << 30
#: Largest side file read [bytes].
_MAX_SIDE_BYTES = 4096
#: A file being written (:func:`_replace`): process id, then mkstemp's letters.
_TEMPORARY = re.compile(r"\.tmp-(?P<pid>[0-9]+)-[a-z0-9_]+")


def enabled() -> bool:
    """Whether trajectories are kept (``$ENGINEHEALTH_TRAJECTORY_CACHE`` is not ``0``)."""
    return os.environ.get(ENV_TRAJECTORY_CACHE, "").strip() != "0"


def trajectory_key(model_id: str, integrator_key: str, n_cycles: int, p: np.ndarray,
                   x0: np.ndarray) -> str:
    """Hash of everything a trajectory depends on: the model (``model_id``, a hash of
    its right-hand side), the integrator settings, the number of cycles, the parameter
    vector and the initial state (their exact bits), and whether the model runs compiled
    (the same bits by design; keyed apart so that a test of that promise compares two
    integrations, not one read twice)."""
    return fingerprint(FORMAT, model_id, integrator_key, str(int(n_cycles)),
                       np.ascontiguousarray(p, dtype="<f8").tobytes().hex(),
                       np.ascontiguousarray(x0, dtype="<f8").tobytes().hex(),
                       "compiled" if jit_enabled() else "interpreted")


def _folder(create: bool) -> Path | None:
    root = cache_root(warn=False)
    if root is None:
        return None
    folder = root / FOLDER
    if create:
        try:
            folder.mkdir(mode=0o700, exist_ok=True)
        except OSError:
            return None
    return folder if trust_problem(folder, directory=True) is None else None


def load(key: str, shape: tuple[int, int],
         counters: tuple[str, ...]) -> tuple[np.ndarray, dict[str, int]] | None:
    """The kept trajectory of ``key`` (states of ``shape`` and CVODES counters), or None
    when there is none or it fails a check (then it is removed)."""
    if not enabled():
        return None
    folder = _folder(create=False)
    if folder is None:
        return None
    data, side = folder / f"{key}.npy", folder / f"{key}.json"
    if not side.exists():
        return None
    found = _read(key, data, side, shape, counters)
    if found is None:
        for path in (side, data):
            with contextlib.suppress(OSError):
                path.unlink()
        return None
    with contextlib.suppress(OSError):
        os.utime(side)  # recently used: pruned last
    return found


def _read(key: str, data: Path, side: Path, shape: tuple[int, int],
          counters: tuple[str, ...]) -> tuple[np.ndarray, dict[str, int]] | None:
    if trust_problem(data, directory=False) or trust_problem(side, directory=False):
        return None
    try:
        if side.stat().st_size > _MAX_SIDE_BYTES:
            return None
        meta = json.loads(side.read_text(encoding="utf-8"))
        # mapped, not read: the header's shape is checked before anything is allocated
        states = np.load(data, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError):
        return None
    if not (isinstance(meta, dict) and meta.get("key") == key
            and isinstance(meta.get("stats"), dict)
            and set(meta["stats"]) == set(counters)
            and all(type(v) is int for v in meta["stats"].values())):
        return None
    if states.dtype != np.dtype("<f8") or states.shape != shape:
        return None
    xf = np.array(states)  # a private copy; the mapping is closed with ``states``
    del states
    if not np.isfinite(xf).all():
        return None
    return xf, dict(meta["stats"])


def save(key: str, xf: np.ndarray, stats: Mapping[str, int]) -> None:
    """Keep the trajectory of ``key``; silently nothing when the cache is off, cannot be
    placed or the disk refuses (the result was computed; keeping it is a saving only)."""
    if not enabled():
        return
    folder = _folder(create=True)
    if folder is None:
        return
    try:
        _replace(folder, f"{key}.npy",
                 lambda f: np.save(f, np.ascontiguousarray(xf, dtype="<f8")))
        text = json.dumps({"key": key, "stats": {k: int(v) for k, v in stats.items()}},
                          sort_keys=True)
        _replace(folder, f"{key}.json", lambda f: f.write(text.encode("utf-8")))
        _prune(folder)
    except OSError:
        return


def _replace(folder: Path, name: str, write) -> None:  # noqa: ANN001 - a callable of a file
    # named by this process, so that a leftover of a killed one is found and removed
    fd, tmp = tempfile.mkstemp(prefix=f".tmp-{os.getpid()}-", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, folder / name)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _prune(folder: Path) -> None:
    """Remove the least recently used entries until the folder holds :data:`MAX_BYTES`
    (a state file whose side file is missing, left by a process killed between the two,
    counts as an entry of its own age), and the temporary files of killed writers."""
    max_bytes = MAX_BYTES
    remove_stale(folder, _TEMPORARY, "file")
    entries: dict[str, tuple[float, int]] = {}
    for path in folder.glob("*.npy"):
        with contextlib.suppress(OSError):
            entries[path.stem] = (path.stat().st_mtime, path.stat().st_size)
    for path in folder.glob("*.json"):
        with contextlib.suppress(OSError):
            mtime, size = entries.get(path.stem, (0.0, 0))
            entries[path.stem] = (path.stat().st_mtime, size + path.stat().st_size)
    total = sum(size for _, size in entries.values())
    for stem, (_, size) in sorted(entries.items(), key=lambda e: e[1][0]):
        if total <= max_bytes:
            break
        for suffix in (".json", ".npy"):
            with contextlib.suppress(OSError):
                (folder / f"{stem}{suffix}").unlink()
        total -= size


__all__ = ["ENV_TRAJECTORY_CACHE", "FOLDER", "MAX_BYTES", "enabled", "load", "save",
           "trajectory_key"]
