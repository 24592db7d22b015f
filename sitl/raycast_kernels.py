"""Compiled per-pixel loops (numba) under the ray-cast renderer (`sitl.raycast`): the rays'
ground hits, a tree dome's and a stop sign's hits and shading at the pixels of their boxes
whose rays may meet them (`near_pixels`), the boxes, and the exposure. A pixel's ray is
made where it is used (`_ray`), never stored.

They do the arithmetic the renderer's numpy code did, in the same precision step by step
(the rays in float32, the hits in float64), so the images are the same but for a rare last
bit of a dome's shading (the sun's dot product is no longer a BLAS call). Numpy paid for
each of about twenty whole-array passes a frame; one loop pays for none. Cached on disk
(`cache=True`): the first call in a fresh checkout compiles for a few seconds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TINY = np.float32(1e-9)  # a ray this close to level misses the ground (float32, as before)


@njit(cache=True)
def _ray(
    x: np.ndarray,
    y: np.ndarray,
    k: int,
    right: np.ndarray,
    down: np.ndarray,
    forward: np.ndarray,
) -> tuple[np.float32, np.float32, np.float32]:
    """Pixel k's NED ray in float32, x right + y down + forward (not unit): computed where
    it is used, the same bits every time, rather than stored (storing the (H, W, 3) rays
    kept the ground pass from vectorising: 3.6x slower)."""
    xk, yk = x[k], y[k]
    return (
        xk * right[0] + down[0] * yk + forward[0],
        xk * right[1] + down[1] * yk + forward[1],
        xk * right[2] + down[2] * yk + forward[2],
    )


@njit(cache=True)
def rays_of(
    x: np.ndarray, y: np.ndarray, idx: np.ndarray, right: np.ndarray, down: np.ndarray,
    forward: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """The rays (`_ray`) of the flat pixels `idx` into `out` (len(idx), 3)."""
    for i in range(idx.size):
        out[i, 0], out[i, 1], out[i, 2] = _ray(x, y, idx[i], right, down, forward)


@njit(cache=True)
def near_pixels(
    cones: np.ndarray, tile_px: int, right: np.ndarray, down: np.ndarray,
    forward: np.ndarray, centre: np.ndarray, sphere: np.ndarray, radius_m: float, v0: int,
    v1: int, u0: int, u1: int, width_px: int, out: np.ndarray,
) -> int:  # fmt: skip
    """The flat pixels of the box (v0:v1, u0:u1) whose ray may meet the ball of `radius_m`
    around `sphere` (NED), into `out`; returns their count. The image is cut into tiles of
    `tile_px` square, each with the cone that holds its pixels' rays (`cones` (TH, TW, 6):
    the unit axis in the camera's (right, down, forward) frame, the half-angle, its cosine
    and sine, from `raycast.ray_cones`). A tile is left out when its cone's angle to the
    ball's centre exceeds the half-angles of the cone and of the ball seen from the camera
    (`centre`; axes in float64): no ray in it can meet the ball. From inside the ball, the
    whole box. The tile's pixels come row by row; the pixels are independent, so their
    order does not change a drawing."""
    s0, s1, s2 = sphere[0] - centre[0], sphere[1] - centre[1], sphere[2] - centre[2]
    dist = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    cull = dist > radius_m
    sin_b = radius_m / dist if cull else 1.0
    cos_b, beta = math.sqrt(1.0 - sin_b * sin_b), math.asin(sin_b)
    n = 0
    for ti in range(v0 // tile_px, (v1 + tile_px - 1) // tile_px):
        for tj in range(u0 // tile_px, (u1 + tile_px - 1) // tile_px):
            if cull and cones[ti, tj, 3] + beta < math.pi:
                a0, a1, a2 = cones[ti, tj, 0], cones[ti, tj, 1], cones[ti, tj, 2]
                w0 = a0 * right[0] + a1 * down[0] + a2 * forward[0]
                w1 = a0 * right[1] + a1 * down[1] + a2 * forward[1]
                w2 = a0 * right[2] + a1 * down[2] + a2 * forward[2]
                # cos(angle to the centre) < cos(both half-angles): outside the ball's cone
                if (w0 * s0 + w1 * s1 + w2 * s2) / dist < cos_b * cones[ti, tj, 4] - sin_b * cones[
                    ti, tj, 5
                ]:
                    continue
            for v in range(max(v0, ti * tile_px), min(v1, (ti + 1) * tile_px)):
                for u in range(max(u0, tj * tile_px), min(u1, (tj + 1) * tile_px)):
                    out[n] = v * width_px + u
                    n += 1
    return n


@njit(cache=True)
def ground_hits(
    x: np.ndarray,
    y: np.ndarray,
    right: np.ndarray,
    down: np.ndarray,
    forward: np.ndarray,
    centre: np.ndarray,
    ray_len: np.ndarray,
    far_m: float,
    origin_n_m: float,
    origin_e_m: float,
    res_m: float,
    depth: np.ndarray,
    map_x: np.ndarray,
    map_y: np.ndarray,
) -> None:
    """Per pixel k (flat): the length of its ray (`_ray`) to the ground `depth[k]` (inf: no
    hit, or beyond `far_m`), and where the hit falls in the ground raster (`map_x`,
    `map_y`, cv2.remap's pixel coordinates)."""
    c0, c1, c2 = centre[0], centre[1], centre[2]
    for k in range(x.size):
        a0, a1, a2 = _ray(x, y, k, right, down, forward)
        t = -c2 / np.float64(a2) if a2 > _TINY else math.inf
        if t * np.float64(ray_len[k]) > far_m:
            t = math.inf
        depth[k] = t
        tn = t if math.isfinite(t) else 0.0
        north = c0 + tn * np.float64(a0)
        east = c1 + tn * np.float64(a1)
        map_x[k] = np.float32((east - origin_e_m) / res_m - 0.5)
        map_y[k] = np.float32((north - origin_n_m) / res_m - 0.5)


@njit(cache=True)
def dome(
    x: np.ndarray,
    y: np.ndarray,
    width_px: int,
    right: np.ndarray,
    down: np.ndarray,
    forward: np.ndarray,
    pixels: np.ndarray,
    count: int,
    centre: np.ndarray,
    north_m: float,
    east_m: float,
    radius_m: float,
    height_m: float,
    to_sun: np.ndarray,
    ambient: float,
    base_bgr: np.ndarray,
    leaf_amp: float,
    label: int,
    colour: np.ndarray,
    labels: np.ndarray,
    depth: np.ndarray,
) -> None:
    """Draw one tree dome (an ellipsoid's upper half standing on the ground) at the flat
    pixels `pixels[:count]` (`near_pixels`) where it is nearer than `depth`: its sun-lit,
    leaf-textured colour, `label` and the ray length to it."""
    n, e, r, hgt = north_m, east_m, radius_m, height_m
    o0, o1, o2 = centre[0] - n, centre[1] - e, centre[2]
    k = r / hgt  # scale the vertical so the ellipsoid is a sphere of radius r
    kf = np.float32(k)
    oz = o2 * k
    c = o0 * o0 + o1 * o1 + oz * oz - r * r
    r2, h2 = r * r, hgt * hgt
    four, two = np.float32(4.0), np.float32(2.0)
    for i in range(count):
        px = pixels[i]
        v, u = px // width_px, px % width_px
        d0, d1, d2 = _ray(x, y, px, right, down, forward)
        dz = d2 * kf
        a = d0 * d0 + d1 * d1 + dz * dz  # float32
        b = 2 * (o0 * d0 + o1 * d1 + oz * dz)
        disc = b * b - (four * a) * c
        if not disc >= 0:
            continue
        t = (-b - math.sqrt(disc)) / (two * a)
        if not (t > 0 and centre[2] + t * d2 <= 0 and t < depth[v, u]):
            continue
        q0, q1, q2 = centre[0] + t * d0, centre[1] + t * d1, centre[2] + t * d2
        m0, m1, m2 = (q0 - n) / r2, (q1 - e) / r2, q2 / h2
        norm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        m0, m1, m2 = m0 / norm, m1 / norm, m2 / norm
        diffuse = min(max(m0 * to_sun[0] + m1 * to_sun[1] + m2 * to_sun[2], 0.0), 1.0)
        lit = ambient + (1 - ambient) * diffuse
        # leaf texture fixed to the dome (so it moves with the scene, not the image)
        leaf = math.sin(q0 * 23.0 + 1.3 * n) * math.sin(q1 * 19.0 + 0.7 * e)
        leaf = leaf + 0.5 * math.sin((q0 + q1) * 41.0 - q2 * 17.0)
        shade = lit * (1.0 + leaf_amp * leaf)
        for ch in range(3):
            colour[v, u, ch] = shade * np.float64(base_bgr[ch])
        labels[v, u] = label
        depth[v, u] = t


@njit(cache=True, error_model="numpy")
def sign(
    x: np.ndarray,
    y: np.ndarray,
    width_px: int,
    right: np.ndarray,
    down: np.ndarray,
    forward: np.ndarray,
    pixels: np.ndarray,
    count: int,
    centre: np.ndarray,
    north_m: float,
    east_m: float,
    plate_height_m: float,
    pole_radius_m2: float,
    plate_centre: np.ndarray,
    facing: np.ndarray,
    side: np.ndarray,
    plate_along_m: float,
    inner_m: float,
    from_behind: bool,
    pole_bgr: np.ndarray,
    back_bgr: np.ndarray,
    rim_bgr: np.ndarray,
    face_bgr: np.ndarray,
    pole_label: int,
    sign_label: int,
    colour: np.ndarray,
    labels: np.ndarray,
    depth: np.ndarray,
) -> None:
    """Draw one stop sign at the flat pixels `pixels[:count]` (`near_pixels`) where nearer
    than `depth`: the pole (a
    vertical cylinder from the ground to the plate), then the plate (an octagon of inradius
    `inner_m` in the vertical plane through `plate_centre`, facing `facing`; its white rim
    the outer 15 %; from behind a bare plate in `back_bgr`). `plate_along_m` is the camera's
    distance to the plate's plane along `facing` (negated: `(plate_centre - c) . facing`)."""
    c0, c1, c2 = centre[0], centre[1], centre[2]
    ox, oy = c0 - north_m, c1 - east_m
    cc = ox * ox + oy * oy - pole_radius_m2
    four, two = np.float32(4.0), np.float32(2.0)
    sqrt2 = math.sqrt(2)
    for i in range(count):
        px = pixels[i]
        v, u = px // width_px, px % width_px
        d0, d1, d2 = _ray(x, y, px, right, down, forward)
        a = d0 * d0 + d1 * d1  # float32
        b = 2 * (ox * d0 + oy * d1)
        disc = b * b - (four * a) * cc
        t = (-b - math.sqrt(max(disc, 0.0))) / (two * a)
        z = c2 + t * d2
        if disc >= 0 and t > 0 and z <= 0 and z >= -plate_height_m and t < depth[v, u]:
            for ch in range(3):
                colour[v, u, ch] = pole_bgr[ch]
            labels[v, u] = pole_label
            depth[v, u] = t
        denom = d0 * facing[0] + d1 * facing[1] + d2 * facing[2]
        t = plate_along_m / denom
        q0 = c0 + t * d0 - plate_centre[0]
        q1 = c1 + t * d1 - plate_centre[1]
        q2 = c2 + t * d2 - plate_centre[2]
        ax, ay = abs(q0 * side[0] + q1 * side[1] + q2 * side[2]), abs(q2)
        octo = max(max(ax, ay), (ax + ay) / sqrt2)
        if not (abs(denom) > 1e-9 and t > 0 and octo <= inner_m and t < depth[v, u]):
            continue
        bgr = back_bgr if from_behind else (rim_bgr if octo > 0.85 * inner_m else face_bgr)
        for ch in range(3):
            colour[v, u, ch] = bgr[ch]
        labels[v, u] = pole_label if from_behind else sign_label
        depth[v, u] = t


@njit(cache=True)
def expose(colour: np.ndarray, gain: np.float32, noise: np.ndarray, out: np.ndarray) -> None:
    """out (H, W, 3) uint8 = clip(colour * gain + noise, 0, 255), truncated: what numpy's
    `colour *= gain; colour += noise; clip(colour, 0, 255).astype(uint8)` gave, in float32
    step by step, in one pass over the flat (contiguous) arrays instead of four (`noise` of
    shape (0, 0, 0): none)."""
    c, o = colour.reshape(-1), out.reshape(-1)
    lo, hi = np.float32(0.0), np.float32(255.0)
    if noise.size:
        nz = noise.reshape(-1)
        for i in range(c.size):
            o[i] = np.uint8(min(max(c[i] * gain + nz[i], lo), hi))
    else:
        for i in range(c.size):
            o[i] = np.uint8(min(max(c[i] * gain, lo), hi))


@njit(cache=True, error_model="numpy")
def corner_box(
    corners: np.ndarray, centre: np.ndarray, forward: np.ndarray, right: np.ndarray,
    down: np.ndarray, lens: np.ndarray, width_px: int, height_px: int, out: np.ndarray,
) -> None:  # fmt: skip
    """The pixel box (v0, v1, u0, u1) in `out` (4,) that holds an object's `corners` (M, 3)
    seen by the camera (centre, forward, right, down; lens (fx, fy, cx, cy, k1, k2),
    distortion included) with a margin, clipped to the image; the whole image when some
    corners are behind the camera; v0 = -1 when none is in front or the box misses the
    image."""
    out[0] = -1
    c0, c1, c2 = centre[0], centre[1], centre[2]
    fx, fy, cx, cy, k1, k2 = lens[0], lens[1], lens[2], lens[3], lens[4], lens[5]
    umin, umax, vmin, vmax = math.inf, -math.inf, math.inf, -math.inf
    front = 0
    for q in range(corners.shape[0]):
        d0, d1, d2 = corners[q, 0] - c0, corners[q, 1] - c1, corners[q, 2] - c2
        z = d0 * forward[0] + d1 * forward[1] + d2 * forward[2]
        if not z > 0:
            continue
        front += 1
        x = (d0 * right[0] + d1 * right[1] + d2 * right[2]) / z
        y = (d0 * down[0] + d1 * down[1] + d2 * down[2]) / z
        r2 = x * x + y * y
        g = 1.0 + k1 * r2 + k2 * r2 * r2
        u, v = cx + fx * (x * g), cy + fy * (y * g)
        umin, umax, vmin, vmax = min(umin, u), max(umax, u), min(vmin, v), max(vmax, v)
    if front == 0:
        return
    if front < corners.shape[0]:
        out[0], out[1], out[2], out[3] = 0, height_px, 0, width_px
        return
    u0 = max(math.floor(umin) - 2, 0)
    v0 = max(math.floor(vmin) - 2, 0)
    u1 = min(math.ceil(umax) + 3, width_px)
    v1 = min(math.ceil(vmax) + 3, height_px)
    if u0 < u1 and v0 < v1:
        out[0], out[1], out[2], out[3] = v0, v1, u0, u1


@njit(cache=True, error_model="numpy")
def dome_boxes(
    domes: np.ndarray, corners: np.ndarray, centre: np.ndarray, forward: np.ndarray,
    right: np.ndarray, down: np.ndarray, lens: np.ndarray, width_px: int, height_px: int,
    reach_m: float, far_m: float, out: np.ndarray,
) -> None:  # fmt: skip
    """Per dome (north, east, radius, height) of `domes` (D, 4): its pixel box
    (v0, v1, u0, u1) in `out` (D, 4), or v0 = -1 when it is surely out of view. Not near
    (beyond where the image's top row, `reach_m`, meets its height, or behind the camera):
    out of view; else `corner_box` of its box's `corners` (D, 8, 3)."""
    alt = -centre[2]
    fwd = math.hypot(forward[0], forward[1])
    for k in range(domes.shape[0]):
        out[k, 0] = -1
        n, e, r, hgt = domes[k, 0], domes[k, 1], domes[k, 2], domes[k, 3]
        dn, de = n - centre[0], e - centre[1]
        far = far_m if hgt >= alt else reach_m * alt / (alt - hgt)
        if math.hypot(dn, de) - r > far:
            continue
        if fwd >= 1e-6 and not (dn * forward[0] + de * forward[1]) / fwd > -r - 2.0 * alt:
            continue
        corner_box(corners[k], centre, forward, right, down, lens, width_px, height_px, out[k])
