"""Soak: the gateway on the virtual bus for millions of input frames, faults and junk mixed in.

    python bench/soak.py                       # 10 million input frames (several minutes)
    python bench/soak.py --frames 500000       # quick

The gateway is built as the daemon builds it (:func:`gateway.daemon.builder.build` on
the bench config, the virtual bus, the record behind its writer thread) and
driven by the stepping core on virtual time, as fast as the machine goes: the
run is the same on a loaded machine, and 10 million frames take minutes, not
the 2.3 hours they would take at 100 Hz.

Traffic, per 100 Hz cycle: the twelve sensor frames of the three variables,
sent through a python-can ``virtual`` bus and received by the gateway's own bus
object, plus, in a schedule that repeats every 60 s of bus time:

- faults: a lane off by a large offset (miscompare declared), a lane out of
  range, a lane silent (timeout), a lane frozen (same value, validity kept);
- a Reset pulse (0 -> 1 -> 0) of each variable once per cycle of the schedule;
- a local Reset request (``quadvote reset``'s, put in the stepping core's inbox as
  the socket's thread puts it) every 45 s of bus time, all variables;
- foreign traffic: frames of ids the gateway does not read (about one per cycle);
- bad frames: the gateway's ids with a wrong length, remote frames and error
  frames (about one in fifty cycles each).

It reports:

- memory after warm-up (the first 10 % of the frames): the peak RSS, the RSS
  growth from the end of warm-up to the end, and the growth tracemalloc counts
  over the same span (with the three largest growing allocation sites);
- missed cycles: the stepping core's slots against its steps; every slot has
  exactly one step, so ``slots - steps`` and ``missed_deadlines`` must be 0;
- the record: every fault event the pipeline produced must be a row of the
  record once the writer has closed (counted by kind), none dropped or failed;
- the local Reset requests: every one answered at a step.
"""

from __future__ import annotations

import argparse
import os
import resource
import sqlite3
import sys
import tempfile
import time
import tracemalloc
from collections import Counter
from pathlib import Path
from typing import Any

import can

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CYCLE_S = 60.0  # the fault schedule repeats every minute of bus time
LOCAL_RESET_S = 45.0  # a local Reset request this often (bus time)
FOREIGN_IDS = (0x050, 0x123, 0x3A0, 0x5FF, 0x7DF)


def load_average() -> str:
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def rss_kib() -> int:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * (resource.getpagesize() // 1024)


def build(record: Path, rate_hz: float) -> Any:
    import yaml

    from gateway.daemon.builder import build as build_gateway
    from gateway.files.config import parse_config

    base = ROOT / "config"
    data = yaml.safe_load((base / "bench.yaml").read_text())
    data["bus"] = {"interface": "virtual", "channel": f"soak-{time.monotonic_ns()}"}
    data["record"] = str(record)
    data["reset_policy"] = {"min_interval_s": 1.0}
    if rate_hz != data["rate_hz"]:
        raise SystemExit("error: the soak runs the bench config at its own rate")
    return build_gateway(parse_config(data, str(record.with_suffix(".yaml")), base))


class Traffic:
    """The frames of one cycle: sensors with the fault schedule, Resets, foreign, bad."""

    def __init__(self, gw: Any) -> None:
        from gateway.canbus.codec import InputEncoder
        from gateway.canbus.dbc import physical_limits

        self.config = gw.config
        self.db = gw.db
        self.encoder = InputEncoder(gw.config, gw.db)
        self.period = 1.0 / gw.config.rate_hz
        self.nominal = []
        for var in gw.config.variables:
            lo, hi = var.params.range.lower, var.params.range.upper
            mid, span = (lo + hi) / 2, hi - lo
            self.nominal.append([mid + span * d for d in (0.002, -0.002, 0.001, -0.001)])
        self.reset = gw.db.get_message_by_name("QV_Reset")
        self.reset_signals = [s.name for s in self.reset.signals]
        self.schedule = round(CYCLE_S / self.period)  # cycles in one round of the schedule
        self._made: dict[int, list[can.Message]] = {}
        # a value above the range limit that the sensor signal can still carry
        self.beyond = []
        for var in gw.config.variables:
            sensor = var.sensors[2]
            sig = gw.db.get_message_by_name(sensor.message).get_signal_by_name(sensor.value)
            hi, span = var.params.range.upper, var.params.range.upper - var.params.range.lower
            self.beyond.append(min(hi + 0.02 * span, physical_limits(sig)[1]))
        self.ids = sorted(
            {
                gw.db.get_message_by_name(s.message).frame_id
                for v in gw.config.variables
                for s in v.sensors
            }
        )

    def cycle(self, k: int) -> list[can.Message]:
        """The frames of cycle ``k``: made once per cycle of the schedule, then reused (the
        virtual bus copies what it sends), so the run measures the gateway, not cantools'
        encoder. Nothing checks the sensors' counters here."""
        c = k % self.schedule
        frames = self._made.get(c)
        if frames is None:
            frames = self._made[c] = self._cycle(c)
        return frames

    def _cycle(self, k: int) -> list[can.Message]:
        t = (k * self.period) % CYCLE_S  # time in the schedule
        frames: list[can.Message] = []
        for v, var in enumerate(self.config.variables):
            vals = list(self.nominal[v])
            ok = [True] * 4
            lo, hi = var.params.range.lower, var.params.range.upper
            span = hi - lo
            phase = (t + 12.0 * v) % CYCLE_S  # each variable's faults at other times
            if 2.0 <= phase < 6.0:  # lane 2 off by a large offset: miscompare
                vals[1] += 0.2 * span
            elif 10.0 <= phase < 12.0:  # lane 3 out of range
                vals[2] = self.beyond[v]
            elif 20.0 <= phase < 21.0:  # lane 4 invalid
                ok[3] = False
            lane_frames = self.encoder.encode(v, vals, ok)
            if 30.0 <= phase < 31.5:  # lane 1 silent: timeout
                lane_frames = lane_frames[1:]
            frames.extend(lane_frames)
        # the Reset message every 10 cycles at 0; every 20 s a pulse 0, 1, 0 for one variable
        c = k % self.schedule
        r = c % 2000
        if k % 10 == 0 or r in (1500, 1501, 1502):
            bits = dict.fromkeys(self.reset_signals, 0)
            if r == 1501:
                bits[f"QV_Reset_{self.config.variables[(c // 2000) % 3].name}"] = 1
            frames.append(
                can.Message(
                    arbitration_id=self.reset.frame_id,
                    data=self.reset.encode(bits),
                    is_extended_id=False,
                )
            )
        # foreign traffic, one frame a cycle
        arb = FOREIGN_IDS[k % len(FOREIGN_IDS)]
        frames.append(
            can.Message(arbitration_id=arb, data=bytes([k & 0xFF] * 8), is_extended_id=False)
        )
        # bad frames: wrong length, remote, error
        if k % 50 == 7:
            frames.append(
                can.Message(
                    arbitration_id=self.ids[k % len(self.ids)],
                    data=b"\x01\x02",
                    is_extended_id=False,
                )
            )
        if k % 50 == 23:
            frames.append(
                can.Message(
                    arbitration_id=self.ids[k % len(self.ids)],
                    is_remote_frame=True,
                    dlc=4,
                    is_extended_id=False,
                )
            )
        if k % 50 == 41:
            frames.append(
                can.Message(arbitration_id=0x00000004, is_error_frame=True, data=bytes(8))
            )
        return frames


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=10_000_000, help="input frames to send")
    ap.add_argument(
        "--warmup", type=float, default=0.1, help="share of the frames before measuring"
    )
    args = ap.parse_args()

    from gateway.canbus.clock import Clock
    from gateway.core.pipeline import FaultEvent
    from gateway.core.reset import LocalRequest, Peer, ResetInbox

    tmp = Path(tempfile.mkdtemp(prefix="quadvote-soak-"))
    record = tmp / "soak.sqlite"
    gw = build(record, 100.0)
    virtual_now = [0.0]
    clock = Clock()
    clock.now = lambda: virtual_now[0]  # the record's wall times follow the bus time
    writer = gw.open_record(clock)
    stepper = gw.stepper(0.0)
    stepper.resets = inbox = ResetInbox()
    peer = Peer(os.getpid(), os.getuid(), os.getgid(), "soak")
    waiting: list[LocalRequest] = []
    local: Counter[str] = Counter()
    traffic = Traffic(gw)
    channel = gw.config.bus.channel
    sender = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    receiver = can.Bus(interface="virtual", channel=channel)
    period = traffic.period

    produced: Counter[str] = Counter()
    sent = 0
    k = 0
    warm_at = int(args.frames * args.warmup)
    warm: dict[str, Any] | None = None
    started = time.perf_counter()
    frame_spacing = period / 40  # the cycle's frames within its first quarter

    def handle(step: Any) -> None:
        if waiting and waiting[0].answered.is_set():
            for req in waiting:
                answer = req.answer
                assert answer is not None and not answer.error, answer
                local["answered"] += 1
                local["applied"] += sum(ok for _, ok, _ in answer.decisions)
                local["refused"] += sum(not ok for _, ok, _ in answer.decisions)
            waiting.clear()
        events: list[FaultEvent] = step.result.events
        if events:
            for e in events:
                produced[e.kind] += 1
            if writer is not None:
                writer.append(events)

    try:
        while sent < args.frames:
            t0 = k * period + 0.3 * period
            for j, frame in enumerate(traffic.cycle(k)):
                sender.send(frame)
                msg = receiver.recv(0)
                assert msg is not None
                t = t0 + j * frame_spacing
                virtual_now[0] = t
                if t >= stepper.deadline:
                    for step in stepper.advance_to(t):
                        handle(step)
                step = stepper.feed(msg, t)
                if step is not None:
                    handle(step)
                sent += 1
            k += 1
            if k % round(LOCAL_RESET_S / period) == 0:
                request = LocalRequest(None, peer)
                inbox.put(request)
                waiting.append(request)
                local["asked"] += 1
            if warm is None and sent >= warm_at:
                tracemalloc.start(1)
                warm = {
                    "rss": rss_kib(),
                    "snap": tracemalloc.take_snapshot(),
                    "sent": sent,
                    "t": time.perf_counter(),
                }
            if k % 20_000 == 0:
                rate = sent / (time.perf_counter() - started)
                mib = rss_kib() / 1024
                traced = tracemalloc.get_traced_memory()[0] / 1024 if warm is not None else 0.0
                print(
                    f"  {sent:>10,} frames, {k:,} cycles, {rate:,.0f}/s, RSS {mib:.1f} MiB, "
                    f"traced {traced:.0f} KiB"
                )
                sys.stdout.flush()
        end_t = (k + 1) * period
        virtual_now[0] = end_t
        for step in stepper.advance_to(end_t):
            handle(step)
        assert warm is not None
        snap = tracemalloc.take_snapshot()
        traced_now, _ = tracemalloc.get_traced_memory()
        growth = sum(s.size_diff for s in snap.compare_to(warm["snap"], "filename"))
        top = [s for s in snap.compare_to(warm["snap"], "lineno") if s.size_diff > 0][:3]
        rss_end = rss_kib()
        tracemalloc.stop()
    finally:
        sender.shutdown()
        receiver.shutdown()
        wstats = None
        if writer is not None:
            writer.close()
            wstats = writer.stats
    elapsed = time.perf_counter() - started

    conn = sqlite3.connect(f"file:{record}?mode=ro", uri=True)
    recorded = Counter(
        dict(conn.execute("SELECT kind, count(*) FROM events GROUP BY kind").fetchall())
    )
    conn.close()
    st = stepper.stats
    pst = stepper.pipeline.stats
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    print()
    hours = k * period / 3600
    print(f"soak: {sent:,} input frames in {k:,} cycles ({hours:.2f} h of bus time)")
    print(f"  {elapsed:.0f} s, {sent / elapsed:,.0f} frames/s, load average {load_average()}")
    print(f"memory after warm-up ({warm['sent']:,} frames):")
    rss0, drss = warm["rss"] / 1024, (rss_end - warm["rss"]) / 1024
    rss1 = rss_end / 1024
    print(f"  peak RSS {peak / 1024:.1f} MiB; RSS {rss0:.1f} -> {rss1:.1f} MiB ({drss:+.2f})")
    print(
        f"  tracemalloc growth {growth / 1024:+.1f} KiB over {sent - warm['sent']:,} frames "
        f"({traced_now / 1024:.0f} KiB traced at the end)"
    )
    for s in top:
        print(f"    {s.size_diff / 1024:+8.1f} KiB  {s.traceback.format()[-1].strip()}")
    print("cycles (the stepping core's slots):")
    print(
        f"  slots {st.slots:,}, steps {st.steps:,}, missed {st.slots - st.steps:,}, "
        f"skipped deadlines {st.missed_deadlines}"
    )
    print("frames the pipeline saw:")
    print(
        f"  {pst.frames:,}: accepted {pst.accepted:,}, unknown id {pst.unknown_id:,}, wrong length "
        f"{pst.bad_length:,}, remote {pst.remote:,}, error frames {pst.error_frames:,}, "
        f"undecodable {pst.undecodable:,}"
    )
    print("fault events produced -> rows in the record:")
    ok = True
    for kind in sorted(set(produced) | {k for k in recorded if k in produced}):
        mark = "" if recorded.get(kind, 0) == produced[kind] else "   MISMATCH"
        ok &= not mark
        print(f"  {kind:<16} {produced[kind]:>8,} -> {recorded.get(kind, 0):>8,}{mark}")
    if wstats is not None:
        print(
            f"  writer: {wstats.written:,} entries written, {wstats.dropped} dropped, "
            f"{wstats.errors} errors, {wstats.retries} retries"
        )
    print(
        f"local Resets: {local['asked']} asked, {local['answered']} answered "
        f"({local['applied']} variables reset, {local['refused']} refused)"
    )
    answered = local["answered"] == local["asked"] - len(waiting)
    flat = growth < 1024 * 1024 and (rss_end - warm["rss"]) < 8 * 1024
    missed = st.slots - st.steps + st.missed_deadlines
    print()
    print(
        f"memory flat: {'yes' if flat else 'NO'}; missed cycles: {missed}; "
        f"every fault event recorded: {'yes' if ok else 'NO'}"
    )
    return 0 if flat and ok and answered and missed == 0 and pst.frames == sent else 1


if __name__ == "__main__":
    raise SystemExit(main())
