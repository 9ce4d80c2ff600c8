"""The progress bar of replay, sweep and simulate: a known total, an ETA, a steady redraw.

tqdm (a dependency: small, no dependencies of its own) on stderr, on when stderr is a
terminal unless told (``--progress``/``--no-progress``). The caller says where it is
(:meth:`Progress.to`: bytes of the logs read, frames of a known total) as often as it
likes; the bar redraws at most every :data:`REDRAW_S` and, since the callers look at
least every few milliseconds of work, at least that often.
"""

from __future__ import annotations

import sys
from typing import Any

#: the bar redraws at most this often (s); the callers look far more often
REDRAW_S = 0.25


class Progress:
    """A bar of ``total`` units (``unit`` ``"B"``: bytes, scaled as kB, MB ...)."""

    def __init__(
        self,
        enabled: bool | None,
        total: float | None,
        *,
        unit: str = "B",
        desc: str | None = None,
        stream: Any = None,
    ) -> None:
        self.bar: Any = None
        self.n = 0.0
        out = sys.stderr if stream is None else stream
        if enabled is False or (enabled is None and not _isatty(out)):
            return
        try:
            from tqdm import tqdm  # type: ignore[import-untyped]
        except ImportError:  # pragma: no cover - tqdm is a dependency
            return
        self.bar = tqdm(
            total=total,
            unit=unit,
            unit_scale=True,
            unit_divisor=1024 if unit == "B" else 1000,
            desc=desc,
            file=out,
            leave=False,
            mininterval=REDRAW_S,
            miniters=1,  # no dynamic skipping: every look may redraw once REDRAW_S passed
            dynamic_ncols=True,
        )

    def to(self, n: float) -> None:
        """Where the work is now (absolute: bytes read, frames done)."""
        if self.bar is not None and n > self.n:
            self.bar.update(n - self.n)
        self.n = max(self.n, n)

    def add(self, n: float) -> None:
        """``n`` more units done."""
        self.to(self.n + n)

    def note(self, text: str) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
