"""The ``quadvote`` command: one module per subcommand (as cantools does).

Each subcommand module defines ``HELP`` (one line), ``add_arguments(parser)``
and ``run(args) -> int``, and imports its heavy dependencies inside ``run`` so
that ``quadvote --help`` stays fast. Any :class:`QuadvoteError` becomes
``error: <message>`` on stderr and exit status 2 (1 for a failed run); a
traceback is printed only under ``--debug``, which may come before or after
the subcommand. SIGTERM ends a command as Ctrl-C does, with the same clean-up
(``error: terminated``, exit status 143). Characters that are not printable (a
control byte in a file name or a key) are shown escaped (``\\x1b``), never raw.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading
import traceback
from collections.abc import Iterator, Sequence

from gateway import __version__
from gateway.errors import QuadvoteError, printable

DEBUG_HELP = "show a traceback on errors, log at debug level"

#: subcommand name -> module under gateway.cli
SUBCOMMANDS: dict[str, str] = {
    "vote": "vote",
    "check-config": "check_config",
    "dbc": "dbc",
    "faults": "faults",
    "reset": "reset",
    "run": "run",
    "monitor": "monitor",
    "demo": "demo",
    "simulate": "simulate",
    "play": "play",
    "replay": "replay",
    "sweep": "sweep",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quadvote",
        description="Vote quadruplex-redundant sensors (four-signal voting algorithm) "
        "and rebroadcast the result on CAN.",
    )
    parser.add_argument("--version", action="version", version=f"quadvote {__version__}")
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    # --debug after the subcommand too (`quadvote vote --debug ...`): SUPPRESS keeps the
    # subparser from overwriting a --debug given before it with its own default
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in SUBCOMMANDS.items():
        module = importlib.import_module(f"gateway.cli.{module_name}")
        p = sub.add_parser(name, help=module.HELP, description=module.HELP, parents=[common])
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, as Ctrl-C raises KeyboardInterrupt: every
    ``finally`` and every half-written output's clean-up runs for both (a replay or a
    sweep killed leaves no hidden ``.tmp`` file, no ``.sweep-parts.*`` directory)."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises :class:`Terminated` while a subcommand runs (a command that
    handles it itself, ``run``, ``play``, installs its own handler over this one)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with _sigterm_as_interrupt():
            return int(args._run(args) or 0)
    except QuadvoteError as exc:
        if args.debug:
            traceback.print_exc()
        print(f"error: {printable(str(exc))}", file=sys.stderr)
        return 2
    except Terminated:
        print("error: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of our stdout went away (| head): not an error of ours
        sys.stderr.close()
        return 0
