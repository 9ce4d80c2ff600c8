"""The columnar replay: a log read in chunks of arrays, fed to the pipeline per step.

:func:`gateway.tools.replay.replay` takes this path when it can (:func:`why_not_columnar`
says why not otherwise, and the summary shows it): one log (several are merged frame by
frame), one bus (redundant buses admit and deduplicate each frame on its own) and a
config :mod:`gateway.core.columnar` takes (timer mode, no E2E-protected inputs, no Reset
inhibit conditions). Every replay option is the per-frame path's: gaps crossed
(``max_gap``, the state carried or not), Resets on cue (the stepping core's own
schedule), the gateway's own frames left out before their time is looked at, or kept.

The steps are the stepping core's own (:class:`gateway.core.stepper.Stepper`), at the
same slot deadlines: for each deadline the frames before it are fed at once
(:class:`ColumnarFeed`), written to the output log in bulk (BLF and candump: the bytes
python-can's writers make, built with numpy or one format per frame; ASC through
python-can's writer), then the slot is closed; a pause longer than ``max_gap`` is
crossed between two frames as :meth:`Stepper.run` crosses it. The outputs are byte for
byte those of the per-frame path (tests/test_replay_columnar.py).
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
from can.util import channel2int

from gateway.core.columnar import ColumnarFeed, unsupported
from gateway.core.stepper import Gap
from gateway.files.logs.bulk import ERROR, EXT, FD, REMOTE, RX, BulkSource, Frames


def why_not_columnar(gateway: Any, logs: Any, pipeline: Any = None) -> str | None:
    """Why this replay takes the per-frame path (None: the columnar one can take it);
    ``pipeline``: the one fed (default the gateway's)."""
    pipeline = gateway.pipeline if pipeline is None else pipeline
    if len(logs.sources) != 1:
        return "several logs are merged frame by frame"
    if pipeline.redundancy is not None or logs.sources[0].buses is not None:
        return "redundant buses: each frame is admitted or deduplicated on its own"
    return unsupported(pipeline, gateway.settings.mode)


def bulk_source(logs: Any) -> BulkSource:
    """The one log of ``logs`` as a :class:`BulkSource` (put in its place, so that the
    set's reports are the bulk source's)."""
    old = logs.sources[0]
    src = BulkSource(old.path, channel=old.channel)
    src.start, src.stop = old.start, old.stop
    logs.sources[0] = src
    return src


def run_columnar(
    gateway: Any,
    logs: Any,
    start: Callable[[float], Any],
    on_step: Callable[[Any], None],
    on_gap: Callable[[Gap], None],
    writer: Any,
    *,
    counts: tuple[Counter[int], Counter[int], Any, list[Any]],
    known: set[int],
    own: set[int],
    keep_own: bool,
    max_gap: float,
    carry: bool,
    progress: Callable[[int], None],
) -> int:
    """Replay the one log of ``logs`` as the per-frame loop of
    :func:`gateway.tools.replay.replay` does; returns the frames read. ``start(t0)`` makes
    the stepper; ``counts``: the replay's frames per id, own frames seen, channels per
    input id (``LaneChannels``) and the output channel, updated per chunk."""
    per_id, own_seen, lanes_of, out_channel = counts
    src = bulk_source(logs)
    out = _BulkWriter(writer)
    known_keys = np.array(sorted(known), np.int64)
    own_keys = np.array(sorted(own), np.int64)

    def on_chunk(chunk: Frames) -> np.ndarray | None:
        key = chunk.key.astype(np.int64)
        keys, n = np.unique(key, return_counts=True)
        per_id.update(dict(zip(keys.tolist(), n.tolist(), strict=True)))
        mine = None
        if own_keys.size:
            mine = np.isin(key, own_keys) & ((chunk.flags & (REMOTE | ERROR)) == 0)
            if mine.any():
                keys, n = np.unique(key[mine], return_counts=True)
                own_seen.update(dict(zip(keys.tolist(), n.tolist(), strict=True)))
            else:
                mine = None
        if known_keys.size:
            hit = np.flatnonzero(np.isin(key, known_keys))
            if hit.size:
                if out_channel[0] is None:
                    out_channel[0] = chunk.channels[int(chunk.channel[hit[0]])]
                # each (id, channel) in the order first seen: what LaneChannels keeps
                pairs = key[hit] * (len(chunk.channels) + 1) + chunk.channel[hit]
                _, first = np.unique(pairs, return_index=True)
                for i in hit[np.sort(first)].tolist():
                    lanes_of.see(int(key[i]), chunk.channels[int(chunk.channel[i])])
        return None if keep_own else mine

    tick = getattr(logs, "tick", None)  # a fleet's count of frames read (replay_fleet)
    read = [0]

    def told(size: int) -> None:
        progress(src.bytes_read())
        read[0] += size
        if tick is not None:
            tick(read[0])

    feed = ColumnarFeed(gateway.pipeline)
    n = drive(feed, src, start, on_step, on_chunk, out.write, told, max_gap=max_gap,
              carry=carry, on_gap=on_gap)  # fmt: skip
    gateway.columnar_paths = feed.paths
    return n


def drive(
    feed: ColumnarFeed,
    src: BulkSource,
    start: Callable[[float], Any],
    on_step: Callable[[Any], None],
    on_chunk: Callable[[Frames], np.ndarray | None] | None = None,
    on_frames: Callable[[Frames, int, int], None] | None = None,
    progress: Callable[[int], None] | None = None,
    *,
    max_gap: float = math.inf,
    carry: bool = False,
    on_gap: Callable[[Gap], None] | None = None,
) -> int:
    """The columnar loop (the replay's and the sweep capture's), the stepping core's
    ``run`` on chunks: each chunk of ``src`` fed up to each slot deadline of the stepper
    ``start(t0)`` makes, its frames handed to ``on_frames(chunk, lo, hi)`` before the slot
    is closed (``on_step`` for its step). ``on_chunk`` sees every chunk as read and may
    return a mask of frames to leave out, as if they were not in the log (no time, no
    output). A pause between two frames longer than ``max_gap`` is crossed
    (:meth:`Stepper.cross`) and handed to ``on_gap``. Returns the frames read."""
    stepper: Any = None
    n = 0
    last = math.nan  # the newest frame's time (not left out)
    for chunk in src.chunks():
        n += len(chunk)
        drop = on_chunk(chunk) if on_chunk is not None else None
        if drop is not None:
            chunk = chunk.take(~drop)
        size = len(chunk)
        if size:
            t = chunk.t
            if stepper is None:
                stepper = start(float(t[0]))
                last = float(t[0])
            feed.load(t, chunk.key, chunk.flags, chunk.can_id, chunk.length, chunk.data)
            pause = np.empty(size)  # from the frame before (the last chunk's for the first)
            pause[0] = t[0] - last
            pause[1:] = np.diff(t)
            gaps = np.flatnonzero(pause > max_gap).tolist()
            lo = 0
            for end in [*gaps, size]:
                if end > lo:  # the frames up to the gap (or the chunk's end), slot by slot
                    newest = float(t[end - 1])
                    while stepper.deadline <= newest:
                        deadline = stepper.deadline
                        hi = int(np.searchsorted(t, deadline, side="left"))
                        feed.apply(hi)
                        if on_frames is not None:
                            on_frames(chunk, lo, hi)
                        lo = hi
                        for step in stepper.advance_to(deadline):
                            on_step(step)
                    feed.apply(end)
                    if on_frames is not None:
                        on_frames(chunk, lo, end)
                    lo = end
                    last = newest
                if end < size:  # a gap before the frame at ``end``
                    steps, gap = stepper.cross(last, float(t[end]), carry=carry)
                    for step in steps:
                        on_step(step)
                    if on_gap is not None:
                        on_gap(gap)
        if progress is not None:
            progress(size)
    return n


class _BulkWriter:
    """Input frames into the replay's :class:`LogWriter`, as its per-frame writes would."""

    def __init__(self, writer: Any) -> None:
        from gateway.files.logs import write as _write

        self.w = writer
        self.fmt = writer.fmt
        self.fast_blf = self.fmt == "blf" and _write._FAST_BLF
        self._cached: Frames | None = None
        self._records = memoryview(b"")

    def write(self, chunk: Frames, lo: int, hi: int) -> None:
        if hi <= lo:
            return
        if self.fmt == "blf" and self.fast_blf:
            self._blf(chunk, lo, hi)
        elif self.fmt == "log":
            self._candump(chunk, lo, hi)
        else:
            self._per_frame(chunk, lo, hi)

    def _per_frame(self, chunk: Frames, lo: int, hi: int) -> None:
        write = self.w.write
        t = chunk.t
        for i in range(lo, hi):
            write(chunk.message(i), float(t[i]))

    def _blf(self, chunk: Frames, lo: int, hi: int) -> None:
        """python-can's CAN_MESSAGE objects (the bytes of the writer's one-struct path)."""
        fl = chunk.flags[lo:hi]
        dlc = chunk.dlc[lo:hi]
        simple = ((fl & (ERROR | FD)) == 0) & (dlc <= 8)
        if not simple.all():  # FD and error frames: python-can's own path, in order
            bounds = [0, *(np.flatnonzero(simple[1:] != simple[:-1]) + 1).tolist(), hi - lo]
            for a, b in itertools.pairwise(bounds):
                if simple[a]:
                    self._blf_run(chunk, lo + a, lo + b)
                else:
                    self._per_frame(chunk, lo + a, lo + b)
            return
        self._blf_run(chunk, lo, hi)

    def _blf_run(self, chunk: Frames, lo: int, hi: int) -> None:
        bw = self.w._writer
        if bw.start_timestamp is None:
            bw.start_timestamp = int(float(chunk.t[lo]) * 1000) / 1000
        if self._cached is not chunk:  # the objects of the whole chunk, built once
            self._cached = chunk
            self._records = memoryview(self._objects(chunk, bw))
        bw._buffer.append(self._records[48 * lo : 48 * hi])
        bw._buffer_size += 48 * (hi - lo)
        bw.object_count += hi - lo
        bw.stop_timestamp = float(chunk.t[hi - 1])
        while bw._buffer_size >= bw.max_container_size:
            bw._flush()
        self.w.frames += hi - lo

    def _objects(self, chunk: Frames, bw: Any) -> bytes:
        """Every frame of ``chunk`` as the writer's 48-byte CAN_MESSAGE object (only those of
        classic data and remote frames are used)."""
        lo, hi = 0, len(chunk)
        fl = chunk.flags[lo:hi]
        dlc = np.minimum(chunk.dlc[lo:hi], 255)
        t = chunk.t[lo:hi]
        ns = ((t - bw.start_timestamp) * 1e9).astype(np.int64)
        ns = np.where(ns > 0, ns, 0)
        chan = np.array([self._blf_channel(bw, c) for c in chunk.channels] or [0], np.uint16)
        rec = np.zeros(hi - lo, _BLF48)
        rec["sig"] = b"LOBJ"
        rec["hsize"] = 32
        rec["hver"] = 1
        rec["size"] = 48
        rec["type"] = 1
        rec["tflags"] = 2
        rec["ns"] = ns
        rec["chan"] = chan[chunk.channel[lo:hi]]
        rec["flags"] = np.where(fl & REMOTE, 0x80, 0) | np.where(fl & RX, 0, 1)
        rec["dlc"] = dlc
        rec["id"] = chunk.can_id[lo:hi] | np.where(fl & EXT, np.uint32(0x80000000), np.uint32(0))
        rec["data"] = chunk.data[lo:hi, :8]
        return rec.tobytes()

    def _blf_channel(self, bw: Any, channel: Any) -> int:
        number = channel2int(channel)
        return int(bw.channel if number is None else number + 1)

    def _candump(self, chunk: Frames, lo: int, hi: int) -> None:
        """python-can's candump lines (``CanutilsLogWriter.on_message_received``)."""
        cw = self.w._writer
        t = chunk.t
        if cw.last_timestamp is None:
            cw.last_timestamp = float(t[lo]) or 0.0
        first = cw.last_timestamp
        names = []
        for c in chunk.channels:
            ch = c if c is not None else cw.channel
            if isinstance(ch, int) or (isinstance(ch, str) and ch.isdigit()):
                ch = f"can{ch}"
            names.append(ch)
        lines = []
        fl_all, ids, ch_all = chunk.flags, chunk.can_id, chunk.channel
        lengths, data = chunk.length, chunk.data
        for i in range(lo, hi):
            ts = float(t[i])
            if ts < first:
                ts = first
            f = int(fl_all[i])
            head = f"({ts:f}) {names[ch_all[i]]}"
            if f & ERROR:
                # the error class as the id, python-can's bus error for none (_CandumpWriter)
                ident, eol = f"{0x20000000 | (int(ids[i]) or 0x80):08X}#", "\n"
            else:
                ident = f"{int(ids[i]):08X}#" if f & EXT else f"{int(ids[i]):03X}#"
                eol = " R\n" if f & RX else " T\n"
            if f & REMOTE:
                lines.append(f"{head} {ident}R{eol}")
                continue
            body = data[i, : lengths[i]].tobytes().hex().upper()
            if f & FD:
                fdf = (1 if f & 16 else 0) | (2 if f & 32 else 0)
                lines.append(f"{head} {ident}#{fdf:X}{body}{eol}")
            else:
                lines.append(f"{head} {ident}{body}{eol}")
        cw.file.write("".join(lines))
        self.w.frames += hi - lo


_BLF48 = np.dtype([
    ("sig", "S4"), ("hsize", "<u2"), ("hver", "<u2"), ("size", "<u4"), ("type", "<u4"),
    ("tflags", "<u4"), ("client", "<u2"), ("ver", "<u2"), ("ns", "<u8"), ("chan", "<u2"),
    ("flags", "u1"), ("dlc", "u1"), ("id", "<u4"), ("data", "u1", (8,)),
])  # fmt: skip
