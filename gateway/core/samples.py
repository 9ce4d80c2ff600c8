"""The sample table: the newest sample of every lane, its age, and when a cycle is ready.

Sensor timeout: at a step at ``t`` a lane whose newest accepted frame is older than
its ``timeout_s`` (``t - t_last > timeout_s``), or that never sent one, has
input validity 0 for the cycle. A validity carried by a message of its own (or by
another multiplexer page) ages on its own: older than the lane's ``timeout_s``,
it counts as 0. A lane without a validity signal is valid whenever its value is
fresh.

A lane-cycle *timed out* (the ``timeouts`` counter) is one whose value or validity
is older than its timeout, or was never received, whatever the validity it last
decoded: the same count for a validity of the frame's own, a shared one, or none.

Frame-triggered mode asks :meth:`SampleTable.ready` after every frame, so the table
keeps the counts that answer it in all but one case. :class:`gateway.core.pipeline.Pipeline`
extends the table rather than holding one: its ``feed`` writes the flat buffers and
those counts with no extra lookup per frame.
"""

from __future__ import annotations

import math
from array import array

import numpy as np

from gateway.files.config import GatewayConfig


class SampleTable:
    """The newest accepted sample of each lane of ``config``'s variables, one row each."""

    def __init__(self, config: GatewayConfig) -> None:
        n = len(config.variables)
        # sample table: newest accepted sample of each lane; each (n, 4) array is a view
        # of a flat array.array that feed() writes by lane index 4 * variable + lane (an
        # item write costs half of a numpy one; the step reads the arrays, no copy between)
        self._values_buf = array("d", [math.nan] * (4 * n))
        self._validity_buf = array("B", bytes(4 * n))
        self._t_last_buf = array("d", [-math.inf] * (4 * n))
        self._t_valid_buf = array("d", [-math.inf] * (4 * n))
        self._fresh_buf = array("B", bytes(4 * n))
        self.values = np.frombuffer(self._values_buf, dtype=np.float64).reshape(n, 4)
        self.validity = np.frombuffer(self._validity_buf, dtype=np.bool_).reshape(n, 4)
        self.t_last = np.frombuffer(self._t_last_buf, dtype=np.float64).reshape(n, 4)
        self.t_valid = np.frombuffer(self._t_valid_buf, dtype=np.float64).reshape(n, 4)
        self.fresh = np.frombuffer(self._fresh_buf, dtype=np.bool_).reshape(n, 4)
        # the newest decoded validity of each lane; +inf (never stale) for a lane that
        # has no validity signal, which then counts as valid whenever its value is fresh
        no_validity = np.array(
            [[s.validity is None for s in v.sensors] for v in config.variables], dtype=bool
        ).reshape(n, 4)
        self.t_valid[no_validity] = np.inf
        self.validity[no_validity] = True
        self.timeout = np.array([[s.timeout_s for s in v.sensors] for v in config.variables])
        self._n_fresh = 0
        self._n_lanes = 4 * n
        # ready()'s bookkeeping, made at its first look after a step: until when each lane
        # is expected, the lanes no longer expected at the step, how many lanes are fresh
        # or no longer expected, and when the first lane still expected stops being so
        self._t_start = -math.inf  # lanes never heard are expected until then + timeout
        self._t_step = -math.inf
        self._expiry = np.full((n, 4), -math.inf)
        self._dead: np.ndarray | None = None
        self._n_dead = 0
        self._dead_list: list[bool] = []  # _dead flat, for feed()
        self._n_covered = 0
        self._alive_until = math.inf
        self._exact = False  # _alive_until is the earliest expiry, not a bound below it
        self._none_dead = np.zeros((n, 4), dtype=bool)
        self._timeout_min = float(self.timeout.min())

    def expect_from(self, t: float) -> None:
        """From ``t`` on, a lane never heard is expected by :meth:`ready` for its timeout,
        as if it had sent at ``t``: at start-up the first frame of a burst does not step
        alone (which would vote the burst's other frames one cycle late, every cycle)."""
        self._t_start = t
        self._dead = None

    def ready(self, t: float) -> bool:
        """Frame-triggered mode: every lane still expected has a sample newer than the last
        step. A lane is expected until its newest sample is older than its timeout (never
        heard: until the timeout after :meth:`expect_from`).

        False while nothing fresh has arrived (then the timer fallback steps). Asked
        after every frame, so it answers from counters in all but one case: a lane
        expected at the last step that has not sent since may have timed out by ``t``
        (``t`` not before the last step).
        """
        if self._n_fresh == 0:
            return False
        if self._n_fresh == self._n_lanes:
            return True
        if self._dead is None:
            self._look()
        if self._n_covered == self._n_lanes:
            return True  # every lane is fresh or was no longer expected at the step
        if t <= self._alive_until:
            return False  # a lane expected at the step, not fresh, is expected still
        if not self._exact:  # past step()'s cheap bound: count exactly, then decide
            self._look()
            if self._n_covered == self._n_lanes:
                return True
            if t <= self._alive_until:
                return False
        return not bool((~self.fresh & (t <= self._expiry)).any())

    def _look(self) -> None:
        """ready()'s exact bookkeeping of what the last step left (a few numpy calls)."""
        never = np.isneginf(self.t_last)
        self._expiry = np.where(never, self._t_start, self.t_last) + self.timeout
        self._dead = dead = self._expiry < self._t_step
        self._n_dead = int(np.count_nonzero(dead))
        self._dead_list = dead.ravel().tolist()
        self._n_covered = int(np.count_nonzero(self.fresh | dead))
        expected = self._expiry[~dead]
        self._alive_until = float(expected.min()) if expected.size else math.inf
        self._exact = True

    # -- the cycle ------------------------------------------------------------------
    def _valid_at(self, t: float) -> tuple[np.ndarray, int]:
        """The input validities at ``t`` (decoded 1, the value fresh, the validity fresh),
        and how many lanes timed out (value or validity stale, or never received)."""
        alive = (t - self.t_last) <= self.timeout
        alive &= (t - self.t_valid) <= self.timeout
        return self.validity & alive, alive.size - int(np.count_nonzero(alive))

    def _consume(self, t: float) -> None:
        """A step at ``t`` has read the table: the samples stop being fresh."""
        # ready()'s bookkeeping for the next cycle, from counters when every lane sent since
        # the previous step and no timeout has passed since: then none timed out at this
        # step, and none can before the previous step's time plus the shortest timeout
        every_lane_sent = self._n_fresh == self._n_lanes
        if every_lane_sent and t - self._t_step <= self._timeout_min:
            self._dead, self._n_dead, self._n_covered = self._none_dead, 0, 0
            self._alive_until, self._exact = self._t_step + self._timeout_min, False
        else:
            self._dead = None
        self._t_step = t
        self.fresh.fill(False)
        self._n_fresh = 0
