"""ASC lines of frames held as arrays, the bytes python-can's ``ASCWriter`` writes.

The columnar replay writes its output log from arrays (:class:`Frames`); building a
``can.Message`` per frame and formatting it through ``ASCWriter.on_message_received``
was half of a columnar ASC replay's time. :func:`asc_lines` gives the lines the writer
would write for those frames once its header is written (``started`` set), as one
string with where each line starts:

* the part of a line after the time (channel, id, direction, type, DLC, and for CAN
  FD the flags and trailing zeros) is the writer's own: its ``on_message_received``
  is run once per distinct (channel, id, flags, DLC, FD length) with a marker in
  place of the data (:class:`_Probe`), so channel numbering, ``x`` ids, ``r`` remote
  frames, ``ErrorFrame`` and ``CANFD`` lines cannot drift from python-can's;
* the data bytes in hex and the time (``{timestamp: 9.6f}``, relative to ``started``
  when not before it) are built with numpy in a byte matrix, padded with NULs that are
  then dropped. A time is formatted by numpy only where rounding its microseconds in
  float64 provably gives Python's correctly rounded ``%f`` digits (not within the
  product's error of a half, not before ``started``, finite, below 2**50 µs); the
  others are formatted by Python.

tests/test_asc_out.py compares the bytes with python-can's writer on random frames.
"""

from __future__ import annotations

from typing import Any

import can
import numpy as np

from gateway.files.logs.bulk import BRS, ERROR, ESI, EXT, FD, REMOTE, RX, Frames

#: the flag bits a line depends on
_KINDS = EXT | REMOTE | ERROR | FD | BRS | ESI | RX
_HEX = np.frombuffer(b"0123456789ABCDEF", np.uint8)
_DIGITS = np.frombuffer(b"0123456789", np.uint8)
_MARK = "\0"  # the data's place in a probed line
#: the event line these times are formatted for; another python-can's: not taken
_EVENT = "{timestamp: 9.6f} {message}\n"


def takes(writer: Any) -> bool:
    """Whether :func:`asc_lines` formats this writer's lines (its event format is the one
    it is built for)."""
    return isinstance(writer, can.ASCWriter) and writer.FORMAT_EVENT == _EVENT


class _Probe(can.ASCWriter):
    """The writer's ``on_message_received`` with a marker for the data: what it would log
    for a frame, split where the data goes (never opens a file)."""

    FORMAT_MESSAGE = can.ASCWriter.FORMAT_MESSAGE.replace("{data}", _MARK)
    FORMAT_MESSAGE_FD = can.ASCWriter.FORMAT_MESSAGE_FD.replace("{data}", _MARK)

    def __init__(self, channel: int) -> None:  # no file, no header
        self.channel = channel
        self.seen = ""

    def log_event(self, message: str, timestamp: float | None = None) -> None:
        self.seen = message

    def parts(self, msg: can.Message) -> tuple[str, str]:
        """The line's text before and after the data (after the time and its space)."""
        self.on_message_received(msg)
        head, _, tail = self.seen.partition(_MARK)
        return head, tail


def _matrix(texts: list[str]) -> np.ndarray:
    """The texts as rows of bytes, padded with NULs."""
    width = max((len(s) for s in texts), default=0)
    raw = "".join(s.ljust(width, "\0") for s in texts).encode("ascii")
    return np.frombuffer(raw, np.uint8).reshape(len(texts), width)


def _parts(fr: Frames, keys: np.ndarray, channel: int) -> tuple[np.ndarray, np.ndarray]:
    """The heads and tails of the frames ``keys`` (indices into ``fr``: one per distinct
    line shape) as NUL-padded byte matrices."""
    probe = _Probe(channel)
    heads, tails = [], []
    for i in keys.tolist():
        head, tail = probe.parts(fr.message(i))
        heads.append(head)
        tails.append(tail)
    return _matrix(heads), _matrix(tails)


def _times(t: np.ndarray, started: float) -> tuple[np.ndarray, np.ndarray]:
    """The time field of each line (``{timestamp: 9.6f}`` of the time relative to
    ``started``, or absolute when before it) as right-aligned, NUL-padded bytes."""
    n = t.shape[0]
    with np.errstate(invalid="ignore", over="ignore"):
        after = t >= started
        x = np.where(after, t - started, 0.0) * 1e6
        whole = np.floor(x)
        frac = x - whole
        fast = after & (x < 2.0**50) & (np.abs(frac - 0.5) > x * 2.0**-52)
    us = np.where(fast, whole, 0).astype(np.int64) + (frac > 0.5)
    seconds, micro = np.divmod(us, 1_000_000)
    digits = np.ones(n, np.int64)  # of the seconds, at least one
    for k in range(1, 16):
        digits += seconds >= 10**k
    slow = np.flatnonzero(~fast).tolist()
    texts = []
    for i in slow:  # as log_event: relative when not before the start
        ts = float(t[i])
        texts.append(f"{ts - started if ts >= started else ts: 9.6f}")
    width = max([int(digits.max(initial=1)) + 8, *(len(s) for s in texts)])
    mat = np.zeros((n, width), np.uint8)
    for k in range(6):  # the microseconds, last digit first
        mat[:, width - 1 - k] = _DIGITS[micro % 10]
        micro //= 10
    mat[:, width - 7] = ord(".")
    for k in range(int(digits.max(initial=1))):
        col = np.where(digits > k, _DIGITS[seconds % 10], 0)
        mat[:, width - 8 - k] = col
        seconds //= 10
    mat[np.arange(n), width - 8 - digits] = ord(" ")  # the sign's place
    for i, s in zip(slow, texts, strict=True):
        mat[i] = 0
        mat[i, width - len(s) :] = np.frombuffer(s.encode("ascii"), np.uint8)
    return mat, fast


def asc_lines(fr: Frames, started: float, channel: int = 1) -> tuple[str, np.ndarray] | None:
    """The ASC lines of all the frames of ``fr`` (python-can's ``ASCWriter`` with its
    header written at ``started``, default channel ``channel``) and the offsets of the
    lines in it (``len(fr) + 1``). None when a frame does not fit the key of line shapes
    (a DLC above 255, an id above 29 bits, more than 4 095
    channels): write those with the writer."""
    n = len(fr)
    if n == 0:
        return "", np.zeros(1, np.int64)
    flags = fr.flags.astype(np.int64) & _KINDS
    err = (flags & ERROR) != 0
    fd = ((flags & FD) != 0) & ~err
    dlc = fr.dlc.astype(np.int64)
    length = fr.length.astype(np.int64)
    if (
        dlc.min() < 0
        or dlc.max() > 255
        or length.max() > 127
        or len(fr.channels) > 4095
        or int(np.where(err, 0, fr.can_id).max()) > 0x1FFFFFFF
    ):
        return None
    # what the head and tail depend on: error frames only on their channel
    key = (
        np.where(err, 0, fr.can_id.astype(np.int64) & 0x1FFFFFFF)
        | np.where(err, ERROR, flags) << 29
        | np.where(err, 0, dlc) << 36
        | np.where(fd, length, 0) << 44
        | fr.channel.astype(np.int64) << 51
    )
    _, first, shape = np.unique(key, return_index=True, return_inverse=True)
    heads, tails = _parts(fr, first, channel)
    times, _ = _times(fr.t, started)
    shown = np.where(err | ((flags & REMOTE) != 0), 0, length)  # data bytes written
    width = int(shown.max())
    hexes = np.zeros((n, max(3 * width, 0)), np.uint8)
    if width:
        data = fr.data[:, :width]
        hexes[:, 0::3] = _HEX[data >> 4]
        hexes[:, 1::3] = _HEX[data & 15]
        hexes[:, 2::3] = ord(" ")
        col = np.arange(3 * width)
        hexes[col[None, :] >= (3 * shown - 1)[:, None]] = 0  # past the last byte's digits
    rows = np.concatenate(
        [times, np.full((n, 1), ord(" "), np.uint8), heads[shape.reshape(n)], hexes,
         tails[shape.reshape(n)], np.full((n, 1), ord("\n"), np.uint8)],
        axis=1,
    )  # fmt: skip
    keep = rows != 0
    offsets = np.zeros(n + 1, np.int64)
    np.cumsum(keep.sum(axis=1), out=offsets[1:])
    return rows[keep].tobytes().decode("ascii"), offsets
