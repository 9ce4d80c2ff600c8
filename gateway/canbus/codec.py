"""DBC decoding of input frames and encoding of output, status and (simulated) sensor frames.

All bit packing goes through cantools, or through the fast paths of
:mod:`gateway.canbus._fastpath` where those are proven equal to it when they are built
(input frames: :func:`values_decoder`; output frames: :class:`OutputEncoder`).
Values are checked here, before cantools sees them: every value is converted to
the signal's raw integer and clamped to both the bit width and the DBC's
``[min|max]`` (a clamp is counted, never silent), NaN is replaced by the last
good value (and counted). Only then is the message packed, with
``scaling=False``: the raw integers are already inside their bit width, so
nothing can overflow into a neighbouring signal (cantools #786) and cantools'
own per-call ``strict`` checks, which cost more than the rest of a cycle's
encoding, would only repeat ours (the tests run the strict check on the same
data to prove it).

Decoding always passes ``decode_choices=False`` (numbers, never
``NamedSignalValue``) and checks the payload length first.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import Any

import can
import numpy as np
from cantools.database.can import Database, Message, Signal

from gateway.canbus import _fastpath
from gateway.canbus._fastpath import PackPlan, VectorPacker
from gateway.canbus.dbc import (
    find_signal,
    is_integer_signal,
    mux_chain,
    physical_limits,
    raw_limits,
    strict_objections_of,
)
from gateway.canbus.e2e import E2EProtector
from gateway.canbus.e2e_profile import e2e_profile
from gateway.errors import InputError
from gateway.files.config import (
    WRAPPING_STATUS,
    E2EConfig,
    GatewayConfig,
    StatusConfig,
    VariableConfig,
)
from gateway.voter.roles import COUNTER, QUALITY, ROLES, VALUE

_EPS = 1e-6


@dataclass(frozen=True)
class RawSpec:
    """How one signal turns a physical value into a raw value that is safe to pack."""

    name: str
    scale: float
    offset: float
    raw_lo: float
    raw_hi: float
    is_float: bool

    @classmethod
    def of(cls, sig: Signal) -> RawSpec:
        scale, offset = float(sig.conversion.scale), float(sig.conversion.offset)
        lo, hi = physical_limits(sig)
        if sig.is_float:
            return cls(sig.name, 1.0, 0.0, lo, hi, True)
        wlo, whi = raw_limits(sig)
        a, b = (lo - offset) / scale, (hi - offset) / scale
        a, b = min(a, b), max(a, b)
        rlo = max(wlo, math.ceil(a - _EPS))
        rhi = min(whi, math.floor(b + _EPS))
        return cls(sig.name, scale, offset, float(rlo), float(rhi), False)

    def raw(self, value: float) -> tuple[int | float, bool]:
        """The raw value and whether it had to be clamped (NaN: the clamped 0)."""
        if self.is_float:
            r = value
        else:
            r = round((value - self.offset) / self.scale) if math.isfinite(value) else math.nan
        bad = r != r  # NaN
        if bad:
            r = 0.0
        c = min(max(r, self.raw_lo), self.raw_hi)
        out = c if self.is_float else int(c)
        return out, bad or c != r

    def physical(self, raw: float) -> float:
        return raw * self.scale + self.offset


def constant_fill(message: Message, skip: set[str]) -> dict[str, int | float]:
    """Raw values for the signals quadvote does not fill: the DBC initial value, else 0.

    Either is clamped into the signal's limits (a signal specified [1|7] gets 1).
    """
    out: dict[str, int | float] = {}
    for sig in message.signals:
        if sig.name in skip:
            continue
        spec = RawSpec.of(sig)
        initial = sig.raw_initial if sig.raw_initial is not None else 0
        out[sig.name] = min(max(initial, spec.raw_lo), spec.raw_hi)
        if not spec.is_float:
            out[sig.name] = int(out[sig.name])
    return out


def make_frame(message: Message, data: bytes) -> can.Message:
    """A python-can frame for a DBC message (id type and FD flag from the DBC).

    Frames we build carry their payload as immutable ``bytes``, not python-can's
    default ``bytearray``: it never changes after encoding, and python-can's
    ``virtual`` bus deep-copies every frame once per receiver, which costs nothing
    for ``bytes`` (docs/benchmarks.md). Every interface reads the payload as a
    bytes-like object.
    """
    fd = message.is_fd or len(data) > 8
    return _fastpath.keyword_frame(message.frame_id, message.is_extended_frame, bytes(data), fd)


def decode(message: Message, data: bytes | bytearray) -> dict[str, float]:
    """Decode a payload of exactly the DBC length into numbers (no choices)."""
    return message.decode(bytes(data), decode_choices=False, scaling=True, allow_excess=False)  # type: ignore[return-value]


def values_decoder(message: Message, names: Sequence[str]) -> tuple[_fastpath.Unpack, bool]:
    """The decode of input frames of ``message``: payload (exactly the DBC length) -> the
    values of the signals ``names`` in that order, numbers as :func:`decode` gives them
    (None for a signal a multiplexed frame does not carry), and whether it is the fast
    path. Raises where cantools' decode raises.

    The fast path (shifts and masks on the payload as one integer) covers messages that
    are not multiplexed, with integer signals, Intel or Motorola; it is proven equal to
    cantools' decode on probe payloads when it is built, and anything else, or any
    difference, is cantools' decode itself.
    """
    return _fastpath.values_decoder(message, names)


# --------------------------------------------------------------------------- outputs


class _ScalarColumn:
    """Per-variable physical outputs (every variable's voted, then faded ...), vectorised."""

    def __init__(self, specs: Sequence[RawSpec | None]) -> None:
        self.present = np.array([s is not None for s in specs], dtype=bool)
        ok = [s if s is not None else RawSpec("", 1.0, 0.0, 0.0, 0.0, False) for s in specs]
        self.scale = np.array([s.scale for s in ok])
        self.offset = np.array([s.offset for s in ok])
        self.lo = np.array([s.raw_lo for s in ok])
        self.hi = np.array([s.raw_hi for s in ok])
        self.last = np.clip(np.rint(-self.offset / self.scale), self.lo, self.hi)
        # an absent output divides by inf: its raw is 0 (its only value, lo = hi = 0)
        # for every finite input, so it never takes the slow path of :meth:`raw`
        self.scale[~self.present] = np.inf

    def raw(self, x: np.ndarray) -> tuple[np.ndarray, int]:
        """Raw values of every variable (float array of whole numbers) and how many were
        clamped or NaN (NaN is replaced by the variable's previous raw value). ``x`` is one
        step's (K,) or many steps' (N, K), in step order: a NaN takes the raw value of the
        newest step before it, as step by step."""
        r = np.rint((x - self.offset) / self.scale)
        c = np.minimum(np.maximum(r, self.lo), self.hi)  # NaN stays NaN
        changed = c != r  # clamped, or NaN
        if not changed.any():
            self.last = c if c.ndim == 1 else c[-1]
            return c, 0
        r2, c2 = r.reshape(-1, r.shape[-1]), c.reshape(-1, r.shape[-1])
        nan = np.isnan(r2)
        n_nan = 0
        if nan.any():
            n_nan = int(np.count_nonzero(nan & self.present))
            # the newest step without NaN at or before each one (-1: none, the last raw)
            rows = np.where(nan, -1, np.arange(r2.shape[0])[:, None])
            np.maximum.accumulate(rows, axis=0, out=rows)
            prev = np.where(rows >= 0, c2[np.maximum(rows, 0), np.arange(r2.shape[1])], self.last)
            r2 = np.where(nan, prev, r2)
            c2 = np.minimum(np.maximum(r2, self.lo), self.hi)
        n = n_nan + int(np.count_nonzero((c2 != r2) & self.present))
        self.last = c2[-1]
        return c2.reshape(c.shape), n


def packer(message: Message) -> _fastpath.Pack:
    """A function raw-dict -> payload for ``message`` (``Message.encode`` or the compiled
    shortcut of :func:`gateway.canbus._fastpath.compiled_packer`, proven equal on two probes:
    every signal at the low, then at the high end of its raw range)."""
    probes = []
    for pick in (0, 1):
        probe: dict[str, int | float] = {}
        for sig in message.signals:
            spec = RawSpec.of(sig)
            probe[sig.name] = spec.raw_hi if pick else spec.raw_lo
            if not spec.is_float:
                probe[sig.name] = int(probe[sig.name])
        probes.append(probe)
    return _fastpath.compiled_packer(message, probes)


def _layout() -> tuple[dict[tuple[str, int | None], int], int]:
    """The column of each (role, lane) of the output matrix: one per role of
    :data:`~gateway.voter.roles.ROLES`, four for a per-lane role."""
    cols: dict[tuple[str, int | None], int] = {}
    for role in ROLES:
        for lane in (0, 1, 2, 3) if role.lanes else (None,):
            cols[role.name, lane] = len(cols)
    return cols, len(cols)


_COLUMNS, _NCOLS = _layout()


class OutputEncoder:
    """Encodes the output frame of every variable from one :class:`VoterOutput`.

    Everything looked up by name is looked up here, once. :meth:`encode` builds
    one (columns x variables) integer matrix with numpy, one row per (role, lane)
    of the role table (raw values, clamped and counted), then packs every payload
    at once (:class:`~gateway.canbus._fastpath.VectorPacker`) or, for a layout it does not
    cover, per frame one dict and one pack.
    """

    def __init__(self, config: GatewayConfig, db: Database) -> None:
        self.plans: list[PackPlan] = []
        values: dict[str, list[RawSpec | None]] = {r.name: [] for r in ROLES if r.kind == VALUE}
        qhi: list[int] = []
        used: set[str] = set()
        for var in config.variables:
            msg = db.get_message_by_name(var.output.message)
            sig: dict[tuple[str, int | None], Signal] = {}
            for wanted in var.output.signals:
                found = find_signal(msg, wanted.name)
                if found is not None:
                    sig[wanted.role, wanted.lane] = found
            for name, specs in values.items():
                specs.append(RawSpec.of(sig[name, None]) if (name, None) in sig else None)
            quality = next(s for (role, _), s in sig.items() if role == "quality")
            qhi.append(int(RawSpec.of(quality).raw_hi))
            used |= {role for (role, _lane) in sig}
            counter = sig.get(("counter", None))
            counter_mod = (1 << counter.length) if counter is not None else 1
            kinds = {r.name: r.kind for r in ROLES}
            domain = []
            for (role, _lane), s in sig.items():
                if kinds[role] == VALUE:
                    r = RawSpec.of(s)
                    domain.append((int(r.raw_lo), int(r.raw_hi)))
                elif kinds[role] == QUALITY:
                    domain.append((0, qhi[-1]))
                elif kinds[role] == COUNTER:
                    domain.append((0, counter_mod - 1))
                else:  # booleans
                    domain.append((0, 1))
            names = tuple(s.name for s in sig.values())
            cols = [_COLUMNS[key] for key in sig]
            self.plans.append(
                PackPlan(
                    message=msg,
                    const=constant_fill(msg, set(names)),
                    names=names,
                    pick=itemgetter(*cols),  # >= 6 columns: voted, quality, valid x4
                    pack=packer(msg),
                    counter_mod=counter_mod,
                    cols=tuple(cols),
                    domain=tuple(domain),
                )
            )
        #: the physical values, one block of variables per value role (voted, faded)
        self._value_roles = [(name, _COLUMNS[name, None]) for name in values]
        self._scalars = _ScalarColumn([s for specs in values.values() for s in specs])
        self._qhi = np.array(qhi)
        self._mod = np.array([p.counter_mod for p in self.plans])
        #: the one-bit roles the voter computes, those of a variable and those per lane
        self._flags = [
            (r.name, _COLUMNS[r.name, None])
            for r in ROLES
            if r.source == "voter" and r.kind not in (VALUE, QUALITY) and not r.lanes
        ]
        self._lane_flags = [
            (r.name, _COLUMNS[r.name, 0])
            for r in ROLES
            if r.source == "voter" and r.lanes and r.name in used
        ]
        #: the output matrix, transposed: one row per column of the layout, one column per
        #: variable (every row is written in one contiguous copy)
        self._matrix = np.zeros((_NCOLS, len(self.plans)), dtype=np.int64)
        #: the vectorised packer, None: the per-frame path (see VectorPacker)
        self.vector = VectorPacker.build(self.plans, _NCOLS)
        #: the many-steps packers (encode_many), built when first needed
        self._array_packers: list[_fastpath.ArrayPack | None] | None = None
        self.clamped = 0  # values clamped into their signal (or NaN replaced)
        self.counter = 0

    def _fill(self, m: np.ndarray, out: Any, reset: np.ndarray) -> None:
        """The output matrix ``m`` (columns x variables; steps first for many) of one step's
        ``out`` or of many steps' (every field with the steps first), clamped and counted;
        the rolling counter goes on by one a step."""
        n = m.shape[-1]
        steps = m.shape[0] if m.ndim == 3 else 1
        x = np.concatenate([getattr(out, name) for name, _ in self._value_roles], axis=-1,
                           dtype=float)  # fmt: skip
        c, n1 = self._scalars.raw(x)
        for k, (_name, j) in enumerate(self._value_roles):
            m[..., j, :] = c[..., k * n : (k + 1) * n]
        q = np.asarray(out.quality)
        qc = np.minimum(np.maximum(q, 0), self._qhi)
        self.clamped += n1 + int(np.count_nonzero(qc != q))
        m[..., _COLUMNS["quality", None], :] = qc
        for name, j in self._flags:
            m[..., j, :] = getattr(out, name)
        m[..., _COLUMNS["reset", None], :] = reset
        if m.ndim == 3:
            count = np.arange(self.counter, self.counter + steps)[:, None]
            m[:, _COLUMNS["counter", None], :] = count % self._mod
        else:
            m[_COLUMNS["counter", None]] = self.counter % self._mod
        self.counter += steps
        for name, j in self._lane_flags:
            m[..., j : j + 4, :] = np.swapaxes(getattr(out, name), -1, -2)

    def encode(self, out: Any, reset: np.ndarray) -> list[can.Message]:
        """One frame per variable, in config order."""
        m = self._matrix
        self._fill(m, out, reset)
        if self.vector is not None:
            return self.vector.frames(m)
        frames = []
        for p, row in zip(self.plans, m.T.tolist(), strict=True):
            frames.append(make_frame(p.message, self._pack_row(p, row)))
        return frames

    def _pack_row(self, p: PackPlan, row: Sequence[int]) -> bytes:
        """One payload of ``p``'s message from its column of the output matrix."""
        d = dict(zip(p.names, p.pick(row), strict=True))
        d.update(p.const)
        return p.pack(d)

    def encode_many(self, out: Any, reset: np.ndarray) -> list[np.ndarray]:
        """The payloads of N steps at once (the columnar replay's chunk): ``out`` has every
        :class:`VoterOutput` field with the steps first ((N, V), (N, V, 4)), ``reset`` is
        (N, V); one (N, length) uint8 array per variable, in config order. The same
        bytes, clamp counts and rolling counter as :meth:`encode` step by step: the
        raw values through the same :meth:`_fill`, each message packed by its
        :func:`gateway.canbus._fastpath.array_packer` or, where there is none, row by
        row by its per-frame packer."""
        steps = len(reset)
        m = np.zeros((steps, _NCOLS, len(self.plans)), dtype=np.int64)
        self._fill(m, out, reset)
        if self._array_packers is None:
            self._array_packers = [_fastpath.array_packer(p.message, p.names, p.const)
                                   for p in self.plans]  # fmt: skip
        payloads = []
        for v, (p, fast) in enumerate(zip(self.plans, self._array_packers, strict=True)):
            if fast is not None:
                payloads.append(fast([m[:, j, v] for j in p.cols]))
                continue
            rows = [self._pack_row(p, row) for row in m[:, :, v].tolist()]
            payloads.append(np.frombuffer(b"".join(rows), np.uint8).reshape(steps, -1))
        return payloads


class StatusEncoder:
    """A gateway status frame (default: the heartbeat, ``config.status``; or ``status``, the
    health frame): counters saturate at their signal's maximum, the cycle wraps."""

    def __init__(
        self, config: GatewayConfig, db: Database, status: StatusConfig | None = None
    ) -> None:
        st = status if status is not None else config.status
        assert st is not None
        self.message = db.get_message_by_name(st.message)
        self.fields: list[tuple[str, str, int, int, bool]] = []
        used: set[str] = set()
        for spec in st.signals:
            sig = find_signal(self.message, spec.name)
            if sig is None:
                continue
            r = RawSpec.of(sig)
            self.fields.append(
                (spec.role, sig.name, int(r.raw_lo), int(r.raw_hi), spec.role in WRAPPING_STATUS)
            )
            used.add(sig.name)
        self.const = constant_fill(self.message, used)
        self._pack = packer(self.message)
        self._array: _fastpath.ArrayPack | None = None  # encode_many's, once built
        self._array_built = False

    def encode(self, values: Mapping[str, int]) -> can.Message:
        d = dict(self.const)
        for role, name, lo, hi, wraps in self.fields:
            x = int(values.get(role, 0))
            d[name] = lo + (x - lo) % (hi - lo + 1) if wraps else min(max(x, lo), hi)
        return make_frame(self.message, self._pack(d))

    def encode_many(self, values: Sequence[Mapping[str, int]]) -> np.ndarray:
        """The payloads of many status frames at once, (N, length) uint8: the same bytes as
        :meth:`encode` of each (the values wrapped or saturated with numpy, packed by the
        message's :func:`gateway.canbus._fastpath.array_packer`, else one by one)."""
        if not self._array_built:
            names = [f[1] for f in self.fields]
            self._array = _fastpath.array_packer(self.message, names, self.const)
            self._array_built = True
        fast = self._array
        if not values:
            return np.zeros((0, self.message.length), np.uint8)
        if fast is None or not self.fields:
            rows = [bytes(self.encode(v).data) for v in values]
            return np.frombuffer(b"".join(rows), np.uint8).reshape(len(values), -1)
        raws = []
        for role, _name, lo, hi, wraps in self.fields:
            x = np.array([int(v.get(role, 0)) for v in values], np.int64)
            raws.append(lo + (x - lo) % (hi - lo + 1) if wraps else np.clip(x, lo, hi))
        return fast(raws)


class E2EStatusEncoder:
    """The E2E status frame (docs/e2e.md): one page per protected sensor, the next page
    at each :meth:`encode`, round and round. A page holds the newest frame's verdict and
    the counts per reason since start, saturated at their signal's maximum."""

    def __init__(self, config: GatewayConfig, db: Database) -> None:
        from gateway.canbus.e2e import E2E_PAGE_FIELDS, page_of, page_signal

        cfg = config.e2e_status
        assert cfg is not None
        self.message = db.get_message_by_name(cfg.message)
        mux = self.message.get_signal_by_name(f"{cfg.prefix}_E2EPage")
        #: (page, variable index, lane, [(field, signal name, raw maximum)])
        self.pages: list[tuple[int, int, int, list[tuple[str, str, int]]]] = []
        for v, var in enumerate(config.variables):
            for lane, sensor in enumerate(var.sensors):
                if sensor.e2e is None:
                    continue
                fields = []
                for f in E2E_PAGE_FIELDS:
                    sig = self.message.get_signal_by_name(page_signal(var.name, lane, f))
                    fields.append((f.name, sig.name, int(RawSpec.of(sig).raw_hi)))
                self.pages.append((page_of(v, lane), v, lane, fields))
        self.mux = mux.name
        self.next = 0  # the index of the next page sent

    def encode(self, verdict: Any, counts: Any, heard: Any) -> can.Message:
        """The next page: ``verdict`` (V, 4) reason codes of the newest frames, ``counts``
        (V, 4, reasons) since start, ``heard`` (V, 4) whether a lane ever sent."""
        from gateway.canbus.e2e import NOT_RECEIVED, REASONS

        page, v, lane, fields = self.pages[self.next]
        self.next = (self.next + 1) % len(self.pages)
        d: dict[str, int] = {self.mux: page}
        for name, signal, top in fields:
            if name == "state":
                x = int(verdict[v, lane]) if heard[v, lane] else NOT_RECEIVED
            else:
                x = int(counts[v, lane, REASONS.index(name)])
            d[signal] = min(x, top)
        return make_frame(self.message, self.message.encode(d, scaling=False, strict=False))


# --------------------------------------------------------------------------- inputs


@dataclass
class _InputFrame:
    """One sensor frame of a variable: a message, with the multiplexer values that select
    the lanes' signals in it, and what each lane puts into it."""

    message: Message
    mux: dict[str, int]
    values: list[tuple[int, RawSpec]]  # (lane, value signal)
    validities: list[tuple[int, str, int, int]]  # (lane, signal, raw valid, raw invalid)


def _selects(assignment: Mapping[str, int], chain: list[tuple[str, frozenset[int]]]) -> bool:
    return all(assignment.get(mux) in ids for mux, ids in chain)


def _pages(
    fields: Sequence[tuple[Message, Signal, int, RawSpec | tuple[int, int]]],
) -> list[_InputFrame]:
    """The frames that carry every field: one per message, or for a multiplexed message one
    per set of multiplexer values, fields merged into one frame where their multiplexers
    agree. Every multiplexer a frame leaves open gets the lowest value that selects
    something, and every field a frame's multiplexers select is filled in it (a field is
    never sent as a stray constant)."""
    assignments: dict[str, tuple[Message, list[dict[str, int]]]] = {}
    for msg, sig, _lane, _what in fields:
        chain = mux_chain(msg, sig)
        pages = assignments.setdefault(msg.name, (msg, []))[1]
        for page in pages:
            if all(page.get(mux, min(ids)) in ids for mux, ids in chain):
                for mux, ids in chain:
                    page.setdefault(mux, min(ids))
                break
        else:
            pages.append({mux: min(ids) for mux, ids in chain})
    out: list[_InputFrame] = []
    for msg, pages in assignments.values():
        children: dict[str, set[int]] = {}
        for s in msg.signals:
            if s.multiplexer_signal is not None and s.multiplexer_ids:
                children.setdefault(s.multiplexer_signal, set()).update(s.multiplexer_ids)
        for page in pages:
            changed = True
            while changed:  # open multiplexers (those selected themselves) get a value
                changed = False
                for s in msg.signals:
                    open_mux = s.is_multiplexer and s.name not in page and s.name in children
                    if open_mux and _selects(page, mux_chain(msg, s)):
                        page[s.name] = min(children[s.name])
                        changed = True
            frame = _InputFrame(msg, page, [], [])
            for fmsg, sig, lane, what in fields:
                if fmsg is msg and _selects(page, mux_chain(msg, sig)):
                    if isinstance(what, RawSpec):
                        frame.values.append((lane, what))
                    else:
                        frame.validities.append((lane, sig.name, *what))
            out.append(frame)
    return out


class InputEncoder:
    """Builds the sensor frames of a variable: simulated sensors, tests, the demo.

    A lane's validity is sent as the first of its ``valid_values`` (1) or as a value
    outside them (0); lanes that share a validity signal must be sent with the same
    validity, and a lane without one can only be sent valid. A value or validity in a
    multiplexed message goes into the frames whose multiplexers select it (see
    :func:`_pages`), so one variable may need several frames of one message. A signal
    whose name ends in ``Counter`` rolls by one per frame of its message. Values outside
    the signal's limits, and NaN marked valid, are refused: a simulation must not send
    what a real sensor cannot.

    A sensor whose variable has ``e2e`` is sent as such a sensor sends: profile 1 or 2,
    its alive counter and CRC written by :class:`gateway.canbus.e2e.E2EProtector` (the
    ``autosar-e2e`` library, as the gateway's own protected outputs); ``alive``, its
    counter signal rolling over its full width. :meth:`encode`'s ``e2e_faults`` make a
    lane's frame a faulty transmitter's: ``bad_crc`` (the CRC byte inverted, as a
    frame corrupted inside the node) or ``frozen_counter`` (the counter of the frame
    before, as a stuck or replaying sender; the CRC stays right for it).
    """

    def __init__(self, config: GatewayConfig, db: Database) -> None:
        self.config = config
        self._frames: list[list[_InputFrame]] = []
        self._const: dict[str, dict[str, int | float]] = {}
        self._counters: dict[str, tuple[str, int]] = {}
        self._count: dict[str, int] = {}
        self._protectors: dict[str, E2EProtector] = {}
        for var in config.variables:
            # every signal the variable's lanes fill: (message, signal, lane, value spec or
            # (raw valid, raw invalid))
            fields: list[tuple[Message, Signal, int, RawSpec | tuple[int, int]]] = []
            for lane, sensor in enumerate(var.sensors):
                msg = db.get_message_by_name(sensor.message)
                vsig = msg.get_signal_by_name(sensor.value)
                fields.append((msg, vsig, lane, RawSpec.of(vsig)))
                ref = sensor.validity
                if ref is None:
                    continue
                qmsg = db.get_message_by_name(ref.message)
                qsig = qmsg.get_signal_by_name(ref.signal)
                lo, hi = physical_limits(qsig)
                ok = sensor.valid_values[0]
                bad = next(
                    (x for x in range(int(lo), int(hi) + 1) if x not in sensor.valid_values), ok
                )
                fields.append((qmsg, qsig, lane, (ok, bad)))
            frames = _pages(fields)
            for f in frames:
                self._prepare(f.message, var.name)
            self._frames.append(frames)
            for sensor in var.sensors:
                if sensor.e2e is not None:
                    self._protect(db.get_message_by_name(sensor.message), sensor.e2e, var.name)

    def _protect(self, msg: Message, spec: E2EConfig, variable: str) -> None:
        """The E2E sending side of a protected sensor message, once."""
        if msg.name in self._protectors:
            return
        profile, problems = e2e_profile(spec, msg)
        if profile is None:
            raise InputError(f"{variable}: cannot protect {msg.name}: {problems[0][1]}")
        if profile.profile == 0:  # the alive counter alone: its own signal, its full width
            self._counters[msg.name] = (spec.counter, profile.modulus)
            return
        self._counters.pop(msg.name, None)  # the protector writes the counter
        self._const[msg.name][spec.counter] = 0
        self._protectors[msg.name] = E2EProtector(profile, msg.length)

    def _prepare(self, msg: Message, variable: str) -> None:
        """The constant fill and rolling counter of a message, once."""
        if msg.name in self._const:
            return
        if msg.name in strict_objections_of(msg):
            raise InputError(
                f"{variable}: cannot build frames of {msg.name}: "
                f"{strict_objections_of(msg)[msg.name]}"
            )
        counter = next(
            (s for s in msg.signals if s.name.lower().endswith("counter") and is_integer_signal(s)),
            None,
        )
        skip = {counter.name} if counter is not None else set()
        self._const[msg.name] = constant_fill(msg, skip)
        if counter is not None:
            self._counters[msg.name] = (counter.name, 1 << counter.length)
        self._count[msg.name] = 0

    def index(self, variable: int | str) -> int:
        if isinstance(variable, int):
            return variable
        return [v.name for v in self.config.variables].index(self.config.variable(variable).name)

    def frame_lanes(self, variable: int | str) -> list[tuple[int, ...]]:
        """For each frame :meth:`encode` returns, in order: the lanes (0..3) whose value or
        validity it carries."""
        return [
            tuple(sorted({v[0] for v in f.values} | {q[0] for q in f.validities}))
            for f in self._frames[self.index(variable)]
        ]

    def encode(
        self,
        variable: int | str,
        values: Sequence[float],
        validities: Sequence[bool] = (True, True, True, True),
        e2e_faults: Sequence[str] | None = None,
    ) -> list[can.Message]:
        """The frames carrying lanes 1..4 of ``variable`` (one per message and multiplexer
        page). ``e2e_faults``: per lane, ``""``, ``bad_crc`` or ``frozen_counter`` for the
        frames that carry its value (E2E-protected sensors only)."""
        v = self.index(variable)
        var: VariableConfig = self.config.variables[v]
        for lane, sensor in enumerate(var.sensors):
            if sensor.validity is None and not validities[lane]:
                raise InputError(
                    f"{var.name} lane {lane + 1}: has no validity signal, so it can only be "
                    f"sent as valid (or not at all)"
                )
        out = []
        for f in self._frames[v]:
            msg = f.message
            d = dict(self._const[msg.name])
            d.update(f.mux)
            for lane, spec in f.values:
                x = float(values[lane])
                if math.isnan(x):
                    if validities[lane]:
                        raise InputError(
                            f"{var.name} lane {lane + 1}: NaN cannot be sent as a valid sample"
                        )
                    x = spec.physical(min(max(0, spec.raw_lo), spec.raw_hi))
                raw, clamped = spec.raw(x)
                if clamped:
                    lo, hi = spec.physical(spec.raw_lo), spec.physical(spec.raw_hi)
                    raise InputError(
                        f"{var.name} lane {lane + 1}: {x:g} does not fit signal {spec.name} "
                        f"({min(lo, hi):g}..{max(lo, hi):g})"
                    )
                d[spec.name] = raw
            first: dict[str, int] = {}
            for lane, name, ok, bad in f.validities:
                valid = bool(validities[lane])
                if name in first and bool(validities[first[name]]) != valid:
                    raise InputError(
                        f"{var.name} lanes {first[name] + 1} and {lane + 1} share validity "
                        f"signal {name}: they cannot be sent with different validities"
                    )
                first.setdefault(name, lane)
                d[name] = ok if valid else bad
            fault = ""
            if e2e_faults is not None:
                fault = next((e2e_faults[lane] for lane, _ in f.values if e2e_faults[lane]), "")
                if fault == "bad_crc" and msg.name not in self._protectors:
                    raise InputError(
                        f"{var.name}: bad_crc: {msg.name} carries no CRC (E2E profile 1 or 2)"
                    )
                counted = msg.name in self._protectors or msg.name in self._counters
                if fault == "frozen_counter" and not counted:
                    raise InputError(f"{var.name}: frozen_counter: {msg.name} carries no counter")
            if msg.name in self._counters:
                name, mod = self._counters[msg.name]
                if fault == "frozen_counter":
                    self._count[msg.name] -= 1  # the previous frame's counter again
                d[name] = self._count[msg.name] % mod
                self._count[msg.name] += 1
            payload = msg.encode(d, scaling=False, strict=False)
            tx = self._protectors.get(msg.name)
            if tx is not None:
                buf = bytearray(payload)
                if fault == "frozen_counter":
                    tx.counter = (tx.counter - 1) % tx.profile.modulus
                tx.protect(buf)
                if fault == "bad_crc":
                    buf[tx.profile.offset] ^= 0xFF
                payload = bytes(buf)
            out.append(make_frame(msg, payload))
        return out
