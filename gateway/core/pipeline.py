"""Frames in, one voter bank step, frames out: the part of the gateway that has no clock.

The stepping core (``gateway.core.stepper``) drives a :class:`Pipeline` for the live
loop, log replay and the tests alike: ``feed(frame, t)`` for every received
frame, ``ready(t)`` in frame-triggered mode, ``step(t)`` once per cycle. ``t``
is always the caller's clock (monotonic live, the log's time in replay), never
``msg.timestamp``: on socketcan that is the kernel's wall-clock receive time,
which cannot be compared with a monotonic clock.

Per frame: one dict lookup by (id, id type), the decode of the signals the frame
feeds (:func:`gateway.canbus.codec.values_decoder`) and their writes into the sample
table by lane index; the route of every input id is built once here. Nothing
the bus delivers can raise out of :meth:`feed`: bad frames are counted in
:class:`PipelineStats` and leave the sensor's previous sample in place (it then
ages into its timeout, i.e. a missing sample).

Sensor timeout: at ``step(t)`` a lane whose newest accepted frame is older than
its ``timeout_s`` (``t - t_last > timeout_s``), or that never sent one, has
input validity 0 for the cycle. A validity carried by a message of its own (or by
another multiplexer page) ages on its own: older than the lane's ``timeout_s``,
it counts as 0. A lane without a validity signal is valid whenever its value is
fresh. In a multiplexed message a signal is taken from the frames whose
multiplexer selects it; the others leave it as it was.

Reset: a Reset source's frames go through :class:`gateway.core.reset.ResetGate`
(edges, rate limit, inhibit conditions): an accepted Reset sets Reset for the
next step of the variables it is a source of, and every decision becomes a
``reset`` event at that step, ``applied`` or ``refused``, its detail the
source and the reason. The local source (``quadvote reset``) is decided by
:meth:`Pipeline.local_reset` at a step, by the same gate, and applied in it.

Fault events: each step's :class:`VoterOutput` is compared with the previous
one (the first with the power-on state: all valid, no fault) and every change
becomes a :class:`FaultEvent`.
"""

from __future__ import annotations

import dataclasses
import math
from array import array
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from operator import attrgetter
from typing import Any, NamedTuple

import can
import numpy as np
from can.typechecking import CanFilter
from cantools.database.can import Database

from gateway.canbus import codec
from gateway.canbus.check import require_valid
from gateway.canbus.dbc import find_message, frame_key
from gateway.canbus.e2e import REASONS, E2EChecker, E2EProtector, Reason
from gateway.canbus.e2e_profile import e2e_profile, uses_e2e
from gateway.core.reset import LocalAnswer, ResetDecision, ResetGate
from gateway.errors import ConfigError
from gateway.files.config import E2EConfig, GatewayConfig
from gateway.voter.roles import EVENT_ROLES, VALIDITY_EVENTS

#: linux/can/error.h: error class bits in the arbitration id of an error frame
CAN_ERR_BUSOFF = 0x00000040
CAN_ERR_RESTARTED = 0x00000100

#: the roles whose changes are fault events (the VoterOutput attribute is the event kind):
#: those of each lane, then those of a variable, in the order of the role table
LANE_EVENTS = tuple(r for r in EVENT_ROLES if r.lanes)
VARIABLE_EVENTS = tuple(r for r in EVENT_ROLES if not r.lanes)


@dataclass(frozen=True)
class FaultEvent:
    """A fault declared or cleared, a validity lost or restored, or a Reset applied."""

    t: float  # the caller's clock at the step
    variable: str
    signal: int | None  # 1..4, None for per-variable kinds
    kind: str  # a role with events (valid, miscompare, ... split_confirmed), or reset
    state: str  # the role's event states (declared/cleared, lost/restored); applied or
    #             refused for reset
    detail: str = ""  # reset: the source, and the reason of a refusal


@dataclass
class PipelineStats:
    """Counters since start (never reset by the pipeline; the status frame reports them)."""

    frames: int = 0  # every frame fed
    accepted: int = 0  # decoded into a sample or a Reset
    unknown_id: int = 0
    bad_length: int = 0
    undecodable: int = 0
    remote: int = 0
    error_frames: int = 0
    bus_off: int = 0  # bus-off reports seen
    restarted: int = 0  # controller restarts after bus-off seen
    steps: int = 0
    timeouts: int = 0  # lane-cycles voted as input validity 0 because of a timeout
    resets: int = 0  # steps with Reset applied to at least one variable
    resets_refused: int = (
        0  # Reset requests refused by the policy (gateway.core.reset), all of them
    )
    e2e_failures: int = 0  # frames of E2E-protected inputs that failed their check
    out_of_range_encode: int = 0  # output values clamped into their signal (or NaN replaced)

    @property
    def rejected(self) -> int:
        """Frames of ours that could not be used: wrong length, undecodable, remote."""
        return self.bad_length + self.undecodable + self.remote

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class BankInputs(NamedTuple):
    """One cycle's inputs of the pipeline's bank, one row per variable (config order)."""

    values: np.ndarray  # (V, 4) float: the newest sample of each lane
    valid: np.ndarray  # (V, 4) bool: its validity, 0 for a lane timed out
    reset: np.ndarray  # (V,) bool: Reset applied this step


@dataclass(frozen=True)
class StepResult:
    output: Any  # gateway.voter.VoterOutput
    frames: list[can.Message]
    events: list[FaultEvent]
    reset: np.ndarray  # (V,) bool: Reset applied this step


@dataclass(frozen=True)
class _Route:
    """What one input frame id feeds. ``decode`` turns a payload into the values of the
    signals in ``fields`` (None for one a multiplexed frame does not carry); the rest
    refers to those by their index in ``fields``, and to lanes by ``4 * variable + lane``
    (the flat index of the sample table)."""

    message: Any  # cantools Message
    length: int
    fields: tuple[str, ...]  # the signals decoded
    decode: Callable[[bytes | bytearray], Sequence[Any]]  # payload -> values of ``fields``
    fast: bool  # decode is the fast path (gateway.canbus._fastpath.signal_unpacker)
    values: tuple[tuple[int, int], ...]  # (lane, field of its value)
    validities: tuple[tuple[int, int, frozenset[int]], ...]  # (lane, field, valid raws)
    resets: tuple[tuple[str, int, tuple[int, ...]], ...]  # (signal, field, variables)
    conditions: tuple[tuple[int, int], ...] = ()  # (field, reset_policy.allow_when index)
    e2e: E2EChecker | None = None  # the frame's E2E check (one sender: one checker)
    e2e_counter: int | None = None  # profile 0: the field of the alive counter


class Pipeline:
    """Decode -> sample table -> one bank step -> encode, plus timeouts and fault events."""

    def __init__(self, config: GatewayConfig, db: Database, bank: Any | None = None) -> None:
        from gateway.voter import VoterBank

        self.report = require_valid(config, db)  # a Pipeline never runs on a bad config
        self.config = config
        self.db = db
        n = len(config.variables)
        if bank is None:
            bank = VoterBank([v.params for v in config.variables])
        elif bank.lanes != n:
            raise ConfigError(
                f"{config.source}: the voter bank has {bank.lanes} lanes for {n} variables"
            )
        self.bank = bank
        self.stats = PipelineStats()
        self.names = tuple(v.name for v in config.variables)

        # sample table: newest accepted sample of each lane; each (n, 4) array is a view
        # of a flat array.array that feed() writes by lane index 4 * variable + lane (an
        # item write costs half of a numpy one; the step reads the arrays, no copy between)
        self._values_buf = array("d", [math.nan] * (4 * n))
        self._validity_buf = array("B", bytes(4 * n))
        self._t_last_buf = array("d", [-math.inf] * (4 * n))
        self._t_valid_buf = array("d", [-math.inf] * (4 * n))
        self._fresh_buf = array("B", bytes(4 * n))
        self.values = np.frombuffer(self._values_buf, dtype=np.float64).reshape(n, 4)
        self.validity = np.frombuffer(self._validity_buf, dtype=np.bool_).reshape(n, 4)
        self.t_last = np.frombuffer(self._t_last_buf, dtype=np.float64).reshape(n, 4)
        self.t_valid = np.frombuffer(self._t_valid_buf, dtype=np.float64).reshape(n, 4)
        self.fresh = np.frombuffer(self._fresh_buf, dtype=np.bool_).reshape(n, 4)
        # the newest decoded validity of each lane; +inf (never stale) for a lane that
        # has no validity signal, which then counts as valid whenever its value is fresh
        no_validity = np.array(
            [[s.validity is None for s in v.sensors] for v in config.variables], dtype=bool
        ).reshape(n, 4)
        self.t_valid[no_validity] = np.inf
        self.validity[no_validity] = True
        self.timeout = np.array([[s.timeout_s for s in v.sensors] for v in config.variables])
        self._n_fresh = 0
        self._n_lanes = 4 * n
        # ready()'s bookkeeping, made at its first look after a step: until when each lane
        # is expected, the lanes no longer expected at the step, how many lanes are fresh
        # or no longer expected, and when the first lane still expected stops being so
        self._t_start = -math.inf  # lanes never heard are expected until then + timeout
        self._t_step = -math.inf
        self._expiry = np.full((n, 4), -math.inf)
        self._dead: np.ndarray | None = None
        self._n_dead = 0
        self._dead_list: list[bool] = []  # _dead flat, for feed()
        self._n_covered = 0
        self._alive_until = math.inf
        self._exact = False  # _alive_until is the earliest expiry, not a bound below it
        self._none_dead = np.zeros((n, 4), dtype=bool)
        self._timeout_min = float(self.timeout.min())
        self._reset_next = np.zeros(n, dtype=bool)
        self.reset_gate = ResetGate(config.reset_policy, n, require_e2e=uses_e2e(config))
        # E2E: per lane, the newest frame's verdict (a Reason), the verdict at the last
        # step (for the events) and the counts per reason since start
        self.e2e_verdict = np.zeros((n, 4), dtype=np.int8)
        self._e2e_prev = np.zeros((n, 4), dtype=np.int8)
        self.e2e_counts = np.zeros((n, 4, len(Reason)), dtype=np.int64)
        self._e2e_verdict_flat = self.e2e_verdict.reshape(-1)  # views, by lane index
        self._e2e_counts_flat = self.e2e_counts.reshape(4 * n, len(Reason))
        self._reset_decisions: list[ResetDecision] = []  # decided since the last step
        self.bus_off = False  # the controller reported bus-off and has not recovered
        self._bus_off_seen = False  # ... at some point since the last status frame

        self._routes = self._build_routes()
        self._protectors = self._build_protectors()
        self._routes_protected = any(r.e2e is not None and r.values for r in self._routes.values())
        self._outputs = codec.OutputEncoder(config, db)
        #: the heartbeat's and the health frame's encoders, those the config names
        self._status = [codec.StatusEncoder(config, db, st) for st in config.status_messages]
        e2e_status = config.e2e_status
        self._e2e_status = (
            codec.E2EStatusEncoder(config, db)
            if e2e_status is not None and find_message(db, e2e_status.message) is not None
            else None
        )
        self._prev_all, self._prev = _initial_output(n)
        self._cur_all = np.empty_like(self._prev_all)
        self._cur_signals = self._cur_all[:, : 4 * len(LANE_EVENTS)]
        self._last_output: Any = None
        #: the inputs the newest :meth:`step` voted
        self.last_inputs: BankInputs | None = None

    # -- construction ------------------------------------------------------------
    def _build_routes(self) -> dict[int, _Route]:
        values: dict[int, list[tuple[int, str]]] = {}
        validities: dict[int, list[tuple[int, str, frozenset[int]]]] = {}
        resets: dict[int, dict[str, list[int]]] = {}
        conditions: dict[int, list[tuple[str, int]]] = {}
        messages: dict[int, Any] = {}
        protected: dict[int, E2EConfig] = {}

        def route(name: str) -> int:
            msg = self.db.get_message_by_name(name)
            key = frame_key(msg.frame_id, msg.is_extended_frame)
            messages[key] = msg
            return key

        for v, var in enumerate(self.config.variables):
            for i, sensor in enumerate(var.sensors):
                key = route(sensor.message)
                values.setdefault(key, []).append((4 * v + i, sensor.value))
                if sensor.e2e is not None:
                    protected[key] = sensor.e2e
                ref = sensor.validity
                if ref is not None:
                    ok = frozenset(sensor.valid_values)
                    validities.setdefault(route(ref.message), []).append(
                        (4 * v + i, ref.signal, ok)
                    )
            for r in var.reset:
                key = route(r.message)
                resets.setdefault(key, {}).setdefault(r.signal, []).append(v)
                if r.e2e is not None:
                    protected[key] = r.e2e
        for c, cond in enumerate(self.config.reset_policy.allow_when):
            conditions.setdefault(route(cond.message), []).append((cond.signal, c))
        routes = {}
        for key, msg in messages.items():
            checker, counter = None, None
            if key in protected:
                spec = protected[key]
                profile, problems = e2e_profile(spec, msg)
                if profile is None:  # require_valid has refused it already
                    raise ConfigError(f"{self.config.source}: {problems[0][0]}: {problems[0][1]}")
                checker = E2EChecker(profile, msg.length)
                counter = spec.counter if profile.profile == 0 else None
            # every signal this id feeds, once each, in a fixed order
            fields: dict[str, int] = {}
            for name in (
                *(name for _, name in values.get(key, ())),
                *(name for _, name, _ok in validities.get(key, ())),
                *(name for name, _ in conditions.get(key, ())),
                *resets.get(key, {}),
                *((counter,) if counter is not None else ()),
            ):
                fields.setdefault(name, len(fields))
            decode, fast = codec.values_decoder(msg, tuple(fields))
            routes[key] = _Route(
                message=msg,
                length=msg.length,
                fields=tuple(fields),
                decode=decode,
                fast=fast,
                values=tuple((j, fields[name]) for j, name in values.get(key, ())),
                validities=tuple((j, fields[name], ok) for j, name, ok in validities.get(key, ())),
                resets=tuple((s, fields[s], tuple(vs)) for s, vs in resets.get(key, {}).items()),
                conditions=tuple((fields[name], c) for name, c in conditions.get(key, ())),
                e2e=checker,
                e2e_counter=fields[counter] if counter is not None else None,
            )
        return routes

    @property
    def decode_paths(self) -> dict[str, str]:
        """Input message name -> how its frames are decoded: ``fast`` (the shortcut of
        :func:`gateway.canbus.codec.values_decoder`) or ``cantools``."""
        return {r.message.name: "fast" if r.fast else "cantools" for r in self._routes.values()}

    def _build_protectors(self) -> dict[int, E2EProtector]:
        """Output frame id -> the protector of a variable whose output has ``e2e``."""
        out = {}
        for var in self.config.variables:
            spec = var.output.e2e
            if spec is None:
                continue
            msg = self.db.get_message_by_name(var.output.message)
            profile, problems = e2e_profile(spec, msg)
            if profile is None:
                raise ConfigError(f"{self.config.source}: {problems[0][0]}: {problems[0][1]}")
            out[msg.frame_id] = E2EProtector(profile, msg.length)
        return out

    def can_filters(self) -> list[CanFilter]:
        """python-can filters for every input and Reset id: on socketcan the kernel drops every
        other frame, instead of Python paying a receive and a lookup for each.

        On socketcan error frames still arrive (they follow the error mask, not these
        filters); interfaces that filter in Python (``virtual``) drop them too.
        """
        out: list[CanFilter] = []
        for route in self._routes.values():
            m = route.message
            ext = m.is_extended_frame
            out.append(
                {"can_id": m.frame_id, "can_mask": 0x1FFFFFFF if ext else 0x7FF, "extended": ext}
            )
        return out

    # -- frames in ----------------------------------------------------------------
    def feed(self, msg: can.Message, t: float) -> None:
        """Take one received frame; never raises for anything the bus can deliver."""
        st = self.stats
        st.frames += 1
        if msg.is_error_frame:
            st.error_frames += 1
            err = msg.arbitration_id
            if err & CAN_ERR_BUSOFF:
                st.bus_off += 1
                self.bus_off = self._bus_off_seen = True
            if err & CAN_ERR_RESTARTED:
                st.restarted += 1
                self.bus_off = False
            return
        if msg.is_remote_frame:
            st.remote += 1
            return
        route = self._routes.get(
            msg.arbitration_id | 0x80000000 if msg.is_extended_id else msg.arbitration_id
        )
        if route is None:
            st.unknown_id += 1
            return
        data = msg.data
        if data is None or len(data) != route.length:
            st.bad_length += 1
            return
        try:
            decoded = route.decode(data)
        except Exception:  # cantools raises DecodeError, ValueError, bitstruct errors...
            st.undecodable += 1
            return
        st.accepted += 1
        self.bus_off = False  # frames arrive: the controller is bus-on
        verdict: str | None = None
        reason = 0
        e2e = route.e2e
        if e2e is not None:
            if route.e2e_counter is not None:
                counter = decoded[route.e2e_counter]
                reason = e2e.check_counter(int(counter if counter is not None else -1))
            else:
                reason = e2e.check(data)
            verdict = REASONS[reason]
            if reason:
                st.e2e_failures += 1
        # None: a multiplexed message carries only the signals its multiplexer selects
        values, t_last, fresh = self._values_buf, self._t_last_buf, self._fresh_buf
        for j, k in route.values:
            x = decoded[k]
            if x is None:
                continue
            values[j] = x
            if e2e is not None:  # a failed check: this sample is invalid (step)
                self._e2e_verdict_flat[j] = reason
                self._e2e_counts_flat[j, reason] += 1
            t_last[j] = t
            if not fresh[j]:
                fresh[j] = True
                self._n_fresh += 1
                if self._dead is not None and (self._n_dead == 0 or not self._dead_list[j]):
                    self._n_covered += 1
        if route.validities:
            validity, t_valid = self._validity_buf, self._t_valid_buf
            for j, k, ok in route.validities:
                q = decoded[k]
                if q is None:
                    continue
                validity[j] = q in ok
                t_valid[j] = t
        for k, c in route.conditions:
            q = decoded[k]
            if q is not None:
                self.reset_gate.condition(c, q, t)
        for signal, k, variables in route.resets:
            level = decoded[k]
            if level is None:
                continue
            decided = self.reset_gate.level(
                f"{route.message.name}.{signal}", level, variables, t, verdict
            )
            if decided:
                self._decide(decided)
            self.stats.resets_refused = self.reset_gate.refused  # the coalesced ones too

    def _decide(self, decided: list[ResetDecision]) -> None:
        for d in decided:
            if d.accepted:
                self._reset_next[d.variable] = True
        self.stats.resets_refused = self.reset_gate.refused
        self._reset_decisions.extend(decided)

    def local_reset(
        self,
        variables: Sequence[str] | None,
        source: str,
        t: float,
        quiet_as: str | None = None,
    ) -> LocalAnswer:
        """A local Reset request (``quadvote reset``), decided at ``t`` by the Reset gate.

        Called by the stepping core right before the step at ``t``, so that an accepted
        Reset is applied in that very step. ``variables`` None: every variable the
        local source may reset (``reset_policy.local.variables``, default all). A name
        that is no variable makes the whole request an error: nothing is reset. A
        variable the local source may not reset is refused, and recorded as such.
        """
        policy = self.config.reset_policy.local
        names = self.names
        if not policy.enabled:
            return LocalAnswer(t, error=f"{policy.key} is off in the running config")
        if variables is None:
            chosen = list(policy.variables or names)
        else:
            unknown = [n for n in variables if n not in names]
            if unknown:
                return LocalAnswer(
                    t, error=f"no variable {unknown[0]!r} (variables: {', '.join(names)})"
                )
            chosen = list(dict.fromkeys(variables))
        allowed = policy.variables
        gate = self.reset_gate
        decided: list[ResetDecision] = []
        barred = [names.index(n) for n in chosen if allowed is not None and n not in allowed]
        if barred:
            listed = ", ".join(allowed or ())
            reason = f"not from the local source ({policy.key}.variables: {listed})"
            decided += gate.refuse(source, barred, t, "local", reason, quiet_as)
        ok = [names.index(n) for n in chosen if allowed is None or n in allowed]
        decided += gate.decide(source, ok, t, quiet_as)
        self._decide([d for d in decided if d.recorded])
        by_variable = {d.variable: d for d in decided}
        return LocalAnswer(
            t,
            tuple(
                (n, by_variable[names.index(n)].accepted, by_variable[names.index(n)].reason)
                for n in chosen
            ),
        )

    def expect_from(self, t: float) -> None:
        """From ``t`` on, a lane never heard is expected by :meth:`ready` for its timeout,
        as if it had sent at ``t``: at start-up the first frame of a burst does not step
        alone (which would vote the burst's other frames one cycle late, every cycle)."""
        self._t_start = t
        self._dead = None

    def ready(self, t: float) -> bool:
        """Frame-triggered mode: every lane still expected has a sample newer than the last
        step. A lane is expected until its newest sample is older than its timeout (never
        heard: until the timeout after :meth:`expect_from`).

        False while nothing fresh has arrived (then the timer fallback steps). Asked
        after every frame, so it answers from counters in all but one case: a lane
        expected at the last step that has not sent since may have timed out by ``t``
        (``t`` not before the last step).
        """
        if self._n_fresh == 0:
            return False
        if self._n_fresh == self._n_lanes:
            return True
        if self._dead is None:
            self._look()
        if self._n_covered == self._n_lanes:
            return True  # every lane is fresh or was no longer expected at the step
        if t <= self._alive_until:
            return False  # a lane expected at the step, not fresh, is expected still
        if not self._exact:  # past step()'s cheap bound: count exactly, then decide
            self._look()
            if self._n_covered == self._n_lanes:
                return True
            if t <= self._alive_until:
                return False
        return not bool((~self.fresh & (t <= self._expiry)).any())

    def _look(self) -> None:
        """ready()'s exact bookkeeping of what the last step left (a few numpy calls)."""
        never = np.isneginf(self.t_last)
        self._expiry = np.where(never, self._t_start, self.t_last) + self.timeout
        self._dead = dead = self._expiry < self._t_step
        self._n_dead = int(np.count_nonzero(dead))
        self._dead_list = dead.ravel().tolist()
        self._n_covered = int(np.count_nonzero(self.fresh | dead))
        expected = self._expiry[~dead]
        self._alive_until = float(expected.min()) if expected.size else math.inf
        self._exact = True

    # -- the cycle ------------------------------------------------------------------
    def _valid_at(self, t: float) -> np.ndarray:
        """The input validities at ``t``: decoded 1, the value fresh, the validity fresh."""
        alive = (t - self.t_last) <= self.timeout
        alive &= (t - self.t_valid) <= self.timeout
        return self.validity & alive

    def inputs(self, t: float) -> BankInputs:
        """This cycle's bank inputs from the newest samples, and the cycle consumed.

        The first half of :meth:`step`: a lane whose value or validity is older than
        its timeout is validity 0, a pending Reset is taken, the samples stop being
        fresh and the counters count the step. A parameter sweep calls it (through the
        stepping core's ``stage``) to feed a bank of its own, wider than the config's,
        with exactly the inputs the daemon's bank would get.
        """
        # copies of the sample table; valid is validity with the timed-out lanes
        # (value or validity) removed
        valid = self._valid_at(t)
        reset = self._reset_next.copy()
        timed_out = int(np.count_nonzero(self.validity)) - int(np.count_nonzero(valid))
        if self._routes_protected:  # the newest value frame failed its E2E check: invalid
            valid &= self.e2e_verdict == 0
        # ready()'s bookkeeping for the next cycle, from counters when every lane sent since
        # the previous step and no timeout has passed since: then none timed out at this
        # step, and none can before the previous step's time plus the shortest timeout
        every_lane_sent = self._n_fresh == self._n_lanes
        if every_lane_sent and t - self._t_step <= self._timeout_min:
            self._dead, self._n_dead, self._n_covered = self._none_dead, 0, 0
            self._alive_until, self._exact = self._t_step + self._timeout_min, False
        else:
            self._dead = None
        self._t_step = t
        self.fresh.fill(False)
        self._n_fresh = 0
        self._reset_next.fill(False)
        st = self.stats
        st.steps += 1
        st.timeouts += timed_out
        if reset.any():
            st.resets += 1
        return BankInputs(self.values.copy(), valid, reset)

    def step(self, t: float) -> StepResult:
        """Step the bank once on the newest samples; encode the outputs; diff the faults."""
        self.last_inputs = inputs = self.inputs(t)  # what this step votes (the demo shows it)
        values, valid, reset = inputs
        out = self.bank.step(values, valid, reset)
        st = self.stats
        before = self._outputs.clamped
        frames = self._outputs.encode(out, reset)
        st.out_of_range_encode += self._outputs.clamped - before
        if self._protectors:
            for f in frames:
                tx = self._protectors.get(f.arbitration_id)
                if tx is not None:
                    buf = bytearray(f.data)
                    tx.protect(buf)
                    f.data = buf
        events = self._events(t, out, self._reset_decisions)
        if self._routes_protected and not np.array_equal(self.e2e_verdict, self._e2e_prev):
            events += self._e2e_events(t)
        self._reset_decisions = []
        self._last_output = out
        return StepResult(out, frames, events, reset)

    def _e2e_events(self, t: float) -> list[FaultEvent]:
        """A lane whose E2E verdict changed since the last step: ``failed`` with the reason,
        or ``passed`` with the counts per reason since start (the record keeps them)."""
        events = []
        for v, i in zip(*np.nonzero(self.e2e_verdict != self._e2e_prev), strict=True):
            reason = int(self.e2e_verdict[v, i])
            if reason:
                events.append(
                    FaultEvent(t, self.names[v], int(i) + 1, "e2e", "failed", REASONS[reason])
                )
            else:
                counts = ", ".join(
                    f"{REASONS[r]} {int(self.e2e_counts[v, i, r])}" for r in range(1, len(Reason))
                )
                events.append(FaultEvent(t, self.names[v], int(i) + 1, "e2e", "passed", counts))
        self._e2e_prev[...] = self.e2e_verdict
        return events

    def e2e_report(self) -> dict[str, dict[int, dict[str, int]]]:
        """Counts per variable, lane (1..4) and reason of the E2E-protected inputs."""
        out: dict[str, dict[int, dict[str, int]]] = {}
        for v, var in enumerate(self.config.variables):
            for i, sensor in enumerate(var.sensors):
                if sensor.e2e is not None:
                    counts = {REASONS[r]: int(self.e2e_counts[v, i, r]) for r in range(len(Reason))}
                    out.setdefault(var.name, {})[i + 1] = counts
        return out

    def _events(self, t: float, out: Any, decisions: list[ResetDecision]) -> list[FaultEvent]:
        names = self.names
        events: list[FaultEvent] = []
        for d in decisions:
            if d.accepted:
                events.append(FaultEvent(t, names[d.variable], None, "reset", "applied", d.source))
            else:
                detail = f"{d.source}: {d.reason}"
                events.append(FaultEvent(t, names[d.variable], None, "reset", "refused", detail))
        # every compared kind side by side (the layout of ``self._prev_all``): one
        # comparison for the whole step, the kinds are walked only when something changed
        cur = self._cur_all
        np.concatenate(_PER_LANE(out), axis=1, out=self._cur_signals, casting="unsafe")
        j = self._cur_signals.shape[1]
        for role in VARIABLE_EVENTS:
            cur[:, j] = getattr(out, role.name)
            j += 1
        prev_all = self._prev_all
        if cur.tobytes() == prev_all.tobytes():  # bools: 0 or 1 bytes
            return events
        prev = self._prev
        j = 0
        for role in LANE_EVENTS:
            on, off = role.events  # type: ignore[misc]
            a = cur[:, j : j + 4]
            j += 4
            changed = a != prev[role.name]
            if changed.any():
                for v, i in zip(*np.nonzero(changed), strict=True):
                    state = on if a[v, i] else off
                    events.append(FaultEvent(t, names[v], int(i) + 1, role.name, state))
        for role in VARIABLE_EVENTS:
            on, off = role.events  # type: ignore[misc]
            a = cur[:, j]
            j += 1
            changed = a != prev[role.name]
            if changed.any():
                for v in np.flatnonzero(changed).tolist():
                    state = on if a[v] else off
                    events.append(FaultEvent(t, names[v], None, role.name, state))
        prev_all[...] = cur  # the views in self._prev follow
        return events

    # -- status -----------------------------------------------------------------------
    def status_values(self, counters: Mapping[str, int] | None = None) -> dict[str, int]:
        """The status frame's values: the pipeline's own, overridden by the caller's counters.

        Roles (config.STATUS_ROLES): cycles, overruns, late_cycles, bus_errors,
        frames_rejected, tx_errors, bus_off, mode, min_quality, missed_deadlines,
        record_dropped (the last two, and overruns and late cycles, come from the caller).
        """
        st = self.stats
        out = self._last_output
        values = {
            "cycles": st.steps,
            "bus_errors": st.error_frames,
            "frames_rejected": st.rejected,
            # held until a status frame has carried it: the next good frame clears
            # bus_off, and a bench must still see that it happened
            "bus_off": int(self.bus_off or self._bus_off_seen),
            "bus_off_count": st.bus_off,
            "mode": int(self.config.mode == "frame"),
            "min_quality": int(np.min(out.quality)) if out is not None else 0,
            "e2e_failures": st.e2e_failures,
        }
        if counters:
            values.update(counters)
        return values

    def status_frames(self, counters: Mapping[str, int] | None = None) -> list[can.Message]:
        """The status frames, from one set of values: the heartbeat, then the health frame
        (those the config names; none when it names no status message)."""
        if not self._status:
            return []
        values = self.status_values(counters)
        frames = [enc.encode(values) for enc in self._status]
        self._bus_off_seen = False
        return frames

    def status_frame(self, counters: Mapping[str, int] | None = None) -> can.Message | None:
        """The status/heartbeat frame alone (None when the config names no status message);
        the live loop sends :meth:`status_frames`."""
        frames = self.status_frames(counters)
        return frames[0] if frames else None

    def e2e_status_frame(self) -> can.Message | None:
        """The next page of the E2E status frame (None if the config or DBC has none): the
        newest verdict and the counts per reason of one protected sensor (docs/e2e.md)."""
        enc = self._e2e_status
        if enc is None:
            return None
        counts = self.e2e_counts
        return enc.encode(self.e2e_verdict, counts, counts.any(axis=2))

    # -- reload -------------------------------------------------------------------------
    def take_over(self, old: Pipeline) -> None:
        """Continue from ``old`` (SIGHUP reload): samples, pending resets and fault history
        of every variable with the same name and sensors; the bank state is the caller's
        business (``VoterBank.state``), as is keeping the old pipeline on a bad config.
        """
        old_index = {name: v for v, name in enumerate(old.names)}
        for v, var in enumerate(self.config.variables):
            w = old_index.get(var.name)
            if w is None or old.config.variables[w].sensors != var.sensors:
                continue
            self.values[v] = old.values[w]
            self.validity[v] = old.validity[w]
            self.t_last[v] = old.t_last[w]
            self.t_valid[v] = old.t_valid[w]
            self.fresh[v] = old.fresh[w]
            self._reset_next[v] = old._reset_next[w]
            self.reset_gate.last_accepted[v] = old.reset_gate.last_accepted[w]
            self.e2e_verdict[v] = old.e2e_verdict[w]
            self._e2e_prev[v] = old._e2e_prev[w]
            self.e2e_counts[v] = old.e2e_counts[w]
            for kind, a in old._prev.items():
                self._prev[kind][v] = a[w]
        self._n_fresh = int(np.count_nonzero(self.fresh))
        self._t_step, self._dead = old._t_step, None
        self.bus_off = old.bus_off
        # the Reset sources' levels (a source held at 1 must not act again after a reload),
        # and decisions not yet turned into events, for the variables kept
        self.reset_gate.carry_levels(old.reset_gate)
        # the output frames' rolling counter goes on: a receiver supervising it must not see
        # a reload as a jump (found on the vcan bench: it restarted at 0)
        self._outputs.counter = old._outputs.counter
        # E2E: the receivers' previous counters and the senders' next ones go on, so that a
        # reload is no counter jump for anyone
        for key, route in self._routes.items():
            was = old._routes.get(key)
            rx, old_rx = route.e2e, (was.e2e if was is not None else None)
            if rx is not None and old_rx is not None and old_rx.profile == rx.profile:
                rx.counter = old_rx.counter
                rx.counts = list(old_rx.counts)
        for frame_id, tx in self._protectors.items():
            old_tx = old._protectors.get(frame_id)
            if old_tx is not None and old_tx.profile == tx.profile:
                tx.counter = old_tx.counter
        index = {name: v for v, name in enumerate(self.names)}
        self._reset_decisions = [
            dataclasses.replace(d, variable=index[old.names[d.variable]])
            for d in old._reset_decisions
            if old.names[d.variable] in index
        ]
        self._bus_off_seen = old._bus_off_seen


#: the per-lane event roles of a VoterOutput, side by side
_PER_LANE = attrgetter(*(r.name for r in LANE_EVENTS))


def _initial_output(n: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The voter's power-on state (docs/voter.md): all valid, no fault indicated.

    One (n, 4 per lane event role + 1 per variable event role) bool array in the
    order of :data:`LANE_EVENTS` then :data:`VARIABLE_EVENTS`, and a view of it per
    role ((n, 4) or (n,)). A validity starts at 1, a fault indication at 0.
    """
    width = 4 * len(LANE_EVENTS) + len(VARIABLE_EVENTS)
    every = np.zeros((n, width), dtype=bool)
    prev: dict[str, np.ndarray] = {}
    j = 0
    for role in (*LANE_EVENTS, *VARIABLE_EVENTS):
        view = every[:, j : j + 4] if role.lanes else every[:, j]
        j += 4 if role.lanes else 1
        view[...] = role.events == VALIDITY_EVENTS
        prev[role.name] = view
    return every, prev
