"""CLIPSeg checkpoints built locally (no weights can be downloaded here): the real
architecture or a tiny one, random weights, a character-level CLIP tokenizer, saved with
`save_pretrained` so they load through the production `from_pretrained` path."""

from __future__ import annotations

import json
import string
from pathlib import Path
from typing import Any


def save_checkpoint(folder: Path, config: Any, image_size: int = 352, seed: int = 0) -> Path:
    import torch
    from transformers import (
        CLIPSegForImageSegmentation,
        CLIPSegProcessor,
        CLIPTokenizer,
        ViTImageProcessor,
    )

    folder.mkdir(parents=True, exist_ok=True)
    vocab = char_vocab()
    (folder / "vocab.json").write_text(json.dumps(vocab))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    tok = CLIPTokenizer(str(folder / "vocab.json"), str(folder / "merges.txt"))
    torch.manual_seed(seed)
    CLIPSegForImageSegmentation(config).eval().save_pretrained(folder)
    CLIPSegProcessor(
        image_processor=ViTImageProcessor(
            size={"height": image_size, "width": image_size},
            image_mean=[0.485, 0.456, 0.406],
            image_std=[0.229, 0.224, 0.225],
        ),
        tokenizer=tok,
    ).save_pretrained(folder)
    return folder


def char_vocab() -> dict[str, int]:
    """Letters, space and punctuation, each also as a word end, plus CLIP's two specials."""
    vocab: dict[str, int] = {}
    for c in [*string.ascii_lowercase, " ", "'", "-"]:
        vocab.setdefault(c, len(vocab))
        vocab.setdefault(c + "</w>", len(vocab))
    for special in ("<|startoftext|>", "<|endoftext|>"):
        vocab[special] = len(vocab)
    return vocab


def real_size(folder: Path) -> Path:
    """CLIPSeg rd64-refined's shape: ViT-B/16, 12 layers, reduce_dim 64, refined decoder."""
    from transformers import CLIPSegConfig

    return save_checkpoint(folder, CLIPSegConfig(use_complex_transposed_convolution=True))


def tiny(
    folder: Path,
    image_size: int = 352,
    extract_layers: tuple[int, ...] = (0, 1, 2),
    complex_head: bool = False,
) -> Path:
    """A few layers and small hidden sizes: the same code paths in well under a second
    (`complex_head`: rd64-refined's convolution + two transposed convolutions)."""
    from transformers import CLIPSegConfig

    vocab = char_vocab()
    config = CLIPSegConfig(
        text_config={
            "vocab_size": len(vocab),
            "hidden_size": 32,
            "intermediate_size": 37,
            "num_hidden_layers": 2,
            "num_attention_heads": 2,
            "max_position_embeddings": 77,
            "bos_token_id": vocab["<|startoftext|>"],
            "eos_token_id": vocab["<|endoftext|>"],
            "pad_token_id": vocab["<|endoftext|>"],
        },
        vision_config={
            "hidden_size": 32,
            "intermediate_size": 37,
            "num_hidden_layers": 3,
            "num_attention_heads": 2,
            "image_size": 224,
            "patch_size": 32,
        },
        projection_dim=16,
        extract_layers=list(extract_layers),
        use_complex_transposed_convolution=complex_head,
        reduce_dim=16,
        decoder_num_attention_heads=2,
        decoder_intermediate_size=32,
    )
    return save_checkpoint(folder, config, image_size)
