"""End-to-end latency on a real kernel vcan: last sensor frame -> voted frame, and cangw.

    tests/bench/run --bench                     # in the bench VM (or natively on vcan)
    tests/bench/run --bench -- --cycles 600     # longer

The daemon (``python -m gateway run``, frame-triggered mode, the vcan bench's
5 Hz config) votes AOA, PITCH_RATE and AIRSPEED; ``canplayer`` plays the twelve
sensor frames of each cycle, then one probe frame (id 0x7E0). The kernel's own
CAN gateway, ``cangw`` (module can-gw), forwards every probe to id 0x7E1 on the
same interface (``-i``: back to where it came from; ``-e``: echoed to local
sockets): the floor, the cost of a frame crossing the kernel with nothing
computed. ``candump -L`` timestamps every frame on the way in (the kernel's
receive time), so both latencies are differences of timestamps of one clock:

* gateway: the cycle's last sensor frame -> its AOA_Vote frame (the step is
  triggered by that last frame, then the three outputs and the status go out);
* floor: probe 0x7E0 -> its forwarded copy 0x7E1.

Prints p50/p99/max of each and their ratios. Both run at once on the same CPU:
in the VM that CPU is emulated (TCG), so the ratio is the figure to compare,
not the microseconds.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
# the project before this directory (bench/gateway.py would shadow the package)
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "bench")]

import vcankit as vk  # noqa: E402

PROBE, FORWARDED = 0x7E0, 0x7E1


def write_log(path: Path, cycles: int, config, db) -> None:  # type: ignore[no-untyped-def]
    """The steady sensor cycles with a probe frame after each cycle's twelve."""
    vk.write_log(path, [vk.Cycle(vk.steady_rows(config), [[True] * 4] * 3)] * cycles, config, db)
    lines = path.read_text().splitlines()
    out = []
    for i, line in enumerate(lines):
        out.append(line)
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        t = line.split()[0]
        if (
            "#" in line
            and not line.split()[2].startswith("7F0")
            and (not nxt or nxt.split()[0] != t)
        ):
            # the last frame of a cycle: the probe, 200 us later (canplayer's clock)
            ts = float(t[1:-1]) + 0.0002
            out.append(f"({ts:.6f}) {vk.IFACE} {PROBE:03X}#{len(out) % 256:02X}")
    path.write_text("\n".join(out) + "\n")


def cost(cycles: int) -> int:
    """The loop in this process on vcan, steady sensors from canplayer: CPU per cycle."""
    from gateway.daemon import builder
    from gateway.daemon.loop import Loop

    tmp = Path(tempfile.mkdtemp(prefix="bench-vcan-"))
    config, db = vk.load_vm()
    sensors = tmp / "steady.log"
    vk.write_log(sensors, [vk.Cycle(vk.steady_rows(config), [[True] * 4] * 3)] * 50, config, db)
    play = vk.player(sensors, tmp, loop=True)
    try:
        gw = builder.load(vk.config_vm(tmp), channel=vk.IFACE)
        bus = gw.open_bus()
        loop = Loop.of(gw, bus)
        t0 = time.process_time()
        stats = loop.run(cycles / vk.RATE_HZ)
        cpu = time.process_time() - t0
        bus.shutdown()
    finally:
        play.stop()
    s = stats.summary()
    print(
        f"loop cost: {stats.steps} steps, {stats.overruns} overruns, "
        f"cpu/cycle p50 {s['cpu_p50'] * 1e3:.1f} ms p99 {s['cpu_p99'] * 1e3:.1f} ms, "
        f"process cpu {cpu / max(stats.steps, 1) * 1e3:.1f} ms/step, frames in {stats.frames_in}"
    )
    return 0


def stats(x: np.ndarray) -> tuple[float, float, float]:
    if not len(x):
        return math.nan, math.nan, math.nan
    return float(np.percentile(x, 50)), float(np.percentile(x, 99)), float(x.max())


#: below this share of the cycles' samples the figures are printed marked INCOMPLETE,
#: and the exit code is 1: a run that lost a tenth of its samples measured something else
COMPLETE = 0.9


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=300, help="sensor cycles (5 Hz)")
    parser.add_argument(
        "--cost", action="store_true", help="only the loop's CPU per cycle here, in-process"
    )
    args = parser.parse_args()
    if args.cost:
        return cost(args.cycles)
    reason = vk.missing()
    if reason:
        print(f"error: no vcan here: {reason} (run it with tests/bench/run --bench)")
        return 2
    subprocess.run(["modprobe", "can-gw"], check=False)
    tmp = Path(tempfile.mkdtemp(prefix="bench-vcan-"))
    config, db = vk.load_vm()
    sensors = tmp / "sensors.log"
    write_log(sensors, args.cycles, config, db)
    rule = [
        "-s", vk.IFACE, "-d", vk.IFACE, "-i", "-e",
        "-f", f"{PROBE:03X}:7FF", "-m", f"SET:I:{FORWARDED:03X}.0.0000000000000000",
    ]  # fmt: skip
    subprocess.run(["cangw", "-A", *rule], check=True)
    try:
        with vk.bench(tmp) as procs:
            cap = procs[0]
            daemon = vk.Daemon(vk.config_vm(tmp, mode="frame"), tmp)
            procs.append(daemon)
            time.sleep(2.0)
            play = vk.player(sensors, tmp)
            procs.append(play)
            play.proc.wait(args.cycles * 0.2 + 120)
            time.sleep(0.5)
            daemon.stop()
            frames = cap.frames()
    finally:
        subprocess.run(["cangw", "-D", *rule], check=False)
    sensor_ids = {
        db.get_message_by_name(s.message).frame_id for v in config.variables for s in v.sensors
    }
    vote = db.get_message_by_name("AOA_Vote").frame_id
    gw, floor = [], []
    last_sensor = None
    probe_t = None
    for f in frames:
        i = f.msg.arbitration_id
        if i in sensor_ids:
            last_sensor = f.t
        elif i == vote and last_sensor is not None:
            gw.append(f.t - last_sensor)
            last_sensor = None
        elif i == PROBE:
            probe_t = f.t
        elif i == FORWARDED and probe_t is not None:
            floor.append(f.t - probe_t)
            probe_t = None
    g, fl = np.array(gw), np.array(floor)
    complete = len(g) >= COMPLETE * args.cycles and len(fl) >= COMPLETE * args.cycles
    gs, fs = stats(g), stats(fl)
    where = "QEMU TCG guest" if os.environ.get("QV_IN_VM") else "this host"
    mark = "" if complete else " -- INCOMPLETE"
    print(f"bench/vcan.py: {args.cycles} cycles at 5 Hz, frame mode, on {where}{mark}")
    print(f"{'':26}{'p50':>10}{'p99':>10}{'max':>10}   (ms, candump timestamps)")
    print(f"{'gateway (last in -> vote)':26}" + "".join(f"{x * 1e3:10.3f}" for x in gs))
    print(f"{'cangw (floor)':26}" + "".join(f"{x * 1e3:10.3f}" for x in fs))
    print(
        f"{'ratio':26}"
        + "".join(f"{a / b if b else math.nan:10.1f}" for a, b in zip(gs, fs, strict=True))
    )
    print(f"samples: {len(g)} votes, {len(fl)} forwards of {args.cycles} cycles; files in {tmp}")
    if not complete:
        print(
            f"INCOMPLETE: fewer than {COMPLETE:.0%} of the cycles gave a sample "
            f"({len(g)} votes, {len(fl)} forwards of {args.cycles}): the figures above are "
            "of the samples that arrived, not of the run"
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
