"""Run a function over items in worker processes, results in input order (fork_map,
map_with_runtime), or one function in a process of its own while this one goes on
(fork_call). :func:`session` chooses where :func:`map_with_runtime` runs: these local
processes (the default) or a Dask cluster (:mod:`enginehealth.distributed`, the
``--scheduler`` option).

Workers get everything they need as arguments (pickled): no task reads state that the
parent left in a module, so the same task functions can run on another scheduler. The
costly shared thing, the :class:`~enginehealth.model.runtime.Runtime` (model and compiled
functions), travels empty and is built or loaded from the on-disk compile cache once per
batch of tasks in each worker (:func:`map_with_runtime`). With one job or one item
everything runs in this process, which keeps tracebacks and profiles simple.

Workers die with their parent: each worker asks the kernel for ``SIGKILL`` when its
parent exits (Linux ``prctl(PR_SET_PDEATHSIG)``) and, where that is missing, polls
``os.getppid()`` every :data:`PARENT_POLL_S` seconds, so a parent killed even by
``SIGKILL`` leaves no worker behind. Workers ignore ``SIGINT`` (a Ctrl-C reaches the
whole process group): the parent alone handles it, and on any exception or interrupt in
the parent the pool's workers are terminated and the pool shut down before it is raised
on, without waiting for running tasks.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import ctypes
import ctypes.util
import itertools
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from enginehealth.batching import batch_size, default_jobs, stream_batches

#: Interval [s] at which a worker without ``PR_SET_PDEATHSIG`` checks that its parent
#: is alive.
PARENT_POLL_S = 0.5
#: ``PR_SET_PDEATHSIG`` of ``<linux/prctl.h>``.
_PR_SET_PDEATHSIG = 1


#: Signals held back while this process forks (:func:`signals_deferred`).
DEFERRED_SIGNALS: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back in this thread while the block runs (they are
    delivered when it ends).

    Around a fork: a handler that raises could otherwise fire inside the fork's
    after-fork hooks (where Python prints and drops the exception, so the interrupt is
    lost), or in the child before :func:`worker_init` set its own handlers. Children
    start with the signals held and :func:`worker_init` releases them.
    """
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, DEFERRED_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """Keep SIGINT and SIGTERM from Python code called inside the block; a signal that
    comes meanwhile is handed to its handler when the block ends, so that the handler's
    exception (the command line's ``Interrupted``, Python's ``KeyboardInterrupt``) is
    raised there, in ordinary Python code.

    Around native code that checks Python's signals itself: CasADi's integrators do it
    from their right-hand side, and a handler that raises there becomes a CVODES failure
    (``CV_RHSFUNC_FAIL``, a ``RuntimeError``, "rhs failed: KeyboardInterrupt" on stderr),
    which a caller cannot tell from a real one (issue 26 item 1). Only Python-level
    handlers are held, and only in the main thread (the only one that runs them);
    elsewhere, and for ``SIG_DFL`` / ``SIG_IGN``, the block just runs. Costs a few
    microseconds: one ``sigaction`` per signal on the way in and out.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[tuple[int, Any]] = []

    def keep(signum: int, frame: Any) -> None:
        caught.append((signum, frame))

    previous = {}
    for s in DEFERRED_SIGNALS:
        handler = signal.getsignal(s)
        if callable(handler):
            previous[s] = handler
            signal.signal(s, keep)
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if caught:
            signum, frame = caught[0]
            previous[signum](signum, frame)


def die_with_parent(parent: int) -> bool:
    """Ask the kernel to SIGKILL this process when its parent exits; True when it
    will (Linux), False when the caller must watch the parent itself."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        ok = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False
    if ok and os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
    return ok


def watch_parent(parent: int) -> None:
    """Exit this process as soon as ``parent`` is no longer its parent (polling)."""
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def worker_init(parent: int) -> None:
    """Set up a worker process: die with ``parent`` (``PR_SET_PDEATHSIG`` or a polling
    thread), and ignore ``SIGINT`` (the parent handles it and stops the workers).

    Parameters
    ----------
    parent : int
        Process id of the parent that forked the worker.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):  # held by the parent across the fork
        signal.pthread_sigmask(signal.SIG_UNBLOCK, DEFERRED_SIGNALS)
    if not die_with_parent(parent):
        threading.Thread(target=watch_parent, args=(parent,), daemon=True,
                         name="enginehealth-parent-watch").start()
    if os.getppid() != parent:
        os._exit(1)


def _stop(pool: cf.ProcessPoolExecutor, workers: Iterable[Any]) -> None:
    """Stop a pool at once: cancel what has not started, terminate the workers."""
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in workers:
        with contextlib.suppress(Exception):
            proc.terminate()
    for proc in workers:
        with contextlib.suppress(Exception):
            proc.join(5.0)
    pool.shutdown(wait=True)


def fork_map(func: Callable[[Any], Any], items: Iterable[Any],
             jobs: int | None = None, window: int | None = None) -> Iterator[Any]:
    """``map(func, items)`` across ``jobs`` forked processes, lazily and in input order.

    ``items`` may be any iterable, an endless generator too: at most ``window`` items
    (default ``4 * jobs``) are in flight at a time, so memory stays bounded. An
    exception in a worker is raised here, at the item it belongs to; an exception or
    interrupt here (or in the consumer of the results) terminates the workers.
    """
    if jobs is None:
        jobs = default_jobs(len(items)) if isinstance(items, Sequence) else default_jobs(
            1 << 30)
    elif isinstance(items, Sequence):
        jobs = min(jobs, len(items))
    jobs = max(1, jobs)
    if jobs <= 1:
        yield from map(func, items)
        return
    window = max(jobs, window or 4 * jobs)
    ctx = multiprocessing.get_context("fork")
    before = set(multiprocessing.active_children())
    pool = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=worker_init,
                                  initargs=(os.getpid(),))
    workers: list[Any] = []
    try:
        stream = iter(items)
        first = list(itertools.islice(stream, window))
        with signals_deferred():  # the first submit forks every worker
            pending = collections.deque(pool.submit(func, item) for item in first[:1])
            workers = [p for p in multiprocessing.active_children() if p not in before]
        pending.extend(pool.submit(func, item) for item in first[1:])
        del first
        while pending:
            result = pending.popleft().result()
            pending.extend(pool.submit(func, item) for item in itertools.islice(stream, 1))
            yield result
    except BaseException:
        _stop(pool, workers)
        raise
    pool.shutdown(wait=True)


def _run_batch(task: tuple[Callable[[Any, Any], Any], Any, list[Any]]) -> list[Any]:
    func, runtime, batch = task
    return [func(runtime, item) for item in batch]


def map_with_runtime(func: Callable[[Any, Any], Any], items: Iterable[Any], runtime: Any,
                     jobs: int | None = None, total: int | None = None,
                     scheduler: Any = None) -> Iterator[Any]:
    """``func(runtime, item)`` for each item across ``jobs`` processes, in input order.

    With ``scheduler`` (a ``distributed.Client``, from :func:`session`) the same batches
    run on that Dask cluster instead (:func:`enginehealth.distributed.map_with_runtime`;
    ``jobs`` is then the cluster's worker threads).

    ``items`` may be a sequence or a stream (any iterable, generated lazily): it is cut
    into batches (:func:`batch_size` of ``total`` items, its length for a sequence) and
    at most a few batches per worker are in flight, so memory does not grow with the
    number of items. ``runtime`` is passed to the workers as an argument (a Runtime
    pickles empty and builds or loads what it needs there, once per batch); in this
    process (one job, or one item) the given runtime itself is used.
    """
    if total is None and isinstance(items, Sequence):
        total = len(items)
    if scheduler is not None:
        from enginehealth.distributed import map_with_runtime as on_cluster

        yield from on_cluster(scheduler, func, items, runtime, total)
        return
    n = total if total is not None else 1 << 30
    jobs = default_jobs(n) if jobs is None else max(1, min(jobs, n))
    if jobs <= 1:
        for item in items:
            yield func(runtime, item)
        return
    tasks = ((func, runtime, batch) for batch in stream_batches(items, batch_size(n, jobs)))
    for results in fork_map(_run_batch, tasks, jobs, window=2 * jobs):
        yield from results


@contextlib.contextmanager
def session(scheduler: Any = None, workers: int | None = None) -> Iterator[Any]:
    """Where :func:`map_with_runtime` runs, for the length of a job.

    ``None`` (the default): local worker processes, yields None. ``"local"``, a scheduler
    address (``tcp://host:8786``) or a ``distributed.Client``: yields a connected Client
    (:func:`enginehealth.distributed.connect`; a local cluster of ``workers``
    processes), closed at the end unless it was given.

    Raises
    ------
    ConfigError
        Dask is not installed (the message says how to install it), an invalid address,
        or a scheduler that cannot be reached.
    """
    if scheduler is None:
        yield None
        return
    from enginehealth.distributed import connect

    with connect(scheduler, workers) as client:
        yield client


def fork_call(func: Callable[..., Any], *args: Any) -> Callable[..., Any]:
    """Start ``func(*args)`` in a forked process (inline on a single core); return the
    function that waits for it and returns its (picklable) result, or raises its
    exception here (``check=False``: waits only, returns None; ``stop=True``: stops it
    first, for a caller on its way out).

    A bare forked process rather than a pool: a pool starts a thread in this process,
    and a :func:`fork_map` pool forked after it (the report writer's figures) would
    inherit that thread's state.
    """
    if default_jobs(2) <= 1:
        result = func(*args)
        return lambda check=True, stop=False: result if check else None
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)

    parent = os.getpid()

    def run() -> None:
        try:
            worker_init(parent)
            send.send((func(*args),))  # a 1-tuple: the result, whatever it is
        except BaseException as exc:  # noqa: BLE001 - handed to the parent
            try:
                send.send(exc)
            except Exception:  # noqa: BLE001 - an exception that does not pickle
                send.send(RuntimeError(f"{type(exc).__name__}: {exc}"))

    proc = ctx.Process(target=run, name=f"enginehealth-{getattr(func, '__name__', 'task')}")
    with signals_deferred():
        proc.start()
    send.close()

    def finish(check: bool = True, stop: bool = False) -> Any:
        if stop:
            with contextlib.suppress(Exception):
                proc.terminate()
        try:
            outcome = receive.recv()
        except EOFError:  # it died without a word (killed, out of memory)
            outcome = None
        proc.join()
        receive.close()
        if outcome is None:
            outcome = RuntimeError(f"{proc.name} stopped with exit code {proc.exitcode}")
        if not check:
            return None
        if isinstance(outcome, BaseException):
            raise outcome
        return outcome[0]

    return finish
