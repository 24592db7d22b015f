"""The full agent in real time against the simulator in its own process: the simulated PX4
on UDP (MAVLink, as PX4 SITL) with its MJPEG camera, and the agent through real MAVSDK and
OpenCV, exactly as `safenav run` flies PX4 SITL."""

from __future__ import annotations

import asyncio
import socket
import subprocess
from pathlib import Path

from agent.config import AgentConfig
from agent.rules import RuleSet
from agent.runtime import Outcome

from .processes import free_udp_port, spawn_sitl
from .scenario import Scenario


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def spawn_sim(
    scenario_arg: str, config_file: str = "config/agent.yaml", events_log: str | None = None
) -> tuple[subprocess.Popen[str], int, int]:
    """`python -m sitl run` (simulated PX4 + MJPEG camera) on free ports: (process, the
    UDP port MAVSDK must listen on, the camera's HTTP port); `events_log`: where the
    simulated PX4 writes its events."""
    p_in, p_out, p_cam = free_udp_port(), free_udp_port(), free_tcp_port()
    extra = ["--events-log", events_log] if events_log else []
    proc = spawn_sitl(
        "run",
        "--scenario",
        scenario_arg,
        "--config",
        config_file,
        "--listen",
        f"127.0.0.1:{p_in}",
        "--send-to",
        f"127.0.0.1:{p_out}",
        "--camera-port",
        str(p_cam),
        *extra,
        quiet=True,
    )
    return proc, p_out, p_cam


def fly_realtime(
    sc: Scenario,
    cfg: AgentConfig,
    rules: RuleSet,
    record_dir: Path,
    scenario_arg: str,
    seed: int | None = None,
    config_file: str = "config/agent.yaml",
) -> Outcome:
    """`scenario_arg` is what `python -m sitl run --scenario` takes (a name or a file)."""
    from agent.service import run_agent

    proc, p_out, p_cam = spawn_sim(scenario_arg, config_file)
    try:
        from .agent_sim import fit_map

        cfg = fit_map(cfg, sc)
        run_cfg = cfg.model_copy(
            update={
                "vehicle": cfg.vehicle.model_copy(
                    update={"connection_url": f"udpin://0.0.0.0:{p_out}"}
                ),
                "camera": cfg.camera.model_copy(
                    update={"source": f"http://127.0.0.1:{p_cam}/stream.mjpg"}
                ),
            }
        )
        from .world import Scene

        scene = Scene(sc, seed=sc.seed if seed is None else seed)
        meta = {
            "scenario": sc.name,
            "seed": seed,
            "simulated": True,
            "realtime": True,
            "start_ne_m": sc.start_ne_m,
            "truth": {  # the scene's objects, for the figures (no true track in real time)
                "trees": [(t.north_m, t.east_m, t.radius_m) for t in scene.trees],
                "stop_signs": [(s.ne_m[0], s.ne_m[1]) for s in sc.stop_signs],
            },
        }
        return asyncio.run(run_agent(run_cfg, rules, sc.goal_ne_m, record_dir, meta=meta))
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
