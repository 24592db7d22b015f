"""Flight-link benchmark: setpoint timing under CPU load, estimator cost, connect time.

`safenav bench flight [--json]`. The simulated PX4 vehicle runs in its own process on UDP,
as PX4 SITL would; the agent side is the real MAVSDK adapter and pilot. While the pilot
hovers at 20 Hz, a CPU burner runs in the same event loop (2 ms slices) and a second one in
a thread (pure Python, contending for the GIL), as a perception worker would.
"""

from __future__ import annotations

import asyncio
import contextlib
import subprocess
import threading
import time
from typing import Any

import numpy as np

from agent.clock import LoopClock
from agent.control import Shield, ShieldLimits
from agent.estimation import StateEstimator
from agent.link import StateSample
from agent.pilot import Pilot, PilotConfig
from agent.process import tune_for_control
from agent.vehicle import MavsdkVehicle, route_mavsdk_logs
from sitl.processes import free_udp_port, spawn_vehicle


def estimator_cost(n: int = 20_000) -> dict[str, float]:
    rng = np.random.default_rng(0)
    est = StateEstimator()
    samples = [
        StateSample(k / 30, k / 30 + rng.normal(0, 0.05), rng.normal(0, 0.05), -5.0, 1.0, 0.0, 0.0)
        for k in range(n)
    ]
    t0 = time.perf_counter()
    for s in samples:
        est.update(s)
    dt = time.perf_counter() - t0
    return {"estimator_update_us": dt / n * 1e6}


async def _burn_loop(stop: asyncio.Event) -> None:
    while not stop.is_set():
        t_end = time.perf_counter() + 0.002
        while time.perf_counter() < t_end:
            pass
        await asyncio.sleep(0)


def _burn_thread(stop: threading.Event) -> None:
    x = 0
    while not stop.is_set():
        for i in range(10_000):
            x += i * i


async def _flight(hover_s: float, load: bool) -> dict[str, Any]:
    p_in, p_out = free_udp_port(), free_udp_port()
    proc = spawn_vehicle(p_in, p_out, quiet=True)
    try:
        veh = MavsdkVehicle(f"udpin://0.0.0.0:{p_out}", connect_timeout_s=15)
        t0 = time.perf_counter()
        await veh.connect()
        connect_s = time.perf_counter() - t0
        pilot = Pilot(veh, LoopClock(), Shield(ShieldLimits(5.0)), PilotConfig())
        stop_loop, stop_thread = asyncio.Event(), threading.Event()
        async with pilot:
            await pilot.start(3.0)
            pilot.intervals_s.clear()
            burners = []
            th = None
            if load:
                burners.append(asyncio.create_task(_burn_loop(stop_loop)))
                th = threading.Thread(target=_burn_thread, args=(stop_thread,), daemon=True)
                th.start()
            try:
                await pilot.hover(hover_s)
            finally:
                stop_loop.set()
                stop_thread.set()
                for b in burners:
                    await b
                if th is not None:
                    th.join()
            iv = np.array(pilot.intervals_s) * 1000.0
        await veh.close()
    finally:
        proc.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=5)
    return {"connect_s": connect_s, "intervals_ms": iv}


def _hover_intervals(pilot_intervals: np.ndarray) -> dict[str, float]:
    return {
        "p50_ms": float(np.percentile(pilot_intervals, 50)),
        "p99_ms": float(np.percentile(pilot_intervals, 99)),
        "max_ms": float(pilot_intervals.max()),
        "n": int(len(pilot_intervals)),
    }


def run(hover_s: float = 20.0) -> dict[str, Any]:
    tune_for_control()  # as the agent's flight process does
    route_mavsdk_logs()
    idle = asyncio.run(_flight(hover_s, load=False))
    loaded = asyncio.run(_flight(hover_s, load=True))
    return {
        "setpoint_interval_idle": _hover_intervals(idle["intervals_ms"]),
        "setpoint_interval_loaded": _hover_intervals(loaded["intervals_ms"]),
        "connect_s": [idle["connect_s"], loaded["connect_s"]],
        **estimator_cost(),
    }


def table(res: dict[str, Any]) -> str:
    a, b = res["setpoint_interval_idle"], res["setpoint_interval_loaded"]
    return "\n".join(
        [
            "flight link benchmark (20 Hz setpoints through MAVSDK to the simulated PX4 on UDP)",
            f"setpoint interval, idle:   p50 {a['p50_ms']:.1f} ms  p99 {a['p99_ms']:.1f} ms  "
            f"max {a['max_ms']:.1f} ms  (n={a['n']})",
            f"setpoint interval, loaded: p50 {b['p50_ms']:.1f} ms  p99 {b['p99_ms']:.1f} ms  "
            f"max {b['max_ms']:.1f} ms  (n={b['n']})",
            f"connect: {', '.join(f'{c:.3f} s' for c in res['connect_s'])}",
            f"estimator update: {res['estimator_update_us']:.1f} us/sample",
        ]
    )
