"""One fully-convolutional two-stream network: CLIPort's attention, transport-key or -query module.

Images travel as one raw ``rgbd (N, 4, H, W)`` tensor: RGB in [0, 1] and height in metres above
``z_min``; each stream normalises what it reads. The spatial stream sees RGB-D, the semantic
stream sees CLIP features of the RGB (computed once outside, so the attention and key networks
share one pass of the frozen tower) and the sentence embedding. Without a semantic stream, a
sentence embedding (``lang_dim``) enters the spatial stream's decoder instead, and with
``fusion.language_input`` also its input (:class:`~cliport6d.models.combine.LanguageMatch` maps).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import torch
import torch.nn as nn

from cliport6d.models.encoders import ClipNormalize
from cliport6d.models.combine import MapFusion
from cliport6d.models.spatial import SpatialStream
from cliport6d.models.semantic import SemanticStream

SPATIAL, SEMANTIC = "spatial", "semantic"
STREAMS = (SPATIAL, SEMANTIC)
ClipFeatures = tuple[torch.Tensor, list[torch.Tensor]]


class SpatialInput(nn.Module):
    """``rgbd (N, 4, H, W)`` -> the spatial stream's input: CLIP-normalised RGB, height / z_range."""

    def __init__(self, z_range: float) -> None:
        super().__init__()
        self.norm = ClipNormalize()
        self.z_range = float(z_range)

    def forward(self, rgbd: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.norm(rgbd[:, :3]), rgbd[:, 3:] / self.z_range], dim=1)


class StreamNet(nn.Module):
    """Spatial and/or semantic stream with ``out_dim`` output channels, fused by ``fusion``.

    ``forward(rgbd (N, 4, H, W), clip (prepool, skips) of rgbd's RGB or None, lang (N, D) or None)
    -> (N, out_dim, H, W)``.
    """

    def __init__(self, streams: Sequence[str], out_dim: int, cfg: Mapping[str, Any], z_range: float,
                 visual_channels: tuple[int, Sequence[int]] | None, lang_dim: int | None, fusion: str) -> None:
        super().__init__()
        self.spatial_input = SpatialInput(z_range) if SPATIAL in streams else None
        self.spatial = (
            SpatialStream(4, out_dim, cfg["spatial"]["widths"], cfg["spatial"]["decoder_widths"],
                          cfg["spatial"]["head_width"], cfg["norm"],
                          lang_dim if SEMANTIC not in streams else None, cfg["fusion"]["language"],
                          cfg["fusion"]["language_input"])
            if SPATIAL in streams else None
        )
        self.semantic = None
        if SEMANTIC in streams:
            lateral = self.spatial.lateral_channels if cfg["lateral"] else None
            self.semantic = SemanticStream(
                visual_channels[0], visual_channels[1], out_dim, cfg["semantic"]["decoder_widths"], lang_dim,
                cfg["fusion"]["language"], cfg["skip"], lateral, cfg["norm"],
            )
        self.fusion = MapFusion(fusion, out_dim) if self.spatial is not None and self.semantic is not None else None

    def forward(self, rgbd: torch.Tensor, clip: ClipFeatures | None, lang: torch.Tensor | None) -> torch.Tensor:
        size = tuple(rgbd.shape[-2:])
        laterals = None
        out = None
        if self.spatial is not None:
            out, laterals = self.spatial(self.spatial_input(rgbd), lang if self.spatial.lang is not None else None)
        if self.semantic is not None:
            sem = self.semantic(clip[0], clip[1], lang, laterals if self.semantic.laterals is not None else None, size)
            out = sem if out is None else self.fusion(out, sem)
        return out
