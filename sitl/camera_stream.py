"""The simulated camera: renders the scene from a pose source at the configured size, with
the scenario's noise, blur and dropouts, for the MJPEG server. The pose comes from the
simulated vehicle in process, or over MAVLink from any PX4 (PX4 SITL's SIH has no camera)."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from agent.config import CameraConfig
from agent.mapping.camera_model import Pose
from agent.world_model import camera_model

from .optics import Lens
from .raycast import RaycastRenderer, RenderOptions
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
        self.raycast = _raycaster(scene, cfg, seed) if cam.renderer == "raycast" else None
        self._cfg, self._seed = cfg, seed
        self.last_labels: np.ndarray | None = None  # raycast: the truth labels of the frame
        self.last_image: np.ndarray | None = None
        self._last: tuple[float, Pose] | None = None

    def next_frame(self, wanted: bool = True) -> np.ndarray | None:
        """The next image, or None for a dropout (scheduled, random, or no pose yet) or for
        a frame not `wanted`: then the shot is taken but not rendered (the camera and its
        renderer's noise advance as for a rendered one, so later frames are the same)."""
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
        if self.raycast is not None:
            vel = self._velocity(t, p)
            if not wanted:
                self.raycast.skip()
                return None
            img, labels = self.raycast.render(p.north_m, p.east_m, p.down_m, p.yaw_rad, vel)
            self.last_image, self.last_labels = img, labels
            return img
        return render(  # the warp renderer draws its noise from `rng`: rendered even unwanted
            self.scene.appearance,
            self.scene.spec,
            self.intr,
            self.mount,
            p,
            self.noise,
            self.blur,
            self.rng,
        )

    def warm_up(self) -> None:
        """Compile the renderer's kernels now, on a throwaway renderer (this camera's noise
        draws stay untouched, so its frames are the same): the first frame aloft compiled
        them while the agent flew real PX4 in the same process (a 5.8 s stall, 2026-12-22).
        Once per process."""
        global _warmed
        if self.raycast is None or _warmed:
            return
        sc = self.scene.scenario
        n, e = sc.start_ne_m
        r = _raycaster(self.scene, self._cfg, self._seed)
        r.render(n, e, -sc.altitude_m, 0.0, (0.5, 0.0, 0.0))
        _warmed = True

    def truth_of(self, image: np.ndarray) -> np.ndarray | None:
        """The truth labels of `image` if it is the last frame this camera rendered."""
        img, labels = self.last_image, self.last_labels
        return labels if img is not None and image is img else None

    def _velocity(self, t: float | None, p: Pose) -> tuple[float, float, float]:
        """The camera's velocity from the last two poses (for motion blur)."""
        t = time.monotonic() if t is None else t
        last, self._last = self._last, (t, p)
        if last is None or t - last[0] <= 1e-6:
            return (0.0, 0.0, 0.0)
        dt = t - last[0]
        q = last[1]
        return (
            (p.north_m - q.north_m) / dt,
            (p.east_m - q.east_m) / dt,
            (p.down_m - q.down_m) / dt,
        )


_warmed = False  # this process's renderer kernels are compiled or loaded


def _raycaster(scene: Scene, cfg: CameraConfig, seed: int) -> RaycastRenderer:
    """The independent renderer for the agent's camera settings (size, focal lengths,
    principal point, pitch and mount; the lens distortion is the scenario's)."""
    cam = scene.scenario.camera
    lens = Lens(
        cfg.width_px,
        cfg.height_px,
        cfg.fx_px,
        cfg.fy_px,
        cfg.cx_px if cfg.cx_px is not None else cfg.width_px / 2,
        cfg.cy_px if cfg.cy_px is not None else cfg.height_px / 2,
        cam.lens_k1,
        cam.lens_k2,
    )
    opts = RenderOptions(
        tree_height_factor=cam.tree_height_factor,
        sign_height_m=cam.sign_height_m,
        k1=cam.lens_k1,
        k2=cam.lens_k2,
        motion_blur_s=cam.motion_blur_s,
        noise_std=cam.noise_std,
    )
    offset = (cfg.forward_m, cfg.right_m, cfg.down_m)
    return RaycastRenderer(scene, lens, cfg.pitch_deg, offset, opts, seed)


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
