"""The pipeline fed a chunk of frames at a time, as arrays: the columnar replay's feed.

:meth:`Pipeline.feed` takes one ``can.Message``; a replay of an hour of a 16-variable
log hands it 23 million. :class:`ColumnarFeed` takes the frames of a chunk as arrays
(time, frame key, flags, length, payloads) and leaves the pipeline, before each step,
in exactly the state the same frames fed one by one would leave it in, so that the
step itself (:meth:`Pipeline.step`: inputs, bank step, encode, events) is the same
code on the same state:

* every input message of the chunk is decoded for all its frames at once, with the
  numpy form of the fast path's compiled layout
  (:func:`gateway.canbus._fastpath.array_unpacker`, proven equal to the per-frame
  decode), or with the route's own per-frame decode where that does not apply
  (multiplexing, floats, cantools' decode);
* the samples of every lane (value, validity) are one sorted array; the newest sample
  of each lane before a step is found with ``searchsorted`` for all lanes at once;
* the counters (frames, accepted, rejected kinds, error frames, bus-off) are cumulative
  sums read at the step's boundary; the bus-off state is the newest of its events;
* the Reset sources' levels go through the Reset gate in frame order, at their
  changes only (a level equal to the one before changes nothing in the gate).

What it does not take (:func:`unsupported`): frame-triggered mode (its steps depend
on ``ready()`` after every frame), E2E-protected inputs and Reset inhibit conditions;
a replay of such a config goes through the per-frame path.

No clock, no I/O: the caller (``gateway.tools.replay_columnar``) cuts the chunk at
the step times of the stepping core and calls :meth:`ColumnarFeed.apply` before each.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gateway.canbus import _fastpath
from gateway.core.pipeline import Pipeline
from gateway.core.routes import CAN_ERR_BUSOFF, CAN_ERR_RESTARTED

# flag bits of the arrays (gateway.files.logs.bulk's)
_EXT, _REMOTE, _ERROR = 1, 2, 4

# frame classes, in the order of the counters
_ERRORF, _REMOTEF, _UNKNOWN, _BADLEN, _UNDECODABLE, _ACCEPTED, _BUSOFF, _RESTARTED = range(8)
_COUNTERS = ("error_frames", "remote", "unknown_id", "bad_length", "undecodable", "accepted",
             "bus_off", "restarted")  # fmt: skip

#: a step of at most this many frames writes its samples one by one (:meth:`ColumnarFeed._few`):
#: a few item writes cost less than the fixed numpy calls of the newest-sample search
#: (measured on the sweep's log, 4 frames a step: 71 us a cycle at once, per-frame 52)
FEW = 24


def unsupported(pipeline: Pipeline, mode: str) -> str | None:
    """Why the columnar feed cannot replay this pipeline (None: it can)."""
    if mode != "timer":
        return f"{mode}-triggered mode steps on ready() after every frame"
    for route in pipeline._routes.values():
        if route.e2e is not None:
            return f"E2E-protected input {route.message.name}"
        if route.conditions:
            return "Reset inhibit conditions (reset_policy.allow_when)"
    return None


def _joined(lanes: list[np.ndarray], idx: list[np.ndarray], vals: list[np.ndarray],
            dtype: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """A chunk's samples per route field joined: lanes, frame indices, values."""
    if not lanes:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, dtype)
    return np.concatenate(lanes), np.concatenate(idx), np.concatenate(vals).astype(dtype)


@dataclass
class _Route:
    key: int
    route: Any  # gateway.core.routes.Route
    unpack: Any  # array decoder or None


class ColumnarFeed:
    """Feeds a :class:`Pipeline` from chunks of frames as arrays (see the module docstring)."""

    def __init__(self, pipeline: Pipeline) -> None:
        why = unsupported(pipeline, "timer")
        if why is not None:
            raise ValueError(why)
        self.p = pipeline
        self.routes = []
        self.paths: dict[str, str] = {}
        for key, route in pipeline._routes.items():
            unpack = _fastpath.array_unpacker(route.message, route.fields) if route.fast else None
            self.routes.append(_Route(key, route, unpack))
            self.paths[route.message.name] = (
                "arrays"
                if unpack is not None
                else ("per frame, fast" if route.fast else "per frame, cantools")
            )
        self._keys = np.array(sorted(r.key for r in self.routes), np.int64)
        self._by_key = {r.key: r for r in self.routes}
        self._order = [self._by_key[int(k)] for k in self._keys]
        self.n_lanes = 4 * len(pipeline.config.variables)
        self._lo = 0

    # -- a chunk ------------------------------------------------------------------------
    def load(self, t: np.ndarray, key: np.ndarray, flags: np.ndarray, can_id: np.ndarray,
             length: np.ndarray, data: np.ndarray) -> None:  # fmt: skip
        """Decode a chunk (frames in time order); :meth:`apply` then feeds ranges of it."""
        n = t.shape[0]
        self.t = t
        self._lo = 0
        cls = np.full(n, _UNKNOWN, np.int8)
        err = (flags & _ERROR) != 0
        rem = ~err & ((flags & _REMOTE) != 0)
        cls[err] = _ERRORF
        cls[rem] = _REMOTEF
        data_frames = ~err & ~rem
        pos = np.searchsorted(self._keys, key.astype(np.int64))
        pos = np.minimum(pos, max(len(self._keys) - 1, 0))
        known = data_frames & (self._keys[pos] == key) if len(self._keys) else data_frames & False
        # lane samples: (lane, frame index, value) of values and validities
        v_lane, v_idx, v_val = [], [], []
        q_lane, q_idx, q_val = [], [], []
        resets: list[tuple[int, str, np.ndarray, np.ndarray, tuple[int, ...]]] = []
        for r_i, r in enumerate(self._order):
            route = r.route
            sel = np.flatnonzero(known & (pos == r_i))
            if sel.size == 0:
                continue
            ok_len = length[sel] == route.length
            cls[sel[~ok_len]] = _BADLEN
            sel = sel[ok_len]
            if sel.size == 0:
                continue
            fields, present, good = self._decode(r, data[sel])
            cls[sel[~good]] = _UNDECODABLE
            cls[sel[good]] = _ACCEPTED
            for j, k in route.values:
                m = present[k] & good
                v_lane.append(np.full(int(m.sum()), j, np.int64))
                v_idx.append(sel[m])
                v_val.append(fields[k][m])
            for j, k, ok in route.validities:
                m = present[k] & good
                q_lane.append(np.full(int(m.sum()), j, np.int64))
                q_idx.append(sel[m])
                q_val.append(np.isin(fields[k][m], np.array(sorted(ok), np.float64)))
            for signal, k, variables in route.resets:
                m = present[k] & good
                resets.append(
                    (k, f"{route.message.name}.{signal}", sel[m], fields[k][m], variables)
                )
        # error frames: bus-off and restart events, in frame order
        ev = np.zeros(n, np.int8)  # 1: bus-off set, 2: cleared (restart or an accepted frame)
        busoff = np.zeros(n, bool)
        restarted = np.zeros(n, bool)
        if err.any():
            ids = can_id[err]
            busoff[err] = (ids & CAN_ERR_BUSOFF) != 0
            restarted[err] = (ids & CAN_ERR_RESTARTED) != 0
        ev[busoff] = 1
        ev[restarted | (cls == _ACCEPTED)] = 2
        last_ev = np.where(ev != 0, np.arange(n), -1)
        self._last_ev = np.maximum.accumulate(last_ev) if n else last_ev
        self._ev = ev
        counts = np.zeros((n + 1, len(_COUNTERS)), np.int64)
        onehot = np.zeros((n, len(_COUNTERS)), np.int64)
        onehot[np.arange(n), cls] = 1
        onehot[:, _BUSOFF] = busoff
        onehot[:, _RESTARTED] = restarted
        np.cumsum(onehot, axis=0, out=counts[1:])
        self._counts = counts
        self._samples = self._lanes(v_lane, v_idx, v_val, np.float64)
        self._valids = self._lanes(q_lane, q_idx, q_val, np.bool_)
        self._raw = (v_lane, v_idx, v_val, q_lane, q_idx, q_val)
        self._frame_order: Any = None  # made at the first step of few frames (_few)
        # Reset levels: the frames where a source's level changes (and its first frame)
        calls = []
        for _k, source, idx, vals, variables in resets:
            high = vals != 0
            change = np.ones(idx.size, bool)
            change[1:] = high[1:] != high[:-1]
            for i, h in zip(idx[change].tolist(), high[change].tolist(), strict=True):
                calls.append((i, source, h, variables))
        calls.sort(key=lambda c: c[0])  # stable: a frame's sources in the route's order
        self._calls = calls
        self._call_i = 0
        self._first_level: dict[str, bool] = {}

    def _decode(
        self, r: _Route, data: np.ndarray
    ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
        """(values per field, whether each frame carries it, whether each frame decoded)."""
        n = data.shape[0]
        nf = len(r.route.fields)
        if r.unpack is not None:
            vals = r.unpack(data)
            every = np.ones(n, bool)
            return vals, [every] * nf, every
        vals_l = [np.zeros(n) for _ in range(nf)]
        present = [np.zeros(n, bool) for _ in range(nf)]
        good = np.ones(n, bool)
        decode = r.route.decode
        length = r.route.length
        for i in range(n):
            try:
                d = decode(data[i, :length].tobytes())
            except Exception:
                good[i] = False
                continue
            for k, x in enumerate(d):
                if x is not None:
                    vals_l[k][i] = x
                    present[k][i] = True
        return vals_l, present, good

    def _lanes(self, lanes: list[np.ndarray], idx: list[np.ndarray], vals: list[np.ndarray],
               dtype: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """Samples sorted by (lane, frame): their sort keys, frame indices, values, and each
        lane's first position."""
        lane, ix, val = _joined(lanes, idx, vals, dtype)
        n = self.t.shape[0] + 1
        sort_key = lane * n + ix
        order = np.argsort(sort_key, kind="stable")
        sort_key, ix, val = sort_key[order], ix[order], val[order]
        lane_first = np.searchsorted(sort_key, np.arange(self.n_lanes) * n)
        return sort_key, ix, val, lane_first

    # -- up to a step --------------------------------------------------------------------
    def _by_frame(self, lanes: list[np.ndarray], idx: list[np.ndarray], vals: list[np.ndarray],
                  dtype: Any) -> tuple[list[int], list[int], list[float], list[Any]]:  # fmt: skip
        """Samples in frame order (a frame's own in the order :meth:`_lanes` keeps them):
        each frame's first sample, then the lanes, times and values, as Python lists."""
        lane, ix, val = _joined(lanes, idx, vals, dtype)
        order = np.argsort(ix, kind="stable")
        ix = ix[order]
        first = np.searchsorted(ix, np.arange(self.t.shape[0] + 1))
        return first.tolist(), lane[order].tolist(), self.t[ix].tolist(), val[order].tolist()

    def _few(self, lo: int, hi: int) -> None:
        """Values and validities of frames [lo, hi) written one by one, in frame order (the
        last write of a lane is its newest sample, as :meth:`_newest` finds it): for a
        step of few frames, item writes cost less than :meth:`_newest`'s numpy calls."""
        if self._frame_order is None:
            v_lane, v_idx, v_val, q_lane, q_idx, q_val = self._raw
            self._frame_order = (self._by_frame(v_lane, v_idx, v_val, np.float64),
                                 self._by_frame(q_lane, q_idx, q_val, np.bool_))  # fmt: skip
        (first, lane, t, val), (q_first, q_lane, q_t, q_val) = self._frame_order
        p = self.p
        values, t_last, fresh = p._values_buf, p._t_last_buf, p._fresh_buf
        n_fresh = 0
        for k in range(first[lo], first[hi]):
            j = lane[k]
            values[j] = val[k]
            t_last[j] = t[k]
            if not fresh[j]:
                fresh[j] = True
                n_fresh += 1
        p._n_fresh += n_fresh
        validity, t_valid = p._validity_buf, p._t_valid_buf
        for k in range(q_first[lo], q_first[hi]):
            j = q_lane[k]
            validity[j] = q_val[k]
            t_valid[j] = q_t[k]

    def _newest(self, samples: tuple[np.ndarray, ...], lo: int, hi: int) -> Any:
        """(lanes, frame, value) of each lane's newest sample in frames [lo, hi), for the
        lanes that have one; None for none."""
        sort_key, ix, val, first = samples
        if not sort_key.size:
            return None
        lanes = np.arange(self.n_lanes)
        at = np.searchsorted(sort_key, lanes * (self.t.shape[0] + 1) + hi) - 1
        new = (at >= first) & (at >= 0)
        new[new] &= ix[at[new]] >= lo
        if not new.any():
            return None
        src = at[new]
        return lanes[new], ix[src], val[src]

    def _many(self, lo: int, hi: int) -> None:
        """Values and validities of frames [lo, hi): each lane's newest sample, at once."""
        p, t = self.p, self.t
        # values: the newest sample of each lane before hi, those after lo are fresh
        got = self._newest(self._samples, lo, hi)
        if got is not None:
            j, frame, val = got
            p.values.reshape(-1)[j] = val
            p.t_last.reshape(-1)[j] = t[frame]
            fresh = p.fresh.reshape(-1)
            was = fresh[j]
            fresh[j] = True
            p._n_fresh += int(j.size - np.count_nonzero(was))
        got = self._newest(self._valids, lo, hi)
        if got is not None:
            j, frame, val = got
            p.validity.reshape(-1)[j] = val
            p.t_valid.reshape(-1)[j] = t[frame]

    def apply(self, hi: int) -> None:
        """Feed the chunk's frames from the last call's end to ``hi`` (exclusive)."""
        lo = self._lo
        if hi <= lo:
            return
        self._lo = hi
        p = self.p
        t = self.t
        if hi - lo <= FEW:
            self._few(lo, hi)
        else:
            self._many(lo, hi)
        # counters (one list of Python ints: a numpy scalar each costs more, every step)
        c = self._counts
        st = p.stats
        d = (c[hi] - c[lo]).tolist()
        st.frames += hi - lo
        st.error_frames += d[_ERRORF]
        st.remote += d[_REMOTEF]
        st.unknown_id += d[_UNKNOWN]
        st.bad_length += d[_BADLEN]
        st.undecodable += d[_UNDECODABLE]
        st.accepted += d[_ACCEPTED]
        st.bus_off += d[_BUSOFF]
        st.restarted += d[_RESTARTED]
        if d[_BUSOFF]:
            p._bus_off_seen = True
        last = int(self._last_ev[hi - 1])
        if last >= lo:
            p.bus_off = bool(self._ev[last] == 1)
        # Reset levels, in frame order
        calls, i = self._calls, self._call_i
        gate = p.reset_gate
        while i < len(calls) and calls[i][0] < hi:
            frame, source, high, variables = calls[i]
            decided = gate.level(source, 1 if high else 0, variables, float(t[frame]), None)
            if decided:
                p._decide(decided)
            st.resets_refused = gate.refused
            i += 1
        self._call_i = i
