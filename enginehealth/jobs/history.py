"""The rules every list of one engine's records follows, in the fleet manifest and in the
``trend`` manifest alike: no row listed twice (a record on the same date), and running
hours that never fall as the dates advance (a duplicated row and an earlier date with
more running hours were accepted by the fleet and refused by ``trend``)."""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from itertools import pairwise
from typing import Any, NamedTuple

from enginehealth.errors import InputError

__all__ = ["HistoryRow", "check_history"]


class HistoryRow(NamedTuple):
    """One record of an engine: its manifest ``line``, ``record`` (path or URL as
    resolved), ``date`` and ``running_hours`` [h]."""

    line: int
    record: str
    date: dt.date | dt.datetime
    running_hours: float


def check_history(rows: Sequence[HistoryRow], where: str) -> None:
    """Refuse a row listed twice (a record on the same date), and running hours lower on
    a later date.

    Parameters
    ----------
    rows : sequence of HistoryRow
        The records of one engine, in any order.
    where : str
        The manifest (and engine), for messages.

    Raises
    ------
    InputError
        Naming both lines.
    """
    seen: dict[tuple[str, Any], int] = {}
    for r in sorted(rows, key=lambda r: r.line):
        key = (r.record, r.date)
        if key in seen:
            raise InputError(f"{where}: line {r.line}: record {r.record!r} of "
                             f"{r.date.isoformat()} is listed again (line {seen[key]}); list "
                             "each record once")
        seen[key] = r.line
    ordered = sorted(rows, key=lambda r: (r.date, r.running_hours, r.line))
    for before, r in pairwise(ordered):
        if r.date > before.date and r.running_hours < before.running_hours:
            raise InputError(f"{where}: line {r.line}: running_hours {r.running_hours:g} on "
                             f"{r.date.isoformat()} is below {before.running_hours:g} on the "
                             f"earlier {before.date.isoformat()} (line {before.line}); running "
                             "hours cannot decrease")
