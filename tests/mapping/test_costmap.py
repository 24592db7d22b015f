"""Semantic grid fusion, per-mode cost maps with the obstacle buffer, fields."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.mapping.camera_model import Intrinsics, Mount, Pose
from agent.mapping.costmap import CostParams, build_costmap, stop_signs, update_costmap
from agent.mapping.grid import GridSpec, Window
from agent.mapping.projection import Observation, project_frame
from agent.mapping.semantic import SemanticGrid
from agent.perception.color import ColorSegmenter
from agent.perception.palette import DEFAULT_PALETTE
from agent.rules import load_rules
from sitl.render import render

LABELS = ("grass", "sidewalk", "tree", "water", "stop_sign")
RULES = load_rules("config/rules.yaml")


def params(mode: str) -> CostParams:
    return CostParams.from_mode(RULES.modes[mode], LABELS, RULES.obstacle_labels, 2.0)


def truth_grid(spec: GridSpec, label_index: np.ndarray) -> SemanticGrid:
    g = SemanticGrid(spec, LABELS)
    g.set_truth(label_index)
    return g


def test_buffer_per_mode_and_costs():
    spec = GridSpec.square(20, 0.25, -10, -10)
    lab = np.zeros(spec.shape, int)  # grass
    lab[:, 50:52] = 1  # a sidewalk strip
    lab[40, 20] = 2  # one tree cell at (0.125, -4.875)
    g = truth_grid(spec, lab)
    normal = build_costmap(spec, g.probs, g.known, params("normal"))
    low = build_costmap(spec, g.probs, g.known, params("low_battery"))
    # rule 2: lethal within 1 m (normal) and 2 m (low battery) of the tree
    for cm, r in ((normal, 1.0), (low, 2.0)):
        i, j = np.nonzero(cm.lethal)
        d = np.hypot((i - 40) * 0.25, (j - 20) * 0.25)
        assert d.max() < r and cm.lethal[40, 20]
        ring = np.abs(np.hypot(*np.mgrid[-20:21, -20:21] * 0.25) - (r + 0.2)) < 0.1
        assert not cm.lethal[20:61, 0:41][ring].any()
    # rule 5: sidewalk dearer than grass in normal mode, equal on low battery
    assert normal.cost[10, 50] > normal.cost[10, 10]
    assert low.cost[10, 50] == low.cost[10, 10] == pytest.approx(1.0)
    assert normal.dist_o_at(np.array([0.125]), np.array([-3.875]))[0] == pytest.approx(
        1.0, abs=0.01
    )


def test_unknown_cells_get_the_unknown_cost():
    spec = GridSpec.square(10, 0.5, 0, 0)
    g = SemanticGrid(spec, LABELS)
    cm = build_costmap(spec, g.probs, g.known, params("normal"))
    assert (cm.cost == 2.0).all() and not cm.known.any()


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_incremental_update_equals_full_rebuild(seed):
    rng = np.random.default_rng(seed)
    spec = GridSpec.square(15, 0.25, 0, 0)
    g = SemanticGrid(spec, LABELS)
    lab = rng.integers(0, 2, spec.shape)
    g.set_truth(lab)
    cm = build_costmap(spec, g.probs, g.known, params("normal"))
    i0, j0 = rng.integers(0, 50, 2)
    win = Window(int(i0), int(i0) + 8, int(j0), int(j0) + 8)
    probs = np.zeros((8, 8, 5), np.float32)
    probs[..., 2] = rng.random((8, 8)) > 0.7  # some trees appear
    probs[..., 0] = 1 - probs[..., 2]
    obs = Observation(win, probs, np.ones((8, 8), bool))
    g.update(obs, 1.0, weight=100.0)
    inc, dirty = update_costmap(cm, g.probs, g.known, win)
    full = build_costmap(spec, g.probs, g.known, params("normal"))
    np.testing.assert_array_equal(inc.cost, full.cost)
    np.testing.assert_allclose(inc.dist_o_m, full.dist_o_m, rtol=1e-6)  # OpenCV: 1 ulp


def test_fusion_weights_decay_and_window():
    spec = GridSpec.square(5, 0.5, 0, 0)
    g = SemanticGrid(spec, ("a", "b"), decay_per_s=1.0)
    p = np.zeros((2, 2, 2), np.float32)
    p[..., 0] = 1
    w = g.update(Observation(Window(0, 2, 0, 2), p, np.ones((2, 2), bool)), 0.0)
    assert w == Window(0, 2, 0, 2) and g.known[:2, :2].all() and not g.known[2:].any()
    q = np.zeros((2, 2, 2), np.float32)
    q[..., 1] = 1
    g.update(Observation(Window(0, 2, 0, 2), q, np.ones((2, 2), bool)), 5.0)
    # after 5 s the old evidence has decayed: the new label dominates
    assert g.probs[0, 0, 1] > 0.95
    with pytest.raises(ValueError, match="non-finite"):
        g.update(Observation(Window(0, 2, 0, 2), q * np.nan, np.ones((2, 2), bool)), 6.0)


def _masked_fold(g: SemanticGrid, obs: Observation, lam: float, weight: float) -> None:
    """The masked numpy update `SemanticGrid.update` made before its compiled pass."""
    sl = obs.window.slices
    W, P, m = g.weight[sl], g.probs[sl], obs.valid
    w_old = W[m] * np.float32(lam)
    w_new = np.minimum(w_old + np.float32(weight), np.float32(g.max_weight))
    alpha = (np.float32(weight) / (w_old + np.float32(weight)))[:, None]
    P[m] = P[m] * (1 - alpha) + np.clip(obs.probs[m], 0, 1) * alpha
    W[m] = w_new


@pytest.mark.parametrize("seed", range(12))
def test_the_compiled_fusion_is_the_masked_numpy_update_bit_for_bit(seed: int) -> None:
    """Random windows, masks, weights, decay and probabilities outside [0, 1] (clipped),
    over enough updates that weights reach their cap."""
    rng = np.random.default_rng(seed)
    spec = GridSpec.square(6, 0.25, 0, 0)
    n = int(rng.integers(1, 6))
    decay = float(rng.choice([0.0, 0.3]))
    got = SemanticGrid(spec, tuple("abcde"[:n]), decay_per_s=decay, max_weight=6.0)
    want = SemanticGrid(spec, tuple("abcde"[:n]), decay_per_s=decay, max_weight=6.0)
    t_last = None
    for step in range(40):
        i0, j0 = (int(x) for x in rng.integers(0, 12, 2))
        win = Window(i0, i0 + int(rng.integers(1, 12)), j0, j0 + int(rng.integers(1, 12)))
        shape = (win.i1 - win.i0, win.j1 - win.j0)
        probs = (rng.random((*shape, n)) * 1.4 - 0.2).astype(np.float32)
        valid = rng.random(shape) < 0.7
        weight, t = float(rng.uniform(0.2, 2.0)), step * 0.2
        lam = 1.0 if t_last is None or decay == 0 else math.exp(-decay * (t - t_last))
        if not valid.any():
            continue
        t_last = t
        got.update(Observation(win, probs, valid), t, weight)
        _masked_fold(want, Observation(win, probs, valid), lam, weight)
    assert got.probs.tobytes() == want.probs.tobytes()
    assert got.weight.tobytes() == want.weight.tobytes()
    assert (got.weight == 6.0).any() and got.probs.min() >= 0 and got.probs.max() <= 1


def test_a_snapshot_never_changes_and_an_unshared_grid_is_updated_in_place():
    spec = GridSpec.square(5, 0.5, 0, 0)
    g = SemanticGrid(spec, ("a", "b"))
    win, valid = Window(0, 2, 0, 2), np.ones((2, 2), bool)
    p = np.zeros((2, 2, 2), np.float32)
    p[..., 0] = 1
    g.update(Observation(win, p, valid), 0.0)
    probs, weight = g.probs, g.weight
    g.update(Observation(win, p, valid), 0.1)
    assert g.probs is probs and g.weight is weight  # no snapshot: no copy
    snap = g.snapshot()
    before_p, before_w = snap.probs.copy(), snap.weight.copy()
    q = np.zeros((2, 2, 2), np.float32)
    q[..., 1] = 1
    for t in (0.2, 0.3):  # the second update after the snapshot writes in place again
        g.update(Observation(win, q, valid), t)
    assert np.array_equal(snap.probs, before_p) and np.array_equal(snap.weight, before_w)
    assert g.probs[0, 0, 1] > snap.probs[0, 0, 1] and g.weight[0, 0] > snap.weight[0, 0]
    assert g.probs is not snap.probs


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), keep=st.floats(0.0, 1.0))
def test_snapshots_never_change_and_the_grid_is_what_no_snapshots_give(seed, keep):
    """Updates in random windows (decay on), snapshots taken at random, some kept for a
    while and some dropped at once, and the world model's write into the updated window
    after an update: every live snapshot stays as it was taken, and the grid is bit for
    bit the grid of the same updates with no snapshot (its reused arrays brought up to
    date)."""
    rng = np.random.default_rng(seed)
    spec = GridSpec.square(10, 0.5, 0, 0)
    g, ref = (SemanticGrid(spec, ("a", "b", "c"), decay_per_s=0.3) for _ in range(2))
    live: list[tuple[SemanticGrid, np.ndarray, np.ndarray]] = []
    for step in range(40):
        i0, j0 = rng.integers(0, 18, 2)
        win = Window(int(i0), int(i0 + rng.integers(1, 6)), int(j0), int(j0 + rng.integers(1, 6)))
        win = Window(win.i0, min(win.i1, 20), win.j0, min(win.j1, 20))
        shape = (win.i1 - win.i0, win.j1 - win.j0)
        p = rng.random((*shape, 3)).astype(np.float32)
        valid = rng.random(shape) < 0.8
        for grid in (g, ref):
            w = grid.update(Observation(win, p, valid), 0.1 * step)
            if not w.empty:  # as the world model writes a raised label's belief
                grid.probs[w.slices][..., 2] = np.float32(0.25 * (step % 4))
        if rng.random() < 0.7:
            snap = g.snapshot()
            live.append((snap, snap.probs.copy(), snap.weight.copy()))
        while live and rng.random() > keep:
            live.pop(int(rng.integers(len(live))))  # dropped (freed at once): reusable
        for snap, probs, weight in live:
            assert snap.probs.tobytes() == probs.tobytes()
            assert snap.weight.tobytes() == weight.tobytes()
        assert g.probs.tobytes() == ref.probs.tobytes()
        assert g.weight.tobytes() == ref.weight.tobytes()


def test_a_snapshot_per_update_reuses_two_pairs_of_arrays() -> None:
    """A snapshot per update, each dropped before the next (the world model's view): the
    grid alternates between two pairs of arrays instead of copying the grid each time."""
    spec = GridSpec.square(10, 0.5, 0, 0)
    g = SemanticGrid(spec, ("a", "b"))
    win, valid = Window(2, 5, 3, 7), np.ones((3, 4), bool)
    p = np.full((3, 4, 2), 0.5, np.float32)
    seen = set()
    for t in range(8):
        g.update(Observation(win, p, valid), 0.1 * t)
        seen.add(id(g.probs))
        snap = g.snapshot()
        del snap
    assert len(seen) == 2


def test_stop_sign_components():
    spec = GridSpec.square(10, 0.25, 0, 0)
    lab = np.zeros(spec.shape, int)
    lab[10:13, 20:23] = 4
    lab[30:32, 5:7] = 4
    g = truth_grid(spec, lab)
    found = sorted(stop_signs(g.probs, g.known, spec, LABELS))
    assert found == [pytest.approx((2.875, 5.375)), pytest.approx((7.75, 1.5))]


def test_rendered_tree_lands_in_the_right_cells():
    """Scene: grass with one 1 m tree crown at (12, 3). Render the camera view from a
    known pose, segment it with the colour backend, project and fuse: the tree's cells are
    centred within 0.3 m of the truth and cover its area within 30 %."""
    spec = GridSpec.square(40, 0.1, -5, -20)
    raster = np.zeros((*spec.shape, 3), np.uint8)
    raster[:] = DEFAULT_PALETTE["grass"].bgr
    ii, jj = np.mgrid[0 : spec.rows, 0 : spec.cols]
    north = spec.origin_n_m + (ii + 0.5) * 0.1
    east = spec.origin_e_m + (jj + 0.5) * 0.1
    tree = np.hypot(north - 12.0, east - 3.0) < 0.5
    raster[tree] = DEFAULT_PALETTE["tree"].bgr
    intr = Intrinsics(352, 352, 300, 300, 176, 176)
    mount = Mount(pitch_deg=45)
    pose = Pose(2.0, 1.0, -8.0, 0.2)
    frame = render(raster, spec, intr, mount, pose)
    probs = ColorSegmenter().segment(frame, LABELS)
    grid = GridSpec.square(40, 0.25, -5, -20)
    sg = SemanticGrid(grid, LABELS)
    sg.update(project_frame(probs, intr, mount, pose, grid), 0.0)
    cm = build_costmap(grid, sg.probs, sg.known, params("normal"))
    i, j = np.nonzero(cm.obstacle)
    assert len(i) > 0
    n_c = grid.origin_n_m + (i.mean() + 0.5) * 0.25
    e_c = grid.origin_e_m + (j.mean() + 0.5) * 0.25
    assert np.hypot(n_c - 12.0, e_c - 3.0) < 0.3
    area = len(i) * 0.25**2
    assert abs(area - np.pi * 0.25) / (np.pi * 0.25) < 0.3
    assert cm.lethal[grid.cell_of(12.0, 3.0)]
    assert not cm.lethal[grid.cell_of(12.0, 5.0)]  # 2 m away: outside the 1 m buffer


def test_the_planners_buffer_grows_by_the_measured_position_error() -> None:
    from agent.config import load_config
    from agent.rules import load_rules
    from agent.world_model import WorldModel

    cfg = load_config("config/agent.yaml")
    rules = load_rules(cfg.rules_file)
    base = WorldModel(cfg, rules, "normal").params_for(rules.modes["normal"]).clearance_m
    veh = cfg.vehicle.model_copy(update={"position_error_m": 1.5})
    wide = WorldModel(cfg.model_copy(update={"vehicle": veh}), rules, "normal")
    assert wide.params_for(rules.modes["normal"]).clearance_m == pytest.approx(base + 1.5)


def test_belief_view_fills_misread_cells_and_keeps_the_band_width() -> None:
    """A few sidewalk cells misread as grass were ways off the sidewalk for the exit rule;
    the view's closing fills them, keeps the band's edges, and equals scipy's grey closing
    (zero outside what was seen) at every seen cell."""
    from scipy import ndimage

    from agent.mapping.view import HOLE_FILL_CELLS, BeliefView

    spec = GridSpec.square(10, 0.25, -5, -5)
    label = np.zeros(spec.shape, int)  # grass
    label[16:24, :] = 1  # a sidewalk band 2 m wide
    label[19, 10] = label[20, 25] = label[19:21, 30] = 0  # misread cells inside it
    g = truth_grid(spec, label)
    g.weight[:, 36:] = 0  # not seen yet
    cm = build_costmap(spec, g.probs, g.known, params("normal"))
    view = BeliefView(cm, g)

    def at(i: int, j: int) -> float:
        n, e = spec.origin_n_m + (i + 0.5) * 0.25, spec.origin_e_m + (j + 0.5) * 0.25
        return view.label_probability("sidewalk", n, e)

    assert at(19, 10) == 1.0 and at(20, 25) == 1.0 and at(19, 30) == 1.0  # holes filled
    assert at(15, 5) == 0.0 and at(24, 5) == 0.0 and at(16, 5) == 1.0 and at(23, 5) == 1.0
    assert at(20, 37) == 0.0  # unseen stays unknown
    raw = np.where(g.known, g.probs[:, :, 1], 0.0)
    ref = ndimage.grey_closing(raw, size=HOLE_FILL_CELLS, mode="constant", cval=0.0)
    for i, j in [(i, j) for i in range(2, 38, 3) for j in range(2, 34, 3)]:
        assert at(i, j) == pytest.approx(ref[i, j]), (i, j)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_views_closing_is_the_patch_closing_at_every_cell_bit_for_bit(seed: int) -> None:
    """`label_probability` (one compiled pass per lookup) is, at every cell of the grid,
    edges and unseen cells included, the closing of the 5x5 patch around the cell that numpy
    computed before (max then min over 3x3 sliding windows); and the many-point read agrees."""
    from numpy.lib.stride_tricks import sliding_window_view

    from agent.mapping.view import HOLE_FILL_CELLS, BeliefView

    rng = np.random.default_rng(seed)
    spec = GridSpec(origin_n_m=-1.0, origin_e_m=-2.0, resolution_m=0.25, rows=9, cols=12)
    g = SemanticGrid(spec, LABELS)
    g.probs[:] = rng.random(g.probs.shape, dtype=np.float32)
    g.weight[:] = np.where(rng.random(spec.shape) < 0.7, rng.random(spec.shape) + 0.1, 0.0)
    view = BeliefView(build_costmap(spec, g.probs, g.known, params("normal")), g, stops=[])
    h = HOLE_FILL_CELLS // 2
    k = g.index("sidewalk")

    def numpy_closing(i: int, j: int) -> float:
        if not g.weight[i, j] > 0:
            return 0.0
        r0, c0 = i - 2 * h, j - 2 * h
        patch = np.zeros((4 * h + 1, 4 * h + 1), np.float32)
        a, b = max(r0, 0), min(i + 2 * h + 1, spec.rows)
        c, d = max(c0, 0), min(j + 2 * h + 1, spec.cols)
        patch[a - r0 : b - r0, c - c0 : d - c0] = np.where(
            g.weight[a:b, c:d] > 0, g.probs[a:b, c:d, k], 0.0
        )
        return float(sliding_window_view(patch, (2 * h + 1, 2 * h + 1)).max(axis=(2, 3)).min())

    ii, jj = np.mgrid[0 : spec.rows, 0 : spec.cols]
    north = spec.origin_n_m + (ii.ravel() + 0.5) * spec.resolution_m
    east = spec.origin_e_m + (jj.ravel() + 0.5) * spec.resolution_m
    many = view.label_probability_many("sidewalk", north, east)
    for n, (i, j) in enumerate(zip(ii.ravel(), jj.ravel(), strict=True)):
        got = view.label_probability("sidewalk", float(north[n]), float(east[n]))
        assert got == numpy_closing(int(i), int(j)), (i, j)
        if g.weight[i, j] > 0:
            assert many[n] == got, (i, j)
    i, j = np.argwhere(g.weight > 0)[0]  # a NaN in a seen cell: NaN, as numpy's max gave
    g.probs[i, j, k] = np.nan
    n, e = spec.origin_n_m + (i + 0.5) * 0.25, spec.origin_e_m + (j + 0.5) * 0.25
    assert np.isnan(view.label_probability("sidewalk", n, e)) and np.isnan(numpy_closing(i, j))


@settings(max_examples=300, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.lists(
        st.tuples(
            st.one_of(st.floats(-3, 13, allow_nan=False), st.sampled_from([np.nan, np.inf])),
            st.one_of(st.floats(-8, 8, allow_nan=False), st.sampled_from([np.nan, -np.inf])),
        ),
        min_size=1,
        max_size=20,
    ),
)
def test_one_point_distance_is_the_array_lookup_bit_for_bit(seed: int, points: list) -> None:
    """`dist_o_point` (plain floats, for the guard and the signals) gives exactly what
    `dist_o_at` gives: inside, on the border, outside, NaN, and on maps without obstacles
    (an infinite field)."""
    rng = np.random.default_rng(seed)
    spec = GridSpec(origin_n_m=-1.0, origin_e_m=-6.0, resolution_m=0.25, rows=36, cols=44)
    labels = (
        rng.choice([0, 2], size=spec.shape, p=[0.97, 0.03])
        if seed % 4
        else np.zeros(spec.shape, int)
    )
    cm = build_costmap(
        spec, truth_grid(spec, labels).probs, truth_grid(spec, labels).known, params("normal")
    )
    centres = [(-1.0 + (i + 0.5) * 0.25, -6.0 + (j + 0.5) * 0.25) for i, j in ((0, 0), (7, 30))]
    for n, e in [*points, *centres]:  # at a cell centre a weight is 0: 0 x inf is NaN
        want = float(cm.dist_o_at(np.array([n]), np.array([e]))[0])
        got = cm.dist_o_point(n, e)
        assert got == want or (np.isnan(got) and np.isnan(want)), (n, e, got, want)


def test_a_grid_with_snapshots_pickles_and_copies_as_its_arrays() -> None:
    import copy
    import pickle

    spec = GridSpec.square(5, 0.5, 0, 0)
    g = SemanticGrid(spec, ("a", "b"))
    win, valid = Window(0, 2, 0, 2), np.ones((2, 2), bool)
    g.update(Observation(win, np.full((2, 2, 2), 0.5, np.float32), valid), 0.0)
    snap = g.snapshot()
    g.update(Observation(win, np.full((2, 2, 2), 0.9, np.float32), valid), 0.1)
    for other in (pickle.loads(pickle.dumps(g)), copy.deepcopy(g)):
        assert other.probs.tobytes() == g.probs.tobytes() and other.probs is not g.probs
        other.update(Observation(win, np.zeros((2, 2, 2), np.float32), valid), 0.2)
    assert snap.probs[0, 0, 0] == np.float32(0.5) and g.probs[0, 0, 0] > 0.5
