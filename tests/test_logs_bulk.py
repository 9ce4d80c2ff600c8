"""The bulk readers (gateway.files.logs.bulk) against python-can's readers, frame for frame.

Every log of the repository, and logs python-can's own writers make with error, remote,
FD (BRS, ESI) and extended frames, on several channels; then the source's policies
(time made monotonic, channels, range, report) against :class:`LogSource`'s.
"""

from __future__ import annotations

import gzip
import random
import re

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from kit import ROOT

from gateway.errors import InputError
from gateway.files.logs import LogSource, log_format
from gateway.files.logs import bulk as bulk_mod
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


def assert_hands_over(path, *, line, frame, read):
    """Both sources refuse ``path`` naming the file and ``line``; the bulk reader had
    handed over to python-can at ``frame``, and the ``read`` frames before are counted."""
    where = rf"{re.escape(path.name)}:{line}: cannot read this .* log"
    with pytest.raises(InputError, match=where):
        list(LogSource(path))
    src = BulkSource(path)
    with pytest.raises(InputError, match=rf"{where}.*\({read} frames read before\)"):
        list(src.chunks())
    assert f"python-can from frame {frame}" in src.report.reader, src.report.reader
    assert src.report.read == read


def test_bad_lines_fall_back_to_python_can_from_there(tmp_path):
    path = tmp_path / "odd.log"
    lines = [f"({1.0 + k * 0.01:f}) can0 1{k % 10:02X}#0011{k % 256:02X}\n" for k in range(100)]
    lines[60] = "(1.600000) can0 123#ABC\n"  # odd digits: python-can reads it its own way
    lines[70] = "garbage here\n"
    path.write_text("".join(lines))
    assert_hands_over(path, line=71, frame=61, read=70)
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


# -- ASC ----------------------------------------------------------------------------------

HEAD = "date Mon Jan 09 10:11:12.123 2023\nbase hex  timestamps absolute\ninternal events logged\n"
TRIGGER = "Begin Triggerblock Mon Jan 09 10:11:12.123 2023\n"


def _text(path):
    if path.name.endswith(".gz"):
        return gzip.open(path, "rt", encoding="utf-8", errors="replace", newline=None)
    return open(path, encoding="utf-8", errors="replace", newline=None)


def asc_bulk_relative(path):
    """The bulk ASC parse in python-can's default mode (times from 0, as can.LogReader)."""
    out = []
    with _text(path) as f:
        try:
            for chunk in bulk_mod._asc(f, relative=True):
                out.extend(fields(m) for m in chunk.messages())
        except bulk_mod._Unparsed:
            return out, "unparsed"
    return out, None


def asc_reference_relative(path):
    """python-can's own reader with its defaults: can.LogReader where it opens the file
    (plain ASCII), else ASCReader on the text as quadvote decodes it."""
    plain = not path.name.endswith(".gz") and path.read_bytes().isascii()
    out = []
    with _text(path) as f:
        reader = can.LogReader(str(path)) if plain else can.ASCReader(f)
        try:
            for m in reader:
                out.append(fields(m))
        except Exception:
            return out, "raises"
        finally:
            reader.stop()
    return out, None


def check_asc(path, *, bulk_reader="bulk"):
    """Bulk == python-can on ``path``, absolute (quadvote's) and relative (can.LogReader's)
    times, the source policies and report too; returns the frames."""
    got_rel, err_rel = asc_bulk_relative(path)
    want_rel, err_want = asc_reference_relative(path)
    if err_rel is None:
        assert err_want is None and got_rel == want_rel
    else:  # the bulk parse hands over (python-can raises there, or a time is not finite)
        assert got_rel == want_rel[: len(got_rel)]
    want = reference(path)
    if want is not None:
        got, reader = bulk(path)
        assert got == want
        if bulk_reader is not None:
            assert reader == bulk_reader, reader
    compare_sources(path)
    return want


@pytest.mark.parametrize(
    "path", [p for p in repo_logs() if log_format(p) == "asc"], ids=lambda p: p.name
)
def test_every_repository_asc_against_can_logreader(path):
    assert check_asc(path)


def test_generated_asc_in_small_chunks(tmp_path, monkeypatch):
    """ASCWriter's mixed log read a few lines a chunk: every chunk boundary, and in one
    chunk the classic lines of many layouts beside the FD, error and remote ones."""
    path = tmp_path / "mixed.asc"
    with can.ASCWriter(str(path)) as w:
        for m in mixed_frames(1500, seed=19):
            w.on_message_received(m)
    assert len(check_asc(path)) == 1500
    for hint in (1, 100, 1000):
        monkeypatch.setattr(bulk_mod, "_ASC_HINT", hint)
        assert len(check_asc(path)) == 1500


CLASSIC = [
    "   0.001000 1  123             Rx   d 8 01 02 03 04 05 06 07 08\n",
    "   0.002000 2  18EBFF00x       Tx   d 8 FF 00 0C FE 00 00 00 00  Length = 239910 "
    "BitCount = 124 ID = 1784\n",
    "   0.003000 1  7FF             Rx   d 0 \n",
    "   0.004000 3  1x              Rx   d 2 AA BB\n",
]
VARIANTS = {
    "canoe classic": HEAD + TRIGGER + "   0.000000 Start of measurement\n" + "".join(CLASSIC)
    + "End TriggerBlock\n",
    "dec base": "date Mon Jan 09 10:11:12.123 2023\nbase dec  timestamps absolute\n"
    "internal events logged\n" + TRIGGER
    + "   0.001000 1  291             Rx   d 8 1 2 3 4 5 6 7 255\n"
    "   0.002000 2  419430400x      Tx   d 3 10 20 30\n"
    "   0.003000 1  100             Rx   r 8\n"
    "   0.004000 CANFD   1 Rx        300                                   1 0 9 12 1 2 3 4 5 "
    "6 7 8 9 10 11 12 0 0 0 0 0 0 0 0\n"
    "   0.005000 1  ErrorFrame\n",
    "relative timestamps": HEAD.replace("absolute", "relative") + TRIGGER + "".join(CLASSIC),
    "no date": "base hex  timestamps absolute\ninternal events logged\n" + "".join(CLASSIC),
    "no events line": "date Mon Jan 09 10:11:12.123 2023\nbase hex  timestamps absolute\n"
    + "".join(CLASSIC),  # python-can takes the first frame line for the header's end
    "fd": HEAD + TRIGGER
    + "   0.001000 CANFD   1 Rx        123                                   1 0 f 64 "
    + " ".join(f"{k:02X}" for k in range(64)) + "        0    0     1000        0        0"
    "        0        0        0\n"
    "   0.002000 CANFD   2 Tx   1FFFFFFFx  Some_Name                       0 1 9 12 "
    "01 02 03 04 05 06 07 08 09 0A 0B 0C   102203  133   303000 e0006659 46500250 4b140250 "
    "20011736 2001040d\n"
    "   0.003000 CANFD   1 Rx        300                                   0 0 8  0 0 0 0 0 0 0"
    "\n"  # FD remote: data length 0
    "   0.004000 CANFD   1 Rx        301                                   1 1 9  8 01 02 03 04"
    " 05 06 07 08 0 0 0 0 0 0\n"  # DLC 9 against 8 bytes: python-can warns
    "   0.004100 CANFD   1 Rx        302  Name1  1 0 8  8 01 02 03 04 05 06 07 08 0 0\n"
    "   0.004200 CANFD   1 Rx        303  12345  1 0 8  8 01 02 03 04 05 06 07 08 0 0\n"
    "   0.005000 CANFD   3 Tx ErrorFrame Not Acknowledge error, dominant error flag fffe c7 "
    "31ca Arb. 556 44 0 0 f 64\n" + "".join(CLASSIC),
    "error remote extended channels": HEAD + TRIGGER
    + "   0.001000 1  ErrorFrame\n   0.001500 2 ErrorFrame ECC: 10100010\n"
    "   0.002000 3  100             Tx   r\n   0.002500 4  200x            Rx   r 8\n"
    "   0.003000 12  1ABCDEF0x      Rx   d 4 01 02 03 04\n"
    "   0.004000 255  7             Tx   d 1 FF\n" + "".join(CLASSIC),
    "odd whitespace": HEAD + TRIGGER
    + "\t0.001000\t1\t123\tRx\td\t8\t01\t02\t03\t04\t05\t06\t07\t08\n"
    "0.002000 1 124 Rx d 3 a b c\n"  # single-digit, lower-case bytes
    "      0.003000   1     125       Tx     d   2   0a   0B      \n"
    "   0.004000 1  126             Rx   D 1 01\n"  # "D": python-can takes any non-r
    "   0.005000 1  127             rx   d 1 01\n"  # "rx": matched, not "Rx": Tx
    "   0.006000 1  128             Rx   d c 01 02 03 04 05 06 07 08 09\n"  # DLC 12 > 8
    "   0.007000 1  129             Rx   d 8 01 02\n"  # fewer bytes than the DLC
    "   0.008000 1  0000012345      Rx   d 1 01\n"  # 10 id digits
    "   0.009000 1  12Ax            Rx   d 1 01\n   0.010000 01  12AX  Rx  d 1 01\n"
    "\x0c   0.011000 1  130             Rx   d 1 01\x0b\n" + "".join(CLASSIC),
    "truncated last line": HEAD + TRIGGER + "".join(CLASSIC)
    + "   0.005000 1  123             Rx   d 8 01 02 0",
    "truncated mid id": HEAD + TRIGGER + "".join(CLASSIC) + "   0.005000 1  12",
    "garbage lines": HEAD + TRIGGER + CLASSIC[0]
    + "garbage here\n\n   1.015991 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%\n"
    "   0.015991 CAN 1 Status:chip status error passive - TxErr: 132 RxErr: 0\n"
    "   3.297743 1  J1939TP FEE3p        6    0  0   -   Rx   d 23 A0 0F A6 60\n"
    "// a comment\n   2.1 1 123 Qx d 1 01\n"
    "   2.2 CANFD\n   2.3 canfd 1 Rx 123 1 0 8 8 01 02 03 04 05 06 07 08\n"
    "  2.4 1 12\u00e9 Rx d 1 01\n  2.5 1 123 Rx d 1 01 \u00e9\u00e9\n"
    "2.6 1  123  Rx  d  8  01 02 03 04 05 06 07 08 \u3000 x\n" + "".join(CLASSIC[1:]),
    "long timestamps": HEAD + TRIGGER + "".join(CLASSIC)
    + "6183340.9841433666 1  123             Rx   d 1 01\n"  # 17 digits: M / 10**k differs
    "618334.098414336 1  123             Rx   d 1 01\n"  # 15 digits: exact
    "   0.000000000000000000001 1  123   Rx   d 1 01\n",
    "an infinite time": HEAD + TRIGGER + "".join(CLASSIC)
    + "9" * 400 + ".0 1  123             Rx   d 1 01\n" + "".join(CLASSIC),  # float(): inf
    "two trigger blocks": HEAD + TRIGGER + "".join(CLASSIC) + "End TriggerBlock\n"
    "Begin Triggerblock Tue Jan 10 08:00:00.500 2023\n" + "".join(CLASSIC) + "End TriggerBlock\n",
}  # fmt: skip


@pytest.mark.parametrize("name", list(VARIANTS))
@pytest.mark.parametrize("hint", [None, 1, 120])
def test_hand_written_asc_variants(tmp_path, monkeypatch, name, hint):
    if hint is not None:
        monkeypatch.setattr(bulk_mod, "_ASC_HINT", hint)
    path = tmp_path / "v.asc"
    path.write_text(VARIANTS[name], encoding="utf-8", newline="\r\n" if "white" in name else "\n")
    if "infinite" not in name:
        assert check_asc(path)
        return
    # python-can reads on from the frame stamped inf, so that its line is told
    assert len(check_asc(path, bulk_reader="bulk, then python-can from frame 5 (a line the bulk "
                         "reader does not take)")) == 9  # fmt: skip
    src = compare_sources(path)
    assert src.report.no_time == 1 and src.report.first_no_time == f"{path}:9"


def test_asc_line_python_can_raises_on_names_the_file_and_line(tmp_path):
    """A classic line with fewer bytes than its DLC and text after them: python-can's int()
    fails on the text; the bulk reader hands over at that frame, the error names the line
    and the frames before it are kept."""
    lines = [f"   {k * 0.01:.6f} 1  1{k % 10:02X}             Rx   d 2 00 {k % 256:02X}\n"
             for k in range(100)]  # fmt: skip
    lines[70] = "   0.700000 1  123             Rx   d 8 01 02  Length = 5\n"
    path = tmp_path / "bad.asc"
    path.write_text(HEAD + TRIGGER + "".join(lines))
    assert_hands_over(path, line=75, frame=71, read=70)
    check_asc(path, bulk_reader="bulk, then python-can from frame 71 (a line the bulk reader "
              "does not take)")  # fmt: skip
    for bad in ("d 2 01 G1", "d 2 01 1FF", "d 1 +1"):  # not hex, over 255, int()'s sign
        lines[70] = f"   0.700000 1  123             Rx   {bad}\n"
        path.write_text(HEAD + TRIGGER + "".join(lines))
        if "+" in bad:  # int("+1", 16) is 1: python-can takes it, by its own line code
            assert len(check_asc(path)) == 100
            continue
        with pytest.raises(InputError, match=r"bad\.asc:75: cannot read this ASC log"):
            list(BulkSource(path).chunks())
        check_asc(path, bulk_reader=None)


HEX_CASE = st.sampled_from(["{:X}", "{:x}"])
SPACE = st.sampled_from([" ", "  ", "   ", "\t", " \t "])


@st.composite
def asc_line(draw):
    """A line of a Vector ASC log: mostly classic frames in CANoe's and ASCWriter's
    layouts, with FD, error, remote, event and junk lines among them."""
    t = draw(st.integers(0, 10**9)) / 10 ** draw(st.integers(1, 9))
    stamp = f"{t:.{draw(st.integers(1, 9))}f}"
    ch = draw(st.integers(1, 16))
    sp = draw(SPACE)
    kind = draw(st.sampled_from(["classic"] * 6 + ["fd", "error", "remote", "event", "junk"]))
    ext = draw(st.booleans())
    ident = draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF))
    id_text = draw(HEX_CASE).format(ident) + ("x" if ext else "")
    dirn = draw(st.sampled_from(["Rx", "Tx"]))
    if kind == "classic":
        dlc = draw(st.integers(0, 15))
        n = draw(st.sampled_from([min(8, can.util.dlc2len(dlc)), draw(st.integers(0, 8))]))
        data = [draw(HEX_CASE).format(b).zfill(draw(st.sampled_from([1, 2])))
                for b in draw(st.lists(st.integers(0, 255), min_size=n, max_size=n))]  # fmt: skip
        tail = draw(st.sampled_from(["", "  Length = 239910 BitCount = 124 ID = 1784"]))
        if n < min(8, can.util.dlc2len(dlc)):
            tail = ""  # python-can would raise on the tail's first word
        return (f"{' ' * draw(st.integers(0, 4))}{stamp}{sp}{ch}{sp}{id_text:<15}{sp}{dirn}"
                f"{sp}d {dlc:x} {' '.join(data)}{tail}")  # fmt: skip
    if kind == "fd":
        size = draw(st.sampled_from([0, 1, 8, 12, 16, 20, 24, 32, 48, 64]))
        data = " ".join(f"{b:02X}" for b in draw(st.binary(min_size=size, max_size=size)))
        brs, esi = draw(st.integers(0, 1)), draw(st.integers(0, 1))
        name = draw(st.sampled_from(["", "Name_12", "12345"]))  # digits: python-can's BRS
        return (f"{stamp} CANFD {ch:>3} {dirn}{sp}{id_text:>8}  {name:>32} {brs} {esi} "
                f"{can.util.len2dlc(size):x} {size:>2} {data} 0 0 1000 0 0 0 0 0")  # fmt: skip
    if kind == "error":
        return f"{stamp} {ch}{sp}ErrorFrame{draw(st.sampled_from(['', ' ECC: 10100010']))}"
    if kind == "remote":
        after = draw(st.sampled_from(["", "8", "12", "x", "Length = 1704000"]))
        return f"{stamp} {ch}{sp}{id_text:<15}{sp}{dirn}{sp}r {after}"
    if kind == "event":
        return draw(st.sampled_from([
            f"{stamp} {ch}  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%",
            f"{stamp} CAN {ch} Status:chip status error active", "// comment",
            f"{stamp} Start of measurement", "End TriggerBlock",
            "Begin Triggerblock Tue Jan 10 08:00:00.500 2023",
        ]))  # fmt: skip
    return draw(st.text(st.characters(codec="utf-8", exclude_characters="\r\n"), max_size=40))


@settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(lines=st.lists(asc_line(), min_size=1, max_size=60), hint=st.sampled_from([1, 200, 10**6]))
@example(  # found by this test: a line python-can warned of, then a clock reset at it (the
    # skipped line was counted after the report was made, and the report said none)
    lines=[
        "0.0 1 0               Rx d 0 ",
        "1.1 1 0               Rx d 0 ",
        "0.0 CANFD   1 Rx        0      12345 0 0 1  1 00 0 0 1000 0 0 0 0 0",
    ],
    hint=1,
)
def test_random_asc_logs_read_as_python_can_reads_them(tmp_path, monkeypatch, lines, hint):
    monkeypatch.setattr(bulk_mod, "_ASC_HINT", hint)
    path = tmp_path / "h.asc"
    path.write_text(HEAD + TRIGGER + "\n".join(lines) + "\n", encoding="utf-8")
    check_asc(path, bulk_reader=None)


@st.composite
def can_frame(draw):
    """A frame python-can's ASCWriter can write: classic, remote, error or FD."""
    ext = draw(st.booleans())
    kw = {
        "timestamp": 1_700_000_000 + draw(st.integers(0, 10**9)) / 1e6,
        "arbitration_id": draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF)),
        "is_extended_id": ext,
        "channel": draw(st.integers(0, 15)),
        "is_rx": draw(st.booleans()),
    }
    kind = draw(st.sampled_from(["classic"] * 4 + ["remote", "error", "fd"]))
    if kind == "classic":
        kw["data"] = draw(st.binary(max_size=8))
    elif kind == "remote":
        kw.update(is_remote_frame=True, dlc=draw(st.integers(0, 8)))
    elif kind == "error":
        kw["is_error_frame"] = True
    else:
        size = draw(st.sampled_from([0, 1, 8, 12, 16, 20, 24, 32, 48, 64]))
        kw.update(is_fd=True, data=draw(st.binary(min_size=size, max_size=size)),
                  bitrate_switch=draw(st.booleans()),
                  error_state_indicator=draw(st.booleans()))  # fmt: skip
    return can.Message(**kw)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(msgs=st.lists(can_frame(), min_size=1, max_size=80), hint=st.sampled_from([1, 300, 10**6]))
def test_random_frames_through_asc_writer_read_as_python_can_reads_them(
    tmp_path, monkeypatch, msgs, hint
):
    monkeypatch.setattr(bulk_mod, "_ASC_HINT", hint)
    path = tmp_path / "w.asc"
    with can.ASCWriter(str(path)) as w:
        for m in sorted(msgs, key=lambda m: m.timestamp):
            w.on_message_received(m)
    assert len(check_asc(path)) == len(msgs)


def _frames(start: int, n: int) -> Frames:
    return Frames.from_messages(
        [can.Message(timestamp=float(start + i), arbitration_id=start + i, data=[i & 0xFF])
         for i in range(n)]
    )  # fmt: skip


def test_small_reader_chunks_are_joined_and_an_error_keeps_what_was_read() -> None:
    # a BLF container holds a few thousand frames: joined to a chunk of CHUNK at least,
    # in order; a reader error comes after the frames read before it, none lost
    def parts(fail: bool):  # type: ignore[no-untyped-def]
        yield _frames(0, 3)
        yield _frames(3, 3)
        yield _frames(6, 3)
        if fail:
            raise InputError("x.blf: corrupt container at byte 1234")
        yield _frames(9, 2)

    got = list(bulk_mod._coalesced(parts(False), size=5))
    assert [len(c) for c in got] == [6, 5]
    assert np.concatenate([c.t for c in got]).tolist() == [float(i) for i in range(11)]
    seen: list[Frames] = []
    with pytest.raises(InputError, match="byte 1234"):
        for chunk in bulk_mod._coalesced(parts(True), size=5):
            seen.append(chunk)
    assert [len(c) for c in seen] == [6, 3]
