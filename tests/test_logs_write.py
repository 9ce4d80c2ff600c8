"""Outputs never half-written, in the formats python-can, cantools and can-utils read back."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import can
import pytest
from kit import BENCH_DBC

from gateway.errors import InputError
from gateway.files.logs import read_logs
from gateway.files.logs.write import LogWriter, atomic_output, write_text


def test_atomic_output_keeps_the_old_file_on_error(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old\n")
    target.chmod(0o640)
    with pytest.raises(RuntimeError), atomic_output(target) as f:
        f.write("half")
        raise RuntimeError("stop")
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]
    write_text(target, "new\n")
    assert target.read_text() == "new\n" and (target.stat().st_mode & 0o777) == 0o640


def test_atomic_output_refuses_a_directory_and_a_missing_parent(tmp_path):
    with pytest.raises(InputError, match="is a directory"), atomic_output(tmp_path):
        pass
    with pytest.raises(InputError, match="cannot write"), atomic_output(tmp_path / "no" / "x"):
        pass
    assert list(tmp_path.iterdir()) == []


def frames():
    out = [
        can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes([1, 2, 3]), channel=0),
        can.Message(arbitration_id=0x18FEE000, is_extended_id=True, data=bytes(8), channel=0),
        can.Message(arbitration_id=0x101, is_extended_id=False, is_remote_frame=True, dlc=2),
        can.Message(arbitration_id=0x102, is_extended_id=False, is_fd=True, data=bytes(range(12))),
        can.Message(arbitration_id=0x200, is_extended_id=False, data=b"\x05", is_rx=False),
    ]
    return [(m, 1_700_000_000.0 + 0.01 * k) for k, m in enumerate(out)]


@pytest.mark.parametrize("fmt", ["blf", "asc", "log"])
def test_log_writer_round_trip_and_bytes_identical(tmp_path, fmt):
    paths = [tmp_path / f"a.{fmt}", tmp_path / f"b.{fmt}"]
    for path in paths:
        with LogWriter(path, fmt, start=1_700_000_000.0) as w:
            for msg, t in frames():
                w.write(msg, t)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    got = list(read_logs([paths[0]]))
    assert len(got) == 5
    want = frames()
    for (a, ta), (b, tb) in zip(got, want, strict=True):
        assert a.arbitration_id == b.arbitration_id and a.is_extended_id == b.is_extended_id
        assert a.is_remote_frame == b.is_remote_frame and a.is_fd == b.is_fd
        if not a.is_remote_frame:
            assert bytes(a.data) == bytes(b.data)
        assert ta == pytest.approx(tb, abs=1e-6)


def test_an_error_inside_the_writer_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), LogWriter(tmp_path / "x.blf", "blf") as w:
        w.write(*frames()[0])
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []


def test_candump_output_parses_with_cantools_decode(tmp_path):
    import cantools

    db = cantools.database.load_file(BENCH_DBC)
    msg = db.get_message_by_name("AOA_1_Data")
    data = msg.encode({s.name: 1 for s in msg.signals}, strict=False)
    path = tmp_path / "x.log"
    with LogWriter(path, "log") as w:
        w.write(can.Message(arbitration_id=msg.frame_id, is_extended_id=False, data=data), 5.0)
    proc = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(BENCH_DBC)],
        input=path.read_text(), capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert "AOA_1_Data(" in proc.stdout and "AOA_1_Value" in proc.stdout


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils not installed")
def test_candump_output_parses_with_can_utils(tmp_path):
    # canplayer needs a CAN socket (none on this kernel); log2asc reads its input with the
    # same can-utils line parser (lib.c parse_canframe) and exits 1 on a line it refuses.
    # The playback itself is checked by the vcan suite in the VM.
    path = tmp_path / "x.log"
    with LogWriter(path, "log") as w:
        for msg, t in frames():
            w.write(msg, t)
    proc = subprocess.run(
        ["log2asc", "-I", str(path), "can0", "vcan0"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr
    body = [line for line in proc.stdout.splitlines() if line.startswith("   ")]
    assert len(body) == 5 and "Tx" in body[-1] and " r " in body[2]


def test_new_log_file_mode_follows_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        with LogWriter(tmp_path / "x.asc", "asc") as w:
            w.write(*frames()[0])
    finally:
        os.umask(old)
    assert ((tmp_path / "x.asc").stat().st_mode & 0o777) == 0o640


def test_the_fast_blf_path_writes_python_cans_bytes(tmp_path):
    from gateway.files.logs.write import _FAST_BLF, _BLFWriter

    assert _FAST_BLF
    mixed = [m for m, _ in frames()] + [
        can.Message(is_error_frame=True, arbitration_id=0x40),
        can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8), channel="can1"),
    ]
    outs = []
    for cls in (can.BLFWriter, _BLFWriter):
        path = tmp_path / f"{cls.__name__}.blf"
        with cls(path, max_container_size=64) as w:  # several containers
            for k, m in enumerate(mixed * 20):
                m.timestamp = 1_700_000_000.0 + 0.0137 * k
                w.on_message_received(m)
        outs.append(path.read_bytes())
    assert outs[0] == outs[1]
