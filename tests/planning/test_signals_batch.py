"""The vectorised signals (`signals_along` on a view that reads many points at once) equal
stepping a `SignalDeriver` sample by sample, the definition, on random belief maps."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.mapping.costmap import CostParams, build_costmap
from agent.mapping.grid import GridSpec
from agent.mapping.semantic import SemanticGrid
from agent.mapping.view import BeliefView
from agent.planning.trajectory import parameterise
from agent.rules import load_rules
from agent.signals import OPTIMISTIC, SignalDeriver, SignalParams, held_labels, signals_along

LABELS = ("grass", "sidewalk", "tree", "water", "stop_sign")
RULES = load_rules("config/rules.yaml")


class OnePointView:
    """The same view without its many-point reads: `signals_along` steps a deriver."""

    def __init__(self, view: BeliefView) -> None:
        self.dist_o_m = view.dist_o_m
        self.label_probability = view.label_probability
        self.seen = view.seen
        self.stop_signs = view.stop_signs


def belief(seed: int) -> BeliefView:
    rng = np.random.default_rng(seed)
    spec = GridSpec.square(12, 0.25, -6, -6)
    label = rng.integers(0, 2, spec.shape)  # grass and sidewalk speckle
    label[rng.random(spec.shape) < 0.01] = 2  # a few tree cells
    label[20:23, 30:33] = 4  # a stop sign blob
    g = SemanticGrid(spec, LABELS)
    g.set_truth(label)
    g.probs *= rng.uniform(0.5, 1.0, spec.shape)[..., None].astype(np.float32)
    unseen = rng.random(spec.shape) < 0.3
    unseen[20:23, 30:33] = False  # the sign seen whole (seed 176 hid enough of it to lose it)
    g.weight[unseen] = 0  # unseen cells
    g.weight[:, 40:] = 0
    params = CostParams.from_mode(RULES.modes["normal"], LABELS, RULES.obstacle_labels, 2.0)
    return BeliefView(build_costmap(spec, g.probs, g.known, params), g)


def stepped(traj, view, params: SignalParams) -> dict[str, np.ndarray]:
    d = SignalDeriver(view, params)
    rows = [
        d.step(*map(float, p), *map(float, v))
        for p, v in zip(traj.pos_ne_m, traj.vel_ne_m_s, strict=True)
    ]
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    pts=st.lists(st.tuples(st.floats(-7, 7), st.floats(-7, 7)), min_size=2, max_size=5),
    stop=st.booleans(),
    hold=st.booleans(),
)
def test_batch_signals_equal_the_deriver_stepped_sample_by_sample(seed, pts, stop, hold):
    view = belief(seed)
    assert view.stop_signs, "the blob is a stop sign"
    path = np.array(pts, float)
    if stop:  # pass through the sign and stop at it
        path = np.insert(path, 1, view.stop_signs[0], axis=0)
    traj = parameterise(path, 1.0, 0.5, -5.0, dt_s=0.1, stops=((1, 3.5),) if stop else ())
    params = SignalParams() if hold else OPTIMISTIC
    batch = signals_along(traj, view, params)
    ref = stepped(traj, view, params)
    assert batch.keys() == ref.keys()
    for k in ref:
        np.testing.assert_array_equal(batch[k], ref[k], err_msg=k)
    # the one-point view takes the stepping path: the same again
    one = signals_along(traj, OnePointView(view), params)
    for k in ref:
        np.testing.assert_array_equal(one[k], ref[k], err_msg=k)
    # the pessimistic re-reading of the optimistic signals, both ways
    opt = signals_along(traj, view, OPTIMISTIC)
    a, b = held_labels(traj, view, opt), held_labels(traj, OnePointView(view), opt)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
