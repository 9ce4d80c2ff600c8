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
import random

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from kit import BENCH_YAML, ROOT

from gateway.cli import main
from gateway.daemon.builder import load
from gateway.files.logs import read_logs
from gateway.tools.replay import replay

SCENARIOS = ROOT / "config" / "scenarios"
LOGS = ROOT / "tests" / "fixtures" / "logs"
E2E_YAML = ROOT / "config" / "bench-e2e.yaml"


def both(log, tmp_path, config=BENCH_YAML, fmt=None, mode=None, **kw):
    """Replay ``log`` on both paths; assert the outputs equal; the columnar summary."""
    out = {}
    for path in (False, None):
        gw = load(config, mode=mode)
        logs = read_logs([log], **kw)
        d = tmp_path / f"out-{path}"
        out[path] = (d, replay(gw, logs, d, log_names=[log], fmt=fmt, progress=False,
                                columnar=path))  # fmt: skip
    (a, sa), (b, sb) = out[False], out[None]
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
    assert sa.path == "per-frame (asked for)"
    return sb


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


def test_an_asc_input_is_read_by_python_can_and_replayed_columnar(simulated, tmp_path):
    log = simulated("spike", ".asc")
    s = both(log, tmp_path)
    assert s.path == "columnar" and s.logs[0]["reader"] == "python-can"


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


def random_log(path, seed, drop, jitter, bad, seconds):
    """The bench config's sensor frames at 100 Hz with faults of the bus and the file."""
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
    msgs.sort(key=lambda m: m.timestamp)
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
    fmt=st.sampled_from([None, "log", "blf"]),
    seconds=st.sampled_from([2.0, 4.0]),
)
def test_random_logs_replay_the_same_on_both_paths(
    tmp_path_factory, seed, drop, jitter, bad, suffix, fmt, seconds
):
    d = tmp_path_factory.mktemp("rnd")
    log = random_log(d / f"r{suffix}", seed, drop, jitter, bad, seconds)
    s = both(log, d, fmt=fmt)
    assert s.path == "columnar"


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
