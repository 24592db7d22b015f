"""The independent renderer: objects with height hide what is behind them, the sun and its
shadows change with the seed, the lens distortion and motion blur options do what they say,
and a seed renders the same frame twice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.optics import CameraPose, Lens
from sitl.raycast import FAR_M, POLE, RaycastRenderer, RenderOptions
from sitl.scenario import LABELS, load_scenario, scenario_path
from sitl.world import Scene

LENS = Lens(352, 352, 300.0, 300.0, 176.0, 176.0)


def _scene() -> Scene:
    return Scene(load_scenario(scenario_path("paper")))


def test_a_tree_hides_the_ground_behind_it_and_the_sign_stands_on_its_pole() -> None:
    scene = _scene()
    rr = RaycastRenderer(scene, LENS, 60.0, seed=0)
    _, lab = rr.render(6.0, 1.6, -5.0, 0.0)  # facing the tree at (10, 1.6), r 0.8
    tree = lab == LABELS.index("tree")
    assert tree.sum() > 500
    # the dome's top occludes ground beyond its footprint: tree pixels whose ground point
    # (the flat-world projection) is more than its radius from the trunk
    cam = CameraPose.of_vehicle(6.0, 1.6, -5.0, 0.0, 60.0)
    rays = cam.world_rays(LENS.pixel_rays())
    t = -cam.centre_ned_m[2] / rays[..., 2]
    gn = cam.centre_ned_m[0] + t * rays[..., 0]
    ge = cam.centre_ned_m[1] + t * rays[..., 1]
    behind = tree & (np.hypot(gn - 10.0, ge - 1.6) > 0.8 + 0.1)
    assert behind.sum() > 100
    _, lab = rr.render(14.0, 0.8, -5.0, 0.0)
    assert (lab == LABELS.index("stop_sign")).sum() > 300 and (lab == POLE).sum() > 20
    _, lab = rr.render(20.5, 1.0, -5.0, math.pi)  # from behind: a bare plate, not a sign
    assert (lab == LABELS.index("stop_sign")).sum() == 0 and (lab == POLE).sum() > 100


def test_the_sun_and_its_shadows_change_with_the_seed_and_a_seed_repeats() -> None:
    scene = _scene()
    a = RaycastRenderer(scene, LENS, 60.0, seed=1).render(6.0, 1.6, -5.0, 0.0)[0]
    b = RaycastRenderer(scene, LENS, 60.0, seed=1).render(6.0, 1.6, -5.0, 0.0)[0]
    c = RaycastRenderer(scene, LENS, 60.0, seed=2).render(6.0, 1.6, -5.0, 0.0)[0]
    assert np.array_equal(a, b)
    assert np.abs(a.astype(float) - c.astype(float)).mean() > 3.0


def test_lens_distortion_moves_pixels_as_the_lens_model_says() -> None:
    lens = Lens(352, 352, 300.0, 300.0, 176.0, 176.0, k1=-0.2)
    xy = lens.pixel_rays()
    xd, yd = lens.distort(xy[..., 0], xy[..., 1])  # back to where each pixel is
    u = lens.cx_px + lens.fx_px * xd
    v = lens.cy_px + lens.fy_px * yd
    uu, vv = np.meshgrid(np.arange(352.0), np.arange(352.0))
    assert np.abs(u - uu).max() < 1e-3 and np.abs(v - vv).max() < 1e-3
    # the rendered plate sits where the distorted lens model puts the plate's centre
    scene = _scene()
    rr = RaycastRenderer(scene, lens, 60.0, options=RenderOptions(k1=-0.2), seed=0)
    pose = (14.5, -1.0, -5.0, 0.25)
    _, lab = rr.render(*pose)
    v, u = np.nonzero(lab == LABELS.index("stop_sign"))
    cam = CameraPose.of_vehicle(*pose, 60.0)
    pu, pv = cam.to_pixels(lens, np.array([[17.2, 1.0, -2.0]]))[0][0]
    assert math.hypot(u.mean() - pu, v.mean() - pv) < 2.0
    fu, fv = cam.to_pixels(LENS, np.array([[17.2, 1.0, -2.0]]))[0][0]
    assert math.hypot(fu - pu, fv - pv) > 3.0  # and the distortion moved it


def test_motion_blur_smears_the_texture_along_the_motion() -> None:
    scene = _scene()
    sharp = RaycastRenderer(scene, LENS, 60.0, seed=0).render(4.0, 0.0, -5.0, 0.0)[0]
    blurred = RaycastRenderer(scene, LENS, 60.0, options=RenderOptions(motion_blur_s=0.05), seed=0)
    img = blurred.render(4.0, 0.0, -5.0, 0.0, velocity_ned_m_s=(3.0, 0.0, 0.0))[0]

    def grad(a: np.ndarray, axis: int) -> float:
        return float(np.abs(np.diff(a.astype(float).mean(axis=2), axis=axis)).mean())

    # moving north (image up) blurs vertical detail more than horizontal detail
    assert grad(img, 0) < 0.8 * grad(sharp, 0)
    assert grad(img, 0) / grad(img, 1) < grad(sharp, 0) / grad(sharp, 1)


POSES = [
    (6.0, 1.6, -5.0, 0.0),
    (14.0, 0.8, -5.0, 0.4),
    (17.0, -6.0, -5.0, 1.2),
    (25.0, 2.0, -5.0, math.pi),
    (10.0, -10.0, -5.0, -2.0),
]


def test_culling_objects_out_of_view_changes_no_pixel(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    scene = _scene()
    fast = [RaycastRenderer(scene, LENS, 60.0, seed=0).render(*p) for p in POSES]
    h, w = LENS.height_px, LENS.width_px
    monkeypatch.setattr(
        RaycastRenderer,
        "_dome_boxes_of",
        lambda self, cam, reach: np.tile([0, h, 0, w], (len(self._domes), 1)),
    )
    full = [RaycastRenderer(scene, LENS, 60.0, seed=0).render(*p) for p in POSES]
    for (a, la), (b, lb) in zip(fast, full, strict=True):
        assert np.array_equal(la, lb) and np.array_equal(a, b)


def test_culling_pixels_by_their_ray_cones_changes_no_pixel(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Trees and signs solved only at the tiles whose ray cones may meet their bounding
    balls draw the same images as solving every pixel of their boxes: the flight's poses,
    a distorted lens, low and steep pitches, and cameras beside and inside a tree's ball."""
    import sitl.raycast_kernels as kernels

    scene = _scene()
    (n0, e0, r0), (sn, se) = _first_tree(scene), scene.stop_signs[0]
    poses = [
        *POSES,
        (n0, e0 + r0 + 0.5, -1.5, 0.3),
        (n0 + 0.2, e0, -0.8, 2.0),
        (sn - 3, se, -1.2, 0.0),
    ]
    lenses = [
        (LENS, RenderOptions(), 60.0),
        (Lens(320, 240, 260.0, 250.0, 158.0, 121.0, k1=-0.05, k2=0.01),
         RenderOptions(k1=-0.05, k2=0.01), 20.0),
        (LENS, RenderOptions(), 0.0),
    ]  # fmt: skip

    def every_pixel(cones, tile, right, down, fwd, c, sph, rad, v0, v1, u0, u1, w, out):  # type: ignore[no-untyped-def]
        k = (np.arange(v0, v1)[:, None] * w + np.arange(u0, u1)[None, :]).reshape(-1)
        out[: k.size] = k
        return k.size

    def renders():  # type: ignore[no-untyped-def]
        out = []
        for lens, opt, pitch in lenses:
            r = RaycastRenderer(scene, lens, pitch, options=opt, seed=0)
            out += [r.render(*p) for p in poses]
        return out

    culled = renders()
    monkeypatch.setattr(kernels, "near_pixels", every_pixel)
    full = renders()
    for (a, la), (b, lb) in zip(culled, full, strict=True):
        assert np.array_equal(la, lb) and np.array_equal(a, b)


def _first_tree(scene: Scene) -> tuple[float, float, float]:
    t = scene.trees[0]
    return t.north_m, t.east_m, t.radius_m


@pytest.mark.parametrize("seed", range(6))
def test_ray_cones_keep_every_pixel_whose_ray_meets_the_ball(seed: int) -> None:
    """`near_pixels` against numpy's ray-ball test for every pixel of a box (a distorted
    lens): every pixel whose ray meets the ball is kept, each once and inside the box; a
    small far ball keeps few of the box's pixels; from inside the ball, all of them."""
    import sitl.raycast_kernels as kernels

    rng = np.random.default_rng(seed)
    lens = Lens(320, 240, 260.0, 250.0, 158.0, 121.0, k1=-0.05, k2=0.01)
    r = RaycastRenderer(_scene(), lens, float(rng.uniform(0, 90)), seed=0)
    cam = CameraPose.of_vehicle(0.0, 0.0, -rng.uniform(2, 9), rng.uniform(-4, 4), r.pitch_deg)
    c = np.asarray(cam.centre_ned_m)
    d = cam.world_rays_xy(r._x, r._y).astype(np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    box = (int(rng.integers(0, 60)), int(rng.integers(180, 241)), int(rng.integers(0, 60)),
           int(rng.integers(250, 321)))  # fmt: skip
    v0, v1, u0, u1 = box
    in_box = np.zeros((240, 320), bool)
    in_box[v0:v1, u0:u1] = True
    in_box = in_box.reshape(-1)
    for _ in range(20):
        # a ball somewhere in front of the camera: the centre of a random pixel's ray
        k = int(rng.integers(d.shape[0]))
        sphere = c + d[k] * rng.uniform(3, 40) + rng.normal(0, 1.0, 3)
        radius = float(rng.uniform(0.05, 2.0))
        kept = np.empty(d.shape[0], np.int64)
        axes = (np.asarray(cam.right), np.asarray(cam.down), np.asarray(cam.forward))
        n = kernels.near_pixels(r._cones, 8, *axes, c, sphere, radius, *box, 320, kept)
        kept = kept[:n]
        assert len(np.unique(kept)) == n and in_box[kept].all()
        s = sphere - c
        along = d @ s
        meets = (along > 0) & (np.linalg.norm(s - along[:, None] * d, axis=1) <= radius)
        assert np.isin(np.flatnonzero(meets & in_box), kept).all()
        if np.linalg.norm(s) > 20 * radius:
            assert n < 0.25 * in_box.sum()
    kept = np.empty(d.shape[0], np.int64)
    n = kernels.near_pixels(r._cones, 8, *axes, c, c + 0.1, 1.0, *box, 320, kept)
    assert n == in_box.sum()


def _numpy_box(cam, lens, corners):  # type: ignore[no-untyped-def]
    """numpy's projection of an object's corners (M, 3) to its pixel box, the form the
    compiled `corner_box` replaced: None out of view, the whole image when some corner is
    behind the camera."""
    uv, front = cam.to_pixels(lens, corners)
    if not front.any():
        return None
    h, w = lens.height_px, lens.width_px
    if not front.all():
        return (0, h, 0, w)
    lo = (np.floor(uv.min(axis=0)).astype(int) - 2).tolist()
    hi = (np.ceil(uv.max(axis=0)).astype(int) + 3).tolist()
    u0, v0, u1, v1 = max(lo[0], 0), max(lo[1], 0), min(hi[0], w), min(hi[1], h)
    return None if u0 >= u1 or v0 >= v1 else (v0, v1, u0, u1)


def _near(cam, north_m, east_m, radius_m, height_m, reach_m):  # type: ignore[no-untyped-def]
    """The Python culling test the compiled boxes replaced."""
    dn, de = north_m - cam.centre_ned_m[0], east_m - cam.centre_ned_m[1]
    alt = -cam.centre_ned_m[2]
    far = FAR_M if height_m >= alt else reach_m * alt / (alt - height_m)
    if math.hypot(dn, de) - radius_m > far:
        return False
    fwd = math.hypot(cam.forward[0], cam.forward[1])
    if fwd < 1e-6:
        return True
    return (dn * cam.forward[0] + de * cam.forward[1]) / fwd > -radius_m - 2.0 * alt


@pytest.mark.parametrize("seed", range(8))
def test_the_compiled_dome_boxes_are_the_python_culling_and_boxes(seed: int) -> None:
    """Random poses over the scene, a distorted lens: each dome's compiled box is what the
    Python culling and numpy's projection of its corners gave."""
    rng = np.random.default_rng(seed)
    lens = Lens(320, 240, 260.0, 250.0, 158.0, 121.0, k1=-0.05, k2=0.01)
    r = RaycastRenderer(_scene(), lens, float(rng.uniform(20, 90)), seed=0)
    culled = drawn = 0
    for _ in range(20):
        n, e = rng.uniform(-5, 35), rng.uniform(-15, 15)
        cam = CameraPose.of_vehicle(n, e, -rng.uniform(1, 12), rng.uniform(-4, 4), r.pitch_deg)
        reach = r._reach(cam, r._axes(cam))
        got = r._dome_boxes_of(cam, reach).tolist()
        for k, d in enumerate(r.objects.domes):
            near = _near(cam, *d, reach)
            want = _numpy_box(cam, lens, r._dome_corners[k]) if near else None
            assert (got[k][0] < 0 and want is None) or tuple(got[k]) == want, (k, got[k], want)
            culled, drawn = culled + (want is None), drawn + (want is not None)
    assert culled > 0 and drawn > 0
    assert len(r.objects.domes) > 0


@pytest.mark.parametrize("seed", range(6))
def test_a_signs_compiled_box_is_numpys_projection_of_its_corners(seed: int) -> None:
    """Random corner sets (a plate's four and its foot) around the camera, a distorted lens:
    the box the renderer gives is numpy's, in view, partly behind and out of view."""
    rng = np.random.default_rng(seed)
    lens = Lens(320, 240, 260.0, 250.0, 158.0, 121.0, k1=-0.05, k2=0.01)
    r = RaycastRenderer(_scene(), lens, 60.0, seed=0)
    kinds = set()
    for _ in range(60):
        cam = CameraPose.of_vehicle(0.0, 0.0, -5.0, rng.uniform(-4, 4), r.pitch_deg)
        centre = rng.uniform(-12, 12, 3)
        corners = centre + rng.uniform(-1.5, 1.5, (5, 3))
        want = _numpy_box(cam, lens, corners)
        assert r._box(cam, corners) == want, (corners, want)
        kinds.add("out" if want is None else "whole" if want == (0, 240, 0, 320) else "box")
    assert kinds == {"out", "whole", "box"}


@pytest.mark.parametrize("seed", range(6))
def test_the_exposure_pass_is_numpys_gain_noise_and_clip_bit_for_bit(seed: int) -> None:
    """`raycast_kernels.expose` against the numpy it replaced, over and under the range,
    with and without noise."""
    from sitl.raycast_kernels import expose

    rng = np.random.default_rng(seed)
    colour = (rng.random((40, 50, 3)) * 800 - 60).astype(np.float32)
    noise = rng.normal(0.0, 25.0, colour.shape).astype(np.float32)
    gain = float(rng.uniform(0.4, 1.8))
    for extra in (noise, np.zeros((0, 0, 0), np.float32)):
        ref = colour.copy()
        ref *= gain
        if extra.size:
            ref += extra
        got = np.empty(colour.shape, np.uint8)
        expose(colour, np.float32(gain), extra, got)
        assert np.array_equal(got, np.clip(ref, 0, 255).astype(np.uint8))
    assert 0 in got and 255 in got  # both clips were met


def test_a_frame_not_wanted_leaves_the_frames_after_it_as_rendered() -> None:
    """The agent does not want frames on the ground: the camera takes them unrendered, and
    its noise draws and motion tracking advance as if rendered (a seed's record stays)."""
    from agent.config import load_config
    from agent.mapping.camera_model import Pose
    from sitl.camera_stream import SimCamera

    sc = load_scenario(scenario_path("paper"))
    cam = sc.camera.model_copy(update={"noise_std": 4.0, "motion_blur_s": 0.05})
    scene = Scene(sc.model_copy(update={"camera": cam}))
    cfg = load_config("config/agent.yaml").camera
    poses = [Pose(2.0 + 0.6 * k, 0.3 * k, -5.0, 0.1 * k) for k in range(6)]

    def camera() -> tuple[SimCamera, list[float]]:
        t = [0.0]
        return SimCamera(scene, cfg, lambda: poses[int(t[0] / 0.2 + 0.5)], lambda: t[0]), t

    every, t_a = camera()
    frames = []
    for k in range(len(poses)):
        t_a[0] = 0.2 * k
        frames.append(every.next_frame())
    some, t_b = camera()
    for k in range(len(poses)):
        t_b[0] = 0.2 * k
        img = some.next_frame(wanted=k >= 3)
        if k < 3:
            assert img is None
        else:
            assert img is not None and np.array_equal(img, frames[k]), k
    assert some.frames == every.frames == len(poses)


def test_the_flights_score_on_its_worker_is_the_inline_score_and_its_errors_surface() -> None:
    """`ScoredSegmenter` counts each frame on a worker thread: the flight's score equals
    one summed inline over the same frames, the agent cannot write into a scored frame's
    probabilities, and a scoring error comes out when the score is read."""
    from agent.config import load_config
    from agent.evaluation.perception import SegmentationScore
    from agent.mapping.camera_model import Pose
    from agent.service import make_segmenter
    from sitl.agent_sim import ScoredSegmenter
    from sitl.camera_stream import SimCamera
    from sitl.raycast import RAY_LABELS

    cfg = load_config("config/agent.yaml")
    scene = _scene()
    poses = [Pose(3.0 + 1.5 * k, 0.5 * k, -5.0, 0.2 * k) for k in range(5)]
    at = [0]
    cam = SimCamera(scene, cfg.camera, lambda: poses[at[0]])
    labels = ("grass", "sidewalk", "tree", "water", "stop_sign")
    scored = ScoredSegmenter(make_segmenter(cfg), cam)
    inline = SegmentationScore(labels)
    try:
        for k in range(len(poses)):
            at[0] = k
            img = cam.next_frame()
            assert img is not None and cam.last_labels is not None
            probs = scored.segment(img, labels)
            inline.add(probs, cam.last_labels, RAY_LABELS)
            with pytest.raises(ValueError, match="read-only"):
                probs[0, 0, 0] = 1.0
        got = scored.score
        assert got is not None and got.frames == inline.frames == len(poses)
        for a, b in ((got.inter, inline.inter), (got.union, inline.union)):
            assert np.array_equal(a, b)
        assert got.iou() == inline.iou()
        cam.truth_of = lambda image: np.zeros((3, 3), np.uint8)  # type: ignore[method-assign]
        img = cam.next_frame()
        assert img is not None
        scored.segment(img, labels)  # handed in without an error: it comes when counted
    finally:
        scored.close()
    with pytest.raises(ValueError, match="do not match truth"):
        _ = scored.score


@pytest.mark.parametrize("seed", range(4))
def test_the_kernels_rays_are_the_cameras_float32_rays_bit_for_bit(seed: int) -> None:
    """Every kernel makes a pixel's ray where it uses it (`raycast_kernels._ray`): the
    same float32 bits as the camera's `world_rays_xy`, on a distorted lens."""
    rng = np.random.default_rng(seed)
    lens = Lens(320, 240, 260.0, 250.0, 158.0, 121.0, k1=-0.05, k2=0.01)
    r = RaycastRenderer(_scene(), lens, float(rng.uniform(-10, 90)), seed=0)
    n, e = rng.uniform(-5, 5, 2)
    cam = CameraPose.of_vehicle(n, e, -rng.uniform(1, 9), rng.uniform(-4, 4), r.pitch_deg)
    idx = rng.permutation(r._x.size)[:5000]
    want = cam.world_rays_xy(r._x, r._y)[idx]
    assert np.array_equal(r._rays_at(idx, r._axes(cam)), want)


def test_tree_pixels_are_where_the_cameras_rays_meet_a_dome_before_the_ground() -> None:
    """The drawn trees against numpy's ray-dome intersection for every pixel (the camera's
    own float32 rays): a kernel that took another pixel's ray would move whole edges."""
    scene = _scene()
    r = RaycastRenderer(scene, LENS, 60.0, seed=0)
    for pose in [(6.0, 1.6, -5.0, 0.0), (14.0, -2.0, -6.0, -0.4), (14.0, -15.0, -5.0, 0.5)]:
        _, lab = r.render(*pose)
        cam = CameraPose.of_vehicle(*pose, 60.0)
        d = cam.world_rays_xy(r._x, r._y).astype(np.float64)
        c = np.asarray(cam.centre_ned_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            ground = np.where(d[:, 2] > 1e-9, -c[2] / d[:, 2], np.inf)
        hit = np.zeros(len(d), bool)
        for n, e, rad, hgt in r.objects.domes:
            k = rad / hgt
            o = np.array([c[0] - n, c[1] - e, c[2] * k])
            dz = d * [1.0, 1.0, k]
            a, b = (dz * dz).sum(1), 2 * dz @ o
            disc = b * b - 4 * a * (o @ o - rad * rad)
            with np.errstate(invalid="ignore"):
                t = (-b - np.sqrt(disc)) / (2 * a)
                hit |= (disc >= 0) & (t > 0) & (c[2] + t * d[:, 2] <= 0) & (t < ground)
        tree = (lab == LABELS.index("tree")).reshape(-1)
        judged = ~np.isin(lab.reshape(-1), [LABELS.index("stop_sign"), POLE])
        assert hit[judged].sum() > 200
        assert (tree != hit)[judged].sum() <= 3, (pose, (tree != hit)[judged].sum())


def test_pole_pixels_are_where_the_cameras_rays_meet_the_pole_before_the_ground() -> None:
    """The drawn stop-sign pole against numpy's ray-cylinder intersection for every pixel
    (the camera's float32 rays); pixels the plate or a tree covers are not judged."""
    r = RaycastRenderer(_scene(), LENS, 60.0, seed=0)
    pose = (14.0, 0.8, -5.0, 0.0)
    _, lab = r.render(*pose)
    cam = CameraPose.of_vehicle(*pose, 60.0)
    d = cam.world_rays_xy(r._x, r._y).astype(np.float64)
    c = np.asarray(cam.centre_ned_m)
    n, e, _, plate_h = r.objects.signs[0]
    ox, oy = c[0] - n, c[1] - e
    a, b = d[:, 0] ** 2 + d[:, 1] ** 2, 2 * (ox * d[:, 0] + oy * d[:, 1])
    disc = b * b - 4 * a * (ox * ox + oy * oy - r.opt.pole_radius_m**2)
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    z = c[2] + t * d[:, 2]
    hit = (disc >= 0) & (t > 0) & (z <= 0) & (z >= -plate_h)
    flat = lab.reshape(-1)
    judged = ~np.isin(flat, [LABELS.index("stop_sign"), LABELS.index("tree")])
    pole = flat == POLE
    assert hit[judged].sum() > 20
    assert (pole != hit)[judged].sum() <= 2, (pole != hit)[judged].sum()


@pytest.mark.parametrize("pitch", [20.0, 60.0, 90.0, -5.0])
def test_the_reach_is_how_far_the_top_row_meets_the_ground(pitch: float) -> None:
    """The culling's reach: the farthest ground hit of the image's top row (the camera's
    float32 rays), or `FAR_M` when that row sees the sky."""
    r = RaycastRenderer(_scene(), LENS, pitch, seed=0)
    cam = CameraPose.of_vehicle(3.0, -1.0, -5.0, 0.7, pitch)
    top = cam.world_rays_xy(r._x, r._y)[: LENS.width_px]
    if (top[:, 2] <= 1e-6).any():
        want = FAR_M
    else:
        t = -cam.centre_ned_m[2] / top[:, 2]
        want = float(np.max(t * np.hypot(top[:, 0], top[:, 1])))
    assert r._reach(cam, r._axes(cam)) == want
    assert (want == FAR_M) == (pitch < 30)  # the lens sees 30 degrees above its axis


def test_the_sky_brightens_towards_the_horizon_along_each_pixels_ray() -> None:
    """Pixels above the horizon show the sky's gradient at their ray's elevation (the
    camera's float32 rays), through the exposure, bit for bit."""
    from sitl.materials import SKY_HORIZON_BGR, SKY_TOP_BGR
    from sitl.raycast import NONE

    r = RaycastRenderer(_scene(), LENS, 5.0, seed=0)
    pose = (3.0, -1.0, -5.0, 0.7)
    img, lab = r.render(*pose)
    cam = CameraPose.of_vehicle(*pose, 5.0)
    d = cam.world_rays_xy(r._x, r._y)
    sky = lab.reshape(-1) == NONE
    assert 1000 < sky.sum() < sky.size
    up = np.clip(-d[sky, 2] / r._ray_len.reshape(-1)[sky], 0, 1)[:, None]
    colour = (SKY_HORIZON_BGR + (SKY_TOP_BGR - SKY_HORIZON_BGR) * np.sqrt(up)).astype(np.float32)
    want = np.clip(colour * np.float32(r.sun.exposure), 0, 255).astype(np.uint8)
    assert np.array_equal(img.reshape(-1, 3)[sky], want)
