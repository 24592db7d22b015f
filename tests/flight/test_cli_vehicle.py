"""`python -m sitl vehicle` as a process (like PX4 SITL) and `safenav vehicle check`."""

from __future__ import annotations

from sitl.processes import spawn_vehicle

from ..helpers import free_udp_port, vehicle_check


def test_sitl_process_and_vehicle_check():
    p_in, p_out = free_udp_port(), free_udp_port()
    sim = spawn_vehicle(p_in, p_out)
    try:
        assert sim.stdout is not None and "simulated PX4 vehicle" in sim.stdout.readline()
        out = vehicle_check(p_out)
        assert out.returncode == 0, out.stderr
        assert "healthy" in out.stdout and "flight_mode='HOLD'" in out.stdout
    finally:
        sim.terminate()
        sim.wait(timeout=5)


def test_vehicle_check_without_vehicle_fails_cleanly():
    out = vehicle_check(free_udp_port(), timeout_s=1)
    assert out.returncode == 1
    assert "no autopilot" in out.stderr and "Traceback" not in out.stderr
