"""The pipeline's counters since start, and the values the status frames carry.

The heartbeat and the health frame report a bench's view of the gateway: how many
cycles, frames rejected, bus errors and bus-offs, E2E failures. The pipeline counts
them (:class:`PipelineStats`, never reset) and :func:`status_values` turns them into
the status roles' values, which the live loop completes with its own counters.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np


@dataclass
class PipelineStats:
    """Counters since start (never reset by the pipeline; the status frame reports them)."""

    frames: int = 0  # every frame fed
    accepted: int = 0  # decoded into a sample or a Reset
    unknown_id: int = 0
    bad_length: int = 0
    undecodable: int = 0
    remote: int = 0
    error_frames: int = 0
    bus_off: int = 0  # bus-off reports seen
    restarted: int = 0  # controller restarts after bus-off seen
    steps: int = 0
    timeouts: int = 0  # lane-cycles voted as input validity 0 because of a timeout
    resets: int = 0  # steps with Reset applied to at least one variable
    resets_refused: int = (
        0  # Reset requests refused by the policy (gateway.core.reset), all of them
    )
    e2e_failures: int = 0  # frames of E2E-protected inputs that failed their check
    out_of_range_encode: int = 0  # output values clamped into their signal (or NaN replaced)

    @property
    def rejected(self) -> int:
        """Frames of ours that could not be used: wrong length, undecodable, remote."""
        return self.bad_length + self.undecodable + self.remote

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def status_values(
    st: PipelineStats,
    bus_off: bool,
    frame_mode: bool,
    out: Any,
    counters: Mapping[str, int] | None = None,
) -> dict[str, int]:
    """The status roles' values from the counters, ``bus_off`` (held until a status frame
    has carried it), the mode and the newest output ``out`` (None before the first step);
    the caller's ``counters`` override them."""
    values = {
        "cycles": st.steps,
        "bus_errors": st.error_frames,
        "frames_rejected": st.rejected,
        "bus_off": int(bus_off),
        "bus_off_count": st.bus_off,
        "mode": int(frame_mode),
        "min_quality": int(np.min(out.quality)) if out is not None else 0,
        "e2e_failures": st.e2e_failures,
    }
    if counters:
        values.update(counters)
    return values
