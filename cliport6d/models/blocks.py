"""Convolutional building blocks shared by the spatial and semantic streams.

The bottleneck blocks follow the Transporter / CLIPort ResNets (1x1 -> 3x3 -> 1x1 with a residual);
normalisation is chosen by name so a config can switch it for every block at once.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

NORMS = ("none", "batch", "group")


def make_norm(norm: str, channels: int) -> nn.Module:
    """``none`` (CLIPort's default ``batchnorm: False``), ``batch`` or ``group`` (8 groups or fewer)."""
    if norm == "none":
        return nn.Identity()
    if norm == "batch":
        return nn.BatchNorm2d(channels)
    if norm == "group":
        groups = next(g for g in (8, 4, 2, 1) if channels % g == 0)
        return nn.GroupNorm(groups, channels)
    raise ValueError(f"unknown norm {norm!r}; expected one of {NORMS}")


class Bottleneck(nn.Module):
    """1x1 -> 3x3 (stride) -> 1x1 with a residual; CLIPort's ``ConvBlock`` (``project=True``) or
    ``IdentityBlock`` (``project=False``, which needs ``in_ch == out_ch`` and stride 1)."""

    def __init__(self, in_ch: int, mid_ch: int, out_ch: int, stride: int = 1, norm: str = "none",
                 final_relu: bool = True, project: bool = True) -> None:
        super().__init__()
        if not project and (in_ch != out_ch or stride != 1):
            raise ValueError("an identity block needs in_ch == out_ch and stride 1")
        self.body = nn.Sequential(
            nn.Conv2d(in_ch, mid_ch, 1, bias=False), make_norm(norm, mid_ch), nn.ReLU(inplace=True),
            nn.Conv2d(mid_ch, mid_ch, 3, stride=stride, padding=1, bias=False), make_norm(norm, mid_ch), nn.ReLU(inplace=True),
            nn.Conv2d(mid_ch, out_ch, 1, bias=False), make_norm(norm, out_ch),
        )
        self.shortcut = (
            nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False), make_norm(norm, out_ch))
            if project else nn.Identity()
        )
        self.final_relu = final_relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.body(x) + self.shortcut(x)
        return F.relu(out) if self.final_relu else out


def stage(in_ch: int, out_ch: int, stride: int = 1, norm: str = "none", final_relu: bool = True) -> nn.Sequential:
    """A projecting block then an identity block: one level of the Transporter ResNet."""
    return nn.Sequential(
        Bottleneck(in_ch, out_ch, out_ch, stride=stride, norm=norm),
        Bottleneck(out_ch, out_ch, out_ch, norm=norm, final_relu=final_relu, project=False),
    )


class DoubleConv(nn.Module):
    """(3x3 conv -> norm -> ReLU) x 2, the U-Net block CLIPort's semantic decoder uses."""

    def __init__(self, in_ch: int, out_ch: int, mid_ch: int, norm: str = "none") -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(in_ch, mid_ch, 3, padding=1, bias=False), make_norm(norm, mid_ch), nn.ReLU(inplace=True),
            nn.Conv2d(mid_ch, out_ch, 3, padding=1, bias=False), make_norm(norm, out_ch), nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def resize_to(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize of ``(N, C, h, w)`` to ``size`` (a no-op when it already matches).

    Decoders upsample to the exact size of the encoder level they meet rather than by a fixed x2,
    so map sizes that are not multiples of the total stride still line up.
    """
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)
