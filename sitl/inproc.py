"""The simulated vehicle behind the agent's `Vehicle` protocol in the same process, for
lockstep runs: MAVSDK's timers run on the wall clock, so here a small pymavlink client speaks
MAVLink to the same `SimPX4` through memory, on the event loop's (simulated) clock.

It behaves as MAVSDK does where the agent can tell: commands wait for COMMAND_ACK and are
retried, offboard start needs a setpoint first, the last setpoint is resent at 20 Hz, and the
watchdog holds when it is not fed (on the loop clock: there is no thread in lockstep).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections import deque
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from agent.link import (
    CHARGE_STATE_WARNINGS,
    AttitudeSample,
    BatterySample,
    CommandRejected,
    HealthTimeout,
    RangeSample,
    StateSample,
    StatusSample,
    StatusText,
    VehicleError,
    VelocitySetpoint,
)
from agent.telemetry_hub import TelemetryHub

from .px4 import SENSORS, SimParams, SimPX4
from .px4_modes import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED, Px4Mode

MODE_NAMES = {
    Px4Mode.HOLD: "HOLD",
    Px4Mode.OFFBOARD: "OFFBOARD",
    Px4Mode.TAKEOFF: "TAKEOFF",
    Px4Mode.LAND: "LAND",
    Px4Mode.RTL: "RETURN_TO_LAUNCH",
    Px4Mode.POSCTL: "POSCTL",
    Px4Mode.MANUAL: "MANUAL",
}
LANDED = {1: "ON_GROUND", 2: "IN_AIR", 3: "TAKING_OFF", 4: "LANDING"}
RESULTS = {
    v: k[len("MAV_RESULT_") :]
    for k, v in vars(mavlink).items()
    if k.startswith("MAV_RESULT_") and isinstance(v, int)
}
VELOCITY_ONLY = 0b0000_1101_1100_0111  # ignore position, acceleration, yaw rate
RESEND_S = 0.05  # MAVSDK resends the last setpoint at 20 Hz
# streams SimPX4 sends that `_dispatch` ignores (MAVSDK's telemetry reads them): not parsed
UNREAD_IDS = frozenset(
    {mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT}
)


class InProcessVehicle(TelemetryHub):
    def __init__(
        self, params: SimParams | None = None, ack_timeout_s: float = 0.7, retries: int = 3
    ) -> None:
        super().__init__()
        self.params = params or SimParams()
        self.ack_timeout_s = ack_timeout_s
        self.retries = retries
        self.sim: SimPX4 | None = None
        self._loop: asyncio.AbstractEventLoop | None = None  # the one `connect` ran on
        self._mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=191)
        self._inbox: deque[bytes] = deque()
        self._acks: dict[int, asyncio.Future[int]] = {}
        self._params_echo: dict[str, asyncio.Event] = {}
        self._mode, self._armed, self._landed = "UNKNOWN", False, "UNKNOWN"
        self._healthy = self._home = False
        self._setpoint: VelocitySetpoint | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._wd_timeout: float | None = None
        self._wd_last = 0.0
        self._wd_started = asyncio.Event()  # set when a watchdog is started
        self.watchdog_tripped: str | None = None

    # -- plumbing --------------------------------------------------------------------------
    def _now(self) -> float:
        return self._loop.time() if self._loop is not None else asyncio.get_running_loop().time()

    def _send(self, msg: Any) -> None:
        assert self.sim is not None
        self.sim.receive_message(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) % 256

    def _from_sim(self, data: bytes) -> None:
        """One packed message from the sim (its `_out` packs one at a time)."""
        if data[0] == mavlink.PROTOCOL_MARKER_V2 and (
            int.from_bytes(data[7:10], "little") in UNREAD_IDS
        ):
            return
        try:  # one whole message: decoded (header, checksum, fields) without the stream parser
            msg = self._mav.decode(bytearray(data))
        except mavlink.MAVError:
            return
        self._dispatch(msg)

    def _dispatch(self, msg: Any) -> None:
        t = self._now()
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self._state.publish(StateSample(t, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
        elif kind == "ATTITUDE":
            self._attitude.publish(
                AttitudeSample(
                    t, math.degrees(msg.roll), math.degrees(msg.pitch), math.degrees(msg.yaw)
                )
            )
        elif kind == "BATTERY_STATUS":
            volts = [v for v in msg.voltages if v != 65535]
            warn = int(msg.charge_state) in CHARGE_STATE_WARNINGS
            self._battery.publish(
                BatterySample(t, float(msg.battery_remaining), sum(volts) / 1000.0, warn)
            )
        elif kind == "HEARTBEAT":
            main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
            mode = Px4Mode.from_main_sub(main, sub)
            armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            name = MODE_NAMES.get(mode, "UNKNOWN") if mode else "UNKNOWN"
            if (name, armed) != (self._mode, self._armed):
                self._mode, self._armed = name, armed
                self._publish_status()
        elif kind == "EXTENDED_SYS_STATE":
            landed = LANDED.get(msg.landed_state, "UNKNOWN")
            if landed != self._landed:
                self._landed = landed
                self._publish_status()
        elif kind == "SYS_STATUS":
            self._healthy = (msg.onboard_control_sensors_health & SENSORS) == SENSORS
        elif kind == "DISTANCE_SENSOR":
            self._range.publish(
                RangeSample(
                    t, msg.current_distance / 100, msg.min_distance / 100, msg.max_distance / 100
                )
            )
        elif kind == "HOME_POSITION":
            self._home = True
        elif kind == "STATUSTEXT":
            self._texts.publish(StatusText(t, str(msg.severity), msg.text.rstrip("\x00")))
        elif kind == "COMMAND_ACK":
            fut = self._acks.get(msg.command)
            if fut is not None and not fut.done():
                fut.set_result(msg.result)
        elif kind == "PARAM_VALUE":
            ev = self._params_echo.get(msg.param_id.rstrip("\x00"))
            if ev is not None:
                ev.set()

    def _publish_status(self) -> None:
        self._status.publish(StatusSample(self._now(), self._mode, self._armed, self._landed))

    async def _tick(self) -> None:
        """The sim's physics at its rate; every `RESEND_S` the last setpoint is resent from
        here (as MAVSDK does, at 20 Hz, for as long as it exists), not from a task of its
        own: one timer fewer for the loop to turn."""
        assert self.sim is not None
        period = 1.0 / self.params.physics_hz
        resend_every = max(1, round(RESEND_S / period))
        n = 0
        while True:
            inbox = self._inbox
            while inbox:
                self._from_sim(inbox.popleft())
            self.sim.tick()
            n += 1
            if n % resend_every == 0 and self._setpoint is not None:
                self._send_setpoint(self._setpoint)
            await asyncio.sleep(period)

    async def _watchdog(self) -> None:
        """Hold when the control loop has not fed the watchdog for its timeout: sleep to the
        last feed's deadline (not a 50 Hz poll), or until it is started again (perhaps with
        a shorter timeout), and trip within 1 ms of the deadline."""
        while True:
            timeout = self._wd_timeout
            self._wd_started.clear()
            if timeout is None:
                await self._wd_started.wait()
                continue
            left = self._wd_last + timeout - self._now()
            if left >= 0:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._wd_started.wait(), left + 1e-3)
                continue
            self.watchdog_tripped = (
                f"no setpoint from the control loop for {self._now() - self._wd_last:.2f} s"
            )
            self._wd_timeout = None
            self._setpoint = VelocitySetpoint.zero()
            self._send_setpoint(self._setpoint)
            with contextlib.suppress(VehicleError):
                await self._set_mode(Px4Mode.HOLD)
            self._setpoint = None

    # -- Vehicle protocol ------------------------------------------------------------------
    async def connect(self) -> None:
        loop = self._loop = asyncio.get_running_loop()
        self.sim = SimPX4(self.params, loop.time, self._inbox.append)
        self._tasks = [
            asyncio.create_task(self._tick(), name="inproc-sim"),
            asyncio.create_task(self._watchdog(), name="inproc-watchdog"),
        ]
        for _ in range(300):
            if self._mode != "UNKNOWN":
                return
            await asyncio.sleep(0.01)
        raise VehicleError("simulated vehicle sent no heartbeat")

    async def _command(self, name: str, cmd: int, *p: float) -> None:
        params = list(p) + [0.0] * (7 - len(p))
        for _ in range(self.retries):
            fut: asyncio.Future[int] = asyncio.get_running_loop().create_future()
            self._acks[cmd] = fut
            self._send(self._mav.command_long_encode(1, 1, cmd, 0, *params))
            try:
                result = await asyncio.wait_for(fut, self.ack_timeout_s)
            except TimeoutError:
                continue
            finally:
                self._acks.pop(cmd, None)
            if result != mavlink.MAV_RESULT_ACCEPTED:
                raise CommandRejected(name, RESULTS.get(result, str(result)))
            return
        raise CommandRejected(name, "TIMEOUT")

    async def _set_mode(self, mode: Px4Mode) -> None:
        main, sub = mode.value
        await self._command(
            f"set mode {mode.name}",
            mavlink.MAV_CMD_DO_SET_MODE,
            float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(main),
            float(sub),
        )

    async def wait_healthy(self, timeout_s: float) -> None:
        t_end = self._now() + timeout_s
        while not (self._healthy and self._home):
            if self._now() > t_end:
                raise HealthTimeout(f"vehicle not healthy within {timeout_s} s")
            await asyncio.sleep(0.05)

    async def arm(self) -> None:
        await self._command("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    async def takeoff(self, altitude_m: float) -> None:
        ev = self._params_echo.setdefault("MIS_TAKEOFF_ALT", asyncio.Event())
        ev.clear()
        self._send(
            self._mav.param_set_encode(
                1, 1, b"MIS_TAKEOFF_ALT", altitude_m, mavlink.MAV_PARAM_TYPE_REAL32
            )
        )
        try:
            await asyncio.wait_for(ev.wait(), 2.0)
        except TimeoutError:
            raise CommandRejected("set_takeoff_altitude", "TIMEOUT") from None
        nan = math.nan
        await self._command("takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, nan)

    def _send_setpoint(self, sp: VelocitySetpoint) -> None:
        self._send(
            self._mav.set_position_target_local_ned_encode(
                int(self._now() * 1000) & 0xFFFFFFFF,
                1,
                1,
                mavlink.MAV_FRAME_LOCAL_NED,
                VELOCITY_ONLY,
                0,
                0,
                0,
                sp.north_m_s,
                sp.east_m_s,
                sp.down_m_s,
                0,
                0,
                0,
                math.radians(sp.yaw_deg),
                0,
            )
        )

    async def start_offboard(self, initial: VelocitySetpoint) -> None:
        await self.set_velocity(initial)
        await self._set_mode(Px4Mode.OFFBOARD)

    async def set_velocity(self, sp: VelocitySetpoint) -> None:
        values = (sp.north_m_s, sp.east_m_s, sp.down_m_s, sp.yaw_deg)
        if not all(math.isfinite(v) for v in values):
            raise VehicleError(f"refusing a non-finite setpoint {sp}")
        self._setpoint = sp
        self._send_setpoint(sp)

    async def hold(self) -> None:
        if self._setpoint is not None:
            await self.set_velocity(VelocitySetpoint.zero())
        self._setpoint = None
        await self._set_mode(Px4Mode.HOLD)

    async def land(self) -> None:
        self._setpoint = None
        await self._command("land", mavlink.MAV_CMD_NAV_LAND)

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []

    def start_watchdog(self, timeout_s: float) -> None:
        self._wd_timeout, self._wd_last, self.watchdog_tripped = timeout_s, self._now(), None
        self._wd_started.set()

    def feed_watchdog(self) -> None:
        self._wd_last = self._now()

    def stop_watchdog(self) -> None:
        self._wd_timeout = None
