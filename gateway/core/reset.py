"""Who may Reset the voter, and when: the Reset policy.

The paper's Reset clears every fault indication of a variable at once (Oliveira
& Galvão, "A four-signal voting algorithm for aircraft redundant sensors",
§2.4), so it is the most dangerous input the gateway takes: a Reset source
that is stuck, spoofed or flapping would keep a failed sensor in the vote.
:class:`ResetGate` stands between the Reset sources and the voter:

- **Edges, not levels.** A Reset is requested when a source's signal goes
  from 0 to non-zero. A source must be seen at 0 first, so a signal held at
  1 (since before the gateway started, or stuck) acts at most once.
- **Rate limit.** At most one accepted Reset per variable per
  ``min_interval_s``.
- **Inhibit.** With ``allow_when`` conditions, a Reset is accepted only while
  every condition holds: the condition's signal, in a frame received within its
  ``timeout_s``, has one of its ``values`` (an on-ground discrete, say).
- **Authenticity.** When the config protects frames end to end, a Reset is
  accepted only from a frame that passed its E2E check.
- **Requests from elsewhere** (:meth:`ResetGate.decide`: ``quadvote reset`` on the
  local socket, :mod:`gateway.daemon.reset_socket`) pass the same rate limit and inhibit
  conditions; there is no edge to wait for (one command is one request), and the
  E2E rule does not apply: the request never crossed the bus, and the socket's
  permissions and the peer's credentials say who sent it.

Every decision, accepted or refused, is a :class:`ResetDecision` (the pipeline
turns them into ``reset`` rows of the record: ``applied`` or ``refused``, with
the source and the reason). Refusals of one source and variable for the same
reason within ``min_interval_s`` of the last one written are counted and
reported with the next one written, so that a flapping source cannot flood the
record. A decision that is counted instead of written still says so
(``recorded`` False): the local source answers every request, written or not.

No clock and no I/O: the caller passes the time of every frame. The local
source's requests (:class:`LocalRequest`) wait in a :class:`ResetInbox` for the
stepping core, which decides them at its next step (:meth:`Pipeline.local_reset
<gateway.core.pipeline.Pipeline.local_reset>`); the socket itself is
:mod:`gateway.daemon.reset_socket`'s, in a thread of its own.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Condition:
    """An ``allow_when`` condition: ``message.signal`` in ``values``, seen within ``timeout_s``."""

    message: str
    signal: str
    values: frozenset[int]
    timeout_s: float
    key: str

    @property
    def name(self) -> str:
        return f"{self.message}.{self.signal}"


@dataclass(frozen=True)
class LocalResetPolicy:
    """The config's ``reset_policy.local``: ``quadvote reset`` through a local socket.

    ``socket`` None: the default place (:func:`gateway.daemon.reset_socket.socket_path`);
    ``variables`` None: every variable.
    """

    enabled: bool = True
    socket: Path | None = None
    variables: tuple[str, ...] | None = None
    key: str = "reset_policy.local"


@dataclass(frozen=True)
class ResetPolicy:
    """The config's ``reset_policy``."""

    min_interval_s: float = 1.0
    allow_when: tuple[Condition, ...] = ()
    local: LocalResetPolicy = LocalResetPolicy()


@dataclass(frozen=True)
class ResetDecision:
    """One Reset request for one variable, decided."""

    t: float
    variable: int  # index in the config's variables
    source: str  # "QV_Reset.QV_ResetAll", or "local:uid=1000(alice),pid=4242"
    accepted: bool
    reason: str  # why refused ("" when accepted)
    recorded: bool = True  # False: a refusal counted into the next one written


class ResetGate:
    """Edges, rate limit, inhibit conditions and E2E authenticity for ``n`` variables."""

    def __init__(self, policy: ResetPolicy, n: int, require_e2e: bool = False) -> None:
        self.policy = policy
        self.n = n
        self.require_e2e = require_e2e
        self.last_accepted = [-math.inf] * n
        self.accepted = 0  # decisions accepted
        self.refused = 0  # decisions refused (written or coalesced)
        self._level: dict[str, int | None] = {}  # source -> previous level (None: unseen)
        self._cond_value: list[int | None] = [None] * len(policy.allow_when)
        self._cond_t: list[float] = [-math.inf] * len(policy.allow_when)
        # (source, variable, reason kind) -> (time of the last refusal written, count since)
        self._quiet: dict[tuple[str, int, str], tuple[float, int]] = {}

    def carry_levels(self, old: ResetGate) -> None:
        """Take over the sources' levels of ``old`` (a reload): no edge is made up."""
        self._level.update(old._level)

    # -- inputs -----------------------------------------------------------------------
    def condition(self, index: int, value: int, t: float) -> None:
        """The newest value of ``allow_when[index]``'s signal, received at ``t``."""
        self._cond_value[index] = int(value)
        self._cond_t[index] = t

    def level(
        self,
        source: str,
        value: float,
        variables: Sequence[int],
        t: float,
        e2e: str | None = None,
    ) -> list[ResetDecision]:
        """A Reset source's signal decoded from a frame at ``t``.

        ``e2e``: None when the frame is not protected, ``"ok"`` when it passed its
        E2E check, otherwise the check's reason (``crc``, ``repeated`` ...).
        Returns the decisions of a rising edge (none for any other frame).
        """
        high = 1 if value else 0
        if e2e is not None and e2e != "ok":
            # an untrusted frame changes nothing, but a Reset in it is reported
            if high and self._level.get(source) == 0:
                reason = f"the frame failed its E2E check ({e2e})"
                return self._refuse_all(source, variables, t, "e2e", reason)
            return []
        previous = self._level.get(source)
        self._level[source] = high
        if not (high and previous == 0):
            return []
        if self.require_e2e and e2e is None:
            reason = "not from an E2E-protected frame (E2E is configured)"
            return self._refuse_all(source, variables, t, "e2e", reason)
        return self.request(source, variables, t)

    def request(self, source: str, variables: Sequence[int], t: float) -> list[ResetDecision]:
        """A Reset asked for at ``t`` (a rising edge): the decisions to record."""
        return [d for d in self.decide(source, variables, t) if d.recorded]

    def decide(
        self, source: str, variables: Sequence[int], t: float, quiet_as: str | None = None
    ) -> list[ResetDecision]:
        """A Reset asked for at ``t``: every decision, each ``recorded`` or counted only.

        ``quiet_as``: the name refusals are coalesced under (default ``source``): the
        local source's requests differ in their pid, not in who is asking.
        """
        inhibit = self._inhibited(t)
        out = []
        for v in variables:
            if inhibit is not None:
                out.append(self._refuse(source, v, t, "inhibit", inhibit, quiet_as))
                continue
            since = t - self.last_accepted[v]
            if since < self.policy.min_interval_s:
                reason = (
                    f"rate limit: the previous Reset was {since:.3g} s ago "
                    f"(min_interval_s {self.policy.min_interval_s:g})"
                )
                out.append(self._refuse(source, v, t, "rate", reason, quiet_as))
                continue
            self.last_accepted[v] = t
            self.accepted += 1
            out.append(ResetDecision(t, v, source, True, ""))
        return out

    def refuse(
        self,
        source: str,
        variables: Sequence[int],
        t: float,
        kind: str,
        reason: str,
        quiet_as: str | None = None,
    ) -> list[ResetDecision]:
        """Refuse a request for a reason of the caller's (``kind`` names it for the
        coalescing): every decision, each ``recorded`` or counted only."""
        return [self._refuse(source, v, t, kind, reason, quiet_as) for v in variables]

    def local(
        self,
        names: Sequence[str],
        variables: Sequence[str] | None,
        source: str,
        t: float,
        quiet_as: str | None = None,
    ) -> tuple[list[ResetDecision], LocalAnswer]:
        """A local Reset request (``quadvote reset``) at ``t`` for ``variables`` of the
        config's ``names`` (None: every one the local source may reset): every decision,
        and the answer to the requester (:meth:`Pipeline.local_reset
        <gateway.core.pipeline.Pipeline.local_reset>`)."""
        policy = self.policy.local
        if not policy.enabled:
            return [], LocalAnswer(t, error=f"{policy.key} is off in the running config")
        if variables is None:
            chosen = list(policy.variables or names)
        else:
            unknown = [n for n in variables if n not in names]
            if unknown:
                return [], LocalAnswer(
                    t, error=f"no variable {unknown[0]!r} (variables: {', '.join(names)})"
                )
            chosen = list(dict.fromkeys(variables))
        allowed = policy.variables
        decided: list[ResetDecision] = []
        barred = [names.index(n) for n in chosen if allowed is not None and n not in allowed]
        if barred:
            listed = ", ".join(allowed or ())
            reason = f"not from the local source ({policy.key}.variables: {listed})"
            decided += self.refuse(source, barred, t, "local", reason, quiet_as)
        ok = [names.index(n) for n in chosen if allowed is None or n in allowed]
        decided += self.decide(source, ok, t, quiet_as)
        by_variable = {d.variable: d for d in decided}
        return decided, LocalAnswer(
            t,
            tuple(
                (n, by_variable[names.index(n)].accepted, by_variable[names.index(n)].reason)
                for n in chosen
            ),
        )

    # -- rules ----------------------------------------------------------------------------
    def _inhibited(self, t: float) -> str | None:
        for i, cond in enumerate(self.policy.allow_when):
            value = self._cond_value[i]
            age = t - self._cond_t[i]
            allowed = ", ".join(str(x) for x in sorted(cond.values))
            if value is None:
                return f"inhibited: {cond.name} not received yet (allowed: {allowed})"
            if age > cond.timeout_s:
                return (
                    f"inhibited: {cond.name} not received for {age:.3g} s "
                    f"(timeout_s {cond.timeout_s:g})"
                )
            if value not in cond.values:
                return f"inhibited: {cond.name} is {value} (allowed: {allowed})"
        return None

    def _refuse_all(
        self, source: str, variables: Sequence[int], t: float, kind: str, reason: str
    ) -> list[ResetDecision]:
        return [d for d in self.refuse(source, variables, t, kind, reason) if d.recorded]

    def _refuse(
        self, source: str, v: int, t: float, kind: str, reason: str, quiet_as: str | None = None
    ) -> ResetDecision:
        self.refused += 1
        key = (source if quiet_as is None else quiet_as, v, kind)
        last, quiet = self._quiet.get(key, (-math.inf, 0))
        if t - last < self.policy.min_interval_s:
            self._quiet[key] = (last, quiet + 1)
            return ResetDecision(t, v, source, False, reason, recorded=False)
        self._quiet[key] = (t, 0)
        if quiet:
            reason += f" ({quiet} more refused for this reason since the last one recorded)"
        return ResetDecision(t, v, source, False, reason)


# ------------------------------------------------------------------ the local source's requests


@dataclass(frozen=True)
class Peer:
    """Who asked on the local socket: the kernel's ``SO_PEERCRED`` credentials."""

    pid: int
    uid: int
    gid: int
    user: str | None = None  # the uid's name, when the system knows it

    @property
    def source(self) -> str:
        """The Reset's source in the record: ``local:uid=1000(alice),pid=4242``."""
        who = f"{self.uid}({self.user})" if self.user else str(self.uid)
        return f"local:uid={who},pid={self.pid}"

    @property
    def quiet_as(self) -> str:
        """The name this peer's refusals are coalesced under: the user, not the process."""
        return f"local:uid={self.uid}"


@dataclass(frozen=True)
class LocalAnswer:
    """The gateway's answer to a local request: a decision per variable, or an error."""

    t: float | None  # the step that decided it (the loop's clock)
    decisions: tuple[tuple[str, bool, str], ...] = ()  # (variable, applied, reason)
    error: str = ""


class LocalRequest:
    """One ``quadvote reset``, handed from the socket's thread to the stepping core.

    The stepping core :meth:`claim` s it at a step and :meth:`reply` s right after
    that step; the socket's thread waits for :attr:`answered`. If it stops waiting
    first, it :meth:`withdraw` s the request, which is then never decided: the
    person who asked is never told "nothing happened" about a Reset applied later.
    """

    def __init__(self, variables: tuple[str, ...] | None, peer: Peer | Cue) -> None:
        self.variables = variables  # None: every variable the local source may reset
        self.peer = peer
        self.answered = threading.Event()
        self.answer: LocalAnswer | None = None
        self._lock = threading.Lock()
        self._state = "waiting"  # -> claimed (to be decided) or withdrawn (never)

    def claim(self) -> bool:
        """The stepping core takes it (False: it was withdrawn)."""
        with self._lock:
            if self._state != "waiting":
                return False
            self._state = "claimed"
            return True

    def withdraw(self) -> bool:
        """The asker gives up; True when the request will never be decided."""
        with self._lock:
            if self._state == "waiting":
                self._state = "withdrawn"
            return self._state == "withdrawn"

    def reply(self, answer: LocalAnswer) -> None:
        self.answer = answer
        self.answered.set()


class ResetInbox:
    """Requests waiting for the next step: filled by the socket's thread, emptied by the
    stepping core (:meth:`gateway.core.stepper.Stepper` ``resets``). A deque: appending and
    popping are atomic, and an empty inbox costs the step one truth test."""

    def __init__(self) -> None:
        self._queue: deque[LocalRequest] = deque()
        self.arrived = threading.Event()  # set by put(): for those who wait for a request
        self.closed = ""  # why it takes no more requests ("": open)

    @property
    def pending(self) -> bool:
        return bool(self._queue)

    def put(self, request: LocalRequest) -> None:
        if self.closed:
            if request.withdraw():
                request.reply(LocalAnswer(None, error=self.closed))
            return
        self._queue.append(request)
        self.arrived.set()

    def take(self, t: float | None = None) -> list[LocalRequest]:
        """Every request waiting (the stepping core, at a step at ``t``)."""
        self.arrived.clear()  # first: a request put meanwhile sets it again
        out = []
        queue = self._queue
        while queue:
            out.append(queue.popleft())
        return out

    def close(self, reason: str) -> None:
        """Take no more requests; those waiting are answered with ``reason``, undecided."""
        self.closed = reason
        for request in self.take():
            if request.withdraw():
                request.reply(LocalAnswer(None, error=reason))


@dataclass(frozen=True)
class Cue:
    """A Reset asked at a time of the log's (``quadvote replay --reset-at``, a simulate
    scenario's ``resets``): a local request, decided by the same gate as ``quadvote
    reset`` at the first step at or after ``t``."""

    t: float
    variables: tuple[str, ...] | None = None  # None: every one the local source may reset
    source: str = "replay:reset-at"

    @property
    def quiet_as(self) -> str:
        return self.source


class ResetSchedule(ResetInbox):
    """Cues waiting for their time: the inbox a replay hands the stepping core, which takes
    at a step at ``t`` every cue due by then. Each cue's answer is kept (:attr:`answers`)."""

    def __init__(self, cues: Sequence[Cue]) -> None:
        super().__init__()
        self._cues = deque(sorted(cues, key=lambda c: c.t))
        self.answers: list[tuple[Cue, LocalAnswer]] = []

    @property
    def pending(self) -> bool:
        return bool(self._cues) or super().pending

    def left(self) -> list[Cue]:
        """The cues not taken yet (after the last step of a replay: never applied)."""
        return list(self._cues)

    def take(self, t: float | None = None) -> list[LocalRequest]:
        out = super().take(t)
        cues = self._cues
        while cues and (t is None or cues[0].t <= t):
            out.append(_CueRequest(cues.popleft(), self))
        return out


class _CueRequest(LocalRequest):
    """A cue as the stepping core takes a local request; its answer goes to the schedule."""

    def __init__(self, cue: Cue, schedule: ResetSchedule) -> None:
        super().__init__(cue.variables, cue)
        self.cue, self.schedule = cue, schedule

    def reply(self, answer: LocalAnswer) -> None:
        super().reply(answer)
        self.schedule.answers.append((self.cue, answer))
