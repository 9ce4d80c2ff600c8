"""An outage on python-can's udp_multicast interface, in a network namespace of our own.

The interface carrying the multicast group (``lo`` here) going down takes the
group's route with it: sends fail with ENETUNREACH and reopening fails with
ENODEV until the route is back. That must be one outage (one warning, one
``bus_lost``/``bus_restored`` pair), never a send retried until the cycle's
budget runs out on every cycle (which made every cycle an overrun).

Runs only inside ``unshare -n`` (a fresh namespace, root): multicast in the
default namespace would leave the machine.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from kit import write_config

pytest.importorskip("msgpack")  # python-can's udp_multicast needs it

SETUP = "ip link set lo up; ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo"

SCRIPT = textwrap.dedent(
    """
    import json, logging, subprocess, sys, time
    import can
    from gateway.canbus.bus import GatewayBus
    from gateway.files.config import BusConfig

    def sh(cmd):
        subprocess.run(cmd, shell=True, check=True)

    sh(sys.argv[1])
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    gw = GatewayBus.open(BusConfig("udp_multicast", "239.74.163.2", resume_s=0.2))
    msg = can.Message(arbitration_id=0x300, data=bytes(8), is_extended_id=False)
    sent = down_sent = after_up = 0
    # 10 ms cycles: up for 50, down for 80, then up until 20 sends went through again
    # (on a loaded machine the reopen may take more cycles: a bound of 30 s, not 0.2)
    k, give_up = 0, None
    while after_up < 20 and (give_up is None or time.monotonic() < give_up):
        now = time.monotonic()
        if k == 50:
            sh("ip link set lo down")
        if k == 130:
            sh(sys.argv[1])
            give_up = time.monotonic() + 30
        gw.maybe_reconnect(now)
        ok = gw.send(msg, now + 0.01)
        sent += ok
        down_sent += ok and 50 <= k < 130
        after_up += ok and k >= 130
        k += 1
        time.sleep(0.01)
    print(json.dumps({**gw.stats.as_dict(), "ok": sent, "down_sent": down_sent,
                      "after_up": after_up, "connected": gw.connected}))
    """
)


def in_namespace(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    unshare = shutil.which("unshare")
    if unshare is None:
        pytest.skip("no unshare")
    probe = subprocess.run([unshare, "-n", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("cannot create a network namespace here (needs root)")
    return subprocess.run([unshare, "-n", *argv], capture_output=True, text=True, timeout=timeout)


def test_lo_down_is_one_outage_without_retries() -> None:
    out = in_namespace(sys.executable, "-c", SCRIPT, SETUP)
    assert out.returncode == 0, out.stderr
    stats = json.loads(out.stdout.strip().splitlines()[-1])
    assert stats["down_sent"] == 0
    assert stats["disconnects"] == 1 and stats["reconnects"] == 1, stats
    # the old behaviour: ENETUNREACH was retried until the budget, every cycle
    assert stats["send_retries"] == 0, stats
    assert stats["connected"] and stats["after_up"] == 20, stats
    assert stats["ok"] >= 50 + 20, stats  # before the outage every send went through
    lost = [line for line in out.stderr.splitlines() if "interface lost" in line]
    back = [line for line in out.stderr.splitlines() if "interface back" in line]
    assert len(lost) == 1 and len(back) == 1, out.stderr
    assert "Network is unreachable" in lost[0]


def test_the_daemon_logs_and_records_one_outage(tmp_path: Path) -> None:
    record = tmp_path / "rec.sqlite"
    config = write_config(
        tmp_path,
        record=str(record),
        bus={"interface": "udp_multicast", "channel": "239.74.163.2", "resume_s": 0.2},
    )
    script = textwrap.dedent(
        f"""
        set -e
        {SETUP}
        {sys.executable} -m gateway run -c {config} --duration 6 2>{tmp_path}/err.log &
        until grep -q "INFO quadvote: running" {tmp_path}/err.log; do sleep 0.1; done
        sleep 1; ip link set lo down; sleep 1; {SETUP}
        wait $!
        """
    )
    out = in_namespace("bash", "-c", script)
    err = (tmp_path / "err.log").read_text()
    assert out.returncode == 0, out.stderr + err
    assert err.count("interface lost") == 1 and err.count("interface back") == 1, err
    from gateway.files.record import read_events

    kinds = [e.kind for e in read_events(record)]
    assert kinds.count("bus_lost") == 1 and kinds.count("bus_restored") == 1, kinds
    # (the overruns the old retries caused are a wall-clock matter: the test above
    # counts the retries themselves, which a loaded machine does not change)
