"""The ASC lines formatted from arrays (gateway/files/logs/asc_out.py) are python-can's.

Random frames (classic, extended, remote, error, CAN FD with BRS and ESI, on several
channels, at times with many digits, exact half microseconds, steps back before the
start, NaN) written by python-can's ``ASCWriter`` one message at a time and from arrays:
the same bytes, directly and through the replay's bulk writer in random runs.
"""

from __future__ import annotations

import io
import itertools

import can
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gateway.files.logs.asc_out import asc_lines, takes
from gateway.files.logs.bulk import Frames
from gateway.files.logs.write import LogWriter
from gateway.tools.replay_columnar import _BulkWriter

T0 = 1_700_000_000.0

channels = st.sampled_from([0, 1, 7, 12, "can0", "vcan3", "CAN10", "bus", None])
offsets = st.one_of(
    st.floats(0.0, 4e5, allow_nan=False),
    st.integers(0, 2**20).map(lambda q: (2 * q + 1) / 128),  # exactly k + 0.5 µs
    st.integers(0, 10**7).map(lambda k: k * 1e-6 + 5e-7),  # about k + 0.5 µs
    st.floats(-3.0, 0.0),  # before the first frame: written absolute
    st.just(float("nan")),
)


@st.composite
def message(draw: st.DrawFn) -> can.Message:
    kind = draw(st.sampled_from(["data", "data", "remote", "error", "fd"]))
    ext = draw(st.booleans())
    ident = draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF))
    common = {"timestamp": draw(offsets), "channel": draw(channels),
              "is_rx": draw(st.booleans())}  # fmt: skip
    if kind == "error":
        data = draw(st.binary(min_size=8, max_size=8))
        return can.Message(is_error_frame=True, arbitration_id=draw(st.integers(0, 0x1FF)),
                           dlc=8, data=data, **common)  # fmt: skip
    if kind == "remote":
        return can.Message(is_remote_frame=True, arbitration_id=ident, is_extended_id=ext,
                           dlc=draw(st.integers(0, 15)), **common)  # fmt: skip
    if kind == "fd":
        size = draw(st.sampled_from([0, 1, 5, 8, 12, 16, 20, 24, 32, 48, 64]))
        return can.Message(is_fd=True, arbitration_id=ident, is_extended_id=ext,
                           data=draw(st.binary(min_size=size, max_size=size)),
                           bitrate_switch=draw(st.booleans()),
                           error_state_indicator=draw(st.booleans()), **common)  # fmt: skip
    data = draw(st.binary(max_size=8))
    return can.Message(arbitration_id=ident, is_extended_id=ext, data=data, **common)


def frames_of(msgs: list[can.Message], noise: int) -> Frames:
    """The messages as arrays, with bytes past each payload that are no data."""
    fr = Frames.from_messages(msgs)
    rng = np.random.default_rng(noise)
    past = np.arange(fr.data.shape[1])[None, :] >= fr.length[:, None]
    fr.data[past] = rng.integers(0, 256, int(past.sum()), dtype=np.uint8)
    return fr


def per_message(msgs: list[can.Message]) -> tuple[str, can.ASCWriter]:
    buf = io.StringIO()
    w = can.ASCWriter(buf)
    for m in msgs:
        w.on_message_received(m)
    return buf.getvalue(), w


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(msgs=st.lists(message(), min_size=1, max_size=60), noise=st.integers(0, 2**16),
       base=st.sampled_from([T0, 0.0, 1.0]),
       first=st.sampled_from([0.123456789, 0.0, 0.0000005, 1 / 128]))  # fmt: skip
def test_lines_from_arrays_are_python_cans(msgs, noise, base, first):
    """Times after ``base`` (0: the first frame at 0, python-can's start for none)."""
    for m in msgs:
        m.timestamp += base
    msgs[0].timestamp = base + first
    ref, w = per_message(msgs)
    assert takes(w)
    buf = io.StringIO()
    mine = can.ASCWriter(buf)
    mine.on_message_received(msgs[0])  # the header, and the start the times count from
    head = buf.getvalue()
    lines = asc_lines(frames_of(msgs, noise), mine.started, mine.channel)
    assert lines is not None
    text, at = lines
    after_date = (head + text[at[1] :]).split("\n", 1)[1]  # the date: the time of writing
    assert after_date == ref.split("\n", 1)[1]
    assert len(at) == len(msgs) + 1 and at[-1] == len(text)
    assert text[at[0] : at[1]] == ref.splitlines(keepends=True)[5]  # the first frame's line


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(msgs=st.lists(message(), min_size=1, max_size=80), noise=st.integers(0, 2**16),
       cuts=st.lists(st.integers(0, 80), max_size=6))  # fmt: skip
def test_the_bulk_writer_writes_python_cans_asc_in_any_runs(tmp_path_factory, msgs, noise, cuts):
    """The replay's writer (:class:`LogWriter`, its header) per message and in runs of the
    same arrays (each run from the lines of the whole set, formatted once)."""
    d = tmp_path_factory.mktemp("asc")
    for m in msgs:
        m.timestamp += T0
    msgs[0].timestamp = T0 + 0.25
    with LogWriter(d / "a.asc", "asc", start=T0) as a:
        for m in msgs:
            a.write(m, m.timestamp)
    fr = frames_of(msgs, noise)
    with LogWriter(d / "b.asc", "asc", start=T0) as b:
        out = _BulkWriter(b)
        assert out.fast_asc
        bounds = sorted({0, len(msgs), *(c for c in cuts if c < len(msgs))})
        for lo, hi in itertools.pairwise(bounds):
            out.write(fr, lo, hi)
    assert b.frames == a.frames == len(msgs)
    assert (d / "b.asc").read_bytes() == (d / "a.asc").read_bytes()
