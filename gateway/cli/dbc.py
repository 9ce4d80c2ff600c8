"""``quadvote dbc -c CONFIG -o OUT.dbc``: write quadvote's own frames into a DBC of their own.

For a config whose output, status and Reset messages are not in any of its DBC
files yet: their definitions go to OUT.dbc (see :mod:`gateway.canbus.dbcgen` for the ids,
the layout and the scaling), which is then checked with the config exactly as
check-config would. Add OUT.dbc to the config's ``dbc`` list and nothing is
written by hand. OUT.dbc may be one of the config's files already: it is then
regenerated (it is never read as an input), but a file that quadvote did not
write is never overwritten.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from gateway.errors import DbcError

HELP = "generate the output, status and Reset frame definitions of a config into a DBC"


def _frame_id(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a frame id: {text!r} (e.g. 0x300)") from None
    if not 0 <= value <= 0x7FF:
        raise argparse.ArgumentTypeError(f"{text}: must be a standard id, 0..0x7FF")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-c", "--config", required=True, metavar="CONFIG", help="gateway config")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.dbc", help="DBC to write")
    parser.add_argument(
        "--first-id",
        type=_frame_id,
        default=0x300,
        metavar="ID",
        help="search free ids from this one up, for messages without a frame_id (default 0x300)",
    )


def _written_by_us(path: Path) -> bool:
    from gateway.canbus.dbctext import MARK

    try:
        with open(path, "rb") as f:  # check_target refused a device: this is a regular file
            head = f.read(4000).decode("utf-8", errors="replace")
    except OSError:
        return False
    return f'CM_ "{MARK}' in head


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.samefile(b)
    except OSError:
        return a.resolve() == b.resolve()


def run(args: argparse.Namespace) -> int:
    from gateway.canbus import dbcgen, dbctext
    from gateway.canbus.check import check
    from gateway.canbus.dbc import load_dbcs
    from gateway.files.config import load_config
    from gateway.files.logs.write import check_target, refuse_inputs, write_text

    config = load_config(args.config)
    out = check_target(args.output)
    if out.exists() and not _written_by_us(out):
        raise DbcError(
            f"{out}: exists and was not written by quadvote dbc: it is not overwritten "
            f"(choose another file name)"
        )
    inputs = [p for p in config.dbc_files if not _same_file(p, out)]
    refuse_inputs([out], [p for p in config.files if p not in config.dbc_files] + inputs)
    if not inputs:
        raise DbcError(
            f"{config.source}: dbc: names no DBC file besides {out.name}: the sensor messages "
            f"must be in one"
        )
    db = load_dbcs(inputs, config.dbc_strict)
    messages = dbcgen.plan(config, db, first_id=args.first_id)
    if not messages:
        raise DbcError(
            f"{config.source}: nothing to generate: every output, status and Reset message is "
            f"already in {', '.join(p.name for p in inputs)}"
        )
    text = dbctext.render_own(config, messages, out.stem)
    # the generated file with the inputs must pass check-config before it is written
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / out.name
        probe.write_text(text, encoding="utf-8")
        report = check(config, load_dbcs([*inputs, probe], config.dbc_strict))
    if report.errors:
        raise DbcError(
            f"{out}: not written: the generated DBC fails check-config: "
            f"{report.line(report.errors[0])}"
        )
    write_text(out, text)
    print(f"wrote {out}: {len(messages)} message(s)", file=sys.stderr)
    for m in messages:
        print(f"  {dbctext.summary(m)}", file=sys.stderr)
    if out.resolve() not in {p.resolve() for p in config.dbc_files}:
        base = Path(config.source).resolve().parent
        listed = ", ".join(os.path.relpath(p.resolve(), base) for p in (*config.dbc_files, out))
        print(f"add it to {config.source}: dbc: [{listed}]", file=sys.stderr)
    return 0
