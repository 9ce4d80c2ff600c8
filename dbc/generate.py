"""Generate quadvote's bench DBC files, so the layouts never drift apart.

    .venv/bin/python dbc/generate.py    # rewrites dbc/quadvote.dbc, gateway/data/quadvote.dbc,
                                        # tests/fixtures/bench16.dbc and bench16.yaml

The DBC files are the product (users read them, tests load them as fixtures);
this script only keeps them consistent. ``tests/test_dbc_files.py`` checks that
the committed files equal this script's output.

The bus status frame of config/bench-dual.yaml (the bench on two buses) is in
dbc/quadvote.dbc too, made from that config the same way.

The sensor frames are this script's own (the bench's simulated sensors). The
gateway's own frames, the Reset command, the voted outputs and the status frame,
are made by :mod:`gateway.canbus.dbcgen` from the gateway config, exactly as
``quadvote dbc`` makes them for a user's config: config/bench.yaml for the bench
database, the generated bench16.yaml for the benchmark's.

Sensor lane ``<VAR>_<n>_Data``, id ``0x100 + 0x10*v + n`` (n = 1..4), 4 bytes,
sent by node ``<VAR>_<n>``: an AUTOSAR E2E header (CRC-8 in byte 0, the 4-bit alive
counter in the low nibble of byte 1), the validity bit 12, the value (16-bit signed,
scaled) in bytes 2..3; all Intel byte order, standard 11-bit ids. The header serves
E2E profiles 1 and 2 alike (CRC byte 0, counter byte 1 is profile 2's fixed layout
and profile 1's offset 0), and the alive counter alone (``profile: alive``).

``config/bench-e2e.yaml`` runs the bench with E2E profile 1 on every sensor; the
frames it adds, a protected Reset command and the E2E status frame, are made by
:mod:`gateway.canbus.dbcgen` from it into ``dbc/quadvote_e2e.dbc``, exactly as
``quadvote dbc -c config/bench-e2e.yaml -o dbc/quadvote_e2e.dbc`` writes them.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import cantools

from gateway.canbus import dbcgen, dbctext
from gateway.canbus.dbcgen import Nodes
from gateway.canbus.dbctext import MessageDef, SignalDef
from gateway.files.config import load_config, parse_config
from gateway.files.yamlfile import parse_yaml

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Var:
    name: str
    title: str
    unit: str
    scale: float
    minimum: float
    maximum: float
    source: str  # what kind of equipment the four lanes are


#: the three variables of the bench database, then the 13 more of the benchmark's
VARS: tuple[Var, ...] = (
    Var("AOA", "angle of attack", "deg", 0.01, -90, 90, "angle-of-attack vane"),
    Var("PITCH_RATE", "pitch rate", "deg/s", 0.01, -300, 300, "inertial reference unit"),
    Var("AIRSPEED", "calibrated airspeed", "kt", 0.1, 0, 600, "air data computer"),
    Var("ROLL_RATE", "roll rate", "deg/s", 0.01, -300, 300, "inertial reference unit"),
    Var("YAW_RATE", "yaw rate", "deg/s", 0.01, -300, 300, "inertial reference unit"),
    Var("NZ", "normal load factor", "g", 0.001, -10, 10, "accelerometer"),
    Var("NY", "lateral load factor", "g", 0.001, -10, 10, "accelerometer"),
    Var("NX", "longitudinal load factor", "g", 0.001, -10, 10, "accelerometer"),
    Var("PITCH_ATT", "pitch attitude", "deg", 0.01, -90, 90, "inertial reference unit"),
    Var("ROLL_ATT", "roll attitude", "deg", 0.01, -180, 180, "inertial reference unit"),
    Var("AOS", "angle of sideslip", "deg", 0.01, -90, 90, "sideslip vane"),
    Var("MACH", "Mach number", "", 0.0001, 0, 3, "air data computer"),
    Var("ALT_BARO", "barometric altitude", "ft", 1, -2000, 32000, "air data computer"),
    Var("PS", "static pressure", "hPa", 0.1, 0, 1200, "air data computer"),
    Var("TAT", "total air temperature", "degC", 0.01, -80, 80, "temperature probe"),
    Var("ELEV_POS", "elevator position", "deg", 0.01, -30, 30, "surface position sensor"),
)

RESET_ID = 0x0A0
STATUS_ID = 0x3F0
CYCLE_MS = 10
NODES = Nodes(gateway="QUADVOTE", consumers=("FCC",), reset_sender="MAINT")


def sensor_id(v: int, n: int) -> int:
    return 0x100 + 0x10 * v + n


def output_id(v: int) -> int:
    return 0x300 + v


def _bit(name: str, start: int, length: int, top: int, comment: str, choices=()) -> SignalDef:
    return SignalDef(
        name, start, length, False, 1.0, 0.0, 0, top, "", ("QUADVOTE",), comment, choices
    )


def sensor_messages(variables: tuple[Var, ...]) -> list[MessageDef]:
    out = []
    for v, var in enumerate(variables):
        for n in (1, 2, 3, 4):
            node = f"{var.name}_{n}"
            title = var.title[0].upper() + var.title[1:]
            crc = _bit(
                f"{node}_CRC", 0, 8, 255,
                "AUTOSAR E2E CRC-8 over the Data ID (the frame id) and the frame: profile 1 "
                "(SAE J1850) or 2 (8H2F), as the gateway's e2e: says (docs/e2e.md).",
            )  # fmt: skip
            counter = _bit(
                f"{node}_Counter", 8, 4, 15,
                "AUTOSAR E2E alive counter, +1 per frame (0..14 in profile 1).",
            )  # fmt: skip
            valid = _bit(
                f"{node}_Valid", 12, 1, 1, f"Input validity of lane {n} (sensor self-monitoring).",
                ((0, "Invalid"), (1, "Valid")),
            )  # fmt: skip
            value = SignalDef(
                f"{node}_Value", 16, 16, True, var.scale, 0.0, var.minimum, var.maximum,
                var.unit, ("QUADVOTE",), f"{title} measured by lane {n}.",
            )  # fmt: skip
            msg = MessageDef(
                f"{node}_Data", sensor_id(v, n), 4, node, (crc, counter, valid, value),
                f"{title}, sensor lane {n}.", CYCLE_MS,
            )  # fmt: skip
            out.append(msg)
    return out


def node_list(variables: tuple[Var, ...]) -> list[tuple[str, str]]:
    nodes = [
        ("QUADVOTE", "The quadvote gateway: votes the four lanes of each variable."),
        ("MAINT", "Maintenance panel: sends the Reset command."),
        ("FCC", "Flight control computer: consumer of the voted values."),
    ]
    for var in variables:
        for n in (1, 2, 3, 4):
            text = f"{var.source[0].upper() + var.source[1:]} {n} ({var.title}, lane {n})."
            nodes.append((f"{var.name}_{n}", text))
    return nodes


def database(config, variables: tuple[Var, ...], db_name: str, title: str, also=()) -> str:
    """The bench DBC: the sensor frames, and the gateway's frames as ``quadvote dbc`` makes them
    (for ``config``, then the frames only the configs ``also`` add: the bus status frame of
    config/bench-dual.yaml)."""
    sensors = sensor_messages(variables)
    comment = (
        f"{title} Generated by dbc/generate.py; all frames standard 11-bit ids, Intel byte order."
    )
    inputs = cantools.database.load_string(
        dbctext.render(sensors, db_name=db_name, comment=comment), database_format="dbc"
    )
    titles = {var.name: var.title for var in variables}
    own = dbcgen.plan(config, inputs, nodes=NODES, titles=titles)
    for other in also:
        names = {m.name for m in own}
        own += [m for m in dbcgen.plan(other, inputs, nodes=NODES, titles=titles)
                if m.name not in names]  # fmt: skip
    resets = [m for m in own if m.sender == NODES.reset_sender]
    rest = [m for m in own if m.sender != NODES.reset_sender]
    return dbctext.render(
        resets + sensors + rest, db_name=db_name, comment=comment, nodes=node_list(variables)
    )


def _params_yaml(var: Var, rate_hz: int) -> list[str]:
    """Inline voter parameters scaled to the variable's span."""
    span = var.maximum - var.minimum

    def g(x: float) -> str:
        return f"{x:.6g}"

    return [
        f"      rate_hz: {rate_hz}",
        "      flagged: {window_cycles: 10, min_valid_cycles: 8}",
        f"      range: {{lower: {g(var.minimum + 0.1 * span)},"
        f" upper: {g(var.maximum - 0.1 * span)}, persistence_s: 0.2}}",
        f"      miscompare: {{instant_threshold: {g(0.02 * span)},"
        f" persistent_on: {g(0.015 * span)}, persistent_off: {g(0.01 * span)}, filter_tau_s: 2.0}}",
        "      oscillation: {band_low_rad_s: 4.0, band_high_rad_s: 49.0,"
        f" amplitude_threshold: {g(0.01 * span)}, window_s: 2.0, confirm_s: 1.0}}",
        f"      split: {{small_threshold: {g(0.002 * span)}, large_threshold: {g(0.02 * span)},"
        " persistence_s: 0.5}",
        "      consolidation: {healing_s: 10.0, persistence_s: 0.0}",
        "      fading: {transition_s: 0.5}",
    ]


def render_config(variables: tuple[Var, ...], dbc: str, title: str) -> str:
    """A gateway config for ``variables`` (the benchmark's 16-variable config)."""
    lines = [
        f"# {title}",
        "# Generated by dbc/generate.py (inline voter parameters scaled to each signal's span).",
        f"dbc: {dbc}",
        "bus: {interface: virtual, channel: quadvote-bench16}",
        "rate_hz: 100",
        "mode: timer",
        f"status: {{message: QV_Status, frame_id: 0x{STATUS_ID:03X}}}",
        f"reset: {{message: QV_Reset, signal: QV_ResetAll, frame_id: 0x{RESET_ID:03X}}}",
        "variables:",
    ]
    for v, var in enumerate(variables):
        lines += [f"  - name: {var.name}", "    timeout_s: 0.03", "    sensors:"]
        for n in (1, 2, 3, 4):
            node = f"{var.name}_{n}"
            lines.append(
                f"      - {{message: {node}_Data, value: {node}_Value, validity: {node}_Valid}}"
            )
        lines += [
            f"    output: {{message: {var.name}_Vote, frame_id: 0x{output_id(v):03X}}}",
            "    reset:",
        ]
        lines += [
            "      - {message: QV_Reset, signal: QV_ResetAll}",
            f"      - {{message: QV_Reset, signal: QV_Reset_{var.name}}}",
            "    params:",
            *_params_yaml(var, 100),
        ]
    return "\n".join(lines) + "\n"


def e2e_database(config_path: Path, inputs_text: str) -> str:
    """The frames config/bench-e2e.yaml adds to the bench DBC (its protected Reset and the
    E2E status frame): ``quadvote dbc -c config/bench-e2e.yaml -o dbc/quadvote_e2e.dbc``."""
    config = load_config(config_path)
    inputs = cantools.database.load_string(inputs_text, database_format="dbc")
    return dbctext.render_own(config, dbcgen.plan(config, inputs), "quadvote_e2e")


def outputs() -> dict[Path, str]:
    """Each generated file and its text."""
    bench = database(
        load_config(ROOT / "config" / "bench.yaml"),
        VARS[:3],
        "quadvote",
        "quadvote bench database: three quadruplex variables.",
        also=[load_config(ROOT / "config" / "bench-dual.yaml")],
    )
    config16 = render_config(
        VARS, "bench16.dbc", "quadvote benchmark: 16 voted variables at 100 Hz."
    )
    fixtures = ROOT / "tests" / "fixtures"
    parsed16 = parse_config(parse_yaml(config16, "bench16.yaml"), "bench16.yaml", fixtures)
    bench16 = database(
        parsed16, VARS, "bench16", "quadvote benchmark database: sixteen quadruplex variables."
    )
    return {
        ROOT / "dbc" / "quadvote.dbc": bench,
        ROOT / "dbc" / "quadvote_e2e.dbc": e2e_database(ROOT / "config" / "bench-e2e.yaml", bench),
        ROOT / "gateway" / "data" / "quadvote.dbc": bench,
        fixtures / "bench16.dbc": bench16,
        fixtures / "bench16.yaml": config16,
    }


def main() -> int:
    for path, text in outputs().items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="ascii")
        print(f"wrote {path.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
