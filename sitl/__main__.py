"""`python -m sitl vehicle|run|camera|lockstep|frames`: the simulated PX4 vehicle (UDP, as
PX4 SITL), its camera, lockstep flights, labelled frames."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
from collections.abc import Callable

from agent.mapping.camera_model import Pose

from .battery import BatteryParams
from .mjpeg import MjpegServer
from .px4 import Fault, SimParams
from .udp import DEFAULT_LISTEN, DEFAULT_SEND_TO, UdpVehicle


def _addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return (host or "127.0.0.1", int(port))


def _scenario_params(scenario: str | None, base: SimParams) -> SimParams:
    """Wind, battery and vehicle faults of a scenario applied to the vehicle's parameters."""
    if scenario is None:
        return base
    from .dynamics import DynamicsParams
    from .scenario import AGENT_SIDE_FAULTS, load_scenario, scenario_path

    sc = load_scenario(scenario_path(scenario))
    base.dynamics = DynamicsParams(
        wind_north_m_s=sc.wind.north_m_s,
        wind_east_m_s=sc.wind.east_m_s,
        gust_m_s=sc.wind.gust_m_s,
        gust_period_s=sc.wind.gust_period_s,
    )
    base.battery = BatteryParams(
        start_percent=sc.battery.start_percent,
        drain_factor=sc.battery.drain_factor,
        noise_percent=sc.battery.noise_percent,
    )
    base.faults += [
        Fault(f.kind, f.start_s, f.duration_s, f.magnitude)
        for f in sc.faults
        if f.kind not in AGENT_SIDE_FAULTS
    ]
    return base


def _camera(
    scenario: str,
    config: str,
    port: int,
    fps: float,
    pose: Callable[[], Pose | None],
    clock: Callable[[], float] | None,
) -> MjpegServer:
    from agent.config import load_config

    from .camera_stream import SimCamera
    from .scenario import load_scenario, scenario_path
    from .world import Scene

    cfg = load_config(config)
    scene = Scene(load_scenario(scenario_path(scenario)))
    cam = SimCamera(scene, cfg.camera, pose, clock)
    cam.warm_up()  # compiled before it serves: the first frame must not stall the vehicle
    server = MjpegServer(cam.next_frame, port=port, fps=fps).start()
    print(f"simulated camera ({scene.scenario.name}): {server.url}", flush=True)
    return server


def _run_frames(args: argparse.Namespace) -> None:
    from pathlib import Path

    from agent.config import load_config
    from agent.evaluation.campaign import parse_seeds

    from .frames import write_frames
    from .scenario import load_scenario, scenario_path

    sc = load_scenario(scenario_path(args.scenario))
    cfg = load_config(args.config)
    n = write_frames(sc, cfg.camera, parse_seeds(args.seeds), args.per_seed, Path(args.out))
    print(f"{n} labelled frames in {args.out} (frames/, labels/, labels/names.txt)")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m sitl", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    cam = sub.add_parser("camera", help="render a scenario from a MAVLink pose as MJPEG")
    cam.add_argument("--scenario", default="paper")
    cam.add_argument(
        "--mavlink",
        default="udpin://0.0.0.0:14550",
        help="MAVLink stream with LOCAL_POSITION_NED and ATTITUDE (e.g. PX4 SITL)",
    )
    cam.add_argument("--config", default="config/agent.yaml", help="the agent's camera settings")
    cam.add_argument("--port", type=int, default=8554)
    cam.add_argument("--fps", type=float, default=10.0)
    ls = sub.add_parser("lockstep", help="fly a scenario in lockstep and print a summary")
    ls.add_argument("--scenario", default="paper")
    ls.add_argument("--config", default="config/agent.yaml")
    ls.add_argument("--seed", type=int, default=None)
    ls.add_argument(
        "--prior-map",
        action="store_true",
        help="plan and screen the route on the scene's true map first",
    )
    fr = sub.add_parser("frames", help="labelled frames of the ray-cast renderer")
    fr.add_argument("--scenario", default="paper")
    fr.add_argument("--config", default="config/agent.yaml", help="the agent's camera settings")
    fr.add_argument("--seeds", default="1000-1019", help="scene seeds, e.g. 1000-1019")
    fr.add_argument("--per-seed", type=int, default=6)
    fr.add_argument("--out", required=True)
    run = sub.add_parser("run", help="simulated vehicle and camera for `safenav run`")
    run.add_argument("--scenario", default="paper")
    run.add_argument("--config", default="config/agent.yaml")
    run.add_argument("--listen", type=_addr, default=DEFAULT_LISTEN)
    run.add_argument("--send-to", type=_addr, default=DEFAULT_SEND_TO)
    run.add_argument("--camera-port", type=int, default=8554)
    run.add_argument("--fps", type=float, default=10.0)
    run.add_argument(
        "--events-log",
        default=None,
        help="append the simulated PX4's events (mode changes, landing) to this file as they "
        "happen, one 't_s<TAB>text' line each (what tests judge the vehicle on)",
    )
    v = sub.add_parser("vehicle", help="simulated PX4 vehicle on UDP")
    v.add_argument(
        "--listen",
        type=_addr,
        default=DEFAULT_LISTEN,
        help="address to receive MAVLink on (default 127.0.0.1:14580)",
    )
    v.add_argument(
        "--send-to",
        type=_addr,
        default=DEFAULT_SEND_TO,
        help="where MAVSDK listens (default 127.0.0.1:14540)",
    )
    v.add_argument("--battery-start", type=float, default=100.0, help="start level, percent")
    v.add_argument("--battery-drain", type=float, default=1.0, help="drain factor")
    v.add_argument("--battery-failsafe", choices=["hold", "land", "none"], default="hold")
    v.add_argument("--position-noise", type=float, default=0.02, help="std, m")
    v.add_argument("--seed", type=int, default=0)
    v.add_argument("--scenario", default=None, help="take wind, battery and faults from it")
    v.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND:START:DURATION[:MAG]",
        help="e.g. link_loss:30:3 or gps_noise:20:5:1.5 (repeatable)",
    )
    args = ap.parse_args(argv)
    if args.cmd == "camera":
        _run_camera(args)
        return
    if args.cmd == "run":
        _run_all(args)
        return
    if args.cmd == "lockstep":
        _run_lockstep(args)
        return
    if args.cmd == "frames":
        _run_frames(args)
        return
    faults = []
    for f in args.fault:
        kind, start, dur, *mag = f.split(":")
        faults.append(Fault(kind, float(start), float(dur), float(mag[0]) if mag else 0.0))
    params = SimParams(
        position_noise_m=args.position_noise,
        seed=args.seed,
        battery_failsafe=args.battery_failsafe,
        faults=faults,
        battery=BatteryParams(start_percent=args.battery_start, drain_factor=args.battery_drain),
    )
    params = _scenario_params(args.scenario, params)
    print(
        f"simulated PX4 vehicle: listening on {args.listen[0]}:{args.listen[1]}, "
        f"sending to {args.send_to[0]}:{args.send_to[1]}",
        flush=True,
    )
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(UdpVehicle(params, args.listen, args.send_to).run())


def _run_lockstep(args: argparse.Namespace) -> None:
    import json
    import math

    from agent.config import load_config
    from agent.logs import configure_logging
    from agent.rules import load_rules

    from .lockstep_flight import fly_scenario
    from .scenario import load_scenario, scenario_path

    configure_logging("warning")
    cfg = load_config(args.config)
    rules = load_rules(cfg.rules_file)
    sc = load_scenario(scenario_path(args.scenario))
    r = fly_scenario(sc, cfg, rules, seed=args.seed, prior_map=args.prior_map)
    summary = {
        "scenario": sc.name,
        "route": "planned and screened on the true map" if args.prior_map else "straight line",
        "goal_reached": r.reached_goal,
        "simulated_s": round(r.sim_s, 2),
        "wall_s": round(r.wall_s, 2),
        "speedup": round(r.speedup, 1),
        "frames": r.frames,
        "min_true_dist_o_m": round(min(r.true_dist_o_m), 3) if r.true_dist_o_m else None,
        "rules_normal_mode": {k: (v if math.isfinite(v) else str(v)) for k, v in r.rules.items()},
        "candidates": [[c.note, c.classification] for c in r.screening.candidates]
        if r.screening
        else [],
    }
    print(json.dumps(summary, indent=2))


def _run_camera(args: argparse.Namespace) -> None:
    import time

    from .camera_stream import MavlinkPose

    pose = MavlinkPose(args.mavlink)
    server = _camera(args.scenario, args.config, args.port, args.fps, pose, None)
    with contextlib.suppress(KeyboardInterrupt):
        while True:
            time.sleep(1)
    server.stop()
    pose.close()


def _run_all(args: argparse.Namespace) -> None:
    params = _scenario_params(args.scenario, SimParams())
    vehicle = UdpVehicle(params, args.listen, args.send_to)

    def pose() -> Pose | None:
        sim = vehicle.sim
        if sim is None:
            return None
        n, e, d = sim.state.pos_ned_m
        return Pose(n, e, d, sim.state.yaw_rad)

    def sim_time() -> float:
        return vehicle.sim.t_s if vehicle.sim is not None else 0.0

    server = _camera(args.scenario, args.config, args.camera_port, args.fps, pose, sim_time)
    print(
        f"simulated PX4 vehicle: listening on {args.listen[0]}:{args.listen[1]}, "
        f"sending to {args.send_to[0]}:{args.send_to[1]}",
        flush=True,
    )
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(_serve(vehicle, args.events_log))
    server.stop()


async def _serve(vehicle: UdpVehicle, events_log: str | None) -> None:
    """Run the vehicle; with `events_log`, write its events out as they happen."""
    task = asyncio.create_task(vehicle.run())
    if events_log is None:
        await task
        return
    written = 0
    with open(events_log, "a", encoding="utf-8") as f:
        while not task.done():
            await asyncio.wait({task}, timeout=0.1)
            events = vehicle.sim.events if vehicle.sim is not None else []
            for t, text in events[written:]:
                f.write(f"{t:.3f}\t{text}\n")
            written = len(events)
            f.flush()
    await task


if __name__ == "__main__":
    main()
