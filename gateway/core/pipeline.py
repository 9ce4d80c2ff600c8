"""Frames in, one voter bank step, frames out: the part of the gateway that has no clock.

The stepping core (``gateway.core.stepper``) drives a :class:`Pipeline` for the live
loop, log replay and the tests alike: ``feed(frame, t)`` for every received
frame, ``ready(t)`` in frame-triggered mode, ``step(t)`` once per cycle. ``t``
is always the caller's clock (monotonic live, the log's time in replay), never
``msg.timestamp``: on socketcan that is the kernel's wall-clock receive time,
which cannot be compared with a monotonic clock.

The path, one module a stage:

- frames in: :mod:`gateway.core.routes` works out once what each input id feeds;
  per frame :meth:`Pipeline.feed` does one dict lookup by (id, id type), the decode
  of the signals the frame feeds (:func:`gateway.canbus.codec.values_decoder`) and
  their writes by lane index. Nothing the bus delivers can raise out of it: bad
  frames are counted in :class:`PipelineStats` (:mod:`gateway.core.stats`) and leave
  the sensor's previous sample in place (it then ages into its timeout, i.e. a
  missing sample). In a multiplexed message a signal is taken from the frames
  whose multiplexer selects it; the others leave it as it was.
- samples: :class:`gateway.core.samples.SampleTable`, the newest sample of every
  lane, its timeout and frame-triggered mode's ``ready``;
- one bank step on :meth:`Pipeline.inputs`;
- outputs: the fault events of the step (:mod:`gateway.core.events`);
- frames out: the output frames (:class:`gateway.canbus.codec.OutputEncoder`, E2E
  protected where the config says so) and the status frames.

Reset: a Reset source's frames go through :class:`gateway.core.reset.ResetGate`
(edges, rate limit, inhibit conditions): an accepted Reset sets Reset for the
next step of the variables it is a source of, and every decision becomes a
``reset`` event at that step, ``applied`` or ``refused``, its detail the
source and the reason. The local source (``quadvote reset``) is decided by
:meth:`Pipeline.local_reset` at a step, by the same gate, and applied in it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import can
import numpy as np
from can.typechecking import CanFilter
from cantools.database.can import Database

from gateway.canbus import codec
from gateway.canbus.bus_page import BusStatusEncoder
from gateway.canbus.check import require_valid
from gateway.canbus.dbc import find_message
from gateway.canbus.e2e import REASONS, Reason
from gateway.canbus.e2e_profile import uses_e2e
from gateway.core.events import FaultDiff, FaultEvent, e2e_events
from gateway.core.redundancy import BusPlan, Redundancy
from gateway.core.reset import LocalAnswer, ResetDecision, ResetGate
from gateway.core.routes import (
    CAN_ERR_BUSOFF,
    CAN_ERR_RESTARTED,
    build_protectors,
    build_routes,
)
from gateway.core.samples import SampleTable
from gateway.core.stats import PipelineStats, status_values
from gateway.errors import ConfigError
from gateway.files.config import GatewayConfig

#: the pipeline's contract (docs/architecture.md); FaultEvent and PipelineStats live
#: with the events and the counters
__all__ = ["BankInputs", "FaultEvent", "Pipeline", "PipelineStats", "StepResult"]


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


class Pipeline(SampleTable):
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
        super().__init__(config)  # the sample table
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

        self._routes = build_routes(config, db)
        self._protectors = build_protectors(config, db)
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
        #: redundant buses: acceptance and dedupe per frame (gateway.core.redundancy)
        self.redundancy = (
            Redundancy(BusPlan.of(config, db), config.period_s) if len(config.buses) > 1 else None
        )
        bus_status = config.bus_status
        self._bus_status = (
            BusStatusEncoder(config, db)
            if bus_status is not None and find_message(db, bus_status.message) is not None
            else None
        )
        #: a bus is silent (not Up in the bus status frame) after this long without a frame
        self.silent_s = max(s.timeout_s for v in config.variables for s in v.sensors)
        self._faults = FaultDiff(self.names)
        self._last_output: Any = None
        #: True: :meth:`step` leaves its frames to the caller, who encodes the outputs of many
        #: steps at once with :meth:`encode_many` (the columnar replay; never with E2E
        #: protected outputs, which :meth:`can_encode_later` refuses)
        self.encode_later = False
        #: the inputs the newest :meth:`step` voted
        self.last_inputs: BankInputs | None = None

    # -- construction ------------------------------------------------------------
    @property
    def decode_paths(self) -> dict[str, str]:
        """Input message name -> how its frames are decoded: ``fast`` (the shortcut of
        :func:`gateway.canbus.codec.values_decoder`) or ``cantools``."""
        return {r.message.name: "fast" if r.fast else "cantools" for r in self._routes.values()}

    def can_filters(self, bus: str | None = None) -> list[CanFilter]:
        """python-can filters for every input and Reset id: on socketcan the kernel drops every
        other frame, instead of Python paying a receive and a lookup for each.

        On socketcan error frames still arrive (they follow the error mask, not these
        filters); interfaces that filter in Python (``virtual``) drop them too. ``bus``:
        the ids accepted from that bus of redundant ones (its sensors' ``buses``).
        """
        out: list[CanFilter] = []
        red = self.redundancy
        accept: dict[int, int] = {}
        bit = 0
        if bus is not None and red is not None:
            accept, bit = red.plan.accept, 1 << red.index[bus]
        for key, route in self._routes.items():
            if accept.get(key, bit) & bit != bit:
                continue
            m = route.message
            ext = m.is_extended_frame
            out.append(
                {"can_id": m.frame_id, "can_mask": 0x1FFFFFFF if ext else 0x7FF, "extended": ext}
            )
        return out

    # -- frames in ----------------------------------------------------------------
    def feed(self, msg: can.Message, t: float) -> None:
        """Take one received frame; never raises for anything the bus can deliver."""
        red = self.redundancy
        if red is not None and not red.admit(msg, t):
            return  # from a bus its sensors do not name, or another bus's copy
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
        decided, answer = self.reset_gate.local(self.names, variables, source, t, quiet_as)
        if not answer.error:
            self._decide([d for d in decided if d.recorded])
        return answer

    # -- the cycle ------------------------------------------------------------------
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
        valid, timed_out = self._valid_at(t)
        reset = self._reset_next.copy()
        if self._routes_protected:  # the newest value frame failed its E2E check: invalid
            valid &= self.e2e_verdict == 0
        self._consume(t)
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
        if self.encode_later:  # the caller encodes them, many steps at once (encode_many)
            frames: list[can.Message] = []
        else:
            before = self._outputs.clamped
            frames = self._outputs.encode(out, reset)
            st.out_of_range_encode += self._outputs.clamped - before
        if self._protectors and frames:
            for f in frames:
                tx = self._protectors.get(f.arbitration_id)
                if tx is not None:
                    buf = bytearray(f.data)
                    tx.protect(buf)
                    f.data = buf
        events = self._faults.events(t, out, self._reset_decisions)
        if self._routes_protected and not np.array_equal(self.e2e_verdict, self._e2e_prev):
            events += e2e_events(t, self.names, self.e2e_verdict, self._e2e_prev, self.e2e_counts)
        self._reset_decisions = []
        self._last_output = out
        return StepResult(out, frames, events, reset)

    def can_encode_later(self) -> str | None:
        """Why the outputs cannot be encoded many steps at once (None: they can): E2E
        protected outputs (a CRC and counter per frame) or an E2E status frame."""
        if self._protectors:
            return "E2E-protected outputs"
        if self._e2e_status is not None:
            return "an E2E status frame"
        return None

    def encode_many(self, out: Any, reset: np.ndarray) -> list[np.ndarray]:
        """The output payloads of the steps :meth:`step` left to the caller (``out``: their
        outputs' fields with the steps first, ``reset`` (N, V)), counted as :meth:`step`
        counts them; one (N, length) uint8 array per variable (config order)."""
        before = self._outputs.clamped
        payloads = self._outputs.encode_many(out, reset)
        self.stats.out_of_range_encode += self._outputs.clamped - before
        return payloads

    @property
    def output_messages(self) -> list[Any]:
        """The DBC message of each variable's output frame (config order)."""
        return [p.message for p in self._outputs.plans]

    @property
    def status_encoders(self) -> list[codec.StatusEncoder]:
        """The heartbeat's and the health frame's encoders (those the config names)."""
        return list(self._status)

    def e2e_report(self) -> dict[str, dict[int, dict[str, int]]]:
        """Counts per variable, lane (1..4) and reason of the E2E-protected inputs."""
        out: dict[str, dict[int, dict[str, int]]] = {}
        for v, var in enumerate(self.config.variables):
            for i, sensor in enumerate(var.sensors):
                if sensor.e2e is not None:
                    counts = {REASONS[r]: int(self.e2e_counts[v, i, r]) for r in range(len(Reason))}
                    out.setdefault(var.name, {})[i + 1] = counts
        return out

    # -- status -----------------------------------------------------------------------
    def status_values(self, counters: Mapping[str, int] | None = None) -> dict[str, int]:
        """The status frame's values: the pipeline's own, overridden by the caller's counters.

        Roles (config.STATUS_ROLES): cycles, overruns, late_cycles, bus_errors,
        frames_rejected, tx_errors, bus_off, mode, min_quality, missed_deadlines,
        record_dropped (the last two, and overruns and late cycles, come from the caller).
        """
        # bus_off held until a status frame has carried it: the next good frame clears
        # bus_off, and a bench must still see that it happened
        return status_values(
            self.stats,
            self.bus_off or self._bus_off_seen,
            self.config.mode == "frame",
            self._last_output,
            counters,
        )

    def status_frames(self, counters: Mapping[str, int] | None = None) -> list[can.Message]:
        """The status frames, from one set of values: the heartbeat, then the health frame
        (those the config names; none when it names no status message)."""
        values = self.status_sent(counters)
        return [] if values is None else [enc.encode(values) for enc in self._status]

    def status_sent(self, counters: Mapping[str, int] | None = None) -> dict[str, int] | None:
        """The values of the status frames sent now (None: the config names no status
        message), as :meth:`status_frames` takes them: their sending ends the bus-off held
        for them. The columnar replay encodes them later, many at once."""
        if not self._status:
            return None
        values = self.status_values(counters)
        self._bus_off_seen = False
        return values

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

    def bus_values(
        self, t: float, live: Sequence[Mapping[str, int]] | None = None
    ) -> list[dict[str, int]]:
        """Each bus's health at ``t`` (the bus status frame's fields: gateway.canbus.bus_page),
        from the frames fed; ``live[bus]`` (the live loop's: disconnects, receive errors, up)
        completes them."""
        red = self.redundancy
        if red is None:  # one bus: what the pipeline counted
            st = self.stats
            counts = [{"frames": st.frames, "error_frames": st.error_frames,
                       "bus_off": st.bus_off, "bus_off_now": int(self.bus_off)}]  # fmt: skip
            last = [float(self.t_last.max())]  # the newest sample (no per-frame stamp)
        else:
            counts = [c.as_dict() for c in red.counts]
            last = [c.last_t for c in red.counts]
        out = []
        for i, c in enumerate(counts):
            silent = t - last[i]
            more = dict(live[i]) if live is not None else {}
            values = {
                "frames": c["frames"],
                "bus_off": c["bus_off"],
                "bus_off_now": c["bus_off_now"],
                "errors": c["error_frames"] + more.pop("recv_errors", 0),
                "silent_ms": int(silent * 1000) if silent < 1e6 else 1 << 30,
                "up": int(silent <= self.silent_s),
                "disconnects": 0,
            }
            values.update(more)
            out.append(values)
        return out

    def bus_status_frame(
        self, t: float, live: Sequence[Mapping[str, int]] | None = None
    ) -> can.Message | None:
        """The next page of the bus status frame (None if the config or DBC has none)."""
        enc = self._bus_status
        return None if enc is None else enc.encode(self.bus_values(t, live))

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
            for kind, a in old._faults.prev.items():
                self._faults.prev[kind][v] = a[w]
        self._n_fresh = int(np.count_nonzero(self.fresh))
        self._t_step, self._dead = old._t_step, None
        # the counters count since start (docs/config.md), not since the last reload: the
        # status and health frames must never see a reload as counters going back
        self.stats = dataclasses.replace(old.stats)
        self.reset_gate.refused = old.reset_gate.refused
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
        if self.redundancy is not None and old.redundancy is not None:
            self.redundancy.take_over(old.redundancy)
