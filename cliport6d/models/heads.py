"""6-DoF heads read at a keypoint's chosen (row, col, yaw): z, roll and pitch bins, gripper, stop.

The input is the ``feature_dim`` head channels of the map that chose the keypoint at its cell
(attention for keypoint 0, transport key for later ones), the chosen query rotation's head
channels averaged over the crop (zeros for keypoint 0, which has no query), and the heightmap
value at the cell; learned embeddings of the keypoint index (the step context) and of the
absolute yaw bin, and a projection of the sentence embedding (what to do next -- open, tilt,
stop -- depends on the task as much as on the scene), are added after the first layer.

Parameterisation: z is regressed, scaled by the spec's z range, either as an offset from the map's
height at the cell (``z_from="height"``: "at the surface" is the zero output) or as metres above
z_min (``"table"``: the height stays an input, but a cell one off across an edge -- a cabinet's
front, a cup's rim -- no longer moves the output by the edge's height); roll and pitch are classified into the
mode's bins (a multimodal grasp-tilt distribution stays representable, which a regression is not).
"""

from __future__ import annotations

import torch
import torch.nn as nn

Z_FROM = ("height", "table")


class PoseHeads(nn.Module):
    """``forward(local (M, F), context (M, F), height (M,) m, step (M,), yaw_bin (M,), lang (M, D) | None)
    -> dict``.

    Output keys, those enabled: ``z (M,)`` metres above z_min, ``roll``/``pitch (M, bins)`` logits,
    ``gripper (M,)`` and ``stop (M,)`` logits.
    """

    def __init__(self, feature_dim: int, hidden: int, max_keypoints: int, n_rotations: int, z_range: float,
                 z: bool, roll_pitch_bins: int, gripper: bool, stop: bool, lang_dim: int | None,
                 z_from: str) -> None:
        super().__init__()
        if z_from not in Z_FROM:
            raise ValueError(f"unknown z_from {z_from!r}; expected one of {Z_FROM}")
        self.z_range = float(z_range)
        self.z_from_height = z_from == "height"
        self.inp = nn.Linear(2 * feature_dim + 1, hidden)
        self.step = nn.Embedding(max_keypoints, hidden)
        self.yaw = nn.Embedding(n_rotations, hidden)
        self.lang = nn.Linear(lang_dim, hidden) if lang_dim is not None else None
        self.trunk = nn.Sequential(nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        sizes = {"z": 1 if z else 0, "roll": roll_pitch_bins, "pitch": roll_pitch_bins,
                 "gripper": 1 if gripper else 0, "stop": 1 if stop else 0}
        self.outputs = nn.ModuleDict({k: nn.Linear(hidden, n) for k, n in sizes.items() if n})

    def forward(self, local: torch.Tensor, context: torch.Tensor, height: torch.Tensor, step: torch.Tensor,
                yaw_bin: torch.Tensor, lang: torch.Tensor | None) -> dict[str, torch.Tensor]:
        with torch.autocast(local.device.type, enabled=False):  # small and precision-sensitive: fp32
            x = torch.cat([local, context, (height / self.z_range)[:, None]], dim=1).float()
            h = self.inp(x) + self.step(step) + self.yaw(yaw_bin)
            if self.lang is not None:
                h = h + self.lang(lang.float())
            return self._outputs(self.trunk(h), height.float())

    def _outputs(self, h: torch.Tensor, height: torch.Tensor) -> dict[str, torch.Tensor]:
        out = {}
        for name, layer in self.outputs.items():
            y = layer(h)
            if name == "z":
                out[name] = self.z_range * y[:, 0] + (height if self.z_from_height else 0.0)
            elif name in ("gripper", "stop"):
                out[name] = y[:, 0]
            else:
                out[name] = y
        return out
