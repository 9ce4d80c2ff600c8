"""The systemd units: `systemd-analyze verify` on the service, a key check of the .netdev pair."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNITS = Path(__file__).resolve().parent.parent / "systemd"
INSTALLED_PATH = "/usr/local/bin/quadvote"


def quadvote_binary() -> Path:
    path = Path(sys.executable).parent / "quadvote"
    if not path.exists():
        pytest.skip(f"the quadvote entry point is not installed beside {sys.executable}")
    return path


def read_unit(path: Path) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    cp.read_string(path.read_text())
    return cp


def test_service_essentials() -> None:
    unit = read_unit(UNITS / "quadvote@.service")
    svc = unit["Service"]
    assert svc["Type"] == "notify" and svc["NotifyAccess"] == "main"
    assert svc["ExecStart"] == f"{INSTALLED_PATH} run -c /etc/quadvote/%i.yaml"
    assert svc["Restart"] == "on-failure" and "WatchdogSec" in svc and "RestartSec" in svc
    families = svc["RestrictAddressFamilies"].split()
    assert {"AF_CAN", "AF_UNIX", "AF_NETLINK"} <= set(families)
    assert "RestrictRealtime" not in svc
    assert set(svc["AmbientCapabilities"].split()) == {"CAP_SYS_NICE", "CAP_IPC_LOCK"}
    assert svc["ProtectSystem"] == "strict" and svc["StateDirectory"] == "quadvote"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_systemd_analyze_verify(tmp_path: Path) -> None:
    text = (UNITS / "quadvote@.service").read_text()
    assert INSTALLED_PATH in text
    unit = tmp_path / "quadvote@bench.service"
    unit.write_text(text.replace(INSTALLED_PATH, str(quadvote_binary())))
    out = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    ours = [line for line in (out.stdout + out.stderr).splitlines() if unit.name in line]
    assert out.returncode == 0, out.stdout + out.stderr
    assert ours == [], "\n".join(ours)  # unknown keys are only warnings: refuse them too


NETDEV_KEYS = {"NetDev": {"Name", "Kind", "Description", "MTUBytes"}}
NETWORK_KEYS = {
    "Match": {"Name"},
    "Link": {"RequiredForOnline", "ActivationPolicy"},
    "Network": {"LinkLocalAddressing", "IPv6AcceptRA", "ConfigureWithoutCarrier"},
}


@pytest.mark.parametrize(
    ("name", "known"), [("vcan0.netdev", NETDEV_KEYS), ("vcan0.network", NETWORK_KEYS)]
)
def test_networkd_files(name: str, known: dict[str, set[str]]) -> None:
    """systemd-analyze cannot verify networkd files: check sections and keys by hand."""
    cp = read_unit(UNITS / name)
    for section in cp.sections():
        assert section in known, f"{name}: unknown section [{section}]"
        unknown = set(cp[section]) - known[section]
        assert not unknown, f"{name}: unknown keys {unknown} in [{section}]"
    if name.endswith(".netdev"):
        assert cp["NetDev"]["Kind"] == "vcan" and cp["NetDev"]["Name"] == "vcan0"
    else:
        assert cp["Match"]["Name"] == "vcan0"
