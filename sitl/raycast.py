"""The independent renderer: every pixel's ray cast into the scene with the simulator's own
camera (`sitl.optics`), its own materials and sun (`sitl.materials`), and objects with
height: trees as domes standing on the ground (they hide what is behind them and shade
the ground on the sun's far side), stop signs as red octagons with a white rim on a pole,
facing the scenario's start (from behind, a bare grey plate: labelled as the pole).
Returns the image and the per-pixel truth labels it shows (for segmentation accuracy).

Cost at 352x352 on this machine: 26 ms a frame median (`safenav bench render`); the ground
is one `cv2.remap`, each object is solved only inside its projected bounding box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .materials import ALBEDO_BGR, SKY_HORIZON_BGR, SKY_TOP_BGR, Sun, dome_shadows, ground_albedo
from .optics import CameraPose, Lens
from .scenario import LABELS
from .world import Scene

# the label image's codes: the scene's labels, then the pole; NONE for the sky
RAY_LABELS = (*LABELS, "pole")
POLE = RAY_LABELS.index("pole")
NONE = 255
FAR_M = 200.0


@dataclass(frozen=True)
class Objects:
    domes: list[tuple[float, float, float, float]]  # north, east, radius, height
    signs: list[tuple[float, float, float, float]]  # north, east, facing (rad), plate height


@dataclass(frozen=True)
class RenderOptions:
    tree_height_factor: float = 1.5  # dome height / crown radius
    sign_height_m: float = 2.0  # centre of the plate above the ground
    sign_radius_m: float = 0.38  # circumradius of the octagon
    pole_radius_m: float = 0.04
    k1: float = 0.0  # lens distortion
    k2: float = 0.0
    motion_blur_s: float = 0.0  # exposure time; the image smears along the ground's motion
    noise_std: float = 0.0


class RaycastRenderer:
    def __init__(
        self,
        scene: Scene,
        lens: Lens,
        pitch_deg: float,
        offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        options: RenderOptions | None = None,
        seed: int = 0,
    ) -> None:
        self.scene, self.lens, self.pitch_deg, self.offset = scene, lens, pitch_deg, offset_frd_m
        self.opt = options or RenderOptions()
        self.sun = Sun.of_seed(seed)
        self.rng = np.random.default_rng([seed, 0xCA3])
        spec = scene.spec
        self.origin = (spec.origin_n_m, spec.origin_e_m)
        self.res = spec.resolution_m
        self.objects = self._objects()
        albedo = ground_albedo(scene.ground_labels, LABELS, self.res, self.rng)
        shade = dome_shadows(
            scene.ground_labels.shape, self.origin, self.res, self.objects.domes, self.sun
        )
        light = np.where(shade, self.sun.ambient, 1.0).astype(np.float32)
        self.ground = np.ascontiguousarray(albedo * light[:, :, None])
        self.ground_labels = np.ascontiguousarray(scene.ground_labels)
        self.normalised = lens.pixel_rays()
        h, w = lens.height_px, lens.width_px
        self._x = np.ascontiguousarray(self.normalised[..., 0].reshape(-1), np.float32)
        self._y = np.ascontiguousarray(self.normalised[..., 1].reshape(-1), np.float32)
        self._ray_len = np.sqrt(1.0 + self._x**2 + self._y**2).reshape(h, w)  # |f + x r + y d|
        self._noise = [
            self.rng.normal(0.0, self.opt.noise_std, (h, w, 3)).astype(np.float32)
            for _ in range(8 if self.opt.noise_std > 0 else 0)
        ]

    def _objects(self) -> Objects:
        o = self.opt
        domes = [
            (t.north_m, t.east_m, t.radius_m, o.tree_height_factor * t.radius_m)
            for t in self.scene.trees
        ]
        sn, se = self.scene.scenario.start_ne_m
        signs = [
            (n, e, math.atan2(se - e, sn - n), o.sign_height_m) for n, e in self.scene.stop_signs
        ]
        return Objects(domes, signs)

    # -- rendering -------------------------------------------------------------------------
    def render(
        self,
        north_m: float,
        east_m: float,
        down_m: float,
        yaw_rad: float,
        velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> tuple[np.ndarray, np.ndarray]:
        """(image BGR uint8 (H, W, 3), labels uint8 (H, W)) seen from the vehicle's pose."""
        cam = CameraPose.of_vehicle(north_m, east_m, down_m, yaw_rad, self.pitch_deg, self.offset)
        h, w = self.lens.height_px, self.lens.width_px
        rays = cam.world_rays_xy(self._x, self._y).reshape(h, w, 3)
        colour, labels, depth = self._ground(cam, rays)
        reach = self._reach(cam, rays)
        for dome in self.objects.domes:
            if self._near(cam, dome[0], dome[1], dome[2], dome[3], reach):
                self._dome(cam, rays, dome, colour, labels, depth)
        for sign in self.objects.signs:
            self._sign(cam, rays, sign, colour, labels, depth)
        colour *= self.sun.exposure
        if self.opt.motion_blur_s > 0:
            colour = self._motion_blur(cam, colour, velocity_ned_m_s)
        if self.opt.noise_std > 0:
            colour += self._noise[int(self.rng.integers(len(self._noise)))]
        return np.clip(colour, 0, 255).astype(np.uint8), labels

    def _ground(
        self, cam: CameraPose, rays: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = cam.centre_ned_m
        rd = rays[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(rd > 1e-9, -c[2] / rd, np.inf)
        t[t * self._ray_len > FAR_M] = np.inf
        hit = np.isfinite(t)
        tn = np.where(hit, t, 0.0)
        north = c[0] + tn * rays[..., 0]
        east = c[1] + tn * rays[..., 1]
        mx = ((east - self.origin[1]) / self.res - 0.5).astype(np.float32)
        my = ((north - self.origin[0]) / self.res - 0.5).astype(np.float32)
        colour = cv2.remap(self.ground, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        labels = cv2.remap(
            self.ground_labels, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE
        )
        # the sky: brighter towards the horizon
        if not hit.all():
            sky = ~hit
            up = np.clip(-rays[..., 2][sky] / self._ray_len[sky], 0, 1)[:, None]
            colour[sky] = SKY_HORIZON_BGR + (SKY_TOP_BGR - SKY_HORIZON_BGR) * np.sqrt(up)
        labels = np.where(hit, labels, NONE).astype(np.uint8)
        return colour, labels, t

    def _reach(self, cam: CameraPose, rays: np.ndarray) -> float:
        """How far (horizontally) the image's top row reaches on the ground; `FAR_M` when it
        sees the sky."""
        top = rays[0]
        if (top[:, 2] <= 1e-6).any():
            return FAR_M
        t = -cam.centre_ned_m[2] / top[:, 2]
        return float(np.max(t * np.hypot(top[:, 0], top[:, 1])))

    def _near(
        self,
        cam: CameraPose,
        north_m: float,
        east_m: float,
        radius_m: float,
        height_m: float,
        reach_m: float,
    ) -> bool:
        """False for an object surely out of view: behind the camera, or beyond where the
        image's top row meets the object's height."""
        dn, de = north_m - cam.centre_ned_m[0], east_m - cam.centre_ned_m[1]
        alt = -cam.centre_ned_m[2]
        far = FAR_M if height_m >= alt else reach_m * alt / (alt - height_m)
        if math.hypot(dn, de) - radius_m > far:
            return False
        fwd = math.hypot(cam.forward[0], cam.forward[1])
        if fwd < 1e-6:
            return True  # looking straight down: no horizontal "behind"
        along = (dn * cam.forward[0] + de * cam.forward[1]) / fwd
        return along > -radius_m - 2.0 * alt

    def _box(self, cam: CameraPose, corners: np.ndarray) -> tuple[int, int, int, int] | None:
        """The pixel box (v0, v1, u0, u1) that holds the projected corners; the whole image
        when some are behind the camera; None when the object is out of view."""
        uv, front = cam.to_pixels(self.lens, corners)
        h, w = self.lens.height_px, self.lens.width_px
        if not front.any():
            return None
        if not front.all():
            return 0, h, 0, w
        u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 2
        u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 3
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
        return None if u0 >= u1 or v0 >= v1 else (v0, v1, u0, u1)

    def _dome(
        self,
        cam: CameraPose,
        rays: np.ndarray,
        dome: tuple[float, float, float, float],
        colour: np.ndarray,
        labels: np.ndarray,
        depth: np.ndarray,
    ) -> None:
        """Draw one tree dome where it is nearer than what the pixel shows."""
        n, e, r, hgt = dome
        corners = np.array(
            [[n + a, e + b, z] for a in (-r, r) for b in (-r, r) for z in (0.0, -hgt)]
        )
        box = self._box(cam, corners)
        if box is None:
            return
        v0, v1, u0, u1 = box
        d = rays[v0:v1, u0:u1]
        o = cam.centre_ned_m - np.array([n, e, 0.0])
        # scale the vertical so the ellipsoid is a sphere of radius r
        k = r / hgt
        dz, oz = d[..., 2] * k, o[2] * k
        a = d[..., 0] ** 2 + d[..., 1] ** 2 + dz**2
        b = 2 * (o[0] * d[..., 0] + o[1] * d[..., 1] + oz * dz)
        c = o[0] ** 2 + o[1] ** 2 + oz**2 - r * r
        disc = b * b - 4 * a * c
        t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
        down = cam.centre_ned_m[2] + t * d[..., 2]
        win = (disc >= 0) & (t > 0) & (down <= 0) & (t < depth[v0:v1, u0:u1])
        if not win.any():
            return
        # the hit points and their shading only where the dome wins (most of the box is not)
        q = cam.centre_ned_m + t[win][:, None] * d[win]
        normal = np.stack([(q[:, 0] - n) / r**2, (q[:, 1] - e) / r**2, q[:, 2] / hgt**2], -1)
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
        lit = self._light(normal)
        base, amp = ALBEDO_BGR["tree"]
        # leaf texture fixed to the dome (so it moves with the scene, not the image)
        leaf = np.sin(q[:, 0] * 23.0 + 1.3 * n) * np.sin(q[:, 1] * 19.0 + 0.7 * e)
        leaf = leaf + 0.5 * np.sin((q[:, 0] + q[:, 1]) * 41.0 - q[:, 2] * 17.0)
        shade = (lit * (1.0 + amp * leaf))[:, None] * np.asarray(base, np.float32)
        sub_c, sub_l, sub_d = colour[v0:v1, u0:u1], labels[v0:v1, u0:u1], depth[v0:v1, u0:u1]
        sub_c[win] = shade
        sub_l[win] = LABELS.index("tree")
        sub_d[win] = t[win]

    def _sign(
        self,
        cam: CameraPose,
        rays: np.ndarray,
        sign: tuple[float, float, float, float],
        colour: np.ndarray,
        labels: np.ndarray,
        depth: np.ndarray,
    ) -> None:
        """Draw one stop sign (pole, then plate) where nearer than what the pixel shows."""
        n, e, facing, hgt = sign
        o = self.opt
        R = o.sign_radius_m
        nrm = np.array([math.cos(facing), math.sin(facing), 0.0])  # towards the approach
        side = np.array([-math.sin(facing), math.cos(facing), 0.0])
        centre = np.array([n, e, -hgt])
        corners = np.array(
            [centre + a * side + np.array([0.0, 0.0, b]) for a in (-R, R) for b in (-R, R)]
            + [[n, e, 0.0]]
        )
        box = self._box(cam, corners)
        if box is None:
            return
        v0, v1, u0, u1 = box
        d = rays[v0:v1, u0:u1]
        c = cam.centre_ned_m
        sub_c, sub_l, sub_d = colour[v0:v1, u0:u1], labels[v0:v1, u0:u1], depth[v0:v1, u0:u1]
        # the pole: a vertical cylinder from the ground to the plate
        ox, oy = c[0] - n, c[1] - e
        a = d[..., 0] ** 2 + d[..., 1] ** 2
        b = 2 * (ox * d[..., 0] + oy * d[..., 1])
        cc = ox * ox + oy * oy - o.pole_radius_m**2
        disc = b * b - 4 * a * cc
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
        z = c[2] + t * d[..., 2]
        win = (disc >= 0) & (t > 0) & (z <= 0) & (z >= -hgt) & (t < sub_d)
        pole_bgr = np.asarray(ALBEDO_BGR["pole"][0], np.float32)
        sub_c[win], sub_l[win], sub_d[win] = pole_bgr * self._sun_on(nrm), POLE, t[win]
        # the plate: an octagon in the vertical plane through `centre` facing `nrm`
        denom = d @ nrm
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((centre - c) @ nrm) / denom
        q = c + t[..., None] * d - centre
        x, y = q @ side, q[..., 2]
        ax, ay = np.abs(x), np.abs(y)
        octo = np.maximum(np.maximum(ax, ay), (ax + ay) / math.sqrt(2))
        inner = R * math.cos(math.pi / 8)
        win = (np.abs(denom) > 1e-9) & (t > 0) & (octo <= inner) & (t < sub_d)
        if float((c - centre) @ nrm) < 0:  # from behind: the plate's bare grey back
            back = np.asarray(ALBEDO_BGR["pole"][0], np.float32) * self._sun_on(-nrm)
            sub_c[win], sub_l[win], sub_d[win] = back, POLE, t[win]
            return
        rim = octo > 0.85 * inner
        plate = np.where(
            rim[..., None],
            np.asarray(ALBEDO_BGR["sign_border"][0], np.float32),
            np.asarray(ALBEDO_BGR["stop_sign"][0], np.float32),
        )
        lit = self._sun_on(nrm)
        sub_c[win], sub_l[win], sub_d[win] = plate[win] * lit, LABELS.index("stop_sign"), t[win]

    def _light(self, normal: np.ndarray) -> np.ndarray:
        s = self.sun.to_sun_ned
        diffuse = np.clip(normal @ s, 0, 1)
        return self.sun.ambient + (1 - self.sun.ambient) * diffuse

    def _sun_on(self, normal: np.ndarray) -> float:
        return float(self._light(normal[None])[0])

    def _motion_blur(
        self, cam: CameraPose, colour: np.ndarray, vel: tuple[float, float, float]
    ) -> np.ndarray:
        """Smear along the image motion of the ground at the image centre during the
        exposure (the dominant motion of a down-looking camera in translation)."""
        h, w = self.lens.height_px, self.lens.width_px
        ray = cam.world_rays(self.normalised[h // 2, w // 2][None])[0]
        if ray[2] <= 1e-9:
            return colour
        p = cam.centre_ned_m + (-cam.centre_ned_m[2] / ray[2]) * ray
        moved = CameraPose(
            cam.centre_ned_m + np.asarray(vel) * self.opt.motion_blur_s,
            cam.forward,
            cam.right,
            cam.down,
        )
        uv0, _ = cam.to_pixels(self.lens, p[None])
        uv1, _ = moved.to_pixels(self.lens, p[None])
        du, dv = (uv1 - uv0)[0]
        length = math.hypot(du, dv)
        if length < 0.5:
            return colour
        size = int(math.ceil(length)) | 1
        kernel = np.zeros((size, size), np.float32)
        cx = cy = size // 2
        cv2.line(
            kernel,
            (int(round(cx - du / 2)), int(round(cy - dv / 2))),
            (int(round(cx + du / 2)), int(round(cy + dv / 2))),
            1.0,
            1,
        )
        kernel /= kernel.sum()
        return np.asarray(cv2.filter2D(colour, -1, kernel), np.float32)
