from __future__ import annotations

from pathlib import Path

import pytest

from .tiny_clipseg import build_tiny_clipseg


@pytest.fixture(scope="session")
def tiny_clipseg_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("torch")
    pytest.importorskip("transformers")
    return build_tiny_clipseg(tmp_path_factory.mktemp("models") / "tiny-clipseg")


@pytest.fixture(scope="session")
def refined_clipseg_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """rd64-refined's head (convolution + two transposed convolutions) and a trunk whose last
    layer the decoder does not read (extract layers 0 and 1 of 3)."""
    pytest.importorskip("torch")
    pytest.importorskip("transformers")
    return build_tiny_clipseg(
        tmp_path_factory.mktemp("models") / "refined-clipseg",
        extract_layers=(0, 1),
        complex_head=True,
    )
