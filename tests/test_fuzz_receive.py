"""Fuzzing the receive path (Hypothesis): any frame the bus can deliver, through feed and step.

Random frames of every kind (any id, standard or extended, length 0..64,
remote, error and FD flags, any payload), mixed with frames of the configured
ids carrying random payloads of random length, interleaved with well-formed
sensor traffic and steps. Nothing may raise out of the pipeline, every step
gives finite voted and faded values and a quality 0..4, and the output and
status frames encode.
"""

from __future__ import annotations

import os
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from kit import BENCH_YAML

from gateway.canbus.codec import InputEncoder
from gateway.canbus.dbc import load_config_dbc
from gateway.core.pipeline import Pipeline
from gateway.files.config import load_config

CONFIG = load_config(BENCH_YAML)
DB = load_config_dbc(CONFIG)
INPUT_IDS = sorted(
    {DB.get_message_by_name(s.message).frame_id for v in CONFIG.variables for s in v.sensors}
)
OTHER_IDS = [m.frame_id for m in DB.messages]


@st.composite
def frames(draw: st.DrawFn) -> can.Message:
    kind = draw(st.sampled_from(["any", "ours", "ours", "error", "remote"]))
    extended = draw(st.booleans()) if kind == "any" else False
    if kind == "any":
        arb = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    else:
        arb = draw(st.sampled_from(INPUT_IDS + OTHER_IDS))
    fd = draw(st.booleans())
    length = draw(st.sampled_from([0, 1, 3, 4, 5, 8, 12, 64]) if fd else st.integers(0, 8))
    data = draw(st.binary(min_size=length, max_size=length))
    if kind == "error":
        return can.Message(
            arbitration_id=draw(st.integers(0, 0x1FFFFFFF)), is_error_frame=True, data=data
        )
    if kind == "remote":
        return can.Message(arbitration_id=arb, is_remote_frame=True, dlc=min(length, 8))
    return can.Message(arbitration_id=arb, is_extended_id=extended, is_fd=fd, data=data)


script = st.lists(
    st.one_of(
        st.tuples(st.just("frame"), frames()),
        st.tuples(st.just("good"), st.integers(0, len(CONFIG.variables) - 1)),
        st.tuples(st.just("step"), st.none()),
    ),
    min_size=1,
    max_size=120,
)


def _check(result: Any, pipeline: Pipeline) -> None:
    out = result.output
    assert np.all(np.isfinite(out.voted)) and np.all(np.isfinite(out.faded))
    assert np.all((out.quality >= 0) & (out.quality <= 4))
    for f in result.frames:
        assert len(f.data) <= 64
    status = pipeline.status_frame({})
    assert status is None or len(status.data) <= 64


@settings(
    max_examples=int(os.environ.get("QUADVOTE_FUZZ_EXAMPLES", "150")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(steps=script)
def test_any_frame_through_feed_and_step(steps: list[tuple[str, Any]]) -> None:
    pipeline = Pipeline(CONFIG, DB)
    enc = InputEncoder(CONFIG, DB)
    t = 0.0
    fed = 0
    for what, arg in steps:
        if what == "frame":
            pipeline.feed(arg, t)
            pipeline.ready(t)
            fed += 1
        elif what == "good":
            for f in enc.encode(arg, [1.0 + 0.1 * i for i in range(4)], [True] * 4):
                pipeline.feed(f, t)
                fed += 1
        else:
            t += CONFIG.period_s
            _check(pipeline.step(t), pipeline)
    t += CONFIG.period_s
    _check(pipeline.step(t), pipeline)
    stats = pipeline.stats
    assert stats.frames == fed  # every frame seen, each counted once as what it was
    assert stats.frames == (
        stats.accepted
        + stats.unknown_id
        + stats.bad_length
        + stats.undecodable
        + stats.remote
        + stats.error_frames
    )


@pytest.mark.parametrize("length", [0, 1, 3, 4, 5, 8])
def test_every_input_id_at_every_wrong_length_is_counted(length: int) -> None:
    pipeline = Pipeline(CONFIG, DB)
    for arb in INPUT_IDS:
        pipeline.feed(
            can.Message(arbitration_id=arb, is_extended_id=False, data=bytes(length)), 0.0
        )
    expected_bad = 0 if length == 4 else len(INPUT_IDS)  # the bench inputs are 4 bytes
    assert pipeline.stats.bad_length == expected_bad
    _check(pipeline.step(0.01), pipeline)
