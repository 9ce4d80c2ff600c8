"""One semantics: the columnar replay path gives the per-frame path's outputs, byte for byte.

The per-cycle CSVs, the events JSONL and the output log (BLF, candump, ASC) of a replay on
the columnar path (gateway/tools/replay_columnar.py) against the same replay frame by
frame, on the simulated scenarios, every log of the repository and random logs
(Hypothesis: lost, late and jittered frames, wrong lengths, foreign ids, remote and error
frames with bus-off and restart, Reset pulses); the summary equal but for the path and
the reader. What the columnar path does not take falls back, and the summary says why.
"""

from __future__ import annotations

import json
import math
import random

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from kit import BENCH_YAML, ROOT

from gateway.cli import main
from gateway.daemon.builder import load
from gateway.files.logs import read_logs
from gateway.tools.replay import ReplayOptions, own_ids, replay

SCENARIOS = ROOT / "config" / "scenarios"
LOGS = ROOT / "tests" / "fixtures" / "logs"
E2E_YAML = ROOT / "config" / "bench-e2e.yaml"


def both(log, tmp_path, config=BENCH_YAML, fmt=None, mode=None, options=None, **kw):
    """Replay ``log`` on both paths (``options``: :class:`ReplayOptions`); assert the
    outputs equal; the columnar summary."""
    out = {}
    for path in (False, None):
        gw = load(config, mode=mode)
        logs = read_logs([log], **kw)
        d = tmp_path / f"out-{path}"
        out[path] = (d, replay(gw, logs, d, log_names=[log], fmt=fmt, progress=False,
                                options=options, columnar=path))  # fmt: skip
    (a, sa), (b, sb) = out[False], out[None]
    same_outputs(a, b)
    assert sa.path == "per-frame (asked for)"
    return sb


def same_outputs(a, b):
    """Every file of the output directories ``a`` and ``b`` byte for byte equal (the
    summaries but for the path, the readers and the directory)."""
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    for name in names:
        if name.endswith(".summary.json"):
            ja, jb = (json.loads((d / name).read_text()) for d in (a, b))
            for j in (ja, jb):
                j.pop("path")
                j["outputs"] = {k: v.replace(str(a), "").replace(str(b), "") for k, v in
                                j["outputs"].items()}  # fmt: skip
                for r in j["logs"]:
                    r.pop("reader")
            assert jb == ja
        else:
            assert (b / name).read_bytes() == (a / name).read_bytes(), name


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp("sims")

    def make(name, suffix, config=BENCH_YAML):
        out = d / f"{name}{suffix}"
        if not out.exists():
            assert main(["simulate", str(SCENARIOS / f"{name}.yaml"), "-c", str(config),
                         "-o", str(out)]) == 0  # fmt: skip
        return out

    return make


@pytest.mark.parametrize("name", ["paper", "spike", "dropout", "invalid", "late", "split"])
@pytest.mark.parametrize("suffix", [".blf", ".log"])
def test_scenarios_replay_the_same_on_both_paths(simulated, tmp_path, name, suffix):
    s = both(simulated(name, suffix), tmp_path)
    assert s.path == "columnar" and s.cycles > 100
    assert s.logs[0]["reader"] == "bulk"


@pytest.mark.parametrize("fmt", ["asc", "log", "blf"])
def test_output_formats_and_range(simulated, tmp_path, fmt):
    s = both(simulated("paper", ".blf"), tmp_path, fmt=fmt, start=3.0, stop=21.5)
    assert s.path == "columnar"


@pytest.mark.parametrize("name", ["spike", "paper"])
def test_an_asc_input_is_read_by_the_bulk_reader_and_replayed_columnar(simulated, tmp_path, name):
    log = simulated(name, ".asc")
    s = both(log, tmp_path)
    assert s.path == "columnar" and s.logs[0]["reader"] == "bulk"


@pytest.mark.parametrize("path", sorted(p for p in LOGS.iterdir() if p.suffix != ".md"),
                         ids=lambda p: p.name)  # fmt: skip
def test_every_repository_log(tmp_path, path):
    s = both(path, tmp_path, fmt="blf")
    assert s.path == "columnar"


def test_what_it_does_not_take_falls_back_and_says_why(simulated, tmp_path):
    s = both(simulated("paper", ".blf"), tmp_path, mode="frame")
    assert s.path.startswith("per-frame (frame-triggered mode")
    e2e = simulated("bad_crc", ".blf", E2E_YAML)
    s = both(e2e, tmp_path / "e2e", config=E2E_YAML)
    assert s.path.startswith("per-frame (E2E-protected input")
    assert "replay path: per-frame (E2E" in "\n".join(s.lines())


# -- random logs ---------------------------------------------------------------------


def random_log(path, seed, drop, jitter, bad, seconds, pauses=(), own=0.0):
    """The bench config's sensor frames at 100 Hz with faults of the bus and the file;
    ``pauses``: (at, length) the log pauses ``length`` s at ``at`` of its frames (a
    fraction); ``own``: the share of cycles with a frame of the gateway's own ids."""
    gw = load(BENCH_YAML)
    db = gw.db
    rng = random.Random(seed)
    msgs = []
    names = []
    for var in gw.config.variables:
        for s in var.sensors:
            names.append((db.get_message_by_name(s.message), s.value, s.validity))
    reset = db.get_message_by_name(gw.config.variables[0].reset[0].message)
    t0 = 1_700_000_000.0 + rng.random()
    level = 0
    for k in range(int(seconds * 100)):
        base = t0 + k * 0.01
        for i, (m, value, validity) in enumerate(names):
            if rng.random() < drop:
                continue
            sig = m.get_signal_by_name(value)
            lo = sig.minimum if sig.minimum is not None else 0
            hi = sig.maximum if sig.maximum is not None else 100
            x = (lo + hi) / 2 + (hi - lo) * 0.01 * (i % 4) + rng.gauss(0, (hi - lo) * 0.002)
            if rng.random() < 0.01:
                x = lo + (hi - lo) * rng.random()
            d = {s.name: 0 for s in m.signals}
            d[value] = min(max(x, lo), hi)
            if validity is not None:
                d[validity.signal] = 1 if rng.random() > 0.02 else 0
            data = m.encode(d, strict=False)
            t = base + rng.random() * jitter
            if rng.random() < bad:
                data = data[:-1] if rng.random() < 0.5 else data + b"\0"
            msgs.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=m.frame_id,
                    is_extended_id=m.is_extended_frame,
                    data=data,
                    channel=0,
                )
            )
        if rng.random() < bad:
            msgs.append(
                can.Message(
                    timestamp=base + 0.001,
                    arbitration_id=rng.getrandbits(11),
                    data=rng.randbytes(8),
                    channel=0,
                )
            )
            msgs.append(
                can.Message(
                    timestamp=base + 0.002,
                    arbitration_id=names[0][0].frame_id,
                    is_remote_frame=True,
                    dlc=8,
                    channel=0,
                )
            )
        if rng.random() < bad / 3:
            err = rng.choice([0x40, 0x100, 0x140, 0x4])
            msgs.append(
                can.Message(
                    timestamp=base + 0.003,
                    is_error_frame=True,
                    arbitration_id=err,
                    dlc=8,
                    data=bytes(8),
                    channel=0,
                )
            )
        if k % 10 == 0:
            if rng.random() < 0.15:
                level = 1 - level
            d = {s.name: 0 for s in reset.signals}
            for r in gw.config.variables[k % 3].reset:
                d[r.signal] = level
            msgs.append(
                can.Message(
                    timestamp=base + 0.004,
                    arbitration_id=reset.frame_id,
                    data=reset.encode(d, strict=False),
                    channel=0,
                )
            )
    if own:
        mine = sorted(own_ids(gw.config, db))
        for k in range(int(seconds * 100)):
            if rng.random() < own:
                key = rng.choice(mine)
                msgs.append(can.Message(timestamp=t0 + k * 0.01 + 0.0045,
                                        arbitration_id=key & 0x1FFFFFFF,
                                        is_extended_id=bool(key & 0x80000000),
                                        data=rng.randbytes(8), channel=0))  # fmt: skip
    msgs.sort(key=lambda m: m.timestamp)
    for at, length in sorted(pauses):
        for m in msgs[int(at * len(msgs)) :]:
            m.timestamp += length
    if jitter > 0.012:  # some steps back (taken at the previous frame's time)
        for m in msgs[5::97]:
            m.timestamp -= 0.0005
    with can.Logger(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)
    return path  # fmt: skip


@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    seed=st.integers(0, 2**31),
    drop=st.sampled_from([0.0, 0.01, 0.2, 0.6]),
    jitter=st.sampled_from([0.0, 0.004, 0.009, 0.02]),
    bad=st.sampled_from([0.0, 0.02, 0.2]),
    suffix=st.sampled_from([".blf", ".log"]),
    fmt=st.sampled_from([None, "log", "blf", "asc"]),
    seconds=st.sampled_from([2.0, 4.0]),
    few=st.sampled_from([None, 0, 10**6]),
)
def test_random_logs_replay_the_same_on_both_paths(
    tmp_path_factory, seed, drop, jitter, bad, suffix, fmt, seconds, few
):
    """``few``: a step's samples written one by one up to this many frames (0: never,
    always the newest-sample search; None: the default)."""
    from gateway.core import columnar

    d = tmp_path_factory.mktemp("rnd")
    log = random_log(d / f"r{suffix}", seed, drop, jitter, bad, seconds)
    saved = columnar.FEW
    columnar.FEW = saved if few is None else few
    try:
        s = both(log, d, fmt=fmt)
    finally:
        columnar.FEW = saved
    assert s.path == "columnar"


@pytest.mark.parametrize("few", [0, 10**6])
def test_a_steps_samples_one_by_one_or_at_once_the_same(tmp_path, few, monkeypatch):
    """Both ways of feeding a step's samples (one by one for a step of few frames, else
    each lane's newest at once) give the per-frame path's outputs, on a log with drops,
    jitter, steps back and bad frames."""
    from gateway.core import columnar

    monkeypatch.setattr(columnar, "FEW", few)
    log = random_log(tmp_path / "f.blf", 11, 0.2, 0.009, 0.05, 4.0)
    assert both(log, tmp_path).path == "columnar"


def test_the_sweep_capture_takes_the_columnar_path_with_the_same_inputs(tmp_path):
    import numpy as np

    from gateway.tools.sweep.capture import capture

    log = random_log(tmp_path / "c.blf", 3, 0.2, 0.009, 0.02, 4.0)
    gw = load(BENCH_YAML)
    a = capture(gw, log, "PITCH_RATE", columnar=False)
    b = capture(gw, log, "PITCH_RATE")
    for k in ("slot", "values", "valid", "reset"):
        np.testing.assert_array_equal(getattr(b, k), getattr(a, k))
    assert (a.origin, a.first_t, a.pipeline, a.warnings) == (b.origin, b.first_t, b.pipeline,
                                                             b.warnings)  # fmt: skip
    assert b.log["reader"] == "bulk" and a.log["reader"] == "python-can"


# -- the replay's options (gaps, own frames, carried state, Resets on cue), fleets -------


@settings(max_examples=14, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    seed=st.integers(0, 2**31),
    drop=st.sampled_from([0.0, 0.05, 0.5]),
    jitter=st.sampled_from([0.0, 0.009, 0.02]),
    bad=st.sampled_from([0.0, 0.05]),
    suffix=st.sampled_from([".blf", ".log"]),
    pauses=st.lists(
        st.tuples(st.floats(0.05, 0.95), st.sampled_from([0.03, 0.3, 2.5, 40.0, 3 * 86400.0])),
        max_size=3,
    ),
    max_gap=st.sampled_from([None, 0.02, 0.25, math.inf]),
    carry=st.booleans(),
    reset_at=st.lists(st.floats(0.0, 8.0), max_size=3),
    own=st.sampled_from([0.0, 0.1]),
    keep_own=st.booleans(),
    chunk=st.sampled_from([None, 97]),
)
def test_random_logs_with_gaps_own_frames_and_resets_on_cue_the_same_on_both_paths(
    tmp_path_factory, seed, drop, jitter, bad, suffix, pauses, max_gap, carry, reset_at, own,
    keep_own, chunk,
):  # fmt: skip
    from gateway.files.logs import bulk

    if max_gap == math.inf:  # never a gap: both paths step every slot of a pause
        pauses = [(at, min(pause, 40.0)) for at, pause in pauses]
    d = tmp_path_factory.mktemp("opt")
    log = random_log(d / f"g{suffix}", seed, drop, jitter, bad, 3.0, pauses=pauses, own=own)
    options = ReplayOptions(max_gap=max_gap, carry_state=carry, reset_at=tuple(reset_at),
                            keep_own_frames=keep_own)  # fmt: skip
    saved = bulk.CHUNK
    bulk.CHUNK = chunk or saved  # short chunks: gaps and steps across their edges
    try:
        s = both(log, d, options=options)
    finally:
        bulk.CHUNK = saved
    assert s.path == "columnar"
    if own:
        assert s.own_frames and s.own_frames_kept == keep_own


def test_a_replays_own_output_log_replayed_again(simulated, tmp_path):
    """The output log of a replay holds the gateway's own frames: left out by default,
    kept when asked, the same on both paths."""
    first = both(simulated("paper", ".blf"), tmp_path / "first")
    out = tmp_path / "first" / "out-None" / "paper.blf"
    assert first.frames_out > 0
    for keep in (False, True):
        s = both(out, tmp_path / f"again-{keep}", options=ReplayOptions(keep_own_frames=keep))
        assert s.path == "columnar"
        assert sum(s.own_frames.values()) == first.frames_out
        assert s.own_frames_kept == keep


@pytest.mark.parametrize("carry", [False, True])
@pytest.mark.parametrize("suffix", [".blf", ".log", ".asc"])
def test_gaps_of_days_with_resets_on_cue_and_the_state_carried(tmp_path, carry, suffix):
    log = random_log(tmp_path / f"gap{suffix}", 11, 0.01, 0.004, 0.02, 6.0,
                     pauses=[(0.3, 2 * 86400.0), (0.7, 5.0)])  # fmt: skip
    options = ReplayOptions(carry_state=carry, reset_at=(0.5, 2.0, 2 * 86400.0 + 3.0, 9e6),
                            reset_variables=("PITCH_RATE",))  # fmt: skip
    s = both(log, tmp_path, options=options)
    assert s.path == "columnar"
    assert len(s.gaps) == 2 and all(g["carried"] == carry for g in s.gaps)
    assert len(s.resets) == 3 and any("--reset-at after the last step" in w for w in s.warnings)
    assert '"kind": "gap"' in next(tmp_path.glob("out-None/*.events.jsonl")).read_text()


def test_the_default_cli_replay_takes_the_columnar_path(simulated, tmp_path, capsys):
    log = simulated("paper", ".blf")
    assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(tmp_path / "a")]) == 0
    assert "replay path: columnar; read by paper.blf: bulk" in capsys.readouterr().out
    assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(tmp_path / "b"),
                 "--per-frame", "--max-gap", "0.5", "--carry-state", "--reset-at", "1,2",
                 "--keep-own-frames"]) == 0  # fmt: skip
    assert "replay path: per-frame (asked for)" in capsys.readouterr().out
    assert main(["replay", str(log), "-c", str(BENCH_YAML), "-o", str(tmp_path / "c"),
                 "--max-gap", "0.5", "--carry-state", "--reset-at", "1,2",
                 "--keep-own-frames"]) == 0  # fmt: skip
    assert "replay path: columnar" in capsys.readouterr().out
    same_outputs(tmp_path / "b", tmp_path / "c")


def test_a_fleets_logs_take_the_same_path_as_one_replay(simulated, tmp_path):
    from gateway.tools.replay_fleet import fleet

    logs = [simulated("paper", ".blf"), simulated("dropout", ".log"), simulated("spike", ".asc")]
    gaps = random_log(tmp_path / "gaps.log", 5, 0.02, 0.004, 0.02, 3.0, pauses=[(0.5, 30.0)],
                      own=0.1)  # fmt: skip
    logs.append(gaps)
    seen = []
    runs = {}
    for columnar in (False, None):
        out = tmp_path / f"fleet-{columnar}"
        runs[columnar] = fleet(BENCH_YAML, logs, out, progress=False, columnar=columnar)
        seen.append(out)
    a, b = seen
    assert (a / "fleet.csv").read_bytes() == (b / "fleet.csv").read_bytes()
    for o in runs[None].outcomes:
        assert o.error is None and o.summary["path"] == "columnar"
        same_outputs(a / o.unit.name, b / o.unit.name)
    assert all(o.summary["path"] == "per-frame (asked for)" for o in runs[False].outcomes)


@pytest.mark.parametrize("fmt", ["log", "blf", "asc"])
def test_nan_times_and_bus_error_lines_replay_the_same(tmp_path, fmt):
    log = random_log(tmp_path / "e.log", 9, 0.0, 0.0, 0.0, 2.0)
    lines = log.read_text().splitlines(keepends=True)
    lines[40] = "(nan) can0 123#00\n"
    lines[41] = lines[41].split(")")[0] + ") can0 20000040#0000000000000000 R\n"
    lines[90] = lines[90].split(")")[0] + ") vcan3 20000084#00080000000000AA\n"
    lines[95] = lines[95].split(")")[0] + ") can0 20000100#0000000000000000 R\n"
    log.write_text("".join(lines))
    s = both(log, tmp_path, fmt=fmt)
    assert s.path == "columnar" and s.logs[0]["no_time"] == 1
    assert s.pipeline["bus_off"] == 1 and s.pipeline["restarted"] == 1


@pytest.mark.parametrize("carry", [False, True])
def test_the_sweep_capture_of_a_log_with_gaps_the_same_on_both_paths(tmp_path, carry):
    import numpy as np

    from gateway.tools.sweep.capture import capture

    log = random_log(tmp_path / "g.log", 4, 0.05, 0.009, 0.02, 4.0,
                     pauses=[(0.25, 7.0), (0.6, 86400.0)])  # fmt: skip
    gw = load(BENCH_YAML)
    a = capture(gw, log, "PITCH_RATE", columnar=False, carry_state=carry)
    b = capture(gw, log, "PITCH_RATE", carry_state=carry)
    for k in ("slot", "values", "valid", "reset", "power_on"):
        np.testing.assert_array_equal(getattr(b, k), getattr(a, k))
    assert len(b.gaps) == 2 and b.gaps == a.gaps
    assert (a.origin, a.first_t, a.pipeline, a.warnings) == (b.origin, b.first_t, b.pipeline,
                                                             b.warnings)  # fmt: skip
    assert b.log["reader"] == "bulk"


# -- the outputs of a chunk of steps at once ---------------------------------------------


def _flushes(monkeypatch):
    """Count the writes of a chunk of steps' outputs."""
    from gateway.tools import replay_columnar

    calls = []
    real = replay_columnar._ChunkOutputs.flush

    def flush(self):
        calls.append(self.n)
        real(self)

    monkeypatch.setattr(replay_columnar._ChunkOutputs, "flush", flush)
    return calls


@pytest.mark.parametrize("suffix", [".blf", ".log"])
def test_outputs_written_many_steps_at_once_in_short_runs(simulated, tmp_path, monkeypatch,
                                                         suffix):  # fmt: skip
    """Runs of steps cut anywhere (7 steps, or 100 input frames) give the same bytes."""
    from gateway.tools import replay_columnar

    monkeypatch.setattr(replay_columnar, "MAX_STEPS", 7)
    monkeypatch.setattr(replay_columnar, "MAX_FRAMES", 100)
    calls = _flushes(monkeypatch)
    s = both(simulated("dropout", suffix), tmp_path)
    assert s.path == "columnar"
    assert len(calls) > s.cycles / 7 and max(calls) == 7


@pytest.mark.parametrize("fmt", ["blf", "log", "asc"])
def test_a_gap_of_many_slots_and_status_every_third_step(tmp_path, monkeypatch, fmt):
    """A 25 s pause stepped through slot by slot (``max_gap`` 60 s: 2 500 slots in one chunk,
    written 1 024 steps at a time), another crossed as a gap (the default), and status
    frames after every third step only."""
    from kit.configs import bench_dict, write_config

    log = random_log(tmp_path / "a.blf", 5, 0.01, 0.004, 0.02, 4.0)
    frames = list(can.LogReader(str(log)))
    half = frames[len(frames) // 2].timestamp
    for m in frames:
        if m.timestamp >= half:
            m.timestamp += 25.0
    gap = tmp_path / "gap.blf"
    with can.Logger(str(gap)) as w:
        for m in frames:
            w.on_message_received(m)
    config = write_config(tmp_path, bench_dict(), status_every=3)
    calls = _flushes(monkeypatch)
    s = both(gap, tmp_path, config=config, fmt=fmt, options=ReplayOptions(max_gap=60.0))
    assert s.path == "columnar" and s.cycles > 2800 and not s.gaps
    assert 1024 in calls
    s = both(gap, tmp_path / "crossed", config=config, fmt=fmt)
    assert s.path == "columnar" and len(s.gaps) == 1


def test_outputs_the_bulk_writer_does_not_take_are_written_step_by_step(simulated, tmp_path,
                                                                       monkeypatch):  # fmt: skip
    """A BLF output log without the one-struct path: the steps' frames through python-can's
    writer, step by step."""
    from gateway.files.logs import write

    monkeypatch.setattr(write, "_FAST_BLF", False)
    calls = _flushes(monkeypatch)
    s = both(simulated("spike", ".blf"), tmp_path, fmt="blf")
    assert s.path == "columnar" and not calls


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_an_asc_output_log_is_written_from_the_arrays(simulated, tmp_path, monkeypatch, suffix):
    """ASC output: the input frames and the steps' frames formatted from the arrays (a run of
    steps at once, cut short here), python-can's writer only for the log's first frame."""
    import can

    from gateway.files.logs import asc_out
    from gateway.tools import replay_columnar

    monkeypatch.setattr(replay_columnar, "MAX_STEPS", 7)
    calls = _flushes(monkeypatch)
    seen = []
    real = can.ASCWriter.on_message_received

    def one(self, msg):
        if not isinstance(self, asc_out._Probe):  # not the probe of a line's shape
            seen.append(msg)
        real(self, msg)

    log = simulated("spike", suffix)
    s = both(log, tmp_path, fmt="asc")
    assert s.path == "columnar" and calls and max(calls) == 7
    monkeypatch.setattr(can.ASCWriter, "on_message_received", one)
    s = replay(load(BENCH_YAML), read_logs([log]), tmp_path / "again", log_names=[log],
               fmt="asc", progress=False)  # fmt: skip
    assert s.path == "columnar" and s.frames_out > 0
    assert len(seen) == 1


@pytest.mark.parametrize("fmt", ["log", "blf", "asc"])
def test_steps_before_the_first_known_frame_send_on_no_channel(tmp_path, fmt):
    """Foreign frames on another channel for 0.2 s before the first sensor frame: the steps
    before it have no channel for their frames (the writer's default), as frame by frame."""
    log = random_log(tmp_path / "a.log", 7, 0.0, 0.0, 0.0, 2.0)
    frames = list(can.LogReader(str(log)))
    t0 = frames[0].timestamp
    foreign = [can.Message(timestamp=t0 - 0.2 + k * 0.01, arbitration_id=0x7AA, data=b"\1",
                           channel=1) for k in range(20)]  # fmt: skip
    late = tmp_path / "late.log"
    with can.Logger(str(late)) as w:
        for m in foreign + frames:
            w.on_message_received(m)
    s = both(late, tmp_path, fmt=fmt)
    assert s.path == "columnar"
