"""The CAN bus as the real-time loop needs it: open, wait, drain, send, reconnect.

Why a wrapper around ``can.BusABC`` and not python-can's Notifier: the loop must
wait for frames *and* for its own deadline in one call, without a polling sleep
and without a second thread. The Notifier runs a thread per bus and never tells
its listeners about a receive timeout. Where the interface has a file
descriptor (socketcan, udp_multicast) the wait is a ``select`` on it up to the
deadline, and the queue is then drained with ``recv(0)``; the ``virtual``
interface has none, so there the wait is ``recv(remaining time)``.

Draining is bounded by the deadline: frames are handed on while the slot has
time, and a wait returns at its deadline even with frames still queued, so the
loop steps on its grid whatever arrives. A frame belongs to the slot in which
the kernel received it, not the one in which the loop got round to it: after a
late wake-up, :meth:`GatewayBus.take_late` still hands on the frames stamped
before the deadline (for at most ``late_take_s`` from the wake-up), and holds back
the first one stamped after it for the next slot, so a starved loop votes what a
replay of a candump of the same bus votes; a drain still busy at the deadline (a
flood) stops there, so that the step is on time. What is still queued then is the
caller's to :meth:`GatewayBus.shed` (read and dropped without decoding, within a
time budget, and counted); the kernel's receive queue bounds the rest.

Faults of the bus never end the loop:

* a full transmit queue (SocketCAN raises ENOBUFS, errno 105, at once when the
  interface's transmit queue is full, whatever the send timeout) or a send
  timeout is retried within the cycle's budget, then the frame is dropped; both
  are counted in :class:`BusStats`;
* an interface that goes away mid-run (ENETDOWN, ENODEV, no route for a
  multicast group, a closed bus) starts an *outage*: waits return no frames
  (the pipeline's input timeouts then make every input validity 0, the outputs
  honestly show quality 0), sends are dropped, and the bus is looked at again:
  a socketcan link's state on every cycle, elsewhere a reopen every
  ``resume_s / 2`` seconds, so that it resumes within ``resume_s`` (0.5 s by
  default) of the link coming back.

One outage is one ``disconnects`` and one ``reconnects``, however long it lasts.
The kernel accepts a bind on a SocketCAN interface that is down, and the next
receive or send then fails again with ENETDOWN: so for socketcan the bus is
reopened only once the interface is up (``IFF_UP``, asked of the kernel with
``SIOCGIFFLAGS``), and elsewhere a reopened bus is on probation until a frame
has gone out or come in; a failure on probation continues the same outage.

Only opening at start is fatal: :func:`open_bus` raises :class:`BusError` with
one line, for socketcan including the commands that create ``vcan0``.
"""

from __future__ import annotations

import ast
import difflib
import errno
import fcntl
import functools
import inspect
import logging
import math
import select
import socket
import struct
import textwrap
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import can
from can import typechecking
from can.interface import _get_class_for_interface
from can.interfaces import VALID_INTERFACES
from can.typechecking import CanFilter
from can.util import _create_bus_config

from gateway.canbus.clock import MONOTONIC, Clock
from gateway.errors import BusError

if TYPE_CHECKING:
    from gateway.files.config import BusConfig

log = logging.getLogger(__name__)

#: errno values that mean "the interface is gone", not "this one frame failed";
#: ENETUNREACH, EHOSTUNREACH and EADDRNOTAVAIL are what udp_multicast gets when the
#: interface carrying its group goes down (its route goes with it)
GONE_ERRNOS = frozenset(
    {
        errno.ENETDOWN,
        errno.ENODEV,
        errno.ENXIO,
        errno.EBADF,
        errno.ENOTCONN,
        errno.EPIPE,
        errno.ENETUNREACH,
        errno.EHOSTUNREACH,
        errno.EADDRNOTAVAIL,
    }
)

#: how a send that keeps failing backs off inside the cycle budget (seconds)
SEND_RETRY_FIRST_S = 50e-6
SEND_RETRY_MAX_S = 1e-3

#: the default bound on resuming after the link comes back (config ``bus.resume_s``)
RESUME_S = 0.5

#: linux/if.h, linux/sockios.h: the interface flag asked for, and the ioctl asking
IFF_UP = 0x1
SIOCGIFFLAGS = 0x8913

#: receives each frame with its arrival time on the bus's clock
Sink = Callable[[can.Message, float], None]

VCAN_HINT = "modprobe vcan; ip link add dev {ch} type vcan; ip link set up {ch}"


@dataclass
class BusStats:
    """Counters of the bus itself (the pipeline counts what the frames contain)."""

    received: int = 0
    sent: int = 0
    send_retries: int = 0  # retries of a send (ENOBUFS, timeout, queue full)
    enobufs: int = 0  # of which ENOBUFS
    send_timeouts: int = 0  # of which a send timeout
    send_dropped: int = 0  # frames given up on when the cycle budget ran out
    recv_errors: int = 0  # receive errors that did not take the interface down
    disconnects: int = 0  # outages: the interface went away mid-run
    reconnects: int = 0  # outages ended: the interface is back and carries frames
    reconnect_failures: int = 0  # reopen attempts that failed or did not last
    link_down_polls: int = 0  # looks at a socketcan link that was still down
    backlog_slots: int = 0  # slots ended with frames received before the deadline still queued
    shed: int = 0  # frames read and dropped undecoded (see GatewayBus.shed)
    taken_late: int = 0  # frames received before a deadline, taken after it (GatewayBus.take_late)

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


def bus_kwargs(config: BusConfig, can_filters: Sequence[CanFilter] | None = None) -> dict[str, Any]:
    """The keyword arguments for ``can.Bus`` from the config's ``bus`` section: the one
    place a bus is described to python-can.

    ``interface`` and ``channel`` are always given: where they are missing,
    python-can merges ``~/can.conf``, ``/etc/can.conf``, ``~/.canrc`` and
    ``CAN_*`` environment variables into the bus, settings the config never saw.
    """
    kwargs: dict[str, Any] = dict(config.options)
    kwargs.update(
        interface=config.interface,
        channel=config.channel,
        receive_own_messages=False,
        can_filters=list(can_filters) if can_filters else None,
    )
    if config.bitrate is not None:
        kwargs["bitrate"] = config.bitrate
    if config.interface == "virtual":
        # the virtual bus takes a protocol, not an ``fd`` flag
        kwargs["protocol"] = can.CanProtocol.CAN_FD if config.fd else can.CanProtocol.CAN_20
    else:
        kwargs["fd"] = config.fd
    return kwargs


def _same(seconds: float) -> float:
    return seconds


def _describe(exc: BaseException) -> str:
    """One line for an exception, following ``__cause__`` to the OS error."""
    inner = exc
    while inner.__cause__ is not None:
        inner = inner.__cause__
    if isinstance(inner, OSError) and inner.strerror:
        return inner.strerror
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


#: can.Bus arguments python-can itself reads, whatever the interface (its config keys
#: and the bit timing it builds from them)
_GENERIC_OPTIONS = frozenset(
    {"interface", "channel", "bitrate", "data_bitrate", "fd", "timing", "state", "port"}
    | set(typechecking.BitTimingDict.__annotations__)
    | set(typechecking.BitTimingFdDict.__annotations__)
)


@functools.cache
def _interface_options(interface: str) -> frozenset[str] | str:
    """The options python-can's ``interface`` reads (the parameters of its bus class and
    of the classes it derives from, and the keys its ``__init__`` looks up in
    ``**kwargs``), or why the interface cannot be had here."""
    try:
        cls = _get_class_for_interface(interface)
    except Exception as exc:  # a missing driver module: as can.Bus would say
        return _describe(exc)
    names = set(_GENERIC_OPTIONS)
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None or klass is object:
            continue
        try:
            names.update(inspect.signature(init).parameters)
            tree = ast.parse(textwrap.dedent(inspect.getsource(init)))
        except (TypeError, ValueError, OSError, SyntaxError):
            continue
        names.update(
            n.value
            for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str)
        )
    names -= {"self", "args", "kwargs"}
    return frozenset(names)


def check_bus(config: BusConfig) -> None:
    """What opening the ``bus`` section would refuse, found without opening it (for
    ``check-config`` and before every open): an interface python-can does not know or
    cannot load here, an option its bus class does not read (python-can passes
    it on and the class ignores it: a typo would go unnoticed), an option python-can
    cannot convert (``port``, ``state``). A one-line :class:`BusError` naming the key."""
    interface = config.interface
    if interface not in VALID_INTERFACES:
        close = difflib.get_close_matches(interface, sorted(VALID_INTERFACES), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise BusError(
            f"bus.interface: unknown python-can interface {interface!r} ({hint}interfaces: "
            f"{', '.join(sorted(VALID_INTERFACES))})"
        )
    known = _interface_options(interface)
    if isinstance(known, str):
        raise BusError(f"bus.interface: {interface}: cannot be loaded here: {known}")
    for key in config.options:
        if key not in known:
            close = difflib.get_close_matches(key, sorted(known), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise BusError(
                f"bus.options.{key}: not an option of python-can's {interface} interface{hint}"
            )
    try:
        _create_bus_config(bus_kwargs(config))
    except (ValueError, TypeError, can.CanError) as exc:
        raise BusError(f"bus.options: {interface}: {_describe(exc)}") from None


def open_bus(config: BusConfig, can_filters: Sequence[CanFilter] | None = None) -> can.BusABC:
    """Open the python-can bus of a config's ``bus`` section or raise a one-line
    :class:`BusError` (:func:`check_bus` first)."""
    kwargs = bus_kwargs(config, can_filters)
    interface, channel = config.interface, config.channel
    try:
        check_bus(config)
    except BusError as exc:
        raise BusError(f"cannot open {interface} channel {channel}: {exc}") from None
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, TypeError, ImportError) as exc:
        where = f"cannot open {interface} channel {channel}: {_describe(exc)}"
        if interface == "socketcan":
            where += f"; create it with: {VCAN_HINT.format(ch=channel)}"
        elif interface == "udp_multicast" and "msgpack" in str(exc):
            where += " (pip install msgpack)"
        raise BusError(where) from exc


def _error_errno(exc: BaseException) -> int | None:
    code = getattr(exc, "error_code", None)
    if isinstance(code, int):
        return code
    if isinstance(exc, OSError):
        return exc.errno
    cause = exc.__cause__
    return _error_errno(cause) if cause is not None else None


def link_is_up(name: str) -> bool:
    """Is the network interface ``name`` there and administratively up (``IFF_UP``)?

    Asked of the kernel with ``SIOCGIFFLAGS`` on a throwaway local socket, which
    answers for the caller's own network namespace (``/sys/class/net`` answers
    for the namespace sysfs was mounted in). A missing interface is down.
    """
    raw = name.encode()
    if not raw or len(raw) >= 16 or b"\0" in raw:
        return False
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        try:
            reply = fcntl.ioctl(sock.fileno(), SIOCGIFFLAGS, struct.pack("16sH14x", raw, 0))
        except OSError:
            return False
    (flags,) = struct.unpack_from("H", reply, 16)
    return bool(flags & IFF_UP)


def is_gone(exc: BaseException) -> bool:
    """Does this error mean the interface itself is gone (not just one frame)?"""
    if _error_errno(exc) in GONE_ERRNOS:
        return True
    # python-can's virtual bus after shutdown(); socketcan on a closed socket
    return "closed" in str(exc).lower()


class GatewayBus:
    """A bus that the loop can always use, connected or not.

    ``opener`` (re)opens the python-can bus; it is called once at construction
    unless ``bus`` is given (an injected bus, e.g. a ``virtual`` one in a test).
    ``link_check`` says whether the interface is up before a reopen is tried
    (:func:`link_is_up` of the channel for socketcan); without one, a reopened
    bus is on probation until a frame has gone out or come in.
    """

    def __init__(
        self,
        opener: Callable[[], can.BusABC],
        bus: can.BusABC | None = None,
        *,
        name: str = "bus",
        clock: Clock | Callable[[], float] = MONOTONIC,
        resume_s: float = RESUME_S,
        link_check: Callable[[], bool] | None = None,
    ) -> None:
        if not (resume_s > 0 and math.isfinite(resume_s)):
            raise ValueError(f"resume_s must be a positive number of seconds (got {resume_s!r})")
        self._opener = opener
        self.name = name
        # a Clock knows how its seconds relate to real ones (the demo's faster clock);
        # any other callable (a test's virtual clock) runs at real speed
        self._real_seconds: Callable[[float], float] = _same
        if isinstance(clock, Clock):
            self.clock, self._real_seconds = clock.now, clock.real_seconds
        else:
            self.clock = clock
        #: after the link comes back, the bus resumes within this many seconds
        self.resume_s = resume_s
        self.link_check = link_check
        self.stats = BusStats()
        self._adopt: Callable[[can.BusABC], can.BusABC] | None = None
        self.bus: can.BusABC | None = bus if bus is not None else opener()
        self._fileno: int | None = self._fileno_of(self.bus)
        self._filters: list[CanFilter] | None = None
        self._outage = False  # lost, and not yet back (reopened and proven)
        self._outage_since = 0.0
        self._next_attempt = 0.0
        self._closed = False
        # clock seconds per real second: a frame's kernel stamp is on the wall clock
        self._speed = clock.speed if isinstance(clock, Clock) else 1.0
        #: how long past a deadline :meth:`take_late` may still take frames received
        #: before it (clock seconds; the loop sets a quarter period; 0: not at all)
        self.late_take_s = 0.0
        self._held: can.Message | None = None  # taken off the bus, due in the next slot
        self._late_for = -math.inf  # the deadline take_late last finished with
        self._late_from = (-math.inf, -math.inf)  # a deadline, and when its take began

    @classmethod
    def open(
        cls,
        config: BusConfig,
        can_filters: Sequence[CanFilter] | None = None,
        *,
        clock: Clock | Callable[[], float] = MONOTONIC,
    ) -> GatewayBus:
        """Open the config's bus (BusError if missing) and remember how to reopen it.

        ``config.resume_s`` bounds the resume after an outage; a socketcan channel
        is reopened only once its link is up (:func:`link_is_up`).
        """
        filters = list(can_filters) if can_filters else None

        def opener() -> can.BusABC:
            return open_bus(config, filters)

        check = None
        if config.interface == "socketcan" and isinstance(config.channel, str):
            name = config.channel

            def check() -> bool:
                return link_is_up(name)

        gw = cls(
            opener,
            name=f"{config.interface}:{config.channel}",
            clock=clock,
            resume_s=getattr(config, "resume_s", RESUME_S),
            link_check=check,
        )
        gw._filters = filters
        return gw

    @staticmethod
    def _fileno_of(bus: can.BusABC | None) -> int | None:
        if bus is None:
            return None
        try:
            fd = bus.fileno()
        except (NotImplementedError, AttributeError, OSError, ValueError):
            return None
        return fd if isinstance(fd, int) and fd >= 0 else None

    @property
    def fileno(self) -> int | None:
        """The open bus's file descriptor (None: closed, or an interface without one)."""
        return self._fileno

    def adopt(self, wrap: Callable[[can.BusABC], can.BusABC]) -> None:
        """Wrap a bus without a file descriptor, now and at every reopen, in ``wrap``'s bus
        that has one (:class:`gateway.canbus.busset.ThreadedFd`: one ``select`` over
        several buses)."""
        self._adopt = wrap
        if self.bus is not None and self._fileno is None:
            self.bus = wrap(self.bus)
            self._fileno = self._fileno_of(self.bus)

    def lose(self, exc: BaseException, during: str) -> None:
        """The caller found the interface gone (a ``select`` over several buses)."""
        self._lost(exc, during)

    @property
    def connected(self) -> bool:
        """Not in an outage: the bus is open and, since a loss, proven to carry frames."""
        return self.bus is not None and not self._outage

    def set_filters(self, can_filters: Sequence[CanFilter] | None) -> None:
        """New kernel (or python-can) filters, e.g. after a config reload; kept for reopens."""
        self._filters = list(can_filters) if can_filters else None
        if self.bus is not None:
            self.bus.set_filters(self._filters)

    # -- connection state -------------------------------------------------------
    def _drop(self) -> None:
        bus, self.bus, self._fileno = self.bus, None, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception as close_exc:  # a dead socket may fail to close: fine
                log.debug("%s: shutdown after loss failed: %s", self.name, close_exc)

    def _lost(self, exc: BaseException, during: str) -> None:
        """The interface went away: drop the bus; a new outage, or the same one going on."""
        now = self.clock()
        if self._outage:  # a reopened bus failed on probation: still the same outage
            self.stats.reconnect_failures += 1
            log.debug("%s: still down (%s during %s)", self.name, _describe(exc), during)
        else:
            self._outage = True
            self._outage_since = now
            self.stats.disconnects += 1
            log.warning(
                "%s: interface lost during %s (%s); voting on timed-out inputs until it is back",
                self.name,
                during,
                _describe(exc),
            )
        self._drop()
        self._next_attempt = now + self.resume_s / 2

    def _confirm(self) -> None:
        """A frame went out or came in on a reopened bus: the outage is over."""
        self._outage = False
        self.stats.reconnects += 1
        log.warning(
            "%s: interface back, voting on it again (outage of %.1f s)",
            self.name,
            self._real_seconds(self.clock() - self._outage_since),
        )

    def maybe_reconnect(self, now: float | None = None) -> bool:
        """While in an outage, look at the interface again: its link state on every call
        where there is one to ask (socketcan), else a reopen every ``resume_s / 2``.

        Returns whether the bus is open to use: connected, or reopened and on
        probation (:attr:`connected` turns True once a frame has moved on it).
        Cheap to call every cycle: an ioctl, or a comparison of two numbers.
        """
        if self._closed:
            return False
        if self.bus is not None:  # connected, or reopened and on probation
            return True
        now = self.clock() if now is None else now
        if self.link_check is not None:  # one ioctl: asked on every call while down
            try:
                up = self.link_check()
            except Exception as exc:  # a check that fails says nothing: reopen and see
                log.debug("%s: link check failed: %s", self.name, _describe(exc))
                up = True
            if not up:
                self.stats.link_down_polls += 1
                return False
        elif now < self._next_attempt:  # no link state to ask: reopen every resume_s / 2
            return False
        self._next_attempt = now + self.resume_s / 2
        try:
            bus = self._opener()
        except Exception as exc:  # BusError from open_bus, anything from a custom opener
            self.stats.reconnect_failures += 1
            log.debug("%s: reopen failed: %s", self.name, _describe(exc))
            return False
        if self._adopt is not None and self._fileno_of(bus) is None:
            bus = self._adopt(bus)
        if self._filters is not None:  # those of the last reload, not the opener's own
            bus.set_filters(self._filters)
        self.bus, self._fileno = bus, self._fileno_of(bus)
        if self.link_check is not None:  # the kernel says the link is up: trust it
            self._confirm()
        return True

    # -- receive ----------------------------------------------------------------
    def _recv(self, timeout: float) -> can.Message | None:
        assert self.bus is not None
        try:
            msg = self.bus.recv(timeout)
        except (can.CanError, OSError) as exc:
            if is_gone(exc):
                self._lost(exc, "receive")
            else:
                self.stats.recv_errors += 1
                log.debug("%s: receive error: %s", self.name, _describe(exc))
            return None
        if msg is not None:
            self.stats.received += 1
            if self._outage:
                self._confirm()
        return msg

    def queued(self) -> bool:
        """Is a frame still queued? (python-can's ``virtual`` interface has no file
        descriptor but a queue of its own; other interfaces without one: unknown, False)."""
        if self._fileno is None:
            pending = getattr(self.bus, "queue", None)
            qsize = getattr(pending, "qsize", None)
            return bool(qsize()) if callable(qsize) else False
        try:
            ready, _, _ = select.select([self._fileno], [], [], 0.0)
        except (OSError, ValueError):
            return False
        return bool(ready)

    def drain(
        self, sink: Sink, until: float = math.inf, limit: int = 100_000, busy: bool = False
    ) -> int:
        """Hand the frames already queued (``recv(0)``) to ``sink(msg, arrival time)``.

        Stops when the queue is empty or after ``limit`` frames, and at ``until`` on
        the bus's clock. There, a drain that woke after ``until`` goes on with
        :meth:`take_late` (the frames received before it, within ``late_take_s``);
        one that was taking frames when ``until`` came (``busy``: the caller's
        earlier drains of this wait took some) stops, the flood rule: more came than
        the slot could take, the step must be on time, and a frame still queued
        makes a ``backlog_slots`` (for :meth:`shed`); the loop's :meth:`take_late`
        for that deadline then takes nothing.
        """
        held = self._give_held(sink)
        n = held
        while self.bus is not None and n < limit:
            now = self.clock()
            if now >= until:
                if n == held and not busy:  # woke late: the frames received before it are due
                    return n + self.take_late(until, sink, limit - n)
                if self._late_for < until:
                    self._late_for = until
                    if self.queued():
                        self.stats.backlog_slots += 1
                return n
            msg = self._recv(0.0)
            if msg is None:
                break
            sink(msg, self.clock())
            n += 1
        return n

    @property
    def holding(self) -> bool:
        """A frame is held back for the next slot (:meth:`take_late`): it is ready now."""
        return self._held is not None

    def _give_held(self, sink: Sink) -> int:
        msg = self._held
        if msg is None:
            return 0
        self._held = None
        sink(msg, self.clock())
        return 1

    def _received_before(self, msg: can.Message, deadline: float, now: float) -> bool:
        """Did the kernel receive ``msg`` before ``deadline`` (both on the bus's clock)?

        The receive stamp is on the wall clock (SocketCAN's ``SO_TIMESTAMP``, the
        virtual bus's send time): its age on the wall clock, scaled to the bus's
        clock, is subtracted from ``now``. A frame without a stamp, or stamped in
        the future (a wall clock stepped back), is not known to be early: not before.
        """
        stamp = msg.timestamp
        if not stamp:
            return False
        age = time.time() - stamp
        return age >= 0.0 and now - age * self._speed < deadline

    def take_late(self, deadline: float, sink: Sink, limit: int = 100_000) -> int:
        """The frames the kernel received before ``deadline`` that are still queued
        after it (a late wake-up, a slow drain): hand them on, for the slot they
        belong to.

        Goes on for ``late_take_s`` on the bus's clock at most, from the deadline or
        from the first call for it if that is later (a wake-up that came late still
        has its time to take them; a flood cannot hold the loop: what is left is a
        ``backlog_slots``, for :meth:`shed`), or ``limit`` frames. The first frame
        received at or after ``deadline`` is held back, and handed on first by the
        next drain, wait or shed. Once per deadline: a second call for the same one
        hands nothing on. Counted in ``stats.taken_late``; returns the frames handed on.
        """
        if self._held is not None or self.bus is None or self._late_for >= deadline:
            return 0  # a frame held back is after the deadline, and so is all behind it
        if self._late_from[0] != deadline:  # the first call for this deadline
            self._late_from = (deadline, max(deadline, self.clock()))
        until = self._late_from[1] + self.late_take_s
        n = 0
        while n < limit:
            now = self.clock()
            if now >= until:
                if self.queued():
                    self.stats.backlog_slots += 1
                break
            msg = self._recv(0.0)
            if msg is None:
                break
            if not self._received_before(msg, deadline, now):
                self._held = msg
                break
            sink(msg, self.clock())
            n += 1
        self.stats.taken_late += n
        if n < limit:  # done (held, empty, bound); at the limit the caller's next turn goes on
            self._late_for = deadline
        return n

    def shed(self, until: float, older_than_s: float, sink: Sink) -> int:
        """Drop queued frames undecoded while they are stale; hand on the first fresh one.

        For the loop after a slot that stepped with frames still queued: a frame
        that has waited in the kernel's queue longer than ``older_than_s`` (its
        receive timestamp, the wall clock on socketcan, against ``time.time()``)
        is older than a newer sample behind it, and dropping it costs less than
        decoding it. The first frame younger than that goes to ``sink`` and ends
        the shedding, so sensors that merely arrive at a deadline lose nothing.
        Stops at ``until`` on the bus's clock. Counted in ``stats.shed``. A frame
        held back by :meth:`take_late` is fresh (received after the deadline, and
        so is everything behind it): it is handed on, and nothing is shed.
        """
        if self._give_held(sink):
            return 0
        n = 0
        while self.bus is not None and self.clock() < until:
            msg = self._recv(0.0)
            if msg is None:
                break
            stamp = msg.timestamp
            if not stamp or time.time() - stamp <= older_than_s:
                sink(msg, self.clock())
                break
            n += 1
        self.stats.shed += n
        return n

    def wait(self, deadline: float, sink: Sink) -> int:
        """Block until at least one frame or ``deadline``, then drain into ``sink``.

        ``sink(msg, t)`` gets each frame as it is taken off the bus, stamped with
        the monotonic time of that moment, so that a caller feeding its pipeline
        there stamps and decodes frame by frame (the newest frame's stamp is not
        followed by the decoding of a whole batch).

        No polling sleep: a ``select`` on the bus's file descriptor, or the
        ``virtual`` bus's own blocking ``recv(timeout)``. The drain stops at
        ``deadline``, so a flood cannot hold the caller past it. While
        disconnected this just sleeps to the deadline (reconnecting is the
        caller's business, see :meth:`maybe_reconnect`). Returns the number of
        frames handed on.
        """
        if self._held is not None:  # the first frame of this slot is already off the bus
            return self.drain(sink, until=deadline)
        remaining = self._real_seconds(deadline - self.clock())
        if self.bus is None:
            if remaining > 0:
                time.sleep(remaining)
            return 0
        if self._fileno is not None:
            if remaining > 0:
                try:
                    ready, _, _ = select.select([self._fileno], [], [], remaining)
                except (OSError, ValueError) as exc:
                    self._lost(exc, "select")
                    return 0
                if not ready:
                    return 0
            return self.drain(sink, until=deadline)
        # no file descriptor (virtual): the blocking recv is the wait
        msg = self._recv(max(remaining, 0.0))
        if msg is None:
            return 0
        now = self.clock()
        if now >= deadline and not self._received_before(msg, deadline, now):
            self._held = msg  # came in after the deadline, while the wait was timing out
            return 0
        sink(msg, now)
        return 1 + self.drain(sink, until=deadline)

    # -- send -------------------------------------------------------------------
    def send(self, msg: can.Message, budget_end: float) -> bool:
        """Send one frame, retrying ENOBUFS / timeouts until ``budget_end``; True if sent.

        Never raises: a frame that cannot go out in time is dropped and counted,
        a lost interface starts (or continues) an outage.
        """
        if self.bus is None:
            self.stats.send_dropped += 1
            return False
        pause = SEND_RETRY_FIRST_S
        while True:
            try:
                self.bus.send(msg, timeout=0.0)
            except can.CanTimeoutError:
                self.stats.send_timeouts += 1
            except (can.CanError, OSError) as exc:
                if is_gone(exc):
                    self._lost(exc, "send")
                    self.stats.send_dropped += 1
                    return False
                if _error_errno(exc) == errno.ENOBUFS:
                    self.stats.enobufs += 1
            else:
                self.stats.sent += 1
                if self._outage:
                    self._confirm()
                return True
            now = self.clock()
            if now + pause > budget_end:
                self.stats.send_dropped += 1
                return False
            self.stats.send_retries += 1
            time.sleep(pause)  # the queue drains at the bus's bit rate: give it a moment
            pause = min(pause * 2.0, SEND_RETRY_MAX_S)

    def shutdown(self) -> None:
        """Close the bus for good (idempotent): no reconnect after this."""
        self._closed = True
        bus, self.bus, self._fileno = self.bus, None, None
        if bus is not None:
            bus.shutdown()
