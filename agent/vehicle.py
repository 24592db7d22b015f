"""MAVSDK (4.x, native asyncio API) behind the `Vehicle` protocol: the only module that
imports mavsdk.

Each MAVSDK telemetry stream is subscribed once and fanned out to any number of consumers as
typed samples stamped with the agent's clock. Requests raise typed errors; MAVSDK's own log
goes into structlog. Connection URLs as MAVSDK takes them: udpin://0.0.0.0:14540 (PX4 SITL's
offboard link), udpout://, tcpin://, serial:///dev/ttyACM0:921600, raw://.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any, TypeVar

import mavsdk
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.action import ActionError
from mavsdk.plugins.offboard import OffboardError, VelocityNedYaw

from .channels import Broadcast
from .clock import Clock, LoopClock
from .link import (
    CHARGE_STATE_WARNINGS,
    AttitudeSample,
    BatterySample,
    CommandRejected,
    ConnectTimeout,
    HealthTimeout,
    RangeSample,
    StateSample,
    StatusSample,
    StatusText,
    VehicleError,
    VelocitySetpoint,
)
from .logs import get_logger
from .telemetry_hub import TelemetryHub

log = get_logger("vehicle")
T = TypeVar("T")
_MAVSDK_LEVELS = {0: "debug", 1: "info", 2: "warning", 3: "error"}


def route_mavsdk_logs() -> None:
    """Send the MAVSDK C library's log into structlog instead of stdout."""
    mlog = get_logger("mavsdk")

    def handler(level: Any, message: str, file: str | None, line: int) -> bool:
        getattr(mlog, _MAVSDK_LEVELS.get(int(level), "info"))(message, file=file, line=line)
        return True

    mavsdk.log_subscribe(handler)


class MavsdkVehicle(TelemetryHub):
    """A PX4 vehicle through MAVSDK."""

    def __init__(
        self,
        url: str = "udpin://0.0.0.0:14540",
        raw_peer: Callable[[Any], Any] | None = None,
        clock: Clock | None = None,
        connect_timeout_s: float = 30.0,
        command_timeout_s: float = 5.0,
    ) -> None:
        super().__init__()
        self.url = url
        self.raw_peer = raw_peer  # for raw://: builds the in-process peer from MAVSDK's core
        self._peer_task: asyncio.Task[None] | None = None
        self.clock = clock or LoopClock()
        self.connect_timeout_s = connect_timeout_s
        self.command_timeout_s = command_timeout_s
        self.mavsdk: Mavsdk | None = None
        self.connected: Broadcast[bool] = Broadcast()
        self._pumps: list[asyncio.Task[None]] = []
        self._wd_stop: threading.Event | None = None
        self._wd_thread: threading.Thread | None = None
        self._wd_timeout = 0.5
        self._wd_last = 0.0
        self.watchdog_tripped: str | None = None
        self._mode, self._armed, self._landed = "UNKNOWN", False, "UNKNOWN"
        self._charge_state = 0  # BATTERY_STATUS.charge_state, 0: none seen (UNDEFINED)

    # -- connection ------------------------------------------------------------------------
    async def connect(self) -> None:
        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        self.mavsdk = Mavsdk(cfg)
        if self.url.startswith("raw://") and self.raw_peer is not None:
            # subscribed before the connection exists, or MAVSDK has nowhere to send
            peer = self.raw_peer(self.mavsdk._mavsdk)  # bytes in and out of MAVSDK's core
            self._peer_task = asyncio.create_task(peer.run(), name="raw-peer")
        try:
            await self.mavsdk.add_any_connection(self.url)
        except Exception as e:
            raise VehicleError(f"cannot open {self.url}: {e}") from e
        system = await self.mavsdk.first_autopilot(timeout_s=self.connect_timeout_s)
        if system is None:
            raise ConnectTimeout(f"no autopilot on {self.url} within {self.connect_timeout_s} s")
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self._start_pumps()
        log.info("vehicle connected", url=self.url)

    def _start_pumps(self) -> None:
        tel = self.telemetry
        self._pumps = [
            asyncio.create_task(
                self._pump(tel.subscribe_position_velocity_ned(), self._on_pv),
                name="mavsdk-position",
            ),
            asyncio.create_task(
                self._pump(tel.subscribe_battery(), self._on_battery), name="mavsdk-battery"
            ),
            asyncio.create_task(
                self._pump(tel.subscribe_attitude_euler(), self._on_attitude),
                name="mavsdk-attitude",
            ),
            asyncio.create_task(
                self._pump(tel.subscribe_flight_mode(), self._on_mode), name="mavsdk-mode"
            ),
            asyncio.create_task(
                self._pump(tel.subscribe_armed(), self._on_armed), name="mavsdk-armed"
            ),
            asyncio.create_task(
                self._pump(tel.subscribe_landed_state(), self._on_landed), name="mavsdk-landed"
            ),
            asyncio.create_task(
                self._pump(tel.subscribe_status_text(), self._on_text), name="mavsdk-text"
            ),
            asyncio.create_task(
                self._pump(tel.subscribe_distance_sensor(), self._on_distance),
                name="mavsdk-distance",
            ),
            asyncio.create_task(
                self._pump(
                    MavlinkDirectAsync(self.system).subscribe_message("BATTERY_STATUS"),
                    self._on_battery_status,
                ),
                name="mavsdk-battery-status",
            ),
            asyncio.create_task(
                self._pump(self.system.is_connected_state(), self.connected.publish),
                name="mavsdk-connection",
            ),
            asyncio.create_task(self._request_rates(), name="mavsdk-rates"),
        ]

    # PX4 sends BATTERY_STATUS to an offboard link at 0.5 Hz: the 2 s low-battery dwell would
    # need two samples and switch 2-4 s late (measured on PX4 SITL, issue 14)
    # DISTANCE_SENSOR: the camera's height above the ground for every frame (`agent.inputs`)
    RATES_HZ = {"battery": 4.0, "distance_sensor": 20.0}

    async def _request_rates(self) -> None:
        """Ask PX4 for the streams at the rates the agent needs; a refusal is logged, and
        the agent flies on the default rates."""
        for stream, hz in self.RATES_HZ.items():
            try:
                await asyncio.wait_for(
                    getattr(self.telemetry, f"set_rate_{stream}")(hz), self.command_timeout_s
                )
                log.info("telemetry rate set", stream=stream, rate_hz=hz)
            except asyncio.CancelledError:
                raise
            except Exception as e:
                log.warning("telemetry rate not set", stream=stream, rate_hz=hz, error=str(e))

    async def _pump(self, stream: AsyncIterator[Any], fn: Callable[[Any], None]) -> None:
        try:
            async for item in stream:
                fn(item)
        except asyncio.CancelledError:
            raise
        except Exception:  # a stream that dies is reported, not hidden
            log.exception("telemetry stream failed")

    def _on_pv(self, pv: Any) -> None:
        p, v = pv.position, pv.velocity
        self._state.publish(
            StateSample(
                self.clock.now(), p.north_m, p.east_m, p.down_m, v.north_m_s, v.east_m_s, v.down_m_s
            )
        )

    def _on_battery(self, b: Any) -> None:
        warn = self._charge_state in CHARGE_STATE_WARNINGS
        self._battery.publish(
            BatterySample(self.clock.now(), float(b.remaining_percent), float(b.voltage_v), warn)
        )

    def _on_battery_status(self, m: Any) -> None:
        """The raw BATTERY_STATUS (MAVSDK's battery stream has no charge state): PX4's own
        low-battery warning reaches a companion computer this way, STATUSTEXT does not."""
        try:
            fields = json.loads(m.fields_json)
            self._charge_state = int(fields.get("charge_state", 0))
        except (ValueError, TypeError, AttributeError) as e:
            log.warning("BATTERY_STATUS not understood", error=str(e))

    def _on_distance(self, d: Any) -> None:
        self._range.publish(
            RangeSample(
                self.clock.now(),
                float(d.current_distance_m),
                float(d.minimum_distance_m),
                float(d.maximum_distance_m),
            )
        )

    def _on_attitude(self, a: Any) -> None:
        self._attitude.publish(
            AttitudeSample(
                self.clock.now(), float(a.roll_deg), float(a.pitch_deg), float(a.yaw_deg)
            )
        )

    def _publish_status(self) -> None:
        self._status.publish(StatusSample(self.clock.now(), self._mode, self._armed, self._landed))

    def _on_mode(self, mode: Any) -> None:
        self._mode = getattr(mode, "name", str(mode))
        self._publish_status()

    def _on_armed(self, armed: bool) -> None:
        self._armed = bool(armed)
        self._publish_status()

    def _on_landed(self, state: Any) -> None:
        self._landed = getattr(state, "name", str(state))
        self._publish_status()

    def _on_text(self, t: Any) -> None:
        sev = getattr(t.type, "name", str(t.type))
        self._texts.publish(StatusText(self.clock.now(), sev, str(t.text)))

    # -- streams ---------------------------------------------------------------------------

    # -- requests --------------------------------------------------------------------------
    async def _request(self, name: str, call: Callable[[], Awaitable[T]]) -> T:
        try:
            async with asyncio.timeout(self.command_timeout_s):
                return await call()
        except (ActionError, OffboardError) as e:
            raise CommandRejected(name, getattr(e.result, "name", str(e.result))) from e
        except TimeoutError:
            raise CommandRejected(name, f"no answer within {self.command_timeout_s} s") from None

    async def wait_healthy(self, timeout_s: float) -> None:
        """Until local and home position are good and PX4 reports the vehicle armable."""
        try:
            async with asyncio.timeout(timeout_s):
                async for h in self.telemetry.subscribe_health():
                    if h.is_local_position_ok and h.is_home_position_ok and h.is_armable:
                        return
        except TimeoutError:
            raise HealthTimeout(f"vehicle not healthy within {timeout_s} s") from None

    async def arm(self) -> None:
        await self._request("arm", self.action.arm)

    async def takeoff(self, altitude_m: float) -> None:
        await self._request(
            "set_takeoff_altitude", lambda: self.action.set_takeoff_altitude(altitude_m)
        )
        await self._request("takeoff", self.action.takeoff)

    async def start_offboard(self, initial: VelocitySetpoint) -> None:
        """PX4 needs a setpoint before offboard starts: send `initial` first."""
        await self.set_velocity(initial)
        await self._request("offboard start", self.offboard.start)

    async def set_velocity(self, sp: VelocitySetpoint) -> None:
        """Send one velocity setpoint. MAVSDK's call only queues a MAVLink message (no ack), so
        it is made directly on the loop: the asyncio wrapper's executor hop costs several
        GIL hand-offs, which under CPU load pushed the 20 Hz interval's p99 from 51 to 89 ms."""
        values = (sp.north_m_s, sp.east_m_s, sp.down_m_s, sp.yaw_deg)
        if not all(math.isfinite(v) for v in values):
            raise VehicleError(f"refusing a non-finite setpoint {sp}")
        try:
            self.offboard._plugin.set_velocity_ned(VelocityNedYaw(*values))
        except OffboardError as e:
            raise CommandRejected(
                "set_velocity_ned", getattr(e.result, "name", str(e.result))
            ) from e

    async def hold(self) -> None:
        """Zero velocity, leave offboard, and hold position (PX4 HOLD)."""
        errors = []
        try:
            if await self.offboard.is_active():
                await self.set_velocity(VelocitySetpoint.zero())
                await self._request("offboard stop", self.offboard.stop)
        except VehicleError as e:
            errors.append(str(e))
        try:
            await self._request("hold", self.action.hold)
        except VehicleError as e:
            errors.append(str(e))
            if len(errors) == 2:
                raise VehicleError("; ".join(errors)) from e

    async def land(self) -> None:
        await self._request("land", self.action.land)

    # -- watchdog --------------------------------------------------------------------------
    def start_watchdog(self, timeout_s: float) -> None:
        """If `feed_watchdog` is not called for `timeout_s`, command zero velocity and hold
        from a separate thread: this catches a stalled control task *and* a blocked event
        loop, while MAVSDK would keep resending the last setpoint at 20 Hz for ever. The
        thread uses wall-clock time on purpose (MAVSDK's own timers do too)."""
        self.stop_watchdog()
        self.watchdog_tripped = None
        self._wd_timeout = timeout_s
        self._wd_last = time.monotonic()
        self._wd_stop = threading.Event()
        self._wd_thread = threading.Thread(target=self._watch, name="safenav-watchdog", daemon=True)
        self._wd_thread.start()

    def feed_watchdog(self) -> None:
        self._wd_last = time.monotonic()

    def stop_watchdog(self) -> None:
        stop = self._wd_stop
        if stop is not None and self._wd_thread is not None:
            stop.set()
            if self._wd_thread is not threading.current_thread():
                self._wd_thread.join(timeout=1.0)
            self._wd_stop = None

    def _watch(self) -> None:
        stop = self._wd_stop
        assert stop is not None
        while not stop.wait(0.02):
            age = time.monotonic() - self._wd_last
            if age > self._wd_timeout:
                self.watchdog_tripped = f"no setpoint from the control loop for {age:.2f} s"
                log.error("watchdog: commanding hold", reason=self.watchdog_tripped)
                try:  # MAVSDK's synchronous plugin API, callable from this thread
                    self.offboard._plugin.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
                    self.offboard._plugin.stop()
                except Exception:
                    log.exception("watchdog: offboard stop failed")
                try:
                    self.action._plugin.hold()
                except Exception:
                    log.exception("watchdog: hold failed")
                return

    async def close(self) -> None:
        self.stop_watchdog()
        for t in self._pumps:
            t.cancel()
        for t in self._pumps:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        self._pumps = []
        if self._peer_task is not None:
            self._peer_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._peer_task
            self._peer_task = None
        if self.mavsdk is not None:
            self.mavsdk.destroy()
            self.mavsdk = None
