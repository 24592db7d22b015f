"""A campaign worker makes its colour segmenter once per palette file, not per flight."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from agent.config import load_config
from agent.perception.color import ColorSegmenter
from sitl.agent_sim import colour_segmenter


def test_one_segmenter_per_palette_file_as_it_stands(tmp_path: Path):
    cfg = load_config("config/agent.yaml")
    assert cfg.segmenter.palette is not None
    shutil.copytree(Path(cfg.segmenter.palette).parent, tmp_path / "palettes")
    palette = tmp_path / "palettes" / Path(cfg.segmenter.palette).name
    cfg = cfg.model_copy(
        update={"segmenter": cfg.segmenter.model_copy(update={"palette": palette})}
    )
    a = colour_segmenter(cfg)
    assert isinstance(a, ColorSegmenter) and colour_segmenter(cfg) is a
    st = palette.stat()
    os.utime(palette, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # refitted
    b = colour_segmenter(cfg)
    assert b is not a and colour_segmenter(cfg) is b
