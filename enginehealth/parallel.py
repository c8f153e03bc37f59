"""Run a function over items in worker processes, results in input order.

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
