"""`python -m sitl vehicle` as a process (like PX4 SITL) and `safenav vehicle check`."""

from __future__ import annotations

import subprocess
import sys

from .conftest import free_udp_port


def test_sitl_process_and_vehicle_check():
    p_in, p_out = free_udp_port(), free_udp_port()
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl",
            "vehicle",
            "--listen",
            f"127.0.0.1:{p_in}",
            "--send-to",
            f"127.0.0.1:{p_out}",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert "simulated PX4 vehicle" in sim.stdout.readline()
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "agent.cli",
                "vehicle",
                "check",
                "--url",
                f"udpin://0.0.0.0:{p_out}",
                "--timeout-s",
                "20",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 0, out.stderr
        assert "healthy" in out.stdout and "flight_mode='HOLD'" in out.stdout
    finally:
        sim.terminate()
        sim.wait(timeout=5)


def test_vehicle_check_without_vehicle_fails_cleanly():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "agent.cli",
            "vehicle",
            "check",
            "--url",
            f"udpin://0.0.0.0:{free_udp_port()}",
            "--timeout-s",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 1
    assert "no autopilot" in out.stderr and "Traceback" not in out.stderr
