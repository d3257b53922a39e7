"""The spatial ("where") stream: a Transporter-style ResNet encoder-decoder on RGB-D.

Layout of CLIPort's ``ResNet45_10s`` (lateral variant): a 3x3 stem, one stride-1 level, then
stride-2 levels to 1/16; the decoder climbs back one level per stage. The feature map entering
each decoder stage (and the head) is returned as a *lateral* for the semantic stream.

One deliberate difference: CLIPort's last decoder stage upsamples to 2x the input and its output
is then interpolated back to 1x; here that stage stays at 1x (same layers and widths, ~4x fewer
multiply-adds in the last two levels, and no resampling of the final map).
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn

from cliport6d.models.blocks import Bottleneck, Conv2d, init_weights, make_norm, resize_to, stage
from cliport6d.models.combine import LanguageFusion, LanguageMatch


def level_sizes(size: tuple[int, int], n_levels: int) -> list[tuple[int, int]]:
    """Map sizes after 0, 1, ... ``n_levels - 1`` stride-2 3x3 convs (padding 1): ceil halving."""
    sizes = [tuple(size)]
    for _ in range(n_levels - 1):
        h, w = sizes[-1]
        sizes.append(((h + 1) // 2, (w + 1) // 2))
    return sizes


class SpatialStream(nn.Module):
    """Transporter ResNet on ``in_ch`` channels (RGB + height).

    ``widths[0]`` is the stem and first (stride-1) level; each further width is a stride-2 level.
    ``decoder_widths[j]`` is decoder stage ``j``; stage ``j`` upsamples to the size of encoder level
    ``len(widths) - 2 - j`` while there is one, then later stages stay at full resolution.

    ``forward(x (N, in_ch, H, W), lang (N, D) | None) -> (out (N, out_dim, H, W), laterals)`` where
    ``laterals`` are the ``len(decoder_widths) + 1`` maps entering each decoder stage and the head,
    coarse to fine.

    ``lang_dim`` (a one-stream model with language, no semantic stream to carry it): the sentence
    embedding is fused (``lang_fusion``) into the map entering every decoder stage, as CLIPort's
    semantic decoder fuses it before each up-block; the fused maps are the laterals. With
    ``lang_input`` > 0 the sentence also enters at the input: that many :class:`LanguageMatch`
    maps are appended to ``x`` before the stem.
    """

    def __init__(self, in_ch: int, out_dim: int, widths: Sequence[int], decoder_widths: Sequence[int],
                 head_width: int = 16, norm: str = "none", lang_dim: int | None = None,
                 lang_fusion: str = "mult", lang_input: int = 0) -> None:
        super().__init__()
        if len(widths) < 2 or len(decoder_widths) < len(widths) - 1:
            raise ValueError(
                f"spatial stream needs >= 2 encoder widths and >= len(widths) - 1 decoder widths to climb "
                f"back to full resolution; got widths={list(widths)}, decoder_widths={list(decoder_widths)}"
            )
        if lang_input and lang_dim is None:
            raise ValueError("lang_input maps need a sentence embedding (lang_dim)")
        self.match = LanguageMatch(in_ch, lang_dim, lang_input) if lang_input else None
        self.stem = nn.Sequential(Conv2d(in_ch + lang_input, widths[0], 3, padding=1), make_norm(norm, widths[0]), nn.ReLU(inplace=True))
        self.encoder = nn.ModuleList(
            stage(widths[max(i - 1, 0)], w, stride=1 if i == 0 else 2, norm=norm) for i, w in enumerate(widths)
        )
        chans = [widths[-1], *decoder_widths]
        self.decoder = nn.ModuleList(stage(chans[j], chans[j + 1], norm=norm) for j in range(len(decoder_widths)))
        # CLIPort's conv2: a projecting and an identity bottleneck with a narrow middle, no final ReLU.
        self.head = nn.Sequential(
            Bottleneck(decoder_widths[-1], head_width, out_dim, norm=norm, final_relu=False),
            Bottleneck(out_dim, head_width, out_dim, norm=norm, final_relu=False, project=False),
        )
        self.lang = (nn.ModuleList(LanguageFusion(lang_fusion, chans[j], lang_dim) for j in range(len(decoder_widths)))
                     if lang_dim is not None else None)
        self.lateral_channels: list[int] = chans
        self.n_levels = len(widths)
        init_weights(self)

    def forward(self, x: torch.Tensor, lang: torch.Tensor | None = None) -> tuple[torch.Tensor, list[torch.Tensor]]:
        sizes = level_sizes(tuple(x.shape[-2:]), self.n_levels)
        if self.match is not None:
            x = torch.cat([x, self.match(x, lang).to(x.dtype)], dim=1)
        x = self.stem(x)
        for layer in self.encoder:
            x = layer(x)
        laterals = []
        for j, layer in enumerate(self.decoder):
            if self.lang is not None:
                x = self.lang[j](x, lang)
            laterals.append(x)
            x = resize_to(layer(x), sizes[max(self.n_levels - 2 - j, 0)])
        laterals.append(x)
        return self.head(x), laterals
