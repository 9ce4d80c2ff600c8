"""A bench in one process, for ``quadvote monitor`` under a pseudo-terminal.

python-can's ``virtual`` bus reaches only the buses of its own process, so the
gateway (the live loop, its local Reset socket), the sensors (the simulator's
frames played on the wall clock by ``quadvote play``'s player) and ``quadvote
monitor`` run here together, each on its own bus of one virtual channel; the
monitor is the real command (``gateway.cli.main``) on this process's terminal.

    python tests/kit/monitor_bench.py CONFIG SCENARIO [monitor arguments ...]

Exits with the monitor's status. The gateway's log goes to ``$MONITOR_BENCH_LOG``
(default: nowhere), never onto the screen under test.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' kit


def main(argv: list[str]) -> int:
    from gateway.cli import main as quadvote
    from gateway.core.reset import ResetInbox
    from gateway.files.config import load_config
    from gateway.tools.simulate import load_scenario
    from kit.live import Sensors, make_rig, run_in_thread

    config_path, scenario, *rest = argv
    logging.basicConfig(filename=os.environ.get("MONITOR_BENCH_LOG", os.devnull), force=True)
    inbox = ResetInbox()
    rig = make_rig(config=load_config(config_path), resets=inbox)
    server = rig.gw.open_reset_server(inbox)
    thread = run_in_thread(rig.loop)
    sensors = Sensors(rig, load_scenario(scenario))
    sensors.start()
    try:
        return quadvote(
            [
                "monitor",
                "-c",
                config_path,
                "--interface",
                "virtual",
                "--channel",
                rig.channel,
                *rest,
            ]
        )
    finally:
        sensors.stop()
        rig.loop.request_stop()
        thread.join(5.0)
        if server is not None:
            server.close()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
