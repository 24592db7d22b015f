"""The full agent against real PX4 SITL (SIH), judged on PX4's ground truth.

`fly_px4` starts PX4 through its launcher (`../shared/px4-sitl/run-px4-sih`) on a free
instance with the scenario's battery as PX4 parameters, listens to SIH's ground truth
(HIL_STATE_QUATERNION on UDP 19410+i), renders the scenario camera from that truth (so the
agent sees PX4's position error, as a real camera would), flies the real agent through real
MAVSDK in real time, and records the truth as the record's `true_*` columns (the same names
as the lockstep simulator's), so the report judges the rules on it. PX4 is stopped on every
exit path; its ULog stays under `<out>/px4/log/`.

Frames: PX4's local NED origin is where its estimator started, the vehicle's boot position;
the scenario's start must be (0, 0) there. Truth positions are PX4's true lat/lon/alt
relative to the first truth sample (the vehicle standing at boot), flat-earth (errors of
millimetres over a scenario's tens of metres).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import signal
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agent.estimation import PX4_TELEMETRY_STD
from agent.mapping.camera_model import Pose

EARTH_RADIUS_M = 6_378_137.0


def default_launcher() -> Path:
    """SAFENAV_PX4_LAUNCHER, or the shared build beside the repository."""
    root = Path(__file__).resolve().parents[1]
    env = os.environ.get("SAFENAV_PX4_LAUNCHER")
    return Path(env) if env else root.parent / "shared" / "px4-sitl" / "run-px4-sih"


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def free_instance(first: int = 0) -> int:
    """A PX4 instance (0-9) whose MAVSDK and ground-truth ports nobody is bound to."""
    for i in range(first, 10):
        if _udp_free(14540 + i) and _udp_free(19410 + i):
            return i
    raise RuntimeError("no free PX4 SITL instance (UDP 14540-14549 / 19410-19419 all taken)")


# EKF2's IMU noise set to what SIH's simulated IMU has in flight. PX4's defaults
# (EKF2_ACC_NOISE 0.35 m/s^2, EKF2_GYR_NOISE 0.015 rad/s) are for a real IMU; SIH adds
# 0.2 / 1.3 / 1.5 m/s^2 and 0.08 / 0.07 / 0.04 rad/s of white noise per axis once armed
# (measured from the ULog's sensor_accel / sensor_gyro, 2026-12-20). With the defaults EKF2
# trusts its IMU prediction over the GNSS velocity (which is within 0.06 m/s of SIH's truth):
# innovations of 0.5 m/s persisted for seconds in a hover, and since PX4 holds its estimate
# still, the truth wandered. Over a legs flight (bench/px4_legs.py) PX4's velocity was
# 0.24-0.27 m/s RMS off the truth per axis (6 flights); with these (ACC at PX4's maximum)
# 0.114-0.115 (3 flights). docs/BENCHMARKS.md, "Real PX4 SITL beside lockstep".
SIH_EKF2_PARAMS = {"EKF2_ACC_NOISE": "1.0", "EKF2_GYR_NOISE": "0.08"}


def battery_params(low_battery: bool) -> dict[str, str]:
    """PX4 parameters for the run: PX4's own low-battery failsafe only warns (the agent's
    switch is what is tested); SIH's battery starts full and drains over SIM_BAT_DRAIN
    seconds of armed time, held at SIM_BAT_MIN_PCT. The low-battery case holds it at
    `PX4_HELD_PERCENT` (91 %, just above the agent's 90 %) until a `BatteryDrop` lowers the
    floor midway; then it drains on at 0.29 %/s (measured: 91 % -> 90 % 1-2 s after the
    drop, then 1 % every 2.6-3.4 s)."""
    p = {"COM_LOW_BAT_ACT": "0", **SIH_EKF2_PARAMS}
    if low_battery:
        p.update(SIM_BAT_DRAIN="340", SIM_BAT_MIN_PCT=f"{PX4_HELD_PERCENT:g}")
    else:
        p.update(SIM_BAT_DRAIN="600", SIM_BAT_MIN_PCT="90")
    return p


# SIH's battery cannot start at the scenario's 42 % and cross 30 % slowly: a linear drain from
# 100 % that crosses 30 % midway is so steep that the agent's energy check (correctly) lands
# short. The low-battery PX4 case therefore moves the agent's threshold to 90 % (with a 200 s
# drain, 0.25 %/s, the paper flight with its stop landed short: "91 s to the goal, 85 s of
# battery left").
PX4_LOW_BATTERY_PERCENT = 90.0
PX4_HELD_PERCENT = 91.0
# Where the battery drops, as progress from start to goal. A time after boot put the switch
# wherever the flight happened to be (PX4's boot, health and take-off times vary by seconds):
# in the paper scenario it came at the hedge gap, where the low-battery buffer plus PX4's
# position margin (2 m + 1.5 m each side) leaves 1.4 m of the 8.4 m gap, which the mapping
# error closed; that flight wandered 230 s, broke R2 by up to 2 m and landed short
# (2026-12-17, docs/BENCHMARKS.md). The switch through the gap is flown in lockstep.
PX4_DROP_PROGRESS = 0.5


@dataclass
class BatteryDrop:
    """Lowers SIH's battery floor (SIM_BAT_MIN_PCT, which PX4 reads on the fly) through the
    ground-station link (UDP 18570+i) when the true position first passes `progress` of the
    way from `start_ne_m` to `goal_ne_m`: the battery then crosses the agent's threshold at
    the same place in every flight."""

    gcs_port: int
    start_ne_m: tuple[float, float]
    goal_ne_m: tuple[float, float]
    progress: float = PX4_DROP_PROGRESS
    floor_percent: float = 50.0
    # PX4 takes a PARAM_SET only addressed to its own system id, 1 + instance in SITL (a
    # drop sent to system 1 was ignored by instance 1 in CI): the truth tap's source system
    target_system: int = 1
    t_s: float | None = None  # time.monotonic() of the drop
    at_ne_m: tuple[float, float] | None = None

    def progress_of(self, north_m: float, east_m: float) -> float:
        (sn, se), (gn, ge) = self.start_ne_m, self.goal_ne_m
        dn, de = gn - sn, ge - se
        return ((north_m - sn) * dn + (east_m - se) * de) / max(dn * dn + de * de, 1e-9)

    def check(self, s: TruthSample) -> None:
        if self.t_s is not None or self.progress_of(*s.ned_m[:2]) < self.progress:
            return
        from pymavlink import mavutil

        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.gcs_port}", source_system=255)
        real32 = mavutil.mavlink.MAV_PARAM_TYPE_REAL32
        try:
            for _ in range(3):  # UDP: the same value thrice, harmless if PX4 got it once
                conn.mav.param_set_send(
                    self.target_system, 1, b"SIM_BAT_MIN_PCT", self.floor_percent, real32
                )
        finally:
            conn.close()
        self.t_s, self.at_ne_m = s.t_s, (s.ned_m[0], s.ned_m[1])


# Measured on this PX4 SITL build flying the paper scenario (2026-12-16, two flights, EKF2 defaults,
# docs/BENCHMARKS.md "Real PX4"): true ground speed over PX4's estimate at cruise p99 1.28 and
# 1.30; true position from the agent's estimate in the air p90 1.04-1.09 m, max 1.47 and
# 1.53 m (a CI flight with the p90 as its margin came 0.13 m inside R2's 1 m: the margin is
# the maximum). The PX4 runs fly with these as the vehicle's error margins
# (`vehicle.speed_error_fraction`, `vehicle.position_error_m`): the shield's cap and the
# planner's buffer grow by them. With EKF2 set for SIH (SIH_EKF2_PARAMS; 6 paper flights,
# 2026-12-20) the position error's max was 0.37-0.66 m and the speed ratio's p99 1.15-1.35
# (R1 held in all six): the position margin is conservative now, the speed margin not;
# both are kept.
PX4_SPEED_ERROR_FRACTION = 0.30
PX4_POSITION_ERROR_M = 1.5


def px4_rules_file(rules_file: Path) -> Path:
    """The PX4 SIH variant of a rules file where one lies beside it (`rules.yaml` ->
    `rules-px4-sih.yaml`: the same rules with `stopped` at PX4 SIH's measured hover speed,
    config/rules-px4-sih.yaml says why), else the file itself."""
    rules_file = Path(rules_file)
    variant = rules_file.with_name(f"{rules_file.stem}-px4-sih{rules_file.suffix}")
    return variant if variant.is_file() else rules_file


def rules_file_for(rules_file: Path, vehicle: str | None, px4: bool = False) -> Path:
    """The rules file a flight is judged by: on real PX4 SIH (`px4`) or the vehicle fitted
    to it (`px4_fit`), `px4_rules_file`; else `rules_file` itself."""
    return px4_rules_file(rules_file) if px4 or vehicle == "px4_fit" else Path(rules_file)


def px4_agent_config(cfg: Any) -> Any:
    """The agent's vehicle settings for PX4 (real SITL, or our vehicle fitted to it): the
    measured error margins, no disturbance observer, PX4's estimator weighting."""
    return cfg.model_copy(
        update={
            "vehicle": cfg.vehicle.model_copy(
                update={
                    "speed_error_fraction": max(
                        cfg.vehicle.speed_error_fraction, PX4_SPEED_ERROR_FRACTION
                    ),
                    "position_error_m": max(cfg.vehicle.position_error_m, PX4_POSITION_ERROR_M),
                    # PX4's velocity loop rejects wind itself (integral action; SIH has no
                    # wind): the disturbance observer would only chase the mismatch between
                    # PX4's response and its first-order model, and push commands to the cap
                    # (a CI flight broke R1 by 0.06 km/h with it)
                    "velocity_response_tau_s": 0.0,
                    # PX4's smooth but self-inconsistent EKF2 output (estimation.py)
                    "telemetry_position_std_m": PX4_TELEMETRY_STD[0],
                    "telemetry_velocity_std_m_s": PX4_TELEMETRY_STD[1],
                }
            ),
        }
    )


class Px4Process:
    """PX4 SITL SIH through its launcher, until `stop()` (idempotent, kills its group)."""

    def __init__(self, launcher: Path, instance: int, workdir: Path, params: dict[str, str]):
        self.instance = instance
        self.workdir = workdir
        workdir.mkdir(parents=True, exist_ok=True)
        self.log_file = workdir / "px4-console.log"
        self._log = open(self.log_file, "w", encoding="utf-8")  # noqa: SIM115
        args = [str(launcher), "-i", str(instance), "-w", str(workdir)]
        args += [f"{k}={v}" for k, v in params.items()]
        self.proc = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.ready = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()
            if "Ready for takeoff" in line:
                self.ready.set()

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        if not self.ready.wait(timeout_s):
            self.stop()
            tail = self.log_file.read_text(errors="replace").splitlines()[-15:]
            raise RuntimeError("PX4 SITL did not become ready:\n" + "\n".join(tail))

    def stop(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._reader.join(2)
        self._log.close()


@dataclass
class TruthSample:
    t_s: float  # time.monotonic() on arrival (the agent's loop clock)
    ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    yaw_rad: float


@dataclass
class TruthTap:
    """SIH's ground truth, in PX4's local frame, from a listener thread."""

    port: int
    latest: TruthSample | None = None
    samples: int = 0
    origin: tuple[float, float, float] | None = None  # lat, lon (deg), alt (m)
    system_id: int | None = None  # PX4's MAVLink system id (1 + instance in SITL)
    on_sample: Any = None  # called with each TruthSample on the listener thread
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> TruthTap:
        from pymavlink import mavutil

        self._conn = mavutil.mavlink_connection(f"udpin:0.0.0.0:{self.port}", source_system=250)
        self._thread = threading.Thread(target=self._run, daemon=True, name="px4-truth")
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self._conn.recv_match(type="HIL_STATE_QUATERNION", blocking=True, timeout=0.5)
            if m is None:
                continue
            lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3
            if self.origin is None:
                self.origin = (lat, lon, alt)
                self.system_id = int(m.get_srcSystem())
            lat0, lon0, alt0 = self.origin
            n = math.radians(lat - lat0) * EARTH_RADIUS_M
            e = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
            w, x, y, z = m.attitude_quaternion
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            vel = (m.vx * 0.01, m.vy * 0.01, m.vz * 0.01)
            self.latest = TruthSample(time.monotonic(), (n, e, -(alt - alt0)), vel, yaw)
            self.samples += 1
            if self.on_sample is not None:
                self.on_sample(self.latest)

    def wait(self, timeout_s: float = 20.0) -> None:
        t_end = time.monotonic() + timeout_s
        while self.latest is None:
            if time.monotonic() > t_end:
                raise RuntimeError(f"no SIH ground truth on UDP {self.port}")
            time.sleep(0.05)

    def state(self) -> tuple[float, float, float, float, float, float]:
        s = self.latest
        if s is None:
            return (math.nan,) * 6
        return (*s.ned_m, *s.vel_ned_m_s)

    def pose(self) -> Pose | None:
        s = self.latest
        return None if s is None else Pose(*s.ned_m, s.yaw_rad)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2)
        with contextlib.suppress(Exception):
            self._conn.close()


@contextlib.contextmanager
def px4_with_truth(
    launcher: Path | None = None, first_instance: int = 4, ekf2_for_sih: bool = True
) -> Iterator[tuple[int, TruthTap]]:
    """PX4 SITL SIH (PX4's own low-battery failsafe off; EKF2 set for SIH's IMU unless
    `ekf2_for_sih` is False, PX4's defaults) on a free instance with its ground-truth tap
    listening, both stopped on exit: (instance, tap). For the recorders in bench/."""
    instance = free_instance(first_instance)
    params = {"COM_LOW_BAT_ACT": "0", **(SIH_EKF2_PARAMS if ekf2_for_sih else {})}
    with tempfile.TemporaryDirectory() as work:
        px4 = Px4Process(launcher or default_launcher(), instance, Path(work) / "px4", params)
        truth = TruthTap(19410 + instance)
        try:
            px4.wait_ready()
            truth.start().wait()
            yield instance, truth
        finally:
            truth.close()
            px4.stop()


@dataclass
class Recording:
    """What a recorder saw: PX4's reported states and SIH's truth, each row (t_s, north,
    east, down m, north, east, down m/s), both on the event loop's clock."""

    vehicle: Any  # agent.vehicle.MavsdkVehicle
    states: list[tuple[float, ...]] = field(default_factory=list)
    truths: list[tuple[float, ...]] = field(default_factory=list)


@contextlib.asynccontextmanager
async def recording(instance: int, truth: TruthTap) -> AsyncIterator[Recording]:
    """MAVSDK connected to PX4 `instance` as the agent connects, recording every state PX4
    reports and every truth sample until exit, when the taps stop and the link closes. For
    the recorders in bench/ (px4_legs, px4_telemetry, px4_hover)."""
    from agent.vehicle import MavsdkVehicle

    vehicle = MavsdkVehicle(f"udpin://0.0.0.0:{14540 + instance}", connect_timeout_s=30)
    await vehicle.connect()
    rec = Recording(vehicle)
    offset = time.monotonic() - asyncio.get_running_loop().time()

    def on_truth(s: TruthSample) -> None:
        rec.truths.append((s.t_s - offset, *s.ned_m, *s.vel_ned_m_s))

    async def tap() -> None:
        async for s in vehicle.states():
            rec.states.append(
                (s.t_s, s.north_m, s.east_m, s.down_m, s.north_m_s, s.east_m_s, s.down_m_s)
            )

    truth.on_sample = on_truth
    task = asyncio.create_task(tap())
    try:
        yield rec
    finally:
        task.cancel()
        truth.on_sample = None
        await vehicle.close()


def fly_px4(
    sc: Any,
    cfg: Any,
    rules: Any,
    launcher: Path,
    out: Path,
    seed: int | None = None,
    low_battery: bool = True,
) -> Any:
    """Fly `sc` with the real agent on real PX4 SITL SIH; the record in `out`, PX4's work
    folder (ULog under log/) in `out/px4`. Returns the agent's Outcome."""
    from agent.rules import RuleSet

    from .agent_sim import fit_map
    from .camera_stream import SimCamera
    from .world import Scene, TruthView

    assert isinstance(rules, RuleSet)
    if tuple(sc.start_ne_m) != (0.0, 0.0):
        raise ValueError(
            f"scenario {sc.name}: start {sc.start_ne_m} must be (0, 0), PX4's boot position"
        )
    if not launcher.exists():
        raise FileNotFoundError(f"no PX4 SITL launcher at {launcher}")
    seed = sc.seed if seed is None else seed
    scene = Scene(sc, seed=seed)
    i = free_instance()
    cfg = fit_map(cfg, sc)
    modes = cfg.modes
    if low_battery:
        modes = modes.model_copy(update={"low_battery_percent": PX4_LOW_BATTERY_PERCENT})
    cfg = px4_agent_config(cfg.model_copy(update={"modes": modes}))
    cfg = cfg.model_copy(
        update={
            "vehicle": cfg.vehicle.model_copy(
                update={"connection_url": f"udpin://0.0.0.0:{14540 + i}"}
            )
        }
    )
    params = battery_params(low_battery)
    px4 = Px4Process(launcher, i, out / "px4", params)
    tap = TruthTap(19410 + i)
    drop = (
        BatteryDrop(18570 + i, tuple(sc.start_ne_m), tuple(sc.goal_ne_m)) if low_battery else None
    )
    if drop is not None:
        tap.on_sample = drop.check
    try:
        tap.start()
        px4.wait_ready()
        tap.wait()
        if drop is not None:
            drop.target_system = tap.system_id or 1 + i
        camera = SimCamera(scene, cfg.camera, tap.pose, None, seed=seed)
        meta: dict[str, Any] = {
            "scenario": sc.name,
            "seed": seed,
            "simulated": True,
            "px4": {
                "instance": i,
                "launcher": str(launcher),
                "low_battery_case": low_battery,
                "agent_low_battery_percent": modes.low_battery_percent,
                "battery_drop_progress": None if drop is None else drop.progress,
                "speed_error_fraction": cfg.vehicle.speed_error_fraction,
                "position_error_m": cfg.vehicle.position_error_m,
                "truth": "SIH HIL_STATE_QUATERNION",
                "params": params,
            },
            "start_ne_m": sc.start_ne_m,
            "truth": {
                "trees": [(t.north_m, t.east_m, t.radius_m) for t in scene.trees],
                "stop_signs": [(s.ne_m[0], s.ne_m[1]) for s in sc.stop_signs],
            },
        }
        return asyncio.run(_fly(cfg, rules, sc, camera, scene, tap, out, meta, TruthView))
    finally:
        tap.close()
        px4.stop()


async def _fly(
    cfg: Any,
    rules: Any,
    sc: Any,
    camera: Any,
    scene: Any,
    tap: TruthTap,
    out: Path,
    meta: dict[str, Any],
    truth_view: Any,
) -> Any:
    from agent.runtime import Agent, RuntimeOptions
    from agent.service import make_segmenter
    from agent.vehicle import MavsdkVehicle

    from .agent_sim import ScoredSegmenter, SimFrameFeed, write_perception

    vehicle = MavsdkVehicle(cfg.vehicle.connection_url, connect_timeout_s=60)
    await vehicle.connect()
    scored = ScoredSegmenter(make_segmenter(cfg), camera)
    scored.warm_up()  # before the agent's own warm-up (`Agent`): nothing compiles aloft
    agent = Agent(
        cfg,
        rules,
        vehicle,
        SimFrameFeed(camera),
        scored,
        sc.goal_ne_m,
        record_dir=out,
        options=RuntimeOptions(offload=True),
        truth=truth_view(scene),
        true_state=tap.state,
        meta=meta,
    )
    async with agent:
        try:
            return await agent.run()
        except asyncio.CancelledError:
            agent.outcome.reason = "stopped"
            await agent.pilot.safe_hold("stopped")
            return agent.outcome
        finally:
            write_perception(out, agent, scene, scored, rules)
            scored.close()
