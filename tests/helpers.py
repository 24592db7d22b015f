"""Helpers shared by the tests that run the simulator as a process."""

from __future__ import annotations

import subprocess
import sys

from sitl.processes import free_udp_port

__all__ = ["free_udp_port", "vehicle_check"]


def vehicle_check(port: int, timeout_s: float = 20) -> subprocess.CompletedProcess[str]:
    """`safenav vehicle check` against udpin://0.0.0.0:PORT, as a user would run it."""
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "agent.cli",
            "vehicle",
            "check",
            "--url",
            f"udpin://0.0.0.0:{port}",
            "--timeout-s",
            str(timeout_s),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
