"""CLIPSeg through from_pretrained on a tiny checkpoint the tests build."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from agent.perception.clipseg import ClipSegSegmenter
from agent.perception.segmenter import SegmenterError

LABELS = ("grass", "sidewalk", "tree", "water", "stop_sign")


def smooth_frame(h: int, w: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur((rng.random((h, w, 3)) * 255).astype(np.uint8), (0, 0), 4)


def test_probabilities_shape_range_and_cached_prompts(tiny_clipseg_dir):
    seg = ClipSegSegmenter(tiny_clipseg_dir, threads=1)
    frame = smooth_frame(240, 320)
    p = seg.segment(frame, LABELS)
    assert p.shape == (240, 320, 5) and p.dtype == np.float32
    assert p.min() >= 0.0 and p.max() <= 1.0
    seg.segment(frame, LABELS)
    assert list(seg._embeddings) == [LABELS]  # prompt embeddings computed once


def test_encode_once_equals_the_standard_call(tiny_clipseg_dir):
    seg = ClipSegSegmenter(tiny_clipseg_dir, threads=1, dtype="fp32")
    frame = smooth_frame(352, 352, seed=1)
    ours = seg.logits(frame, LABELS)
    ref = seg.segment_standard(frame, LABELS)
    assert ours.shape == ref.shape == (5, 352, 352)
    np.testing.assert_allclose(ours, ref, atol=1e-4)


def test_background_prompt_makes_labels_compete(tiny_clipseg_dir):
    seg = ClipSegSegmenter(tiny_clipseg_dir, threads=1, background_prompt="background")
    p = seg.segment(smooth_frame(64, 64), LABELS)
    assert p.sum(axis=2).max() <= 1.0 + 1e-5


def test_bf16_runs(tiny_clipseg_dir):
    seg = ClipSegSegmenter(tiny_clipseg_dir, threads=1, dtype="bf16")
    p = seg.segment(smooth_frame(100, 100), LABELS[:2])
    assert p.shape == (100, 100, 2) and np.isfinite(p).all()


def test_missing_and_incomplete_model_folders(tmp_path, tiny_clipseg_dir):
    with pytest.raises(SegmenterError, match="cannot load"):
        ClipSegSegmenter(tmp_path / "nope")
    broken = tmp_path / "broken"
    shutil.copytree(tiny_clipseg_dir, broken)
    (broken / "config.json").unlink()
    with pytest.raises(SegmenterError, match="config.json"):
        ClipSegSegmenter(broken)
    noweights = tmp_path / "noweights"
    shutil.copytree(tiny_clipseg_dir, noweights)
    (noweights / "model.safetensors").unlink()
    with pytest.raises(SegmenterError, match="cannot load"):
        ClipSegSegmenter(noweights)


def test_bad_frames_are_refused(tiny_clipseg_dir):
    seg = ClipSegSegmenter(tiny_clipseg_dir, threads=1)
    with pytest.raises(ValueError, match="uint8"):
        seg.segment(np.zeros((64, 64, 3), np.float32), LABELS)
    with pytest.raises(ValueError, match="shape"):
        seg.segment(np.zeros((64, 64), np.uint8), LABELS)
