"""Random bytes through the log readers replay and play use, and through the vote CSV reader:
the only exception that may escape is the package's own InputError, in one line."""

from __future__ import annotations

import gzip
import io

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gateway.errors import InputError
from gateway.files.csvio import iter_rows, text_lines
from gateway.files.logs import read_logs

SUFFIXES = (".log", ".asc", ".blf", ".trc", ".csv", ".log.gz")

#: candump-like lines, so that the fuzzer reaches the frame parser, not only the first line
line = st.builds(
    lambda t, ch, ident, data: f"({t}) {ch} {ident}#{data}\n",
    st.one_of(st.floats(0, 2e9).map(lambda x: f"{x:.6f}"), st.text(max_size=8)),
    st.sampled_from(["can0", "vcan1", "x", ""]),
    st.one_of(st.integers(0, 0x3FFFFFFF).map(lambda i: f"{i:X}"), st.text(max_size=9)),
    st.one_of(st.binary(max_size=64).map(lambda b: b.hex().upper()), st.text(max_size=20)),
)


def _blf_bytes(raw: bytes, cut: int, flip: int) -> bytes:
    """A real BLF (python-can's writer) with a byte flipped and the tail cut off."""
    buf = io.BytesIO()
    w = can.BLFWriter(buf, compression_level=1)
    for k in range(40):
        w.on_message_received(
            can.Message(timestamp=1.7e9 + k * 0.01, arbitration_id=k, data=raw[:8])
        )
    w.file.flush()
    w._flush()
    data = bytearray(buf.getvalue())
    if data:
        data[flip % len(data)] ^= 0xFF
    return bytes(data[: max(0, len(data) - cut)])


def _read(path) -> None:
    try:
        for _ in read_logs([path]):
            pass
    except InputError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(path))


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(suffix=st.sampled_from(SUFFIXES), body=st.binary(max_size=400))
def test_random_bytes_in_any_log_format(tmp_path, suffix, body):
    path = tmp_path / f"x{suffix}"
    path.write_bytes(gzip.compress(body) if suffix.endswith(".gz") else body)
    _read(path)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(lines=st.lists(line, max_size=12), cut=st.integers(0, 30))
def test_candump_like_lines(tmp_path, lines, cut):
    text = "".join(lines)
    path = tmp_path / "x.log"
    path.write_text(text[: max(0, len(text) - cut)], encoding="utf-8", errors="replace")
    _read(path)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(raw=st.binary(min_size=8, max_size=8), cut=st.integers(0, 400), flip=st.integers(0, 10**6))
def test_damaged_blf(tmp_path, raw, cut, flip):
    path = tmp_path / "x.blf"
    path.write_bytes(_blf_bytes(raw, cut, flip))
    _read(path)


@settings(max_examples=150, deadline=None)
@given(body=st.binary(max_size=300))
def test_random_bytes_in_the_vote_csv(body):
    try:
        for _ in iter_rows(text_lines(io.BytesIO(b"t,s1,s2,s3,s4\n" + body), "<f>"), "<f>"):
            pass
    except InputError as exc:
        assert "\n" not in str(exc)
