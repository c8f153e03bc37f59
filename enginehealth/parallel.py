"""Run a function over items in worker processes, results in input order (fork_map), or
one function in a process of its own while this one goes on (fork_call).

Forked workers inherit what the parent has built (the CasADi model, integrators), so
call the builders before :func:`fork_map`. With one job or one item everything runs in
this process, which keeps tracebacks and profiles simple.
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
