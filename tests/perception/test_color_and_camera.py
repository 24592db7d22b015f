"""Colour segmenter on palette colours; OpenCV frame sources on a real file and a real
MJPEG-over-HTTP stream."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from agent.perception.camera import FrameSource
from agent.perception.color import ColorSegmenter
from agent.perception.palette import DEFAULT_PALETTE
from agent.perception.segmenter import SegmenterError
from sitl.mjpeg import MjpegServer

LABELS = tuple(DEFAULT_PALETTE)


def palette_frame(noise: float = 8.0, seed: int = 0) -> np.ndarray:
    img = np.zeros((352, 352, 3), np.uint8)
    width = 352 // len(LABELS)
    for k, lab in enumerate(LABELS):
        img[:, k * width : (k + 1) * width] = DEFAULT_PALETTE[lab].bgr
    rng = np.random.default_rng(seed)
    return np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)


def test_colour_segmenter_finds_each_label():
    seg = ColorSegmenter()
    p = seg.segment(palette_frame(), LABELS)
    assert p.shape == (352, 352, 5) and p.dtype == np.float32
    assert (p.sum(axis=2) <= 1.0 + 1e-5).all()
    width = 352 // len(LABELS)
    for k in range(len(LABELS)):
        band = p[:, k * width + 5 : (k + 1) * width - 5]
        assert (band.argmax(axis=2) == k).mean() > 0.95, LABELS[k]


def test_colour_lookup_is_the_table_at_each_pixels_colour_cell():
    """The segmenter's one-pass lookup is the table's row at `histogram.colour_cells` of
    every pixel (numpy's take, as before), for random colours and every cell's corners."""
    from agent.perception.color import _look_up
    from agent.perception.histogram import colour_cells

    seg = ColorSegmenter()
    lut = seg._lut_by_cell(LABELS)
    rng = np.random.default_rng(7)
    corners = np.array(
        [[[h, s, v] for s in (0, 7, 8, 255) for v in (0, 248, 255)] for h in (0, 7, 8, 255)]
    )
    for frame in (rng.integers(0, 256, (61, 47, 3), dtype=np.uint8), corners.astype(np.uint8)):
        hsv = np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV_FULL), np.uint8)
        got = np.empty((*frame.shape[:2], len(LABELS)), np.float32)
        _look_up(hsv, lut, got)
        assert np.array_equal(got, np.take(lut, colour_cells(frame), axis=0))


def test_fused_opening_is_opencvs_opening_of_the_lookup():
    """The default segmenter's one streamed pass (lookup, erosion and dilation by the 3x3
    cross) gives OpenCV's MORPH_OPEN of the lookup bit for bit: the image's edges and
    corners included, for frames as small as the segmenter takes, odd sizes and any number
    of labels; a 5 px opening still goes through OpenCV."""
    from agent.perception.color import _look_up

    rng = np.random.default_rng(11)
    for open_px in (3, 5):
        seg = ColorSegmenter(open_px=open_px)
        for shape in ((8, 8), (9, 13), (61, 47), (352, 352)):
            # blocks of colour with speckle: openings that keep some values and drop others
            blocks = rng.integers(0, 256, (shape[0] // 4 + 1, shape[1] // 4 + 1, 3))
            frame = np.repeat(np.repeat(blocks, 4, 0), 4, 1)[: shape[0], : shape[1]]
            speckle = rng.random(shape) < 0.1
            frame[speckle] = rng.integers(0, 256, (int(speckle.sum()), 3))
            frame = frame.astype(np.uint8)
            for labels in (LABELS, LABELS[:1], LABELS[1:4]):
                lut = seg._lut_by_cell(labels)
                hsv = np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV_FULL), np.uint8)
                looked = np.empty((*shape, len(labels)), np.float32)
                _look_up(hsv, lut, looked)
                want = cv2.morphologyEx(looked, cv2.MORPH_OPEN, seg.kernel)
                got = seg.segment(frame, labels)
                assert got.shape == looked.shape
                assert np.array_equal(got, want.reshape(looked.shape)), (open_px, shape)
                assert not np.array_equal(got, looked)  # the opening changed something


def test_colour_segmenter_rejects_unknown_labels_and_bad_frames():
    seg = ColorSegmenter()
    with pytest.raises(SegmenterError, match="no colour"):
        seg.segment(palette_frame(), ("lava",))
    with pytest.raises(ValueError):
        seg.segment(np.zeros((10, 10, 4), np.uint8), LABELS)


def test_file_source_reads_frames_and_counts_drops(tmp_path):
    path = str(tmp_path / "clip.avi")
    w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    for k in range(40):
        f = np.full((120, 160, 3), k * 5, np.uint8)
        w.write(f)
    w.release()
    with FrameSource(path, stale_after_s=0.5) as src:
        first = src.wait_newer(-1, 5.0)
        assert first is not None and first.image_bgr.shape == (120, 160, 3)
        time.sleep(0.5)
        st = src.status()
    assert st.frames >= 40 - 1
    assert st.dropped > 0  # nobody took most frames: they were replaced, not queued
    assert st.reconnects >= 1  # the file ended: reported and retried


def test_missing_source_is_reported_not_hidden(tmp_path):
    with FrameSource(str(tmp_path / "none.avi"), stale_after_s=0.2, backoff_s=0.05) as src:
        time.sleep(0.4)
        st = src.status()
    assert not st.connected and st.stalled and "cannot open" in st.error
    assert st.reconnects >= 2


def test_mjpeg_http_stream_through_opencv():
    k = {"n": 0}

    def frame():
        k["n"] += 1
        return np.full((96, 128, 3), (k["n"] * 7) % 255, np.uint8)

    server = MjpegServer(frame, port=0, fps=20).start()
    try:
        with FrameSource(server.url, stale_after_s=1.0) as src:
            f1 = src.wait_newer(-1, 10.0)
            assert f1 is not None and f1.image_bgr.shape == (96, 128, 3)
            f2 = src.wait_newer(f1.seq, 5.0)
            assert f2 is not None and f2.t_s > f1.t_s
            assert src.status().connected
    finally:
        server.stop()
