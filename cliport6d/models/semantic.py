"""The semantic ("what") stream: CLIPort's language-conditioned U-Net decoder over CLIP features.

Mirrors CLIPort's ``CLIPLingUNetLat``: a 3x3 conv on the /32 pre-pool map, three up-blocks that
meet the CLIP tower's /16, /8, /4 skips (``skip``) with the sentence embedding fused before each
(``language``), then three bottleneck stages up to full resolution; after every one of the six
stages the spatial stream's lateral of the same resolution is fused in (``lateral``). As in
:mod:`cliport6d.models.spatial`, the last stage stays at 1x where CLIPort goes to 2x and back.
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn

from cliport6d.models.blocks import Conv2d, DoubleConv, init_weights, resize_to, stage
from cliport6d.models.combine import LanguageFusion
from cliport6d.models.spatial import level_sizes

N_STAGES = 6  # three up-blocks over CLIP's skips + three decoder stages; one lateral after each


class LateralConnection(nn.Module):
    """CLIPort's ``FusionConvLat``: concat a lateral, ReLU, 1x1 conv back to ``channels``."""

    def __init__(self, channels: int, lateral_channels: int) -> None:
        super().__init__()
        self.conv = nn.Sequential(nn.ReLU(), Conv2d(channels + lateral_channels, channels, 1, bias=False))

    def forward(self, x: torch.Tensor, lateral: torch.Tensor) -> torch.Tensor:
        return self.conv(torch.cat([x, resize_to(lateral, tuple(x.shape[-2:]))], dim=1))


class SemanticStream(nn.Module):
    """Trainable decoder over a CLIP tower's ``(prepool, [skip /16, /8, /4])``.

    ``widths`` has 7 entries: the conv on the pre-pool map, the three up-blocks, the three stages
    (CLIPort: 1024, 512, 256, 128, 64, 32, 16). ``lang_dim`` None means no language fusion;
    ``lateral_channels`` None means no laterals (else the spatial stream's 6 lateral widths).
    """

    def __init__(self, in_channels: int, skip_channels: Sequence[int], out_dim: int, widths: Sequence[int],
                 lang_dim: int | None, lang_fusion: str, skip: bool, lateral_channels: Sequence[int] | None,
                 norm: str = "none") -> None:
        super().__init__()
        if len(widths) != N_STAGES + 1:
            raise ValueError(f"semantic decoder_widths needs {N_STAGES + 1} entries; got {list(widths)}")
        if lateral_channels is not None and len(lateral_channels) != N_STAGES:
            raise ValueError(
                f"lateral connections need a spatial stream with {N_STAGES} lateral maps (5 encoder and 5 "
                f"decoder levels); it has {len(lateral_channels)}"
            )
        w = list(widths)
        self.skip = skip
        self.conv1 = nn.Sequential(Conv2d(in_channels, w[0], 3, padding=1, bias=False), nn.ReLU(inplace=True))
        ins = [w[i] + (skip_channels[i] if skip else 0) for i in range(3)]
        self.ups = nn.ModuleList(DoubleConv(ins[i], w[i + 1], ins[i] // 2, norm=norm) for i in range(3))
        self.stages = nn.ModuleList(stage(w[i], w[i + 1], norm=norm) for i in range(3, 6))
        self.lang = (
            nn.ModuleList(LanguageFusion(lang_fusion, w[i], lang_dim) for i in range(3)) if lang_dim is not None else None
        )
        self.laterals = (
            nn.ModuleList(LateralConnection(w[i + 1], lateral_channels[i]) for i in range(N_STAGES))
            if lateral_channels is not None else None
        )
        self.out = Conv2d(w[-1], out_dim, 1)
        init_weights(self)

    def forward(self, prepool: torch.Tensor, skips: Sequence[torch.Tensor], lang: torch.Tensor | None,
                laterals: Sequence[torch.Tensor] | None, size: tuple[int, int]) -> torch.Tensor:
        """``prepool (N, C, h, w)``, ``lang (N, D)``, ``laterals`` coarse to fine -> ``(N, out_dim, *size)``."""
        sizes = level_sizes(size, 6)  # /1, /2, ... /32
        x = self.conv1(prepool)
        for i in range(3):
            if self.lang is not None:
                x = self.lang[i](x, lang)
            x = resize_to(x, sizes[4 - i])
            if self.skip:
                x = torch.cat([skips[i].to(x.dtype), x], dim=1)
            x = self.ups[i](x)
            if self.laterals is not None:
                x = self.laterals[i](x, laterals[i])
        for j, layer in enumerate(self.stages):
            x = resize_to(layer(x), sizes[max(1 - j, 0)])
            if self.laterals is not None:
                x = self.laterals[3 + j](x, laterals[3 + j])
        return self.out(x)
