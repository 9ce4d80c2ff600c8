"""argparse types shared by the subcommands: one wording for one kind of bad value."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _number(text: str, of_seconds: bool, positive: bool) -> float:
    """A finite number (of seconds), above 0 or at least 0: one wording for all of them."""
    unit = " of seconds" if of_seconds else ""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number{unit} (got {text!r})") from None
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        wanted = f"a positive number{unit}" if positive else "0 or more" + unit.replace(" of", "")
        raise argparse.ArgumentTypeError(f"must be {wanted} (got {text!r})")
    return value


def seconds(text: str) -> float:
    """A time of 0 s or more (``--start``, ``--stop``, ``--window``)."""
    return _number(text, of_seconds=True, positive=False)


def positive_seconds(text: str) -> float:
    """A time of more than 0 s (``run --duration``, ``reset --timeout``)."""
    return _number(text, of_seconds=True, positive=True)


def gap_seconds(text: str) -> float:
    """A pause longer than this is a gap (``--max-gap``): seconds above 0, or ``inf``."""
    if text.strip().lower() in ("inf", "none", "off"):
        return math.inf
    return _number(text, of_seconds=True, positive=True)


def times(text: str) -> tuple[float, ...]:
    """Times of 0 s or more, comma-separated (``--reset-at 12.5,30``)."""
    parts = [p for p in text.split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(
            f"must be times in seconds, comma-separated (got {text!r})"
        )
    return tuple(seconds(p) for p in parts)


def positive(text: str) -> float:
    """A number above 0 (``play --speed``)."""
    return _number(text, of_seconds=False, positive=True)


def whole(minimum: int) -> Callable[[str], int]:
    """A whole number of at least ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number (got {text!r})") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be {minimum} or more (got {text!r})")
        return value

    return parse


def add_progress(parser: argparse.ArgumentParser) -> None:
    """``--progress``/``--no-progress``: the tqdm bar on stderr, by default on a terminal."""
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )


def add_gaps(parser: argparse.ArgumentParser) -> None:
    """``--max-gap`` and ``--carry-state``: the pauses of a log crossed at once (replay, sweep)."""
    parser.add_argument(
        "--max-gap",
        type=gap_seconds,
        metavar="S",
        help="a pause of the log longer than S s is a gap, crossed at once (default: 4 times "
        "the longest sensor timeout, at least 1 s; inf: walk every pause slot by slot)",
    )
    parser.add_argument(
        "--carry-state",
        action="store_true",
        help="keep the voter state across a gap (default: power-on after each gap)",
    )


def capped_workers(workers: int | None, scheduler: str | None = None) -> int | None:
    """``--workers N`` held to the cores a LocalCluster can use, with the warning printed
    now, before any work (a scheduler's workers are its own: left as they are)."""
    if workers is None or scheduler is not None:
        return workers
    import sys

    from gateway.tools.cluster import capped_workers as cap

    workers, capped = cap(workers)
    if capped:
        print(f"warning: {capped}", file=sys.stderr)
    return workers
