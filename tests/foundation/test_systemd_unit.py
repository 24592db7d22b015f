"""The systemd unit: the settings the deployment relies on, and `systemd-analyze verify`."""

import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNIT = Path("systemd/safenav-agent.service")


def _unit() -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    cp.read(UNIT)
    return cp


def test_unit_has_the_service_contract() -> None:
    s = _unit()["Service"]
    assert s["Type"] == "notify" and s["Restart"] == "on-failure"
    assert float(s["WatchdogSec"]) > 0 and s["User"] == "safenav"
    assert s["EnvironmentFile"].lstrip("-").startswith("/etc/safenav/")
    for key in ("NoNewPrivileges", "ProtectHome", "PrivateTmp"):
        assert s[key] == "yes"
    assert s["ProtectSystem"] == "strict" and s["ReadWritePaths"] == "/var/lib/safenav"
    assert s["CapabilityBoundingSet"] == ""
    assert "safenav run" in s["ExecStart"]
    # the kernels' cache survives restarts where the service may write (a read-only install
    # would compile every kernel at every start)
    assert s["Environment"] == "NUMBA_CACHE_DIR=/var/cache/safenav/numba"
    assert s["CacheDirectory"] == "safenav"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
def test_systemd_analyze_verify(tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("safenav")
    assert exe.exists(), "the project is installed (safenav console script)"
    text = UNIT.read_text().replace("/opt/safenav/.venv/bin/safenav", str(exe))
    unit = tmp_path / UNIT.name
    unit.write_text(text)
    res = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    problems = [
        line
        for line in (res.stdout + res.stderr).splitlines()
        if UNIT.name in line or "Unknown" in line or "Failed" in line
    ]
    assert res.returncode == 0 and not problems, res.stdout + res.stderr
