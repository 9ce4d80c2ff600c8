"""The ``quadvote vote`` CSV front end: the cycle-by-cycle formats, errors with line numbers."""

from __future__ import annotations

import io
import subprocess
import sys

import numpy as np
import pytest
from kit.paths import ROOT

from gateway.cli import main
from gateway.core.scenario import paper_section4
from gateway.errors import InputError
from gateway.files.csvio import OUTPUT_COLUMNS, read_inputs
from gateway.files.paramfile import load_params
from gateway.voter import VoterBank

PARAMS = str(ROOT / "config" / "params" / "paper.yaml")


def paper_csv(path, cycles=None) -> None:
    sc = paper_section4()
    n = len(sc) if cycles is None else cycles
    with open(path, "w") as f:
        f.write("t,s1,s2,s3,s4,v1,v2,v3,v4,reset\n")
        for k in range(n):
            cells = [repr(float(sc.t[k]))] + [repr(float(v)) for v in sc.values[k]]
            f.write(",".join([*cells, "1", "1", "1", "1", "0"]) + "\n")


#: the output columns the format fixes, first and in this order (extra columns may follow)
FIXED_OUTPUT = (
    "t", "voted", "faded", "quality",
    *(f"{name}{i}" for name in ("valid", "inst", "miscompare", "range", "flagged",
                                "osc_possible", "osc") for i in (1, 2, 3, 4)),
    "split_suspected", "split_confirmed",
)  # fmt: skip


def test_output_columns_in_notes_order():
    assert len(FIXED_OUTPUT) == 34
    assert OUTPUT_COLUMNS[:34] == FIXED_OUTPUT
    assert OUTPUT_COLUMNS[34:] == ("reacquired",)  # R-D-21, after the fixed ones


def test_vote_paper_scenario_matches_the_bank(tmp_path):
    src, out = tmp_path / "in.csv", tmp_path / "out.csv"
    paper_csv(src)
    assert main(["vote", "--params", PARAMS, str(src), "-o", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == ",".join(OUTPUT_COLUMNS)
    rows = [line.split(",") for line in lines[1:]]
    sc = paper_section4()
    assert len(rows) == len(sc)
    outs = VoterBank(load_params(PARAMS)).run(sc.values, sc.validities, sc.reset)
    for k in (0, 450, 700, 1750, 3000, 3999):
        row, o = rows[k], outs[k]
        assert float(row[1]) == o.voted[0] and float(row[2]) == o.faded[0]
        assert int(row[3]) == o.quality[0]
        assert [int(c) for c in row[4:8]] == o.valid[0].astype(int).tolist()
        assert [int(c) for c in row[12:16]] == o.miscompare[0].astype(int).tolist()
    assert rows[-1][3] == "0" and float(rows[-1][1]) == pytest.approx(6.45)


def test_optional_validity_and_reset_columns_default():
    data = read_inputs(io.StringIO("s1,s2,s3,s4,t\n1,2,3,4,0\n1,2,3,4,0.01\n"))
    assert data.validities.all() and not data.reset.any()
    assert data.values[1].tolist() == [1, 2, 3, 4]
    data = read_inputs(io.StringIO("t,s1,s2,s3,s4,v3,reset\n0,1,2,3,4,0,1\n"))
    assert data.validities[0].tolist() == [True, True, False, True]
    assert data.reset[0]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "<x>: empty file"),
        ("t,s1,s2,s3\n0,1,2,3\n", "<x>:1: missing column 's4'"),
        ("t,s1,s2,s3,s4,s5\n", "<x>:1: unknown column 's5'"),
        ("t,s1,s1,s3,s4\n", "<x>:1: column 's1' appears twice"),
        ("t,s1,s2,s3,s4\n0,1,2,3,4\n0.01,1,x,3,4\n", "<x>:3: column 's2': not a number: 'x'"),
        (
            "t,s1,s2,s3,s4\n0,1,2,3,4\n0.01,1,2,3\n",
            "<x>:3: expected 5 cells as in the header, got 4",
        ),
        ("t,s1,s2,s3,s4,v1\n0,1,2,3,4,2\n", "<x>:2: column 'v1': must be 0 or 1, got '2'"),
        ("t,s1,s2,s3,s4\n1,1,2,3,4\n0.5,1,2,3,4\n", "<x>:3: column 't': goes backwards"),
        ("t,s1,s2,s3,s4\nnan,1,2,3,4\n", "<x>:2: column 't': must be finite"),
    ],
)
def test_malformed_csv_names_the_line(text, message):
    with pytest.raises(InputError) as err:
        read_inputs(io.StringIO(text), "<x>")
    assert str(err.value).startswith(message)
    assert "\n" not in str(err.value)


def test_nan_sample_is_accepted_as_an_invalid_sample():
    data = read_inputs(io.StringIO("t,s1,s2,s3,s4\n0,nan,2,3,4\n"))
    assert np.isnan(data.values[0, 0])


def test_bad_input_leaves_existing_output_untouched(tmp_path, capsys):
    src, out = tmp_path / "in.csv", tmp_path / "out.csv"
    src.write_text("t,s1,s2,s3,s4\n0,1,2,3,4\n0.01,1,oops,3,4\n")
    out.write_text("previous results\n")
    assert main(["vote", "-p", PARAMS, str(src), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "in.csv:3" in err and "Traceback" not in err
    assert out.read_text() == "previous results\n"


def test_stdin_to_stdout_via_python_m_gateway():
    text = "t,s1,s2,s3,s4\n0,3.4,3.2,3.0,2.9\n0.01,3.4,3.2,3.0,2.9\n"
    proc = subprocess.run(
        [sys.executable, "-m", "gateway", "vote", "--params", PARAMS, "-"],
        input=text, capture_output=True, text=True, check=True, cwd=ROOT,
    )  # fmt: skip
    lines = proc.stdout.splitlines()
    assert len(lines) == 3
    assert lines[1].split(",")[1:4] == ["3.1", "3.1", "4"]


def test_bad_params_file_is_refused_before_running(tmp_path, capsys):
    bad = tmp_path / "p.yaml"
    bad.write_text(
        (ROOT / "config" / "params" / "paper.yaml")
        .read_text()
        .replace("persistent_off: 1.0", "persistent_off: 2.0")
    )
    src = tmp_path / "in.csv"
    paper_csv(src, cycles=10)
    assert main(["vote", "-p", str(bad), str(src), "-o", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "miscompare.persistent_off" in err and "2.0" in err
    assert not (tmp_path / "o.csv").exists()


def test_debug_shows_traceback(tmp_path, capsys):
    assert main(["--debug", "vote", "-p", str(tmp_path / "none.yaml"), "-"]) == 2
    assert "Traceback" in capsys.readouterr().err


# -------------------------------------------------------------- bad-input probes


def _run_vote(tmp_path, data: bytes, capsys, out_name="out.csv"):
    src = tmp_path / "in.csv"
    src.write_bytes(data)
    out = tmp_path / out_name
    rc = main(["vote", "-p", PARAMS, str(src), "-o", str(out)])
    return rc, out, capsys.readouterr().err


ROWS = "t,s1,s2,s3,s4\n0,3.4,3.2,3.0,2.9\n0.01,3.4,3.2,3.0,2.9\n"


def test_utf8_byte_order_mark_is_accepted(tmp_path, capsys):
    rc, out, err = _run_vote(tmp_path, b"\xef\xbb\xbf" + ROWS.encode(), capsys)
    assert rc == 0, err
    assert out.read_text().splitlines()[1].split(",")[1:4] == ["3.1", "3.1", "4"]


def test_utf16_with_its_mark_is_read(tmp_path, capsys):
    rc, out, err = _run_vote(tmp_path, ROWS.encode("utf-16"), capsys)
    assert rc == 0, err
    assert len(out.read_text().splitlines()) == 3


def test_utf16_without_a_mark_is_one_line_error(tmp_path, capsys):
    rc, out, err = _run_vote(tmp_path, ROWS.encode("utf-16-le"), capsys)
    assert rc == 2 and "Traceback" not in err and not out.exists()
    assert err.startswith("error: ") and "in.csv:1: looks like UTF-16" in err
    assert err.count("\n") == 1


def test_non_utf8_byte_is_one_line_error_naming_the_line(tmp_path, capsys):
    data = (ROWS + "0.02,3.4,3.2,3.0,2.9 \xff\n").encode("latin-1")
    rc, out, err = _run_vote(tmp_path, data, capsys)
    assert rc == 2 and "Traceback" not in err and not out.exists()
    assert "in.csv:4: not UTF-8 text (byte 0xff at column 22)" in err


def test_duplicate_t_is_refused_naming_both_lines(tmp_path, capsys):
    rc, out, err = _run_vote(tmp_path, (ROWS + "0.01,3.4,3.2,3.0,2.9\n").encode(), capsys)
    assert rc == 2 and not out.exists()
    assert "in.csv:4: column 't': 0.01 repeats line 3's" in err


def test_a_gap_in_t_is_voted_and_warned_with_the_line(tmp_path, capsys):
    rc, out, err = _run_vote(tmp_path, (ROWS + "5.01,3.4,3.2,3.0,2.9\n").encode(), capsys)
    assert rc == 0 and len(out.read_text().splitlines()) == 4
    assert (
        "warning: " in err and "1 gaps in t" in err and "line 4: t jumps 5 s (500 periods)" in err
    )


def test_output_keeps_an_existing_files_mode(tmp_path, capsys):
    out = tmp_path / "out.csv"
    out.write_text("old\n")
    out.chmod(0o644)
    rc, out, _ = _run_vote(tmp_path, ROWS.encode(), capsys)
    assert rc == 0 and (out.stat().st_mode & 0o777) == 0o644
    out.chmod(0o640)
    rc, out, _ = _run_vote(tmp_path, ROWS.encode(), capsys)
    assert (out.stat().st_mode & 0o777) == 0o640


def test_new_output_gets_the_umask_mode(tmp_path, capsys):
    import os

    old = os.umask(0o022)
    try:
        rc, out, _ = _run_vote(tmp_path, ROWS.encode(), capsys, "new.csv")
    finally:
        os.umask(old)
    assert rc == 0 and (out.stat().st_mode & 0o777) == 0o644


def test_output_to_a_directory_leaves_no_stray_file(tmp_path, capsys):
    (tmp_path / "outdir").mkdir()
    rc, out, err = _run_vote(tmp_path, ROWS.encode(), capsys, "outdir")
    assert rc == 2 and "outdir: is a directory" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv", "outdir"]
    assert list(out.iterdir()) == []


def test_vote_streams_memory_does_not_grow_with_the_rows(tmp_path):
    """5 000 more rows cost no more memory: a vote that held them would need about 1 MB.

    Peaks are taken after a warm-up run (imports, caches) and a collection, so that
    what the first call loads once, or garbage a collection happens to leave, is not
    counted against either size."""
    import gc
    import tracemalloc

    def peak(n: int) -> int:
        src = tmp_path / f"in{n}.csv"
        with open(src, "w") as f:
            f.write("t,s1,s2,s3,s4\n")
            for k in range(n):
                f.write(f"{k / 100:.2f},3.4,3.2,3.0,2.9\n")
        gc.collect()
        tracemalloc.start()
        assert main(["vote", "-p", PARAMS, str(src), "-o", str(tmp_path / "o.csv")]) == 0
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    peak(100)
    small, large = peak(1000), peak(6000)
    assert large - small < 192 * 1024, (small, large)
