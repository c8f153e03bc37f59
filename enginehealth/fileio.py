"""Atomic output: nothing half-written is ever left where a user would read it."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from enginehealth.errors import ConfigError


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[TextIO]:
    """A text file handle on a temporary file beside ``path``, renamed onto ``path`` when
    the block ends without error and removed otherwise (rows may be streamed into it)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def check_output_dir(out: str | Path) -> Path:
    """Refuse an ``--out`` that is a file or whose parent cannot be written."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    parent = out.resolve().parent
    if not parent.is_dir():
        raise ConfigError(f"--out {out}: parent directory {parent} does not exist")
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise ConfigError(f"--out {out}: directory is not writable")
    return out


@contextlib.contextmanager
def staged_directory(out: str | Path) -> Iterator[Path]:
    """Yield a temporary directory beside ``out``; on success its entries replace ``out``'s.

    On any exception the staging directory is removed and ``out`` is left as it was.
    Entries that the run writes replace same-named entries of an existing ``out``;
    other entries already in ``out`` are kept.
    """
    out = check_output_dir(out)
    parent = out.resolve().parent
    try:
        stage = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.staging."))
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create files in {parent} "
                          f"({exc.strerror or exc})") from None
    try:
        try:
            yield stage
        except OSError as exc:  # disk full, permissions changed under us, ...
            where = f" ({exc.filename})" if exc.filename else ""
            raise ConfigError(f"--out {out}: cannot write the output: "
                              f"{exc.strerror or exc}{where}; nothing was written") from None
        out.mkdir(exist_ok=True)
        for entry in sorted(stage.iterdir()):
            target = out / entry.name
            if target.is_dir() and not target.is_symlink():
                old = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.old."))
                os.replace(target, old / entry.name)
                os.replace(entry, target)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(entry, target)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
