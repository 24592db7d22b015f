"""A simulated PX4 vehicle on the MAVLink wire, close enough to PX4 that MAVSDK flies it
unchanged: heartbeat with PX4 custom modes, SYS_STATUS health, telemetry streams, command
acks, PARAM_SET echo, takeoff/land/hold/offboard with PX4's rules (offboard needs a setpoint
stream and falls back to hold when it stops), PX4's battery failsafe, and fault injection.

Pure with respect to time and I/O: `receive(bytes)` and `tick()` read the injected clock and
hand outgoing bytes to the injected `send`, so it runs in real time over UDP, in process
through MAVSDK's raw connection, or on a simulated clock.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from . import dynamics
from .battery import Battery, BatteryParams
from .px4_modes import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED, Px4Mode

EARTH_RADIUS_M = 6_378_137.0
UINT16_MAX = 65535
SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)


@dataclass
class Fault:
    """kind: telemetry_dropout | link_loss | nan_telemetry | gps_noise (magnitude: std m) |
    gust (magnitude: m/s) | battery_noise (magnitude: std %)."""

    kind: str
    start_s: float
    duration_s: float
    magnitude: float = 0.0

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.duration_s


@dataclass
class SimParams:
    system_id: int = 1
    component_id: int = 1
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    physics_hz: float = 100.0
    position_hz: float = 30.0
    attitude_hz: float = 30.0
    global_hz: float = 10.0
    slow_hz: float = 2.0  # SYS_STATUS, BATTERY_STATUS, EXTENDED_SYS_STATE, GPS_RAW_INT
    # a downward distance sensor's DISTANCE_SENSOR (the true height, 1 cm steps, as SIH's
    # 50 Hz one); 0: none (our default vehicle has none; the PX4-fitted one has SIH's)
    rangefinder_hz: float = 0.0
    position_noise_m: float = 0.02
    velocity_noise_m_s: float = 0.02
    seed: int = 0
    offboard_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T
    battery_failsafe: str = "hold"  # COM_LOW_BAT_ACT at critical: hold | land | none
    disarm_after_land_s: float = 2.0
    disarm_preflight_s: float = 10.0
    prearm_ok: bool = True
    # PX4's take-off: motors spool up and the climb ramps (fitted: sitl/legs.py)
    takeoff_delay_s: float = 0.0
    takeoff_climb_m_s: float = 1.5
    land_descent_m_s: float = 0.7  # MPC_LAND_SPEED
    land_detect_s: float = 0.0  # touch-down -> PX4's land detector reports ON_GROUND
    # PX4's position estimate error (EKF2 on GNSS + baro), Gauss-Markov per axis, reported
    # in LOCAL_POSITION_NED and held by PX4's own modes (HOLD, LAND)
    position_error_m: float = 0.0
    position_error_z_m: float = 0.0
    position_error_tau_s: float = 5.0
    dynamics: dynamics.DynamicsParams = field(default_factory=dynamics.DynamicsParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    faults: list[Fault] = field(default_factory=list)


class SimPX4:
    """One simulated vehicle. Call `receive` with incoming bytes and `tick` regularly."""

    def __init__(
        self, params: SimParams, clock: Callable[[], float], send: Callable[[bytes], None]
    ) -> None:
        self.p = params
        self.clock = clock
        self._send = send
        self.mav = mavlink.MAVLink(
            None, srcSystem=params.system_id, srcComponent=params.component_id
        )
        self.mav.robust_parsing = True
        self.rng = random.Random(params.seed)
        self.state = dynamics.State()
        self.pos_error_ned_m = [0.0, 0.0, 0.0]
        self.takeoff_since: float | None = None
        self.home_down_m = 0.0  # the estimate's down at arming
        self.battery = Battery(params.battery)
        self.params: dict[str, float] = {
            "MIS_TAKEOFF_ALT": 2.5,
            "COM_OF_LOSS_T": 1.0,
            "BAT_LOW_THR": 0.15,
            "BAT_CRIT_THR": 0.07,
        }
        self.t0 = clock()
        self.t_last = self.t0
        self.armed = False
        self.flown = False
        self.on_ground = True
        self.mode = Px4Mode.HOLD
        self.hold_point = [0.0, 0.0, 0.0]
        self.setpoint_vel = [0.0, 0.0, 0.0]
        self.setpoint_yaw: float | None = None
        self.last_setpoint_t = -math.inf
        self.landed_since: float | None = None
        self.battery_action_done = 0  # highest charge state acted upon
        self.events: list[tuple[float, str]] = []  # (t_s, text) for tests and logs
        self._due: dict[str, float] = {}  # each stream's next time
        self._next_due = 0.0  # the earliest of them

    # -- time ------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.clock() - self.t0

    def _fault(self, kind: str) -> Fault | None:
        if not self.p.faults:  # the common case, asked several times a tick
            return None
        t = self.t_s
        return next((f for f in self.p.faults if f.kind == kind and f.active(t)), None)

    def tick(self) -> None:
        """Advance the physics to now and send the telemetry that is due."""
        now = self.clock()
        dt_max = 1.0 / self.p.physics_hz
        while self.t_last < now - 1e-9:
            dt = min(dt_max, now - self.t_last)
            self.t_last += dt
            self._physics(dt)
        self._telemetry()

    # -- vehicle logic ---------------------------------------------------------------------
    def _command_velocity(self) -> list[float]:
        if self.mode is Px4Mode.OFFBOARD and self.armed:
            return list(self.setpoint_vel)
        pos = self.estimated_pos_ned_m()  # PX4's own modes fly its estimate
        if self.mode is Px4Mode.TAKEOFF and self.armed:
            # PX4 climbs to MIS_TAKEOFF_ALT above home, set at arming from its estimate
            target = self.home_down_m - self.params["MIS_TAKEOFF_ALT"]
            if pos[2] <= target + 0.05:
                self._set_mode(Px4Mode.HOLD, "takeoff complete")
                return [0.0, 0.0, 0.0]
            if self.takeoff_since is None:
                self.takeoff_since = self.t_s
            if self.t_s - self.takeoff_since < self.p.takeoff_delay_s:  # spooling up
                return [0.0, 0.0, 0.0]
            return [0.0, 0.0, max(-self.p.takeoff_climb_m_s, (target - pos[2]) * 1.5)]
        if self.mode is Px4Mode.LAND and self.armed:
            # PX4's land mode descends over the point where it began, holding it horizontally
            err = [self.hold_point[i] - pos[i] for i in range(2)]
            return [max(-2.0, min(2.0, 1.2 * e)) for e in err] + [self.p.land_descent_m_s]
        # HOLD and everything else: hold position
        err = [self.hold_point[i] - pos[i] for i in range(3)]
        return [max(-2.0, min(2.0, 1.2 * e)) for e in err]

    def estimated_pos_ned_m(self) -> list[float]:
        """Where PX4's estimator puts the vehicle: the truth plus the estimate's error."""
        return [x + e for x, e in zip(self.state.pos_ned_m, self.pos_error_ned_m, strict=True)]

    def _estimate_error(self, dt: float) -> None:
        tau = self.p.position_error_tau_s
        if tau <= 0 or not (self.p.position_error_m or self.p.position_error_z_m):
            return
        a = math.exp(-dt / tau)
        w = math.sqrt(1 - a * a)
        stds = (self.p.position_error_m, self.p.position_error_m, self.p.position_error_z_m)
        for i, std in enumerate(stds):
            self.pos_error_ned_m[i] = a * self.pos_error_ned_m[i] + w * std * self.rng.gauss(0, 1)

    def _physics(self, dt: float) -> None:
        t = self.t_s
        if (
            self.mode is Px4Mode.OFFBOARD
            and t - self.last_setpoint_t > self.p.offboard_loss_timeout_s
        ):
            self._set_mode(Px4Mode.HOLD, "Offboard signal lost: holding")
        cmd = self._command_velocity()
        lift_modes = (Px4Mode.TAKEOFF, Px4Mode.OFFBOARD)  # an armed vehicle idles otherwise
        if self.on_ground and self.armed and cmd[2] < -0.1 and self.mode in lift_modes:
            self.on_ground = False
            self.flown = True
            self.landed_since = None
        drift = self.mode is Px4Mode.OFFBOARD
        gust = self._fault("gust")
        params = self.p.dynamics
        if gust is not None:
            params = dynamics.DynamicsParams(**{**params.__dict__, "gust_m_s": gust.magnitude})
        self._estimate_error(dt)
        dynamics.step(self.state, params, cmd, t, dt, self.on_ground or not self.armed, drift,
                      self.rng)  # fmt: skip
        if self.setpoint_yaw is not None and self.mode is Px4Mode.OFFBOARD:
            self.state.yaw_rad = self.setpoint_yaw
        if not self.on_ground and self.state.pos_ned_m[2] >= -0.02 and cmd[2] >= 0:
            self._touch_down()
        if self.armed and self.on_ground and self.landed_since is not None:
            # PX4: COM_DISARM_LAND after landing, COM_DISARM_PRFLT if it never took off
            limit = self.p.disarm_after_land_s if self.flown else self.p.disarm_preflight_s
            if self.flown:
                limit += self.p.land_detect_s
            if t - self.landed_since > limit:
                self.armed = False
                self.events.append((t, "disarmed on the ground"))
        speed = math.hypot(self.state.vel_ned_m_s[0], self.state.vel_ned_m_s[1])
        self.battery.step(dt, self.armed, speed)
        self._battery_failsafe()

    def _touch_down(self) -> None:
        self.on_ground = True
        self.state.vel_ned_m_s = [0.0, 0.0, 0.0]
        self.landed_since = self.t_s
        if self.mode is Px4Mode.LAND:
            self.events.append((self.t_s, "landed"))

    def _battery_failsafe(self) -> None:
        cs = self.battery.charge_state()
        if cs <= self.battery_action_done or not self.armed:
            return
        self.battery_action_done = cs
        if cs == 2:
            self._status(mavlink.MAV_SEVERITY_WARNING, "Low battery level")
        elif cs == 3 and self.p.battery_failsafe != "none":
            action = Px4Mode.LAND if self.p.battery_failsafe == "land" else Px4Mode.HOLD
            self._set_mode(action, "Critical battery level: failsafe")
        elif cs == 4 and self.p.battery_failsafe != "none":
            self._set_mode(Px4Mode.LAND, "Emergency battery level: landing")

    def _set_mode(self, mode: Px4Mode, reason: str) -> None:
        if mode is Px4Mode.HOLD or (mode is Px4Mode.LAND and self.mode is not Px4Mode.LAND):
            self.hold_point = self.estimated_pos_ned_m()
            if self.on_ground:
                self.hold_point[2] = 0.0
        if mode is Px4Mode.TAKEOFF and self.mode is not Px4Mode.TAKEOFF:
            self.takeoff_since = None
        if mode is not self.mode:
            self.events.append((self.t_s, f"mode {self.mode.name} -> {mode.name}: {reason}"))
            if reason:
                self._status(mavlink.MAV_SEVERITY_INFO, reason[:50])
        self.mode = mode

    def _offboard_signal_ok(self) -> bool:
        return self.t_s - self.last_setpoint_t < 0.5

    # -- incoming --------------------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        """Bytes from the link (a UDP datagram: any number of messages, or part of one)."""
        if self._fault("link_loss"):
            return
        try:
            msgs = self.mav.parse_buffer(data) or []
        except mavlink.MAVError:
            return
        for msg in msgs:
            self._handle(msg)

    def receive_message(self, data: bytes) -> None:
        """One whole packed message (the in-process link sends one at a time): decoded
        without the stream parser's two passes."""
        if self._fault("link_loss"):
            return
        try:
            msg = self.mav.decode(bytearray(data))
        except mavlink.MAVError:
            return
        self._handle(msg)

    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        handler = getattr(self, f"_on_{msg.get_type().lower()}", None)
        if handler is not None:
            try:
                handler(msg)
            except (ValueError, TypeError, OverflowError) as e:  # a malformed message
                self.events.append((self.t_s, f"rejected {msg.get_type()}: {e}"))

    def _for_me(self, msg: mavlink.MAVLink_message) -> bool:
        return getattr(msg, "target_system", 0) in (0, self.p.system_id)

    def _on_command_long(self, msg: mavlink.MAVLink_command_long_message) -> None:
        if not self._for_me(msg):
            return
        result = self._command(
            msg.command,
            [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7],
        )
        self._out(
            self.mav.command_ack_encode(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _on_command_int(self, msg: mavlink.MAVLink_command_int_message) -> None:
        if not self._for_me(msg):
            return
        result = self._command(
            msg.command,
            [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z],
        )
        self._out(
            self.mav.command_ack_encode(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _command(self, cmd: int, p: list[float]) -> int:
        ok, denied = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return ok if self._send_requested(_as_int(p[0])) else mavlink.MAV_RESULT_UNSUPPORTED
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_requested(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return ok
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return ok
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(p[0] > 0.5, _as_int(p[1]) == 21196)
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                return denied
            if not math.isnan(p[6]) and p[6] > 0:
                self.params["MIS_TAKEOFF_ALT"] = p[6] - self.p.home_alt_m
            self._set_mode(Px4Mode.TAKEOFF, "Takeoff")
            return ok
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            if not self.armed:
                return denied
            self._set_mode(Px4Mode.LAND, "Landing")
            return ok
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            mode = Px4Mode.from_main_sub(_as_int(p[1]), _as_int(p[2]))
            if mode is None:
                return mavlink.MAV_RESULT_UNSUPPORTED
            if mode is Px4Mode.OFFBOARD and not self._offboard_signal_ok():
                self._status(
                    mavlink.MAV_SEVERITY_CRITICAL,
                    "Switching to Offboard is currently not available",
                )
                return denied
            self._set_mode(mode, f"mode change to {mode.name}")
            return ok
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _arm(self, arm: bool, force: bool) -> int:
        if not arm:
            if not self.on_ground and not force:
                return mavlink.MAV_RESULT_DENIED
            self.armed = False
            self.events.append((self.t_s, "disarmed"))
            return mavlink.MAV_RESULT_ACCEPTED
        if self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if not force:
            if not self.p.prearm_ok:
                self._status(
                    mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: preflight checks failed"
                )
                return mavlink.MAV_RESULT_DENIED
            if self.mode is Px4Mode.OFFBOARD and not self._offboard_signal_ok():
                self._status(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: no offboard signal")
                return mavlink.MAV_RESULT_DENIED
            if self.battery.charge_state() >= 3:
                self._status(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: battery critical")
                return mavlink.MAV_RESULT_DENIED
        self.armed = True
        self.flown = not self.on_ground
        self.landed_since = self.t_s if self.on_ground else None
        self.battery_action_done = max(1, self.battery.charge_state() - 1)
        self.hold_point = self.estimated_pos_ned_m()
        if self.on_ground:
            self.home_down_m = self.hold_point[2]
        self.events.append((self.t_s, "armed"))
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_set_position_target_local_ned(
        self, msg: mavlink.MAVLink_set_position_target_local_ned_message
    ) -> None:
        if not self._for_me(msg) or msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            return
        mask = msg.type_mask
        velocity_ignored = mask & (8 | 16 | 32) == (8 | 16 | 32)
        if velocity_ignored:  # position setpoints are not used by safenav
            return
        vel = [msg.vx, msg.vy, msg.vz]
        if not all(math.isfinite(v) for v in vel):
            return
        self.setpoint_vel = vel
        self.setpoint_yaw = None if mask & 1024 or not math.isfinite(msg.yaw) else msg.yaw
        self.last_setpoint_t = self.t_s
        if self.landed_since is not None and self.armed and self.mode is Px4Mode.OFFBOARD:
            self.landed_since = self.t_s  # commanded: do not auto-disarm while offboard

    def _on_param_set(self, msg: mavlink.MAVLink_param_set_message) -> None:
        if not self._for_me(msg):
            return
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
        self.params[name] = float(msg.param_value)
        self._param_value(name)

    def _on_param_request_read(self, msg: mavlink.MAVLink_param_request_read_message) -> None:
        if not self._for_me(msg):
            return
        name = msg.param_id.rstrip("\x00")
        if name in self.params:
            self._param_value(name)

    def _on_param_request_list(self, msg: mavlink.MAVLink_param_request_list_message) -> None:
        for name in self.params:
            self._param_value(name)

    def _param_value(self, name: str) -> None:
        names = list(self.params)
        self._out(
            self.mav.param_value_encode(
                name.encode(),
                self.params[name],
                mavlink.MAV_PARAM_TYPE_REAL32,
                len(names),
                names.index(name),
            )
        )

    # -- outgoing --------------------------------------------------------------------------
    def _out(self, msg: mavlink.MAVLink_message) -> None:
        if self._fault("link_loss"):
            return
        self._send(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    def _status(self, severity: int, text: str) -> None:
        self._out(self.mav.statustext_encode(severity, text.encode()[:50]))

    def _every(self, name: str, hz: float) -> bool:
        now = self.t_s
        due = self._due.get(name, 0.0)
        if now + 1e-9 < due:
            return False
        self._due[name] = max(due + 1.0 / hz, now)
        return True

    def _telemetry(self) -> None:
        if self.t_s + 1e-9 < self._next_due:  # no stream is due (most of the 100 Hz ticks)
            return
        self._streams()
        self._next_due = min(self._due.values())

    def _streams(self) -> None:
        """Send each stream that is due; `_every` moves its next time on."""
        if self._every("heartbeat", 1.0):
            self._heartbeat()
        dropout = self._fault("telemetry_dropout") is not None
        if self._every("position", self.p.position_hz) and not dropout:
            self._local_position()
        if self._every("attitude", self.p.attitude_hz):
            self._attitude()
        if self._every("global", self.p.global_hz) and not dropout:
            self._global_position()
        if self._every("slow", self.p.slow_hz):
            self._sys_status()
            self._battery_status()
            self._extended_sys_state()
            self._gps_raw()
        if self._every("home", 0.5):
            self._home_position()
        if self.p.rangefinder_hz > 0 and self._every("range", self.p.rangefinder_hz):
            self._distance_sensor()

    def _distance_sensor(self) -> None:
        height_cm = max(0, min(65535, int(round(-self.state.pos_ned_m[2] * 100))))
        self._out(
            self.mav.distance_sensor_encode(
                self._time_boot_ms(),
                1,
                10000,
                height_cm,
                mavlink.MAV_DISTANCE_SENSOR_LASER,
                0,
                mavlink.MAV_SENSOR_ROTATION_PITCH_270,
                0,
            )
        )

    def _time_boot_ms(self) -> int:
        return int(self.t_s * 1000) & 0xFFFFFFFF

    def _heartbeat(self) -> None:
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self._out(
            self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_PX4,
                base,
                self.mode.custom_mode,
                status,
            )
        )

    def _noisy(self, x: float, std: float) -> float:
        return x + self.rng.gauss(0.0, std) if std > 0 else x

    def _position_noise(self) -> float:
        burst = self._fault("gps_noise")
        return self.p.position_noise_m + (burst.magnitude if burst else 0.0)

    def _local_position(self) -> None:
        s, pn, vn = self.state, self._position_noise(), self.p.velocity_noise_m_s
        pos = [self._noisy(x, pn) for x in self.estimated_pos_ned_m()]
        vel = [self._noisy(v, vn) for v in s.estimated_vel_ned_m_s]
        if self._fault("nan_telemetry"):  # a broken estimator upstream
            pos = [math.nan] * 3
        self._out(self.mav.local_position_ned_encode(self._time_boot_ms(), *pos, *vel))

    def lat_lon(self) -> tuple[float, float]:
        n, e, _ = self.estimated_pos_ned_m()
        lat = self.p.home_lat_deg + math.degrees(n / EARTH_RADIUS_M)
        lon = self.p.home_lon_deg + math.degrees(
            e / (EARTH_RADIUS_M * math.cos(math.radians(self.p.home_lat_deg)))
        )
        return lat, lon

    def _global_position(self) -> None:
        lat, lon = self.lat_lon()
        s = self.state
        down = self.estimated_pos_ned_m()[2]
        alt = self.p.home_alt_m - down
        hdg = int((math.degrees(s.yaw_rad) % 360) * 100)
        self._out(
            self.mav.global_position_int_encode(
                self._time_boot_ms(),
                int(lat * 1e7),
                int(lon * 1e7),
                int(alt * 1000),
                int(-down * 1000),
                *(int(v * 100) for v in s.estimated_vel_ned_m_s),
                hdg,
            )
        )

    def _attitude(self) -> None:
        s = self.state
        pitch = -0.05 * s.vel_ned_m_s[0]
        roll = 0.05 * s.vel_ned_m_s[1]
        self._out(self.mav.attitude_encode(self._time_boot_ms(), roll, pitch, s.yaw_rad, 0, 0, 0))

    def _sys_status(self) -> None:
        health = SENSORS if self.p.prearm_ok else SENSORS & ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        b = self.battery
        self._out(
            self.mav.sys_status_encode(
                SENSORS,
                SENSORS,
                health,
                250,
                int(b.voltage_v * 1000),
                int(b.current_a * 100),
                int(self._battery_percent()),
                0,
                0,
                0,
                0,
                0,
                0,
            )
        )

    def _battery_percent(self) -> float:
        noise = self._fault("battery_noise")
        std = self.p.battery.noise_percent + (noise.magnitude if noise else 0.0)
        return max(0.0, min(100.0, round(self._noisy(self.battery.percent, std))))

    def _battery_status(self) -> None:
        b = self.battery
        cell_mv = int(b.voltage_v / b.p.cells * 1000)
        volts = [cell_mv] * b.p.cells + [UINT16_MAX] * (10 - b.p.cells)
        self._out(
            self.mav.battery_status_encode(
                0,
                mavlink.MAV_BATTERY_FUNCTION_ALL,
                mavlink.MAV_BATTERY_TYPE_LIPO,
                2500,
                volts,
                int(b.current_a * 100),
                int(b.consumed_mah),
                -1,
                int(self._battery_percent()),
                0,
                b.charge_state(),
            )
        )

    def _detected_landed(self) -> bool:
        if not self.on_ground:
            return False
        if not self.flown or self.landed_since is None:
            return True
        return self.t_s - self.landed_since >= self.p.land_detect_s

    def _extended_sys_state(self) -> None:
        if self._detected_landed():
            landed = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif self.on_ground:
            landed = mavlink.MAV_LANDED_STATE_LANDING  # touched down, not yet detected
        elif self.mode is Px4Mode.TAKEOFF:
            landed = mavlink.MAV_LANDED_STATE_TAKEOFF
        elif self.mode is Px4Mode.LAND:
            landed = mavlink.MAV_LANDED_STATE_LANDING
        else:
            landed = mavlink.MAV_LANDED_STATE_IN_AIR
        self._out(self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, landed))

    def _gps_raw(self) -> None:
        lat, lon = self.lat_lon()
        alt = self.p.home_alt_m - self.state.pos_ned_m[2]
        self._out(
            self.mav.gps_raw_int_encode(
                int(self.t_s * 1e6),
                mavlink.GPS_FIX_TYPE_3D_FIX,
                int(lat * 1e7),
                int(lon * 1e7),
                int(alt * 1000),
                80,
                120,
                0,
                0,
                12,
            )
        )

    def _home_position(self) -> None:
        self._out(
            self.mav.home_position_encode(
                int(self.p.home_lat_deg * 1e7),
                int(self.p.home_lon_deg * 1e7),
                int(self.p.home_alt_m * 1000),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
            )
        )

    def _send_requested(self, msg_id: int) -> bool:
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (
                mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            )
            self._out(
                self.mav.autopilot_version_encode(
                    caps,
                    0x010F00FF,
                    0,
                    0,
                    0,
                    [0] * 8,
                    [0] * 8,
                    [0] * 8,
                    0x26AC,
                    0x0011,
                    self.p.system_id,
                )
            )
            return True
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            self._home_position()
            return True
        senders: dict[int, Callable[[], None]] = {
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw,
        }
        fn = senders.get(msg_id)
        if fn is None:
            return False
        fn()
        return True


def _as_int(x: float) -> int:
    """A MAVLink float parameter as an int (NaN, the 'unset' value, reads 0)."""
    return int(x) if math.isfinite(x) else 0
