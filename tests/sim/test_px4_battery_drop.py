"""The PX4 low-battery case's battery drop: SIM_BAT_MIN_PCT is lowered once, through a real
MAVLink PARAM_SET on UDP, when the true position first passes the midway point (no PX4
needed: a pymavlink listener stands in for PX4's ground-station port)."""

from __future__ import annotations

import socket

from pymavlink import mavutil

from sitl.px4_sih import BatteryDrop, TruthSample


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _at(north_m: float, east_m: float, t_s: float) -> TruthSample:
    return TruthSample(t_s, (north_m, east_m, -5.0), (1.0, 0.0, 0.0), 0.0)


def test_the_floor_drops_once_when_the_vehicle_passes_midway() -> None:
    port = _free_port()
    px4 = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    try:
        drop = BatteryDrop(port, (0.0, 0.0), (40.0, 0.0), target_system=3)
        for t, north in enumerate((0.0, 10.0, 19.9)):
            drop.check(_at(north, 3.0, float(t)))  # sideways offset does not count
        assert drop.t_s is None
        assert px4.recv_match(type="PARAM_SET", blocking=True, timeout=0.3) is None
        drop.check(_at(20.1, -2.0, 7.0))
        assert drop.t_s == 7.0 and drop.at_ne_m == (20.1, -2.0)
        m = px4.recv_match(type="PARAM_SET", blocking=True, timeout=2.0)
        assert m is not None
        assert m.param_id.rstrip("\x00") == "SIM_BAT_MIN_PCT" and m.param_value == 50.0
        assert m.target_system == 3  # PX4 instance 2's own id, or PX4 ignores it
        while px4.recv_match(type="PARAM_SET", blocking=True, timeout=0.3) is not None:
            pass  # the repeats of the same value
        drop.check(_at(30.0, 0.0, 9.0))  # once only
        assert drop.t_s == 7.0
        assert px4.recv_match(type="PARAM_SET", blocking=True, timeout=0.3) is None
    finally:
        px4.close()


def test_progress_is_along_the_start_goal_line() -> None:
    drop = BatteryDrop(0, (0.0, 0.0), (0.0, -20.0))
    assert drop.progress_of(5.0, -10.0) == 0.5
    assert drop.progress_of(0.0, 4.0) < 0
