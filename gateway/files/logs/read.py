"""Reading recorded CAN logs: every format python-can reads, streamed, and what they hold.

The format is chosen by the file's suffix, as python-can's ``LogReader`` does:
``.asc`` (Vector ASCII), ``.blf`` (Vector binary), ``.log`` (candump ``-l``/``-L``),
``.trc`` (PEAK), ``.csv`` (python-can's own CSV) and ``.mf4`` (ASAM MDF bus
logging, with the ``asammdf`` extra); any of them compressed as ``.gz``. Frames come
out one at a time, as ``(can.Message, t)``: memory does not grow with the log.

What a real recording holds, and what is done with it (docs/replay.md):

* **Time.** ``t`` is the frame's timestamp as the log gives it, made monotonic:
  absolute (seconds since 1970) where the file says when it was recorded (candump,
  BLF, TRC, and ASC from its ``date`` line), so that logs of one session merge. A
  frame stamped earlier than the one before it in the same file (candump does this
  when frames are taken from several receive queues; the public recordings that show
  it step back by tens of microseconds) is taken at the previous frame's time, in
  file order; such frames are counted and the largest step back is reported. A step
  back of more than :data:`BACK_LIMIT_S` is not jitter but a clock that was reset:
  that is an error naming the file and the frame, since no order can be trusted
  after it.
* **Channels.** Reported as the file numbers them: ``1`` for the first channel of an
  ASC, BLF or TRC file (python-can counts ASC and BLF channels from 0; this module
  adds the 1 back), the interface name (``can0``) for candump logs. ``channel=``
  keeps one of them; a channel that the file does not have is an error listing those
  it has.
* **Range.** ``start``/``stop`` are seconds from the first frame of the earliest log
  (what CANoe and ``candump -tz`` show), inclusive at the start, exclusive at the end.
* **Several logs** are merged into one time-ordered stream (a heap of one frame per
  file), so logs of two buses recorded side by side interleave, and logs split by a
  logger follow each other.
* **Faults of the file.** A log with no frames (after the channel and range) is an
  error. A file that cannot be parsed is an error naming the file and the line (text
  formats) or the byte offset (BLF) and how many frames were read before it. A file
  that is cut short (a partial last line, a gzip stream without its end, a BLF whose
  last object or container is incomplete or whose header announces more) is a
  *warning*: the frames before the cut are used, and the report says where it
  stopped. Lines that python-can's readers skip with a log message of their own
  (TRC, ASC) are counted, and the BLF objects its reader does not return (error and
  overload frames, markers) are counted by type (:mod:`gateway.files.logs.blf`).
* **Error frames** in candump logs: python-can's reader marks only bus-error frames
  as error frames and returns the other classes (bus-off, controller problems) as
  extended data frames whose id is the error class; those are turned back into
  error frames here (their id has the CAN error flag ``0x20000000``).
"""

from __future__ import annotations

import contextlib
import gzip
import heapq
import logging
import math
import zlib
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from gateway.errors import InputError
from gateway.files.bounded import check_regular
from gateway.files.logs import blf as _blf

#: suffix -> format name (the names ``--format`` uses)
FORMATS = {
    ".asc": "asc",
    ".blf": "blf",
    ".log": "log",
    ".trc": "trc",
    ".csv": "csv",
    ".mf4": "mf4",
}
#: format -> what users call it (messages)
FORMAT_NAMES = {
    "asc": "ASC",
    "blf": "BLF",
    "log": "candump",
    "trc": "TRC",
    "csv": "CSV",
    "mf4": "MF4",
}
#: formats whose python-can channel counts from 0 where the file counts from 1
_ZERO_BASED = frozenset({"asc", "blf"})
#: a step back in time larger than this is a clock reset, not reordering jitter (s)
BACK_LIMIT_S = 1.0
#: python-can loggers whose warnings mean "a line or object was skipped"
_CAN_LOGGERS = ("can.io.asc", "can.io.trc", "can.io.blf", "can.io.canutils", "can.io.csv")
_CAN_ERR_FLAG = 0x20000000


def log_format(path: str | Path) -> str:
    """The format of ``path`` from its suffix (``.gz`` looks at the one before)."""
    p = Path(path)
    suffixes = [s.lower() for s in p.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    fmt = FORMATS.get(suffixes[-1]) if suffixes else None
    if fmt is None:
        known = ", ".join(FORMATS) + " (and any of them .gz)"
        raise InputError(f"{p}: unknown log format {p.suffix!r} (known: {known})")
    return fmt


def channel_name(channel: Any, fmt: str) -> str | None:
    """A frame's channel as the file numbers it (see the module docstring)."""
    if channel is None:
        return None
    if fmt in _ZERO_BASED and isinstance(channel, int):
        return str(channel + 1)
    return str(channel)


@dataclass
class LogReport:
    """What one log file held and what was done with it (the replay summary shows it)."""

    path: str
    format: str
    read: int = 0  # frames the reader returned
    frames: int = 0  # frames passed on (after channel and time range)
    error_frames: int = 0
    remote_frames: int = 0
    fd_frames: int = 0
    extended: int = 0
    channels: Counter[str] = field(default_factory=Counter)
    other_channel: int = 0  # frames of other channels, left out
    outside_range: int = 0  # frames before start or from stop on, left out
    backwards: int = 0  # frames stamped earlier than the frame before them
    max_backwards_s: float = 0.0
    first_backwards: int | None = None  # the frame number of the first
    first_t: float | None = None  # of the frames passed on, as the log stamps them
    last_t: float | None = None
    longest_gap_s: float = 0.0
    longest_gap_at: float | None = None  # log time of the frame after the gap
    truncated: str | None = None  # where the file stopped early
    no_time: int = 0  # frames stamped nan or inf: left out
    first_no_time: str | None = None  # where the first is (file:line, or after frame N)
    skipped_lines: int = 0  # lines python-can's reader skipped with a message
    skipped_example: str | None = None
    skipped_objects: dict[str, int] = field(default_factory=dict)  # BLF bus events dropped
    other_objects: dict[str, int] = field(default_factory=dict)  # BLF markers, text ...
    notes: list[str] = field(default_factory=list)
    reader: str = "python-can"  # which reader read it (gateway.files.logs.bulk)

    def warnings(self) -> list[str]:
        """One line each, naming the file: what a user must know about this log."""
        out = []
        if self.truncated:
            out.append(
                f"{self.path}: truncated: {self.truncated}; {self.read} frames read before it"
            )
        if self.backwards:
            out.append(
                f"{self.path}: {self.backwards} frames stamped earlier than the frame before "
                f"them (first: frame {self.first_backwards}, largest step back "
                f"{self.max_backwards_s * 1e6:.0f} us): taken at the previous frame's time"
            )
        if self.no_time:
            out.append(
                f"{self.first_no_time}: {self.no_time} frame{'s' if self.no_time != 1 else ''} "
                "stamped nan or inf (not a time), the first here: left out"
            )
        if self.skipped_lines:
            out.append(
                f"{self.path}: python-can's reader skipped {self.skipped_lines} lines "
                f"(first: {self.skipped_example})"
            )
        if self.skipped_objects:
            what = ", ".join(f"{n} {k}" for k, n in sorted(self.skipped_objects.items()))
            out.append(f"{self.path}: left out by python-can's BLF reader (not replayed): {what}")
        out.extend(f"{self.path}: {note}" for note in self.notes)
        return out

    def as_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k != "channels"}
        d["channels"] = dict(sorted(self.channels.items()))
        return d


class _Lines:
    """A text file whose lines are counted as python-can's text readers take them."""

    def __init__(self, f: Any) -> None:
        self._f = f
        self.line = 0
        self.last = ""

    def __iter__(self) -> Iterator[str]:
        for text in self._f:
            self.line += 1
            self.last = text
            yield text

    def __next__(self) -> str:  # python-can's CSV reader skips its header with next()
        text = next(self._f)
        self.line += 1
        self.last = text
        return text

    def __getattr__(self, name: str) -> Any:  # close, closed, read ...
        return getattr(self._f, name)


class _Skipped(logging.Handler):
    """Counts the warnings python-can's readers log for lines they skip."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.count = 0
        self.first: str | None = None

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        if self.first is None:
            self.first = record.getMessage().splitlines()[0][:120]


@contextlib.contextmanager
def _capture_skips() -> Iterator[_Skipped]:
    handler = _Skipped()
    loggers = [logging.getLogger(n) for n in _CAN_LOGGERS]
    saved = [(lg.propagate, lg.level) for lg in loggers]
    for lg in loggers:
        lg.addHandler(handler)
        lg.propagate = False  # reported in the summary, not on stderr
        if lg.level == logging.NOTSET or lg.level > logging.WARNING:
            lg.setLevel(logging.WARNING)
    try:
        yield handler
    finally:
        for lg, (prop, level) in zip(loggers, saved, strict=True):
            lg.removeHandler(handler)
            lg.propagate = prop
            lg.setLevel(level)


def _open(path: Path, fmt: str) -> tuple[Any, _Lines | None, _blf.AuditedBLFReader | None]:
    """(python-can reader, line counter or None, BLF audit or None)."""
    gz = path.suffix.lower() == ".gz"
    name = str(path)
    try:
        if fmt == "blf":
            raw: Any = gzip.open(path, "rb") if gz else open(path, "rb")  # noqa: SIM115
            if _blf.supported():
                size = None if gz else _blf.file_size(name)
                reader = _blf.AuditedBLFReader(raw, name, size)
                return reader, None, reader
            return can.BLFReader(raw), None, None
        if fmt == "mf4":
            try:
                source: Any = gzip.open(path, "rb") if gz else str(path)  # noqa: SIM115
                return can.MF4Reader(source), None, None
            except ImportError:
                raise InputError(
                    f"{path}: reading MF4 needs asammdf (pip install 'quadvote[mf4]')"
                ) from None
        text = (
            gzip.open(path, "rt", encoding="utf-8", errors="replace", newline=None)  # noqa: SIM115
            if gz
            else open(path, encoding="utf-8", errors="replace", newline=None)  # noqa: SIM115
        )
        lines = _Lines(text)
        if fmt == "asc":  # absolute times (the header's date + offset), as BLF and candump
            return can.ASCReader(lines, relative_timestamp=False), lines, None
        if fmt == "log":
            return can.CanutilsLogReader(lines), lines, None
        if fmt == "trc":
            return can.TRCReader(lines), lines, None
        return can.CSVReader(lines), lines, None
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError(f"{path}: no such log file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except Exception as exc:  # a reader that refuses the header
        raise InputError(
            f"{path}: not a readable {FORMAT_NAMES[fmt]} log: {_one_line(exc)}"
        ) from None


def _byte_counter(reader: Any) -> Any:
    """How many bytes of the file a reader has taken so far (the file on disk, compressed
    for a ``.gz``), as a function; None where it cannot be told (MF4)."""
    f = getattr(reader, "file", None)
    f = getattr(f, "_f", f)  # the line counter: the text file under it
    f = getattr(f, "buffer", f)  # a text file: its binary buffer
    f = getattr(f, "fileobj", f)  # a gzip file: the compressed file under it
    tell = getattr(f, "tell", None)
    if tell is None:
        return None

    def told() -> int:
        try:
            return int(tell())
        except (OSError, ValueError):  # closed at the end
            return -1

    return told


def _trc_reason(path: Path, why: str) -> str:
    """What to say of a ``.trc`` python-can cannot read: PEAK's versions 1.0-2.1 only (an
    IXXAT trace has the same suffix and another format)."""
    try:
        opener: Any = gzip.open if path.suffix.lower() == ".gz" else open
        with opener(path, "rt", encoding="utf-8", errors="replace") as f:
            head = " ".join(f.readline() for _ in range(3))
    except (OSError, EOFError, zlib.error):
        head = ""
    what = "an IXXAT trace, not a PEAK one" if "IXXAT" in head.upper() else why
    return (
        f"{what}; python-can reads PEAK PCAN .trc files of versions 1.0 to 2.1 only "
        "(export the log as ASC, BLF or candump)"
    )


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


class LogSource:
    """One log file as ``(can.Message, t)`` in file order, ``t`` never going back.

    ``start``/``stop`` are absolute log times here (:func:`read_logs` turns the
    relative ones of the command line into these). Iterate once; :attr:`report`
    is complete when the iteration has ended.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        channel: str | None = None,
        start: float | None = None,
        stop: float | None = None,
        buses: Mapping[str, str] | None = None,
    ) -> None:
        """``buses``: log channel (as the file numbers it) -> bus name, for a config with
        redundant buses: each frame's ``channel`` becomes its bus's name, and frames of
        other channels are left out (counted as ``other_channel``)."""
        self.path = Path(path)
        self.buses = buses
        self.format = log_format(self.path)
        check_regular(self.path, InputError, "log file", missing=True)  # not /dev/zero, a FIFO ...
        self.channel = None if channel is None else str(channel)
        self.start = start
        self.stop = stop
        self.report = LogReport(str(self.path), self.format)
        self.size = self.path.stat().st_size  # bytes on disk (progress)
        self._told: Any = None
        self._done = 0

    def bytes_read(self) -> int:
        """Bytes of the file read so far (all of it once read to its end; progress)."""
        if self._told is not None:
            n = self._told()
            if n >= 0:
                self._done = min(n, self.size)
        return self._done

    def first_time(self) -> float:
        """The timestamp of the file's first frame (of its channel); InputError if none."""
        reader, _, _ = _open(self.path, self.format)
        try:
            with _capture_skips():
                for msg in reader:
                    if math.isfinite(msg.timestamp) and (
                        self.channel is None
                        or channel_name(msg.channel, self.format) == self.channel
                    ):
                        return float(msg.timestamp)
        except Exception:  # the full read reports it, with the line
            return math.inf
        finally:
            with contextlib.suppress(Exception):
                reader.stop()
        return math.inf

    def __iter__(self) -> Iterator[tuple[can.Message, float]]:
        rep = self.report
        fmt = self.format
        reader, lines, audit = _open(self.path, fmt)
        self._told = _byte_counter(reader)
        want = self.channel
        start = -math.inf if self.start is None else self.start
        stop = math.inf if self.stop is None else self.stop
        candump = fmt == "log"
        prev = -math.inf
        seen = frames = errors = remotes = fds = extended = other = outside = 0
        longest, longest_at, first_t = 0.0, None, None
        channels: Counter[Any] = Counter()
        with _capture_skips() as skipped:
            try:
                for msg in reader:
                    seen += 1
                    channels[msg.channel] += 1
                    if want is not None and channel_name(msg.channel, fmt) != want:
                        other += 1
                        continue
                    if self.buses is not None:
                        bus = self.buses.get(channel_name(msg.channel, fmt) or "")
                        if bus is None:
                            other += 1
                            continue
                        msg.channel = bus
                    t = msg.timestamp
                    if not math.isfinite(t):  # '(nan)' in a candump line: no time to put it at
                        rep.no_time += 1
                        if rep.first_no_time is None:
                            rep.first_no_time = self._where(lines, seen)
                        continue
                    if t < prev:
                        t = self._backwards(t, prev, seen)
                    if not (start <= t < stop):
                        outside += 1
                        prev = t
                        continue
                    if candump and (msg.is_extended_id or msg.is_error_frame):
                        _fix_candump_error(msg, lines)
                    if msg.is_extended_id:
                        extended += 1
                    if t - prev > longest and frames:
                        longest, longest_at = t - prev, t
                    prev = t
                    if first_t is None:
                        first_t = t
                    frames += 1
                    if msg.is_error_frame:
                        errors += 1
                    elif msg.is_remote_frame:
                        remotes += 1
                    elif msg.is_fd:
                        fds += 1
                    yield msg, t
            except InputError:
                raise
            except (EOFError, zlib.error) as exc:  # a gzip stream without its end
                rep.truncated = f"the compressed stream ends early ({_one_line(exc)})"
            except Exception as exc:
                where = self._where(lines, seen)
                if lines is not None and not lines.last.endswith("\n"):
                    rep.truncated = f"line {lines.line} is incomplete ({lines.last.strip()!r})"
                else:
                    why = _one_line(exc)
                    if fmt == "trc":
                        why = _trc_reason(self.path, why)
                    raise InputError(
                        f"{where}: cannot read this {FORMAT_NAMES[fmt]} log: {why} "
                        f"({seen} frames read before)"
                    ) from None
            finally:
                finish_report(
                    rep, (seen, frames, other, outside, errors, remotes, fds, extended),
                    (first_t, prev if frames else None, longest, longest_at), channels,
                    (skipped.count, skipped.first), audit,
                )  # fmt: skip
                self._told, self._done = None, self.size
                with contextlib.suppress(Exception):
                    reader.stop()
        if rep.frames == 0:
            raise InputError(self._why_empty())

    def _backwards(self, t: float, prev: float, seen: int) -> float:
        """A frame stamped before the one before it: counted, taken at ``prev``; a step back
        of more than :data:`BACK_LIMIT_S` is an error."""
        back = prev - t
        if back > BACK_LIMIT_S:
            raise InputError(
                f"{self.path}: frame {seen}: time goes back {back:.6g} s "
                f"({t:.6f} after {prev:.6f}): a clock reset? split the log "
                f"there and give the parts as separate logs"
            )
        rep = self.report
        rep.backwards += 1
        rep.max_backwards_s = max(rep.max_backwards_s, back)
        if rep.first_backwards is None:
            rep.first_backwards = seen
        return prev

    def _where(self, lines: _Lines | None, seen: int) -> str:
        if lines is not None:
            return f"{self.path}:{lines.line}"
        return f"{self.path}: after frame {seen}"

    def _why_empty(self) -> str:
        rep = self.report
        if rep.read == 0:
            extra = (
                " (an MF4 holds frames only when it was recorded as CAN bus logging)"
                if self.format == "mf4"
                else ""
            )
            return f"{self.path}: the log holds no frames{extra}"
        if rep.other_channel == rep.read:
            have = ", ".join(sorted(rep.channels)) or "none"
            return f"{self.path}: no frames on channel {self.channel} (channels in the log: {have})"
        return (
            f"{self.path}: no frames in the time range ({rep.read} frames, "
            f"{rep.outside_range} outside --start/--stop)"
        )


def finish_report(
    rep: LogReport,
    counts: tuple[int, ...],
    times: tuple[float | None, float | None, float, float | None],
    channels: Counter[Any],
    skipped: tuple[int, str | None],
    audit: Any,
) -> None:
    """Write what a read found into its report (the per-frame and the bulk source's):
    ``counts`` read, passed, other channel, outside the range, error, remote, FD and
    extended frames; ``times`` first and last time, longest gap and where; the frames
    per channel as read; the lines python-can skipped (count, first); the BLF audit."""
    rep.read, rep.frames, rep.other_channel, rep.outside_range = counts[:4]
    rep.error_frames, rep.remote_frames, rep.fd_frames, rep.extended = counts[4:]
    rep.first_t, rep.last_t, rep.longest_gap_s, rep.longest_gap_at = times
    rep.channels = Counter({channel_name(c, rep.format) or "-": n for c, n in channels.items()})
    rep.skipped_lines, rep.skipped_example = skipped
    if audit is not None:
        rep.skipped_objects = audit.skipped(bus_events=True)
        rep.other_objects = audit.skipped(bus_events=False)
        rep.notes.extend(audit.notes)
        if audit.truncated and rep.truncated is None:
            rep.truncated = audit.truncated


def _fix_candump_error(msg: can.Message, lines: _Lines | None) -> None:
    """Mark a candump error frame that python-can returned as an extended data frame, and
    give a bus error frame the channel, error class and data bytes python-can leaves out."""
    if lines is None:
        return
    text = lines.last
    hash_at = text.find("#")
    begin = text.rfind(" ", 0, hash_at) + 1
    if hash_at - begin != 8 or text[begin] in "01":
        return  # an extended data frame (ids are below 0x20000000)
    try:
        ident = int(text[begin:hash_at], 16)
    except ValueError:
        return
    if not ident & _CAN_ERR_FLAG:
        return
    if msg.is_error_frame:  # python-can's bus error frame: no channel, no id, no data
        fields = text.split()
        with contextlib.suppress(ValueError, IndexError):
            msg.data = bytearray.fromhex(text[hash_at + 1 :].split()[0])
            msg.dlc = len(msg.data)
            msg.arbitration_id, msg.is_extended_id = ident & 0x1FFFFFFF, False
            channel = fields[1]
            msg.channel = int(channel) if channel.isdigit() else channel
        return
    msg.is_error_frame = True
    msg.is_extended_id = False


@dataclass
class LogSet:
    """Several logs as one time-ordered stream of ``(msg, t)``; reports per file."""

    sources: list[LogSource]
    origin: float  # the first frame time of the earliest log: the zero of start/stop

    @property
    def reports(self) -> list[LogReport]:
        return [s.report for s in self.sources]

    def __iter__(self) -> Iterator[tuple[can.Message, float]]:
        if len(self.sources) == 1:
            yield from self.sources[0]
            return
        yield from heapq.merge(*self.sources, key=_time)

    def warnings(self) -> list[str]:
        return [w for s in self.sources for w in s.report.warnings()]

    @property
    def size(self) -> int:
        """Bytes of all the files on disk."""
        return sum(s.size for s in self.sources)

    def bytes_read(self) -> int:
        """Bytes read so far of all the files (progress: :attr:`size` when done)."""
        return sum(s.bytes_read() for s in self.sources)


def _time(item: tuple[can.Message, float]) -> float:
    return item[1]


def read_logs(
    paths: Sequence[str | Path],
    *,
    channel: str | None = None,
    start: float | None = None,
    stop: float | None = None,
    buses: Mapping[str, str] | None = None,
) -> LogSet:
    """Open ``paths`` as one stream; ``start``/``stop`` in seconds from the first frame;
    ``buses`` maps log channels to the names of a config's redundant buses (LogSource).

    Each file is opened once up front to find its first frame time (the zero of the
    range is the earliest of them), then streamed.
    """
    if not paths:
        raise InputError("no log files given")
    if start is not None and stop is not None and stop <= start:
        raise InputError(f"--stop {stop:g} must be after --start {start:g}")
    sources = [LogSource(p, channel=channel, buses=buses) for p in paths]
    firsts = [s.first_time() for s in sources]
    origin = min(firsts)
    if not math.isfinite(origin):
        # none has a frame: let the first one say why, with its line
        for s in sources:
            for _ in s:
                pass
        raise InputError(f"{sources[0].path}: the log holds no frames")
    for s in sources:
        s.start = None if start is None else origin + start
        s.stop = None if stop is None else origin + stop
    return LogSet(sources, origin)


def iter_frames(path: str | Path) -> Iterable[can.Message]:
    """Every frame of one log as python-can reads it, nothing checked (tests, bench)."""
    reader, _, _ = _open(Path(path), log_format(path))
    return reader
