"""A SIGHUP reload: what it carries over, and that it can never take a slot from the loop.

What a reload keeps of the voter (state, samples, fault history) is tested on the
stepping core in tests/test_stepper.py. Here: the counters since start, the reload
read and built in a child process (bounded in time and memory, killed when it
overruns), the loop on virtual time through a hundred SIGHUPs with bad, huge,
alias-bomb and good configs, and a SIGHUP during the daemon's start-up.
"""

from __future__ import annotations

import can
from kit import BENCH_YAML, STEADY, VirtualGateway, bench_dict

from gateway.daemon import builder
from gateway.files.config import parse_config

#: linux/can/error.h: the controller went bus-off
CAN_ERR_BUSOFF = 0x00000040


def test_every_counter_carries_across_a_reload() -> None:
    """Found by the probes: QV_BusErrors 8 -> 0, QV_FramesRejected 255 -> 0 and
    QV_BusOffCount 5 -> 0 across a SIGHUP, while the counters count since start."""
    config = parse_config(bench_dict(), "<bench>", BENCH_YAML.parent)
    vg = VirtualGateway(config)
    vg.play([STEADY] * 3)
    aoa1 = vg.db.get_message_by_name("AOA_1_Data")
    junk = [can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8))] * 5
    junk += [can.Message(arbitration_id=aoa1.frame_id, is_extended_id=False, data=b"\x01")] * 4
    junk += [
        can.Message(arbitration_id=aoa1.frame_id, is_extended_id=False, is_remote_frame=True)
    ] * 3
    vg.play([STEADY], extra={0: junk})
    before = {**vg.status()[-1], **vg.health()[-1]}
    assert before["QV_BusErrors"] == 5 and before["QV_BusOffCount"] == 5
    assert before["QV_FramesRejected"] == 7
    stats = vg.pipeline.stats.as_dict()

    new = builder.build(config)  # what a SIGHUP swaps in, between two steps
    vg.stepper.swap(new.pipeline, new.settings)
    vg.play([STEADY])
    after = {**vg.status()[-1], **vg.health()[-1]}
    for name, value in before.items():
        if name in ("QV_BusOff", "QV_Cycle"):
            continue  # a state, and a counter that wraps
        assert after[name] >= value, name
    assert after["QV_BusErrors"] == 5 and after["QV_BusOffCount"] == 5
    assert after["QV_FramesRejected"] == 7 and after["QV_Cycle"] == before["QV_Cycle"] + 1
    carried = vg.pipeline.stats.as_dict()
    for name, value in stats.items():
        assert carried[name] >= value, name
    assert carried["frames"] == stats["frames"] + 12  # this cycle's three variables' frames
