"""How work is shared out among workers: how many (:func:`default_jobs`) and how a list
or a stream of items is cut into batches (:func:`batch_size`, :func:`stream_batches`).

Its own module because both runners cut work the same way: the local process pool
(:mod:`enginehealth.parallel`) and the Dask backend (:mod:`enginehealth.distributed`),
which ``parallel`` calls; so neither imports the other for it (numbers and itertools only).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable, Iterator, Sequence
from typing import Any


def default_jobs(n_items: int) -> int:
    """One worker per core, never more than there are items."""
    return max(1, min(n_items, os.cpu_count() or 1))


#: Batches per worker in :func:`enginehealth.parallel.map_with_runtime` for long task
#: lists: a few, so that the load stays balanced while the runtime is built only a few
#: times per worker.
BATCHES_PER_WORKER = 4


#: Largest batch of :func:`enginehealth.parallel.map_with_runtime`: bounds what a worker
#: holds and returns at once when a long stream is split into batches.
MAX_BATCH = 256


def batch_size(n_items: int, jobs: int) -> int:
    """Items per batch for ``n_items`` items on ``jobs`` workers: one batch per worker
    for short lists (each worker builds its runtime once), :data:`BATCHES_PER_WORKER`
    per worker for long ones (progress and load balance), at most :data:`MAX_BATCH`."""
    count = jobs if n_items <= BATCHES_PER_WORKER * jobs else BATCHES_PER_WORKER * jobs
    return max(1, min(MAX_BATCH, -(-n_items // max(1, count))))


def batches(items: Sequence[Any], jobs: int) -> list[list[Any]]:
    """Consecutive batches of ``items`` for ``jobs`` workers (:func:`batch_size`)."""
    size = batch_size(len(items), jobs)
    return [list(items[k:k + size]) for k in range(0, len(items), size)]


def stream_batches(items: Iterable[Any], size: int) -> Iterator[list[Any]]:
    """Consecutive lists of ``size`` items of a stream (the last one may be shorter),
    generated lazily."""
    stream = iter(items)
    while batch := list(itertools.islice(stream, size)):
        yield batch
