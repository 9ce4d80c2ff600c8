"""The tools' progress bars: tqdm on stderr, off when stderr is not a terminal.

A bar is for a person at a terminal: piped or redirected, stderr gets no bar (and
``--progress``/``--no-progress`` force it either way). tqdm is a dependency; were it
missing, the bars would be silent rather than an error.
"""

from __future__ import annotations

import sys
from typing import Any


class Bar:
    """A tqdm bar on stderr, off when stderr is not a terminal (or when told)."""

    def __init__(self, enabled: bool | None, unit: str, total: int | None) -> None:
        self.bar: Any = None
        if enabled is False or (enabled is None and not sys.stderr.isatty()):
            return
        try:
            from tqdm import tqdm  # type: ignore[import-untyped]
        except ImportError:  # pragma: no cover - tqdm is a dependency
            return
        self.bar = tqdm(total=total, unit=unit, unit_scale=True, file=sys.stderr, leave=False)

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def note(self, text: str) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


__all__ = ["Bar"]
