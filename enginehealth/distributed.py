"""The Dask backend of :mod:`enginehealth.parallel`: the same task functions on a Dask
``distributed`` scheduler (``--scheduler ADDRESS`` or ``--scheduler local``).

Dask is an optional extra (``pip install 'enginehealth[dask]'``); this module imports
it inside its functions, so importing enginehealth never needs it, and
:func:`require_dask` says how to install it.

What goes over the network
--------------------------
A task is a batch ``(func, runtime, items)``: ``func`` pickles by reference (its module
and name: every worker must have the same enginehealth installed), the
:class:`~enginehealth.model.runtime.Runtime` pickles empty (a few bytes) and each worker
builds or loads the compiled model from its own compile cache
(:func:`enginehealth.model.compiled.cache_dir`), never by fork inheritance. The items
are what the job gives (a sweep run: its scenario, its baseline record of a few cycles,
the settings; an assessment: the record's path or URL, so that the worker reads the
record where it is), and each result comes back to the client.

Order, memory and lost workers
------------------------------
At most ``window`` batches are submitted and not yet handed on; results stream back with
``distributed.as_completed`` and are released in input order, so what is written is the
same, byte for byte, as the local run's, and the client holds at most ``window`` batch
results. A worker that dies mid-task has its tasks re-run elsewhere by the scheduler
(``distributed.scheduler.allowed-failures``, 3 by default, before it gives up with
``KilledWorker``); each batch's result is taken from its future once, so nothing is
written twice. An exception raised by a task (a bad record) is raised here at its item,
as in the local pool; on any exception or interrupt here the futures still out are
cancelled.

Records named by fsspec URLs (``s3://bucket/a.csv``, ``memory://a.csv``) are fetched
with fsspec into a temporary directory by the process that reads them
(:func:`fetch_url`).
"""

from __future__ import annotations

import contextlib
import itertools
import re
import shutil
import socket
import tempfile
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from enginehealth.errors import ConfigError, InputError

#: The ``--scheduler`` value that starts a ``LocalCluster`` on this machine.
LOCAL = "local"
#: How to install the extra, quoted by every message about a missing dask or fsspec.
INSTALL_HINT = "pip install 'enginehealth[dask]'"
#: Seconds to wait for a scheduler to answer (``distributed.Client(timeout=...)``).
CONNECT_TIMEOUT_S = 20.0
#: A scheduler address: ``tcp://host:port`` (or tls, ucx, inproc), or ``host:port``.
ADDRESS = re.compile(r"^((tcp|tls|ucx|inproc|ws|wss)://)?[A-Za-z0-9_.\-\[\]:/]+$")
#: A URL fsspec reads (``scheme://...``); a Windows drive letter is not one.
URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]+://")


def require_dask() -> None:
    """Import ``dask.distributed`` or raise a :class:`ConfigError` saying how to install
    it."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ConfigError("--scheduler needs Dask, which is not installed; install it with "
                          f"{INSTALL_HINT}") from None


def check_scheduler(scheduler: str) -> str:
    """Validate a ``--scheduler`` value: ``local`` or a scheduler address; dask must be
    installed.

    Raises
    ------
    ConfigError
        Dask is missing (the message says how to install it), or ``scheduler`` is
        neither ``local`` nor an address (``tcp://host:8786``).
    """
    text = str(scheduler).strip()
    if text != LOCAL and not ADDRESS.match(text):
        raise ConfigError(f"--scheduler {scheduler!r}: expected 'local' or a Dask scheduler "
                          "address such as tcp://host:8786")
    require_dask()
    return text


def workers_of(client: Any) -> int:
    """Threads the scheduler's workers run tasks on (at least 1)."""
    return max(1, sum(client.nthreads().values()))


@contextlib.contextmanager
def connect(scheduler: Any, workers: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client`` for ``scheduler``, closed (with its cluster) at the end.

    Parameters
    ----------
    scheduler : str or distributed.Client
        ``"local"``: a ``LocalCluster`` of ``workers`` single-threaded worker processes
        (one per core by default) started here; an address (``tcp://host:8786``): that
        scheduler; a ``Client``: used as it is and left open.
    workers : int, optional
        Worker processes of a local cluster.

    Raises
    ------
    ConfigError
        Dask is missing, the value is invalid, or the scheduler cannot be reached.
    """
    if not isinstance(scheduler, str):  # a Client the caller owns
        yield scheduler
        return
    text = check_scheduler(scheduler)
    import logging

    from distributed import Client, LocalCluster

    from enginehealth.batching import default_jobs

    if text == LOCAL:
        n = workers or default_jobs(1 << 30)
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                          dashboard_address=":0", silence_logs=logging.CRITICAL) as cluster, \
                Client(cluster) as client:
            yield client
        return
    try:
        _await_handshake(text, CONNECT_TIMEOUT_S)
        client = Client(text, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {text}: cannot reach the Dask scheduler ({exc}); "
                          "start one with `dask scheduler` and workers with "
                          f"`dask worker {text}`") from None
    with client:
        yield client


def _await_handshake(address: str, timeout: float) -> None:
    """Wait at most ``timeout`` s for a TCP scheduler to send the first bytes of its
    handshake.

    ``distributed.Client(timeout=...)`` bounds the connection, not the handshake that
    follows: a peer that accepts and never answers held it until the peer closed
    (103 s). A Dask scheduler writes its handshake as soon as it accepts, so a probe
    connection that reads nothing in ``timeout`` is no scheduler; the probe is closed
    then (the scheduler logs "closed before handshake completed" at INFO level). A
    refused or unreachable address is left to the client, which retries it for the
    same ``timeout`` (a scheduler still starting); other schemes (TLS: the client
    speaks first) are not probed.

    Raises
    ------
    TimeoutError
        Nothing arrived in ``timeout``; OSError: the peer closed without a word.
    """
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, loc = parse_address(address)
        host, port = parse_host_port(loc)
    except ValueError:
        return  # the client's message says what is wrong
    if scheme != "tcp":
        return
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except OSError:
        return  # refused, unreachable: the client retries and says so
    with sock:
        sock.settimeout(timeout)
        try:
            first = sock.recv(1)
        except TimeoutError:
            raise TimeoutError(f"connected, but no handshake came in {timeout:g} s: is it "
                               "a Dask scheduler?") from None
    if not first:
        raise OSError("connected, but the peer closed the connection before its "
                      "handshake: is it a Dask scheduler?")


def run_batch(func: Callable[[Any, Any], Any], runtime: Any, batch: list[Any]) -> list[Any]:
    """One task on a worker: ``func(runtime, item)`` for each item of the batch (the
    runtime arrives empty and is built or loaded from the compile cache on first use)."""
    return [func(runtime, item) for item in batch]


def map_batches(client: Any, func: Callable[[Any, Any], Any], runtime: Any,
                batches: Iterable[list[Any]], window: int) -> Iterator[list[Any]]:
    """:func:`run_batch` of each batch on ``client``'s cluster; the results in input
    order, at most ``window`` batches submitted and not yet yielded (module docstring).
    """
    from distributed import as_completed

    window = max(1, window)
    tag = uuid.uuid4().hex[:12]
    stream = enumerate(batches)
    pending = as_completed()
    futures: dict[str, Any] = {}
    index: dict[str, int] = {}
    ready: dict[int, list[Any]] = {}
    sent = emitted = 0

    def submit_upto() -> None:
        nonlocal sent
        for i, batch in itertools.islice(stream, max(0, window - (sent - emitted))):
            fut = client.submit(run_batch, func, runtime, batch, key=f"enginehealth-{tag}-{i}",
                                pure=False)
            futures[fut.key], index[fut.key] = fut, i
            pending.add(fut)
            sent += 1

    try:
        submit_upto()
        while emitted < sent:
            fut = next(pending)
            result = fut.result()  # a task's exception is raised here
            ready[index.pop(fut.key)] = result
            futures.pop(fut.key).release()
            while emitted in ready:
                yield ready.pop(emitted)
                emitted += 1
            submit_upto()
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(list(futures.values()))
        raise


def map_with_runtime(client: Any, func: Callable[[Any, Any], Any], items: Iterable[Any],
                     runtime: Any, total: int | None = None) -> Iterator[Any]:
    """``func(runtime, item)`` for each item on ``client``'s cluster, in input order,
    in batches as :func:`enginehealth.parallel.map_with_runtime` cuts them for the
    cluster's worker threads; two batches per worker in flight."""
    from enginehealth.batching import batch_size, stream_batches

    workers = workers_of(client)
    n = total if total is not None else 1 << 30
    size = batch_size(n, workers)
    for results in map_batches(client, func, runtime, stream_batches(items, size),
                               window=2 * workers):
        yield from results


def is_url(source: object) -> bool:
    """Whether a record source is an fsspec URL (``s3://...``, ``memory://...``)."""
    return isinstance(source, str) and bool(URL.match(source)) and not source.startswith(
        "file://")


def url_name(url: str) -> str:
    """The file name at the end of a URL (``s3://b/logs/a.csv`` -> ``a.csv``)."""
    return url.rstrip("/").rsplit("/", 1)[-1].split("?", 1)[0] or "record"


@contextlib.contextmanager
def fetch_url(url: str) -> Iterator[Path]:
    """Copy the record at ``url`` (and a channel map ``<url>.toml`` beside it, if any)
    into a temporary directory with fsspec; yield the local copy, removed at the end.

    Raises
    ------
    ConfigError
        fsspec (or the filesystem's package, e.g. s3fs for ``s3://``) is missing.
    InputError
        The URL cannot be read (the message names it).
    """
    try:
        import fsspec
    except ImportError:
        raise ConfigError(f"{url}: reading URLs needs fsspec; install it with "
                          f"{INSTALL_HINT}") from None
    directory = Path(tempfile.mkdtemp(prefix="enginehealth-url-"))
    try:
        local = directory / url_name(url)
        try:
            fs, path = fsspec.core.url_to_fs(url)
            fs.get_file(path, str(local))
            stem = path.rsplit(".", 1)[0] if "." in url_name(url) else path
            for side in (path + ".toml", stem + ".toml"):
                if fs.exists(side):
                    fs.get_file(side, str(directory / side.rsplit("/", 1)[-1]))
        except ImportError as exc:
            raise ConfigError(f"{url}: {exc}; install the filesystem's package (s3fs for "
                              "s3://, gcsfs for gs://)") from None
        except (OSError, ValueError) as exc:
            raise InputError(f"{url}: cannot read the record ({exc})") from None
        yield local
    finally:
        shutil.rmtree(directory, ignore_errors=True)


__all__ = ["CONNECT_TIMEOUT_S", "INSTALL_HINT", "LOCAL", "check_scheduler", "connect",
           "fetch_url", "is_url", "map_batches", "map_with_runtime", "require_dask",
           "run_batch", "url_name", "workers_of"]
