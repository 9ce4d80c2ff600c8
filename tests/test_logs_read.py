"""Reading recorded logs: real files from public repositories, and the faults real files have.

The fixtures (tests/fixtures/logs/README.md) are real recordings and python-can's own
test data; faults no small public file shows are made here from them, each test says how.
"""

from __future__ import annotations

import gzip
import itertools
import math
import shutil
import struct

import can
import pytest
from kit import ROOT

from gateway.errors import InputError
from gateway.files.logs import LogSource, log_format, read_logs
from gateway.files.logs.blf import AuditedBLFReader

LOGS = ROOT / "tests" / "fixtures" / "logs"


def frames(path, **kw):
    logs = read_logs([path], **kw)
    got = list(logs)
    return got, logs.reports[0]


def test_format_by_suffix():
    assert log_format("a.asc") == "asc" and log_format("a.BLF") == "blf"
    assert log_format("x/candump-2020.log") == "log" and log_format("a.asc.gz") == "asc"
    assert log_format("a.trc") == "trc" and log_format("a.mf4") == "mf4"
    with pytest.raises(InputError, match=r"a\.txt: unknown log format '\.txt'"):
        log_format("a.txt")


def test_multichannel_asc_with_fd_remote_error_and_extended_frames():
    got, rep = frames(LOGS / "python-can_logfile.asc")
    assert rep.read == len(got) == 20
    # the file numbers its channels 1..5 (python-can counts them from 0)
    assert rep.channels == {"1": 8, "2": 7, "3": 2, "4": 2, "5": 1}
    assert rep.error_frames == 4 and rep.remote_frames == 4 and rep.fd_frames == 2
    assert rep.extended > 0
    ts = [t for _, t in got]
    assert ts == sorted(ts)
    assert rep.warnings() == []


def test_channel_picks_one_bus_and_an_absent_one_is_named():
    got, rep = frames(LOGS / "python-can_logfile.asc", channel="2")
    assert len(got) == 7 and rep.other_channel == 13
    assert {m.channel for m, _ in got} == {1}  # python-can's own numbering is kept on the frame
    with pytest.raises(InputError) as err:
        frames(LOGS / "python-can_logfile.asc", channel="9")
    assert "no frames on channel 9 (channels in the log: 1, 2, 3, 4, 5)" in str(err.value)


@pytest.mark.parametrize(
    ("name", "count", "kind"),
    [
        ("python-can_test_CanErrorFrames.asc", 4, "error_frames"),
        ("python-can_test_CanFdMessage64.asc", 2, "fd_frames"),
        ("python-can_test_CanFdRemoteMessage.asc", 1, "remote_frames"),
        ("python-can_test_CanErrorFrameExt.blf", 2, "error_frames"),
        ("python-can_test_CanFdMessage.blf", 2, "fd_frames"),
        ("python-can_test_CanFdMessage64.blf", 2, "remote_frames"),
        ("python-can_issue_1905.blf", 22, "fd_frames"),
        ("python-can_test_CanMessage_V2_1.trc", 11, "read"),
        ("python-can_test_CanMessage_V1_0_BUS1.trc", 11, "read"),
        ("python-can_test_CanMessage.asc.gz", 2, "read"),
        ("python-can_test_CanMessage.blf", 2, "read"),
    ],
)
def test_python_can_test_data(name, count, kind):
    _, rep = frames(LOGS / name)
    assert getattr(rep, kind) == count
    assert rep.truncated is None and rep.skipped_objects == {}


def test_canoe_blf_restore_points_are_noted_not_warned():
    _, rep = frames(LOGS / "python-can_test_CanMessage.blf")
    assert rep.other_objects == {"restore point container": 2}
    assert rep.warnings() == []


def test_real_candump_recordings():
    got, rep = frames(LOGS / "icsim_sample-can.log")
    assert rep.frames == 2000 and rep.channels == {"can0": 2000}
    assert rep.backwards == 0 and rep.extended == 0
    assert got[0][1] == pytest.approx(1398128223.803317)
    got, rep = frames(LOGS / "pretty_j1939_candump.log")
    assert rep.frames == 3 and rep.extended == 3
    assert [m.arbitration_id for m, _ in got] == [0x10FDA300, 0x18FEE000, 0x0CF00400]


def test_backwards_timestamps_keep_file_order_and_are_counted(tmp_path):
    # the ICSim recording with two frames' timestamps swapped, 40 us apart, as candump
    # writes them when frames come from two receive queues
    lines = (LOGS / "icsim_sample-can.log").read_text().splitlines(keepends=True)[:50]
    a, b = lines[10], lines[11]
    ta, tb = a.split()[0], b.split()[0]
    lines[10], lines[11] = a.replace(ta, tb), b.replace(tb, ta)
    path = tmp_path / "swapped.log"
    path.write_text("".join(lines))
    got, rep = frames(path)
    assert len(got) == 50 and rep.backwards == 1 and rep.first_backwards == 12
    t = [x for _, x in got]
    assert all(u <= v for u, v in itertools.pairwise(t))
    assert t[11] == t[10]  # taken at the previous frame's time
    assert got[11][0].arbitration_id == int(b.split()[2].split("#")[0], 16)  # file order
    (warning,) = rep.warnings()
    assert "1 frames stamped earlier" in warning and "frame 12" in warning


def test_a_clock_reset_is_an_error_naming_the_frame(tmp_path):
    path = tmp_path / "reset.log"
    path.write_text("(100.000000) can0 123#01\n(100.010000) can0 123#02\n(3.000000) can0 123#03\n")
    with pytest.raises(InputError, match=r"reset\.log: frame 3: time goes back 97"):
        frames(path)


def test_empty_logs_are_errors(tmp_path):
    (tmp_path / "empty.log").write_text("")
    with pytest.raises(InputError, match=r"empty\.log: the log holds no frames"):
        frames(tmp_path / "empty.log")
    head = (LOGS / "python-can_logfile.asc").read_text().splitlines()[:6]
    (tmp_path / "header.asc").write_text("\n".join(head) + "\nEnd TriggerBlock\n")
    with pytest.raises(InputError, match="holds no frames"):
        frames(tmp_path / "header.asc")
    with can.BLFWriter(tmp_path / "empty.blf"):
        pass
    with pytest.raises(InputError, match="holds no frames"):
        frames(tmp_path / "empty.blf")


def test_a_bad_line_is_an_error_naming_file_and_line(tmp_path):
    lines = (LOGS / "icsim_sample-can.log").read_text().splitlines(keepends=True)[:20]
    lines[7] = "(1398128223.900000) can0 16X#D0320009\n"
    path = tmp_path / "bad.log"
    path.write_text("".join(lines))
    with pytest.raises(InputError) as err:
        frames(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}:8: cannot read this candump log") and "7 frames read" in msg


def test_a_cut_last_line_is_a_truncation_warning(tmp_path):
    text = (LOGS / "icsim_sample-can.log").read_text()
    cut = text[: text.index("\n", 500) + 12]  # 12 characters into a line
    path = tmp_path / "cut.log"
    path.write_text(cut)
    got, rep = frames(path)
    assert len(got) == cut.count("\n")
    assert rep.truncated and "is incomplete" in rep.truncated
    assert "truncated" in rep.warnings()[0]


def test_a_cut_gzip_stream_is_a_truncation_warning(tmp_path):
    data = gzip.compress((LOGS / "icsim_sample-can.log").read_bytes())
    path = tmp_path / "cut.log.gz"
    path.write_bytes(data[: len(data) // 2])
    got, rep = frames(path)
    assert 0 < len(got) < 2000 and "compressed stream ends early" in rep.truncated


def test_trc_lines_python_can_skips_are_counted(tmp_path):
    lines = (LOGS / "python-can_test_CanMessage_V2_1.trc").read_text().splitlines(keepends=True)
    body = next(i for i, line in enumerate(lines) if not line.startswith(";"))
    lines.insert(body + 1, "      3      17.5 DT\n")
    path = tmp_path / "skip.trc"
    path.write_text("".join(lines))
    got, rep = frames(path)
    assert len(got) == 11 and rep.skipped_lines == 1
    assert "skipped 1 lines" in rep.warnings()[0]


def test_candump_error_frames_other_than_bus_errors(tmp_path):
    # python-can marks only bus-error frames (class 0x80) as error frames; a bus-off report
    # (class 0x40) would come back as an extended data frame with id 0x40
    path = tmp_path / "err.log"
    path.write_text(
        "(1.000000) can0 20000040#0000000000000000\n"
        "(1.000100) can0 20000080#0000000000000000\n"
        "(1.000200) can0 18FEE000#FFFFFFFFB05C6800\n"
    )
    got, rep = frames(path)
    assert [m.is_error_frame for m, _ in got] == [True, True, False]
    assert got[0][0].arbitration_id == 0x40 and rep.error_frames == 2
    assert got[2][0].is_extended_id


def test_several_logs_merge_in_time_order(tmp_path):
    # a candump log of one bus and a BLF of another, recorded side by side
    a, b = tmp_path / "a.log", tmp_path / "b.blf"
    t0 = 1_700_000_000.0  # BLF keeps absolute times only for dates after 1990
    a.write_text("".join(f"({t0 + k * 0.02:.6f}) can0 100#{k:02X}\n" for k in range(10)))
    with can.BLFWriter(b) as w:
        for k in range(10):
            w.on_message_received(
                can.Message(timestamp=t0 + 0.01 + k * 0.02, arbitration_id=0x200, data=[k])
            )
    logs = read_logs([a, b])
    got = list(logs)
    assert len(got) == 20
    assert [m.arbitration_id for m, _ in got[:4]] == [0x100, 0x200, 0x100, 0x200]
    assert [t for _, t in got] == sorted(t for _, t in got)
    assert logs.origin == t0


def test_start_and_stop_are_seconds_from_the_first_frame(tmp_path):
    path = tmp_path / "r.log"
    path.write_text("".join(f"({1000 + k * 0.1:.6f}) can0 100#{k:02X}\n" for k in range(100)))
    got, rep = frames(path, start=2.0, stop=3.0)
    assert [m.data[0] for m, _ in got] == list(range(20, 30))
    assert rep.outside_range == 90
    with pytest.raises(InputError, match="no frames in the time range"):
        frames(path, start=50.0)
    with pytest.raises(InputError, match="--stop 1 must be after --start 2"):
        read_logs([path], start=2.0, stop=1.0)


# ------------------------------------------------------------------------- BLF faults


def _blf(path, n=3000, **kw):
    with can.BLFWriter(path, **kw) as w:
        for k in range(n):
            w.on_message_received(
                can.Message(timestamp=1.0 + k * 0.01, arbitration_id=0x100 + k % 4, data=[k % 256])
            )


def test_a_cut_blf_is_a_warning_with_counts(tmp_path):
    full, cut = tmp_path / "full.blf", tmp_path / "cut.blf"
    _blf(full, 20000)
    data = full.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    got, rep = frames(cut)
    assert 0 < len(got) < 20000
    assert "the file ends inside a container" in rep.truncated
    assert "truncated" in rep.warnings()[0] and f"{len(got)} frames read" in rep.warnings()[0]
    # python-can alone returns the same frames and says nothing
    assert len(list(can.BLFReader(cut))) <= len(got)


def test_blf_header_announcing_more_objects_is_a_truncation(tmp_path):
    path = tmp_path / "short.blf"
    _blf(path, 100)
    data = bytearray(path.read_bytes())
    count_at = struct.calcsize("<4sLBBBBBBBBQQ")
    struct.pack_into("<L", data, count_at, 150)
    path.write_bytes(bytes(data))
    _, rep = frames(path)
    assert rep.truncated == "the header announces 150 objects, the file holds 100"


def test_blf_error_and_overload_objects_are_counted(tmp_path):
    # CANoe writes an ASC ErrorFrame as BLF object type 2; python-can's writer never does,
    # so the objects are added through its object writer (type 2: channel, length)
    path = tmp_path / "errors.blf"
    with can.BLFWriter(path) as w:
        for k in range(10):
            w.on_message_received(can.Message(timestamp=1 + k * 0.01, arbitration_id=0x10))
            if k % 3 == 0:
                w._add_object(2, struct.pack("<HH", 1, 0), 1 + k * 0.01 + 0.001)
        w._add_object(3, struct.pack("<HH", 1, 0), 1.2)
    got, rep = frames(path)
    assert len(got) == 10
    assert rep.skipped_objects == {"CAN error frame": 4, "CAN overload frame": 1}
    assert (
        "left out by python-can's BLF reader (not replayed): 4 CAN error frame"
        in (rep.warnings()[0])
    )


def test_corrupt_blf_names_the_byte(tmp_path):
    path = tmp_path / "bad.blf"
    _blf(path, 100)
    data = bytearray(path.read_bytes())
    data[144:148] = b"XXXX"  # the first container's signature
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"bad\.blf: byte 144: corrupt BLF: no object signature"):
        frames(path)


def test_zero_size_blf_object_does_not_loop(tmp_path):
    path = tmp_path / "zero.blf"
    with can.BLFWriter(path, compression_level=0) as w:
        for k in range(5):
            w.on_message_received(can.Message(timestamp=1 + k * 0.01, arbitration_id=0x10))
    data = bytearray(path.read_bytes())
    inner = data.index(b"LOBJ", 144 + 4)  # the first object inside the container
    struct.pack_into("<L", data, inner + 8, 0)
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="more frames than the container can hold"):
        frames(path)


def test_unclosed_blf_writer_is_noted(tmp_path):
    path = tmp_path / "open.blf"
    w = can.BLFWriter(path, max_container_size=1024)
    for k in range(200):
        w.on_message_received(can.Message(timestamp=1 + k * 0.01, arbitration_id=0x10))
    w.file.flush()  # the containers so far are on disk, the header is not updated
    shutil.copy(path, tmp_path / "copy.blf")
    w.stop()
    got, rep = frames(tmp_path / "copy.blf")
    assert len(got) > 100
    assert any("header was never updated" in n for n in rep.notes)


def test_not_a_blf_file(tmp_path):
    path = tmp_path / "x.blf"
    path.write_bytes(b"hello world, this is not a BLF file at all" * 10)
    with pytest.raises(InputError, match=r"x\.blf: not a BLF file"):
        frames(path)


def test_audited_reader_returns_what_python_can_returns():
    for name in ("python-can_issue_1905.blf", "python-can_test_CanFdMessage64.blf"):
        path = LOGS / name
        with open(path, "rb") as f:
            ours = list(AuditedBLFReader(f, str(path)))
        theirs = list(can.BLFReader(path))
        assert [m.timestamp for m in ours] == [m.timestamp for m in theirs]
        assert all(a.equals(b) for a, b in zip(ours, theirs, strict=True))


def test_mf4_bus_logging(tmp_path):
    pytest.importorskip("asammdf")
    path = tmp_path / "bus.mf4"
    with can.MF4Writer(path) as w:
        for k in range(20):
            w.on_message_received(
                can.Message(timestamp=5 + k * 0.01, arbitration_id=0x123, data=[k, 1, 2])
            )
    got, _ = frames(path)
    assert len(got) == 20 and bytes(got[3][0].data) == bytes([3, 1, 2])
    assert got[-1][1] - got[0][1] == pytest.approx(0.19, abs=1e-6)


def test_first_time_of_a_log_without_frames_is_infinite(tmp_path):
    (tmp_path / "e.log").write_text("\n\n")
    assert LogSource(tmp_path / "e.log").first_time() == math.inf
