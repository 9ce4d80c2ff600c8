"""``quadvote check-config FILE``: validate a gateway config against its DBC files.

Prints every error and warning (``error: FILE: KEY: reason``) to stderr and a
one-line summary to stdout when the config is fine; ``--verbose`` adds one line
per lane saying where its value and its validity come from. Exit 0 when fine, 1
when there are warnings under ``--strict``, 2 on any error.

``check-config --params FILE`` checks a voter parameter file instead; given one
without ``--params``, check-config says that it is one.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any

from gateway.errors import ConfigError, printable

HELP = "validate a gateway config (and its DBC files): messages, signals, scales, ids, rates"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", metavar="FILE", help="gateway config (YAML)")
    parser.add_argument(
        "--strict", action="store_true", help="treat warnings as errors (exit status 1)"
    )
    parser.add_argument(
        "--verbose",
        "-v",
        action="store_true",
        help="say where each lane's value and validity come from",
    )
    parser.add_argument(
        "--params",
        action="store_true",
        help="FILE is a voter parameter file: check it alone",
    )


def _parameter_sections() -> frozenset[str]:
    from gateway.voter.params import Params

    return frozenset(f.name for f in dataclasses.fields(Params) if f.init)


def _looks_like_params(data: Any) -> list[str]:
    """The parameter-file keys of ``data`` when it reads as a voter parameter file, else []."""
    if not isinstance(data, dict) or "dbc" in data or "variables" in data:
        return []
    keys = [k for k in data if k in _parameter_sections()]
    return keys if len(keys) >= 2 else []


def _check_params(path: str) -> int:
    from gateway.files.paramfile import load_params

    p = load_params(path)
    print(
        f"{path}: OK: voter parameters at {p.rate_hz:g} Hz, range {p.range.lower:g}.."
        f"{p.range.upper:g}, miscompare {p.miscompare.instant_threshold:g} (instant) "
        f"{p.miscompare.persistent_on:g}/{p.miscompare.persistent_off:g} (on/off), "
        f"healing {p.consolidation.healing_s:g} s"
    )
    return 0


def _run_problems(config: Any) -> list[str]:
    """What ``quadvote run`` would refuse beyond the DBC: the bus section (interface,
    options) and the record path; found without opening the bus or creating the record."""
    from gateway.canbus.bus import check_bus
    from gateway.errors import BusError
    from gateway.files.record import record_path, writer_problem

    out = []
    try:
        check_bus(config.bus)
    except BusError as exc:
        out.append(str(exc))
    path = record_path(config)
    problem = None if path is None else writer_problem(path)
    if problem is not None:
        out.append(f"record: {path}: cannot open the record for writing: {problem}")
    return out


def run(args: argparse.Namespace) -> int:
    from gateway.canbus.check import check, describe_lanes
    from gateway.canbus.dbc import format_id, load_config_dbc
    from gateway.files.config import load_config
    from gateway.files.yamlfile import read_yaml

    if args.params:
        return _check_params(args.config)
    keys = _looks_like_params(read_yaml(args.config))
    if keys:
        raise ConfigError(
            f"{args.config}: this is a voter parameter file ({', '.join(keys)}), not a gateway "
            f"config (no dbc, no variables): check it with `quadvote check-config --params "
            f"{args.config}`; a gateway config names it as a variable's params"
        )
    config = load_config(args.config)
    db = load_config_dbc(config)
    report = check(config, db)
    others = [f"{config.source}: {p}" for p in _run_problems(config)]
    for p in report.errors:
        print(f"error: {printable(report.line(p))}", file=sys.stderr)
    for line in others:
        print(f"error: {printable(line)}", file=sys.stderr)
    for p in report.warnings:
        print(f"warning: {printable(report.line(p))}", file=sys.stderr)
    if report.errors or others:
        n = len(report.errors) + len(others)
        print(f"error: {config.source}: {n} error{'s' * (n != 1)}", file=sys.stderr)
        return 2
    if args.verbose:
        for line in describe_lanes(config, db):
            print(f"{config.source}: {line}")
    sensors = {s.message for v in config.variables for s in v.sensors}
    sensors |= {s.validity.message for v in config.variables for s in v.sensors if s.validity}
    status = ""
    for st in config.status_messages:
        msg = db.get_message_by_name(st.message)
        status += f", {'status' if st is config.status else 'health'} {msg.name} ({format_id(msg)})"
    es = config.e2e_status
    if es is not None and (es.explicit or es.message in {m.name for m in db.messages}):
        msg = db.get_message_by_name(es.message)
        protected = sum(s.e2e is not None for v in config.variables for s in v.sensors)
        status += f", E2E status {msg.name} ({format_id(msg)}, {protected} pages)"
    warn = f", {len(report.warnings)} warning(s)" if report.warnings else ""
    print(
        f"{config.source}: OK: {len(config.variables)} variable(s) "
        f"({', '.join(v.name for v in config.variables)}), {len(sensors)} input frames"
        f"{status}, {_buses(config, db)}, {config.rate_hz:g} Hz {config.mode} mode{warn}"
    )
    if report.warnings and args.strict:
        return 1
    return 0


def _buses(config: Any, db: Any) -> str:
    """The bus, or each redundant bus by name, and the bus status frame if sent."""
    from gateway.canbus.dbc import format_id

    texts = [f"{b.interface} {b.channel}{' FD' if b.fd else ''}" for b in config.buses]
    if len(config.buses) == 1:
        return texts[0]
    text = "buses " + ", ".join(f"{b.name} ({t})" for b, t in zip(config.buses, texts))
    bs = config.bus_status
    if bs is not None and (bs.explicit or bs.message in {m.name for m in db.messages}):
        msg = db.get_message_by_name(bs.message)
        text += f", bus status {msg.name} ({format_id(msg)}, {len(config.buses)} pages)"
    return text
