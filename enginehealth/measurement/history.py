"""Reading a maintenance history: what happened to which component at which running hours.

The file (``--history FILE``) is a CSV with a header row and the columns ``component``,
``event`` and ``running_hours`` in any order, optionally ``note`` (free text, ignored)::

    component,event,running_hours,note
    piston,inspection,1500,rings ok
    valve_train,failure,2950,exhaust valve burnt
    valve_train,replacement,2950,
    piston,replacement,6000,top overhaul

``component`` is one of ``enginehealth.COMPONENTS``; ``event`` one of :data:`EVENTS`;
``running_hours`` the engine's hour-meter reading at the event [h], 0 .. 1e6. Blank lines
and lines starting with ``#`` are skipped; rows need not be in order. Every failure names
the file, the line, the column and the value, with the allowed values.

What the events mean for a component's life (read by
:func:`enginehealth.inference.risk.likelihood.lives`):

``failure``       the life since the last renewal ended in a failure (an observed life);
                  the component is restored as good as new
``repair``        a corrective repair that restores the component (a renewal); at the
                  hours of a failure it is that failure's restoration, otherwise it ends
                  a life without failure (right-censored)
``replacement``   the component (or its wearing parts) renewed, e.g. an overhaul; like
                  ``repair``
``inspection``    seen working: no renewal
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

from enginehealth import COMPONENTS
from enginehealth.config import closest
from enginehealth.errors import InputError
from enginehealth.fileio import read_limited

#: Allowed events.
EVENTS: tuple[str, ...] = ("failure", "repair", "replacement", "inspection")
#: Required and optional columns.
REQUIRED_COLUMNS: tuple[str, ...] = ("component", "event", "running_hours")
OPTIONAL_COLUMNS: tuple[str, ...] = ("note",)
#: Largest history file read [bytes] and longest line [bytes].
MAX_HISTORY_BYTES = 8 << 20
MAX_LINE_BYTES = 1 << 16
#: Allowed running hours [h] (1e6 h is over a century of continuous running).
HOURS_RANGE: tuple[float, float] = (0.0, 1e6)


@dataclass(frozen=True)
class MaintenanceEvent:
    """One row of a maintenance history.

    Attributes
    ----------
    component : str
        One of ``enginehealth.COMPONENTS``.
    event : str
        One of :data:`EVENTS`.
    running_hours : float
        Engine running hours at the event [h].
    line : int
        Line of the file (1 = the header).
    """

    component: str
    event: str
    running_hours: float
    line: int


@dataclass(frozen=True)
class MaintenanceHistory:
    """A validated maintenance history.

    Attributes
    ----------
    events : tuple of MaintenanceEvent
        In file order.
    source : str
        The file it was read from.
    """

    events: tuple[MaintenanceEvent, ...]
    source: str

    def of(self, component: str) -> list[MaintenanceEvent]:
        """The component's events ordered by running hours (file order among equals)."""
        return sorted((e for e in self.events if e.component == component),
                      key=lambda e: e.running_hours)

    @property
    def last_hours(self) -> float:
        """The latest running hours in the history (0 for an empty one) [h]."""
        return max((e.running_hours for e in self.events), default=0.0)


def _hours(text: str, where: str) -> float:
    lo, hi = HOURS_RANGE
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{where}: running_hours {text!r} is not a number (allowed: "
                         f"{lo:g} .. {hi:g} h)") from None
    if not math.isfinite(value) or not lo <= value <= hi:
        raise InputError(f"{where}: running_hours {text!r} is outside the allowed range "
                         f"{lo:g} .. {hi:g} h")
    return value


def parse_history(text: str, source: str = "history") -> MaintenanceHistory:
    """Parse the text of a maintenance-history CSV (module docstring).

    Parameters
    ----------
    text : str
        The file's text.
    source : str
        Its name, for messages.

    Returns
    -------
    MaintenanceHistory

    Raises
    ------
    InputError
        No header, a missing, unknown or repeated column, a line longer than 64 KiB, a
        row with the wrong number of cells, an unknown component or event, running hours
        that are not a number in 0 .. 1e6; the message names the file, line, column and
        value and lists what is allowed.
    """
    if "\x00" in text:
        raise InputError(f"{source}: not a text file (NUL byte at line "
                         f"{text.count(chr(10), 0, text.index(chr(0))) + 1})")
    lines = text.splitlines()
    for n, raw in enumerate(lines, start=1):
        if len(raw.encode("utf-8", "surrogatepass")) > MAX_LINE_BYTES:
            raise InputError(f"{source}: line {n} is longer than {MAX_LINE_BYTES // 1024} "
                             "KiB, the most enginehealth reads for one line")
    numbered = [(n, raw) for n, raw in enumerate(lines, start=1)
                if raw.strip() and not raw.lstrip().startswith("#")]
    if not numbered:
        raise InputError(f"{source}: empty history: expected a header row with the columns "
                         f"{', '.join(REQUIRED_COLUMNS)}")
    try:
        rows = list(csv.reader(io.StringIO("\n".join(raw for _, raw in numbered)),
                               strict=True))
    except csv.Error as exc:
        raise InputError(f"{source}: not a readable CSV file ({exc})") from None
    if len(rows) != len(numbered):  # a quoted field spanning lines
        raise InputError(f"{source}: a quoted cell spans several lines; put each event on "
                         "one line")
    header_line, header = numbered[0][0], [h.strip() for h in rows[0]]
    allowed = REQUIRED_COLUMNS + OPTIONAL_COLUMNS
    for name in header:
        if name not in allowed:
            raise InputError(f"{source}: line {header_line}: unknown column {name!r}"
                             f"{closest(name, allowed)}; columns: {', '.join(allowed)}")
        if header.count(name) > 1:
            raise InputError(f"{source}: line {header_line}: column {name!r} is given more "
                             "than once")
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise InputError(f"{source}: line {header_line}: missing column(s) "
                         f"{', '.join(missing)}; a history needs {', '.join(REQUIRED_COLUMNS)}")
    col = {name: header.index(name) for name in header}
    events = []
    for (line, _), row in zip(numbered[1:], rows[1:], strict=True):
        where = f"{source}: line {line}"
        if len(row) != len(header):
            raise InputError(f"{where}: {len(row)} cell(s), the header has {len(header)} "
                             f"({', '.join(header)})")
        component = row[col["component"]].strip()
        if component not in COMPONENTS:
            raise InputError(f"{where}: column component: unknown component {component!r}"
                             f"{closest(component, COMPONENTS)}; allowed: "
                             f"{', '.join(COMPONENTS)}")
        event = row[col["event"]].strip().lower()
        if event not in EVENTS:
            raise InputError(f"{where}: column event: unknown event {row[col['event']]!r}"
                             f"{closest(event, EVENTS)}; allowed: {', '.join(EVENTS)}")
        hours = _hours(row[col["running_hours"]].strip(), f"{where}: column running_hours")
        events.append(MaintenanceEvent(component, event, hours, line))
    return MaintenanceHistory(tuple(events), source)


def read_history(path: str | Path) -> MaintenanceHistory:
    """Read and validate a maintenance-history CSV file (:func:`parse_history`).

    Raises
    ------
    InputError
        Not a readable regular file, larger than 8 MiB, not UTF-8, or as
        :func:`parse_history`.
    """
    path = Path(path)
    raw = read_limited(path, MAX_HISTORY_BYTES, "maintenance history", InputError)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise InputError(f"{path}: maintenance history is not UTF-8 text ({exc.reason} at "
                         f"byte {exc.start}, line {line})") from None
    return parse_history(text, str(path))


__all__ = [
    "EVENTS",
    "HOURS_RANGE",
    "MAX_HISTORY_BYTES",
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "MaintenanceEvent",
    "MaintenanceHistory",
    "parse_history",
    "read_history",
]
