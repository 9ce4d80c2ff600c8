"""The shipped DBC files: generated consistently, loadable, realistic."""

from __future__ import annotations

import importlib.util
import sys

import cantools
from kit import BENCH16_DBC, BENCH_DBC, ROOT


def _generator():
    spec = importlib.util.spec_from_file_location("dbc_generate", ROOT / "dbc" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_committed_files_equal_the_generator() -> None:
    for path, text in _generator().outputs().items():
        assert path.read_text() == text, f"{path} is stale: run python dbc/generate.py"
    assert (ROOT / "gateway" / "data" / "quadvote.dbc").read_bytes() == BENCH_DBC.read_bytes()


def test_databases_are_realistic() -> None:
    # the bench's own frames: Reset, status, health and bench-dual.yaml's bus status; the
    # benchmark's: Reset and status
    for path, n, own in ((BENCH_DBC, 3, 4), (BENCH16_DBC, 16, 2)):
        db = cantools.database.load_file(str(path), strict=True)
        ids = [m.frame_id for m in db.messages]
        assert len(ids) == len(set(ids)) and all(i <= 0x7FF for i in ids)
        assert not any(m.is_extended_frame for m in db.messages)
        assert len(db.messages) == 4 * n + n + own
        names = {node.name for node in db.nodes}
        assert {"QUADVOTE", "MAINT", "FCC", "AOA_1", "AOA_4"} <= names
        for m in db.messages:
            assert m.comment and len(m.senders) == 1
            if m.name != "QV_Reset":
                assert m.cycle_time in (10, 100)
        # each sensor lane has its own transmitter
        lanes = [m for m in db.messages if m.name.endswith("_Data")]
        assert len({m.senders[0] for m in lanes}) == len(lanes) == 4 * n
        value = db.get_message_by_name("AOA_2_Data").get_signal_by_name("AOA_2_Value")
        assert value.is_signed and value.unit == "deg" and value.scale == 0.01
        quality = db.get_message_by_name("AOA_Vote").get_signal_by_name("AOA_Quality")
        assert quality.maximum == 4 and quality.choices[4] == "FourSignals"


def test_the_bench_bus_status_frame_has_a_page_per_bus_of_bench_dual() -> None:
    from gateway.canbus.bus_page import BUS_PAGE_FIELDS

    db = cantools.database.load_file(str(BENCH_DBC), strict=True)
    msg = db.get_message_by_name("QV_BusStatus")
    assert msg.frame_id == 0x3F3 and msg.length == 8 and msg.is_multiplexed()
    mux = msg.get_signal_by_name("QV_BusPage")
    assert mux.is_multiplexer and mux.choices == {0: "A", 1: "B"}
    for page, bus in enumerate("AB"):
        for f in BUS_PAGE_FIELDS:
            sig = msg.get_signal_by_name(f"QV_{bus}_{f.suffix}")
            assert (sig.start, sig.length, sig.multiplexer_ids) == (f.start, f.bits, [page])
    page = msg.encode({"QV_BusPage": 1, **{f"QV_B_{f.suffix}": 1 for f in BUS_PAGE_FIELDS}})
    assert msg.decode(page)["QV_B_SilentMs"] == 1


def test_the_bench_health_frame_carries_every_counter_the_heartbeat_has_no_room_for() -> None:
    from gateway.files.config import STATUS_ROLES

    db = cantools.database.load_file(str(BENCH_DBC), strict=True)
    status, health = db.get_message_by_name("QV_Status"), db.get_message_by_name("QV_Health")
    assert (status.frame_id, health.frame_id) == (0x3F0, 0x3F2)
    assert health.length == 8 and health.cycle_time == status.cycle_time
    on = {
        "QV_Status": {s.name for s in status.signals},
        "QV_Health": {s.name for s in health.signals},
    }
    for role in STATUS_ROLES:
        home = "QV_Status" if role.generated else "QV_Health"
        assert f"QV_{role.suffix}" in on[home], role.name  # each role on one signal
        assert all(f"QV_{role.suffix}" not in names for m, names in on.items() if m != home)
        sig = db.get_message_by_name(home).get_signal_by_name(f"QV_{role.suffix}")
        assert sig.comment == role.text  # what it counts, in the DBC
