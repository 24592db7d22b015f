"""Agent config: defaults, environment overrides, errors with file/line or variable."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent.config import ConfigError, load_config

ROOT = Path(__file__).resolve().parents[2]
AGENT = ROOT / "config" / "agent.yaml"


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch):
    import os

    for k in list(os.environ):
        if k.startswith("SAFENAV_"):
            monkeypatch.delenv(k)


def test_shipped_config_loads():
    cfg = load_config(AGENT)
    assert cfg.vehicle.connection_url == "udpin://0.0.0.0:14540"
    assert cfg.rates.control_hz >= 20
    assert cfg.rules_file == (ROOT / "config" / "rules.yaml").resolve()
    assert cfg.camera.cx_px == cfg.camera.width_px / 2
    assert cfg.map.resolution_m == 0.25


def test_environment_overrides_the_file(monkeypatch):
    monkeypatch.setenv("SAFENAV_VEHICLE__CONNECTION_URL", "udpin://0.0.0.0:14550")
    monkeypatch.setenv("SAFENAV_RATES__CONTROL_HZ", "50")
    cfg = load_config(AGENT)
    assert cfg.vehicle.connection_url == "udpin://0.0.0.0:14550"
    assert cfg.rates.control_hz == 50


def test_bad_environment_value_names_the_variable(monkeypatch):
    monkeypatch.setenv("SAFENAV_RATES__CONTROL_HZ", "5")
    with pytest.raises(ConfigError) as e:
        load_config(AGENT)
    assert e.value.field == "SAFENAV_RATES__CONTROL_HZ"
    assert "greater than or equal to 20" in e.value.message


@pytest.mark.parametrize(
    ("old", "new", "field", "fragment"),
    [
        ("control_hz: 20 ", "control_hz: 10 ", "rates.control_hz", "greater than or equal to 20"),
        (
            "connection_url: udpin://0.0.0.0:14540",
            "connection_url: http://x",
            "vehicle.connection_url",
            "pattern",
        ),
        ("  width_px: 352", "  width_px: wide", "camera.width_px", "integer"),
        ("  backend: color", "  backend: yolo", "segmenter.backend", "'clipseg' or 'color'"),
        ("  level: info", "  levl: info", "logging.levl", "unknown key"),
        ("  resolution_m: 0.25", "  resolution_m: -1", "map.resolution_m", "greater than 0"),
    ],
)
def test_malformed_config(tmp_path, old, new, field, fragment):
    text = AGENT.read_text()
    assert old in text
    bad = text.replace(old, new, 1)
    p = tmp_path / "agent.yaml"
    p.write_text(bad)
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.field == field, str(e.value)
    assert fragment in e.value.message, str(e.value)
    assert e.value.line == bad[: bad.index(new)].count("\n") + 1


def test_truncated_config(tmp_path):
    p = tmp_path / "agent.yaml"
    p.write_text("vehicle:\n  connection_url: [udpin://0.0.0.0:14540\nrates:\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_config(p)


def test_int8_folders_resolve_against_the_config_and_a_missing_calibration_folder_refuses(
    tmp_path,
):
    (tmp_path / "frames").mkdir()
    p = tmp_path / "agent.yaml"
    p.write_text("segmenter:\n  int8_calibration_dir: frames\n  onnx_cache_dir: cache\n")
    cfg = load_config(p)
    assert cfg.segmenter.int8_calibration_dir == (tmp_path / "frames").resolve()
    assert cfg.segmenter.onnx_cache_dir == (tmp_path / "cache").resolve()
    p.write_text("segmenter:\n  dtype: int8\n  int8_calibration_dir: nope\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.line == 3 and "segmenter.int8_calibration_dir" in str(e.value)
