"""The bulk readers (gateway.files.logs.bulk) against python-can's readers, frame for frame.

Every log of the repository, and logs python-can's own writers make with error, remote,
FD (BRS, ESI) and extended frames, on several channels; then the source's policies
(time made monotonic, channels, range, report) against :class:`LogSource`'s.
"""

from __future__ import annotations

import gzip
import random

import can
import numpy as np
import pytest
from kit import ROOT

from gateway.errors import InputError
from gateway.files.logs import LogSource, log_format
from gateway.files.logs.bulk import BulkSource, Frames
from gateway.files.logs.read import _open

LOGS = ROOT / "tests" / "fixtures" / "logs"
FIELDS = (
    "timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame",
    "channel", "dlc", "data", "is_fd", "is_rx", "bitrate_switch", "error_state_indicator",
)  # fmt: skip


def _is_log(p):
    try:
        log_format(p)
    except InputError:
        return False
    return p.is_file() and ".yaml" not in p.name


def repo_logs():
    return sorted(p for p in (ROOT / "tests").rglob("*") if _is_log(p))


def fields(m):
    return tuple(bytes(m.data) if k == "data" else getattr(m, k) for k in FIELDS)


def reference(path):
    """python-can's frames as quadvote opens the file (ASC: absolute times)."""
    reader, _, _ = _open(path, log_format(path))
    try:
        return [fields(m) for m in reader]
    except Exception:
        return None


def bulk(path):
    src = BulkSource(path)
    out = []
    for chunk in src.raw_chunks():
        out.extend(fields(m) for m in chunk.messages())
    return out, src.reader


@pytest.mark.parametrize("path", repo_logs(), ids=lambda p: p.name)
def test_every_repository_log_reads_as_python_can_reads_it(path):
    want = reference(path)
    if want is None:  # python-can refuses it: the source must refuse it the same way
        with pytest.raises(InputError):
            list(LogSource(path))
        with pytest.raises(InputError):
            list(BulkSource(path).chunks())
        return
    got, _ = bulk(path)
    assert got == want
    # can.LogReader itself, where it opens the file as quadvote does (not ASC: relative times)
    if log_format(path) != "asc" and not path.name.endswith(".gz"):
        assert got == [fields(m) for m in can.LogReader(str(path))]


def mixed_frames(n=3000, seed=7):
    rng = random.Random(seed)
    out = []
    t = 1_700_000_000.0
    for _k in range(n):
        t += rng.random() * 0.002
        kind = rng.random()
        ext = rng.random() < 0.3
        ident = rng.getrandbits(29 if ext else 11)
        ch = rng.randrange(3)
        common = {"timestamp": t, "arbitration_id": ident, "is_extended_id": ext, "channel": ch}
        if kind < 0.05:
            common.update(is_error_frame=True, arbitration_id=0x4, dlc=8, data=bytes(8))
        elif kind < 0.15:
            common.update(is_remote_frame=True, dlc=rng.randrange(9))
        elif kind < 0.35:
            size = rng.choice([0, 1, 8, 12, 16, 20, 24, 32, 48, 64])
            common.update(is_fd=True, bitrate_switch=rng.random() < 0.5,
                          error_state_indicator=rng.random() < 0.3, data=rng.randbytes(size),
                          is_rx=rng.random() < 0.8)  # fmt: skip
        else:
            common.update(data=rng.randbytes(rng.randrange(9)), is_rx=rng.random() < 0.8)
        out.append(can.Message(**common))
    return out  # fmt: skip


@pytest.mark.parametrize("suffix", [".blf", ".log", ".asc", ".blf.gz", ".log.gz"])
def test_generated_logs_with_error_remote_fd_and_extended_frames(tmp_path, suffix):
    path = tmp_path / f"mixed{suffix}"
    base = suffix.replace(".gz", "")
    plain = tmp_path / f"plain{base}"
    with can.Logger(str(plain)) as w:
        for m in mixed_frames():
            w.on_message_received(m)
    if suffix.endswith(".gz"):
        path.write_bytes(gzip.compress(plain.read_bytes()))
    else:
        path = plain
    want = reference(path)
    got, reader = bulk(path)
    assert got == want and len(got) == 3000
    if base != ".asc":
        assert reader == "bulk"


def compare_sources(path, **kw):
    """BulkSource.chunks() against LogSource iteration: frames, times, report, error."""
    a = LogSource(path, **kw)
    try:
        want = [(fields(m), t) for m, t in a]
        err_a = None
    except InputError as exc:
        want, err_a = None, str(exc)
    b = BulkSource(path, **kw)
    got = []
    try:
        for chunk in b.chunks():
            got.extend(
                (fields(chunk.message(i, float(chunk.t[i]))), float(chunk.t[i]))
                for i in range(len(chunk))
            )
        err_b = None
    except InputError as exc:
        err_b = str(exc)
    assert err_b == err_a
    if err_a is None:
        want = [((w[0][1:]), w[1]) for w in want]
        got = [((g[0][1:]), g[1]) for g in got]
        assert got == want
    ra, rb = a.report.as_dict(), b.report.as_dict()
    ra.pop("reader"), rb.pop("reader")
    assert rb == ra
    return b


@pytest.mark.parametrize("path", repo_logs(), ids=lambda p: p.name)
def test_the_source_policies_on_arrays_equal_the_per_frame_ones(path):
    compare_sources(path)


def test_channel_and_range_and_backwards_time(tmp_path):
    msgs = mixed_frames(2000, seed=3)
    rng = random.Random(5)
    for m in msgs[::37]:
        m.timestamp -= rng.random() * 0.01  # steps back a little: jitter, taken at prev
    path = tmp_path / "j.log"
    with can.Logger(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)
    t0 = min(m.timestamp for m in msgs)
    compare_sources(path)
    for ch in ("can0", "can1", "can7"):
        compare_sources(path, channel=ch)
    compare_sources(path, start=t0 + 0.5, stop=t0 + 1.2)
    blf = tmp_path / "j.blf"
    with can.Logger(str(blf)) as w:
        for m in msgs:
            w.on_message_received(m)
    compare_sources(blf, channel="2")
    msgs[1500].timestamp -= 5  # a clock reset: an error naming the frame, the same
    reset = tmp_path / "r.log"
    with can.Logger(str(reset)) as w:
        for m in msgs:
            w.on_message_received(m)
    compare_sources(reset)


def test_bad_lines_fall_back_to_python_can_from_there(tmp_path):
    path = tmp_path / "odd.log"
    lines = [f"({1.0 + k * 0.01:f}) can0 1{k % 10:02X}#0011{k % 256:02X}\n" for k in range(100)]
    lines[60] = "(1.600000) can0 123#ABC\n"  # odd digits: python-can reads it its own way
    lines[70] = "garbage here\n"
    path.write_text("".join(lines))
    with pytest.raises(InputError):
        list(LogSource(path))
    src = BulkSource(path)
    with pytest.raises(InputError, match=r"odd\.log:71: cannot read"):
        list(src.chunks())
    assert "python-can from frame 61" in src.report.reader, src.report.reader
    assert src.report.read == 70
    lines[70] = "(1.7) can0 123#00\n"
    path.write_text("".join(lines))
    compare_sources(path)


def test_truncated_and_corrupt_blf(tmp_path):
    msgs = mixed_frames(6000, seed=11)
    full = tmp_path / "full.blf"
    with can.Logger(str(full)) as w:
        for m in msgs:
            w.on_message_received(m)
    data = full.read_bytes()
    for cut in (len(data) - 7, len(data) // 2, 200):
        p = tmp_path / f"cut{cut}.blf"
        p.write_bytes(data[:cut])
        compare_sources(p)
    bad = bytearray(data)
    at = data.index(b"LOBJ", 200)
    bad[at : at + 4] = b"XXXX"  # the second container's signature
    p = tmp_path / "corrupt.blf"
    p.write_bytes(bytes(bad))
    compare_sources(p)


def test_frames_round_trip_messages():
    msgs = mixed_frames(500)
    f = Frames.from_messages(msgs)
    assert [fields(m) for m in f.messages()] == [fields(m) for m in msgs]
    assert f.data.shape == (500, 64)
    assert np.all(f.key[f.flags & 1 == 1] & 0x80000000)


@pytest.mark.parametrize("chunk", [None, 7])
def test_nan_times_and_bus_error_lines_as_the_per_frame_source(tmp_path, monkeypatch, chunk):
    """Frames stamped nan or inf are left out with where the first is; a bus error
    frame's line gives it id, data and channel (python-can's reader leaves them out)."""
    from gateway.files.logs import bulk as bulk_mod

    if chunk:
        monkeypatch.setattr(bulk_mod, "CHUNK", chunk)
    lines = [f"({1.0 + k * 0.01:f}) can{k % 2} 1{k % 10:02X}#0011{k % 256:02X}\n"
             for k in range(60)]  # fmt: skip
    lines[3] = "(1.030000) can1 20000080#0000000000000000 R\n"
    lines[11] = "(nan) can0 123#00\n"
    lines[12] = "(1.120000) can0 20000004#0004000000000000\n"
    lines[20] = "(inf) can1 123#01\n"
    lines[33] = "(1.330000) vcan3 20000084#00080000000000AA\n"
    path = tmp_path / "odd.log"
    path.write_text("".join(lines))
    src = compare_sources(path)
    assert src.report.no_time == 2 and src.report.first_no_time == f"{path}:12"
    for ch in ("can0", "can1"):
        compare_sources(path, channel=ch)
