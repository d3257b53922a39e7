"""Attention (pick): one stream network over the whole map -> a heatmap over (row, col).

Output channels: 1 pick logit, then (``pick_yaw``) ``n_rotations`` per-cell yaw-bin logits for the
first keypoint's grasp yaw (a parallel gripper needs one; CLIPort's suction pick used yaw 0), then
``feature_dim`` channels read by the 6-DoF heads at the chosen cell.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from cliport6d.models.streams import ClipFeatures, StreamNet


class Attention(nn.Module):
    """``forward(rgbd (B, 4, H, W), clip, lang) -> (logits (B, H, W), yaw (B, R, H, W) | None,
    features (B, F, H, W) | None)``."""

    def __init__(self, net: StreamNet, n_yaw: int, feature_dim: int) -> None:
        super().__init__()
        self.net, self.n_yaw, self.feature_dim = net, n_yaw, feature_dim

    @staticmethod
    def out_channels(n_yaw: int, feature_dim: int) -> int:
        return 1 + n_yaw + feature_dim

    def forward(self, rgbd: torch.Tensor, clip: ClipFeatures | None,
                lang: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        out = self.net(rgbd, clip, lang).float()
        yaw = out[:, 1:1 + self.n_yaw] if self.n_yaw else None
        feats = out[:, 1 + self.n_yaw:] if self.feature_dim else None
        return out[:, 0], yaw, feats
