"""Colour-segmenter calibration from labelled frames: the fit recovers the colours it was
shown (robust to a minority of other pixels), the committed palette is what a fresh fit of
the simulator's frames gives (not stale, not copied from the renderer), bad palette files
and configs are refused with the file and field named."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from agent.cli import app
from agent.config import ConfigError, load_config
from agent.evaluation.perception import SegmentationScore
from agent.perception.calibrate import (
    PaletteError,
    calibrate,
    fit_palette,
    load_histogram,
    load_palette,
    write_palette,
)
from agent.perception.color import ColorSegmenter
from sitl.frames import labelled_frames, write_frames
from sitl.raycast import RAY_LABELS
from sitl.scenario import load_scenario, scenario_path

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "config" / "palettes" / "raycast.yaml"
FITTED = ("grass", "sidewalk", "tree", "water", "stop_sign")


def _hsv(bgr: tuple[int, int, int]) -> np.ndarray:
    return cv2.cvtColor(np.array([[bgr]], np.uint8), cv2.COLOR_BGR2HSV)[0, 0].astype(float)


def _frames(outlier_share: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Left half green (label 0), right half grey (label 1); a share of the green pixels
    is white (a rim, a specular spot) but still labelled 0."""
    g = np.random.default_rng(4)
    img = np.zeros((64, 64, 3), np.uint8)
    img[:, :32] = (40, 140, 70)
    img[:, 32:] = (150, 150, 150)
    lab = np.zeros((64, 64), np.uint8)
    lab[:, 32:] = 1
    white = g.random((64, 32)) < outlier_share
    img[:, :32][white] = (240, 240, 240)
    noisy = np.clip(img + g.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    return [noisy], [lab]


def test_the_fit_recovers_the_colours_despite_a_minority_of_other_pixels() -> None:
    fits = fit_palette(*_frames(0.25), ["green", "grey"])
    green = _hsv(fits["green"].colour.bgr)
    truth = _hsv((40, 140, 70))
    assert abs(green[0] - truth[0]) <= 2 and abs(green[1] - truth[1]) <= 8
    assert abs(green[2] - truth[2]) <= 8
    assert fits["grey"].colour.hue_spread == 90.0  # unsaturated: hue ignored
    assert fits["green"].colour.hue_spread < 20


def test_a_wanted_label_never_seen_is_an_error_and_unseen_ones_are_skipped() -> None:
    imgs, labs = _frames(0.0)
    with pytest.raises(ValueError, match="'water': 0 pixels"):
        fit_palette(imgs, labs, ["green", "grey", "water"], wanted=["green", "water"])
    assert set(fit_palette(imgs, labs, ["green", "grey", "water"])) == {"green", "grey"}


def test_calibrated_palette_beats_the_built_in_one_on_held_out_frames(tmp_path: Path) -> None:
    sc = load_scenario(scenario_path("paper"))
    cfg = load_config(ROOT / "config" / "agent.yaml")
    train = list(labelled_frames(sc, cfg.camera, range(1000, 1004), 5))
    cal = calibrate([f for f, _ in train], [lab for _, lab in train], RAY_LABELS, FITTED)
    write_palette(tmp_path / "p.yaml", cal, "test")
    fitted = ColorSegmenter(load_palette(tmp_path / "p.yaml"))
    built_in = ColorSegmenter()
    scores = {"fitted": SegmentationScore(FITTED), "built_in": SegmentationScore(FITTED)}
    for img, lab in labelled_frames(sc, cfg.camera, range(3000, 3003), 4):  # unseen scenes
        scores["fitted"].add(fitted.segment(img, FITTED), lab, RAY_LABELS)
        scores["built_in"].add(built_in.segment(img, FITTED), lab, RAY_LABELS)
    fit_iou, base_iou = scores["fitted"].iou(), scores["built_in"].iou()
    mean = {k: np.mean([v for v in s.iou().values() if v is not None]) for k, s in scores.items()}
    assert mean["fitted"] > mean["built_in"] + 0.05, (fit_iou, base_iou)
    assert fit_iou["grass"] is not None and fit_iou["grass"] > 0.8
    assert fit_iou["stop_sign"] is not None and fit_iou["stop_sign"] > 0.4


def test_the_committed_palette_is_the_fit_of_the_simulator_frames(tmp_path: Path) -> None:
    """The README's calibration commands, re-run: the same palette comes out (a renderer
    change without re-calibration fails here)."""
    sc = load_scenario(scenario_path("paper"))
    cfg = load_config(ROOT / "config" / "agent.yaml")
    frames = list(labelled_frames(sc, cfg.camera, range(1000, 1020), 6))
    cal = calibrate([f for f, _ in frames], [lab for _, lab in frames], RAY_LABELS, FITTED)
    committed = load_palette(COMMITTED)
    for name in FITTED:
        assert committed[name] == cal.fits[name].colour, name
    hist = load_histogram(COMMITTED)
    assert hist is not None and cal.histogram is not None
    assert hist.labels == cal.histogram.labels == FITTED
    assert hist.sigma_bins == cal.histogram.sigma_bins
    np.testing.assert_array_equal(hist.counts, cal.histogram.counts)


def test_the_histogram_beats_the_ellipses_on_grass_in_shadow_and_keeps_the_trees() -> None:
    """Held-out scenes with the campaign's suns (seeds 0-19, where the palette's ellipses
    left shadowed grass unlabelled or called it tree): the committed histogram labels grass
    far better and still finds nearly every tree pixel."""
    sc = load_scenario(scenario_path("paper"))
    cfg = load_config(ROOT / "config" / "agent.yaml")
    hist = ColorSegmenter(load_palette(COMMITTED), histogram=load_histogram(COMMITTED))
    ellipses = ColorSegmenter(load_palette(COMMITTED))
    scores = {"hist": SegmentationScore(FITTED), "ellipses": SegmentationScore(FITTED)}
    tree = RAY_LABELS.index("tree")
    found = total = 0
    for img, lab in labelled_frames(sc, cfg.camera, [0, 2, 7, 18], 6):
        p = hist.segment(img, FITTED)
        scores["hist"].add(p, lab, RAY_LABELS)
        scores["ellipses"].add(ellipses.segment(img, FITTED), lab, RAY_LABELS)
        found += int(((p[..., FITTED.index("tree")] > 0.5) & (lab == tree)).sum())
        total += int((lab == tree).sum())
    h, e = scores["hist"].iou(), scores["ellipses"].iou()
    assert h["grass"] is not None and e["grass"] is not None
    assert h["grass"] > e["grass"] + 0.05 and h["grass"] > 0.95, (h, e)
    assert found / total > 0.95, found / total


def test_a_colour_the_histogram_never_saw_takes_the_ellipses_and_a_seen_one_its_counts() -> None:
    """The pseudo-count's weight goes to the palette's ellipses: bright red (outside every
    fitted frame) is a stop sign as the ellipses say, grey seen thousands of times keeps its
    counts; without the prior the unseen red is no label."""
    from agent.perception.histogram import ColourHistogram, colour_cells, fit_histogram
    from agent.perception.palette import LabelColour

    grey = np.full((32, 32, 3), 150, np.uint8)
    hist = fit_histogram([grey], [np.zeros((32, 32), np.uint8)], ["sidewalk"], ["sidewalk"])
    full = ColourHistogram(("sidewalk", "stop_sign"), np.vstack([hist.counts[:1], 0 * hist.counts]))
    pal = {
        "sidewalk": LabelColour((150, 150, 150), 90.0, 20.0, 30.0),
        "stop_sign": LabelColour((30, 30, 200), 8.0, 40.0, 60.0),
    }
    labels = ("sidewalk", "stop_sign")
    red = np.zeros((1, 1, 3), np.uint8)
    red[:] = (40, 35, 235)  # brighter than the palette's sign
    cell_red, cell_grey = int(colour_cells(red)[0, 0]), int(colour_cells(grey)[0, 0])
    with_prior = ColorSegmenter(pal, histogram=full)._lut(labels)
    assert with_prior[1, cell_red] > 0.5, with_prior[:, cell_red]
    assert with_prior[0, cell_grey] > 0.99
    without = full.lut(labels)
    assert without[1, cell_red] == 0.0
    with pytest.raises(ValueError, match="prior has shape"):
        full.lut(labels, np.zeros((1, 3)))


def test_a_stop_sign_in_a_brighter_sun_than_any_fitted_is_still_seen() -> None:
    """Campaign seed 153's sun lights the plate brighter than every fitting frame: the
    histogram alone labelled 59 of its 1137 pixels at 4 m and the flight passed the sign
    unmapped (R4.1 on the truth); with the ellipses as the prior it finds most of them."""
    from agent.evaluation.campaign import randomised
    from sitl.camera_stream import _raycaster
    from sitl.world import Scene

    sc = load_scenario(scenario_path("paper"))
    cfg = load_config(ROOT / "config" / "agent.yaml")
    seg = ColorSegmenter(load_palette(COMMITTED), histogram=load_histogram(COMMITTED))
    scene = Scene(randomised(sc, 153), seed=153)
    rr = _raycaster(scene, cfg.camera, 153)
    (sn, se) = scene.stop_signs[0]
    img, lab = rr.render(sn - 4.0, se, -sc.altitude_m, 0.0)
    truth = lab == RAY_LABELS.index("stop_sign")
    found = seg.segment(img, FITTED)[..., FITTED.index("stop_sign")] > 0.5
    assert truth.sum() > 500
    assert (found & truth).sum() > 0.5 * truth.sum(), ((found & truth).sum(), truth.sum())


def test_calibrate_command_writes_a_palette_the_config_loads(tmp_path: Path) -> None:
    sc = load_scenario(scenario_path("paper"))
    cfg = load_config(ROOT / "config" / "agent.yaml")
    write_frames(sc, cfg.camera, [1000, 1001], 3, tmp_path / "f")
    out = tmp_path / "pal.yaml"
    r = CliRunner().invoke(
        app,
        [
            "perception",
            "calibrate",
            str(tmp_path / "f" / "frames"),
            str(tmp_path / "f" / "labels"),
            "--out",
            str(out),
            "--only",
            ",".join(FITTED),
        ],
    )
    assert r.exit_code == 0, r.output
    assert set(load_palette(out)) == set(FITTED)
    conf = tmp_path / "agent.yaml"
    conf.write_text(f"segmenter: {{palette: {out.name}}}\n")
    assert load_config(conf).segmenter.palette == out.resolve()
    r = CliRunner().invoke(
        app, ["perception", "calibrate", str(tmp_path), str(tmp_path), "--out", str(out)]
    )
    assert r.exit_code == 2 and "names.txt" in r.output


def test_bad_palettes_are_refused_with_the_file_line_and_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("labels:\n  grass: {bgr: [1, 2], hue_spread: 5, sat_spread: 5, val_spread: 5}\n")
    with pytest.raises(PaletteError, match=r"bad.yaml:2: labels.grass.bgr: three integers"):
        load_palette(bad)
    conf = tmp_path / "agent.yaml"
    conf.write_text("segmenter:\n  palette: missing.yaml\n")
    with pytest.raises(ConfigError, match=r"agent.yaml:2: segmenter.palette: file not found"):
        load_config(conf)
    conf.write_text("segmenter:\n  palette: bad.yaml\n")
    with pytest.raises(ConfigError, match=r"segmenter.palette.*invalid palette"):
        load_config(conf)
    good = "labels:\n  grass: {bgr: [1, 2, 3], hue_spread: 5, sat_spread: 5, val_spread: 5}\n"
    bad.write_text(good + "histogram: {file: nope.npz}\n")
    with pytest.raises(PaletteError, match=r"bad.yaml:3: histogram.file: .*not a colour histogram"):
        load_histogram(bad)
    (tmp_path / "short.npz").write_bytes(b"")
    np.savez(tmp_path / "short.npz", labels=np.array(["grass"]), counts=np.zeros((2, 5), int))
    bad.write_text(good + "histogram: {file: short.npz}\n")
    with pytest.raises(PaletteError, match=r"histogram.file: .*expected integer counts"):
        load_histogram(bad)
    with pytest.raises(ConfigError, match=r"segmenter.palette.*invalid palette"):
        load_config(conf)


def test_a_histogram_without_a_label_is_refused_by_the_segmenter() -> None:
    from agent.perception.segmenter import SegmenterError

    seg = ColorSegmenter(load_palette(COMMITTED), histogram=load_histogram(COMMITTED))
    with pytest.raises(SegmenterError, match="no label \\['road'\\]"):
        seg.segment(np.zeros((8, 8, 3), np.uint8), ("grass", "road"))


def test_the_agent_segments_with_the_committed_histogram() -> None:
    from agent.service import make_segmenter

    seg = make_segmenter(load_config(ROOT / "config" / "agent.yaml"))
    assert isinstance(seg, ColorSegmenter) and seg.histogram is not None
    assert seg.histogram.labels == FITTED
