"""Attention (pick): one stream network over the whole map -> a heatmap over (row, col).

Output channels: 1 pick logit, then (``pick_yaw``) ``n_rotations`` per-cell yaw-bin logits for the
first keypoint's grasp yaw (a parallel gripper needs one; CLIPort's suction pick used yaw 0), then
``feature_dim`` channels read by the 6-DoF heads at the chosen cell. With ``heads.pick_yaw_crop``
the yaw logits at the chosen cell add :class:`RotatedYaw`'s scores of the crop turned by each bin.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn

from cliport6d.models.streams import ClipFeatures, SpatialInput, StreamNet
from cliport6d.models.transport import rotated_crops, rotation_angles


class RotatedYaw(nn.Module):
    """Yaw-bin scores at chosen cells, equivariant by construction: ``forward(rgbd (B, 4, H, W),
    index (N,), rc (N, 2)) -> (N, R)``, one small network's score of the ``size`` x ``size`` crop
    around each cell turned back by each bin's yaw.

    Why: per-cell yaw logits of the attention map must learn each orientation of an object apart,
    and on 100 demos they learn none: their val loss stays at the log of the canonical window's bin
    count on put-blocks, stack-cubes and the pyramid (docs/experiments.md). Scoring every turned
    crop with one network, as the transport scores its turned queries, leaves it one thing to learn:
    how an object looks when the fingers are aligned with it. The attention map's logits are kept
    beside it for what no crop shows (the window the canonical labels choose).
    """

    def __init__(self, n_rotations: int, size: int, z_range: float, width: int = 16) -> None:
        super().__init__()
        if size < 3 or size % 2 == 0:
            raise ValueError(f"pick_yaw_crop must be odd and >= 3 (a crop centred on its cell); got {size}")
        self.size = size
        self.input = SpatialInput(z_range)
        self.register_buffer("angles", rotation_angles(n_rotations), persistent=False)
        side = math.ceil(math.ceil(size / 2) / 2)  # after two stride-2 convolutions
        self.net = nn.Sequential(
            nn.Conv2d(4, width, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(width, 2 * width, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(2 * width, 2 * width, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Flatten(), nn.Linear(2 * width * side * side, 1))

    def forward(self, rgbd: torch.Tensor, index: torch.Tensor, rc: torch.Tensor) -> torch.Tensor:
        # Crop r samples the map at cell + R(+yaw_r) @ offset: an object turned by yaw_r appears
        # unturned in it, so the scores turn with the scene (a world yaw of +yaw_r shifts them by r).
        crops = rotated_crops(self.input(rgbd[index]), rc, -self.angles, self.size)  # (N, R, 4, s, s)
        n, r = crops.shape[:2]
        return self.net(crops.flatten(0, 1)).view(n, r).float()


class Attention(nn.Module):
    """``forward(rgbd (B, 4, H, W), clip, lang) -> (logits (B, H, W), yaw (B, R, H, W) | None,
    features (B, F, H, W) | None)``."""

    def __init__(self, net: StreamNet, n_yaw: int, feature_dim: int, rotated_yaw: RotatedYaw | None = None) -> None:
        super().__init__()
        self.net, self.n_yaw, self.feature_dim = net, n_yaw, feature_dim
        self.rotated_yaw = rotated_yaw

    @staticmethod
    def out_channels(n_yaw: int, feature_dim: int) -> int:
        return 1 + n_yaw + feature_dim

    def forward(self, rgbd: torch.Tensor, clip: ClipFeatures | None,
                lang: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        out = self.net(rgbd, clip, lang).float()
        yaw = out[:, 1:1 + self.n_yaw] if self.n_yaw else None
        feats = out[:, 1 + self.n_yaw:] if self.feature_dim else None
        return out[:, 0], yaw, feats

    def yaw_at(self, yaw: torch.Tensor, rgbd: torch.Tensor, index: torch.Tensor, rc: torch.Tensor) -> torch.Tensor:
        """``(N, R)`` yaw-bin logits at cells ``rc (N, 2)`` of samples ``index (N,)``, from the
        per-cell ``yaw (B, R, H, W)`` of :meth:`forward` (and :class:`RotatedYaw` where on)."""
        out = yaw[index, :, rc[:, 0], rc[:, 1]]
        if self.rotated_yaw is not None:
            out = out + self.rotated_yaw(rgbd, index, rc)
        return out
