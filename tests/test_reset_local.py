"""The local Reset source: ``quadvote reset`` through the daemon's Unix socket.

The decisions are tested on the stepping core with virtual time (the requests
put in the inbox the socket's thread fills, stepped by the kit's
VirtualGateway); the socket on a real Unix socket in this process, with the
test stepping the gateway; the command once against a real ``quadvote run``.
"""

from __future__ import annotations

import json
import os
import socket
import stat
import threading
from pathlib import Path
from typing import Any

import can
import pytest
from kit import VirtualGateway, bench_dict, wait_for, write_config

from gateway.cli import main
from gateway.core.reset import LocalAnswer, LocalRequest, Peer, ResetInbox
from gateway.daemon.reset_socket import ResetServer, ask, socket_path
from gateway.errors import ConfigError, LocalResetError
from gateway.files.config import load_config

ALICE = Peer(pid=4242, uid=1000, gid=1000, user="alice")
GOOD = [[3.0, 3.1, 3.05, 2.95], [1.0, 1.1, 1.2, 1.3], [150.0, 151.0, 150.5, 150.2]]


class Bench(VirtualGateway):
    """The bench config on virtual time, with the local source's inbox."""

    def __init__(self, tmp_path: Path, mode: str | None = None, **top: Any) -> None:
        data = bench_dict()
        data.update(top)
        super().__init__(load_config(write_config(tmp_path, data)), mode=mode)
        self.inbox = ResetInbox()
        self.stepper.resets = self.inbox

    def cycles(self, n: int, extra: dict[int, list[can.Message]] | None = None) -> list[Any]:
        """``n`` cycles of every sensor sending; the steps' events."""
        steps = []
        for i in range(n):
            t = self.t_of(self.cycle + 0.3)
            frames = [
                (f, t + j * 1e-5)
                for v, values in enumerate(GOOD)
                for j, f in enumerate(self.encoder.encode(v, values, [True] * 4))
            ]
            frames += [(m, t + 1e-3 + j * 1e-5) for j, m in enumerate((extra or {}).get(i, []))]
            self.cycle += 1
            steps += self.feed(frames, until=self.t_of(self.cycle))
        return steps

    def ask(self, variables: tuple[str, ...] | None = None, peer: Peer = ALICE) -> LocalRequest:
        request = LocalRequest(variables, peer)
        self.inbox.put(request)
        return request

    def bus_reset(self, **bits: int) -> can.Message:
        msg = self.db.get_message_by_name("QV_Reset")
        data = {s.name: 0 for s in msg.signals}
        data.update(bits)
        return can.Message(arbitration_id=msg.frame_id, data=msg.encode(data), is_extended_id=False)


def resets(steps: list[Any]) -> list[tuple[str, str, str]]:
    return [
        (e.variable, e.state, e.detail) for s in steps for e in s.result.events if e.kind == "reset"
    ]


# ---------------------------------------------------------------------- the stepping core


def test_a_local_request_is_decided_and_applied_at_the_next_step(tmp_path: Path) -> None:
    gw = Bench(tmp_path)
    gw.cycles(5)
    request = gw.ask()
    assert not request.answered.is_set()  # nothing happens between steps
    (step,) = gw.cycles(1)
    assert request.answered.is_set()
    answer = request.answer
    assert answer == LocalAnswer(
        step.t, (("AOA", True, ""), ("PITCH_RATE", True, ""), ("AIRSPEED", True, ""))
    )
    assert step.result.reset.tolist() == [True, True, True]  # applied in that very step
    source = "local:uid=1000(alice),pid=4242"
    assert resets([step]) == [(v, "applied", source) for v in ("AOA", "PITCH_RATE", "AIRSPEED")]
    assert gw.pipeline.stats.resets == 1
    (after,) = gw.cycles(1)
    assert after.result.reset.tolist() == [False, False, False]  # once


def test_one_variable_and_an_unknown_one(tmp_path: Path) -> None:
    gw = Bench(tmp_path)
    gw.cycles(2)
    ok, bad = gw.ask(("PITCH_RATE",)), gw.ask(("PITCH_RATE", "AOS"))
    (step,) = gw.cycles(1)
    assert ok.answer is not None and ok.answer.decisions == (("PITCH_RATE", True, ""),)
    assert bad.answer is not None and bad.answer.decisions == ()
    assert bad.answer.error == "no variable 'AOS' (variables: AOA, PITCH_RATE, AIRSPEED)"
    assert step.result.reset.tolist() == [False, True, False]
    assert [r[:2] for r in resets([step])] == [("PITCH_RATE", "applied")]  # one row: the good one


def test_the_rate_limit_is_shared_with_the_bus_reset(tmp_path: Path) -> None:
    gw = Bench(tmp_path, reset_policy={"min_interval_s": 1.0})
    gw.cycles(3, extra={0: [gw.bus_reset()]})  # the source seen at 0
    steps = gw.cycles(1, extra={0: [gw.bus_reset(QV_Reset_AOA=1)]})  # a rising edge at 0.03 s
    assert resets(steps) == [("AOA", "applied", "QV_Reset.QV_Reset_AOA")]
    gw.cycles(39)
    request = gw.ask(("AOA", "AIRSPEED"))
    (step,) = gw.cycles(1)  # at 0.44 s, 0.406 s after the bus Reset's frame at 0.034 s
    reason = "rate limit: the previous Reset was 0.406 s ago (min_interval_s 1)"
    assert request.answer is not None
    assert request.answer.decisions == (("AOA", False, reason), ("AIRSPEED", True, ""))
    source = "local:uid=1000(alice),pid=4242"
    assert resets([step]) == [
        ("AOA", "refused", f"{source}: {reason}"),
        ("AIRSPEED", "applied", source),
    ]
    assert step.result.reset.tolist() == [False, False, True]


def test_inhibit_conditions_apply_to_the_local_source(tmp_path: Path) -> None:
    gw = Bench(
        tmp_path,
        reset_policy={
            "min_interval_s": 0,
            "allow_when": [{"message": "QV_Reset", "signal": "QV_Reset_AIRSPEED", "values": [1]}],
        },
    )
    gw.cycles(2, extra={1: [gw.bus_reset()]})
    refused = gw.ask(("AOA",))
    gw.cycles(1)
    assert refused.answer is not None
    assert refused.answer.decisions == (
        ("AOA", False, "inhibited: QV_Reset.QV_Reset_AIRSPEED is 0 (allowed: 1)"),
    )
    gw.cycles(1, extra={0: [gw.bus_reset(QV_Reset_AIRSPEED=1)]})  # the discrete allows it now
    accepted = gw.ask(("AOA",))
    (step,) = gw.cycles(1, extra={0: [gw.bus_reset(QV_Reset_AIRSPEED=1)]})
    assert accepted.answer is not None and accepted.answer.decisions == (("AOA", True, ""),)
    assert step.result.reset[0]


def test_the_local_variables_limit_what_it_may_reset(tmp_path: Path) -> None:
    gw = Bench(tmp_path, reset_policy={"local": {"variables": ["AIRSPEED"]}})
    gw.cycles(1)
    every, aoa = gw.ask(), gw.ask(("AOA",), Peer(77, 0, 0, "root"))
    (step,) = gw.cycles(1)
    assert every.answer is not None and every.answer.decisions == (("AIRSPEED", True, ""),)
    reason = "not from the local source (reset_policy.local.variables: AIRSPEED)"
    assert aoa.answer is not None and aoa.answer.decisions == (("AOA", False, reason),)
    assert ("AOA", "refused", f"local:uid=0(root),pid=77: {reason}") in resets([step])
    assert step.result.reset.tolist() == [False, False, True]


def test_refusals_are_all_answered_and_coalesced_in_the_record(tmp_path: Path) -> None:
    gw = Bench(tmp_path, reset_policy={"min_interval_s": 1.0})
    gw.cycles(1)
    first = gw.ask(("AOA",))
    steps = gw.cycles(1)
    answers = [first]
    for k in range(5):  # a script asking every 10 cycles, from new processes
        answers.append(gw.ask(("AOA",), Peer(5000 + k, 1000, 1000, "alice")))
        steps += gw.cycles(10)
    decided = [a.answer.decisions[0][1] for a in answers if a.answer is not None]
    assert decided == [True, False, False, False, False, False]
    rows = resets(steps)
    assert [r[1] for r in rows] == ["applied", "refused"]  # one refusal written per interval
    assert gw.pipeline.stats.resets_refused == 5
    # the next refusal written, after an interval, says how many were counted meanwhile
    gw.cycles(50)
    again = gw.ask(("AOA",))
    gw.cycles(9)  # accepted at 1.03 s, 1.01 s after the first
    refused = gw.ask(("AOA",))
    steps = gw.cycles(1)
    assert again.answer is not None and again.answer.decisions[0][1]
    assert refused.answer is not None and not refused.answer.decisions[0][1]
    (refusal,) = [r for r in resets(steps) if r[1] == "refused"]
    assert refusal[2].endswith("(4 more refused for this reason since the last one recorded)")


def test_e2e_does_not_refuse_the_local_source(tmp_path: Path) -> None:
    """With E2E on the inputs a Reset from an unprotected frame is refused; the local
    source never crossed the bus, and its socket says who sent it (docs/config.md)."""
    from test_e2e_pipeline import e2e_config

    from gateway.daemon.builder import build

    cfg = e2e_config(tmp_path)
    gw = VirtualGateway(cfg)
    inbox = ResetInbox()
    gw.stepper.resets = inbox
    assert build(cfg).pipeline.reset_gate.require_e2e
    request = LocalRequest(None, ALICE)
    inbox.put(request)
    gw.wait(1)
    assert request.answer is not None and request.answer.decisions == (("AOA", True, ""),)


def test_frame_mode_decides_at_the_step_the_frames_complete(tmp_path: Path) -> None:
    gw = Bench(tmp_path, mode="frame")
    gw.cycles(3)
    request = gw.ask(("AOA",))
    (step,) = gw.cycles(1)
    assert step.on_frames and request.answer is not None and request.answer.t == step.t
    assert step.result.reset[0]


def test_a_withdrawn_request_is_never_decided(tmp_path: Path) -> None:
    gw = Bench(tmp_path)
    request = gw.ask()
    assert request.withdraw()  # the asker gave up before the step
    (step,) = gw.cycles(1)
    assert request.answer is None and not step.result.reset.any() and resets([step]) == []
    claimed = gw.ask()
    gw.cycles(1)
    assert not claimed.withdraw()  # too late: decided (and answered)
    assert claimed.answer is not None and claimed.answer.decisions[0][1]


def test_the_inbox_goes_on_across_a_reload(tmp_path: Path) -> None:
    from gateway.daemon.builder import build

    gw = Bench(tmp_path)
    gw.cycles(2)
    new = build(load_config(write_config(tmp_path, bench_dict(), name="new.yaml")))
    gw.stepper.swap(new.pipeline, new.settings)
    request = gw.ask(("AOA",))
    (step,) = gw.cycles(1)
    assert request.answer is not None and request.answer.decisions == (("AOA", True, ""),)
    assert step.result.reset[0]


def test_a_closed_inbox_answers_what_waits_and_what_comes() -> None:
    inbox = ResetInbox()
    waiting = LocalRequest(None, ALICE)
    inbox.put(waiting)
    inbox.close("the gateway is stopping: nothing was reset")
    late = LocalRequest(None, ALICE)
    inbox.put(late)
    for r in (waiting, late):
        assert r.answer == LocalAnswer(None, error="the gateway is stopping: nothing was reset")
    assert not inbox.pending


# ---------------------------------------------------------------------- the config


def test_local_keys(tmp_path: Path) -> None:
    def policy(local: Any) -> Any:
        data = bench_dict()
        data["reset_policy"] = {"local": local}
        return load_config(write_config(tmp_path, data)).reset_policy.local

    assert policy(False).enabled is False
    assert policy(True).enabled and policy(True).socket is None
    got = policy({"socket": "run/gw.sock", "variables": ["AOA"]})
    assert got.socket == tmp_path / "run" / "gw.sock" and got.variables == ("AOA",)
    assert load_config(write_config(tmp_path, bench_dict())).reset_policy.local.enabled


@pytest.mark.parametrize(
    ("local", "error"),
    [
        ("yes", "reset_policy.local: must be true, false or {enabled, socket, variables}"),
        ({"sock": "x"}, "reset_policy.local.sock: unknown key"),
        ({"enabled": "on"}, "reset_policy.local.enabled: must be true or false"),
        ({"variables": ["AOS"]}, "reset_policy.local.variables: no variable 'AOS' (variables: AOA"),
        ({"variables": ["AOA", "AOA"]}, "reset_policy.local.variables: lists a variable twice"),
        ({"variables": []}, "reset_policy.local.variables: must list variable names"),
    ],
)
def test_local_key_errors_name_the_key(tmp_path: Path, local: Any, error: str) -> None:
    data = bench_dict()
    data["reset_policy"] = {"local": local}
    with pytest.raises(ConfigError) as info:
        load_config(write_config(tmp_path, data))
    assert error in str(info.value) and "\n" not in str(info.value), info.value


def test_socket_path_is_one_answer_for_daemon_and_command(tmp_path: Path) -> None:
    def config(name: str = "bench.yaml", **top: Any) -> Any:
        data = bench_dict()
        data.update(top)
        return load_config(write_config(tmp_path, data, name=name))

    none: dict[str, str] = {}
    assert socket_path(config(record="bench.db"), none) == tmp_path / "bench.reset.sock"
    assert socket_path(config(), none) is None  # no record, no runtime directory: no socket
    runtime = {"RUNTIME_DIRECTORY": "/run/quadvote/bench"}
    assert socket_path(config(), runtime) == Path("/run/quadvote/bench/reset.sock")
    mine = config(reset_policy={"local": {"socket": "/tmp/qv.sock"}})
    assert socket_path(mine, runtime) == Path("/tmp/qv.sock")
    assert socket_path(config(reset_policy={"local": False}), runtime) is None

    class Unit:  # a config in the unit's /etc/quadvote, read from a shell
        source = "/etc/quadvote/bench.yaml"
        record = None
        reset_policy = config().reset_policy

    assert socket_path(Unit(), none) == Path("/run/quadvote/bench/reset.sock")


# ---------------------------------------------------------------------- the socket


def _served(tmp_path: Path, gw: Bench) -> ResetServer:
    return ResetServer(tmp_path / "gw.sock", gw.inbox, instance="bench").start()


def _ask_in_thread(path: Path, variables: Any) -> tuple[threading.Thread, dict[str, Any]]:
    out: dict[str, Any] = {}

    def work() -> None:
        try:
            out["answer"] = ask(path, variables, timeout=30.0)
        except LocalResetError as exc:
            out["error"] = str(exc)

    thread = threading.Thread(target=work)
    thread.start()
    return thread, out


def _step_when_asked(gw: Bench) -> None:
    """Step the gateway once a request has arrived (bounded: readiness, not timing)."""
    assert gw.inbox.arrived.wait(30.0), "no request arrived"
    gw.cycles(1)


def test_the_socket_answers_with_the_decision_and_the_kernels_word_on_who(
    tmp_path: Path,
) -> None:
    gw = Bench(tmp_path)
    gw.cycles(1)
    with _served(tmp_path, gw) as server:
        st = os.stat(server.path)
        assert stat.S_ISSOCK(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o660
        thread, out = _ask_in_thread(server.path, ["AOA", "AIRSPEED"])
        _step_when_asked(gw)
        thread.join(30.0)
    assert not server.path.exists()  # removed at close
    who = f"local:uid={os.getuid()}"
    answer = out["answer"]
    assert answer["instance"] == "bench" and answer["source"].startswith(who)
    assert answer["source"].endswith(f",pid={os.getpid()}")  # this process connected
    assert answer["decisions"] == [
        {"variable": "AOA", "applied": True, "reason": ""},
        {"variable": "AIRSPEED", "applied": True, "reason": ""},
    ]
    assert answer["t"] == gw.steps[-1].t
    assert [r[2] for r in resets(gw.steps)] == [answer["source"]] * 2


def test_bad_requests_get_an_answer_not_a_reset(tmp_path: Path) -> None:
    gw = Bench(tmp_path)
    with _served(tmp_path, gw) as server:
        for line, error in [
            (b"reset AOA\n", "the request is not a JSON object on one line"),
            (b'{"reset": "AOA"}\n', '"reset" must be a list of variable names, or null for all'),
            (b'{"reset": null, "force": true}\n', 'the request must be {"reset"'),
        ]:
            with socket.socket(socket.AF_UNIX) as s:
                s.settimeout(30.0)
                s.connect(str(server.path))
                s.sendall(line)
                doc = json.loads(s.makefile().readline())
            assert doc["error"].startswith(error), doc
    assert not gw.inbox.pending


def test_no_step_in_time_is_answered_and_never_applied(tmp_path: Path) -> None:
    gw = Bench(tmp_path)
    server = ResetServer(tmp_path / "gw.sock", gw.inbox, instance="bench", answer_within=lambda: 0)
    with server.start():
        answer = ask(server.path, None, timeout=30.0)
    assert answer["error"] == "the gateway did not step within 0 s: nothing was reset"
    (step,) = gw.cycles(1)  # the loop comes round: the withdrawn request is not decided
    assert not step.result.reset.any() and resets([step]) == []


def test_a_live_socket_is_kept_a_dead_one_replaced(tmp_path: Path) -> None:
    gw = Bench(tmp_path)
    live = "another running quadvote takes local Resets"
    with _served(tmp_path, gw) as first, pytest.raises(LocalResetError, match=live):
        ResetServer(first.path, ResetInbox(), instance="b").start()
    dead = socket.socket(socket.AF_UNIX)
    dead.bind(str(tmp_path / "gw.sock"))  # bound, never listening: what a crash leaves
    dead.close()
    with pytest.raises(LocalResetError, match="no gateway is listening"):
        ask(tmp_path / "gw.sock", None)
    with _served(tmp_path, gw) as second:
        assert stat.S_IMODE(os.stat(second.path).st_mode) == 0o660
    (tmp_path / "gw.sock").write_text("not a socket")
    with pytest.raises(LocalResetError, match="exists and is not a socket"):
        _served(tmp_path, gw)


def test_the_command_says_why_it_cannot_ask(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = bench_dict()
    data["reset_policy"] = {"local": False}
    off = write_config(tmp_path, data)
    assert main(["reset", "-c", str(off)]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {off}: this gateway takes no local Reset: reset_policy.local is off\n"
    assert main(["reset", "--socket", str(tmp_path / "none.sock")]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"error: {tmp_path / 'none.sock'}: no such socket: is the gateway running, "
        "with reset_policy.local on?\n"
    )
    assert main(["reset", "--socket", "x" * 200]) == 2
    assert "a Unix socket path may have at most 107 bytes" in capsys.readouterr().err


def test_silent_clients_delay_no_answer_and_one_too_many_is_refused(tmp_path: Path) -> None:
    """Found by the probes: with 12 silent clients holding the socket, quadvote reset said
    "no answer within 10 s" (exit 2) and its Reset was applied afterwards. Now a silent
    client holds only its own connection, and one past MAX_CLIENTS is refused at once."""
    from gateway.daemon import reset_socket

    gw = Bench(tmp_path)
    gw.cycles(1)
    silent: list[socket.socket] = []
    with _served(tmp_path, gw) as server:
        try:
            for _ in range(7):  # connected, sending nothing
                s = socket.socket(socket.AF_UNIX)
                s.connect(str(server.path))
                silent.append(s)
            thread, out = _ask_in_thread(server.path, ["AOA"])
            # past the silent ones at once: served one at a time, it waited 7 x 2 s
            assert gw.inbox.arrived.wait(reset_socket.READ_TIMEOUT_S)
            gw.cycles(1)
            thread.join(30.0)
            applied = {"variable": "AOA", "applied": True, "reason": ""}
            assert out["answer"]["decisions"] == [applied]
            # silent ones up to MAX_CLIENTS fill the server: the next is refused, in one line
            for _ in range(reset_socket.MAX_CLIENTS - 7):
                s = socket.socket(socket.AF_UNIX)
                s.connect(str(server.path))
                silent.append(s)
            assert wait_for(lambda: len(server._clients) == reset_socket.MAX_CLIENTS)
            refused = ask(server.path, ["AOA"], timeout=30.0)
        finally:
            for s in silent:
                s.close()
    assert refused["error"] == (
        "the gateway is serving 8 other local Reset connections: nothing was reset; try again"
    )
    assert server.refused == 1 and not gw.inbox.pending
    assert len(resets(gw.steps)) == 1  # the one answered "applied", and no other


def test_a_client_that_hangs_up_before_the_step_has_nothing_applied(tmp_path: Path) -> None:
    """Applied and answered, or neither: a request whose client went away before the loop
    took it is withdrawn, and the step after that applies nothing."""
    gw = Bench(tmp_path)
    gw.cycles(1)
    with _served(tmp_path, gw) as server:
        with socket.socket(socket.AF_UNIX) as s:
            s.connect(str(server.path))
            s.sendall(b'{"reset": ["AOA"]}\n')
            assert gw.inbox.arrived.wait(30.0)
        (request,) = list(gw.inbox._queue)
        assert request.answered.wait(30.0)  # the client's thread saw it hang up
        assert request.answer is not None
        assert request.answer.error == (
            "the client hung up before the gateway stepped: nothing was reset"
        )
        (step,) = gw.cycles(1)
    assert not step.result.reset.any() and resets([step]) == []
