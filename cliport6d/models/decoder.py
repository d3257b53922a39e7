"""The keypoint decoder: a variable-length sequence of poses with a learned stop.

Keypoint 0 comes from the attention heatmap (its yaw from the per-cell yaw logits when
``pick_yaw``); keypoint ``k > 0`` from the transport volume with the query crop taken at keypoint
``k - 1``. The transport's rotation index ``r`` is, with its world-frame query (Transporter's), the yaw
*change* from keypoint ``k - 1``: ``yaw[k] = (yaw[k - 1] + r) mod n_rotations``; with the
gripper-frame query (``transport.query_frame``) it is ``yaw[k]`` itself.
The step context is a learned per-keypoint-index FiLM of the query channels (so two steps from the
same crop can differ) and a per-index embedding in the heads. Planar mode is this decoder with
exactly two keypoints and no pose heads.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import torch
import torch.nn as nn

from cliport6d.models.attention import Attention
from cliport6d.models.heads import PoseHeads
from cliport6d.models.streams import ClipFeatures
from cliport6d.models.transport import Queries, Transport


@dataclass
class Scene:
    """A batch's encoded inputs, shared by every decoder step.

    ``rgbd (B, 4, H, W)`` RGB in [0, 1] + height (m above z_min); ``lang (B, D)`` or None;
    ``clip`` the CLIP features of the whole map (None without a semantic stream); ``clip_fn`` maps
    ``(N, 3, h, w)`` RGB crops to their CLIP features (or None).
    """

    rgbd: torch.Tensor
    lang: torch.Tensor | None
    clip: ClipFeatures | None
    clip_fn: Callable[[torch.Tensor], ClipFeatures | None]


@dataclass
class TeacherForced:
    """Logits under teacher forcing, with the flat targets the losses need.

    ``attention (B, H*W)`` / ``attention_target (B,)``; ``pick_yaw (B, R)`` at the labelled cell or
    None; ``transport (N, R*H*W)`` / ``transport_target (N,)`` for the N labelled later keypoints;
    ``heads`` outputs for the M = B + N labelled keypoints, ordered as ``head_index`` (M, 2) (b, k).
    """

    attention: torch.Tensor
    attention_target: torch.Tensor
    pick_yaw: torch.Tensor | None
    transport: torch.Tensor
    transport_target: torch.Tensor
    head_index: torch.Tensor
    heads: dict[str, torch.Tensor] = field(default_factory=dict)


@dataclass
class Step:
    """One greedy decoding step for the samples ``index (n,)`` still going.

    ``rc (n, 2)``, ``yaw_bin (n,)`` absolute, ``heads`` outputs (z in metres; logits otherwise),
    ``probs`` the step's heatmap for those samples: ``(n, H, W)`` for keypoint 0, ``(n, R, H, W)`` later.
    """

    index: torch.Tensor
    rc: torch.Tensor
    yaw_bin: torch.Tensor
    heads: dict[str, torch.Tensor]
    probs: torch.Tensor


def _unravel(flat: torch.Tensor, shape: tuple[int, ...]) -> list[torch.Tensor]:
    out = []
    for size in reversed(shape):
        out.append(flat % size)
        flat = torch.div(flat, size, rounding_mode="floor")
    return out[::-1]


class KeypointDecoder(nn.Module):
    """Attention, transport and pose heads run as a keypoint sequence (module docstring).

    With ``pick_yaw`` off keypoint 0's yaw is 0 at inference, so later yaws come out relative to
    the pick's (CLIPort's suction convention); training still uses the labelled differences.
    """

    def __init__(self, attention: Attention, transport: Transport, heads: PoseHeads | None, max_keypoints: int,
                 n_rotations: int) -> None:
        super().__init__()
        self.attention, self.transport, self.heads = attention, transport, heads
        self.max_keypoints, self.n_rotations = max_keypoints, n_rotations
        self.film = nn.Embedding(max_keypoints, 2 * transport.kernel_dim)
        nn.init.zeros_(self.film.weight)

    # -- shared pieces -------------------------------------------------------------------------
    def _transport(self, scene: Scene, key: torch.Tensor, index: torch.Tensor, pivots: torch.Tensor,
                   pivot_yaws: torch.Tensor, step: torch.Tensor) -> tuple[Queries, torch.Tensor]:
        """Queries at ``pivots (N, 2)`` with yaw bins ``pivot_yaws (N,)`` and their ``(N, R, H, W)`` logits."""
        queries = self.transport.queries(scene.rgbd, index, pivots, pivot_yaws, scene.lang, scene.clip_fn)
        return queries, self.transport(key, queries, index, self.film(step))

    def rotation_index(self, yaw_bin: torch.Tensor | int, prev_yaw_bin: torch.Tensor | int) -> torch.Tensor | int:
        """The transport rotation index ``(N,)`` of keypoints of yaw bins ``yaw_bin (N,)`` after keypoints of
        ``prev_yaw_bin (N,)`` (or of one keypoint, as ints)."""
        return yaw_bin if self.transport.absolute else (yaw_bin - prev_yaw_bin) % self.n_rotations

    def yaw_of(self, rot: torch.Tensor | int, prev_yaw_bin: torch.Tensor | int) -> torch.Tensor | int:
        """The yaw bins ``(N,)`` of transport rotation indices ``rot (N,)`` after keypoints of
        ``prev_yaw_bin (N,)`` (or of one keypoint, as ints; inverse of :meth:`rotation_index`)."""
        return rot if self.transport.absolute else (prev_yaw_bin + rot) % self.n_rotations

    def _head_inputs(self, local_map: torch.Tensor, index: torch.Tensor, rc: torch.Tensor, height_map: torch.Tensor,
                     queries: Queries | None, rot: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(local, context, height) for cells ``rc (n, 2)`` of samples ``index (n,)``: ``local_map
        (B, F, H, W)`` at the cell, the pooled context of the chosen rotation ``rot (n,)`` of the n
        ``queries`` (zeros without queries), and the height map at the cell."""
        r, c = rc[:, 0], rc[:, 1]
        local = local_map[index, :, r, c]
        if queries is None:
            context = torch.zeros_like(local)
        else:
            context = queries.context[torch.arange(len(index), device=index.device), rot]
        return local, context, height_map[index, r, c]

    # -- training ------------------------------------------------------------------------------
    def teacher_forced(self, scene: Scene, rc: torch.Tensor, yaw_bin: torch.Tensor, n_keypoints: torch.Tensor) -> TeacherForced:
        """Logits for labelled keypoints ``rc (B, K, 2)``, ``yaw_bin (B, K)`` (absolute), ``n_keypoints (B,)``;
        each later keypoint's query crop is taken at its labelled predecessor."""
        b, k = rc.shape[:2]
        h, w = scene.rgbd.shape[-2:]
        device = rc.device
        att, att_yaw, att_feats = self.attention(scene.rgbd, scene.clip, scene.lang)
        batch = torch.arange(b, device=device)
        r0, c0 = rc[:, 0, 0], rc[:, 0, 1]
        pick_yaw = self.attention.yaw_at(att_yaw, scene.rgbd, batch, rc[:, 0]) if att_yaw is not None else None

        valid = torch.arange(k, device=device)[None] < n_keypoints[:, None]
        tb, tk = valid[:, 1:].nonzero(as_tuple=True)
        tk = tk + 1
        rot = self.rotation_index(yaw_bin[tb, tk], yaw_bin[tb, tk - 1])
        transport = att.new_zeros(0, self.n_rotations * h * w)
        queries = key = None
        if len(tb):
            key = self.transport.key(scene.rgbd, scene.clip, scene.lang).float()
            queries, logits = self._transport(scene, key, tb, rc[tb, tk - 1], yaw_bin[tb, tk - 1], tk)
            transport = logits.flatten(1)
        target = (rot * h + rc[tb, tk, 0]) * w + rc[tb, tk, 1]
        out = TeacherForced(att.flatten(1), r0 * w + c0, pick_yaw, transport, target,
                            torch.cat([torch.stack([batch, torch.zeros_like(batch)], 1), torch.stack([tb, tk], 1)]))
        if self.heads is not None:
            height = scene.rgbd[:, 3]
            parts = [self._head_inputs(att_feats, batch, rc[:, 0], height, None, None)]
            if len(tb):
                parts.append(self._head_inputs(key[:, self.transport.kernel_dim:], tb, rc[tb, tk], height, queries, rot))
            local, context, hgt = (torch.cat(p) for p in zip(*parts))
            idx = out.head_index
            lang = None if scene.lang is None else scene.lang[idx[:, 0]]
            out.heads = self.heads(local, context, hgt, idx[:, 1], yaw_bin[idx[:, 0], idx[:, 1]], lang)
        return out

    # -- inference -----------------------------------------------------------------------------
    def greedy(self, scene: Scene, use_stop: bool) -> list[Step]:
        """Argmax decoding: keypoint 0 from attention, then transport from the previous keypoint,
        until each sample's stop probability exceeds 0.5 (``use_stop``) or ``max_keypoints``."""
        rgbd = scene.rgbd
        b, _, h, w = rgbd.shape
        device = rgbd.device
        height = rgbd[:, 3]
        batch = torch.arange(b, device=device)
        att, att_yaw, att_feats = self.attention(rgbd, scene.clip, scene.lang)
        probs = att.flatten(1).softmax(-1)
        r, c = _unravel(probs.argmax(-1), (h, w))
        rc = torch.stack([r, c], 1)
        yaw = self.attention.yaw_at(att_yaw, rgbd, batch, rc).argmax(-1) if att_yaw is not None else torch.zeros_like(r)
        heads = {}
        if self.heads is not None:
            heads = self.heads(*self._head_inputs(att_feats, batch, rc, height, None, None), torch.zeros_like(r), yaw, scene.lang)
        steps = [Step(batch, rc, yaw, heads, probs.view(b, h, w))]
        prev_rc, prev_yaw = rc.clone(), yaw.clone()
        alive = torch.ones(b, dtype=torch.bool, device=device)
        key = None
        for k in range(1, self.max_keypoints):
            if use_stop:
                alive[steps[-1].index[steps[-1].heads["stop"].sigmoid() > 0.5]] = False
            index = alive.nonzero()[:, 0]
            if not len(index):
                break
            if key is None:
                key = self.transport.key(rgbd, scene.clip, scene.lang).float()
            step = torch.full_like(index, k)
            queries, logits = self._transport(scene, key, index, prev_rc[index], prev_yaw[index], step)
            probs = logits.flatten(1).softmax(-1)
            rot, r, c = _unravel(probs.argmax(-1), (self.n_rotations, h, w))
            rc = torch.stack([r, c], 1)
            yaw = self.yaw_of(rot, prev_yaw[index])
            heads = {}
            if self.heads is not None:
                local, context, hgt = self._head_inputs(key[:, self.transport.kernel_dim:], index, rc, height, queries, rot)
                heads = self.heads(local, context, hgt, step, yaw, None if scene.lang is None else scene.lang[index])
            steps.append(Step(index, rc, yaw, heads, probs.view(-1, self.n_rotations, h, w)))
            prev_rc[index], prev_yaw[index] = rc, yaw
        return steps
