"""The I/O shell around `Agent` for a real vehicle or PX4 SITL (`safenav run`): MAVSDK,
the OpenCV camera, the segmenter from the config, the MQTT ground link, systemd's notify
socket, signal handling, and the flight record + report at the end.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .config import AgentConfig
from .logs import get_logger
from .perception.camera import FrameSource
from .perception.segmenter import Segmenter
from .process import tune_for_control
from .rules import RuleSet
from .runtime import Agent, Outcome, RuntimeOptions
from .sdnotify import Notifier

log = get_logger("service")


class CameraFeed:
    """`FrameFeed` over an OpenCV `FrameSource` (its reader thread does the blocking)."""

    def __init__(self, source: FrameSource) -> None:
        self.source = source
        self.seq = -1

    async def next(
        self, timeout_s: float, wanted: Callable[[], bool] = lambda: True
    ) -> tuple[float, np.ndarray] | None:
        f = await asyncio.to_thread(self.source.wait_newer, self.seq, timeout_s)
        if f is None:
            return None
        self.seq = f.seq
        return f.t_s, f.image_bgr


def make_segmenter(cfg: AgentConfig) -> Segmenter:
    if cfg.segmenter.backend == "clipseg":
        from .perception.clipseg import ClipSegSegmenter

        return ClipSegSegmenter(
            cfg.segmenter.model,
            threads=cfg.segmenter.threads,
            dtype=cfg.segmenter.dtype,
            background_prompt=cfg.segmenter.background_prompt,
            onnx_cache_dir=cfg.segmenter.onnx_cache_dir,
            int8_calibration_dir=cfg.segmenter.int8_calibration_dir,
        )
    from .perception.calibrate import load_histogram, load_palette
    from .perception.color import ColorSegmenter

    if cfg.segmenter.palette is None:
        return ColorSegmenter()
    return ColorSegmenter(
        load_palette(cfg.segmenter.palette), histogram=load_histogram(cfg.segmenter.palette)
    )


def record_dir_for(cfg: AgentConfig, out: Path | None) -> Path:
    if out is not None:
        return out
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    return Path(cfg.output_dir) / f"{cfg.vehicle.vehicle_id}-{stamp}"


async def run_agent(
    cfg: AgentConfig,
    rules: RuleSet,
    goal_ne_m: tuple[float, float] | None,
    out: Path,
    segmenter: Segmenter | None = None,
    meta: dict[str, Any] | None = None,
    resume_airborne: bool = False,
) -> Outcome:
    """Connect, fly, record. SIGTERM/SIGINT cancel the flight, which ends in hold."""
    from .groundlink import GroundLink
    from .vehicle import MavsdkVehicle

    tune_for_control()
    notifier = Notifier()
    vehicle = MavsdkVehicle(
        cfg.vehicle.connection_url, connect_timeout_s=cfg.vehicle.connect_timeout_s
    )
    source = FrameSource(
        cfg.camera.source,
        stale_after_s=cfg.camera.stale_after_s,
        backoff_s=cfg.camera.reconnect_backoff_s,
    ).start()
    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    assert task is not None
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, task.cancel)
    try:
        notifier.status("connecting")
        await vehicle.connect()
        agent = Agent(
            cfg,
            rules,
            vehicle,
            CameraFeed(source),
            segmenter or make_segmenter(cfg),
            goal_ne_m,
            record_dir=out,
            options=RuntimeOptions(offload=True, resume_airborne=resume_airborne),
            notifier=notifier,
            meta=meta,
        )
        if cfg.mqtt.enabled:
            agent.groundlink = GroundLink(
                cfg.mqtt,
                cfg.vehicle.vehicle_id,
                tuple(rules.modes),
                agent.apply_command,
                loop.time,
            )
        async with agent:
            try:
                return await agent.run()
            except asyncio.CancelledError:
                task.uncancel()
                log.warning("stopping on a signal: holding")
                agent.outcome.reason = "stopped by signal"
                await agent.pilot.safe_hold("stopped by signal")
                return agent.outcome
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):
            with contextlib.suppress(Exception):
                loop.remove_signal_handler(sig)
        source.stop()
        notifier.stopping()
