"""The clock of a live gateway: the monotonic clock, or the demo's faster scenario time.

The loop reads ``now()`` and the bus blocks for ``real_seconds(span)``: only the
clock knows how its seconds relate to real ones, so a demo played four times
faster than real time changes nothing but its clock. The stepping core has no
clock at all (:mod:`gateway.core.stepper`): it is given the time of every frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class Clock:
    """``now()`` in seconds; ``speed`` clock seconds pass per real second."""

    now: Callable[[], float]

    def __init__(self, speed: float = 1.0, *, zero: bool = False) -> None:
        if not speed > 0:
            raise ValueError(f"clock speed must be positive (got {speed!r})")
        self.speed = float(speed)
        if self.speed == 1.0 and not zero:
            self.now = time.monotonic  # the builtin itself: the loop reads it every frame
        else:
            origin = time.monotonic()
            scale = self.speed

            def now() -> float:
                return (time.monotonic() - origin) * scale

            self.now = now

    @classmethod
    def scaled(cls, speed: float) -> Clock:
        """A clock that starts at 0 and runs ``speed`` times faster than real time."""
        return cls(speed, zero=True)

    def real_seconds(self, span: float) -> float:
        """How long ``span`` clock seconds last in real time (for blocking waits)."""
        return span / self.speed

    def __call__(self) -> float:
        return self.now()


#: the monotonic clock, as the daemon runs
MONOTONIC = Clock()
