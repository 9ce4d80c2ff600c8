"""The codec's fast paths: everything that leans on cantools' or python-can's internals.

:mod:`gateway.canbus.codec` stays on the libraries' public API; this private module
holds the shortcuts it takes when they are proven equal to that API, so
that an upgrade of either library touches this file only:

* :func:`signal_unpacker`: decodes the signals an input frame feeds with
  precomputed shifts and masks on the payload as one integer, instead of
  ``Message.decode`` (which unpacks, converts and scales every signal of the
  message into a new dict: most of a frame's cost in the pipeline);

* :func:`compiled_packer`: packs a message with cantools' compiled bitstruct
  formats (the private ``Message._codecs``), skipping the per-value conversion
  that ``Message.encode`` repeats after the codec has already checked every value;
* :func:`positional_frames_work`: whether python-can's ``Message`` takes its
  arguments in the positional order :class:`VectorPacker` uses (the cheapest
  construction);
* :class:`VectorPacker`: every output payload of a cycle at once with numpy.

Each is checked against the public path when it is built (probe payloads, both
frame constructions) and falls back to it on any difference; docs/benchmarks.md
has what each one saves.

The functions made here are closures or generated code, which ``pickle`` cannot
send by name; each carries ``qv_reduce``, how to make it again without its probes
(it was proven where it was built), so that a pipeline built in another process (a
SIGHUP reload, :mod:`gateway.daemon.reload`) can be handed over whole.
"""

from __future__ import annotations

import marshal
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import FunctionType
from typing import Any

import can
import numpy as np
from cantools.database.can import Message
from cantools.database.conversion import BaseConversion

#: a function raw-values dict -> payload
Pack = Callable[[Mapping[str, Any]], bytes]
#: a function payload -> the decoded values of some signals, in the order asked for
Unpack = Callable[[bytes | bytearray], Sequence[Any]]


def _cantools_values(message: Message, names: Sequence[str]) -> Unpack:
    """The reference: ``Message.decode`` (numbers, no choices), then the signals asked for
    (None for one the payload does not carry: a multiplexer page that does not select it)."""
    decode = message.decode

    def values(data: bytes | bytearray) -> list[Any]:
        d = decode(bytes(data), decode_choices=False, scaling=True, allow_excess=False)
        return [d.get(n) for n in names]  # type: ignore[union-attr]

    return _rebuilt_by(values, _cantools_values, message, tuple(names))


def _rebuilt_by(fn: Any, maker: Callable[..., Any], *args: Any) -> Any:
    """``fn``, marked as made again by ``maker(*args)`` when pickled (``qv_reduce``)."""
    fn.qv_reduce = (maker, args)
    return fn


def _unpacker_from(code: bytes, consts: dict[str, Any]) -> Unpack:
    """The generated unpacker of :func:`signal_unpacker` from its compiled code (marshal:
    the same interpreter at both ends; compiling the source again cost 0.2 ms a message),
    unproven: it was proven on its probes where it was generated."""
    fn = FunctionType(marshal.loads(code), {"_from": int.from_bytes, **consts}, "unpack")
    return _rebuilt_by(fn, _unpacker_from, code, consts)


def decode_probes(length: int, seed: int = 20240521) -> list[bytes]:
    """Payloads that pin down every bit of a layout: all zeros, all ones, the two
    alternating patterns, every bit set alone and cleared alone, and random ones."""
    import random

    rng = random.Random(seed)
    n = 8 * length
    full = (1 << n) - 1
    ints = [0, full, int("55" * length or "0", 16), int("AA" * length or "0", 16)]
    for b in range(n):
        ints += [1 << b, full ^ (1 << b)]
    ints += [rng.getrandbits(n) for _ in range(64)]
    return [x.to_bytes(length, "big") for x in ints]


@dataclass(frozen=True)
class SignalBits:
    """Where one signal sits and how it scales: ``raw = (word >> shift) & mask`` of the
    payload read as one integer in ``order`` (``le``/``be``), sign-extended with ``half``
    (0: unsigned), then ``raw * scale + offset`` unless ``identity`` (the raw int)."""

    order: str
    shift: int
    length: int
    half: int
    scale: Any
    offset: Any
    identity: bool

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


def signal_layout(message: Message, names: Sequence[str]) -> tuple[SignalBits, ...] | None:
    """The bits of the signals ``names`` of ``message``, compiled once for both fast paths
    (the per-frame :func:`signal_unpacker` and the per-array :func:`array_unpacker`): None
    when the layout is not covered (multiplexed, a container, a float, out of the payload)."""
    if message.is_multiplexed() or message.is_container or not names:
        return None
    width = 8 * message.length
    out = []
    for name in names:
        sig = message.get_signal_by_name(name)
        if sig.is_float or sig.conversion.is_float or sig.multiplexer_ids or sig.length < 1:
            return None
        if sig.byte_order == "little_endian":
            word, shift = "le", sig.start
        else:  # the start bit is the MSB in DBC sawtooth numbering
            msb = 8 * (sig.start // 8) + (7 - sig.start % 8)
            word, shift = "be", width - msb - sig.length
        if shift < 0 or shift + sig.length > width:
            return None
        # the arithmetic cantools does: that of the conversion its factory makes of the
        # scale and offset (a signal with choices scales through one such, too)
        conv = sig.conversion
        conv = BaseConversion.factory(scale=conv.scale, offset=conv.offset, is_float=False)
        scale, offset = conv.scale, conv.offset
        half = 1 << (sig.length - 1) if sig.is_signed else 0
        out.append(
            SignalBits(word, shift, sig.length, half, scale, offset, scale == 1 and offset == 0)
        )
    return tuple(out)


def signal_unpacker(message: Message, names: Sequence[str]) -> Unpack | None:
    """A payload -> values function for the signals ``names`` of ``message``, equal to
    ``Message.decode(..., decode_choices=False, scaling=True)`` on payloads of exactly the
    message's length; None when the layout is not covered or a probe differs.

    Covered: a message that is neither multiplexed nor a container, and whose signals
    asked for are integers (signed or not, any scale and offset), Intel or Motorola.
    Then each is ``((payload >> shift) & mask)`` of the payload read as one integer (in
    the byte order of the signal), sign-extended, then ``raw * scale + offset`` as
    cantools computes it (:func:`signal_layout`). The function is generated once
    (straight-line code, no loop over signals) and proven on :func:`decode_probes`
    against ``Message.decode``: the same values of the same types, or the same refusal,
    for every probe.
    """
    try:
        layout = signal_layout(message, names)
        if layout is None:
            return None
        lines = []
        env: dict[str, Any] = {"_from": int.from_bytes}
        outs = []
        for k, bits in enumerate(layout):
            word, shift, mask = bits.order, bits.shift, bits.mask
            expr = f"({word} >> {shift}) & {mask}" if shift else f"{word} & {mask}"
            if bits.half:
                expr = f"(({expr}) ^ {bits.half}) - {bits.half}"
            lines.append(f"    r{k} = {expr}")
            if bits.identity:  # the identity: the raw int
                outs.append(f"r{k}")
            else:
                env[f"k{k}"], env[f"o{k}"] = bits.scale, bits.offset
                outs.append(f"r{k} * k{k} + o{k}")
        orders = {b.order for b in layout}
        head = [
            f'    {w} = _from(data, "{"little" if w == "le" else "big"}")' for w in sorted(orders)
        ]
        src = (
            "def unpack(data):\n" + "\n".join(head + lines) + f"\n    return ({', '.join(outs)},)\n"
        )
        consts = {k: v for k, v in env.items() if k != "_from"}
        exec(src, env)  # only numbers of our own are in the source
        code = marshal.dumps(env["unpack"].__code__)
        fast: Unpack = _rebuilt_by(env["unpack"], _unpacker_from, code, consts)
        slow = _cantools_values(message, names)
        for probe in decode_probes(message.length):
            try:
                want = slow(probe)
            except Exception:
                return None  # cantools refuses a payload of the right length: keep to it
            got = fast(probe)
            if len(got) != len(want) or any(
                type(a) is not type(b) or a != b for a, b in zip(got, want, strict=True)
            ):
                return None
        return fast
    except Exception:  # cantools internals changed: stay on the public API
        return None


#: a function (N, width) uint8 payloads -> one float64 array of N values per signal
ArrayUnpack = Callable[[np.ndarray], list[np.ndarray]]


def array_unpacker(message: Message, names: Sequence[str]) -> ArrayUnpack | None:
    """The fast path for many frames at once: the signals ``names`` of (N, width) payloads
    (width >= the message's length) as float64 arrays, from the same :func:`signal_layout`
    as :func:`signal_unpacker` and proven equal to it (as floats: the sample table's type)
    on :func:`decode_probes`; None when not covered: a signal wider than 62 bits, or one
    whose bytes span more than 8 (numpy words are 64 bits), or any difference."""
    try:
        fast = signal_unpacker(message, names)
        layout = signal_layout(message, names)
        if fast is None or layout is None:
            return None
        length = message.length
        plans = []
        for bits in layout:
            if bits.length > 62:
                return None
            first, last = bits.shift // 8, (bits.shift + bits.length - 1) // 8
            if last - first > 7:
                return None
            # word byte i is payload byte i (little-endian) or length - 1 - i (big-endian)
            cols = [i if bits.order == "le" else length - 1 - i for i in range(first, last + 1)]
            plans.append((bits, cols, bits.shift - 8 * first))

        def unpack(data: np.ndarray) -> list[np.ndarray]:
            out = []
            for bits, cols, sh in plans:
                w = data[:, cols[0]].astype(np.int64)
                for k, c in enumerate(cols[1:], 1):
                    w |= data[:, c].astype(np.int64) << (8 * k)
                raw = (w >> sh) & bits.mask if sh else w & bits.mask
                if bits.half:
                    raw = (raw ^ bits.half) - bits.half
                if bits.identity:
                    out.append(raw.astype(np.float64))
                    continue
                v = (
                    raw.astype(np.float64) * bits.scale
                    if isinstance(bits.scale, float)
                    else (raw * bits.scale)
                )
                v = v + bits.offset
                out.append(np.asarray(v, dtype=np.float64))
            return out

        probes = decode_probes(length)
        arr = np.frombuffer(b"".join(probes), np.uint8).reshape(len(probes), length)
        got = unpack(np.pad(arr, ((0, 0), (0, 8))))
        for i, probe in enumerate(probes):
            want = fast(probe)
            for k, x in enumerate(want):
                if float(x) != got[k][i]:
                    return None
        return unpack
    except Exception:  # cantools internals changed, or numpy refuses: the per-frame decode
        return None


#: a function (one (N,) array of raw integers per signal asked for) -> (N, length) uint8
#: payloads
ArrayPack = Callable[[Sequence[np.ndarray]], np.ndarray]


def array_packer(
    message: Message, names: Sequence[str], const: Mapping[str, int | float]
) -> ArrayPack | None:
    """The encode fast path for many frames of one message at once (the replay's outputs of
    a chunk of steps): the raw values of the signals ``names`` (an array of N for each), the
    other signals at their raw ``const``, packed into N payloads with numpy, from the same
    :func:`signal_layout` as :func:`array_unpacker`: ``raw & mask`` (two's complement for a
    negative raw) shifted into the payload read as one little- or big-endian integer.

    Proven when it is built against ``Message.encode(scaling=False, strict=False)``, the
    reference of the per-frame packers (:func:`compiled_packer`), on probe rows: every
    signal at both ends of its bit width, alternating, one at a time, and random values.
    None when not covered: longer than 8 bytes, a layout :func:`signal_layout` does not
    take (multiplexed, a float), a signal in neither ``names`` nor ``const`` or in both,
    or any difference. Scaling and clamping are the encoder's (raws arrive in range).
    """
    try:
        every = [s.name for s in message.signals]
        length = message.length
        if (
            length > 8
            or len(set(names)) != len(names)
            or set(names) & set(const)
            or set(names) | set(const) != set(every)
            or not names
        ):
            return None
        layout = signal_layout(message, every)
        if layout is None or any(b.length > 62 for b in layout):  # raws are int64
            return None
        bits = dict(zip(every, layout, strict=True))
        base = {"le": 0, "be": 0}
        for name, raw in const.items():
            b = bits[name]
            base[b.order] |= (int(raw) & b.mask) << b.shift
        plan = [(bits[n].order == "be", np.uint64(bits[n].shift), np.uint64(bits[n].mask))
                for n in names]  # fmt: skip
        any_be = bool(base["be"]) or any(be for be, _, _ in plan)
        c_le, c_be = np.uint64(base["le"]), np.uint64(base["be"])

        def pack(raws: Sequence[np.ndarray]) -> np.ndarray:
            n = len(raws[0])
            le = np.full(n, c_le, np.uint64)
            be = np.full(n, c_be, np.uint64) if any_be else le
            for (is_be, shift, mask), r in zip(plan, raws, strict=True):
                w = np.asarray(r, np.int64).view(np.uint64) & mask
                if shift:
                    w <<= shift
                if is_be:
                    be |= w
                else:
                    le |= w
            out = le.astype("<u8").view(np.uint8).reshape(n, 8)[:, :length]
            if any_be:
                out = out | be.astype(">u8").view(np.uint8).reshape(n, 8)[:, 8 - length :]
            return np.ascontiguousarray(out)

        rng = np.random.default_rng(20240521)
        lo = np.array([-bits[n].half for n in names], np.int64)
        hi = np.array([bits[n].mask - bits[n].half for n in names], np.int64)
        k = len(names)
        at = np.arange(k)
        rows = [lo, hi, np.where(at % 2 == 1, hi, lo), np.where(at % 2 == 0, hi, lo)]
        for j in range(k):
            rows += [np.where(at == j, hi, lo), np.where(at == j, lo, hi)]
        rows += list(rng.integers(lo, hi, size=(32, k), endpoint=True))
        table = np.array(rows, np.int64)
        got = pack([table[:, j] for j in range(k)])
        for i, row in enumerate(table.tolist()):
            d: dict[str, int | float] = dict(zip(names, row, strict=True))
            d.update(const)
            try:
                want = message.encode(d, scaling=False, strict=False)
            except Exception:
                return None  # cantools refuses a raw of the bit width: keep to it
            if got[i].tobytes() != want:
                return None
        return pack
    except Exception:  # cantools internals changed, or numpy refuses: the per-frame packer
        return None


def values_decoder(message: Message, names: Sequence[str]) -> tuple[Unpack, bool]:
    """The decoder of ``names`` in ``message`` frames: (function, whether it is the fast one).

    The function takes a payload of exactly the message's length and returns the values
    in the order of ``names`` (None for a signal a multiplexed frame does not carry); it
    raises where ``Message.decode`` raises.
    """
    fast = signal_unpacker(message, names)
    if fast is not None:
        return fast, True
    return _cantools_values(message, names), False


def keyword_frame(frame_id: int, extended: bool, data: bytes, fd: bool) -> can.Message:
    """A python-can frame built through the public keyword API (the reference construction)."""
    frame = can.Message(
        arbitration_id=frame_id,
        is_extended_id=extended,
        dlc=len(data),
        is_fd=fd,
        bitrate_switch=fd,
        check=False,
    )
    frame.data = data  # type: ignore[assignment]  # bytes on purpose: see codec.make_frame
    return frame


def compiled_packer(message: Message, probes: Sequence[Mapping[str, Any]]) -> Pack:
    """A raw-dict -> payload function for ``message``: cantools' compiled codec when it packs
    every probe exactly as ``Message.encode(scaling=False)`` does, else ``Message.encode``.

    ``Message.encode`` spends most of its time converting values the codec has
    already converted and checked; this packs with the same compiled formats
    (what ``cantools.database.utils.encode_data`` does after its conversion loop).
    """

    slow = _encoder(message)
    try:
        if message._codecs["multiplexers"]:  # type: ignore[index]
            return slow
        fast = _compiled(message)
        for probe in probes:
            if fast(probe) != slow(probe):
                return slow
        return fast
    except Exception:  # cantools internals changed: stay on the public API
        return slow


def _encoder(message: Message) -> Pack:
    """``Message.encode`` of raw values (the public path of :func:`compiled_packer`)."""

    def slow(d: Mapping[str, Any]) -> bytes:
        return message.encode(dict(d), scaling=False, strict=False)

    return _rebuilt_by(slow, _encoder, message)


def _compiled(message: Message) -> Pack:
    """The packer on cantools' compiled formats (:func:`compiled_packer` proves it)."""
    formats = message._codecs["formats"]  # type: ignore[index]
    big, little, length = formats.big_endian, formats.little_endian, message.length

    def fast(d: Mapping[str, Any]) -> bytes:
        u = int.from_bytes(big.pack(d), "big") | int.from_bytes(little.pack(d), "little")
        return u.to_bytes(length, "big")

    return _rebuilt_by(fast, _compiled, message)


def positional_frames_work() -> bool:
    """Whether python-can's ``Message(timestamp, arbitration_id, is_extended_id,
    is_remote_frame, is_error_frame, channel, dlc, data, is_fd, is_rx, bitrate_switch)``
    positional order holds (the cheapest call; :class:`VectorPacker` passes ``fd`` as both
    ``is_fd`` and ``bitrate_switch``), checked once against :func:`keyword_frame`, the
    keyword construction it falls back to."""
    slots = (
        "timestamp",
        "arbitration_id",
        "is_extended_id",
        "is_remote_frame",
        "is_error_frame",
        "channel",
        "dlc",
        "data",
        "is_fd",
        "is_rx",
        "bitrate_switch",
        "error_state_indicator",
    )
    try:
        for fid, ext, fd in ((0x123, True, True), (0x45, False, False)):
            data = b"\x01\x02\x03"
            a = can.Message(0.0, fid, ext, False, False, None, 3, None, fd, True, fd)
            a.data = data  # type: ignore[assignment]  # as VectorPacker.frames builds it
            b = keyword_frame(fid, ext, data, fd)
            if not all(getattr(a, k) == getattr(b, k) for k in slots):
                return False
    except Exception:
        return False
    return True


POSITIONAL_FRAMES = positional_frames_work()


@dataclass
class PackPlan:
    """How the encoder fills one output message from its output matrix."""

    message: Message
    const: dict[str, int | float]  # raw values of the signals quadvote does not fill
    names: tuple[str, ...]  # the signals filled from the output matrix ...
    pick: Any  # ... an itemgetter of their columns
    pack: Pack  # the per-frame packer of the message
    counter_mod: int
    cols: tuple[int, ...]  # the matrix column of each of ``names``
    domain: tuple[tuple[int, int], ...]  # the raw values each of ``names`` can get


def frame_args(message: Message) -> tuple[int, bool, int, bool]:
    """(id, extended, length, fd) of the frames built for ``message``."""
    fd = message.is_fd or message.length > 8
    return message.frame_id, message.is_extended_frame, message.length, fd


class VectorPacker:
    """Packs every output message at once with numpy, for the common layout only.

    Qualifies when every output message is at most 8 bytes, not multiplexed, and all
    its signals are little-endian integers that do not overlap: then a message's
    payload is the little-endian 64-bit integer ``OR_s ((raw_s mod 2**len_s) << start_s)``,
    the constant-filled signals folded into one constant. :meth:`build` proves it
    against the per-frame packer (``PackPlan.pack``) on probe rows: every signal at
    the low and the high end of the values it can get (and mixes, and random rows); any
    difference, and any message that does not qualify, keeps the per-frame path.
    """

    def __init__(self, plans: Sequence[PackPlan]) -> None:
        n = len(plans)
        width = max(len(p.names) for p in plans)
        flat = np.zeros((n, width), dtype=np.intp)
        mask = np.zeros((n, width), dtype=np.uint64)
        shift = np.zeros((n, width), dtype=np.uint64)
        const = np.zeros(n, dtype=np.uint64)
        for v, p in enumerate(plans):
            msg = p.message
            if msg.length > 8 or msg.is_multiplexed():
                raise ValueError(f"{msg.name}: longer than 8 bytes or multiplexed")
            for sig in msg.signals:
                if sig.byte_order != "little_endian" or sig.is_float or sig.is_multiplexer:
                    raise ValueError(f"{msg.name}: {sig.name} is not a little-endian integer")
                if sig.multiplexer_ids or sig.start + sig.length > 8 * msg.length:
                    raise ValueError(f"{msg.name}: {sig.name} is multiplexed or outside")
            used = 0
            bits = {}
            for sig in msg.signals:
                m = (1 << sig.length) - 1
                bits[sig.name] = (sig.start, m)
                if used & (m << sig.start):
                    raise ValueError(f"{msg.name}: {sig.name} overlaps another signal")
                used |= m << sig.start
            if len(set(p.names)) != len(p.names):
                raise ValueError(f"{msg.name}: one signal filled twice")
            c = 0
            for name, raw in p.const.items():
                start, m = bits[name]
                c |= (int(raw) & m) << start
            const[v] = c
            for k, (name, col) in enumerate(zip(p.names, p.cols, strict=True)):
                start, m = bits[name]
                flat[v, k] = col * n + v  # the matrix is (columns x variables)
                mask[v, k] = m
                shift[v, k] = start
            flat[v, len(p.names) :] = v  # padding: any column, mask 0
        self._flat, self._mask, self._shift, self._const = flat, mask, shift, const
        self._frames = [frame_args(p.message) for p in plans]
        self._gather = np.zeros((n, width), dtype=np.int64)

    @classmethod
    def build(cls, plans: Sequence[PackPlan], ncols: int) -> VectorPacker | None:
        """The packer, or None when a message does not qualify or a probe differs.

        ``ncols`` is the number of rows of the output matrix (one per column of the layout).
        """
        if not plans:
            return None
        try:
            vp = cls(plans)
        except (ValueError, AttributeError, TypeError, OverflowError):
            return None
        # per message, probe rows of its matrix signals: all low, all high, alternating,
        # then random picks of the two ends and random values in between
        rng = np.random.default_rng(20240521)
        rows_of = []
        for p in plans:
            lo = np.array([d[0] for d in p.domain], dtype=np.int64)
            hi = np.array([d[1] for d in p.domain], dtype=np.int64)
            k = len(p.domain)
            ends = [np.zeros(k, dtype=bool), np.ones(k, dtype=bool), np.arange(k) % 2 == 1]
            ends += [np.arange(k) % 2 == 0, *(rng.random((4, k)) < 0.5)]
            rows = [np.where(e, hi, lo) for e in ends]
            rows += list(rng.integers(lo, hi, size=(12, k), endpoint=True))
            rows_of.append([r.tolist() for r in rows])
        m = np.zeros((ncols, len(plans)), dtype=np.int64)
        try:
            for j in range(len(rows_of[0])):
                for v, p in enumerate(plans):
                    m[list(p.cols), v] = rows_of[v][j]
                got = vp.payloads(m)
                for v, p in enumerate(plans):
                    d = dict(zip(p.names, rows_of[v][j], strict=True))
                    d.update(p.const)
                    if bytes(got[8 * v : 8 * v + p.message.length]) != p.pack(d):
                        return None
        except Exception:  # the per-frame packer refuses a probe: keep to it
            return None
        return vp

    def payloads(self, m: np.ndarray) -> bytes:
        """8 bytes per message (its payload first) from the int64 (columns x variables)
        output matrix of the encoder."""
        g = self._gather
        np.take(m, self._flat, out=g)  # indices into m flattened in C order
        u = g.view(np.uint64)  # two's complement: the bits of negative raws
        np.bitwise_and(u, self._mask, out=u)
        np.left_shift(u, self._shift, out=u)
        w = np.bitwise_or.reduce(u, axis=1)
        w |= self._const
        return w.astype("<u8", copy=False).tobytes()

    def frames(self, m: np.ndarray) -> list[can.Message]:
        buf = self.payloads(m)
        out = []
        if POSITIONAL_FRAMES:
            msg = can.Message
            a = 0
            for fid, ext, n, fd in self._frames:
                frame = msg(0.0, fid, ext, False, False, None, n, None, fd, True, fd)
                frame.data = buf[a : a + n]  # type: ignore[assignment]  # bytes: see make_frame
                out.append(frame)
                a += 8
        else:
            for v, (fid, ext, n, fd) in enumerate(self._frames):
                out.append(keyword_frame(fid, ext, buf[8 * v : 8 * v + n], fd))
        return out
