"""The simulated camera: renders the scene from a pose source at the configured size, with
the scenario's noise, blur and dropouts, for the MJPEG server. The pose comes from the
simulated vehicle in process, or over MAVLink from any PX4 (PX4 SITL's SIH has no camera)."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import numpy as np

from agent.config import CameraConfig
from agent.mapping.camera_model import Pose
from agent.world_model import camera_model

from .render import render
from .world import Scene


class SimCamera:
    def __init__(
        self,
        scene: Scene,
        cfg: CameraConfig,
        pose: Callable[[], Pose | None],
        clock: Callable[[], float] | None = None,
        seed: int = 0,
    ) -> None:
        self.scene = scene
        self.intr, self.mount = camera_model(cfg)
        self.pose = pose
        self.clock = clock
        cam = scene.scenario.camera
        self.noise, self.blur, self.p_drop = cam.noise_std, cam.blur_px, cam.dropout_probability
        self.dropouts = [
            (f.start_s, f.start_s + f.duration_s)
            for f in scene.scenario.faults
            if f.kind == "camera_dropout"
        ]
        self.rng = np.random.default_rng(seed)
        self.frames = self.dropped = 0

    def next_frame(self) -> np.ndarray | None:
        """The next image, or None for a dropout (scheduled, random, or no pose yet)."""
        p = self.pose()
        t = self.clock() if self.clock else None
        if p is None or not p.finite:
            return None
        if t is not None and any(a <= t < b for a, b in self.dropouts):
            self.dropped += 1
            return None
        if self.p_drop and self.rng.random() < self.p_drop:
            self.dropped += 1
            return None
        self.frames += 1
        return render(
            self.scene.appearance,
            self.scene.spec,
            self.intr,
            self.mount,
            p,
            self.noise,
            self.blur,
            self.rng,
        )


class MavlinkPose:
    """The newest pose from LOCAL_POSITION_NED and ATTITUDE of a MAVLink stream (pymavlink)."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(url.replace("://", ":"), source_system=254)
        self._pos: tuple[float, float, float] | None = None
        self._yaw = 0.0
        self._stop = threading.Event()
        threading.Thread(target=self._run, name="mavlink-pose", daemon=True).start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(
                type=["LOCAL_POSITION_NED", "ATTITUDE"], blocking=True, timeout=0.5
            )
            if msg is None:
                continue
            if msg.get_type() == "LOCAL_POSITION_NED":
                self._pos = (msg.x, msg.y, msg.z)
            else:
                self._yaw = msg.yaw

    def __call__(self) -> Pose | None:
        if self._pos is None:
            return None
        n, e, d = self._pos
        return Pose(n, e, d, self._yaw if math.isfinite(self._yaw) else 0.0)

    def close(self) -> None:
        self._stop.set()
        self.conn.close()
