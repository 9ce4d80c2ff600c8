"""The systemd units: `systemd-analyze verify` and `security` on the service, the
sysusers file, a key check of the .netdev pair."""

from __future__ import annotations

import configparser
import re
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
    # real-time scheduling and mlockall come from the resource limits, not capabilities
    assert "RestrictRealtime" not in svc
    assert svc["LimitRTPRIO"] == "90" and svc["LimitMEMLOCK"] == "infinity"
    assert svc["CapabilityBoundingSet"] == "" and "AmbientCapabilities" not in svc
    assert svc["ProtectSystem"] == "strict" and svc["StateDirectory"] == "quadvote"
    # a static user, so that the unit's group can read the record (docs/daemon.md)
    assert "DynamicUser" not in svc
    assert svc["User"] == svc["Group"] == "quadvote"
    assert svc["StateDirectoryMode"] == "0750" and svc["UMask"] == "0027"
    # the local Reset socket: one runtime directory per instance, the group may enter;
    # no user namespace of its own, in which SO_PEERCRED would name every asker nobody
    assert svc["RuntimeDirectory"] == "quadvote/%i" and svc["RuntimeDirectoryMode"] == "0750"
    assert "PrivateUsers" not in svc


def test_sysusers_creates_the_units_user() -> None:
    lines = [
        line.split()
        for line in (UNITS / "quadvote.sysusers").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert [(f[0], f[1]) for f in lines] == [("u", "quadvote")]
    unit = read_unit(UNITS / "quadvote@.service")
    assert unit["Service"]["User"] == "quadvote"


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


#: the exposure level `systemd-analyze security` may give the shipped unit (docs/daemon.md)
MAX_EXPOSURE = 2.0


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_systemd_analyze_security_exposure(tmp_path: Path) -> None:
    unit = tmp_path / "quadvote@bench.service"
    unit.write_text((UNITS / "quadvote@.service").read_text())
    out = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", "--no-pager", str(unit)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    text = out.stdout + out.stderr
    if "--offline" in text and "unrecognized" in text:
        pytest.skip("this systemd-analyze has no --offline (systemd < 250)")
    found = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", text)
    assert found, text
    assert float(found.group(1)) <= MAX_EXPOSURE, text


NETDEV_KEYS = {"NetDev": {"Name", "Kind", "Description", "MTUBytes"}}
NETWORK_KEYS = {
    "Match": {"Name"},
    "Link": {"RequiredForOnline", "ActivationPolicy"},
    "Network": {"LinkLocalAddressing", "IPv6AcceptRA", "ConfigureWithoutCarrier"},
}


@pytest.mark.parametrize(
    ("name", "known"),
    [
        (f"{link}.{kind}", NETDEV_KEYS if kind == "netdev" else NETWORK_KEYS)
        for link in ("vcan0", "vcan1")  # vcan1: bus B of config/bench-dual.yaml
        for kind in ("netdev", "network")
    ],
)
def test_networkd_files(name: str, known: dict[str, set[str]]) -> None:
    """systemd-analyze cannot verify networkd files: check sections and keys by hand."""
    cp = read_unit(UNITS / name)
    for section in cp.sections():
        assert section in known, f"{name}: unknown section [{section}]"
        unknown = set(cp[section]) - known[section]
        assert not unknown, f"{name}: unknown keys {unknown} in [{section}]"
    link = name.split(".")[0]
    if name.endswith(".netdev"):
        assert cp["NetDev"]["Kind"] == "vcan" and cp["NetDev"]["Name"] == link
    else:
        assert cp["Match"]["Name"] == link
