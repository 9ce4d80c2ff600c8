"""The checks of what quadvote reads: each lane's value and validity, the Reset inputs.

A value signal whose bit width cannot hold the voter's range limits is an error,
one whose DBC ``[min|max]`` does not cover them a warning. A validity signal must
be an unscaled integer that can take its ``valid_values`` (a value table that
seems to say the opposite is a warning). A timeout shorter than the message's
cycle, or longer than :data:`TIMEOUT_WARN_CYCLES` cycles, is a warning; a signal
two lanes read is an error unless it is a validity shared on purpose. Reset
sources and ``reset_policy.allow_when`` conditions are input frames too.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from cantools.database.can import Message, Signal

from gateway.canbus.check_base import CheckerBase
from gateway.canbus.dbc import is_integer_signal, physical_limits, width_limits
from gateway.canbus.e2e_profile import uses_e2e
from gateway.files.config import SensorConfig, SignalRef, VariableConfig

#: a timeout longer than this many cycles delays the detection of a dead sensor
TIMEOUT_WARN_CYCLES = 10
#: words in a value-table name that mean a bad value, and words that mean a good one
_BAD_WORDS = re.compile(
    r"invalid|fault|error|err\b|fail|bad|not|init|sna|unavail|implaus|defect|no_", re.I
)
_GOOD_WORDS = re.compile(r"valid|\bok\b|good|normal|plausible", re.I)


@dataclass
class _Use:
    """A signal a variable's sensors read, for the check of signals used twice."""

    key: str  # config key path (variables[0].sensors[1].value)
    role: str  # value or validity
    shared: bool  # a validity the config shares on purpose


class InputChecks(CheckerBase):
    """The sensors of each variable (values, validities, timeouts) and the Reset inputs."""

    def sensor_checks(self, var: VariableConfig) -> None:
        """Each lane's value and validity signals, their timeouts, and signals used twice."""
        uses: dict[tuple[str, str], list[_Use]] = {}
        for i, sensor in enumerate(var.sensors):
            k = sensor.key
            msg = self.message(f"{k}.message", sensor.message)
            vsig = self.signal(f"{k}.value", msg, sensor.value, "write message: {other}")
            if msg is None:
                continue
            self.note_input(msg, k)
            if sensor.e2e is not None:
                self.e2e(sensor.e2e, msg)
            self.timeouts(k, i, msg, sensor.timeout_s, "lane")
            if vsig is not None:
                p = var.params
                self.value_signal(f"{k}.value", vsig, p.range.lower, p.range.upper, var.name)
                uses.setdefault((msg.name, vsig.name), []).append(
                    _Use(f"{k}.value", "value", False)
                )
            qsig = self.validity_signal(sensor, msg, i)
            if qsig is not None and sensor.validity is not None:
                key = (sensor.validity.message, qsig.name)
                uses.setdefault(key, []).append(
                    _Use(sensor.validity.key, "validity", sensor.validity.shared)
                )
        self.used_twice(uses)
        self.reset_sources(var.reset)

    def validity_signal(self, sensor: SensorConfig, vmsg: Message, lane: int) -> Signal | None:
        ref = sensor.validity
        if ref is None:
            return None
        if ref.mapping:
            msg = self.message(f"{ref.key}.message", ref.message)
            qsig = self.signal(f"{ref.key}.signal", msg, ref.signal)
            if msg is None:
                return None
            if msg is not vmsg:
                self.note_input(msg, ref.key)
                self.timeouts(ref.key, lane, msg, sensor.timeout_s, "validity of lane")
        else:
            hint = "write validity: {{message: {other}, signal: {name}}}"
            qsig = self.signal(ref.key, vmsg, ref.signal, hint)
        if qsig is None:
            return None
        key = ref.key if not ref.mapping else f"{ref.key}.signal"
        if not is_integer_signal(qsig):
            self.report.error(
                key,
                f"signal {qsig.name} must be an unscaled integer (valid_values compares its "
                f"raw value)",
            )
            return qsig
        lo, hi = physical_limits(qsig)
        bad = [v for v in sensor.valid_values if not lo <= v <= hi]
        if bad:
            self.report.error(
                f"{sensor.key}.valid_values",
                f"signal {qsig.name} ({lo:g}..{hi:g}) can never be {bad[0]}",
            )
        elif qsig.length > 1 and sensor.valid_values == (1,) and not qsig.choices:
            self.report.warn(
                key,
                f"signal {qsig.name} has {qsig.length} bits; only 1 means valid "
                f"(set valid_values to change that)",
            )
        self.polarity(sensor, qsig, key)
        return qsig

    def polarity(self, sensor: SensorConfig, qsig: Signal, key: str) -> None:
        """A value table that calls a valid value bad (or leaves a good one out) is a warning."""
        if not qsig.choices:
            return
        for raw, label in qsig.choices.items():
            name = str(label)
            ok = int(raw) in sensor.valid_values
            if ok and _BAD_WORDS.search(name):
                why = f"counts {int(raw)} ({name!r}) as valid"
            elif not ok and _GOOD_WORDS.search(name) and not _BAD_WORDS.search(name):
                why = f"counts {int(raw)} ({name!r}) as invalid"
            else:
                continue
            self.report.warn(
                key,
                f"valid_values {list(sensor.valid_values)} {why} in signal {qsig.name}'s value "
                f"table: valid_values lists the raw values that mean valid; is the polarity right?",
            )
            return

    def timeouts(self, key: str, lane: int, msg: Message, timeout: float, what: str) -> None:
        """``what``: "lane" for the value's message, else the message of a lane's validity."""
        cycle = msg.cycle_time
        if cycle and cycle / 1000.0 > timeout:
            subject = f"lane {lane + 1}" if what == "lane" else f"the validity of lane {lane + 1}"
            self.report.warn(
                f"{key}.timeout_s" if what == "lane" else key,
                f"{msg.name} is sent every {cycle} ms (GenMsgCycleTime) but times out "
                f"after {timeout * 1000:g} ms: {subject} will be invalid between frames",
            )
        if what == "lane" and timeout > TIMEOUT_WARN_CYCLES * self.config.period_s * (1 + 1e-9):
            self.report.warn(
                f"{key}.timeout_s",
                f"{timeout:g} s is more than {TIMEOUT_WARN_CYCLES} cycles: "
                f"a dead sensor is voted on its last value that long",
            )

    def used_twice(self, uses: dict[tuple[str, str], list[_Use]]) -> None:
        """A signal read by two lanes is a mistake, unless it is a validity shared on purpose."""
        for (message, signal), found in uses.items():
            if len(found) < 2:
                if found[0].shared:
                    self.report.warn(
                        found[0].key,
                        f"shared: true, but no other lane of this variable reads "
                        f"{message}.{signal}",
                    )
                continue
            first = found[0]
            for use in found[1:]:
                if use.role == first.role == "validity" and use.shared and first.shared:
                    continue
                text = f"signal {message}.{signal} is also {first.key}"
                if use.role == first.role == "validity":
                    text += (
                        f"; if one signal serves several lanes, say so in each: "
                        f"validity: {{message: {message}, signal: {signal}, shared: true}}"
                    )
                self.report.error(use.key, text)

    def value_signal(self, key: str, sig: Signal, lower: float, upper: float, var: str) -> None:
        wlo, whi = width_limits(sig)
        if lower < wlo or upper > whi:
            self.report.error(
                key,
                f"signal {sig.name} can carry {wlo:g}..{whi:g} only; the voter's range limits "
                f"of {var} are {lower:g}..{upper:g}",
            )
            return
        lo, hi = physical_limits(sig)
        if lower < lo or upper > hi:
            self.report.warn(
                key,
                f"signal {sig.name} is specified [{lo:g}|{hi:g}] in the DBC, narrower than the "
                f"voter's range limits {lower:g}..{upper:g}",
            )
        if sig.length == 1:
            self.report.warn(key, f"signal {sig.name} is a single bit: is it really the value?")

    def reset_sources(self, refs: Sequence[SignalRef]) -> None:
        for ref in refs:
            msg = self.message(f"{ref.key}.message", ref.message, ours=True)
            sig = self.signal(f"{ref.key}.signal", msg, ref.signal)
            if msg is None:
                continue
            self.note_input(msg, ref.key)
            self.frame_id(f"{ref.key}.frame_id", msg, ref.frame_id)
            if sig is not None and not is_integer_signal(sig):
                self.report.error(f"{ref.key}.signal", f"signal {sig.name} must be an integer")
            if ref.e2e is not None:
                self.e2e(ref.e2e, msg)
            elif uses_e2e(self.config) and ref.key not in self._unprotected:
                self._unprotected.add(ref.key)
                self.report.error(
                    ref.key,
                    f"the Reset source {msg.name} is not E2E-protected while inputs are: "
                    "every Reset from it would be refused (give it e2e:)",
                )

    def reset_conditions(self) -> None:
        """``reset_policy.allow_when``: integer signals of input frames, values they can take."""
        for cond in self.config.reset_policy.allow_when:
            msg = self.message(f"{cond.key}.message", cond.message)
            sig = self.signal(f"{cond.key}.signal", msg, cond.signal)
            if msg is None:
                continue
            self.note_input(msg, cond.key)
            if sig is None:
                continue
            if not is_integer_signal(sig):
                self.report.error(f"{cond.key}.signal", f"signal {sig.name} must be an integer")
                continue
            lo, hi = physical_limits(sig)
            bad = [v for v in sorted(cond.values) if not lo <= v <= hi]
            if bad:
                text = f"signal {sig.name} ({lo:g}..{hi:g}) can never be {bad[0]}"
                self.report.error(f"{cond.key}.values", text)
