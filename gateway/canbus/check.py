"""The checks of a :class:`GatewayConfig` against its DBC databases.

``quadvote check-config`` and :class:`gateway.core.pipeline.Pipeline` share these
checks, so the loop never starts on a config that names a missing signal or a
signal too narrow for the values it must carry. :func:`check` collects every
problem (the CLI shows them all); :func:`require_valid` raises the first error.
The checks come in four groups: each variable's sensors (values, validities,
timeouts; :mod:`gateway.canbus.check_inputs`), its output message and the status
message (:mod:`gateway.canbus.check_outputs`), then the frame ids of all (here).
:func:`describe_lanes` is ``check-config --verbose``'s account of each lane.
"""

from __future__ import annotations

from collections.abc import Sequence

from cantools.database.can import Database, Message, Signal

from gateway.canbus.check_base import Report
from gateway.canbus.check_inputs import InputChecks
from gateway.canbus.check_outputs import OutputChecks
from gateway.canbus.dbc import format_id, frame_key, load_config_dbc, mux_condition
from gateway.files.config import GatewayConfig


class _Checker(InputChecks, OutputChecks):
    """Every group of checks, run in the order the report lists their problems."""

    def id_checks(self) -> None:
        """No output id is also an input; no used id or name is defined twice in one file."""
        for slot, (name, where) in self.outputs.items():
            if slot in self.inputs:
                self.report.error(
                    where,
                    f"{name} is sent by quadvote but is also an input ({self.inputs[slot][1]})",
                )
        used = set(self.inputs) | set(self.outputs)
        by_key: dict[int, list[str]] = {}
        for m in self.db.messages:
            by_key.setdefault(frame_key(m.frame_id, m.is_extended_frame), []).append(m.name)
        for slot, names in by_key.items():
            if len(names) > 1 and slot in used:
                self.report.error(
                    "dbc", f"{self.files}: messages {', '.join(names)} share one frame id"
                )
        used_names = {name for name, _ in (*self.inputs.values(), *self.outputs.values())}
        for name in sorted(used_names):
            if self.names.count(name) > 1:
                self.report.error("dbc", f"{self.files}: message {name} is defined twice")

    def lenient_warning(self) -> None:
        if self.config.dbc_strict:
            return
        if not self.objections:
            self.report.warn(
                "dbc_strict",
                f"false, but {self.files} load strictly as well: leave dbc_strict out",
            )
            return
        listed = "; ".join(f"{name}: {why}" for name, why in self.objections.items())
        self.report.warn(
            "dbc_strict",
            f"false: loaded as cantools' non-strict mode does; strict mode objects to "
            f"{len(self.objections)} message(s): {listed}",
        )

    def run(self) -> Report:
        for var in self.config.variables:
            self.sensor_checks(var)
            self.output_checks(var)
        self.reset_conditions()
        self.status_checks()
        self.e2e_status_checks()
        self.bus_status_checks()
        self.id_checks()
        self.lenient_warning()
        return self.report


def check(config: GatewayConfig, db: Database) -> Report:
    """Every problem of ``config`` against ``db`` (errors and warnings)."""
    return _Checker(config, db).run()


def require_valid(config: GatewayConfig, db: Database) -> Report:
    """Raise :class:`DbcError` for the first error; return the report (its warnings)."""
    report = check(config, db)
    report.raise_first()
    return report


def load_checked(config: GatewayConfig) -> tuple[Database, Report]:
    """Load the config's DBC files and check the config against them."""
    db = load_config_dbc(config)
    return db, require_valid(config, db)


# --------------------------------------------------------------------------- --verbose


def _where(msg: Message, sig: Signal) -> str:
    cond = mux_condition(msg, sig)
    return f"{sig.name} in {msg.name} ({format_id(msg)})" + (f" when {cond}" if cond else "")


def describe_lanes(config: GatewayConfig, db: Database) -> list[str]:
    """One line per lane: where its value and its validity come from, and which form of
    validity the config resolved to (for ``check-config --verbose``; the config is valid)."""
    lines = []
    for var in config.variables:
        readers: dict[tuple[str, str], list[int]] = {}
        for i, s in enumerate(var.sensors):
            if s.validity is not None:
                readers.setdefault((s.validity.message, s.validity.signal), []).append(i + 1)
        for i, s in enumerate(var.sensors):
            msg = db.get_message_by_name(s.message)
            head = f"{var.name} lane {i + 1}: value {_where(msg, msg.get_signal_by_name(s.value))}"
            ref = s.validity
            if ref is None:
                lines.append(
                    f"{head}; no validity signal (form: none): valid whenever the value is "
                    f"fresh (newer than {s.timeout_s:g} s)"
                )
                continue
            qmsg = db.get_message_by_name(ref.message)
            qsig = qmsg.get_signal_by_name(ref.signal)
            notes = [f"form: {s.form}"]
            if qmsg is msg:
                where = f"{qsig.name} of the same message"
                cond = mux_condition(qmsg, qsig)
                if cond:
                    where += f" when {cond}"
                if cond != mux_condition(msg, msg.get_signal_by_name(s.value)):
                    notes.append(
                        f"other frames than the value: 0 when older than {s.timeout_s:g} s"
                    )
            else:
                where = _where(qmsg, qsig)
                notes.append(f"its own message: 0 when older than {s.timeout_s:g} s")
            others = [n for n in readers[ref.message, ref.signal] if n != i + 1]
            if others:
                notes.append(f"shared with lane{'s' * (len(others) > 1)} {_and(others)}")
            valid = " or ".join(str(v) for v in s.valid_values)
            lines.append(f"{head}; validity {where} ({', '.join(notes)}), valid when {valid}")
    return lines


def _and(items: Sequence[object]) -> str:
    words = [str(x) for x in items]
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} and {words[-1]}"
