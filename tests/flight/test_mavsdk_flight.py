"""Real MAVSDK against the simulated PX4 vehicle over UDP, as it would fly PX4 SITL."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from agent.link import CommandRejected, VelocitySetpoint
from agent.pilot import PX4TookControl, StaleHold
from agent.planning.trajectory import parameterise
from sitl.battery import BatteryParams
from sitl.px4 import Fault, SimParams

from .conftest import make_pilot


async def test_fly_a_short_path_with_shield_and_guard(sim, vehicle):
    async with make_pilot(vehicle, speed_limit_kph=5.0) as pilot:
        await pilot.start(4.0)
        assert pilot.status is not None and pilot.status.flight_mode == "OFFBOARD"
        # asks for 2 m/s: the shield keeps it under 5 km/h * 0.9 = 1.25 m/s
        traj = parameterise(np.array([[0, 0], [5, 0], [5, 3]]), 2.0, 0.8, -4.0)
        speeds = []

        async def watch():
            async for s in vehicle.states():
                speeds.append(np.hypot(s.north_m_s, s.east_m_s))

        w = asyncio.create_task(watch())
        await pilot.fly(traj)
        w.cancel()
        est = pilot.estimate()
        assert np.hypot(est.pos_ned_m[0] - 5, est.pos_ned_m[1] - 3) < 0.6
        assert abs(est.pos_ned_m[2] + 4.0) < 0.4  # altitude held despite PX4's drift
        assert pilot.shield.events.get("speed", 0) > 0
        true_speed = np.hypot(*sim.sim.state.vel_ned_m_s[:2])
        assert true_speed < 0.5
        assert max(speeds) < 5 / 3.6  # the vehicle itself never exceeded the rule
        await pilot.land()
    deadline = time.monotonic() + 20
    while sim.sim.armed and time.monotonic() < deadline:
        await asyncio.sleep(0.2)
    assert not sim.sim.armed and sim.sim.on_ground


async def test_velocity_sequence_then_hold_on_exit(sim, vehicle):
    async with make_pilot(vehicle) as pilot:
        await pilot.start(3.0)
        pilot.release()  # this test streams its own setpoints
        for vn in (0.5, 1.0, 0.0):
            t_end = asyncio.get_running_loop().time() + 1.0
            while asyncio.get_running_loop().time() < t_end:
                sp, _ = pilot.shield.apply(VelocitySetpoint(vn, 0.0, 0.0, 0.0), 0.05)
                await vehicle.set_velocity(sp)
                vehicle.feed_watchdog()
                await asyncio.sleep(0.05)
        assert sim.sim.state.pos_ned_m[0] > 0.8
    # leaving the context: zero velocity and PX4 HOLD
    await asyncio.sleep(0.5)
    assert sim.sim.mode.name == "HOLD"
    assert sim.sim.setpoint_vel == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("sim_params", [SimParams(prearm_ok=False)])
async def test_arm_denied(sim, vehicle):
    async with make_pilot(vehicle) as pilot:
        with pytest.raises(CommandRejected) as e:
            await vehicle.arm()
        assert e.value.command == "arm"
        assert pilot.status is None or not pilot.status.armed


async def test_offboard_without_setpoint_is_refused(sim, vehicle):
    await vehicle.wait_healthy(20)
    await vehicle.arm()
    with pytest.raises(CommandRejected) as e:
        await vehicle._request("offboard start", vehicle.offboard.start)
    assert e.value.result == "NO_SETPOINT_SET"
    # the adapter's start sends the initial setpoint first, and then PX4 accepts
    await vehicle.start_offboard(VelocitySetpoint.zero())
    await asyncio.sleep(0.3)
    assert sim.sim.mode.name == "OFFBOARD"
    await vehicle.hold()


async def test_stalled_event_loop_leads_to_hold(sim, vehicle):
    async with make_pilot(vehicle) as pilot:
        await pilot.start(3.0)
        await pilot.hover(0.5)
        assert sim.sim.mode.name == "OFFBOARD"
        t_stall = time.monotonic()
        time.sleep(1.5)  # the whole event loop hangs; MAVSDK keeps resending the setpoint
        held = sim.events_matching("-> HOLD")
        assert held, sim.sim.events
        assert vehicle.watchdog_tripped is not None
        # the vehicle's clock is time.monotonic as well
        t_hold = held[-1][0] + sim.sim.t0
        assert t_hold - t_stall < 0.5 + 0.3  # watchdog 0.5 s, plus command latency


async def test_the_watchdogs_hold_is_a_stale_hold_and_the_agent_resumes(sim, vehicle):
    """The agent's own watchdog put PX4 in HOLD: not PX4 taking control (the agent read it
    so on real PX4 after a 5.8 s stall and stopped there for good), but a stale-state hold
    the mission ends once the state is fresh again."""
    calls: list[tuple[str, object]] = []
    async with make_pilot(vehicle) as pilot:
        pilot.on_stale = lambda age: calls.append(("stale", age))
        pilot.on_fresh = lambda: calls.append(("fresh", None))
        pilot.on_px4_took = lambda mode, why: calls.append(("px4", mode))
        pilot.on_watchdog = lambda why: calls.append(("watchdog", why))
        await pilot.start(3.0)
        await pilot.hover(0.5)
        time.sleep(1.5)  # the whole event loop hangs; the watchdog thread holds the vehicle
        await asyncio.sleep(0.6)  # the loop runs again: PX4's HOLD reported, the state fresh
        kinds = [k for k, _ in calls]
        assert "px4" not in kinds and pilot._took is None, calls
        # stale and the watchdog's hold in either order (whichever task runs first), then fresh
        assert sorted(kinds[:2]) == ["stale", "watchdog"] and kinds[2] == "fresh", calls
        assert dict(calls)["stale"] >= 1.4  # the stall's length: no setpoint for that long
        assert not pilot.commanding and pilot.watchdog_holds == 1
        assert sim.sim.mode.name == "HOLD"
        await pilot.resume_offboard()  # what the mission does after `resume_after_s`
        assert sim.sim.mode.name == "OFFBOARD" and pilot.commanding
        await pilot.hover(0.5)


@pytest.mark.parametrize("sim_params", [SimParams(faults=[Fault("nan_telemetry", 12.0, 2.0)])])
async def test_nan_telemetry_is_rejected_and_a_stale_estimate_holds(sim, vehicle):
    async with make_pilot(vehicle) as pilot:
        await pilot.start(3.0)
        traj = parameterise(np.array([[0, 0], [30, 0]]), 1.0, 0.5, -3.0)
        while sim.sim.t_s < 11.0:
            await pilot.hover(0.2)
        with pytest.raises(StaleHold, match="estimate stale"):
            await pilot.fly(traj)
        assert pilot.estimator.rejected.get("non-finite sample", 0) > 5
        await asyncio.sleep(0.3)
        assert sim.sim.mode.name == "HOLD"


@pytest.mark.parametrize(
    "sim_params",
    [
        SimParams(
            battery=BatteryParams(start_percent=8.0, drain_factor=0.6), battery_failsafe="hold"
        )
    ],
)
async def test_battery_failsafe_takes_control_and_the_agent_stops(sim, vehicle):
    async with make_pilot(vehicle) as pilot:
        await pilot.start(3.0)
        traj = parameterise(np.array([[0, 0], [40, 0]]), 1.0, 0.5, -3.0)
        with pytest.raises(PX4TookControl) as e:
            await pilot.fly(traj)
        assert e.value.mode == "HOLD"
        assert "battery" in e.value.reason.lower()
        assert not pilot.commanding
        n_setpoints = sim.sim.last_setpoint_t
        await asyncio.sleep(1.5)
        # MAVSDK may resend its last setpoint, but PX4 stays in its failsafe mode
        assert sim.sim.mode.name == "HOLD"
        assert n_setpoints <= sim.sim.t_s


@pytest.mark.parametrize("sim_params", [SimParams(faults=[Fault("link_loss", 6.0, 3.0)])])
async def test_reconnect_after_a_3_s_link_loss(sim, vehicle):
    states = []
    connected = []

    async def watch_conn():
        async for c in vehicle.connected.subscribe():
            connected.append(c)

    async def watch_states():
        async for s in vehicle.states():
            states.append(s.t_s)

    tasks = [asyncio.create_task(watch_conn()), asyncio.create_task(watch_states())]
    while sim.sim.t_s < 12.0:
        await asyncio.sleep(0.2)
    for t in tasks:
        t.cancel()
    gaps = np.diff(states)
    assert gaps.max() > 2.5  # telemetry stopped during the loss ...
    assert states[-1] > states[0] + 10  # ... and came back
    assert False in connected and connected[-1] is True
    await vehicle.wait_healthy(10)
    await vehicle.arm()  # commands work again
    assert sim.sim.armed


@pytest.mark.parametrize(
    "sim_params", [SimParams(battery=BatteryParams(start_percent=16.0, drain_factor=20.0))]
)
async def test_px4s_low_battery_warning_reaches_a_companion_computer(sim, vehicle):
    """PX4 sends no STATUSTEXT to a companion-computer link (issue 14): its low-battery
    warning arrives as BATTERY_STATUS.charge_state, read through MAVSDK's MavlinkDirect."""
    seen: list[tuple[float, bool]] = []

    async def watch() -> None:
        async for b in vehicle.batteries():
            seen.append((b.remaining_percent, b.px4_warning))

    async with make_pilot(vehicle) as pilot:
        task = asyncio.create_task(watch())
        await pilot.start(3.0)  # the battery drains in flight
        t_end = asyncio.get_running_loop().time() + 20
        while not any(w for _, w in seen):
            assert asyncio.get_running_loop().time() < t_end, seen[-5:]
            await asyncio.sleep(0.2)
        task.cancel()
    assert not seen[0][1] and seen[0][0] > 15.0  # no warning above PX4's BAT_LOW_THR
    assert all(p <= 15.0 for p, w in seen if w)


@pytest.mark.parametrize("sim_params", [SimParams(rangefinder_hz=50.0, position_error_z_m=0.6)])
async def test_the_distance_sensor_reaches_the_agent_through_mavsdk(sim, vehicle):
    """PX4 SIH's downward distance sensor reads the true height while PX4's altitude
    estimate is off it by up to 0.6 m (issue 14): the agent receives DISTANCE_SENSOR
    through MAVSDK, and the camera's projection height is the sensor's, not the estimate's."""
    from agent.estimation import camera_down_m

    ranges = []

    async def watch() -> None:
        async for r in vehicle.ranges():
            ranges.append((r, sim.sim.state.pos_ned_m[2]))

    async with make_pilot(vehicle) as pilot:
        task = asyncio.create_task(watch())
        await pilot.start(3.0)
        await asyncio.sleep(1.0)
        task.cancel()
        est = pilot.estimate()
    airborne = [(r, true_down) for r, true_down in ranges if r.distance_m > 2.0]
    assert len(airborne) > 20, len(ranges)
    for r, true_down in airborne:
        assert r.valid and abs(r.distance_m + true_down) < 0.05, (r, true_down)
    last, true_down = airborne[-1]
    down, ranged = camera_down_m(est.pos_ned_m[2], last, last.t_s)
    assert ranged and abs(down - true_down) < 0.05
