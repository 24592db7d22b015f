"""Segmenter benchmark: `safenav bench segment --backend clipseg|color ...`.

CLIPSeg with `--random-weights` builds the real architecture (CLIPSeg rd64-refined: ViT-B/16
vision encoder, 12 layers, reduce_dim 64, refined decoder) with random weights, saves it and
loads it through the production `from_pretrained` path; the standard Hugging Face call (image
repeated per prompt, fp32, as its documentation shows) is measured in the same run.
"""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

LABELS = ("grass", "sidewalk", "tree", "water", "stop_sign", "road", "car", "person")


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _frame(size: int, seed: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur((rng.random((size, size, 3)) * 255).astype(np.uint8), (0, 0), 3)


def _timed(fn: Any, frames: list[np.ndarray], warmup: int) -> list[float]:
    for f in frames[:warmup]:
        fn(f)
    out = []
    for f in frames[warmup:]:
        t0 = time.perf_counter()
        fn(f)
        out.append((time.perf_counter() - t0) * 1000)
    return out


def run_clipseg(
    model: str | None,
    size: int,
    prompts: int,
    threads: int,
    dtype: str,
    frames: int = 24,
    std_frames: int = 4,
) -> dict[str, Any]:
    from agent.perception.clipseg import ClipSegSegmenter

    labels = LABELS[:prompts]
    tmp = None
    if model is None:  # built in a child process, so this one's peak RSS is inference only
        tmp = tempfile.TemporaryDirectory()
        model = str(Path(tmp.name) / "clipseg-random")
        subprocess.run(
            [
                sys.executable,
                "-c",
                "import sys; from pathlib import Path; "
                "from bench.clipseg_models import real_size; real_size(Path(sys.argv[1]))",
                model,
            ],
            check=True,
            capture_output=True,
        )
    rss0 = _peak_rss_mb()
    cache = tempfile.TemporaryDirectory()  # int8: exported and quantised in this run
    t_load = time.perf_counter()
    seg = ClipSegSegmenter(model, threads=threads, dtype=dtype, onnx_cache_dir=Path(cache.name))
    load_s = time.perf_counter() - t_load
    imgs = [_frame(size, k) for k in range(frames)]
    ours = _timed(lambda f: seg.segment(f, labels), imgs, warmup=4)
    rss_ours = _peak_rss_mb()
    ref = ClipSegSegmenter(model, threads=threads, dtype="fp32")
    std = _timed(lambda f: ref.segment_standard(f, labels), imgs[: std_frames + 1], warmup=1)
    ours_fp32 = _timed(lambda f: ref.segment(f, labels), imgs[:6], warmup=1)
    agreement = mask_agreement(seg, ref, imgs[:8], labels)
    cache.cleanup()
    res = {
        "backend": "clipseg",
        "dtype": seg.dtype_name,
        "size": size,
        "prompts": prompts,
        "threads": threads,
        "load_s": load_s,
        "ms_per_frame": statistics.median(ours),
        "ms_p90": float(np.percentile(ours, 90)),
        "peak_rss_mb": rss_ours,
        "rss_before_load_mb": rss0,
        "standard_fp32_ms_per_frame": statistics.median(std),
        "ours_fp32_ms_per_frame": statistics.median(ours_fp32),
        "speedup_vs_standard": statistics.median(std) / statistics.median(ours),
        "peak_rss_with_reference_mb": _peak_rss_mb(),
        "random_weights": tmp is not None,
        **agreement,
    }
    if tmp is not None:
        tmp.cleanup()
    return res


def mask_agreement(seg: Any, ref: Any, frames: list[np.ndarray], labels: tuple[str, ...]) -> dict:
    """How often `seg` and the fp32 reference make the same call: per-pixel mask (p > 0.5)
    agreement over every label, the winning label's agreement, and the logits' error."""
    masks, wins, rel = [], [], []
    for f in frames:
        a, b = seg.segment(f, labels), ref.segment(f, labels)
        masks.append(float(((a > 0.5) == (b > 0.5)).mean()))
        wins.append(float((a.argmax(-1) == b.argmax(-1)).mean()))
        la, lb = seg.logits(f, labels), ref.logits(f, labels)
        rel.append(float(np.linalg.norm(la - lb) / max(float(np.linalg.norm(lb)), 1e-12)))
    return {
        "mask_agreement_vs_fp32": float(np.mean(masks)),
        "mask_agreement_worst_frame": float(np.min(masks)),
        "argmax_agreement_vs_fp32": float(np.mean(wins)),
        "logits_relative_error": float(np.max(rel)),
    }


def run_color(size: int, prompts: int, frames: int = 60) -> dict[str, Any]:
    from agent.perception.color import ColorSegmenter
    from agent.perception.palette import DEFAULT_PALETTE

    labels = tuple(DEFAULT_PALETTE)[:prompts]
    seg = ColorSegmenter()
    ms = _timed(lambda f: seg.segment(f, labels), [_frame(size, k) for k in range(frames)], 5)
    return {
        "backend": "color",
        "size": size,
        "prompts": len(labels),
        "ms_per_frame": statistics.median(ms),
        "ms_p90": float(np.percentile(ms, 90)),
        "peak_rss_mb": _peak_rss_mb(),
    }
