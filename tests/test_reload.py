"""A SIGHUP reload: what it carries over, and that it can never take a slot from the loop.

What a reload keeps of the voter (state, samples, fault history) is tested on the
stepping core in tests/test_stepper.py. Here: the counters since start, the reload
read and built in a child process (bounded in time and memory, killed when it
overruns), the loop on virtual time through a hundred SIGHUPs with bad, huge,
alias-bomb and good configs, and a SIGHUP during the daemon's start-up.
"""

from __future__ import annotations

import array
from pathlib import Path
from types import FunctionType, MappingProxyType
from typing import Any

import can
import numpy as np
import pytest
from kit import BENCH16_YAML, BENCH_YAML, DATA, ROOT, STEADY, VirtualGateway, bench_dict

from gateway.daemon import builder, reload
from gateway.files.config import parse_config
from gateway.tools.simulate import Simulation, load_scenario

SCENARIOS = ROOT / "config" / "scenarios"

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


# -------------------------------------------------------------- the hand-over, whole


def handed_over(gw: builder.Gateway) -> builder.Gateway:
    """``gw`` pickled as a reload's child pickles it and unpickled as the loop takes it."""
    payload, costs = reload.dumps(gw)
    assert max(costs) < 0.01  # every piece small (a whole 16-variable gateway: 25-50 ms)
    handover = reload.Handover(reload.Outcome(payload, costs=costs), since=0.0)
    new = handover.advance(lambda: 1.0, 0.0)
    assert new is not None and handover.left == 0 and not handover.forced
    return new


def arrays(obj: Any, path: str, out: dict[str, np.ndarray], seen: set[int]) -> None:
    """Every numpy array reachable from ``obj``, by the path it is reached on."""
    if id(obj) in seen or isinstance(obj, (str, bytes, int, float, FunctionType, type)):
        return
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        out[path] = obj
    elif isinstance(obj, (array.array, bytearray)):  # the buffers arrays are made on
        out[path] = np.frombuffer(obj, dtype=np.uint8)
    elif isinstance(obj, (dict, MappingProxyType)):
        for k, v in obj.items():
            arrays(v, f"{path}[{k!r}]", out, seen)
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            arrays(v, f"{path}[{i}]", out, seen)
    elif hasattr(obj, "__dict__"):
        for k, v in vars(obj).items():
            arrays(v, f"{path}.{k}", out, seen)


@pytest.mark.parametrize(
    "config", [DATA / "demo.yaml", BENCH_YAML, BENCH_YAML.with_name("bench-e2e.yaml"), BENCH16_YAML]
)
def test_a_handed_over_pipeline_shares_memory_where_the_built_one_does(config: Path) -> None:
    """pickle copies every numpy array on its own, and the pipeline writes many arrays
    through views (flat, per lane): a view that came over as an array of its own was
    never written with its base (the first hand-over declared every fault twice)."""
    gw = builder.load(config)
    new = handed_over(gw)
    a: dict[str, np.ndarray] = {}
    b: dict[str, np.ndarray] = {}
    arrays(gw.pipeline, "p", a, set())
    arrays(new.pipeline, "p", b, set())
    assert a.keys() == b.keys() and len(a) > 50
    paths = list(a)
    for p in paths:
        assert a[p].dtype == b[p].dtype and np.array_equal(a[p], b[p], equal_nan=True), p
    shared = 0
    for i, p in enumerate(paths):
        for q in paths[i + 1 :]:
            together = np.may_share_memory(a[p], a[q])
            assert together == np.may_share_memory(b[p], b[q]), (p, q)
            shared += together
    assert shared > 10  # there are views to keep


@pytest.mark.parametrize(
    ("config", "scenario"),
    [
        (DATA / "demo.yaml", "paper.yaml"),
        (BENCH_YAML, "split.yaml"),
        (BENCH_YAML, "oscillation.yaml"),
        (BENCH_YAML.with_name("bench-e2e.yaml"), "bad_crc.yaml"),
        (BENCH_YAML.with_name("bench-e2e.yaml"), "frozen_counter.yaml"),
    ],
)
def test_a_handed_over_gateway_votes_as_the_one_built_here(config: Path, scenario: str) -> None:
    """The same frames through the gateway built in this process and through the one a
    reload's child hands over: the same frames out, the same fault events, cycle for
    cycle."""
    gw = builder.load(config)
    sim = Simulation(load_scenario(SCENARIOS / scenario), gw.config, gw.db)
    frames = list(sim.frames())
    origin = frames[0][1] - gw.settings.period_s / 2  # the grid replay starts on
    fresh = VirtualGateway(gw.config, origin=origin)
    copied = VirtualGateway(gw.config, origin=origin)
    copied.gw = handed_over(builder.load(config))
    copied.stepper = copied.gw.stepper(origin)
    end = origin + sim.n_cycles * fresh.period
    for vg in (fresh, copied):
        vg.feed(frames, until=end)
    assert len(fresh.steps) == len(copied.steps) == sim.n_cycles
    assert [(m.arbitration_id, bytes(m.data)) for m in fresh.sent] == [
        (m.arbitration_id, bytes(m.data)) for m in copied.sent
    ]
    events = [[e for s in vg.steps for e in s.result.events] for vg in (fresh, copied)]
    assert events[0] == events[1] and len(events[0]) > 2
