"""Sensor streams for live monitoring: where samples come from and how they are decoded.

Sources (:func:`open_source`)
-----------------------------
``-``
    standard input.
``tcp://HOST:PORT``
    a TCP server the monitor connects to (a logger's data port); the stream ends when the
    server closes the connection. The socket has TCP keepalive on (probes after
    :data:`KEEPALIVE_IDLE_S` of silence, :data:`KEEPALIVE_COUNT` unanswered ones end it
    with an error), so a peer whose host is gone does not hold it for ever.
``PATH``
    a file that may still be written: read from its start, then followed by name like
    ``tail -F`` (polled every :data:`FOLLOW_POLL_S`) until the process is stopped. A file
    truncated, rewritten in place (the :data:`TAIL_CHECK_BYTES` before the position
    changed) or replaced by a new one is read again from its start: a *reopened* block
    (:attr:`Block.reopened`), after which the rows are a new time base.

With ``idle_timeout_s`` every source ends when nothing new has arrived for that long (a
silent peer, a stopped pipe, a file no longer written); its ``stalled_s`` then says how
long it had been silent (None when it ended otherwise).

Formats
-------
*CSV lines* (the default): a header line in the column grammar of ``enginehealth assess``
(:mod:`enginehealth.measurement.records`: ``time_s``, ``<component>_<quantity>_<unit>``,
``rpm``, ``tdc_pulse`` / ``rev_pulse``), then one line per sample. Without ``time_s`` the
sample rate must be given (``--fs``); with ``time_s`` a rate given must agree with the
stamps' within :data:`RATE_CONFLICT` (the stamps then set the grid) or the stream is
refused. A line that cannot be used (wrong number of fields,
a cell that is not a number, a time stamp that does not increase, longer than
:data:`~enginehealth.measurement.records.MAX_LINE_BYTES`) is *malformed*: it is dropped,
counted and reported with its line number (line 1 is the header), never a traceback. A
non-finite value (``nan``, ``inf``, an empty cell) in a vibration column is kept as NaN
(the monitor treats a channel with NaN as not judged in that window).

*Raw frames* (with a channel map): interleaved little-endian float32 samples, one frame
per sample instant with one value per channel, channel ``k`` (counting from 1) described by
``[channels.k]`` of a channel map in the format of WAV records (``column``,
``full_scale``): the value written is multiplied by ``full_scale`` as a float WAV sample is.
The frame holds as many channels as the highest channel number in the map; channels not in
the map are skipped. The sample rate must be given (``--fs``).

Gaps
----
With a ``time_s`` column every line's sample index is ``round((t - t_first) fs)``, and a
line more than :data:`STEP_TOLERANCE` of a sample interval off it is malformed. Without
``--fs`` the rate ``fs`` is estimated from the first lines and then refined over the
longest span of the time base read so far (lines are taken in chunks of at most that
span), so that the rounding of printed time stamps averages out instead of drifting
lines off the grid. A jump of more than one index is a gap of ``jump - 1`` dropped
samples, which the monitor fills (short) or restarts its window after (long). A time
stamp more than :data:`RESTART_S` before the previous one, or the header line again, is
a *restart* (the logger started over): a new time base, and the monitor starts its
window again. A stamp more than :data:`MAX_JUMP_S` from the lines on both sides of it, or
ahead of the line before, is corrupt and dropped (until :data:`RATE_ROWS` such lines in a
row agree: the clock jumped, a new time base). Raw frames carry no time: a lost frame
cannot be seen, only a stream that stops.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import socket
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from enginehealth.errors import ConfigError, InputError
from enginehealth.measurement.records import (
    MAX_LINE_BYTES,
    TIME_COLUMN,
    ColumnSpec,
    load_channel_map,
    parse_column,
)
from enginehealth.measurement.validate import MAX_ABS_VALUE, MAX_SAMPLE_RATE_HZ

#: Largest read from a source at a time [bytes].
READ_BYTES = 1 << 20
#: How often a followed file is checked for new data [s].
FOLLOW_POLL_S = 0.05
#: Bytes before a followed file's read position checked again at each read: changed
#: bytes are a file rewritten in place (truncated, then written past the position).
TAIL_CHECK_BYTES = 256
#: Rows of time stamps the sample rate of a CSV stream without ``--fs`` is first estimated
#: from (then refined as the stream goes on, module docstring "Gaps").
RATE_ROWS = 64
#: Largest relative error of a time step before it is a gap or a malformed line [-]:
#: the record reader's uniformity tolerance (``validate.TIME_TOLERANCE``).
STEP_TOLERANCE = 0.25
#: Largest relative difference between a given sample rate (``--fs``) and the one of the
#: stream's own ``time_s`` [-]: beyond it the two contradict each other (a rate 1 % off
#: moves a line off its grid within 25 samples) and the stream is refused.
RATE_CONFLICT = 0.01
#: A time stamp this much after the previous one is corrupt and dropped [s] (unless
#: :data:`RATE_ROWS` lines in a row agree with it: then the clock jumped, a new time base).
MAX_JUMP_S = 3600.0
#: A time stamp this much before the previous one starts a new time base [s] (a logger
#: that restarted); smaller steps back are malformed lines.
RESTART_S = 1.0
#: Bytes of one raw sample.
FRAME_VALUE_BYTES = 4
#: Most channels of a raw frame (the highest channel number of a map); a map naming
#: channel 500000000 made a frame of 2 GB that was buffered for ever.
MAX_FRAME_CHANNELS = 1024
#: Longest wait of one read when no data is pending [s] (so that a stopped stream and a
#: signal are noticed).
READ_WAIT_S = 0.2
#: TCP keepalive of a ``tcp://`` source: silence before the first probe [s], interval of
#: the probes [s], unanswered probes that end the connection (Linux and macOS; elsewhere
#: the system's defaults).
KEEPALIVE_IDLE_S = 10
KEEPALIVE_INTERVAL_S = 5
KEEPALIVE_COUNT = 3

__all__ = [
    "FOLLOW_POLL_S",
    "READ_BYTES",
    "Block",
    "ByteSource",
    "CsvDecoder",
    "FrameDecoder",
    "Layout",
    "Malformed",
    "decoder_for",
    "open_source",
]


@dataclass(frozen=True)
class Layout:
    """What the columns of a stream hold.

    Attributes
    ----------
    specs : tuple of ColumnSpec
        The data columns (vibration, ``rpm``, pulse), in stream order; no time column.
    full_scale : tuple of (float or None)
        Full scale of each data column in its unit (raw frames: the channel map's), None
        where unknown.
    fs_hz : float or None
        Sample rate [Hz] when known before the data (``--fs``).
    has_time : bool
        Whether the stream carries ``time_s``.
    """

    specs: tuple[ColumnSpec, ...]
    full_scale: tuple[float | None, ...]
    fs_hz: float | None
    has_time: bool


@dataclass(frozen=True)
class Malformed:
    """A line that was dropped: ``line`` (1 = header) and why."""

    line: int
    reason: str


@dataclass(frozen=True)
class Block:
    """Decoded samples of one read.

    Attributes
    ----------
    values : ndarray, shape (n, n_columns)
        One row per sample, columns as :attr:`Layout.specs` (g already converted to
        m/s^2); NaN for a non-finite cell.
    index : ndarray of int64, shape (n,)
        Sample index of each row since the stream's first sample (consecutive unless a
        gap dropped samples).
    malformed : tuple of Malformed
        Lines dropped in this read.
    arrival_s : float
        ``time.monotonic()`` when the bytes were read [s].
    restarts : tuple of int
        Rows where the stream starts a new time base (its clock went back by more than
        :data:`RESTART_S`, or the header came again): the samples before and after are
        not continuous, whatever their indices say.
    reopened : str
        Why the source starts again from its beginning before this block (a followed
        file truncated, rewritten or replaced), "" otherwise; the block is then empty.
    """

    values: np.ndarray
    index: np.ndarray
    malformed: tuple[Malformed, ...]
    arrival_s: float
    restarts: tuple[int, ...] = ()
    reopened: str = ""


class ByteSource(Protocol):
    """Where bytes come from: ``read()`` returns new bytes, ``b""`` when nothing is
    pending yet, or None at the end of the stream; ``stalled_s`` is how long the source
    had been silent when its idle timeout ended it (None otherwise)."""

    name: str
    stalled_s: float | None

    def read(self) -> bytes | None: ...

    def close(self) -> None: ...


class _Idle:
    """The idle timeout of a source: how long it has been silent, and whether it has
    been silent for too long (then ``stalled_s`` is set)."""

    def __init__(self, idle_timeout_s: float | None) -> None:
        self._idle = idle_timeout_s
        self._last = time.monotonic()
        self.stalled_s: float | None = None

    def _heard(self) -> None:
        self._last = time.monotonic()

    def _wait_s(self, longest: float) -> float:
        """How long the next wait for data may be: ``longest``, or less when the idle
        timeout comes first."""
        if self._idle is None:
            return longest
        return min(longest, max(0.0, self._idle - (time.monotonic() - self._last)) + 0.01)

    def _stalled(self) -> bool:
        quiet = time.monotonic() - self._last
        if self._idle is not None and quiet >= self._idle:
            self.stalled_s = quiet
            return True
        return False


class _FdSource(_Idle):
    """Bytes of a file descriptor (stdin, a pipe, a socket), waiting at most
    :data:`READ_WAIT_S` per call."""

    def __init__(self, fd: int, name: str, owner: Any = None,
                 idle_timeout_s: float | None = None) -> None:
        super().__init__(idle_timeout_s)
        self.fd, self.name, self._owner = fd, name, owner

    def read(self) -> bytes | None:
        ready, _, _ = select.select([self.fd], [], [], self._wait_s(READ_WAIT_S))
        if not ready:
            return None if self._stalled() else b""
        try:
            data = os.read(self.fd, READ_BYTES)
        except OSError as exc:
            raise InputError(f"{self.name}: cannot read the stream ({exc.strerror or exc})") \
                from None
        self._heard()
        return data or None

    def close(self) -> None:
        if self._owner is not None:
            self._owner.close()


class _FollowSource(_Idle):
    """A file read from its start and then followed as it grows, by name (``tail -F``):
    a file truncated, rewritten in place or replaced by a new one (a new inode) is read
    again from its start, and ``restarted`` says why until the caller takes it."""

    def __init__(self, path: Path, idle_timeout_s: float | None) -> None:
        super().__init__(idle_timeout_s)
        self.name = str(path)
        self._path = path
        self.restarted: str | None = None
        self._fh = self._open()
        self._tail = b""        # the last TAIL_CHECK_BYTES read, ending at the position

    def _open(self) -> Any:
        try:
            return open(self._path, "rb")  # noqa: SIM115 - kept open while followed
        except OSError as exc:
            raise InputError(f"{self._path}: cannot open the stream "
                             f"({exc.strerror or exc})") from None

    def _rewritten(self, pos: int) -> bool:
        """Whether the bytes just before ``pos`` are no longer those read there (the file
        was truncated and written again past ``pos`` between two reads: its size alone
        cannot tell)."""
        if not self._tail:
            return False
        return os.pread(self._fh.fileno(), len(self._tail), pos - len(self._tail)) \
            != self._tail

    def _restart(self, why: str, reopen: bool) -> None:
        if reopen:
            old, self._fh = self._fh, self._open()
            old.close()
        else:
            self._fh.seek(0)
        self._tail = b""
        self._heard()
        self.restarted = f"{self.name}: {why}; read again from its start"

    def read(self) -> bytes | None:
        pos = self._fh.tell()
        data = self._fh.read(READ_BYTES)
        if data:
            if self._rewritten(pos):
                self._restart(f"rewritten (the {len(self._tail)} bytes before byte {pos} "
                              "changed)", reopen=False)
                return b""
            self._tail = (self._tail + data)[-TAIL_CHECK_BYTES:]
            self._heard()
            return data
        try:
            now = os.stat(self._path)
        except OSError:  # moved away, the new one not there yet: keep the old one
            now = None
        mine = os.fstat(self._fh.fileno())
        if now is not None and (now.st_ino, now.st_dev) != (mine.st_ino, mine.st_dev):
            self._restart("replaced by a new file (a new inode)", reopen=True)
            return b""
        if mine.st_size < pos:
            self._restart(f"truncated to {mine.st_size} bytes after {pos} had been read",
                          reopen=False)
            return b""
        if self._rewritten(pos):  # rewritten to the same length
            self._restart(f"rewritten (the {len(self._tail)} bytes before byte {pos} "
                          "changed)", reopen=False)
            return b""
        if self._stalled():
            return None
        time.sleep(self._wait_s(FOLLOW_POLL_S))
        return b""

    def close(self) -> None:
        self._fh.close()


def _parse_tcp(source: str) -> tuple[str, int]:
    rest = source[len("tcp://"):]
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"{source}: a TCP source is tcp://HOST:PORT with a port 1..65535")
    return host.strip("[]"), int(port)


def _keepalive(sock: socket.socket) -> None:
    """TCP keepalive on ``sock`` (:data:`KEEPALIVE_IDLE_S`, :data:`KEEPALIVE_INTERVAL_S`,
    :data:`KEEPALIVE_COUNT` where the system lets them be set)."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
    idle = "TCP_KEEPIDLE" if hasattr(socket, "TCP_KEEPIDLE") else "TCP_KEEPALIVE"  # macOS
    for name, value in ((idle, KEEPALIVE_IDLE_S), ("TCP_KEEPINTVL", KEEPALIVE_INTERVAL_S),
                        ("TCP_KEEPCNT", KEEPALIVE_COUNT)):
        if hasattr(socket, name):
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, getattr(socket, name), value)


def open_source(source: str, idle_timeout_s: float | None = None,
                connect_timeout_s: float = 10.0) -> ByteSource:
    """Open a stream (module docstring): ``"-"``, ``"tcp://HOST:PORT"`` or a file path.

    Parameters
    ----------
    source : str
        Where to read.
    idle_timeout_s : float, optional
        The source ends after this long without new data [s] (default: never), and its
        ``stalled_s`` says so; for every kind of source.
    connect_timeout_s : float
        Longest wait for a TCP connection [s].

    Raises
    ------
    InputError
        A path that is a directory, a file that cannot be opened, a TCP address that is
        malformed or refuses the connection.
    """
    if source == "-":
        return _FdSource(sys.stdin.fileno(), "stdin", idle_timeout_s=idle_timeout_s)
    if source.startswith("tcp://"):
        host, port = _parse_tcp(source)
        try:
            sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        except OSError as exc:
            raise InputError(f"{source}: cannot connect ({exc.strerror or exc})") from None
        sock.settimeout(None)
        _keepalive(sock)
        return _FdSource(sock.fileno(), source, owner=sock, idle_timeout_s=idle_timeout_s)
    path = Path(source)
    if path.is_dir():
        raise InputError(f"{source}: is a directory; give a stream file, '-' or "
                         "tcp://HOST:PORT")
    return _FollowSource(path, idle_timeout_s)


# --------------------------------------------------------------------------------------
# decoders
# --------------------------------------------------------------------------------------

def _scale(spec: ColumnSpec) -> float:
    from enginehealth.measurement.records import STANDARD_GRAVITY_M_S2

    return STANDARD_GRAVITY_M_S2 if spec.unit == "g" else 1.0


def _check_specs(specs: Sequence[ColumnSpec], where: str) -> None:
    names = [s.column for s in specs]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise InputError(f"{where}: column {dupes[0]!r} appears more than once")
    comps = [s.component for s in specs if s.kind == "vibration"]
    if not comps:
        raise InputError(f"{where}: no vibration column (e.g. piston_accel_m_s2)")
    if len(set(comps)) != len(comps):
        raise InputError(f"{where}: two columns measure the same component; keep one")
    if sum(s.kind == "pulse" for s in specs) > 1:
        raise InputError(f"{where}: give one reference pulse column")


class CsvDecoder:
    """CSV lines (module docstring) to :class:`Block` s; keeps the partial last line.

    Whole reads are parsed in one vectorised step; a read with a malformed line is parsed
    again line by line to find and drop it.

    Parameters
    ----------
    where : str
        The source, for messages.
    fs_hz : float, optional
        Sample rate [Hz] (required without ``time_s``; estimated from the first
        :data:`RATE_ROWS` time steps otherwise).
    """

    def __init__(self, where: str, fs_hz: float | None = None) -> None:
        self.where = where
        self.fs_hz = fs_hz
        self.layout: Layout | None = None
        self._rest = b""
        self._line = 0          # lines consumed so far (1 = header)
        self._t0: float | None = None
        self._last_index = -1
        self._last_t = -math.inf
        self._held: list[tuple[np.ndarray, np.ndarray, bool]] = []  # rows until fs known
        self._base = 0          # sample index of the current time base's t0
        self._restart_pending = False
        # samples the rate was estimated over: 0 for the first lines' median step, never
        # refined when the rate is given
        self._rate_span = math.inf if fs_hz is not None else 0.0
        self._head = b""
        self._given_fs: float | None = None  # --fs of a stream with time_s, until checked
        self._ahead_run, self._ahead_last = 0, 0.0  # stamps far ahead in a row, the last
        self._reopened = False      # the source started again: its header may come again
        self._restart_next = False  # the next rows start a new time base
        self._n = 0
        self._time_col = -1
        self._data_cols: list[int] = []
        self._scales = np.ones(0)

    def restart(self) -> None:
        """The source starts again from its beginning (a followed file truncated,
        rewritten or replaced): the partial line is dropped, lines count from the new
        start, the header there is skipped and the rows after it are a new time base."""
        self._rest = b""
        self._line = 0
        self._reopened = self.layout is not None

    def _header(self, line: bytes) -> None:
        self._head = line.strip()
        text = line.decode("utf-8", errors="replace").lstrip("\ufeff").strip()
        names = [n.strip() for n in text.split(",")]
        where = f"{self.where}: header (line {self._line})"
        specs = [parse_column(n, where) for n in names]
        has_time = TIME_COLUMN in names
        data = [s for s in specs if s.kind != "time"]
        _check_specs(data, where)
        if not has_time and self.fs_hz is None:
            raise InputError(f"{where} has no {TIME_COLUMN!r} column; add it, or give the "
                             "sample rate with --fs")
        if has_time and self.fs_hz is not None:  # the stamps set the grid; --fs must agree
            self._given_fs, self.fs_hz, self._rate_span = self.fs_hz, None, 0.0
        self._time_col = names.index(TIME_COLUMN) if has_time else -1
        self._data_cols = [i for i, s in enumerate(specs) if s.kind != "time"]
        self._n = len(names)
        self._scales = np.array([_scale(s) for s in data])
        self.layout = Layout(tuple(data), (None,) * len(data), self.fs_hz, has_time)

    def _parse_line(self, line: bytes) -> np.ndarray | str:
        """One line's cells, or the reason it is malformed."""
        if len(line) > MAX_LINE_BYTES:
            return f"longer than {MAX_LINE_BYTES} bytes"
        if not line.strip():
            return "empty line"
        try:
            text = line.decode("utf-8")
        except UnicodeDecodeError:
            return "not UTF-8 text"
        cells = text.strip().split(",")
        if len(cells) != self._n:
            return f"{len(cells)} fields, the header has {self._n}"
        out = np.empty(self._n)
        for i, c in enumerate(cells):
            c = c.strip()
            try:
                out[i] = float(c) if c else math.nan
            except ValueError:
                return f"field {i + 1} {c[:20]!r} is not a number"
        return out

    def _parse(self, lines: list[bytes], first: int, malformed: list[Malformed]
               ) -> tuple[np.ndarray, np.ndarray]:
        """(line numbers, cells) of the usable lines."""
        n = len(lines)
        numbers = np.arange(first, first + n, dtype=np.int64)
        if n == 0:
            return numbers, np.empty((0, self._n))
        if all(line.count(b",") == self._n - 1 for line in lines) and \
                max(map(len, lines)) <= MAX_LINE_BYTES:
            try:
                cells = np.array(b",".join(lines).decode("utf-8").split(","), dtype=float)
                return numbers, cells.reshape(n, self._n)
            except (ValueError, UnicodeDecodeError):
                pass  # a word, an empty cell: line by line below
        keep: list[int] = []
        rows: list[np.ndarray] = []
        for k, line in enumerate(lines):
            got = self._parse_line(line)
            if isinstance(got, str):
                malformed.append(Malformed(first + k, got))
            else:
                keep.append(k)
                rows.append(got)
        cells = np.array(rows).reshape(-1, self._n) if rows else np.empty((0, self._n))
        return numbers[keep], cells

    def _settle_rate(self, cells: np.ndarray) -> None:
        """The first estimate of the rate: the median step of the held lines, then the
        mean step over the run of lines from the first whose steps are each within
        :data:`STEP_TOLERANCE` of it (a median of time stamps rounded to 1 us at 44.1 kHz
        is 1.4 % off, which moves a line off its grid within 20 samples)."""
        t = cells[:, self._time_col]
        t = t[np.isfinite(t)]
        steps = np.diff(t)
        given = self._given_fs
        if given is not None and not (steps > 0).any():  # nothing to check it against
            self._rate_span = math.inf
            self._set_rate(given)
            return
        if not (steps > 0).any():
            raise InputError(f"{self.where}: the first lines' time stamps do not increase, "
                             "so the sample rate is unknown; fix the stream or give --fs")
        dt = float(np.median(steps[steps > 0]))
        good = np.abs(steps / dt - 1.0) <= STEP_TOLERANCE
        run = int(good.size if good.all() else np.argmin(good))
        if run:
            dt = float(t[run] - t[0]) / run
        fs = 1.0 / dt
        if given is not None and abs(fs / given - 1.0) > RATE_CONFLICT:
            raise InputError(f"{self.where}: --fs {given:.6g} Hz contradicts the stream's "
                             f"time_s ({fs:.6g} Hz from its first {run or steps.size} "
                             "steps); give the rate of the stamps, or leave --fs out")
        if not 1.0 <= fs <= MAX_SAMPLE_RATE_HZ:
            raise InputError(f"{self.where}: sample rate {fs:.6g} Hz from the time stamps is "
                             f"outside 1 Hz..{MAX_SAMPLE_RATE_HZ:g} Hz")
        self._set_rate(fs)

    def _set_rate(self, fs: float) -> None:
        self._given_fs = None
        self.fs_hz = fs
        assert self.layout is not None
        self.layout = Layout(self.layout.specs, self.layout.full_scale, fs, True)

    def feed(self, data: bytes, arrival_s: float, final: bool = False,
             cut: bool = False) -> Block | None:
        """Decode ``data`` (``final``: the stream ended, so the last line is whole;
        ``final`` and ``cut``: it stopped where it was, so a last line without its end is
        cut and dropped, reported as malformed: its last number may be cut short).

        Returns None until the header is known.

        Raises
        ------
        InputError
            A header that is not in the column grammar or longer than
            :data:`~enginehealth.measurement.records.MAX_LINE_BYTES`.
        """
        buf = self._rest + data
        if b"\r" in buf:
            buf = buf.replace(b"\r", b"")
        lines = buf.split(b"\n")
        self._rest = b"" if final else lines.pop()
        malformed: list[Malformed] = []
        if final and cut and lines[-1].strip():
            part = lines.pop()
            malformed.append(Malformed(self._line + len(lines) + 1,
                                       f"the stream stopped inside this line ({len(part)} "
                                       "bytes without its end): dropped"))
        if len(self._rest) > MAX_LINE_BYTES:  # a line without end: drop what is there
            malformed.append(Malformed(self._line + len(lines) + 1,
                                       f"longer than {MAX_LINE_BYTES} bytes"))
            self._rest = b""
        if final and lines and not lines[-1].strip():
            lines.pop()
        while self.layout is None and lines:
            head = lines.pop(0)
            self._line += 1
            if not head.strip():
                continue
            if len(head) > MAX_LINE_BYTES:
                raise InputError(f"{self.where}: header (line {self._line}) longer than "
                                 f"{MAX_LINE_BYTES} bytes")
            self._header(head)
        if self.layout is None:
            return None
        if self._reopened:  # the first line of the new start: its header, or data
            while lines and not lines[0].strip():
                lines.pop(0)
                self._line += 1
            if lines:
                self._reopened, self._restart_next = False, True
                if lines[0].strip() == self._head:
                    lines.pop(0)
                    self._line += 1
        parts: list[tuple[np.ndarray, np.ndarray, bool]] = []
        first, restart = 0, self._restart_next
        self._restart_next = False
        for k in [*(k for k, ln in enumerate(lines) if ln.strip() == self._head),
                  len(lines)]:
            numbers, cells = self._parse(lines[first:k], self._line + 1 + first, malformed)
            parts.append((numbers, cells, restart))
            if k < len(lines):
                malformed.append(Malformed(self._line + 1 + k, "the header again: the stream "
                                           "restarted; a new time base"))
            first, restart = k + 1, True
        self._line += len(lines)
        if self.fs_hz is None:  # has_time: hold rows until the rate is known
            self._held += parts
            held = sum(c.shape[0] for _, c, _ in self._held)
            if held <= RATE_ROWS and not final:
                return self._block([], malformed, arrival_s)
            parts, self._held = self._held, []
            cells = np.concatenate([c for _, c, _ in parts])
            if not cells.shape[0]:
                return self._block([], malformed, arrival_s)
            self._settle_rate(cells)
        return self._block(parts, malformed, arrival_s)

    def _rows(self, numbers: np.ndarray, cells: np.ndarray, malformed: list[Malformed],
              restart: bool = False) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """(cells, sample index, restarts) of the usable rows; ``restart``: the first row
        starts a new time base (a repeated header). A time stamp more than
        :data:`RESTART_S` before the previous one also starts one (the logger's clock
        restarted); ``restarts`` are the row positions where a time base starts."""
        if not self.layout or not self.layout.has_time:
            idx = np.arange(self._last_index + 1, self._last_index + 1 + cells.shape[0],
                            dtype=np.int64)
            if idx.size:
                self._last_index = int(idx[-1])
            return cells, idx, [0] if restart and cells.shape[0] else []
        assert self.fs_hz is not None
        t = cells[:, self._time_col]
        bad = ~np.isfinite(t)
        for line in numbers[bad]:
            malformed.append(Malformed(int(line), "time stamp is not a finite number"))
        numbers, cells, t = numbers[~bad], cells[~bad], t[~bad]
        if not t.size:
            self._restart_pending = self._restart_pending or restart
            return cells, np.empty(0, dtype=np.int64), []
        restart = restart or self._restart_pending
        self._restart_pending = False
        ref = -math.inf if restart or self._t0 is None else self._last_t
        # a lone stamp far from the lines on both sides of it, which agree: a corrupt cell
        # (before, -1e300 was a false restart and the line after it another)
        with np.errstate(invalid="ignore"):
            prev = np.concatenate(([ref], t[:-1]))
            nxt = np.concatenate((t[1:], [math.nan]))
            spike = (np.abs(t - prev) > MAX_JUMP_S) & (np.abs(t - nxt) > MAX_JUMP_S) & \
                (np.abs(nxt - prev) <= MAX_JUMP_S)
        for line, x in zip(numbers[spike], t[spike], strict=True):
            malformed.append(Malformed(int(line), f"time {x:.9g} s is more than "
                                       f"{MAX_JUMP_S:g} s from the lines before and after "
                                       "it: a corrupt time stamp, dropped"))
        if spike.any():
            numbers, cells, t = numbers[~spike], cells[~spike], t[~spike]
        ahead, forced = self._ahead(t, ref)
        for line, x in zip(numbers[ahead], t[ahead], strict=True):
            malformed.append(Malformed(int(line), f"time {x:.9g} s is more than "
                                       f"{MAX_JUMP_S:g} s after the line before: a corrupt "
                                       "time stamp, dropped"))
        if ahead.any():
            forced = [i - int(ahead[:i].sum()) for i in forced]
            numbers, cells, t = numbers[~ahead], cells[~ahead], t[~ahead]
            if not t.size:
                return cells, np.empty(0, dtype=np.int64), []
        prev = np.concatenate(([ref], t[:-1]))
        jumps = np.union1d(np.flatnonzero(t < prev - RESTART_S), forced).astype(int)
        jumps = jumps[(jumps > 0) | (ref > -math.inf)]  # a new base, not the first row
        cut = int(jumps[0]) if jumps.size else t.size
        starts: list[int] = []
        if restart or self._t0 is None:
            if self._t0 is not None:
                starts.append(0)
                self._base = self._last_index + 1
            self._t0, self._last_t = float(t[0]), -math.inf
        # rows in chunks of at most the time base's span so far, the rate refined after
        # each from that span: a rate off by e moves row k off its grid by k e samples,
        # so the error the rate may have shrinks as the span grows (issue 25 item 10)
        kept_c, kept_i = [], []
        lo = 0
        while lo < cut:
            span = self._last_index - self._base if self._last_index >= self._base else 0
            hi = min(cut, lo + max(RATE_ROWS, span))
            c, i = self._on_grid(numbers[lo:hi], cells[lo:hi], t[lo:hi], malformed)
            kept_c.append(c)
            kept_i.append(i)
            lo = hi
        cc = np.concatenate(kept_c) if kept_c else cells[:0]
        idx = np.concatenate(kept_i) if kept_i else np.empty(0, dtype=np.int64)
        if cut == t.size:
            return cc, idx, starts
        more_c, more_i, more_s = self._rows(numbers[cut:], cells[cut:], malformed,
                                            restart=True)
        return (np.concatenate([cc, more_c]), np.concatenate([idx, more_i]),
                starts + [idx.size + r for r in more_s])

    def _ahead(self, t: np.ndarray, ref: float) -> tuple[np.ndarray, list[int]]:
        """(rows to drop, rows where a new time base starts): a stamp more than
        :data:`MAX_JUMP_S` after the last one kept (5e15 s, 1e300 s: a corrupt cell, which
        was a sample 1e20 samples on, a false restart after it and numpy's cast warning)
        is dropped, unless :data:`RATE_ROWS` such lines in a row agree with each other:
        then the clock jumped, and a new time base starts at the last of them."""
        drop = np.zeros(t.size, dtype=bool)
        forced: list[int] = []
        steps = np.diff(np.concatenate(([ref], t)) if math.isfinite(ref) else t)
        if not (steps > MAX_JUMP_S).any():  # the usual case: no loop
            self._ahead_run = 0
            return drop, forced
        good = ref
        for i, x in enumerate(t.tolist()):
            if math.isfinite(good) and x > good + MAX_JUMP_S:
                near = self._ahead_run and abs(x - self._ahead_last) <= MAX_JUMP_S
                self._ahead_run = self._ahead_run + 1 if near else 1
                self._ahead_last = x
                if self._ahead_run < RATE_ROWS:
                    drop[i] = True
                    continue
                forced.append(i)
            self._ahead_run, good = 0, x
        return drop, forced

    def _on_grid(self, numbers: np.ndarray, cells: np.ndarray, t: np.ndarray,
                 malformed: list[Malformed]) -> tuple[np.ndarray, np.ndarray]:
        """(cells, sample index) of the rows of one time base whose time stamp lies on
        the sample grid within :data:`STEP_TOLERANCE` of a sample interval (the record
        reader's tolerance) and increases; then the rate is refined (:meth:`_refine`)."""
        assert self.fs_hz is not None and self._t0 is not None
        k = (t - self._t0) * self.fs_hz
        idx = np.rint(k)
        off = np.abs(k - idx) > STEP_TOLERANCE
        for line, x in zip(numbers[off], t[off], strict=True):
            malformed.append(Malformed(int(line), f"time {x:.9g} s is off the sample "
                                       f"grid of {self.fs_hz:.6g} Hz"))
        idx = idx[~off].astype(np.int64) + self._base
        nums, tt, cc = numbers[~off], t[~off], cells[~off]
        run = np.maximum.accumulate(np.concatenate(([self._last_index], idx)))[:-1]
        back = idx <= run
        for line, x in zip(nums[back], tt[back], strict=True):
            malformed.append(Malformed(int(line), f"time {x:.9g} s does not increase"))
        idx, cc, tt = idx[~back], cc[~back], tt[~back]
        if idx.size:
            self._last_index, self._last_t = int(idx[-1]), float(tt[-1])
            self._refine(idx - self._base, tt)
        return cc, idx

    def _refine(self, k: np.ndarray, t: np.ndarray) -> None:
        """The sample rate from the time base's start to the centroid of rows ``k`` (sample
        indices since it) at times ``t``, when that span is longer than the one the rate
        came from: the rounding of the time stamps then averages out over the longest
        span seen (time stamps rounded to 8 decimals at 25.6 kHz: 6e-5 off from the first
        64 rows, a row off the grid every 4,000 samples; issue 25 item 10)."""
        assert self._t0 is not None
        span = float(np.mean(k))
        if span <= self._rate_span:
            return
        elapsed = float(np.mean(t)) - self._t0
        if elapsed > 0.0 and 1.0 <= span / elapsed <= MAX_SAMPLE_RATE_HZ:
            self.fs_hz, self._rate_span = span / elapsed, span

    def _block(self, parts: list[tuple[np.ndarray, np.ndarray, bool]],
               malformed: list[Malformed], arrival_s: float) -> Block:
        """The Block of parsed parts (line numbers, cells, starts after a header)."""
        cells_all, idx_all, restarts = [], [], []
        n = 0
        for numbers, cells, restart in parts:
            c, i, r = self._rows(numbers, cells, malformed, restart)
            restarts += [n + x for x in r]
            n += i.size
            cells_all.append(c)
            idx_all.append(i)
        cells = np.concatenate(cells_all) if cells_all else np.empty((0, self._n))
        idx = np.concatenate(idx_all) if idx_all else np.empty(0, dtype=np.int64)
        values = cells[:, self._data_cols] * self._scales
        values[~np.isfinite(values) | (np.abs(values) > MAX_ABS_VALUE)] = np.nan
        malformed.sort(key=lambda m: m.line)
        return Block(values, idx, tuple(malformed), arrival_s, tuple(restarts))


class FrameDecoder:
    """Raw interleaved float32 frames (module docstring) to :class:`Block` s.

    Parameters
    ----------
    where : str
        The source, for messages.
    channel_map : path
        TOML channel map (``[channels.k]`` with ``column`` and ``full_scale``).
    fs_hz : float
        Sample rate [Hz].
    """

    def __init__(self, where: str, channel_map: str | Path, fs_hz: float) -> None:
        cmap = load_channel_map(channel_map)
        if max(cmap) > MAX_FRAME_CHANNELS:
            raise ConfigError(f"{channel_map}: channels.{max(cmap)}: a raw frame holds at "
                              f"most {MAX_FRAME_CHANNELS} channels (numbered from 1)")
        self.where = where
        self.fs_hz = float(fs_hz)
        self.width = max(cmap)
        order = sorted(cmap)
        specs = tuple(cmap[k][0] for k in order)
        _check_specs(specs, f"{channel_map}")
        self._cols = np.array([k - 1 for k in order])
        self._gain = np.array([cmap[k][1] * _scale(cmap[k][0]) for k in order])
        self.layout = Layout(specs, tuple(cmap[k][1] * _scale(cmap[k][0]) for k in order),
                             self.fs_hz, False)
        self._rest = b""
        self._next = 0

    def restart(self) -> None:
        """The source starts again from its beginning: a partial frame is dropped."""
        self._rest = b""

    def feed(self, data: bytes, arrival_s: float, final: bool = False,
             cut: bool = False) -> Block:
        """Decode whole frames of ``data``; a partial frame waits for the next read (and
        is dropped, reported as malformed, at the end of the stream, ``cut`` or not)."""
        buf = self._rest + data
        frame = self.width * FRAME_VALUE_BYTES
        n = len(buf) // frame
        self._rest = buf[n * frame:]
        malformed: tuple[Malformed, ...] = ()
        if final and self._rest:
            malformed = (Malformed(self._next + n + 1,
                                   f"partial frame of {len(self._rest)} bytes at the end"),)
            self._rest = b""
        raw = np.frombuffer(buf[:n * frame], dtype="<f4").reshape(n, self.width)
        values = raw[:, self._cols].astype(np.float64) * self._gain
        values[~np.isfinite(values) | (np.abs(values) > MAX_ABS_VALUE)] = np.nan
        idx = np.arange(self._next, self._next + n, dtype=np.int64)
        self._next += n
        return Block(values, idx, malformed, arrival_s)


def decoder_for(where: str, channel_map: str | Path | None, fs_hz: float | None
                ) -> CsvDecoder | FrameDecoder:
    """The decoder of a stream: raw frames with a channel map, CSV lines otherwise.

    Raises
    ------
    InputError, ConfigError
        Raw frames without ``fs_hz``; a bad channel map.
    """
    if channel_map is not None:
        if fs_hz is None:
            raise InputError(f"{where}: raw frames carry no time; give the sample rate "
                             "with --fs")
        return FrameDecoder(where, channel_map, fs_hz)
    return CsvDecoder(where, fs_hz)


def blocks(source: ByteSource, decoder: CsvDecoder | FrameDecoder) -> Iterator[Block]:
    """Every block of a source until its end (empty blocks while it is quiet)."""
    while True:
        data = source.read()
        now = time.monotonic()
        why = getattr(source, "restarted", None)
        if why:
            source.restarted = None  # type: ignore[attr-defined]
            decoder.restart()
            yield Block(np.empty((0, 0)), np.empty(0, dtype=np.int64), (), now, reopened=why)
        if data is None:  # a stall cuts the last line where it stopped
            last = decoder.feed(b"", now, final=True,
                                cut=getattr(source, "stalled_s", None) is not None)
            if last is not None:
                yield last
            return
        got = decoder.feed(data, now)
        if got is not None:
            yield got
        elif not data:
            yield Block(np.empty((0, 0)), np.empty(0, dtype=np.int64), (), now)
