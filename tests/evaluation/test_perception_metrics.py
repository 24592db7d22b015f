"""Perception accuracy metrics: IoU summed over frames, map accuracy against a true map."""

from __future__ import annotations

import numpy as np
import pytest

from agent.evaluation.campaign import perception_means, perception_rows
from agent.evaluation.perception import SegmentationScore, map_accuracy


def test_iou_is_summed_over_frames_and_absent_labels_are_none() -> None:
    s = SegmentationScore(("a", "b", "c"))
    truth = np.array([[0, 0, 1, 255]])
    probs = np.zeros((1, 4, 3), np.float32)
    probs[0, 0, 0] = probs[0, 1, 1] = probs[0, 2, 1] = 0.9  # a, b, b; the sky nothing
    s.add(probs, truth, ("a", "b", "x"))
    assert s.iou() == {"a": 0.5, "b": 0.5, "c": None}
    s.add(probs, np.array([[0, 1, 1, 255]]), ("a", "b", "x"))  # a second frame: sums
    assert s.iou() == {"a": 2 / 3, "b": 3 / 4, "c": None}
    low = probs * 0.4  # under 0.5: no label predicted
    s2 = SegmentationScore(("a", "b", "c"))
    s2.add(low, truth, ("a", "b", "x"))
    assert s2.iou()["a"] == 0.0
    with pytest.raises(ValueError, match="do not match"):
        s2.add(probs[:, :2], truth, ("a", "b", "x"))


def _reference_counts(
    labels: tuple[str, ...], probs: np.ndarray, truth: np.ndarray, names: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersections, unions and truth pixels the plain numpy way (argmax, then masks)."""
    best = np.argmax(probs, axis=2)
    top = np.take_along_axis(probs, best[..., None], axis=2)[..., 0]
    pred = np.where(top >= 0.5, best, -1)
    inter, union, tpx = (np.zeros(len(labels), np.int64) for _ in range(3))
    for k, name in enumerate(labels):
        t = truth == names.index(name) if name in names else np.zeros(pred.shape, bool)
        inter[k], union[k], tpx[k] = ((pred == k) & t).sum(), ((pred == k) | t).sum(), t.sum()
    return inter, union, tpx


@pytest.mark.parametrize("seed", range(40))
def test_the_one_pass_counts_match_argmax_and_masks_ties_nan_and_stray_truth(seed: int) -> None:
    rng = np.random.default_rng(seed)
    names = ("grass", "tree", "water", "x", "sidewalk", "pole")
    labels = tuple(
        rng.choice(["grass", "tree", "water", "sidewalk", "zzz"], rng.integers(1, 5), replace=False)
    )
    rows, cols = rng.integers(1, 25, 2)
    probs = (rng.integers(0, 5, (rows, cols, len(labels))) / 4).astype(np.float32)  # ties
    probs[rng.random(probs.shape) < 0.1] = np.nan
    dtype = (np.uint8, np.int64, np.int32)[seed % 3]
    truth = rng.integers(0 if dtype is np.uint8 else -3, 9, (rows, cols)).astype(dtype)
    s = SegmentationScore(labels)
    s.add(probs, truth, names)
    inter, union, tpx = _reference_counts(labels, probs, truth, names)
    assert s.inter.tolist() == inter.tolist()
    assert s.union.tolist() == union.tolist()
    assert s.truth_px.tolist() == tpx.tolist()


def test_map_accuracy_counts_false_free_buffer_cells_and_tree_offsets() -> None:
    rows = cols = 40
    truth = np.zeros((rows, cols), int)  # 0 grass, 1 tree
    ii, jj = np.mgrid[0:rows, 0:cols]
    truth[np.hypot(ii - 20, jj - 20) <= 4] = 1
    dist = np.maximum(np.hypot(ii - 20, jj - 20) - 4, 0) * 0.25
    belief = truth.copy()
    belief[np.hypot(ii - 20, jj - 22) <= 4] = 1  # mapped 2 cells (0.5 m) east
    belief[truth == 1] = np.where(np.hypot(ii - 20, jj - 22) <= 4, 1, 0)[truth == 1]
    known = np.ones((rows, cols), bool)
    lethal = np.hypot(ii - 20, jj - 22) <= 4 + 4  # the map's buffer: 1 m around its tree
    acc = map_accuracy(
        belief,
        known,
        ("grass", "tree"),
        truth,
        ("grass", "tree"),
        ("tree",),
        dist,
        1.0,
        0.25,
        lethal,
        [(20.0, 20.0, 4.0)],
    )
    assert acc["trees_seen"] == 1 and acc["trees_missed"] == 0
    assert acc["obstacle_error_m_mean"] == pytest.approx(0.5, abs=0.1)
    iou = acc["iou"]
    assert isinstance(iou, dict) and 0.4 < iou["tree"] < 0.9
    # the west side of the true buffer is outside the shifted map's buffer
    assert acc["false_free_in_buffer"] > 0
    exact = map_accuracy(
        truth,
        known,
        ("grass", "tree"),
        truth,
        ("grass", "tree"),
        ("tree",),
        dist,
        1.0,
        0.25,
        dist < 1.0,
        [(20.0, 20.0, 4.0)],
    )
    assert exact["false_free_in_buffer"] == 0 and exact["obstacle_error_m_mean"] == 0.0


def test_campaign_rows_name_the_segmenter_and_average_the_measured_trials() -> None:
    runs = [
        {
            "perception": {
                "segmenter": "color",
                "segmentation": {"frames": 3, "iou": {"a": 0.8}},
                "map": {
                    "iou": {"a": 0.9},
                    "obstacle_error_m_mean": 0.2,
                    "trees_missed": 1,
                    "false_free_in_buffer_share": 0.1,
                },
            }
        },
        {
            "perception": {
                "segmenter": "color",
                "segmentation": {"frames": 3, "iou": {"a": 0.6}},
                "map": {
                    "iou": {"a": 0.7},
                    "obstacle_error_m_mean": None,
                    "trees_missed": 0,
                    "false_free_in_buffer_share": 0.3,
                },
            }
        },
        {"perception": None},
    ]
    m = perception_means(runs)
    assert m["segmenter"] == "color"
    assert m["segmentation_iou_mean"]["a"] == pytest.approx(0.7)
    assert m["map_obstacle_error_m_mean"] == pytest.approx(0.2)
    assert m["map_trees_missed"] == 1
    rows = perception_rows({"cfg": m}, ["cfg"])
    assert rows[0] == "| segmenter | color |" and "a 0.700" in rows[1]
    assert perception_rows({"cfg": perception_means([{}])}, ["cfg"]) == []
