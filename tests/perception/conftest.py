from __future__ import annotations

from pathlib import Path

import pytest

from .tiny_clipseg import build_tiny_clipseg


@pytest.fixture(scope="session")
def tiny_clipseg_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("torch")
    pytest.importorskip("transformers")
    return build_tiny_clipseg(tmp_path_factory.mktemp("models") / "tiny-clipseg")
