"""Bulk log readers: a log's frames as numpy arrays, a chunk at a time (the columnar replay).

python-can's readers build one ``can.Message`` per frame, which costs more than the
parse itself. The readers here parse the common formats straight into arrays
(:class:`Frames`: time, id, flags, DLC, data, channel):

* **BLF**: the container loop, corruption and truncation checks are those of
  :class:`gateway.files.logs.blf.AuditedBLFReader`; only a container's objects are
  parsed differently: every ``LOBJ`` signature is found with numpy, and when they
  chain object after object (each next one within 8 bytes of the end of the one
  before, as python-can's reader looks for it) the fields of CAN_MESSAGE,
  CAN_MESSAGE2, CAN_ERROR_EXT, CAN_FD_MESSAGE and CAN_FD_MESSAGE_64 objects are
  gathered at their offsets, as python-can's ``_parse_data`` reads them. A container
  that does not chain (a signature inside a payload, an odd object), or a field
  python-can would read differently (a timestamp of 2**53 or more, an FD-64 object
  whose data does not fit), goes through python-can's own parse, frames turned into
  arrays.
* **candump** ``.log``: the lines python-can's ``CanutilsLogReader`` takes, parsed
  with plain string operations (no ``Message``); the error-class frames that
  python-can returns as extended data frames are marked for
  :mod:`gateway.files.logs.read`'s fix, as the per-frame path does.
* **ASC**: python-can's ``ASCReader`` reads the header (and the trigger blocks' dates);
  the classic, remote, error and CAN FD frame lines of a hex-base log are parsed a
  chunk at a time as byte matrices: lines of one length with their spaces at the same
  places share their tokens' columns, so every field is one column slice checked and
  converted for all of them (the time as python-can's ``float()`` gives it). Every
  other line (events, comments, decimal base, tabs, a line a check refuses) goes
  through a copy of python-can's loop calling its own line methods.

Anything a bulk reader does not take (another format, an unknown line, a parse
error) is read by python-can: the file is opened again with python-can's reader,
the frames already delivered are skipped, and the rest comes from it, so the result
is python-can's in every case (``tests/test_logs_bulk.py`` checks every log of the
repository and generated ones with error, remote, FD and extended frames against
``can.LogReader``, frame for frame). :attr:`BulkSource.reader` says which reader
read the file, the replay's summary shows it.
"""

from __future__ import annotations

import contextlib
import math
import operator
import re
import zlib
from collections import Counter
from collections.abc import Generator, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import can
import can.io.asc as _pc_asc
import numpy as np

from gateway.errors import InputError
from gateway.files.logs import blf as _blf
from gateway.files.logs.read import (
    _CAN_ERR_FLAG,
    FORMAT_NAMES,
    LogSource,
    _byte_counter,
    _capture_skips,
    _Lines,
    _one_line,
    _open,
    channel_name,
    finish_report,
)

#: frames per chunk of the text readers and of python-can's fallback
CHUNK = 32_768
#: BLF containers (a few thousand frames each) joined to runs of at least this many frames
#: (_coalesced): measured on the 16-variable bench log, 8 192 keeps most of the CPU a run
#: of 32 768 saves, and peak RSS flat (1 and 10 minutes: 80 and 82 MiB; at 32 768: 92, 97)
BLF_RUN = 8_192

# flag bits of Frames.flags
EXT = 1
REMOTE = 2
ERROR = 4
FD = 8
BRS = 16
ESI = 32
RX = 64
#: candump: python-can returned an error-class frame as an extended data frame; the
#: source marks it an error frame (gateway.files.logs.read._fix_candump_error)
ERR_CLASS = 128

_CAN_ERR_BUSERROR = 0x00000080
_FD_LEN = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64] + [64] * 240, np.uint8)


@dataclass
class Frames:
    """A run of frames as arrays; ``data[i, :length[i]]`` is frame i's payload."""

    t: np.ndarray  # float64 seconds
    can_id: np.ndarray  # uint32, without the extended flag
    flags: np.ndarray  # uint8, EXT | REMOTE | ERROR | FD | BRS | ESI | RX
    dlc: np.ndarray  # int16: python-can's Message.dlc
    length: np.ndarray  # int16: len(Message.data)
    data: np.ndarray  # (N, 8) or (N, 64) uint8
    channel: np.ndarray  # int32 index into ``channels``
    channels: list[Any]  # python-can's channel values

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def key(self) -> np.ndarray:
        """The frame key of :func:`gateway.canbus.dbc.frame_key`: id | 0x80000000 if extended."""
        return self.can_id | ((self.flags & EXT).astype(np.uint32) << np.uint32(31))

    def take(self, index: Any) -> Frames:
        """The frames selected by ``index`` (a mask, a slice or indices)."""
        return Frames(
            self.t[index], self.can_id[index], self.flags[index], self.dlc[index],
            self.length[index], self.data[index], self.channel[index], self.channels,
        )  # fmt: skip

    def payload(self, i: int) -> bytes:
        return self.data[i, : self.length[i]].tobytes()

    def message(self, i: int, t: float | None = None) -> can.Message:
        """Frame ``i`` as python-can's reader builds it (the per-frame writers, tests)."""
        f = int(self.flags[i])
        return can.Message(
            timestamp=float(self.t[i]) if t is None else t,
            arbitration_id=int(self.can_id[i]),
            is_extended_id=bool(f & EXT),
            is_remote_frame=bool(f & REMOTE),
            is_error_frame=bool(f & ERROR),
            channel=self.channels[int(self.channel[i])],
            dlc=int(self.dlc[i]),
            data=self.payload(i),
            is_fd=bool(f & FD),
            is_rx=bool(f & RX),
            bitrate_switch=bool(f & BRS),
            error_state_indicator=bool(f & ESI),
            check=False,
        )

    def messages(self) -> Iterator[can.Message]:
        for i in range(len(self)):
            yield self.message(i)

    @classmethod
    def empty(cls, width: int = 8) -> Frames:
        return cls(
            np.zeros(0), np.zeros(0, np.uint32), np.zeros(0, np.uint8), np.zeros(0, np.int16),
            np.zeros(0, np.int16), np.zeros((0, width), np.uint8), np.zeros(0, np.int32), [],
        )  # fmt: skip

    @classmethod
    def from_messages(cls, msgs: Sequence[can.Message], marks: Sequence[int] = ()) -> Frames:
        """python-can's frames as arrays (``marks``: extra flag bits per frame)."""
        n = len(msgs)
        width = 64 if any(len(m.data or b"") > 8 for m in msgs) else 8
        data = np.zeros((n, width), np.uint8)
        flags = np.zeros(n, np.uint8)
        chan_index: dict[Any, int] = {}
        chans = np.zeros(n, np.int32)
        lengths = np.zeros(n, np.int16)
        for i, m in enumerate(msgs):
            d = m.data or b""
            if d:
                data[i, : len(d)] = np.frombuffer(bytes(d), np.uint8)
            lengths[i] = len(d)
            flags[i] = (
                (EXT if m.is_extended_id else 0) | (REMOTE if m.is_remote_frame else 0)
                | (ERROR if m.is_error_frame else 0) | (FD if m.is_fd else 0)
                | (BRS if m.bitrate_switch else 0) | (ESI if m.error_state_indicator else 0)
                | (RX if m.is_rx else 0)
            )  # fmt: skip
            key = (type(m.channel), m.channel)
            c = chan_index.get(key)
            if c is None:
                c = chan_index[key] = len(chan_index)
            chans[i] = c
        for i, mark in enumerate(marks):
            flags[i] |= mark
        return cls(
            np.array([m.timestamp for m in msgs], np.float64),
            np.array([m.arbitration_id for m in msgs], np.uint32).reshape(n),
            flags,
            np.array([m.dlc for m in msgs], np.int16).reshape(n),
            lengths,
            data,
            chans,
            [v for _, v in chan_index],
        )


def concat(parts: Sequence[Frames]) -> Frames:
    """One run of several (their channel tables merged)."""
    parts = [p for p in parts if len(p)]
    if not parts:
        return Frames.empty()
    if len(parts) == 1:
        return parts[0]
    width = max(p.data.shape[1] for p in parts)
    table: dict[Any, int] = {}
    chans = []
    for p in parts:
        remap = np.array(
            [table.setdefault((type(v), v), len(table)) for v in p.channels] or [0], np.int32
        )
        chans.append(remap[p.channel])
    data = [
        p.data
        if p.data.shape[1] == width
        else np.pad(p.data, ((0, 0), (0, width - p.data.shape[1])))
        for p in parts
    ]
    return Frames(
        np.concatenate([p.t for p in parts]), np.concatenate([p.can_id for p in parts]),
        np.concatenate([p.flags for p in parts]), np.concatenate([p.dlc for p in parts]),
        np.concatenate([p.length for p in parts]), np.concatenate(data),
        np.concatenate(chans), [v for _, v in table],
    )  # fmt: skip


def _channels_of(raw: np.ndarray, offset: int) -> tuple[np.ndarray, list[Any]]:
    values, index = np.unique(raw, return_inverse=True)
    return index.astype(np.int32), [int(v) - offset for v in values]


# -- BLF ---------------------------------------------------------------------------------


def _u(b: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
    """Little-endian unsigned integers of ``width`` bytes at offsets ``at`` of ``b``."""
    out = b[at].astype(np.uint64)
    for k in range(1, width):
        out |= b[at + k].astype(np.uint64) << np.uint64(8 * k)
    return out


def _coalesced(parts: Iterator[Frames], size: int = BLF_RUN) -> Iterator[Frames]:
    """Runs of at least ``size`` frames joined from smaller ones (a BLF container holds a
    few thousand: every consumer pays a fixed cost per chunk, per input message for the
    columnar feed). A reader error is raised after the frames read before it are yielded,
    so that nothing read is lost, and a fallback reader that skips the frames delivered
    starts at the first frame not yielded."""
    buf: list[Frames] = []
    n = 0
    try:
        for part in parts:
            buf.append(part)
            n += len(part)
            if n >= size:
                joined, buf, n = concat(buf), [], 0
                yield joined
    except Exception:
        if buf:
            joined, buf = concat(buf), []
            yield joined
        raise
    if buf:
        yield concat(buf)


class _Irregular(Exception):
    """A container the array parse does not take: python-can's parse reads it."""


class BulkBLFReader(_blf.AuditedBLFReader):
    """:class:`AuditedBLFReader` whose containers come out as :class:`Frames`."""

    def _container(self, data: bytes, offset: int) -> Iterator[Any]:
        full = self._tail + data if self._tail else data
        try:
            frames, end, kinds = self._parse_arrays(full)
        except _Irregular:
            # python-can's parse (the parent's, which prepends the tail itself); the frames
            # before an error in it are kept, as the per-frame path keeps them
            msgs: list[can.Message] = []
            try:
                msgs.extend(super()._container(data, offset))
            finally:
                if msgs:
                    yield Frames.from_messages(msgs)
            return
        self._tail = full[end:]
        self.frames += len(frames)
        self.objects.update(kinds)
        if len(frames):
            yield frames

    def _parse_arrays(self, data: bytes) -> tuple[Frames, int, Counter[int]]:
        n = len(data)
        b = np.frombuffer(data, np.uint8)
        if n < 16:
            if n >= 8:
                raise _Irregular
            return Frames.empty(), 0, Counter()
        cand = np.flatnonzero(
            (b[:-3] == 0x4C) & (b[1:-2] == 0x4F) & (b[2:-1] == 0x42) & (b[3:] == 0x4A)
        )
        whole = cand[cand + 16 <= n]
        if whole.size == 0:
            if n >= 8:
                raise _Irregular
            return Frames.empty(), 0, Counter()
        size = _u(b, whole + 8, 4).astype(np.int64)
        nxt = whole + size
        complete = nxt <= n
        k = int(np.argmin(complete)) if not complete.all() else whole.size
        # the chain: the first object within 8 bytes of 0, each next one within 8 of the end
        # of the one before; a candidate before that end is a signature inside a payload
        starts = whole[:k]
        ends = nxt[:k]
        if k == 0:
            if whole[0] >= 8:
                raise _Irregular
            return Frames.empty(), 0, Counter()
        prev_end = np.concatenate(([0], ends[:-1]))
        gap = starts - prev_end
        if (gap < 0).any() or (gap >= 8).any() or (size[:k] < 32).any():
            raise _Irregular
        end = int(ends[-1])
        # what python-can finds after the last complete object
        rest = cand[cand >= end]
        if rest.size == 0 or rest[0] - end >= 8:
            if end + 8 <= n:
                raise _Irregular  # python-can: "Could not find next object"
        elif whole.size > k and whole[k] != rest[0]:
            raise _Irregular
        hsize = _u(b, starts + 4, 2).astype(np.int64)
        version = _u(b, starts + 6, 2)
        kind = _u(b, starts + 12, 4).astype(np.int64)
        if ((version != 1) & (version != 2)).any():
            raise _Irregular  # python-can warns and skips: its own path
        kinds = Counter(dict(zip(*np.unique(kind, return_counts=True), strict=True)))
        kinds = Counter({int(a): int(c) for a, c in kinds.items()})
        msg_at = starts + np.where(version == 1, 32, 40)
        tflags = _u(b, starts + 16, 4)
        stamp = _u(b, starts + 24, 8)
        if (stamp >= np.uint64(1 << 53)).any():
            raise _Irregular
        t = stamp.astype(np.float64) / np.where(tflags == 1, 1e5, 1e9)
        t += self.start_timestamp
        parts = []
        order = []
        need = {1: 16, 86: 16, 73: 32, 100: 84, 101: 40}
        for typ in (1, 86, 73, 100, 101):
            sel = np.flatnonzero(kind == typ)
            if sel.size == 0:
                continue
            m = msg_at[sel]
            if ((m + need[typ]) > ends[sel]).any():
                raise _Irregular
            order.append(sel)
            parts.append(self._typed(b, typ, m, sel, t, ends, hsize, starts))
        if not parts:
            return Frames.empty(), end, kinds
        frames = concat(parts)
        idx = np.concatenate(order)
        if len(parts) > 1:
            frames = frames.take(np.argsort(idx, kind="stable"))
        return frames, end, kinds

    def _typed(
        self,
        b: np.ndarray,
        typ: int,
        m: np.ndarray,
        sel: np.ndarray,
        t: np.ndarray,
        ends: np.ndarray,
        hsize: np.ndarray,
        starts: np.ndarray,
    ) -> Frames:
        count = sel.size
        if typ in (1, 86):
            chan = _u(b, m, 2)
            fl = b[m + 2]
            dlc = b[m + 3].astype(np.int16)
            ident = _u(b, m + 4, 4)
            length = np.minimum(dlc, 8)
            data = b[(m + 8)[:, None] + np.arange(8)]
            data = np.where(np.arange(8) < length[:, None], data, 0).astype(np.uint8)
            flags = (fl & 0x80 != 0) * REMOTE + (fl & 1 == 0) * RX
        elif typ == 73:
            chan = _u(b, m, 2)
            dlc = b[m + 10].astype(np.int16)
            ident = _u(b, m + 16, 4)
            length = np.minimum(dlc, 8)
            data = b[(m + 24)[:, None] + np.arange(8)]
            data = np.where(np.arange(8) < length[:, None], data, 0).astype(np.uint8)
            flags = np.full(count, ERROR | RX)
        elif typ == 100:
            chan = _u(b, m, 2)
            fl = b[m + 2]
            dlc = _FD_LEN[b[m + 3]].astype(np.int16)
            ident = _u(b, m + 4, 4)
            fd = b[m + 13]
            length = np.minimum(b[m + 14], 64).astype(np.int16)
            data = b[(m + 20)[:, None] + np.arange(64)]
            data = np.where(np.arange(64) < length[:, None], data, 0).astype(np.uint8)
            flags = (
                (fl & 0x80 != 0) * REMOTE + (fl & 1 == 0) * RX + (fd & 1 != 0) * FD
                + (fd & 2 != 0) * BRS + (fd & 4 != 0) * ESI
            )  # fmt: skip
        else:  # CAN_FD_MESSAGE_64
            chan = b[m].astype(np.uint64)
            dlc = _FD_LEN[b[m + 1]].astype(np.int16)
            valid = b[m + 2].astype(np.int64)
            ident = _u(b, m + 4, 4)
            fd = _u(b, m + 12, 4)
            direction = b[m + 34]
            ext = b[m + 35].astype(np.int64)
            obj_size = ends[sel] - starts[sel]
            field = np.minimum(valid, np.where(ext != 0, ext, obj_size) - hsize[sel] - 40)
            if (valid > 64).any() or (field < 0).any() or ((m + 40 + field) > ends[sel]).any():
                raise _Irregular
            length = valid.astype(np.int16)
            data = b[np.minimum((m + 40)[:, None] + np.arange(64), b.size - 1)]
            data = np.where(np.arange(64) < field[:, None], data, 0).astype(np.uint8)
            flags = (
                (fd & 0x10 != 0) * REMOTE + (direction == 0) * RX + (fd & 0x1000 != 0) * FD
                + (fd & 0x2000 != 0) * BRS + (fd & 0x4000 != 0) * ESI
            )  # fmt: skip
        flags = np.asarray(flags, np.uint8) | ((ident & np.uint64(0x80000000)) != 0).astype(
            np.uint8
        )
        channel, channels = _channels_of(chan, 1)
        return Frames(
            t[sel], (ident & np.uint64(0x1FFFFFFF)).astype(np.uint32), flags, dlc,
            np.asarray(length, np.int16), data, channel, channels,
        )  # fmt: skip


# -- candump ------------------------------------------------------------------------------


class _Unparsed(Exception):
    """A line the bulk parser does not take: python-can reads the file from there."""


#: what a candump bus error frame is given from its line: id, data, channel
BusError = tuple[int, bytes, Any]


def bus_error_fix(text: str) -> BusError | None:
    """The id, data and channel of a candump bus error frame's line (python-can's reader
    leaves them out), as the per-frame source gives them (``_fix_candump_error``); None
    where it gives none."""
    hash_at = text.find("#")
    begin = text.rfind(" ", 0, hash_at) + 1
    if hash_at - begin != 8 or text[begin] in "01":
        return None
    try:
        ident = int(text[begin:hash_at], 16)
        if not ident & _CAN_ERR_FLAG:
            return None
        data = bytes.fromhex(text[hash_at + 1 :].split()[0])
        channel = text.split()[1]
    except (ValueError, IndexError):
        return None
    return ident & 0x1FFFFFFF, data, int(channel) if channel.isdigit() else channel


def candump_error_class(id_text: str) -> bool:
    """Whether python-can returned this candump id as an extended data frame although it is
    an error class (8 hex digits with the CAN error flag, not a bus error)."""
    if len(id_text) != 8 or id_text[0] in "01":
        return False
    try:
        return bool(int(id_text, 16) & _CAN_ERR_FLAG)
    except ValueError:
        return False


def _candump(lines: Iterable[str], fixes: dict[int, BusError]) -> Iterator[Frames]:
    """candump -L lines as python-can's ``CanutilsLogReader`` reads them, in chunks;
    ``fixes`` gets what the source gives a bus error frame (:func:`bus_error_fix`), by
    frame number."""
    cols: _Columns = ([], [], [], [], [], [])
    try:
        yield from _candump_lines(lines, cols, fixes)
    except Exception:
        if cols[0]:  # the frames before the line: python-can reads on from there
            yield _text_frames(*cols)
        raise
    if cols[0]:
        yield _text_frames(*cols)


#: time, id, flags, DLC, payload and channel of each frame parsed
_Columns = tuple[list[float], list[int], list[int], list[int], list[bytes], list[Any]]


def _candump_lines(
    lines: Iterable[str], cols: _Columns, fixes: dict[int, BusError]
) -> Iterator[Frames]:
    ts, ids, fl, dlcs, payloads, chans = cols
    done = 0  # frames of the chunks yielded
    for line in lines:
        temp = line.strip()
        if not temp:
            continue
        parts = temp.split()
        if temp[-2:].lower() in (" r", " t"):
            if len(parts) != 4:
                raise _Unparsed
            stamp, chan, frame, rx_text = parts
            rx = RX if rx_text.lower() == "r" else 0
        else:
            if len(parts) != 3:
                raise _Unparsed
            stamp, chan, frame = parts
            rx = RX
        if "#" in chan or not stamp.startswith("(") or not stamp.endswith(")"):
            raise _Unparsed
        t = float(stamp[1:-1])
        if not math.isfinite(t):  # python-can's reader, where the line is told
            raise _Unparsed
        id_text, _, data = frame.partition("#")
        if not _ or not id_text.isascii():
            raise _Unparsed
        can_id = int(id_text, 16)
        flags = rx
        if len(id_text) > 3:
            flags |= EXT
        if data and data[0] == "#":
            flags |= FD
            fd_flags = int(data[1])
            flags |= (BRS if fd_flags & 1 else 0) | (ESI if fd_flags & 2 else 0)
            data = data[2:]
        if data and data[0].lower() == "r":
            flags |= REMOTE
            dlc = int(data[1:]) if len(data) > 1 else 0
            payload = b""
        else:
            if len(data) % 2 or not data.isascii():
                raise _Unparsed
            payload = bytes.fromhex(data)
            dlc = len(payload)
        if can_id & _CAN_ERR_FLAG and can_id & _CAN_ERR_BUSERROR:
            fix = bus_error_fix(line)
            if fix is not None:
                fixes[done + len(ts) + 1] = fix
            ts.append(t)
            ids.append(0)
            # python-can: Message(is_error_frame=True), extended by default
            fl.append(ERROR | RX | EXT | (ERR_CLASS if candump_error_class(id_text) else 0))
            dlcs.append(0)
            payloads.append(b"")
            chans.append(None)
        else:
            if flags & EXT and candump_error_class(id_text):
                flags |= ERR_CLASS
            ts.append(t)
            ids.append(can_id & 0x1FFFFFFF)
            fl.append(flags)
            dlcs.append(dlc)
            payloads.append(payload)
            chans.append(int(chan) if chan.isdigit() else chan)
        if len(ts) >= CHUNK:
            done += len(ts)
            yield _text_frames(*cols)
            for x in cols:
                x.clear()


def _text_frames(
    ts: list[float],
    ids: list[int],
    fl: list[int],
    dlcs: list[int],
    payloads: list[bytes],
    chans: list[Any],
) -> Frames:
    n = len(ts)
    lengths = np.fromiter(map(len, payloads), np.int16, n)
    width = 64 if n and int(lengths.max()) > 8 else 8
    data = np.zeros((n, width), np.uint8)
    if n:
        uniform = int(lengths.min()) == int(lengths.max())
        if uniform:
            w = int(lengths[0])
            if w:
                data[:, :w] = np.frombuffer(b"".join(payloads), np.uint8).reshape(n, w)
        else:
            flat = np.frombuffer(b"".join(payloads), np.uint8)
            rows = np.repeat(np.arange(n), lengths)
            starts = np.cumsum(lengths) - lengths
            cols = np.arange(flat.size) - np.repeat(starts, lengths)
            data[rows, cols] = flat
    table: dict[Any, int] = {}
    codes = np.fromiter((table.setdefault((type(c), c), len(table)) for c in chans), np.int32, n)
    return Frames(
        np.array(ts, np.float64), np.array(ids, np.uint32).reshape(n),
        np.array(fl, np.uint8).reshape(n), np.array(dlcs, np.int16).reshape(n), lengths,
        data, codes, [c for _, c in table],
    )  # fmt: skip


# -- ASC ----------------------------------------------------------------------------------

#: hex digit and decimal digit values of a byte (255: not one)
_HEX = np.full(256, 255, np.uint8)
_HEX[np.frombuffer(b"0123456789abcdef", np.uint8)] = np.arange(16)
_HEX[np.frombuffer(b"ABCDEF", np.uint8)] = np.arange(10, 16)
_DIG = np.full(256, 255, np.uint8)
_DIG[48:58] = np.arange(10)
#: layouts (token positions) tried in a chunk's lines of one length before the rest go
#: through python-can's line code
_LAYOUTS = 16
#: python-can's "Start of measurement" test (ASCReader.__iter__), verbatim
_ASC_START = re.compile(r"^\d+\.\d+\s+Start of measurement")
#: characters of text a chunk (``readlines`` hint), about 10 000 lines of CANoe's width:
#: as fast as 4 times more, and 20 MiB less peak memory (1-min 16-var log: +9 MiB)
_ASC_HINT = 1 << 19
_DLC_LEN = np.array(can.util.CAN_FD_DLC, np.int16)


def _asc(text: Any, relative: bool = False) -> Iterator[Frames]:
    """ASC text as python-can's ``ASCReader(relative_timestamp=relative)`` reads it, in
    chunks: its header code, then the common frame lines parsed a chunk at a time and any
    other line by python-can's own line code. A line that code raises on ends the bulk read
    after the frames before it (:class:`_Unparsed`: python-can reads on from there)."""
    reader = can.ASCReader(text, relative_timestamp=relative)
    reader._extract_header()
    hexa = reader._converted_base == 16
    while True:
        lines = text.readlines(_ASC_HINT)
        if not lines:
            return
        yield from _asc_chunk(reader, lines, hexa)


def _asc_line(reader: can.ASCReader, line: str) -> can.Message | None:
    """One line as ``ASCReader.__iter__``'s loop takes it (its code, in its order): the
    frame, or None (a trigger block sets ``reader.start_time``; other lines are skipped)."""
    line = line.strip()
    if trigger := _pc_asc.ASC_TRIGGER_REGEX.match(line):
        reader.start_time = (
            0.0
            if reader.relative_timestamp
            else reader._datetime_to_timestamp(trigger.group("datetime_string"))
        )
        return None
    if _ASC_START.match(line) or not _pc_asc.ASC_MESSAGE_REGEX.match(line):
        return None
    kwargs: dict[str, Any] = {}
    try:
        stamp, channel, rest = line.split(None, 2)
        kwargs["timestamp"] = float(stamp) + reader.start_time
        if channel == "CANFD":
            kwargs["is_fd"] = True
        elif channel.isdigit():
            kwargs["channel"] = int(channel) - 1
        else:
            return None
    except ValueError:
        return None
    if "is_fd" in kwargs:
        return reader._process_fd_can_frame(rest, kwargs)
    return reader._process_classic_can_frame(rest, kwargs)


def _pick(col: Sequence[str], index: np.ndarray) -> Sequence[str]:
    if index.size == len(col):
        return col
    if index.size == 1:
        return (col[int(index[0])],)
    return operator.itemgetter(*index.tolist())(col) if index.size else ()


def _asc_chunk(reader: can.ASCReader, lines: list[str], hexa: bool) -> Iterator[Frames]:
    n = len(lines)
    matched = np.zeros(n, bool)
    fast_parts: list[Frames] = []
    fast_at: list[np.ndarray] = []
    if hexa:
        for rows, frames in _asc_fixed(lines):
            matched[rows] = True
            fast_parts.append(frames)
            fast_at.append(rows)
    fast = concat(fast_parts) if fast_parts else None
    fast_line = np.concatenate(fast_at) if fast_at else np.zeros(0, np.int64)
    if len(fast_parts) > 1:  # in file order (the groups come by line length)
        order = np.argsort(fast_line, kind="stable")
        fast, fast_line = concat(fast_parts).take(order), fast_line[order]
    # the other lines in file order, by python-can's code; the trigger blocks' start times
    start0 = reader.start_time
    changed: list[int] = []
    starts: list[float] = []
    msgs: list[can.Message] = []
    slow_line: list[int] = []
    parts: list[Frames] = []
    at: list[np.ndarray] = []
    bad = -1
    try:
        for i in np.flatnonzero(~matched).tolist():
            bad = i
            before = reader.start_time
            msg = _asc_line(reader, lines[i])
            if msg is not None:
                if not math.isfinite(msg.timestamp):  # python-can's reader, where it is told
                    raise _Unparsed
                msgs.append(msg)
                slow_line.append(i)
            elif reader.start_time != before:
                changed.append(i)
                starts.append(reader.start_time)
    except Exception:
        if fast is not None:
            keep = fast_line < bad
            parts.append(_with_start(fast.take(keep), fast_line[keep], start0, changed, starts))
            at.append(fast_line[keep])
        if msgs:
            parts.append(Frames.from_messages(msgs))
            at.append(np.array(slow_line, np.int64))
        if parts:
            yield _in_line_order(parts, at)
        raise _Unparsed from None
    if fast is not None and len(fast):
        parts.append(_with_start(fast, fast_line, start0, changed, starts))
        at.append(fast_line)
    if msgs:
        parts.append(Frames.from_messages(msgs))
        at.append(np.array(slow_line, np.int64))
    if parts:
        yield _in_line_order(parts, at)


def _asc_fixed(lines: list[str]) -> Iterator[tuple[np.ndarray, Frames]]:
    """The classic data frame lines (hex base), parsed as byte matrices: the lines of one
    length whose spaces fall at the same places share their tokens' columns, so each field
    is a column slice checked and converted for all of them at once. Yields (line numbers
    in the chunk, frames without the start time); lines not taken are left out."""
    n = len(lines)
    lens = np.fromiter(map(len, lines), np.int64, n)
    order = np.argsort(lens, kind="stable")
    cuts = np.flatnonzero(np.diff(lens[order])) + 1
    for idx in np.split(order, cuts):
        width = int(lens[idx[0]])
        if width < 12:  # "0.0 1 1 Rx d 0" is 14: no frame line this short
            continue
        group = _pick(lines, idx)
        raw = "".join(group).encode("utf-8", "replace")
        if len(raw) != width * idx.size:  # some are not ASCII: python-can's code for those
            ascii_ = np.fromiter(map(str.isascii, group), bool, idx.size)
            idx = idx[ascii_]
            if not idx.size:
                continue
            raw = "".join(_pick(lines, idx)).encode()
        mat = np.frombuffer(raw, np.uint8).reshape(idx.size, width)
        space = (mat == 32) | (mat == 10)
        todo = np.arange(idx.size)
        for _ in range(_LAYOUTS):
            if not todo.size:
                break
            layout = space[todo[0]]
            same = (space[todo] == layout).all(axis=1)
            rows, todo = todo[same], todo[~same]
            edge = np.diff(np.concatenate(([0], (~layout).view(np.int8), [0])))
            begins, ends = np.flatnonzero(edge == 1).tolist(), np.flatnonzero(edge == -1).tolist()
            spans = list(zip(begins, ends, strict=True))
            got = _asc_layout(mat[rows], spans)
            if got is None:  # the first is no frame line of ours: python-can's code for all
                continue
            frames, ok = got
            if len(frames):
                yield idx[rows[ok]], frames
            # the others of the layout may be lines of another kind ("d 0" and "r 0"): tried
            # again by their own first (a first that is not its kind's is left out)
            again = rows[~ok] if ok[0] else rows[~ok][1:]
            todo = np.concatenate((again, todo))


def _asc_layout(mat: np.ndarray, spans: list[tuple[int, int]]) -> tuple[Frames, np.ndarray] | None:
    """Lines sharing token columns ``spans`` read as python-can reads a classic or CAN FD
    data frame line: the frames of the rows that are one exactly, and which rows those
    are; None if the layout is not one of those lines'."""
    stamp = _stamp(mat, spans[0]) if len(spans) >= 3 else None
    if stamp is None:
        return None
    (s1, e1), (s2, e2) = spans[1:3]
    if e1 - s1 == 5 and mat[0, s1:e1].tobytes() == b"CANFD":
        return _asc_fd(mat, spans, *stamp) if len(spans) >= 6 else None
    if e2 - s2 == 10 and mat[0, s2:e2].tobytes() == b"ErrorFrame":
        return _asc_error(mat, spans, *stamp)
    if len(spans) >= 5 and spans[4][1] - spans[4][0] == 1 and mat[0, spans[4][0]] == 114:
        return _asc_remote(mat, spans, *stamp)
    return _asc_classic(mat, spans, *stamp) if len(spans) >= 6 else None


def _asc_error(
    mat: np.ndarray, spans: list[tuple[int, int]], t: np.ndarray, ok: np.ndarray
) -> tuple[Frames, np.ndarray] | None:
    """time, channel, ErrorFrame (then anything): python-can's Message(is_error_frame=True)
    with its defaults (id 0, extended, received, no data)."""
    s2, e2 = spans[2]
    chan, good = _number(mat, spans[1])
    ok &= good & (mat[:, s2:e2] == np.frombuffer(b"ErrorFrame", np.uint8)).all(axis=1)
    k = mat.shape[0]
    zero = np.zeros(k, np.int64)
    flags = np.full(k, ERROR | EXT | RX)
    return _frames(ok, t, chan, zero, flags, zero, zero, np.zeros((k, 8), np.uint8))


def _asc_remote(
    mat: np.ndarray, spans: list[tuple[int, int]], t: np.ndarray, ok: np.ndarray
) -> tuple[Frames, np.ndarray] | None:
    """time, channel, id[x], Rx|Tx, r, [DLC] (then anything): python-can reads the token
    after ``r`` as a hex DLC when it is all digits, else the DLC is 0."""
    head = _head(mat, spans[1], spans[2], spans[3])
    if head is None:
        return None
    chan, ident, ext, rx, good = head
    ok &= good & (mat[:, spans[4][0]] == 114)
    k = mat.shape[0]
    dlc = np.zeros(k, np.int64)
    if len(spans) > 5:
        s5, e5 = spans[5]
        digits = (_DIG[mat[:, s5:e5]] != 255).all(axis=1)  # python-can: dlc_str.isdigit()
        value, good = _number(mat, spans[5], _HEX, 16)
        ok &= ~digits | good
        dlc = np.where(digits, value, 0)
    flags = ext * EXT + rx * RX + REMOTE
    return _frames(
        ok, t, chan, ident, flags, dlc, np.zeros(k, np.int64), np.zeros((k, 8), np.uint8)
    )


def _asc_classic(
    mat: np.ndarray, spans: list[tuple[int, int]], t: np.ndarray, ok: np.ndarray
) -> tuple[Frames, np.ndarray] | None:
    """time, channel, id[x], Rx|Tx, d, DLC, the data bytes (then anything)."""
    (s4, e4), (s5, e5) = spans[4:6]
    head = _head(mat, spans[1], spans[2], spans[3])
    if e4 - s4 != 1 or e5 - s5 != 1 or head is None:
        return None
    chan, ident, ext, rx, good = head
    ok &= good & (mat[:, s4] == 100)
    code, good = _number(mat, spans[5], _HEX, 16)
    ok &= good
    dlc = _DLC_LEN[np.minimum(code, 15)]
    # python-can takes the first min(8, dlc2len(DLC)) tokens after the DLC
    take = np.minimum(np.minimum(dlc, 8), len(spans) - 6)
    data, good = _payload(mat, spans[6:], take, 8)
    ok &= good
    flags = ext * EXT + rx * RX
    return _frames(ok, t, chan, ident, flags, dlc, take, data)


def _asc_fd(
    mat: np.ndarray, spans: list[tuple[int, int]], t: np.ndarray, ok: np.ndarray
) -> tuple[Frames, np.ndarray] | None:
    """time, CANFD, channel, Rx|Tx, id[x], [name], BRS, ESI, DLC, data length, the data
    bytes, then at least one more token (python-can's split needs it)."""
    s1, e1 = spans[1]
    s5, e5 = spans[5]
    named = not mat[0, s5:e5].tobytes().isdigit()  # python-can: frame_name_or_brs.isdigit()
    head = 6 if named else 5
    if len(spans) < head + 5:
        return None
    (sb, eb), (se, ee), (sd, ed), (sl, el) = spans[head : head + 4]
    if eb - sb != 1 or ee - se != 1 or ed - sd != 1 or not 1 <= el - sl <= 2:
        return None
    fields = _head(mat, spans[2], spans[4], spans[3])
    if fields is None:
        return None
    chan, ident, ext, rx, good = fields
    ok &= good & (mat[:, s1:e1] == np.frombuffer(b"CANFD", np.uint8)).all(axis=1)
    if named:  # a name of digits alone would be python-can's BRS
        ok &= (_DIG[mat[:, s5:e5]] == 255).any(axis=1)
    else:
        ok &= _DIG[mat[:, s5]] != 255
    code, good = _number(mat, spans[head + 2], _HEX, 16)
    ok &= good
    length, good = _number(mat, spans[head + 3])
    ok &= good & (length <= 64)
    remote = length == 0
    # a DLC that does not give the data length: python-can warns, its own code reads it
    ok &= remote | (_DLC_LEN[np.minimum(code, 15)] == length)
    take = np.minimum(length, len(spans) - head - 4)
    data, good = _payload(mat, spans[head + 4 :], take, 64)
    ok &= good
    flags = (
        FD + ext * EXT + rx * RX + remote * REMOTE
        + (mat[:, sb] == 49) * BRS + (mat[:, se] == 49) * ESI
    )  # fmt: skip
    return _frames(ok, t, chan, ident, flags, np.where(remote, code, length), take, data)


def _head(
    mat: np.ndarray, chan: tuple[int, int], ident: tuple[int, int], direction: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Channel (digits), id (python-can's ``_extract_can_id``) and ``Rx``/``Tx`` (is_rx:
    ``Rx``) of each row, and which rows have them; None if the columns cannot be those."""
    s, e = direction
    got = _ident(mat, ident)
    if e - s != 2 or got is None:
        return None
    number, ok = _number(mat, chan)
    can_id, ext, good = got
    c0 = mat[:, s]
    ok &= good & ((c0 == 82) | (c0 == 84)) & (mat[:, s + 1] == 120)
    return number, can_id, ext, c0 == 82, ok


def _stamp(mat: np.ndarray, span: tuple[int, int]) -> tuple[np.ndarray, np.ndarray] | None:
    """The times of a column of ``digits.digits`` (python-can's ``float(text)``: the
    correctly rounded M / 10**k, which this division is while M < 2**53), which rows have
    one; None if the first row has none or too many digits."""
    s, e = span
    dot = mat[0, s:e].tobytes().find(b".")
    digits = e - s - 1
    if dot < 1 or dot == digits or digits > 15:  # M < 10**15 < 2**53
        return None
    stamp = mat[:, s:e]
    dig = _DIG[np.delete(stamp, dot, axis=1)]
    ok = (dig != 255).all(axis=1) & (stamp[:, dot] == 46)
    mant = dig.astype(np.int64) @ (10 ** np.arange(digits - 1, -1, -1, dtype=np.int64))
    return mant.astype(np.float64) / float(10 ** (digits - dot)), ok


def _number(
    mat: np.ndarray, span: tuple[int, int], table: np.ndarray = _DIG, base: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """A column of digits (of ``table``'s base) as int64 (up to 9 digits), which rows."""
    s, e = span
    dig = _HEX[mat[:, s:e]] if table is _HEX else _DIG[mat[:, s:e]]
    ok = (dig != 255).all(axis=1) & (e - s <= 9)
    weights = base ** np.arange(e - s - 1, -1, -1, dtype=np.int64)
    return dig.astype(np.int64) @ weights, ok


def _ident(
    mat: np.ndarray, span: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """python-can's ``_extract_can_id``: hex digits, ``x``/``X`` last for extended (up
    to 8 digits here); None if the column is too wide."""
    s, e = span
    w = e - s
    if not 1 <= w <= 9:
        return None
    hv = _HEX[mat[:, s:e]]
    last = mat[:, e - 1]
    ext = (last == 120) | (last == 88)
    valid = hv != 255
    ok = np.where(ext, (w >= 2) & valid[:, :-1].all(axis=1), valid.all(axis=1) & (w <= 8))
    ident = np.zeros(mat.shape[0], np.uint64)
    for j in range(w):
        shifted = (ident << np.uint64(4)) | hv[:, j].astype(np.uint64)
        ident = np.where(ext, ident, shifted) if j == w - 1 else shifted
    return ident, ext, ok


def _payload(
    mat: np.ndarray, spans: list[tuple[int, int]], take: np.ndarray, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """python-can's ``_process_data_string``: the first ``take`` tokens, ``int(token,
    16)`` each (one or two hex digits here); which rows have them."""
    usable = 0
    while usable < min(width, len(spans)) and spans[usable][1] - spans[usable][0] <= 2:
        usable += 1
    ok = take <= usable
    data = np.zeros((mat.shape[0], width), np.uint8)
    for j in range(min(usable, int(take.max(initial=0)))):
        s, e = spans[j]
        use = take > j
        v = _HEX[mat[:, s:e]].astype(np.int16)
        ok &= ~use | (v != 255).all(axis=1)
        byte = v[:, 0] if e - s == 1 else v[:, 0] * 16 + v[:, 1]
        data[:, j] = np.where(use, byte, 0).astype(np.uint8)
    return data, ok


def _frames(
    ok: np.ndarray,
    t: np.ndarray,
    chan: np.ndarray,
    ident: np.ndarray,
    flags: np.ndarray,
    dlc: np.ndarray,
    length: np.ndarray,
    data: np.ndarray,
) -> tuple[Frames, np.ndarray]:
    """The rows ``ok`` as frames (channel as python-can numbers it: the file's - 1)."""
    if not ok.all():
        t, chan, ident, flags = t[ok], chan[ok], ident[ok], flags[ok]
        dlc, length, data = dlc[ok], length[ok], data[ok]
    channel, channels = _channels_of(chan, 1)
    frames = Frames(
        t, ident.astype(np.uint32), np.asarray(flags, np.uint8), dlc.astype(np.int16),
        length.astype(np.int16), data, channel, channels,
    )  # fmt: skip
    return frames, ok


def _with_start(
    f: Frames, line: np.ndarray, start0: float, changed: list[int], starts: list[float]
) -> Frames:
    """Times of the fast lines plus the start time in force on their line (python-can's
    ``float(stamp) + start_time``)."""
    if not changed:
        f.t = f.t + start0
    else:
        values = np.array([start0, *starts])
        f.t = f.t + values[np.searchsorted(np.array(changed), line, side="right")]
    return f


def _in_line_order(parts: list[Frames], at: list[np.ndarray]) -> Frames:
    if len(parts) == 1:
        return parts[0]
    return concat(parts).take(np.argsort(np.concatenate(at), kind="stable"))


# -- the file, by whichever reader --------------------------------------------------------

#: formats with a bulk reader
BULK_FORMATS = frozenset({"blf", "log", "asc"})


class BulkSource(LogSource):
    """One log as chunks of :class:`Frames` in file order, time never going back: the same
    frames, times and report as iterating the :class:`LogSource` (``t`` is ``Frames.t``)."""

    reader = "python-can"
    _skip_first: str | None = None

    def raw_chunks(self) -> Generator[Frames, None, None]:
        """The reader's frames as read (python-can's, or a bulk reader's equal to them);
        sets :attr:`reader` and the audit of a BLF."""
        fmt = self.format
        self._audit: Any = None
        self._skips = 0
        self._fixes: dict[int, BusError] = {}  # candump bus error frames, by frame number
        self._no_time: dict[int, str] = {}  # frames stamped nan or inf: where, by number
        if fmt not in BULK_FORMATS:
            yield from self._python_can(0, None)
            return
        if fmt == "blf" and not _blf.supported():
            yield from self._python_can(0, "python-can's BLF reader lacks what the bulk one needs")
            return
        delivered = 0
        try:
            if fmt == "blf":
                it: Iterator[Frames] = _coalesced(self._blf())
            else:
                reader, lines, _ = _open(self.path, fmt)
                self._text = lines
                self._told = _byte_counter(reader)
                it = (
                    _candump(lines, self._fixes)  # type: ignore[arg-type]
                    if fmt == "log"
                    else _asc(lines)
                )
            self.reader = "bulk"
            # python-can's line code (ASC's other lines) may warn of a line it skips
            with _capture_skips() as skipped:
                try:
                    for chunk in it:
                        delivered += len(chunk)
                        yield chunk
                finally:
                    self._skips = skipped.count
                    self._skip_first = skipped.first
        except InputError:
            raise
        except Exception as exc:  # a line or object it does not take: python-can from here
            with contextlib.suppress(Exception):
                self._text.close()  # type: ignore[union-attr]
            why = (
                "a line the bulk reader does not take"
                if isinstance(exc, _Unparsed)
                else (_one_line(exc))
            )
            yield from self._python_can(delivered, why)

    def _blf(self) -> Iterator[Frames]:
        import gzip

        gz = self.path.suffix.lower() == ".gz"
        raw: Any = gzip.open(self.path, "rb") if gz else open(self.path, "rb")  # noqa: SIM115
        reader = BulkBLFReader(raw, str(self.path), None if gz else _blf.file_size(str(self.path)))
        self._audit = reader
        self._told = _byte_counter(reader)
        yield from reader  # type: ignore[misc]

    def _python_can(self, skip: int, why: str | None) -> Iterator[Frames]:
        if why is not None:
            self.reader = (
                f"bulk, then python-can from frame {skip + 1} ({why})"
                if skip
                else f"python-can ({why})"
            )
        else:
            self.reader = "python-can"
        reader, lines, audit = _open(self.path, self.format)
        self._audit = audit
        self._told = _byte_counter(reader)
        candump = self.format == "log"
        buf: list[can.Message] = []
        marks: list[int] = []
        seen = 0
        try:
            with _capture_skips() as skipped:
                try:
                    for msg in reader:
                        seen += 1
                        if seen <= skip:
                            continue
                        buf.append(msg)
                        if not math.isfinite(msg.timestamp):
                            self._no_time[seen] = self._where(lines, seen)
                        if candump:
                            marks.append(ERR_CLASS if _error_class_line(msg, lines) else 0)
                            if msg.is_error_frame and lines is not None:
                                fix = bus_error_fix(lines.last)
                                if fix is not None:
                                    self._fixes[seen] = fix
                        if len(buf) >= CHUNK:
                            yield Frames.from_messages(buf, marks)
                            buf, marks = [], []
                except Exception as exc:
                    if buf:
                        yield Frames.from_messages(buf, marks)
                        buf, marks = [], []
                    raise _ReadError(exc, lines, seen) from exc
                finally:
                    self._skips = skipped.count
                    self._skip_first = skipped.first
            if buf:
                yield Frames.from_messages(buf, marks)
        finally:
            with contextlib.suppress(Exception):
                reader.stop()

    # -- LogSource's policies, on arrays ------------------------------------------------
    def _first_reset(self, chunk: Frames, prev: float, want: str | None) -> int | None:
        """The raw index of the first frame (of the channel) stepping back more than the
        limit from the running maximum, or None."""
        index = np.arange(len(chunk))
        t = chunk.t
        if want is not None:
            keep = np.array(
                [channel_name(c, self.format) == want for c in chunk.channels] or [False], bool
            )[chunk.channel]
            index, t = index[keep], t[keep]
        finite = np.isfinite(t)  # nan and inf are left out before the time is looked at
        if not finite.all():
            index, t = index[finite], t[finite]
        if not t.size:
            return None
        run = np.maximum.accumulate(np.concatenate(([prev], t)))[:-1]
        bad = (run - t) > _BACK_LIMIT
        return int(index[np.argmax(bad)]) if bad.any() else None

    def _fix_bus_errors(self, chunk: Frames, number: np.ndarray) -> None:
        """Give the candump bus error frames of ``chunk`` (frame numbers ``number``) the
        id, data and channel of their lines, as the per-frame source does."""
        fixes = self._fixes
        at = [i for i, k in enumerate(number.tolist()) if k in fixes]
        if not at:
            return
        chunk.channels = list(chunk.channels)
        for i in at:
            ident, data, channel = fixes.pop(int(number[i]))
            if len(data) > chunk.data.shape[1]:
                chunk.data = np.pad(chunk.data, ((0, 0), (0, 64 - chunk.data.shape[1])))
            chunk.can_id[i] = ident
            chunk.data[i] = 0
            chunk.data[i, : len(data)] = np.frombuffer(data, np.uint8)
            chunk.length[i] = chunk.dlc[i] = len(data)
            key = next((k for k, c in enumerate(chunk.channels) if type(c) is type(channel)
                        and c == channel), None)  # fmt: skip
            if key is None:
                key = len(chunk.channels)
                chunk.channels.append(channel)
            chunk.channel[i] = key

    def chunks(self) -> Iterator[Frames]:
        """The frames passed on (channel, range), their times made monotonic; the report."""
        rep = self.report
        fmt = self.format
        want = self.channel
        start = -math.inf if self.start is None else self.start
        stop = math.inf if self.stop is None else self.stop
        prev = -math.inf
        seen = frames = errors = remotes = fds = extended = other = outside = 0
        longest, longest_at, first_t = 0.0, None, None
        channels: Counter[Any] = Counter()
        self._skip_first = None
        raw = self.raw_chunks()
        try:
            for chunk in raw:
                cut_raw = self._first_reset(chunk, prev, want)
                if cut_raw is not None:  # count up to the frame that steps back too far
                    chunk = chunk.take(slice(0, cut_raw + 1))
                n = len(chunk)
                counts = np.bincount(chunk.channel, minlength=len(chunk.channels))
                for c, k in zip(chunk.channels, counts.tolist(), strict=True):
                    if k:
                        channels[c] += k
                number = seen + 1 + np.arange(n)  # the frame numbers, as read
                seen += n
                if want is not None:
                    keep = np.array(
                        [channel_name(c, fmt) == want for c in chunk.channels] or [False], bool
                    )[chunk.channel]
                    other += int(n - np.count_nonzero(keep))
                    chunk = chunk.take(keep)
                    number = number[keep]
                    n = len(chunk)
                finite = np.isfinite(chunk.t)
                if not finite.all():  # '(nan)' in a candump line: no time to put it at
                    bad_t = number[~finite]
                    if rep.first_no_time is None:
                        rep.first_no_time = self._no_time.get(
                            int(bad_t[0]), f"{self.path}: after frame {int(bad_t[0])}"
                        )
                    rep.no_time += int(bad_t.size)
                    chunk, number = chunk.take(finite), number[finite]
                    n = len(chunk)
                if n == 0:
                    continue
                raw_t = chunk.t
                t = np.maximum.accumulate(np.concatenate(([prev], raw_t)))
                before = t[:-1]
                t = t[1:]
                back = before - raw_t
                went_back = back > 0
                bad = back > _BACK_LIMIT
                cut = None
                if bad.any():
                    cut = int(np.argmax(bad))
                    cut_at, cut_t = int(number[cut]), float(raw_t[cut])
                    chunk, number, t, before, went_back = (
                        chunk.take(slice(0, cut)), number[:cut], t[:cut], before[:cut],
                        went_back[:cut],
                    )  # fmt: skip
                if went_back.any():
                    rep.backwards += int(np.count_nonzero(went_back))
                    rep.max_backwards_s = max(
                        rep.max_backwards_s, float(back[: len(t)][went_back].max())
                    )
                    if rep.first_backwards is None:
                        rep.first_backwards = int(number[np.argmax(went_back)])
                inside = (start <= t) & (t < stop)
                outside += int(len(t) - np.count_nonzero(inside))
                if len(t):
                    prev = float(t[-1])
                passed = chunk.take(inside)
                passed.t = t[inside]
                gaps = t - before
                if passed.flags.size:
                    if frames:
                        ok = inside
                    else:
                        ok = inside.copy()
                        ok[np.argmax(inside)] = False  # the first frame passed has no gap
                    g = np.where(ok, gaps, -np.inf)
                    i = int(np.argmax(g))
                    if g[i] > longest:
                        longest, longest_at = float(g[i]), float(t[i])
                    if first_t is None:
                        first_t = float(passed.t[0])
                    fl = passed.flags
                    if fmt == "log" and self._fixes:
                        self._fix_bus_errors(passed, number[inside])
                    if fmt == "log":
                        marked = (fl & (ERR_CLASS | EXT)) == (ERR_CLASS | EXT)
                        if marked.any():
                            passed.flags = fl = np.where(
                                marked,
                                (fl | ERROR) & ~np.uint8(EXT | ERR_CLASS),
                                fl & ~np.uint8(ERR_CLASS),
                            ).astype(np.uint8)
                    extended += int(np.count_nonzero(fl & EXT))
                    frames += len(passed)
                    err = (fl & ERROR) != 0
                    rem = ~err & ((fl & REMOTE) != 0)
                    errors += int(np.count_nonzero(err))
                    remotes += int(np.count_nonzero(rem))
                    fds += int(np.count_nonzero(~err & ~rem & ((fl & FD) != 0)))
                    yield passed
                if cut is not None:
                    self._backwards(cut_t, prev, cut_at)  # raises: a clock reset
        except _ReadError as exc:
            lines, read_before = exc.lines, exc.read_before
            if isinstance(exc.exc, InputError):
                raise exc.exc from None
            if isinstance(exc.exc, (EOFError, zlib.error)):
                rep.truncated = f"the compressed stream ends early ({_one_line(exc.exc)})"
            elif lines is not None and not lines.last.endswith("\n"):
                rep.truncated = f"line {lines.line} is incomplete ({lines.last.strip()!r})"
            else:
                where = (
                    f"{self.path}:{lines.line}"
                    if lines is not None
                    else (f"{self.path}: after frame {read_before}")
                )
                raise InputError(
                    f"{where}: cannot read this {FORMAT_NAMES[fmt]} log: {_one_line(exc.exc)} "
                    f"({read_before} frames read before)"
                ) from None
        except (EOFError, zlib.error) as exc:
            rep.truncated = f"the compressed stream ends early ({_one_line(exc)})"
        finally:
            raw.close()  # first: its own finally hands over the lines python-can skipped
            rep.reader = self.reader
            self._told, self._done = None, self.size
            finish_report(
                rep, (seen, frames, other, outside, errors, remotes, fds, extended),
                (first_t, prev if frames else None, longest, longest_at), channels,
                (self._skips, self._skip_first), self._audit,
            )  # fmt: skip
        if rep.frames == 0:
            raise InputError(self._why_empty())


class _ReadError(Exception):
    """python-can's reader failed: the source turns it into the per-frame path's message."""

    def __init__(self, exc: BaseException, lines: _Lines | None, read_before: int) -> None:
        super().__init__(str(exc))
        self.exc, self.lines, self.read_before = exc, lines, read_before


def _error_class_line(msg: can.Message, lines: _Lines | None) -> bool:
    if lines is None or not msg.is_extended_id:
        return False
    text = lines.last
    hash_at = text.find("#")
    begin = text.rfind(" ", 0, hash_at) + 1
    return candump_error_class(text[begin:hash_at])


_BACK_LIMIT = 1.0
