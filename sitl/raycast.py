"""The independent renderer: every pixel's ray cast into the scene with the simulator's own
camera (`sitl.optics`), its own materials and sun (`sitl.materials`), and objects with
height: trees as domes standing on the ground (they hide what is behind them and shade
the ground on the sun's far side), stop signs as red octagons with a white rim on a pole,
facing the scenario's start (from behind, a bare grey plate: labelled as the pole).
Returns the image and the per-pixel truth labels it shows (for segmentation accuracy).

Cost at 352x352 on this machine: 1.5-2.7 ms a frame median (`safenav bench render`); the
rays' ground hits and the objects are compiled loops (`raycast_kernels`), each pixel's ray
made where it is used, the ground's colours one `cv2.remap`, each object solved only inside
its projected bounding box and there only at the tiles whose ray cones can meet its
bounding ball.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from . import raycast_kernels as kernels
from .materials import ALBEDO_BGR, SKY_HORIZON_BGR, SKY_TOP_BGR, Sun, dome_shadows, ground_albedo
from .optics import CameraPose, Lens
from .scenario import LABELS
from .world import Scene

# the label image's codes: the scene's labels, then the pole; NONE for the sky
RAY_LABELS = (*LABELS, "pole")
POLE = RAY_LABELS.index("pole")
NONE = 255
FAR_M = 200.0
_NO_NOISE = np.zeros((0, 0, 0), np.float32)
Axes = tuple[np.ndarray, np.ndarray, np.ndarray]  # a camera's right, down, forward (float32)


TILE_PX = 8  # the side of the tiles whose ray cones cull an object's pixels


def ray_cones(x: np.ndarray, y: np.ndarray, h: int, w: int, tile_px: int) -> np.ndarray:
    """(TH, TW, 6) per tile of `tile_px` square (the last ones cut by the image's edge): the
    unit axis of the cone that holds the rays (x, y, 1) of its pixels (their mean
    direction), its half-angle, with a 1e-5 rad margin over the widest pixel's angle for
    the kernels' float32 rays (the angle's arccos in float64 is good to 1e-13 rad here),
    and the half-angle's cosine and sine (`raycast_kernels.near_pixels`)."""
    th, tw = -(-h // tile_px), -(-w // tile_px)
    rays = np.full((th * tile_px, tw * tile_px, 3), np.nan)
    rays[:h, :w, 0] = np.asarray(x, np.float64).reshape(h, w)
    rays[:h, :w, 1] = np.asarray(y, np.float64).reshape(h, w)
    rays[:h, :w, 2] = 1.0
    rays /= np.sqrt((rays * rays).sum(axis=2, keepdims=True))
    tiles = rays.reshape(th, tile_px, tw, tile_px, 3).transpose(0, 2, 1, 3, 4)
    tiles = tiles.reshape(th, tw, tile_px * tile_px, 3)
    axis = np.nanmean(tiles, axis=2)
    axis /= np.sqrt((axis * axis).sum(axis=2, keepdims=True))
    widest = np.nanmin((tiles * axis[:, :, None, :]).sum(axis=3), axis=2)
    half = np.arccos(np.clip(widest, -1.0, 1.0)) + 1e-5
    cones = np.concatenate([axis, np.stack([half, np.cos(half), np.sin(half)], axis=2)], 2)
    return np.ascontiguousarray(cones)


@functools.lru_cache(maxsize=4)
def _lens_cones(lens: Lens) -> np.ndarray:
    """`ray_cones` of a lens's float32 pixel rays, once per lens in a process: a campaign's
    flights share their lens (27 ms each otherwise). Read-only."""
    rays = lens.pixel_rays().astype(np.float32)
    cones = ray_cones(rays[..., 0], rays[..., 1], lens.height_px, lens.width_px, TILE_PX)
    cones.flags.writeable = False
    return cones


def _dome_corners(dome: tuple[float, float, float, float]) -> np.ndarray:
    """(8, 3) corners of the box that holds a dome (north, east, radius, height)."""
    n, e, r, hgt = dome
    return np.array([[n + a, e + b, z] for a in (-r, r) for b in (-r, r) for z in (0.0, -hgt)])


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
        # static: the domes and their boxes' corners as arrays, made once
        self._domes = np.array(self.objects.domes, np.float64).reshape(-1, 4)
        self._dome_corners = np.array([_dome_corners(d) for d in self.objects.domes]).reshape(
            -1, 8, 3
        )
        self._lens = np.array([lens.fx_px, lens.fy_px, lens.cx_px, lens.cy_px, lens.k1, lens.k2])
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
        self._cones = _lens_cones(lens)
        self._near = np.empty(h * w, np.int64)  # an object's pixels to solve (`_near_pixels`)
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
        axes = self._axes(cam)
        colour, labels, depth = self._ground(cam, axes)
        reach = self._reach(cam, axes)
        domes = self.objects.domes
        for k, box in enumerate(self._dome_boxes_of(cam, reach).tolist()):
            if box[0] >= 0:
                self._dome(cam, axes, domes[k], tuple(box), colour, labels, depth)
        for sign in self.objects.signs:
            self._sign(cam, axes, sign, colour, labels, depth)
        gain = np.float32(self.sun.exposure)  # in float32, as numpy 2 scaled the image by it
        if self.opt.motion_blur_s > 0:
            colour *= gain
            colour = self._motion_blur(cam, colour, velocity_ned_m_s)
            gain = np.float32(1.0)
        noise = _NO_NOISE
        if self.opt.noise_std > 0:
            noise = self._noise[int(self.rng.integers(len(self._noise)))]
        image = np.empty(colour.shape, np.uint8)
        kernels.expose(np.ascontiguousarray(colour), gain, noise, image)
        return image, labels

    def skip(self) -> None:
        """A frame taken and not rendered: the noise draw `render` would make, so the frames
        after it are those of a camera that rendered every one."""
        if self.opt.noise_std > 0:
            self.rng.integers(len(self._noise))

    @staticmethod
    def _axes(cam: CameraPose) -> Axes:
        """The camera's right, down and forward axes in float32, which every pixel's ray
        is made of (`raycast_kernels._ray`)."""
        f32 = np.float32
        return cam.right.astype(f32), cam.down.astype(f32), cam.forward.astype(f32)

    def _rays_at(self, idx: np.ndarray, axes: Axes) -> np.ndarray:
        """(len(idx), 3) float32 rays of the flat pixels `idx`, as the kernels make them."""
        out = np.empty((idx.size, 3), np.float32)
        kernels.rays_of(self._x, self._y, np.ascontiguousarray(idx, np.int64), *axes, out)
        return out

    def _ground(self, cam: CameraPose, axes: Axes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What each pixel's ray sees of the ground or the sky: colour, labels and the ray
        length to the ground (inf: sky, or beyond `FAR_M`)."""
        h, w = self.lens.height_px, self.lens.width_px
        t = np.empty((h, w))
        mx, my = np.empty((h, w), np.float32), np.empty((h, w), np.float32)
        kernels.ground_hits(
            self._x,
            self._y,
            *axes,
            np.asarray(cam.centre_ned_m, np.float64),
            self._ray_len.reshape(-1),
            FAR_M,
            float(self.origin[0]),
            float(self.origin[1]),
            float(self.res),
            t.reshape(-1),
            mx.reshape(-1),
            my.reshape(-1),
        )
        colour = cv2.remap(self.ground, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        labels = cv2.remap(
            self.ground_labels, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE
        )
        hit = np.isfinite(t)
        # the sky: brighter towards the horizon
        if not hit.all():
            sky = ~hit
            down = self._rays_at(np.flatnonzero(sky), axes)[:, 2]
            up = np.clip(-down / self._ray_len[sky], 0, 1)[:, None]
            colour[sky] = SKY_HORIZON_BGR + (SKY_TOP_BGR - SKY_HORIZON_BGR) * np.sqrt(up)
            labels[sky] = NONE
        return colour, labels, t

    def _reach(self, cam: CameraPose, axes: Axes) -> float:
        """How far (horizontally) the image's top row reaches on the ground; `FAR_M` when it
        sees the sky."""
        top = self._rays_at(np.arange(self.lens.width_px), axes)
        if (top[:, 2] <= 1e-6).any():
            return FAR_M
        t = -cam.centre_ned_m[2] / top[:, 2]
        return float(np.max(t * np.hypot(top[:, 0], top[:, 1])))

    def _dome_boxes_of(self, cam: CameraPose, reach_m: float) -> np.ndarray:
        """(D, 4) each dome's pixel box (v0, v1, u0, u1), v0 = -1 out of view (culled:
        behind the camera, beyond the top row's reach, or outside the image), for all domes
        in one compiled pass (`raycast_kernels.dome_boxes`)."""
        out = np.empty((len(self._domes), 4), np.int64)
        kernels.dome_boxes(
            self._domes, self._dome_corners, np.asarray(cam.centre_ned_m, np.float64),
            np.asarray(cam.forward, np.float64), np.asarray(cam.right, np.float64),
            np.asarray(cam.down, np.float64), self._lens, self.lens.width_px,
            self.lens.height_px, reach_m, FAR_M, out,
        )  # fmt: skip
        return out

    def _box(self, cam: CameraPose, corners: np.ndarray) -> tuple[int, int, int, int] | None:
        """The pixel box (v0, v1, u0, u1) that holds an object's projected corners (M, 3);
        the whole image when some are behind the camera; None when it is out of view
        (`raycast_kernels.corner_box`, the pass each dome's box takes too)."""
        out = np.empty(4, np.int64)
        kernels.corner_box(
            np.ascontiguousarray(corners, np.float64), np.asarray(cam.centre_ned_m, np.float64),
            np.asarray(cam.forward, np.float64), np.asarray(cam.right, np.float64),
            np.asarray(cam.down, np.float64), self._lens, self.lens.width_px,
            self.lens.height_px, out,
        )  # fmt: skip
        v0, v1, u0, u1 = out.tolist()
        return None if v0 < 0 else (v0, v1, u0, u1)

    def _near_pixels(
        self, cam: CameraPose, sphere: tuple[float, float, float], radius_m: float,
        box: tuple[int, int, int, int],
    ) -> int:  # fmt: skip
        """How many of `self._near` hold the pixels of `box` whose rays may meet the ball of
        `radius_m` around `sphere` (`raycast_kernels.near_pixels`): the ball is widened by
        0.1 % and 1 mm for the kernels' float32 rays, so no pixel that meets the object is
        left out."""
        v0, v1, u0, u1 = box
        return int(
            kernels.near_pixels(
                self._cones, TILE_PX, np.asarray(cam.right, np.float64),
                np.asarray(cam.down, np.float64), np.asarray(cam.forward, np.float64),
                np.asarray(cam.centre_ned_m, np.float64), np.asarray(sphere, np.float64),
                radius_m * 1.001 + 1e-3, v0, v1, u0, u1, self.lens.width_px, self._near,
            )
        )  # fmt: skip

    def _dome(
        self,
        cam: CameraPose,
        axes: Axes,
        dome: tuple[float, float, float, float],
        box: tuple[int, int, int, int],
        colour: np.ndarray,
        labels: np.ndarray,
        depth: np.ndarray,
    ) -> None:
        """Draw one tree dome where it is nearer than what the pixel shows, at the pixels of
        its box whose rays may meet its bounding ball (`raycast_kernels.dome`)."""
        n, e, r, hgt = dome
        count = self._near_pixels(cam, (n, e, 0.0), max(r, hgt), box)
        if count == 0:
            return
        base, amp = ALBEDO_BGR["tree"]
        kernels.dome(
            self._x,
            self._y,
            self.lens.width_px,
            *axes,
            self._near,
            count,
            np.asarray(cam.centre_ned_m, np.float64),
            float(n),
            float(e),
            float(r),
            float(hgt),
            np.asarray(self.sun.to_sun_ned, np.float64),
            float(self.sun.ambient),
            np.asarray(base, np.float32),
            float(amp),
            LABELS.index("tree"),
            colour,
            labels,
            depth,
        )

    def _sign(
        self,
        cam: CameraPose,
        axes: Axes,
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
        # the ball around the pole's middle that holds the pole and the plate
        count = self._near_pixels(cam, (n, e, -hgt / 2), hgt / 2 + max(R, o.pole_radius_m), box)
        if count == 0:
            return
        c = np.asarray(cam.centre_ned_m, np.float64)
        lit, f32 = self._sun_on(nrm), np.float32
        # colours as float32 times the light, as the plate's numpy code had them
        pole = np.asarray(ALBEDO_BGR["pole"][0], f32)
        kernels.sign(
            self._x,
            self._y,
            self.lens.width_px,
            *axes,
            self._near,
            count,
            c,
            float(n),
            float(e),
            float(hgt),
            float(o.pole_radius_m**2),
            centre,
            nrm,
            side,
            float((centre - c) @ nrm),
            R * math.cos(math.pi / 8),
            bool(float((c - centre) @ nrm) < 0),
            pole * lit,
            pole * self._sun_on(-nrm),
            np.asarray(ALBEDO_BGR["sign_border"][0], f32) * lit,
            np.asarray(ALBEDO_BGR["stop_sign"][0], f32) * lit,
            POLE,
            LABELS.index("stop_sign"),
            colour,
            labels,
            depth,
        )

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
