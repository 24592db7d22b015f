"""The fast CLIPSeg paths against the model's own computation (random weights).

`clipseg_fast` must be exact: the trunk's hidden states equal `get_image_features`', the
decoder's logits equal `model.decoder` on the image repeated per prompt. `dtype: int8` (ONNX
Runtime) must agree with fp32 on the masks and be cached across restarts.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agent.perception.clipseg import ClipSegSegmenter
from agent.perception.clipseg_fast import _is_patch_transpose, decode
from agent.perception.segmenter import SegmenterError

from .test_clipseg import LABELS, smooth_frame


def _reference_logits(seg: ClipSegSegmenter, frame: np.ndarray, labels: tuple) -> np.ndarray:
    """The model's own path: every hidden state, the image expanded per prompt."""
    m, emb, pv = seg.model, seg._embed(labels), seg.pixel_values(frame)
    with torch.inference_mode():
        vis = m.clip.get_image_features(
            pixel_values=pv, output_hidden_states=True, interpolate_pos_encoding=True
        )
        acts = [vis.hidden_states[i + 1].expand(len(emb), -1, -1) for i in m.extract_layers]
        return m.decoder(acts, emb).logits.numpy()


@pytest.mark.parametrize("folder", ["tiny_clipseg_dir", "refined_clipseg_dir"])
def test_fast_path_equals_the_models_own(folder, request):
    seg = ClipSegSegmenter(request.getfixturevalue(folder), threads=1, dtype="fp32")
    frame = smooth_frame(352, 352, seed=3)
    ref = _reference_logits(seg, frame, LABELS)
    np.testing.assert_allclose(seg.logits(frame, LABELS), ref, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(seg.logits(frame, LABELS), seg.segment_standard(frame, LABELS),
                               rtol=1e-5, atol=1e-4)  # fmt: skip


def test_refined_head_goes_through_the_patch_product_and_trunk_is_cut(refined_clipseg_dir):
    seg = ClipSegSegmenter(refined_clipseg_dir, threads=1, dtype="fp32")
    head = list(seg.model.decoder.transposed_convolution)
    assert [_is_patch_transpose(m) for m in head] == [False, False, True, False, True]
    assert len(seg.trunk.layers) == 2  # of 3: the decoder reads layers 0 and 1 only


def test_patch_product_equals_conv_transpose():
    torch.manual_seed(0)
    conv = torch.nn.ConvTranspose2d(6, 3, kernel_size=(2, 4), stride=(2, 4))
    x = torch.randn(2, 6, 5, 7)
    from agent.perception.clipseg_fast import _patch_transpose

    with torch.no_grad():
        np.testing.assert_allclose(_patch_transpose(conv, x), conv(x), atol=1e-5)
    assert not _is_patch_transpose(torch.nn.ConvTranspose2d(6, 3, 4, stride=2))


def test_decode_broadcasts_one_image_over_prompts(refined_clipseg_dir):
    seg = ClipSegSegmenter(refined_clipseg_dir, threads=1, dtype="fp32")
    pv = seg.pixel_values(smooth_frame(352, 352, seed=4))
    with torch.inference_mode():
        acts = seg.trunk(pv)
        shapes = [decode(seg.model.decoder, acts, seg._embed(LABELS[:n])).shape for n in (1, 3)]
    assert shapes[0][0] == 1 and shapes[1][0] == 3 and shapes[0][1:] == shapes[1][1:]


def test_int8_agrees_with_fp32_and_is_cached(refined_clipseg_dir, tmp_path):
    pytest.importorskip("onnxruntime")
    ref = ClipSegSegmenter(refined_clipseg_dir, threads=1, dtype="fp32")
    seg = ClipSegSegmenter(refined_clipseg_dir, threads=1, dtype="int8", onnx_cache_dir=tmp_path)
    assert seg.onnx.built and seg.onnx.trunk_path.exists() and seg.onnx.decoder_path.exists()
    agree = []
    for k in range(4):
        frame = smooth_frame(240, 320, seed=10 + k)
        a, b = seg.segment(frame, LABELS), ref.segment(frame, LABELS)
        assert a.shape == b.shape == (240, 320, 5)
        agree.append(((a > 0.5) == (b > 0.5)).mean())
        la, lb = seg.logits(frame, LABELS), ref.logits(frame, LABELS)
        assert np.linalg.norm(la - lb) / np.linalg.norm(lb) < 0.1
    assert min(agree) > 0.95
    # other prompt counts run through the same exported decoder
    assert seg.segment(smooth_frame(64, 64), LABELS[:2]).shape == (64, 64, 2)
    again = ClipSegSegmenter(refined_clipseg_dir, threads=1, dtype="int8", onnx_cache_dir=tmp_path)
    assert not again.onnx.built  # loaded from the cache, not exported again
    np.testing.assert_array_equal(again.logits(frame, LABELS), seg.logits(frame, LABELS))


def test_int8_cache_is_keyed_by_the_weights(refined_clipseg_dir, tiny_clipseg_dir, tmp_path):
    pytest.importorskip("onnxruntime")
    a = ClipSegSegmenter(refined_clipseg_dir, threads=1, dtype="int8", onnx_cache_dir=tmp_path)
    b = ClipSegSegmenter(tiny_clipseg_dir, threads=1, dtype="int8", onnx_cache_dir=tmp_path)
    assert b.onnx.built and a.onnx.trunk_path != b.onnx.trunk_path


def test_int8_broken_cache_file_is_a_clear_error(refined_clipseg_dir, tmp_path):
    pytest.importorskip("onnxruntime")
    seg = ClipSegSegmenter(refined_clipseg_dir, threads=1, dtype="int8", onnx_cache_dir=tmp_path)
    seg.onnx.trunk_path.write_bytes(b"not onnx")
    with pytest.raises(SegmenterError, match="delete it to rebuild"):
        ClipSegSegmenter(refined_clipseg_dir, threads=1, dtype="int8", onnx_cache_dir=tmp_path)


def test_unknown_dtype_is_refused(tiny_clipseg_dir):
    with pytest.raises(SegmenterError, match="int8"):
        ClipSegSegmenter(tiny_clipseg_dir, threads=1, dtype="fp16")


def test_int8_export_failure_is_a_clear_error(refined_clipseg_dir, tmp_path):
    pytest.importorskip("onnxruntime")
    from agent.perception.clipseg_onnx import OnnxClipSeg

    seg = ClipSegSegmenter(refined_clipseg_dir, threads=1, dtype="fp32")
    cal = seg.calibration_pixels(None)[:1]
    with pytest.raises(SegmenterError, match="int8 export of .* failed"):
        OnnxClipSeg(seg.trunk, seg.model.decoder, "{}", seg.input_hw, 1, cal,
                    str(tmp_path / "gone"), tmp_path / "cache")  # fmt: skip
