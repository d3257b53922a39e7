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


class Subsample(nn.Module):
    """Every ``stride``-th row and column (what a 1x1 conv with that stride reads)."""

    def __init__(self, stride: int) -> None:
        super().__init__()
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x if self.stride == 1 else x[:, :, :: self.stride, :: self.stride]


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
        # CLIPort's shortcut is a stride-2 1x1 conv; subsampling first and a stride-1 1x1 conv is the
        # same map, and sidesteps a oneDNN crash (torch 2.14 CPU, channels_last, e.g. 8 -> 16
        # channels) in the strided 1x1 conv's weight gradient.
        self.shortcut = (
            nn.Sequential(Subsample(stride), nn.Conv2d(in_ch, out_ch, 1, bias=False), make_norm(norm, out_ch))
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


def init_weights(module: nn.Module) -> None:
    """He-normal convolutions and zero-initialised residual branches, for every block in ``module``.

    PyTorch's default conv init (kaiming-uniform with a = sqrt(5)) shrinks activations ~2.4x per
    level: without normalisation (CLIPort's default) a fresh 40-layer stream outputs ~1e-5 and
    training sits on a plateau. With the last conv of each residual branch at zero, every block
    starts as its shortcut, so the signal keeps its scale through the whole stream (Goyal et al.
    2017, torchvision's ``zero_init_residual``).
    """
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    for m in module.modules():
        if isinstance(m, Bottleneck):
            nn.init.zeros_(m.body[-2].weight)


def resize_to(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize of ``(N, C, h, w)`` to ``size`` (a no-op when it already matches).

    Decoders upsample to the exact size of the encoder level they meet rather than by a fixed x2,
    so map sizes that are not multiples of the total stride still line up.
    """
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)
