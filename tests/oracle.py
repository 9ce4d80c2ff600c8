"""Scalar, single-lane, plain-Python reference voter: the test oracle.

Written straight from section 2 of Oliveira & Galvão, "A four-signal voting
algorithm for aircraft redundant sensors", and from docs/voter.md, *without*
looking at the numpy bank in ``gateway/voter/``: its value is that it is an
independent transcription of docs/voter.md. It takes the frozen
:class:`gateway.voter.params.Params` but reads only its fields (never
``Params.derived``): every cycle count and coefficient is recomputed here, in
the float expressions docs/voter.md prescribes, so that the bank and the oracle
can be compared with ``==``.

One small method per paper module, called in the order of docs/voter.md
"Order of one cycle". Plain loops and ``collections.deque`` windows: clarity
over speed.

Points where docs/voter.md leaves a choice open are marked ``READING:`` in the
comments; they are listed in the report to the lead.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

from gateway.voter.params import Params

N_SIGNALS = 4

# Last side on which the band-passed signal was beyond the threshold (2.3.4).
SIDE_NONE = 0
SIDE_ABOVE = 1
SIDE_BELOW = -1


def n_cycles(seconds: float, rate_hz: float) -> int:
    """docs/voter.md "Time parameters in cycles": ``round(T * rate_hz)``, half to even."""
    return round(seconds * rate_hz)


def median(values: Sequence[float]) -> float:
    """Median (2.5); for an even count the mean of the two middle ones, ``0.5*a + 0.5*b``
    limited to ``[a, b]`` (halving a subnormal number rounds)."""
    s = sorted(values)
    n = len(s)
    if n == 0:
        raise ValueError("median of no values")
    if n % 2 == 1:
        return s[n // 2]
    a = s[n // 2 - 1]
    b = s[n // 2]
    return min(max(0.5 * a + 0.5 * b, a), b)


class OracleVoter:
    """One voter lane; :meth:`step` runs one execution cycle and returns every output."""

    def __init__(self, params: Params) -> None:
        self.p = params
        rate = params.rate_hz
        self.ts = 1.0 / rate

        # -- cycle counts, n(T) = round(T * rate_hz) --------------------------
        self.n_range = n_cycles(params.range.persistence_s, rate)
        self.n_osc_window = n_cycles(params.oscillation.window_s, rate)
        self.n_osc_confirm = n_cycles(params.oscillation.confirm_s, rate)
        self.n_split = n_cycles(params.split.persistence_s, rate)
        self.n_healing = n_cycles(params.consolidation.healing_s, rate)
        self.n_cons = n_cycles(params.consolidation.persistence_s, rate)
        # R-D-21: None when re-acquisition is switched off
        re = params.reacquisition
        self.n_reacq = n_cycles(re.time_s, rate) if re.enabled else None
        # 2.3.4 / R-D-7: full cycles to see in the window, from the seconds.
        o = params.oscillation
        self.n_osc = math.floor(o.window_s * o.band_low_rad_s / (2 * math.pi))
        self.half_cycles_needed = 2 * self.n_osc

        # -- 2.3.2: exact discretisation of the first-order lag ----------------
        self.mis_gain = 1 - math.exp(-self.ts / params.miscompare.filter_tau_s)

        # -- 2.3.4: band-pass, bilinear transform pre-warped at w0 --------------
        wl = o.band_low_rad_s
        wh = o.band_high_rad_s
        w0 = math.sqrt(wl * wh)
        bw = wh - wl
        c = w0 / math.tan(w0 * self.ts / 2)
        d = c * c + bw * c + w0 * w0
        self.b0 = bw * c / d
        self.b1 = 0.0
        self.b2 = -self.b0
        self.a1 = 2 * (w0 * w0 - c * c) / d
        self.a2 = (c * c - bw * c + w0 * w0) / d

        # -- 2.6: fading step Ts / T_t (only used when T_t > 0) -----------------
        self.transition_s = params.fading.transition_s
        self.fade_step = self.ts / self.transition_s if self.transition_s > 0 else 0.0

        self._power_on()

    # ------------------------------------------------------------------ state
    def _power_on(self) -> None:
        """docs/voter.md "Initial state": as after a Reset, windows full of ones, unprimed."""
        n_win = self.p.flagged.window_cycles
        # 2.3.1
        self.flag_window: list[deque[bool]] = [
            deque([True] * n_win, maxlen=n_win) for _ in range(N_SIGNALS)
        ]
        # 2.3.3 and the value hold
        self.sample: list[float | None] = [None] * N_SIGNALS
        self.rc = [0] * N_SIGNALS
        self.range_fault = [False] * N_SIGNALS
        # 2.3.4 detector
        self.bp_started = [False] * N_SIGNALS
        self.z1 = [0.0] * N_SIGNALS
        self.z2 = [0.0] * N_SIGNALS
        self.side = [SIDE_NONE] * N_SIGNALS
        self.events: list[deque[int]] = [
            deque([0] * self.n_osc_window, maxlen=self.n_osc_window) for _ in range(N_SIGNALS)
        ]
        # 2.3.5
        self.sc = 0
        self.split_confirmed = False
        # 2.3.2
        self.f = [0.0] * N_SIGNALS
        self.own = [False] * N_SIGNALS
        self.pair = [False] * N_SIGNALS
        self.partner: list[int | None] = [None] * N_SIGNALS
        # 2.3.4 faults
        self.oc = [0] * N_SIGNALS
        self.osc_confirmed = [False] * N_SIGNALS
        # 2.4
        self.latched = [False] * N_SIGNALS
        self.pc = [0] * N_SIGNALS
        self.hc = [0] * N_SIGNALS
        self.valid_prev = [True] * N_SIGNALS
        # 2.5
        self.vote_value: list[float | None] = [None] * N_SIGNALS
        self.voted = 0.0
        self.primed = False
        # 2.6
        # READING: the "previous used set" at power-on is not defined by the doc;
        # all False is taken. It cannot matter: while unprimed voted and faded
        # are 0.0, and the priming cycle has faded = voted with no transition.
        self.used_prev = [False] * N_SIGNALS
        self.faded = 0.0
        self.fading = False
        self.k = 0
        self.k_e = 0
        self.w_e = 0.0
        # R-D-21: cycles in a row with every input validity 0
        self.outage = 0

    # ---------------------------------------------------------------- modules
    def _flagged_window(self, ivf: list[bool]) -> list[bool]:
        """2.3.1 (docs step 1): moving window of input validities; Reset has no effect."""
        flagged = []
        for i in range(N_SIGNALS):
            self.flag_window[i].append(ivf[i])
            count = sum(1 for v in self.flag_window[i] if v)
            flagged.append(count < self.p.flagged.min_valid_cycles)
        return flagged

    def _range_check(self, x: list[float], ivf: list[bool], reset: bool) -> list[bool]:
        """2.3.3 and the value hold of 2.3.1 (docs step 2): inclusive limits, persistence."""
        lower = self.p.range.lower
        upper = self.p.range.upper
        for i in range(N_SIGNALS):
            oor = ivf[i] and (x[i] < lower or x[i] > upper)
            if ivf[i] and not oor:
                self.sample[i] = x[i]  # accepted; otherwise the previous value is held
            if reset:
                self.rc[i] = 0
                self.range_fault[i] = False
            elif oor:
                self.rc[i] += 1
                if self.rc[i] > self.n_range:
                    self.range_fault[i] = True
            elif ivf[i]:
                self.rc[i] = 0
                self.range_fault[i] = False
            # else: input validity 0, value unknown: counter and fault kept
        return list(self.range_fault)

    def _oscillation_detector(self) -> list[bool]:
        """2.3.4 parts 1-2 (docs step 3): band-pass, half-cycle events, sliding window.

        Measurements, not indications: Reset does not touch them.
        """
        a_thr = self.p.oscillation.amplitude_threshold
        oscillating = []
        for i in range(N_SIGNALS):
            u = self.sample[i]
            y = 0.0
            if u is not None:
                if not self.bp_started[i]:
                    # steady state of a constant input: y = 0 on the first sample
                    self.z1[i] = -self.b0 * u
                    self.z2[i] = self.b2 * u
                    self.bp_started[i] = True
                # direct form II transposed
                y = self.b0 * u + self.z1[i]
                self.z1[i] = self.b1 * u - self.a1 * y + self.z2[i]
                self.z2[i] = self.b2 * u - self.a2 * y
            event = 0
            if y > a_thr:
                if self.side[i] == SIDE_BELOW:
                    event = 1
                self.side[i] = SIDE_ABOVE
            elif y < -a_thr:
                if self.side[i] == SIDE_ABOVE:
                    event = 1
                self.side[i] = SIDE_BELOW
            self.events[i].append(event)
            oscillating.append(sum(self.events[i]) >= self.half_cycles_needed)
        return oscillating

    def _split_scenario(self, flagged: list[bool], rng: list[bool], reset: bool) -> bool:
        """2.3.5 (docs step 4): the 2-by-2 scenario on four signals valid as the cycle starts.

        A Reset restores every consolidated validity before anything else (2.4), so
        in a Reset cycle only the flagged faults of this cycle can rule it out.
        """
        entry = [True] * N_SIGNALS if reset else self.valid_prev
        basis4 = all(entry[i] and not flagged[i] and not rng[i] for i in range(N_SIGNALS))
        if not basis4:
            return False
        s = [v for v in self.sample if v is not None]
        m = median(s)
        dev = [abs(v - m) for v in s]
        cond2 = min(dev) >= self.p.split.large_threshold / 2
        cond3 = max(dev) - min(dev) <= self.p.split.small_threshold
        return cond2 and cond3

    def _split_persistence(
        self, scenario: bool, miscompare: list[bool], osc: list[bool], reset: bool
    ) -> tuple[bool, bool]:
        """2.3.5 (docs step 6b): suspicion on four signals free of this cycle's faults."""
        if reset:
            # READING: Reset clears the confirmation and the counter, and the split
            # is evaluated again on the restored set in the same cycle (docs 6b);
            # it is not confirmed while Reset is 1, whatever the persistence.
            self.sc = 0
            self.split_confirmed = False
        cond = scenario and not any(miscompare) and not any(osc)
        if cond:
            self.sc += 1
            if self.sc > self.n_split and not reset:
                self.split_confirmed = True
        else:
            self.sc = 0
        suspected = cond and not self.split_confirmed
        return suspected, self.split_confirmed

    def _persistent_miscompare(
        self,
        flagged: list[bool],
        rng: list[bool],
        scenario: bool,
        confirmed: bool,
        reset: bool,
    ) -> list[bool]:
        """2.3.2 (docs step 5): filtered |x - voted_prev|, hysteresis, two-valid rule.

        The filters are retained while the split scenario stands (``scenario``) or
        a split is confirmed from an earlier cycle (``confirmed``).
        """
        on = self.p.miscompare.persistent_on
        off = self.p.miscompare.persistent_off
        for i in range(N_SIGNALS):
            if reset:
                self.f[i] = 0.0  # Reset has priority over retention
            elif flagged[i] or rng[i] or scenario or confirmed or not self.primed:
                pass  # retained
            else:
                e = abs(self.sample[i] - self.voted)  # type: ignore[operator]
                self.f[i] = self.f[i] + self.mis_gain * (e - self.f[i])
            if reset:
                self.own[i] = False
            elif self.f[i] > on:
                self.own[i] = True
            elif self.f[i] < off:
                self.own[i] = False
        # R-D-5: exactly two valid in the previous cycle, one of them miscompares.
        if reset:
            self.pair = [False] * N_SIGNALS
            self.partner = [None] * N_SIGNALS
        else:
            two = [i for i in range(N_SIGNALS) if self.valid_prev[i]]
            if len(two) == 2:
                i, j = two
                # for each of the two whose own[] is 1; when both trip at once,
                # each is the other's partner (docs/voter.md 5.5)
                if self.own[i]:
                    self.pair[j] = True
                    self.partner[j] = i
                if self.own[j]:
                    self.pair[i] = True
                    self.partner[i] = j
            for j in range(N_SIGNALS):
                p = self.partner[j]
                if self.pair[j] and not self.own[j] and (p is None or not self.own[p]):
                    self.pair[j] = False
                    self.partner[j] = None
        return [self.own[i] or self.pair[i] for i in range(N_SIGNALS)]

    def _oscillatory_faults(
        self,
        flagged: list[bool],
        rng: list[bool],
        miscompare: list[bool],
        confirmed_split: bool,
        oscillating: list[bool],
        reset: bool,
    ) -> tuple[list[bool], list[bool]]:
        """2.3.4 part 3 (docs step 6): one of at least three valid signals oscillates."""
        ob = [
            self.valid_prev[i]
            and not flagged[i]
            and not rng[i]
            and not miscompare[i]
            and not confirmed_split
            for i in range(N_SIGNALS)
        ]
        possible = [False] * N_SIGNALS
        if reset:
            self.oc = [0] * N_SIGNALS
            self.osc_confirmed = [False] * N_SIGNALS
            return possible, list(self.osc_confirmed)
        for i in range(N_SIGNALS):
            others = [j for j in range(N_SIGNALS) if j != i]
            others_osc = sum(1 for j in others if ob[j] and oscillating[j])
            others_calm = sum(1 for j in others if ob[j] and not oscillating[j])
            cond = ob[i] and oscillating[i] and others_osc == 0 and others_calm >= 2
            if self.osc_confirmed[i]:
                if oscillating[i]:
                    continue  # latched until the signal stops oscillating
                # READING: in the cycle the latch is released, the rule below
                # runs as for an unconfirmed signal (cond is False: oc = 0).
                self.osc_confirmed[i] = False
            if cond:
                self.oc[i] += 1
                if self.oc[i] > self.n_osc_confirm:
                    self.osc_confirmed[i] = True
                else:
                    possible[i] = True
            else:
                self.oc[i] = 0
        return possible, list(self.osc_confirmed)

    def _consolidation(self, fault: list[bool], reset: bool) -> list[bool]:
        """2.4 (docs step 7): persistence before the drop, healing time before the return."""
        for i in range(N_SIGNALS):
            if reset:
                self.latched[i] = False
                self.pc[i] = 0
                self.hc[i] = 0
            if fault[i]:
                self.hc[i] = 0
                self.pc[i] += 1
                if self.pc[i] > self.n_cons:
                    self.latched[i] = True
            else:
                self.pc[i] = 0
                if self.latched[i]:
                    self.hc[i] += 1
                    if self.hc[i] > self.n_healing:
                        self.latched[i] = False
                        self.hc[i] = 0
        return [not self.latched[i] for i in range(N_SIGNALS)]

    def _instantaneous_miscompare(
        self,
        valid: list[bool],
        flagged: list[bool],
        rng: list[bool],
        osc: list[bool],
        suspected: bool,
        confirmed: bool,
        reset: bool,
    ) -> list[bool]:
        """2.3.2 / R-D-4 (docs step 8): only among this cycle's valid signals, >= 3 of them.

        A possible oscillatory fault is not a fault (2.3.4): that signal is one of them.
        """
        cand = [
            valid[i] and not (flagged[i] or rng[i] or osc[i]) and not suspected and not confirmed
            for i in range(N_SIGNALS)
        ]
        if reset or not self.primed or sum(cand) < 3:
            return [False] * N_SIGNALS
        thr = self.p.miscompare.instant_threshold
        return [
            cand[i] and abs(self.sample[i] - self.voted) > thr  # type: ignore[operator]
            for i in range(N_SIGNALS)
        ]

    def _vote(
        self,
        valid: list[bool],
        inst: list[bool],
        possible: list[bool],
        suspected: bool,
        confirmed: bool,
    ) -> tuple[list[bool], float, int, bool]:
        """2.5 (docs step 9): median of the used signals; frozen when none is used."""
        for i in range(N_SIGNALS):
            # 2.3.4: a possible oscillatory fault keeps the signal's last value
            if not (possible[i] and self.vote_value[i] is not None):
                self.vote_value[i] = self.sample[i]
        used = [
            valid[i]
            and not inst[i]
            and not suspected
            and not confirmed
            # READING: a signal that never had a value cannot be voted; this only
            # matters when consolidation.persistence_s > 0 keeps it valid while
            # it is flagged for having no value (docs 9.2 does not say).
            and self.vote_value[i] is not None
            for i in range(N_SIGNALS)
        ]
        quality = sum(used)
        newly_primed = False
        if quality > 0:
            self.voted = median([self.vote_value[i] for i in range(N_SIGNALS) if used[i]])  # type: ignore[misc]
            newly_primed = not self.primed
            self.primed = True
        return used, self.voted, quality, newly_primed

    def _fade(self, used: list[bool], voted: float, reset: bool, newly_primed: bool) -> float:
        """2.6 (docs step 10): Eq. (1) from the previous output after a change of the used set."""
        changed = used != self.used_prev
        self.used_prev = list(used)
        if reset or newly_primed or self.transition_s == 0:
            # READING: these also cancel a transition that was running.
            self.fading = False
            self.faded = voted
            return self.faded
        if changed:
            self.fading = True
            self.k_e = self.k
            self.w_e = self.faded  # faded(k-1)
        if self.fading:
            r = (self.k - self.k_e) * self.fade_step
            if r < 1:
                self.faded = voted * r + self.w_e * (1 - r)
            else:
                self.fading = False
                self.faded = voted
        else:
            self.faded = voted
        return self.faded

    # ------------------------------------------------------------------ cycle
    def step(
        self, values: Sequence[float], validities: Sequence[bool], reset: bool
    ) -> dict[str, object]:
        """One execution cycle, modules in the order of docs/voter.md."""
        x = [float(v) for v in values]
        iv = [bool(v) for v in validities]
        reset = bool(reset)
        if len(x) != N_SIGNALS or len(iv) != N_SIGNALS:
            raise ValueError("four values and four validities are needed")

        # 1. flagged faults: a non-finite sample counts as input validity 0
        ivf = [iv[i] and math.isfinite(x[i]) for i in range(N_SIGNALS)]
        # 0. re-acquisition (R-D-21): after more than n_reacq cycles with every input
        # validity 0, a cycle with a valid signal starts as at power-on
        reacquired = False
        if any(ivf):
            if self.n_reacq is not None and self.outage > self.n_reacq:
                self._power_on()
                reacquired = True
            self.outage = 0
        else:
            self.outage += 1
        flagged = self._flagged_window(ivf)
        # 2. range check and the value hold, then complete 1.3
        rng = self._range_check(x, ivf, reset)
        flagged = [flagged[i] or self.sample[i] is None for i in range(N_SIGNALS)]
        # 3. oscillation detector
        oscillating = self._oscillation_detector()
        # 4. split scenario; it retains the miscompare filters, as a confirmed split does
        scenario = self._split_scenario(flagged, rng, reset)
        confirmed_before = self.split_confirmed and not reset
        # 5. persistent miscompare
        miscompare = self._persistent_miscompare(flagged, rng, scenario, confirmed_before, reset)
        # 6. oscillatory faults
        possible, osc = self._oscillatory_faults(
            flagged, rng, miscompare, confirmed_before, oscillating, reset
        )
        # 6b. split suspicion and confirmation
        suspected, confirmed = self._split_persistence(scenario, miscompare, osc, reset)
        # 7. validity consolidation
        fault = [
            flagged[i] or rng[i] or miscompare[i] or osc[i] or confirmed for i in range(N_SIGNALS)
        ]
        valid = self._consolidation(fault, reset)
        # 8. instantaneous miscompare
        inst = self._instantaneous_miscompare(valid, flagged, rng, osc, suspected, confirmed, reset)
        # 9. vote
        used, voted, quality, newly_primed = self._vote(valid, inst, possible, suspected, confirmed)
        # 10. fading
        faded = self._fade(used, voted, reset, newly_primed)

        self.valid_prev = list(valid)
        self.k += 1
        return {
            "voted": voted,
            "faded": faded,
            "quality": quality,
            "split_suspected": suspected,
            "split_confirmed": confirmed,
            "reacquired": reacquired,
            "valid": valid,
            "inst": inst,
            "miscompare": miscompare,
            "range": rng,
            "flagged": flagged,
            "osc_possible": possible,
            "osc": osc,
            "used": used,
        }


#: Output keys, in the output CSV's column order (``used`` last).
SCALAR_KEYS = ("voted", "faded", "quality", "split_suspected", "split_confirmed", "reacquired")
SIGNAL_KEYS = (
    "valid",
    "inst",
    "miscompare",
    "range",
    "flagged",
    "osc_possible",
    "osc",
    "used",
)
