"""The checks of what quadvote sends: the output messages, the status and E2E status frames.

A message quadvote sends must be plain (but the E2E status frame), of the frame id
the config expects, and no other output's. Each role's signal must fit what it
carries: a voted or faded signal whose bit width cannot hold the variable's range
(and 0) is an error, one whose DBC ``[min|max]`` does not cover it a warning; the
quality, counters and flags are unsigned integers of their widths. A signal no
role fills is a warning. The E2E status frame and the bus status frame must have the
pages ``quadvote dbc`` writes.
"""

from __future__ import annotations

from cantools.database.can import Message, Signal

from gateway.canbus.bus_page import BUS_PAGE_FIELDS, bus_mux, bus_signal
from gateway.canbus.check_base import CheckerBase
from gateway.canbus.dbc import (
    find_message,
    find_signal,
    format_id,
    frame_key,
    is_integer_signal,
    physical_limits,
    suggest,
    width_limits,
)
from gateway.canbus.e2e import E2E_PAGE_FIELDS, page_of, page_signal
from gateway.files.config import OutputSignal, StatusConfig, VariableConfig


class OutputChecks(CheckerBase):
    """Each variable's output message, the status messages, the E2E status frame."""

    def output_slot(self, key: str, msg: Message) -> None:
        slot = frame_key(msg.frame_id, msg.is_extended_frame)
        if slot in self.outputs:
            self.report.error(
                key,
                f"{msg.name} ({format_id(msg)}) is already the output of {self.outputs[slot][1]}",
            )
        self.outputs[slot] = (msg.name, key)

    def sent_message(
        self, key: str, name: str, frame_id: int | None, multiplexed: bool = False
    ) -> Message | None:
        """A message quadvote sends (an output or the status): found, plain (but the E2E
        status frame), of the id the config expects, and no other output's."""
        msg = self.message(f"{key}.message", name, output=True, ours=True, multiplexed=multiplexed)
        if msg is not None:
            self.frame_id(f"{key}.frame_id", msg, frame_id)
            self.output_slot(f"{key}.message", msg)
        return msg

    def output_checks(self, var: VariableConfig) -> None:
        """The variable's output message: every role's signal fits what it must carry."""
        out = var.output
        msg = self.sent_message(out.key, out.message, out.frame_id)
        if msg is None:
            return
        mapped: dict[str, str] = {}
        p = var.params
        for spec in out.signals:
            sig = self.output_signal(msg, spec, p.range.lower, p.range.upper)
            if sig is None:
                continue
            if sig.name in mapped:
                self.report.error(spec.key, f"signal {sig.name} is also {mapped[sig.name]}")
            mapped[sig.name] = spec.key
        if out.e2e is not None:  # the header is the protector's
            self.e2e(out.e2e, msg)
            mapped.update({n: out.e2e.key for n in (out.e2e.crc, out.e2e.counter) if n})
        self.unmapped(f"{out.key}.message", msg, set(mapped))
        period = self.config.period_s
        if msg.cycle_time and abs(msg.cycle_time - 1000.0 * period) > 0.5:
            self.report.warn(
                f"{out.key}.message",
                f"{msg.name} has GenMsgCycleTime {msg.cycle_time} ms but is sent every "
                f"{1000 * period:g} ms (rate_hz {self.config.rate_hz:g})",
            )

    def integer_signal(self, key: str, sig: Signal, lo: int, hi: int, what: str) -> bool:
        if not is_integer_signal(sig):
            self.report.error(key, f"signal {sig.name} must be an unscaled integer for {what}")
            return False
        plo, phi = physical_limits(sig)
        if lo < plo or hi > phi:
            self.report.error(
                key, f"signal {sig.name} ({plo:g}..{phi:g}) cannot hold {what} ({lo}..{hi})"
            )
            return False
        return True

    def output_signal(
        self, msg: Message, spec: OutputSignal, lower: float, upper: float
    ) -> Signal | None:
        sig = find_signal(msg, spec.name)
        if sig is None:
            if spec.required or spec.explicit:
                names = [s.name for s in msg.signals]
                self.report.error(
                    spec.key,
                    f"signal {spec.name!r} is not in message {msg.name}{suggest(spec.name, names)}",
                )
            return None
        if sig.is_float:
            self.report.error(
                spec.key, f"signal {sig.name} is an IEEE float; outputs must be scaled integers"
            )
        elif spec.role in ("voted", "faded"):
            # the voted value starts at 0.0 before the first valid sample
            need_lo, need_hi = min(lower, 0.0), max(upper, 0.0)
            wlo, whi = width_limits(sig)
            plo, phi = physical_limits(sig)
            if need_lo < wlo or need_hi > whi:
                self.report.error(
                    spec.key,
                    f"signal {sig.name} can carry {wlo:g}..{whi:g} only; the {spec.role} value "
                    f"spans {need_lo:g}..{need_hi:g}",
                )
            elif need_lo < plo or need_hi > phi:
                self.report.warn(
                    spec.key,
                    f"signal {sig.name} is specified [{plo:g}|{phi:g}], narrower than the "
                    f"{spec.role} value ({need_lo:g}..{need_hi:g}): values are clamped",
                )
        elif spec.role == "quality":
            self.integer_signal(spec.key, sig, 0, 4, "the quality")
        elif spec.role == "counter":
            if not is_integer_signal(sig) or sig.is_signed:
                self.report.error(
                    spec.key, f"signal {sig.name} must be an unsigned integer counter"
                )
        elif not (sig.length == 1 and is_integer_signal(sig) and not sig.is_signed):
            self.report.error(
                spec.key, f"signal {sig.name} must be a 1-bit unsigned signal for {spec.role}"
            )
        return sig

    def unmapped(self, key: str, msg: Message, mapped: set[str]) -> None:
        rest = [s.name for s in msg.signals if s.name not in mapped]
        if rest:
            self.report.warn(
                key,
                f"signals of {msg.name} not filled by quadvote (sent as 0 or their "
                f"initial value): {', '.join(rest)}",
            )

    def status_checks(self) -> None:
        """The status messages: at least one status signal each, each an unsigned integer."""
        for st in self.config.status_messages:
            self._status_check(st)

    def _status_check(self, st: StatusConfig) -> None:
        msg = self.sent_message(st.key, st.message, st.frame_id)
        if msg is None:
            return
        mapped: dict[str, str] = {}
        for spec in st.signals:
            sig = find_signal(msg, spec.name)
            if sig is None:
                if spec.explicit:
                    self.signal(spec.key, msg, spec.name)
                continue
            if not is_integer_signal(sig) or sig.is_signed:
                self.report.error(spec.key, f"signal {sig.name} must be an unsigned integer")
            if sig.name in mapped:
                self.report.error(
                    spec.key, f"signal {sig.name} is also {mapped[sig.name]}: one role a signal"
                )
            mapped[sig.name] = spec.key
        if not mapped:
            self.report.error(
                f"{st.key}.message", f"message {msg.name} has none of the status signals"
            )
        self.unmapped(f"{st.key}.message", msg, set(mapped))

    def e2e_status_checks(self) -> None:
        """The E2E status frame: for every protected sensor a page of unsigned integer
        signals, multiplexed by ``<prefix>_E2EPage`` (the layout ``quadvote dbc`` writes;
        docs/e2e.md)."""
        cfg = self.config.e2e_status
        if cfg is None or (not cfg.explicit and find_message(self.db, cfg.message) is None):
            return  # none, or the default and the DBC has none: not sent
        fields = E2E_PAGE_FIELDS
        pages = [
            (
                page_of(v, lane),
                f"{var.name} lane {lane + 1}",
                [(page_signal(var.name, lane, f), 3 if f.name == "state" else 1) for f in fields],
            )
            for v, var in enumerate(self.config.variables)
            for lane, sensor in enumerate(var.sensors)
            if sensor.e2e is not None
        ]
        self.paged_checks(cfg.key, cfg.message, cfg.frame_id, f"{cfg.prefix}_E2EPage", pages)

    def bus_status_checks(self) -> None:
        """The bus status frame: a page per bus of unsigned integer signals, multiplexed
        by ``<prefix>_BusPage`` (the layout ``quadvote dbc`` writes; docs/config.md)."""
        cfg = self.config.bus_status
        if cfg is None or (not cfg.explicit and find_message(self.db, cfg.message) is None):
            return  # none, or the default and the DBC has none: not sent
        pages = [
            (page, f"bus {name}", [(bus_signal(cfg.prefix, name, f), 1) for f in BUS_PAGE_FIELDS])
            for page, name in enumerate(self.config.bus_names)
        ]
        self.paged_checks(cfg.key, cfg.message, cfg.frame_id, bus_mux(cfg.prefix), pages)

    def paged_checks(
        self,
        key: str,
        message: str,
        frame_id: int | None,
        mux_name: str,
        pages: list[tuple[int, str, list[tuple[str, int]]]],
    ) -> None:
        """A multiplexed status frame: ``mux_name`` selects each page (number, what it is
        about, its signals with their least width), every signal an unsigned integer of
        its page only."""
        msg = self.sent_message(key, message, frame_id, multiplexed=True)
        if msg is None:
            return
        mux = self.signal(f"{key}.prefix", msg, mux_name)
        if mux is None:
            return
        top = max(page for page, _, _ in pages)
        if not mux.is_multiplexer or not is_integer_signal(mux) or (1 << mux.length) <= top:
            self.report.error(
                f"{key}.prefix",
                f"signal {mux.name} must be the multiplexer of {msg.name}, an unsigned integer "
                f"that holds page {top}",
            )
            return
        mapped = {mux.name}
        for page, about, signals in pages:
            where = f"page {page} ({about})"
            for sname, width in signals:
                sig = find_signal(msg, sname)
                if sig is None:
                    self.report.error(
                        f"{key}.message",
                        f"signal {sname!r} of {where} is not in {msg.name}; quadvote dbc "
                        "writes the frame",
                    )
                    continue
                mapped.add(sname)
                if (
                    list(sig.multiplexer_ids or ()) != [page]
                    or not is_integer_signal(sig)
                    or sig.is_signed
                    or sig.length < width
                ):
                    self.report.error(
                        f"{key}.message",
                        f"signal {sname} must be an unsigned integer of {where} only "
                        f"({mux.name} = {page})",
                    )
        self.unmapped(f"{key}.message", msg, mapped)
