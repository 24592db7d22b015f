"""CLIPSeg's inference without the work the standard call repeats or wastes.

Exact rewrites of the model's own computation (same weights, same modules; the tests compare
them with `model.clip` and `model.decoder` on random weights):

- `VisionTrunk` runs the vision encoder only up to the deepest layer the decoder reads
  (rd64's extract layers 3, 6, 9: 10 of 12 layers) and returns those hidden states; the last
  layers and the pooled output feed nothing CLIPSeg's decoder uses.
- `decode` runs the decoder for n prompts on ONE image: the per-layer `reduces` projections
  are computed once for the image and broadcast (the standard decoder computes them on n
  copies), and each `ConvTranspose2d` whose kernel equals its stride (non-overlapping
  patches) is one matrix product and a reshape (PyTorch's CPU transposed convolution took
  130 ms of a 265 ms decoder call for 5 prompts on this CPU).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn


class VisionTrunk(nn.Module):
    """pixel_values (1, 3, H, W) -> the hidden states after each of `extract_layers`."""

    def __init__(self, vision_model: Any, extract_layers: Sequence[int]) -> None:
        super().__init__()
        self.embeddings = vision_model.embeddings
        self.pre_layrnorm = vision_model.pre_layrnorm
        self.extract = tuple(int(i) for i in extract_layers)
        self.layers = nn.ModuleList(list(vision_model.encoder.layers)[: max(self.extract) + 1])

    def forward(self, pixel_values: torch.Tensor) -> tuple[torch.Tensor, ...]:
        h = self.pre_layrnorm(self.embeddings(pixel_values, interpolate_pos_encoding=True))
        out = []
        for i, layer in enumerate(self.layers):
            h = _first(layer(h, None))
            if i in self.extract:
                out.append(h)
        return tuple(out)


def _first(x: torch.Tensor | tuple[torch.Tensor, ...]) -> torch.Tensor:
    return x[0] if isinstance(x, tuple) else x


def decode(decoder: Any, acts: Sequence[torch.Tensor], emb: torch.Tensor) -> torch.Tensor:
    """CLIPSegDecoder.forward for one image's activations (each (1, T, D)) and n prompt
    embeddings (n, P) -> logits (n, H, W)."""
    output: torch.Tensor | None = None
    for i, (act, layer, reduce) in enumerate(
        zip(list(acts)[::-1], decoder.layers, decoder.reduces, strict=False)
    ):
        r = reduce(act)
        output = r if output is None else r + output
        if i == decoder.conditional_layer:
            output = decoder.film_mul(emb)[:, None, :] * output + decoder.film_add(emb)[:, None, :]
        output = _first(layer(output, attention_mask=None))
    assert output is not None
    n = emb.shape[0]
    if output.shape[0] != n:  # the conditional layer came after every layer (never in CLIPSeg)
        output = output.expand(n, -1, -1)
    x = output[:, 1:, :].transpose(1, 2)
    side = math.isqrt(int(x.shape[2]))
    x = x.reshape(n, x.shape[1], side, side)
    head = decoder.transposed_convolution
    for module in list(head) if isinstance(head, nn.Sequential) else [head]:
        x = _patch_transpose(module, x) if _is_patch_transpose(module) else module(x)
    return x.squeeze(1)


def _is_patch_transpose(m: Any) -> bool:
    return (
        isinstance(m, nn.ConvTranspose2d)
        and tuple(m.kernel_size) == tuple(m.stride)
        and tuple(m.padding) == (0, 0)
        and tuple(m.output_padding) == (0, 0)
        and tuple(m.dilation) == (1, 1)
        and m.groups == 1
    )


def _patch_transpose(m: Any, x: torch.Tensor) -> torch.Tensor:
    """ConvTranspose2d with kernel == stride: every input pixel writes its own k x l patch."""
    n, c, h, w = x.shape
    o = m.out_channels
    kh, kw = m.kernel_size
    y = x.permute(0, 2, 3, 1).reshape(-1, c) @ m.weight.reshape(c, o * kh * kw)
    y = y.reshape(n, h, w, o, kh, kw).permute(0, 3, 1, 4, 2, 5).reshape(n, o, h * kh, w * kw)
    if m.bias is not None:
        y = y + m.bias[None, :, None, None]
    return y
