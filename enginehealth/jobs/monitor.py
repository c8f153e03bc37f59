"""The ``monitor`` job: the judgement of ``assess`` on a live sensor stream, window by window.

Loop
----
Samples from a stream (:mod:`enginehealth.measurement.stream`) go into a buffer. Windows
end on a fixed grid of the stream's samples (the first one window after the start or a
gap, then one *hop* apart, default :data:`DEFAULT_HOP_CYCLES` engine cycles), so what is
judged does not depend on how the stream arrives; each *window* (default
:data:`DEFAULT_WINDOW_CYCLES` complete cycles, the least the record processing accepts is
``MIN_CYCLES`` = 10; with a pulse two more cycles of samples are held so that the window
has that many between pulses) becomes a record and gets exactly the judgement of
``enginehealth assess``: :func:`~enginehealth.measurement.processing.analyse_record`,
:func:`~enginehealth.jobs.assess.raw_sensor_checks`, :func:`~enginehealth.jobs.assess.record_of`
and :func:`~enginehealth.inference.diagnosis.pipeline.diagnose` against the baseline (the model's
healthy engine at the speed, :func:`~enginehealth.jobs.assess.model_baseline`, or a
fingerprint or earlier record). Each window is one *update* line; a change of a
component's state is an *event* line (:func:`line_schema` is the JSON Schema of both).

Hysteresis (stated, tested)
---------------------------
Each component has four debounced states: ``zone`` (ISO 10816-3 zone of the window's
velocity RMS), ``risk_level`` (1..5), ``anomaly`` (flagged against the baseline) and
``sensor`` (``ok`` or the failed check). A new value replaces the state when

* the window's value is past the limit between the two states by more than
  :data:`HYSTERESIS_MARGIN` (5 %) of the limit (zone: the zone table's limits in mm/s;
  risk level: the score cuts 5.5, 11.5, 15.5, 19.5; a new anomaly: its RMS ratio to the
  baseline past the overall amplitude threshold, 1.25 x 1.05 = 1.3125), or
* the new value has held for :data:`CONFIRM_WINDOWS` (2) consecutive windows (the only
  rule for the end of an anomaly, a spread anomaly and ``sensor``).

So a value that sits on a limit does not flap, and a change is reported at the latest two
windows after it shows. The first window sets the states without hysteresis and gives an
event only for a state that is not the normal one (zone Good, risk 1, no anomaly,
sensor ok).

Robustness
----------
Malformed lines are dropped, counted and reported (an event per line for the first
:data:`MAX_REPORTED_MALFORMED`, then counted in every update); dropped samples up to
:data:`MAX_FILL_S` are filled linearly (counted; a window with more than
:data:`MAX_FILL_FRACTION` of its samples filled is not judged), a longer gap is an event
and the window starts again after it, as after a followed file that is truncated, rewritten or
replaced (a ``restart`` event; it is read again from its start); a channel with more
than :data:`MAX_NAN_FRACTION` non-finite samples in a window is not judged in it (its
sensor state says so); a window the processing refuses (too few pulses, an impossible
speed) is an event, not the end. Memory is bounded whatever the stream says: a speed
outside :data:`SPEED_RANGE_RPM` or a window of more than :data:`MAX_BUFFER_VALUES` values
is one ``window`` event, and then no more than a window at the slowest speed is kept.

Output
------
``emit`` receives every line (a dict) as it happens. With ``out`` a :class:`RollingLog`
keeps ``DIR/updates-<UTC start>.jsonl`` segments of :data:`SEGMENT_MINUTES` (the last
:data:`KEEP_HOURS` hours; the run's older segments are removed, never a file it did not
write) and ``DIR/events.jsonl`` (the run's
events: the first and the last :data:`MAX_LOGGED_EVENTS` - 1), each replaced atomically
(:func:`enginehealth.fileio.atomic_file`; a symbolic link planted under one of these
names is replaced, never followed) on an event (at most every
:data:`EVENT_FLUSH_S`) and at least every :data:`FLUSH_S` seconds, and once more when the
run ends, however it ends (stream closed, SIGINT, SIGTERM): the event log is then complete.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from enginehealth import COMPONENTS, cycle
from enginehealth.errors import ConfigError, InputError
from enginehealth.fileio import atomic_file
from enginehealth.inference.diagnosis.anomaly import DEFAULT_THRESHOLDS
from enginehealth.jobs.project import Project
from enginehealth.measurement.records import Channel, Record
from enginehealth.measurement.stream import Block, Layout
from enginehealth.model.runtime import Runtime

#: Schema identifier carried by every line.
SCHEMA_ID = "enginehealth-monitor/1"
#: Complete engine cycles per window (default).
DEFAULT_WINDOW_CYCLES = 12
#: Cycles between updates (default; windows overlap by the rest).
DEFAULT_HOP_CYCLES = 6
#: Relative margin past a limit that changes a state at once [-].
HYSTERESIS_MARGIN = 0.05
#: Consecutive windows that change a state without the margin.
CONFIRM_WINDOWS = 2
#: Longest run of dropped samples filled by linear interpolation [s] (the record
#: reader's ``--interpolate-gaps`` limit, ``validate.MAX_GAP_S``).
MAX_FILL_S = 0.01
#: Largest share of a window's samples filled in over gaps for it to be judged [-] (the
#: record reader's ``validate.MAX_FILL_FRACTION``).
MAX_FILL_FRACTION = 0.01
#: Largest share of non-finite samples of a channel that is filled within a window [-].
MAX_NAN_FRACTION = 0.01
#: Malformed lines reported one by one; later ones are only counted.
MAX_REPORTED_MALFORMED = 20
#: Minutes per rolling-record segment, hours kept, and the longest time between writes.
SEGMENT_MINUTES = 10.0
KEEP_HOURS = 6.0
FLUSH_S = 5.0
#: Events kept in ``events.jsonl`` (the most recent; a gap storm cannot fill the disk) and
#: the shortest time between two rewrites of it on events [s].
MAX_LOGGED_EVENTS = 10_000
EVENT_FLUSH_S = 1.0
#: Events of a repeating kind (:data:`RATE_LIMITED`) shown per period of stream time; the
#: rest are counted, and the next one shown (or one more at the end) says how many (a
#: header repeated every 50 lines gave 1151 gap events, which pushed the start and the
#: real events out of ``events.jsonl``).
EVENT_BURST = 10
EVENT_PERIOD_S = 60.0
RATE_LIMITED = frozenset({"gap", "window", "restart"})
#: Latencies kept in the summary (the most recent).
MAX_LATENCIES = 10_000
#: A speed further than this from the baseline's gets a new model baseline [-].
SPEED_REBASE = 0.05
#: Risk-score cuts between levels (``risk.risk_level``).
RISK_CUTS = (5.5, 11.5, 15.5, 19.5)
#: Engine speeds a window is judged at [rev/min]: the model's range (the baseline refuses
#: the rest); a slower reading (a stopped engine, a wrong rpm channel) would make a window
#: of minutes.
SPEED_RANGE_RPM = (300.0, 2600.0)
#: Most values (samples x columns) the monitor buffers [-]: 128 MiB of float64; a window
#: that needs more is not judged (an event says so).
MAX_BUFFER_VALUES = 1 << 24
#: The normal state of each debounced quantity (no event at start).
NORMAL = {"zone": "Good", "risk_level": 1, "anomaly": False, "sensor": "ok"}

__all__ = [
    "CONFIRM_WINDOWS",
    "DEFAULT_HOP_CYCLES",
    "DEFAULT_WINDOW_CYCLES",
    "HYSTERESIS_MARGIN",
    "SCHEMA_ID",
    "Debounced",
    "MonitorSettings",
    "MonitorSummary",
    "RollingLog",
    "StreamMonitor",
    "line_schema",
    "live_table",
    "monitor",
]


def line_schema() -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of every line ``monitor`` prints: an ``update`` or an
    ``event`` (docs/outputs.md, "Monitor lines", documents the fields)."""
    num = {"type": ["number", "null"]}
    comp = {
        "type": "object",
        "required": ["vrms_mm_s", "zone", "impact", "risk_score", "risk_level", "anomaly",
                     "anomaly_kind", "deviation_ratio", "sensor_check", "failure_mode",
                     "state"],
        "properties": {
            "vrms_mm_s": num, "impact": num, "risk_score": num, "deviation_ratio": num,
            "zone": {"type": "string"},
            "risk_level": {"type": "integer", "minimum": 0, "maximum": 5},
            "anomaly": {"type": "boolean"},
            "anomaly_kind": {"enum": ["none", "amplitude", "spread", "both"]},
            "sensor_check": {"type": "string"},
            "failure_mode": {"type": "string"},
            "state": {"type": "object", "required": ["zone", "risk_level", "anomaly", "sensor"],
                      "properties": {"zone": {"type": "string"},
                                     "risk_level": {"type": "integer"},
                                     "anomaly": {"type": "boolean"},
                                     "sensor": {"type": "string"}}},
        },
    }
    update = {
        "type": "object",
        "required": ["type", "schema", "seq", "time_s", "window", "components", "latency_s",
                     "malformed_lines", "dropped_samples"],
        "properties": {
            "type": {"const": "update"}, "schema": {"const": SCHEMA_ID},
            "seq": {"type": "integer", "minimum": 1},
            "time_s": {"type": "number"},
            "latency_s": {"type": "number", "minimum": 0},
            "malformed_lines": {"type": "integer", "minimum": 0},
            "dropped_samples": {"type": "integer", "minimum": 0},
            "window": {"type": "object",
                       "required": ["start_s", "end_s", "cycles", "rpm", "speed_source",
                                    "phase_source"],
                       "properties": {"start_s": {"type": "number"},
                                      "end_s": {"type": "number"},
                                      "cycles": {"type": "integer", "minimum": 1},
                                      "rpm": {"type": "number", "exclusiveMinimum": 0},
                                      "speed_source": {"type": "string"},
                                      "phase_source": {"type": "string"}}},
            "components": {"type": "object", "minProperties": 1,
                           "propertyNames": {"enum": list(COMPONENTS)},
                           "additionalProperties": comp},
        },
    }
    event = {
        "type": "object",
        "required": ["type", "schema", "seq", "time_s", "kind", "component", "from", "to",
                     "reason"],
        "properties": {
            "type": {"const": "event"}, "schema": {"const": SCHEMA_ID},
            "seq": {"type": "integer", "minimum": 1},
            "time_s": {"type": "number"},
            "kind": {"enum": ["zone", "risk_level", "anomaly", "sensor", "gap", "malformed",
                              "window", "baseline", "stall", "restart", "start",
                              "stop"]},
            "component": {"type": ["string", "null"]},
            "from": {}, "to": {},
            "reason": {"type": "string", "minLength": 1},
        },
    }
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": SCHEMA_ID, "oneOf": [update, event]}


@dataclass(frozen=True)
class MonitorSettings:
    """Window, hysteresis and output settings (defaults: module constants).

    Attributes
    ----------
    window_cycles : int
        Complete engine cycles per window (>= 10, the record processing's minimum).
    hop_cycles : int
        Cycles between updates (1..window_cycles).
    margin : float
        Hysteresis margin past a limit [-].
    confirm : int
        Consecutive windows that confirm a change.
    segment_minutes, keep_hours : float
        Rolling record: minutes per segment file, hours kept.
    """

    window_cycles: int = DEFAULT_WINDOW_CYCLES
    hop_cycles: int = DEFAULT_HOP_CYCLES
    margin: float = HYSTERESIS_MARGIN
    confirm: int = CONFIRM_WINDOWS
    segment_minutes: float = SEGMENT_MINUTES
    keep_hours: float = KEEP_HOURS

    def __post_init__(self) -> None:
        from enginehealth.measurement.validate import MIN_CYCLES

        if not MIN_CYCLES <= self.window_cycles <= 10_000:
            raise ConfigError(f"--window {self.window_cycles}: give {MIN_CYCLES}..10000 "
                              "engine cycles (the record processing needs at least "
                              f"{MIN_CYCLES})")
        if not 1 <= self.hop_cycles <= self.window_cycles:
            raise ConfigError(f"--hop {self.hop_cycles}: give 1..{self.window_cycles} cycles "
                              "(at most the window)")
        if not 0.0 <= self.margin < 1.0 or self.confirm < 1:
            raise ConfigError("hysteresis: margin must be in [0, 1) and confirm >= 1")
        if not (0 < self.segment_minutes <= 1440 and 0 < self.keep_hours <= 24 * 366):
            raise ConfigError("rolling record: segment minutes 0..1440, hours kept 0..8784")


# --------------------------------------------------------------------------------------
# hysteresis
# --------------------------------------------------------------------------------------

@dataclass
class Debounced:
    """One debounced state (module docstring, "Hysteresis").

    Attributes
    ----------
    state : object
        The state reported (None before the first window).
    pending : object
        A different value seen in the last ``count`` consecutive windows.
    """

    state: Any = None
    pending: Any = None
    count: int = 0

    def update(self, value: Any, clear: bool, confirm: int) -> bool:
        """Feed one window's value; ``clear``: it is past the limit by the margin.
        Returns whether the state changed."""
        if self.state is None or value == self.state:
            self.state, self.pending, self.count = value, None, 0
            return False  # the first value sets the state; the caller reports it
        self.count = self.count + 1 if value == self.pending else 1
        self.pending = value
        if clear or self.count >= confirm:
            self.state, self.pending, self.count = value, None, 0
            return True
        return False


def past_limit(value: float, old_index: int, new_index: int, cuts: tuple[float, ...],
               margin: float) -> bool:
    """Whether ``value`` lies past every cut between band ``old_index`` and band
    ``new_index`` by more than ``margin`` of the cut (bands ``i`` lie between ``cuts[i-1]``
    and ``cuts[i]``)."""
    if not math.isfinite(value):
        return False
    if new_index > old_index:
        return value >= cuts[new_index - 1] * (1.0 + margin)
    if new_index < old_index:
        return value <= cuts[new_index] * (1.0 - margin)
    return False


# --------------------------------------------------------------------------------------
# rolling record
# --------------------------------------------------------------------------------------

class RollingLog:
    """``--out DIR``: update segments of the last hours and the run's event log, each file
    replaced atomically (module docstring, "Output").

    Parameters
    ----------
    out : path
        Directory (created if missing).
    settings : MonitorSettings
        Segment length and hours kept.
    clock : callable
        Wall-clock time [s since the epoch] (injectable for tests).
    """

    def __init__(self, out: str | Path, settings: MonitorSettings,
                 clock: Callable[[], float] = time.time) -> None:
        self.out = Path(out)
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--out {out}: cannot create the directory "
                              f"({exc.strerror or exc})") from None
        if not self.out.is_dir():
            raise ConfigError(f"--out {out}: is not a directory")
        self.settings = settings
        self.clock = clock
        self.keep = max(1, math.ceil(settings.keep_hours * 60.0 / settings.segment_minutes))
        self.events: list[str] = []
        self.lines: list[str] = []
        self.segment: Path | None = None
        self.written: list[str] = []  # names of the segments this run wrote, oldest first
        self.segment_start = 0.0
        self.last_flush = -math.inf

    def _new_segment(self, now: float) -> None:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(now))
        self.segment, self.segment_start, self.lines = \
            self.out / f"updates-{stamp}.jsonl", now, []
        if self.segment.name not in self.written:
            self.written.append(self.segment.name)

    def add(self, line: Mapping[str, Any], text: str) -> None:
        """Record one line (an update goes to the segment, an event to both)."""
        now = self.clock()
        if self.segment is None or now - self.segment_start >= 60.0 * self.settings.segment_minutes:
            if self.segment is not None:
                self.flush()
            self._new_segment(now)
            self._prune()
        self.lines.append(text)
        if line.get("type") == "event":
            self.events.append(text)
            if len(self.events) > MAX_LOGGED_EVENTS:  # the first (the start) stays
                del self.events[1:len(self.events) - MAX_LOGGED_EVENTS + 1]
            if now - self.last_flush >= EVENT_FLUSH_S:
                self.flush()
        elif now - self.last_flush >= FLUSH_S:
            self.flush()

    def flush(self) -> None:
        """Write the current segment and the event log (atomically)."""
        self.last_flush = self.clock()
        if self.segment is not None:
            with atomic_file(self.segment, follow_links=False) as fh:
                fh.write("".join(t + "\n" for t in self.lines))
        with atomic_file(self.out / "events.jsonl", follow_links=False) as fh:
            fh.write("".join(t + "\n" for t in self.events))

    def _prune(self) -> None:
        """Remove this run's oldest segments beyond those kept; never a file it did not
        write, whatever its name (5 of 40 planted look-alikes were deleted)."""
        while len(self.written) > self.keep:
            (self.out / self.written.pop(0)).unlink(missing_ok=True)


# --------------------------------------------------------------------------------------
# the monitor
# --------------------------------------------------------------------------------------

@dataclass
class MonitorSummary:
    """What a run did: counts, and the reason it stopped."""

    updates: int = 0
    events: int = 0
    malformed_lines: int = 0
    dropped_samples: int = 0
    gaps: int = 0
    samples: int = 0
    stopped: str = ""
    stalled_s: float | None = None
    #: Why no window was judged, when none was (set when the run ends); empty otherwise.
    not_judged: str = ""
    latencies_s: deque[float] = field(default_factory=lambda: deque(maxlen=MAX_LATENCIES),
                                      repr=False)
    #: Events of a repeating kind that were only counted (:data:`EVENT_BURST`).
    events_counted: int = 0
    busy_s: float = 0.0


class _Samples:
    """The buffered rows of a stream: appended at the end and dropped from the front in
    amortised constant time per row (a concatenation per read made buffering quadratic,
    issue 26 item 10). ``rows`` is a view, valid until the next change."""

    def __init__(self, width: int) -> None:
        self._a = np.empty((1024, width))
        self._lo = self._n = 0

    @property
    def rows(self) -> np.ndarray:
        return self._a[self._lo:self._lo + self._n]

    def __len__(self) -> int:
        return self._n

    def append(self, values: np.ndarray) -> None:
        k = values.shape[0]
        if self._lo + self._n + k > self._a.shape[0]:
            if self._n + k > self._a.shape[0] // 2:  # grow: at least half stays free
                a = np.empty((2 * (self._n + k), self._a.shape[1]))
                a[:self._n] = self.rows
                self._a = a
            else:  # move to the front (numpy copies overlapping slices safely)
                self._a[:self._n] = self.rows
            self._lo = 0
        self._a[self._lo + self._n:self._lo + self._n + k] = values
        self._n += k

    def drop(self, k: int) -> None:
        """Drop the oldest ``k`` rows."""
        k = min(max(k, 0), self._n)
        self._lo += k
        self._n -= k

    def clear(self) -> None:
        self.__init__(self._a.shape[1])  # type: ignore[misc]


def _num(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


class StreamMonitor:
    """The monitoring state of one stream: buffer, baseline, debounced states.

    Parameters
    ----------
    layout : Layout
        The stream's columns (from its decoder).
    fs_hz : float
        Sample rate [Hz].
    project : Project
        Parameters (model baseline) and inference settings (zones, likelihoods).
    rpm : float, optional
        Engine speed [rev/min] when the stream has no pulse or rpm column.
    baseline : path, optional
        A fingerprint or an earlier record instead of the model's healthy engine.
    settings : MonitorSettings
        Window and hysteresis.
    runtime : Runtime, optional
        Built model for the model baseline.
    load : float, optional
        Engine load for the model baseline.
    name : str
        The stream, for messages.
    emit : callable
        Receives every line (a dict).
    """

    def __init__(self, layout: Layout, fs_hz: float, project: Project, *,
                 rpm: float | None = None, baseline: str | Path | None = None,
                 settings: MonitorSettings | None = None, runtime: Runtime | None = None,
                 load: float | None = None, name: str = "stream",
                 emit: Callable[[dict[str, Any]], None] = lambda line: None) -> None:
        from enginehealth.inference.risk.knowledge import load_knowledge

        self.layout, self.fs_hz, self.project = layout, float(fs_hz), project
        self.rpm_given, self.baseline_path = rpm, baseline
        self.settings = settings or MonitorSettings()
        self.runtime = runtime if runtime is not None else Runtime()
        self.load, self.name, self.emit = load, name, emit
        self.knowledge = load_knowledge()
        self.summary = MonitorSummary()
        self.width = len(layout.specs)
        self.vib = [i for i, s in enumerate(layout.specs) if s.kind == "vibration"]
        self.pulse = next((i for i, s in enumerate(layout.specs) if s.kind == "pulse"), None)
        self.rpm_col = next((i for i, s in enumerate(layout.specs) if s.kind == "rpm"), None)
        # the columns, then 1.0 where a row was filled in over a gap
        self.samples = _Samples(self.width + 1)
        self.cap = max(1, MAX_BUFFER_VALUES // (self.width + 1))  # most rows buffered
        self.buf_start = 0          # stream sample index of buf[0]
        self.speed_seen = 0         # sample index where a speed was last known
        self.holding: str | None = None  # why windows are not judged now (said once)
        self.arrivals: list[tuple[int, float]] = []  # (last index of a block, arrival)
        self.next_index = 0         # index the next sample should have
        self.last_update_end = -1   # last sample index covered by an update
        self.next_end: int | None = None  # one past the last sample of the next window
        self.rpm: float | None = rpm
        self.base: Any = None       # (rpm, samples_per_cycle, VibrationRecord, label)
        self.states: dict[str, dict[str, Debounced]] = {}
        self.seq = 0
        self.reported_malformed = 0
        self.first_malformed: Any = None   # the first Malformed line, for the end
        self.windows_refused = 0
        self.last_refusal = ""
        self.reopened = False       # the source started again; no sample since
        # per repeating kind: [period start, shown in it, counted since, the last counted]
        self.limits: dict[str, list[Any]] = {}

    # -- lines -------------------------------------------------------------------------
    def _line(self, line_type: str, **fields: Any) -> dict[str, Any]:
        self.seq += 1
        line = {"type": line_type, "schema": SCHEMA_ID, "seq": self.seq, **fields}
        self.emit(line)
        return line

    def event(self, kind: str, reason: str, component: str | None = None,
              old: Any = None, new: Any = None, time_s: float | None = None) -> None:
        """Emit one event line (at most :data:`EVENT_BURST` of a repeating kind per
        :data:`EVENT_PERIOD_S` of stream time: the rest are counted, and said)."""
        t = time_s if time_s is not None else self.next_index / self.fs_hz
        if kind in RATE_LIMITED:
            lim = self.limits.setdefault(kind, [-math.inf, 0, 0, ""])
            if t - lim[0] >= EVENT_PERIOD_S:
                if lim[2]:
                    reason += (f" ({lim[2]} more {kind} events since {lim[0]:.3f} s were "
                               "only counted)")
                lim[:] = [t, 0, 0, ""]
            if lim[1] >= EVENT_BURST:
                lim[2], lim[3] = lim[2] + 1, reason
                self.summary.events_counted += 1
                return
            lim[1] += 1
            if lim[1] == EVENT_BURST:
                reason += (f" (further {kind} events in the next {EVENT_PERIOD_S:g} s of "
                           "stream are only counted)")
        self.summary.events += 1
        self._line("event", time_s=round(t, 6), kind=kind, component=component,
                   **{"from": old, "to": new}, reason=reason)

    # -- input -------------------------------------------------------------------------
    def feed(self, block: Block) -> None:
        """Take one decoded block; run every update it completes."""
        for m in block.malformed:
            self.summary.malformed_lines += 1
            if self.first_malformed is None:
                self.first_malformed = m
            if self.reported_malformed < MAX_REPORTED_MALFORMED:
                self.reported_malformed += 1
                more = (" (further malformed lines are only counted)"
                        if self.reported_malformed == MAX_REPORTED_MALFORMED else "")
                self.event("malformed", f"{self.name}: line {m.line} dropped: {m.reason}{more}",
                           new=m.line)
        if block.reopened:  # a followed file truncated or replaced: never spliced
            self._reset(self.next_index, f"{block.reopened}, a new time base", kind="restart")
            self.reopened = True
        if block.values.shape[0] == 0:
            return
        self.summary.samples += int(block.index.size)
        cuts = [0, *block.restarts, block.index.size]
        for k, (lo, hi) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
            if k and hi > lo and not (self.reopened and lo == 0):  # said by the restart
                self._reset(int(block.index[lo]), "the stream restarted (its clock went back "
                            "or the header came again)")
            self._segment(block.values[lo:hi], block.index[lo:hi], block.arrival_s)

    def _segment(self, values: np.ndarray, index: np.ndarray, arrival: float) -> None:
        """Continuous samples; a jump of the sample index is a gap."""
        jumps = np.flatnonzero(np.diff(np.concatenate(([self.next_index - 1], index))) > 1)
        start = 0
        for j in jumps:
            self._append(values[start:j], index[start:j], arrival)
            self._gap(int(index[j]), values[j])
            start = j
        self._append(values[start:], index[start:], arrival)

    def _gap(self, index: int, first: np.ndarray) -> None:
        missing = index - self.next_index
        self.summary.dropped_samples += missing
        if missing <= MAX_FILL_S * self.fs_hz and len(self.samples):
            last = self.buf[-1, :self.width]
            w = (np.arange(1, missing + 1) / (missing + 1))[:, None]
            fill = last[None, :] * (1 - w) + first[None, :] * w
            self.samples.append(np.column_stack([fill, np.ones(missing)]))
            self.next_index = index
            return
        self._reset(index, f"{missing} samples ({missing / self.fs_hz:.3g} s) missing before "
                    f"sample {index}; longer than {MAX_FILL_S * 1e3:g} ms", missing)

    def _reset(self, index: int, why: str, missing: int = 0, kind: str = "gap") -> None:
        """A gap (or restart) event; the window starts again at sample ``index``."""
        self.summary.gaps += 1
        self.event(kind, f"{why}, so the window starts again" if kind != "gap" else
                   f"{self.name}: {why}, so the window starts again", new=missing,
                   time_s=index / self.fs_hz)
        self.samples.clear()
        self.buf_start = index
        self.speed_seen = index
        self.next_index = index
        self.arrivals = []
        self.next_end = None

    def _append(self, values: np.ndarray, index: np.ndarray, arrival: float) -> None:
        if not index.size:
            return
        self.reopened = False
        if not len(self.samples):
            self.buf_start = int(index[0])
        self.samples.append(np.column_stack([values, np.zeros(values.shape[0])]))
        self.next_index = int(index[-1]) + 1
        self.arrivals.append((self.next_index - 1, arrival))
        if len(self.samples) > self.cap:  # the memory bound: keep the newest
            self._trim(self.cap)
        self._run_updates()

    @property
    def buf(self) -> np.ndarray:
        """The buffered samples (a view; stream index of row 0: ``buf_start``), one
        column per data column and a last one that is 1.0 where a row was filled in."""
        return self.samples.rows

    def _hold(self, why: str | None) -> None:
        """Say once why windows are not judged now (again when the reason changes)."""
        if why is not None and why != self.holding:
            self.windows_refused, self.last_refusal = self.windows_refused + 1, why
            self.event("window", f"{self.name}: {why}")
        self.holding = why

    # -- windows -----------------------------------------------------------------------
    def _speed_guess(self) -> float | None:
        if self.rpm is not None:
            return self.rpm
        from enginehealth.measurement.processing import pulse_edges

        if self.pulse is not None and self.buf.shape[0] > self.fs_hz * 0.5:
            p = self.buf[:, self.pulse]
            ok = np.isfinite(p)
            try:  # a flat or missing pulse: try the other ways below
                edges = pulse_edges(p[ok] if not ok.all() else p, self.fs_hz, self.name,
                                    self.layout.specs[self.pulse].column) \
                    if ok.sum() > 2 else np.empty(0)
            except InputError:
                edges = np.empty(0)
            per = self.layout.specs[self.pulse].pulses_per_cycle
            if edges.size >= 3:
                return cycle.CYCLE_SECONDS_RPM / (per * float(np.median(np.diff(edges))))
        if self.rpm_col is not None and self.buf.shape[0] > self.fs_hz * 0.1:
            v = self.buf[:, self.rpm_col]
            v = v[np.isfinite(v)]
            if v.size and 1.0 <= float(np.mean(v)) <= 20_000.0:
                return float(np.mean(v))
        if self.next_index - self.speed_seen > self.fs_hz * 30:
            raise InputError(f"{self.name}: no engine speed after 30 s of stream: give --rpm, "
                             "or add an 'rpm' or 'tdc_pulse' / 'rev_pulse' column")
        return None

    def _sizes(self, rpm: float) -> tuple[int, int]:
        per_cycle = cycle.CYCLE_SECONDS_RPM / rpm * self.fs_hz
        extra = 2.0 if self.pulse is not None else 0.02
        return (int(math.ceil((self.settings.window_cycles + extra) * per_cycle)),
                int(round(self.settings.hop_cycles * per_cycle)))

    def _run_updates(self) -> None:
        """Judge every window whose last sample has arrived. Windows end on a fixed grid
        of the stream (the first one window after the stream's start or a gap, then one
        hop apart), so what is judged does not depend on how the stream was cut into
        reads."""
        while True:
            rpm = self._speed_guess()
            if rpm is None:
                return
            self.speed_seen = self.next_index
            n_win, n_hop = self._sizes(rpm)
            lo_rpm, hi_rpm = SPEED_RANGE_RPM
            why = None
            if not lo_rpm <= rpm <= hi_rpm:
                why = (f"engine speed {rpm:.4g} rpm is outside {lo_rpm:g}..{hi_rpm:g} rpm: "
                       "windows are not judged until it is back")
            elif n_win > self.cap:
                why = (f"a window of {self.settings.window_cycles} cycles at {rpm:.0f} rpm "
                       f"holds {n_win} samples x {self.width} columns, more than "
                       f"{MAX_BUFFER_VALUES} values: give a shorter --window or a lower "
                       "sample rate")
            if why is not None:
                # never buffer a window of minutes or of gigabytes: keep what one at the
                # slowest speed judged needs, and say so once
                self._trim(min(self.cap, self._sizes(lo_rpm)[0]))
                self.next_end = None
                self._hold(why)
                return
            self._hold(None)
            end = self.buf_start + self.buf.shape[0]  # one past the last buffered index
            if self.next_end is None or self.next_end - n_win < self.buf_start:
                self.next_end = self.buf_start + n_win
            if end < self.next_end:
                return
            stop = self.next_end
            lo = stop - n_win - self.buf_start
            t0 = time.perf_counter()
            self._update(self.buf[lo:lo + n_win].copy(), stop - n_win, rpm)
            self.summary.busy_s += time.perf_counter() - t0
            self.last_update_end = stop - 1
            self.next_end = stop + n_hop
            # keep what the next window needs: from its start on
            self._trim(end - (self.next_end - n_win))

    def _trim(self, keep: int) -> None:
        """Keep the newest ``keep`` samples (and the arrival times that cover them)."""
        drop = len(self.samples) - max(keep, 0)
        if drop > 0:
            self.samples.drop(drop)
            self.buf_start += drop
        first = self.buf_start
        self.arrivals = [a for a in self.arrivals if a[0] >= first] or self.arrivals[-1:]

    def _arrival_of(self, index: int) -> float:
        for last, t in self.arrivals:
            if last >= index:
                return t
        return self.arrivals[-1][1] if self.arrivals else time.monotonic()

    def _window_record(self, win: np.ndarray, start: int) -> tuple[Record, dict[str, str]]:
        """The window as a record; channels not usable in it -> reason."""
        channels: list[Channel] = []
        unusable: dict[str, str] = {}
        for i, spec in enumerate(self.layout.specs):
            x = win[:, i]
            bad = ~np.isfinite(x)
            if bad.any():
                frac = float(bad.mean())
                if spec.kind == "vibration" and frac > MAX_NAN_FRACTION:
                    unusable[spec.component or ""] = (  # 1.4 % is not "1 %", nor none valid
                        f"{self.name}: {spec.column}: no valid samples from the sensor"
                        if bad.all() else
                        f"{self.name}: {spec.column}: {frac:.1%} of the window's samples are "
                        f"not finite (more than {MAX_NAN_FRACTION:.0%} are not filled in)")
                    continue
                if bad.all():
                    x = np.zeros_like(x)
                else:
                    k = np.arange(x.size)
                    x = np.interp(k, k[~bad], x[~bad])
            channels.append(Channel(spec, np.ascontiguousarray(x), self.layout.full_scale[i]))
        rec = Record(path=f"{self.name} [{start / self.fs_hz:.3f} s]", fs_hz=self.fs_hz,
                     t0_s=start / self.fs_hz, channels=tuple(channels), lines=False)
        return rec, unusable

    def _baseline_for(self, rpm: float, samples_per_cycle: int | None) -> Any:
        """(rpm, S, record, label) of the baseline near ``rpm`` (built again when the speed
        moved more than :data:`SPEED_REBASE`)."""
        from enginehealth.measurement.processing import analysis_samples_per_cycle

        if self.base is not None and abs(rpm / self.base[0] - 1.0) <= SPEED_REBASE:
            return self.base
        from enginehealth.jobs.assess import model_baseline, record_of
        from enginehealth.measurement.processing import analyse_record

        S = samples_per_cycle or analysis_samples_per_cycle(rpm)
        old = self.base
        path = self.baseline_path
        if path is None:
            rpm_b = round(rpm / 0.1) * 0.1
            S = analysis_samples_per_cycle(rpm_b)
            _, res = model_baseline(rpm_b, S, self.project.measured_params, None, self.name,
                                    self.runtime, self.load)
            rec, label = res.record, f"{res.scenario} (the model's healthy engine)"
        else:
            from enginehealth.inference.diagnosis.fingerprint import (
                is_fingerprint,
                load_fingerprint,
            )
            from enginehealth.measurement.records import read_record

            if is_fingerprint(path):
                fp = load_fingerprint(path)
                rpm_b = float(fp.rpm) if abs(rpm / fp.rpm - 1) <= SPEED_REBASE else rpm
                S = analysis_samples_per_cycle(rpm_b)
                fs = S * rpm_b / cycle.CYCLE_SECONDS_RPM
                rec = fp.to_record(rpm_b, fs, self.settings.window_cycles, name="baseline")
                comps = [c for c in rec.components]
                rec = dataclasses.replace(rec, provenance={**rec.provenance, "sync_levels": {
                    c: fp.sync_levels(c) for c in comps}})
                label = f"fingerprint {path} ({fp.rpm:g} rpm)"
            else:
                a = analyse_record(read_record(path), rpm=self.rpm_given)
                if abs(rpm / a.rpm - 1.0) > SPEED_REBASE:
                    raise InputError(f"{path}: baseline record runs at {a.rpm:g} rpm, the "
                                     f"stream at {rpm:g} rpm (more than {SPEED_REBASE:.0%} "
                                     "apart); compare records taken at the same speed")
                rpm_b, S = a.rpm, a.samples_per_cycle
                rec, label = record_of("baseline", a), f"record {path} ({a.rpm:g} rpm)"
        self.base = (rpm_b, S, rec, label)
        self.event("baseline", f"judged against {label}" + (
            f"; the speed moved from {old[0]:g} to {rpm:.1f} rpm" if old else ""),
            old=old[0] if old else None, new=rpm_b)
        return self.base

    def _update(self, win: np.ndarray, start: int, rpm: float) -> None:
        from enginehealth.inference.diagnosis.pipeline import diagnose
        from enginehealth.jobs.assess import phase_source, raw_sensor_checks, record_of
        from enginehealth.measurement.processing import analyse_record

        t_end = (start + win.shape[0]) / self.fs_hz
        rec, unusable = self._window_record(win, start)
        filled = float(win[:, -1].mean())
        try:
            if filled > MAX_FILL_FRACTION:  # mostly made up: never judged (issue 26 item 8)
                raise InputError(f"{filled:.1%} of its samples were filled in over gaps, more "
                                 f"than {MAX_FILL_FRACTION:.0%}")
            if not rec.vibration:
                raise InputError(f"{self.name}: no vibration channel with valid samples")
            rpm_b, S, base, _ = self._baseline_for(rpm, None)
            a = analyse_record(rec, rpm=self.rpm_given, samples_per_cycle=S)
            if abs(a.rpm / rpm_b - 1.0) > SPEED_REBASE:
                rpm_b, S, base, _ = self._baseline_for(a.rpm, None)
                a = analyse_record(rec, rpm=self.rpm_given, samples_per_cycle=S)
            checks = raw_sensor_checks(rec, a)
            measured_rpm = a.rpm
            a = dataclasses.replace(a, rpm=rpm_b, fs_hz=S * rpm_b / cycle.CYCLE_SECONDS_RPM)
            r = record_of("window", a, checks)
            base = dataclasses.replace(base, velocity_mm_s={
                c: v for c, v in base.velocity_mm_s.items() if c in r.components})
            d = diagnose([r], {"window": base}, self.project.inference, self.knowledge)
        except InputError as exc:
            self.windows_refused, self.last_refusal = self.windows_refused + 1, str(exc)
            self.event("window", f"window ending at {t_end:.3f} s not judged: {exc}",
                       time_s=t_end)
            return
        except (ValueError, ArithmeticError, IndexError) as exc:  # keep watching: say so
            self.windows_refused += 1
            self.last_refusal = f"internal error {type(exc).__name__}: {exc}"
            self.event("window", f"window ending at {t_end:.3f} s not judged: internal "
                       f"error {type(exc).__name__}: {exc} (please report it)", time_s=t_end)
            return
        if self.rpm_given is None or self.pulse is not None:
            self.rpm = measured_rpm
        judged = d.of("window")
        comps: dict[str, Any] = {}
        for c in COMPONENTS:
            if c in judged:
                j = judged[c]
                comps[c] = {
                    "vrms_mm_s": _num(j.vrms_mm_s), "zone": j.zone, "impact": _num(j.impact),
                    "risk_score": _num(j.risk_score), "risk_level": int(j.risk_level),
                    "anomaly": bool(j.anomaly.flag), "anomaly_kind": j.anomaly.kind,
                    "deviation_ratio": _num(j.anomaly.deviation_ratio),
                    "sensor_check": j.sensor_check, "failure_mode": j.failure_mode}
            elif c in unusable:
                comps[c] = {"vrms_mm_s": None, "zone": "not judged", "impact": None,
                            "risk_score": None, "risk_level": 0, "anomaly": False,
                            "anomaly_kind": "none", "deviation_ratio": None,
                            "sensor_check": unusable[c], "failure_mode": "sensor fault"}
        for c, row in comps.items():
            row["state"] = self.observe(c, row, t_end)
        first_new = max(self.last_update_end + 1, start)
        latency = max(0.0, time.monotonic() - self._arrival_of(first_new))
        self.summary.updates += 1
        self.summary.latencies_s.append(latency)
        self._line("update", time_s=round(t_end, 6),
                   window={"start_s": round(start / self.fs_hz, 6), "end_s": round(t_end, 6),
                           "cycles": int(a.n_cycles), "rpm": round(float(measured_rpm), 3),
                           "speed_source": a.speed.source,
                           "phase_source": d.phase["window"].source if "window" in d.phase
                           else phase_source(a)},
                   components=comps, latency_s=round(latency, 6),
                   malformed_lines=self.summary.malformed_lines,
                   dropped_samples=self.summary.dropped_samples)

    def observe(self, c: str, row: Mapping[str, Any], t: float) -> dict[str, Any]:
        """Feed one window's judgement of component ``c`` (the fields of an update's
        ``components.<c>``) through the hysteresis; emit an event for each state that
        changes; return the debounced states."""
        from enginehealth.inference.risk.zones import ZONE_NAMES, get_zone_table

        st = self.states.setdefault(c, {k: Debounced() for k in NORMAL})
        s = self.settings
        table = get_zone_table(self.project.inference.zone_table)
        sensor = "ok" if row["sensor_check"] == "ok" else row["sensor_check"]
        sensor_key = "ok" if sensor == "ok" else "fault"
        values: dict[str, tuple[Any, bool, str]] = {}
        v = row["vrms_mm_s"]
        if sensor == "ok" and v is not None:
            zones = list(ZONE_NAMES)
            old = st["zone"].state
            clear = old in zones and row["zone"] in zones and past_limit(
                v, zones.index(old), zones.index(row["zone"]), tuple(table.limits_mm_s),
                s.margin)
            values["zone"] = (row["zone"], clear, f"velocity RMS {v:.3g} mm/s "
                              f"({'past the limit by more than the margin' if clear else 'held'})")
            score = row["risk_score"]
            old_l = st["risk_level"].state
            clear_l = (score is not None and isinstance(old_l, int) and old_l >= 1
                       and past_limit(score, old_l - 1, row["risk_level"] - 1, RISK_CUTS,
                                      s.margin))
            values["risk_level"] = (row["risk_level"], clear_l, f"risk score {score:.3g}"
                                    if score is not None else "risk")
            ratio = row["deviation_ratio"]
            clear_a = bool(row["anomaly"]) and ratio is not None and \
                ratio >= DEFAULT_THRESHOLDS.overall_ratio * (1.0 + s.margin)
            values["anomaly"] = (row["anomaly"], clear_a,
                                 f"{row['anomaly_kind']} anomaly, {v:.3g} mm/s, "
                                 f"x{row['deviation_ratio'] or math.nan:.2f} the baseline; "
                                 f"{row['failure_mode']}" if row["anomaly"] else
                                 f"back within the baseline (x{row['deviation_ratio'] or 0:.2f})")
        values["sensor"] = (sensor_key, False, sensor if sensor != "ok" else "sensor reads again")
        for key, (value, clear, why) in values.items():
            deb = st[key]
            old = deb.state
            changed = deb.update(value, clear, s.confirm)
            if old is None and value != NORMAL[key]:
                self.event(key, f"{c}: at start: {why}", c, None, value, t)
            elif changed:
                how = "at once (past the limit by the margin)" if clear else \
                    f"held for {s.confirm} windows"
                self.event(key, f"{c}: {why}; {how}", c, old, value, t)
        return {k: st[k].state for k in NORMAL}

    def prepare(self, rpm: float) -> None:
        """Build the baseline for ``rpm`` before the first window (so that the first
        update does not wait for the model baseline's simulation)."""
        try:
            self._baseline_for(float(rpm), None)
        except InputError as exc:  # e.g. outside the model's range: the window says so
            self.event("baseline", f"no baseline yet: {exc}")

    def why_nothing_judged(self) -> str:
        """Why no window has been judged ("" once one has): every window refused (the
        last reason), malformed lines (the first), too few continuous samples for a
        window, or no engine speed."""
        s = self.summary
        if s.updates:
            return ""
        if self.windows_refused:
            return (f"all {self.windows_refused} windows were refused (the last: "
                    f"{self.last_refusal})")
        parts = []
        if self.first_malformed is not None:
            m = self.first_malformed
            parts.append(f"{s.malformed_lines} malformed lines were dropped (the first, line "
                         f"{m.line}: {m.reason})")
        try:
            rpm = self._speed_guess()
        except InputError:
            rpm = None
        usable = f"{s.samples} samples ({s.samples / self.fs_hz:.3g} s) were usable"
        if s.gaps:
            usable += f" and {s.gaps} gaps started the window again"
        if rpm is None:
            parts.append(f"{usable} and no engine speed was found in them (give --rpm, or "
                         "add an rpm or tdc_pulse / rev_pulse column)")
        else:
            n_win = self._sizes(rpm)[0]
            parts.append(f"{usable}; a window needs {n_win} continuous samples "
                         f"({n_win / self.fs_hz:.3g} s: {self.settings.window_cycles} cycles "
                         f"at {rpm:.0f} rpm)")
        return "; ".join(parts)

    def close(self, reason: str) -> None:
        """Emit the stop event (saying why, when no window was judged)."""
        self.summary.stopped = reason
        self.summary.not_judged = self.why_nothing_judged()
        why = f"; nothing was judged: {self.summary.not_judged}" if self.summary.not_judged \
            else ""
        for kind, (since, _, n, last) in sorted(self.limits.items()):
            if n:  # the counted ones, said once
                self.summary.events += 1
                self._line("event", time_s=round(self.next_index / self.fs_hz, 6), kind=kind,
                           component=None, **{"from": None, "to": n},
                           reason=f"{n} more {kind} events since {since:.3f} s were only "
                           f"counted (the last: {last})")
        self.event("stop", f"{self.name}: {reason} after {self.summary.updates} updates, "
                   f"{self.summary.samples} samples, {self.summary.malformed_lines} malformed "
                   f"lines, {self.summary.dropped_samples} dropped samples{why}")


def live_table(update: Mapping[str, Any] | None,
               events: Sequence[Mapping[str, Any]] = ()) -> str:
    """The terminal view: the last update as a compact table (debounced states) and the
    last events, one line each."""
    from tabulate import tabulate

    parts = []
    if update:
        w = update["window"]
        parts.append(f"t = {update['time_s']:.2f} s   {w['rpm']:.1f} rpm ({w['speed_source']})"
                     f"   update {update['seq']}   latency {update['latency_s'] * 1e3:.0f} ms"
                     f"   malformed {update['malformed_lines']}   dropped "
                     f"{update['dropped_samples']}")
        rows = [(c, "-" if v["vrms_mm_s"] is None else f"{v['vrms_mm_s']:.2f}",
                 v["state"]["zone"], v["state"]["risk_level"],
                 "ANOMALY" if v["state"]["anomaly"] else "-", v["state"]["sensor"],
                 v["failure_mode"]) for c, v in update["components"].items()]
        parts.append(tabulate(rows, headers=["component", "mm/s", "zone", "risk", "anomaly",
                                             "sensor", "failure mode"], tablefmt="simple"))
    parts += ["", "events:"]
    parts += [f"{e['time_s']:9.3f} s  {e['kind']:<10} {e['reason']}" for e in events]
    return "\n".join(parts) + "\n"


def monitor(source: str, *, project: Project | None = None, rpm: float | None = None,
            fs_hz: float | None = None, channel_map: str | Path | None = None,
            baseline: str | Path | None = None, settings: MonitorSettings | None = None,
            out: str | Path | None = None, load: float | None = None,
            runtime: Runtime | None = None, idle_timeout_s: float | None = None,
            emit: Callable[[dict[str, Any]], None] | None = None) -> MonitorSummary:
    """The ``monitor`` job: judge a live stream window by window until it ends.

    Parameters
    ----------
    source : str
        ``"-"`` (stdin), ``"tcp://HOST:PORT"`` or a file followed as it grows
        (:func:`enginehealth.measurement.stream.open_source`).
    project : Project, optional
        Parameters and inference settings (defaults).
    rpm : float, optional
        Engine speed [rev/min] for a stream without a pulse or rpm column.
    fs_hz : float, optional
        Sample rate [Hz]: required for raw frames and CSV without ``time_s``.
    channel_map : path, optional
        Channel map of raw float32 frames (without it the stream is CSV lines).
    baseline : path, optional
        Fingerprint or earlier record instead of the model's healthy engine.
    settings : MonitorSettings, optional
        Window, hop, hysteresis, rolling record.
    out : path, optional
        Directory of the rolling record and event log (module docstring).
    load : float, optional
        Engine load for the model baseline (0.75 by default).
    runtime : Runtime, optional
        Built model to reuse.
    idle_timeout_s : float, optional
        The stream ends after this long without new data [s], whatever the source (a
        silent TCP peer, a stopped pipe, a file no longer written): a ``stall`` event,
        then the stop event; without it the monitor waits for ever.
    emit : callable, optional
        Receives every line (update or event) as a dict.

    Returns
    -------
    MonitorSummary
        Counts; the run ends at the end of the stream, or by an exception (SIGINT,
        SIGTERM raise in the caller's thread) after the stop event is written. When no
        window was judged, ``not_judged`` says why (the command line then exits 1).

    Raises
    ------
    InputError, ConfigError
        A source that cannot be opened, a header not in the column grammar, a channel
        map, ``out`` not usable; a stream that ended or stalled before any sample (a
        stall still gives its ``stall`` and ``stop`` lines first).
    """
    from enginehealth.measurement.stream import blocks, decoder_for, open_source

    project = project or Project.load()
    settings = settings or MonitorSettings()
    log = RollingLog(out, settings) if out is not None else None
    user = emit or (lambda line: None)

    def emit_all(line: dict[str, Any]) -> None:
        user(line)
        if log is not None:
            log.add(line, json.dumps(line, separators=(",", ":"), allow_nan=False))

    src = open_source(source, idle_timeout_s=idle_timeout_s)
    mon: StreamMonitor | None = None
    reason = "stream ended"
    alone = 0  # lines written before a monitor exists (no header or rate yet)

    def lone(kind: str, text: str) -> None:
        nonlocal alone
        alone += 1
        emit_all({"type": "event", "schema": SCHEMA_ID, "seq": alone, "time_s": 0.0,
                  "kind": kind, "component": None, "from": None, "to": None,
                  "reason": f"{src.name}: {text}"})

    try:
        decoder = decoder_for(src.name, channel_map, fs_hz)
        pending: list[Block] = []
        for block in blocks(src, decoder):
            if mon is None:
                if decoder.layout is None or decoder.fs_hz is None:
                    pending.append(block)
                    continue
                mon = StreamMonitor(decoder.layout, decoder.fs_hz, project, rpm=rpm,
                                    baseline=baseline, settings=settings, runtime=runtime,
                                    load=load, name=src.name, emit=emit_all)
                mon.event("start", f"{src.name}: {len(decoder.layout.specs)} columns at "
                          f"{decoder.fs_hz:.6g} Hz; window {settings.window_cycles} cycles, "
                          f"update every {settings.hop_cycles} cycles")
                if rpm is not None:
                    mon.prepare(rpm)
                for b in pending:
                    if b.values.size or b.malformed or b.reopened:
                        mon.feed(b)
                pending = []
            mon.feed(block)
        if src.stalled_s is not None:
            why = (f"no data for {src.stalled_s:.3g} s (idle timeout {idle_timeout_s:g} s), "
                   "so the stream ends")
            reason = f"stalled: {why}"
            if mon is not None:
                mon.summary.stalled_s = src.stalled_s
                mon.event("stall", f"{src.name}: {why}", new=round(src.stalled_s, 3))
            else:  # no header or no sample rate yet: the lines by themselves
                lone("stall", why)
                raise InputError(f"{src.name}: {why}, before any sample (no header or no "
                                 "data)")
    except BaseException as exc:  # SIGINT / SIGTERM arrive as exceptions: close cleanly
        signum = getattr(exc, "signum", 2 if isinstance(exc, KeyboardInterrupt) else None)
        text = (str(exc).splitlines() or [type(exc).__name__])[0]
        if not reason.startswith("stalled"):  # a stall before any sample raises too
            reason = f"stopped by signal {signum}" if signum else f"stopped by an error: {text}"
        raise
    finally:
        src.close()
        if mon is not None:
            mon.close(reason)
        else:  # interrupted or ended before the header: the stop event all the same
            lone("stop", reason)
        if log is not None:
            log.flush()
    if mon is None:
        raise InputError(f"{src.name}: the stream ended before any sample (no header or no "
                         "data)")
    return mon.summary
