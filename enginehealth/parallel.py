"""Run a function over items in worker processes, results in input order (fork_map,
map_with_runtime), or one function in a process of its own while this one goes on
(fork_call).

Workers get everything they need as arguments (pickled): no task reads state that the
parent left in a module, so the same task functions can run on another scheduler. The
costly shared thing, the :class:`~enginehealth.model.runtime.Runtime` (model and compiled
functions), travels empty and is built or loaded from the on-disk compile cache once per
batch of tasks in each worker (:func:`map_with_runtime`). With one job or one item
everything runs in this process, which keeps tracebacks and profiles simple.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any


def default_jobs(n_items: int) -> int:
    """One worker per core, never more than there are items."""
    return max(1, min(n_items, os.cpu_count() or 1))


def fork_map(func: Callable[[Any], Any], items: Sequence[Any],
             jobs: int | None = None) -> Iterator[Any]:
    """``map(func, items)`` across ``jobs`` forked processes, lazily and in input order.

    An exception in a worker is raised here, at the item it belongs to.
    """
    jobs = default_jobs(len(items)) if jobs is None else max(1, min(jobs, len(items)))
    if jobs <= 1:
        yield from map(func, items)
        return
    ctx = multiprocessing.get_context("fork")
    with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        yield from pool.map(func, items)


#: Batches per worker in :func:`map_with_runtime` for long task lists: a few, so that the
#: load stays balanced while the runtime is built only a few times per worker.
BATCHES_PER_WORKER = 4


def batches(items: Sequence[Any], jobs: int) -> list[list[Any]]:
    """Consecutive batches of ``items`` for ``jobs`` workers: one per worker for short
    lists (each worker builds its runtime once), :data:`BATCHES_PER_WORKER` per worker
    for long ones (progress and load balance)."""
    n = len(items)
    count = jobs if n <= BATCHES_PER_WORKER * jobs else BATCHES_PER_WORKER * jobs
    size = -(-n // max(1, count))
    return [list(items[k:k + size]) for k in range(0, n, size)]


def _run_batch(task: tuple[Callable[[Any, Any], Any], Any, list[Any]]) -> list[Any]:
    func, runtime, batch = task
    return [func(runtime, item) for item in batch]


def map_with_runtime(func: Callable[[Any, Any], Any], items: Sequence[Any], runtime: Any,
                     jobs: int | None = None) -> Iterator[Any]:
    """``func(runtime, item)`` for each item across ``jobs`` processes, in input order.

    ``runtime`` is passed to the workers as an argument (a Runtime pickles empty and
    builds or loads what it needs there, once per batch); in this process (one job, or
    one item) the given runtime itself is used.
    """
    jobs = default_jobs(len(items)) if jobs is None else max(1, min(jobs, len(items)))
    if jobs <= 1:
        for item in items:
            yield func(runtime, item)
        return
    tasks = [(func, runtime, batch) for batch in batches(items, jobs)]
    for results in fork_map(_run_batch, tasks, jobs):
        yield from results


def fork_call(func: Callable[..., None], *args: Any) -> Callable[..., None]:
    """Start ``func(*args)`` in a forked process (inline on a single core); return the
    function that waits for it and raises its exception here (``check=False``: waits
    only).

    A bare forked process rather than a pool: a pool starts a thread in this process,
    and a :func:`fork_map` pool forked after it (the report writer's figures) would
    inherit that thread's state.
    """
    if default_jobs(2) <= 1:
        func(*args)
        return lambda check=True: None
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)

    def run() -> None:
        try:
            func(*args)
            send.send(None)
        except BaseException as exc:  # noqa: BLE001 - handed to the parent
            try:
                send.send(exc)
            except Exception:  # noqa: BLE001 - an exception that does not pickle
                send.send(RuntimeError(f"{type(exc).__name__}: {exc}"))

    proc = ctx.Process(target=run, name=f"enginehealth-{getattr(func, '__name__', 'task')}")
    proc.start()
    send.close()

    def finish(check: bool = True) -> None:
        try:
            outcome = receive.recv()
        except EOFError:  # it died without a word (killed, out of memory)
            outcome = None
        proc.join()
        receive.close()
        if outcome is None and proc.exitcode != 0:
            outcome = RuntimeError(f"{proc.name} stopped with exit code {proc.exitcode}")
        if check and outcome is not None:
            raise outcome

    return finish
