"""The CLIPort / 6D-CLIPort model, built from a model config and a mode config.

``build_model(model_cfg, mode_cfg)`` -> :class:`CLIPort6D`; every variant (two-stream, Transporter,
CLIP-only, ablations) is this class with different config values.

Inputs (batch-first, B >= 1; (H, W) is the mode's ``HeightmapSpec.shape``):

* ``color (B, H, W, 3)`` uint8, or float in [0, 1];
* ``height (B, H, W)`` float, metres above the spec's z_min;
* ``instruction``: ``list[str]`` of length B (ignored by models without language).

Training labels (K = most keypoints in the batch, padded; see :meth:`CLIPort6D.loss`):
``kp_rc (B, K, 2)`` int64 (row, col); ``kp_yaw_bin (B, K)`` int64, absolute world-yaw bins
(``geometry.yaw_to_bin(yaw, n_rotations)``); ``kp_z (B, K)`` float32 metres above z_min;
``kp_roll_bin``/``kp_pitch_bin (B, K)`` int64 (``LabelSpec.roll_pitch_to_bin`` with the mode's
bins); ``kp_gripper (B, K)`` float32 (1 = closed); ``n_keypoints (B,)`` int64 (keypoint
``n_keypoints - 1`` is the last; default K). These are :func:`cliport6d.data.labels.encode`'s
``rc, yaw_bin, z, roll_bin, pitch_bin, gripper`` with a ``kp_`` prefix, stacked and padded.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, Iterator, Mapping, Sequence

import numpy as np
import torch
import torch.nn as nn

from cliport6d.geometry import HeightmapSpec, Pose, bin_to_yaw
from cliport6d.models import config as config_mod
from cliport6d.models.attention import Attention, RotatedYaw
from cliport6d.models.blocks import recast_saved_weights
from cliport6d.models.config import Settings
from cliport6d.models.decoder import KeypointDecoder, Scene, Step
from cliport6d.models.encoders import OpenClipCache, SentenceEncoder, build_language, build_visual
from cliport6d.models.errors import InputShapeError
from cliport6d.models.combine import LanguageRoles
from cliport6d.models.heads import PoseHeads
from cliport6d.models.losses import keypoint_losses
from cliport6d.models.streams import SEMANTIC, ClipFeatures, StreamNet
from cliport6d.models.transport import Transport


@dataclass(frozen=True)
class PredictedKeypoint:
    """One decoded keypoint. ``z`` metres above z_min (planar: the heightmap at the cell);
    angles in radians (planar: roll = pitch = 0); ``gripper``/``stop`` probabilities, None when
    that head is off (planar); ``position`` the world point (3,) via the spec."""

    row: int
    col: int
    yaw_bin: int
    yaw: float
    z: float
    roll: float
    pitch: float
    gripper: float | None
    stop: float | None
    position: np.ndarray

    @property
    def euler(self) -> np.ndarray:
        """(roll, pitch, yaw) in geometry's convention."""
        return np.array([self.roll, self.pitch, self.yaw])

    def pose(self) -> Pose:
        return Pose.from_euler(self.position, self.euler)


@dataclass
class Prediction:
    """:meth:`CLIPort6D.predict`'s result: per-sample keypoint sequences and the heatmaps behind them.

    ``attention (B, H, W)``: pick probabilities; ``transport``: one ``(B, n_rotations, H, W)``
    probability volume per later keypoint step (zeros for samples that had already stopped).
    """

    keypoints: list[list[PredictedKeypoint]]
    attention: torch.Tensor
    transport: list[torch.Tensor]


def build_model(model_cfg: Any, mode_cfg: Any) -> "CLIPort6D":
    """The model for ``model_cfg`` (``configs/model/*.yaml``) on ``mode_cfg``'s grid and switches."""
    return CLIPort6D(config_mod.resolve(model_cfg, mode_cfg))


class CLIPort6D(nn.Module):
    def __init__(self, settings: Settings) -> None:
        super().__init__()
        self.settings = settings
        cfg = settings.model
        self.spec: HeightmapSpec = settings.spec
        self.n_rotations: int = settings.n_rotations
        self.max_keypoints: int = settings.max_keypoints
        streams = cfg["streams"]
        seed = int(cfg["init_seed"])

        # Encoders first under their own seed, so their (possibly random, frozen) weights do not
        # depend on the trainable parts' sizes: a checkpoint can then rebuild rather than store them.
        self.visual: nn.Module | None = None
        self.language: SentenceEncoder | None = None
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            clip_cache = OpenClipCache()
            if SEMANTIC in streams:
                self.visual = build_visual(cfg["semantic"], clip_cache)
            if "language" in cfg:  # into the semantic stream, or the spatial decoder without one
                text = build_language(cfg["language"], clip_cache)
                self.language = None if text is None else SentenceEncoder(text, bool(cfg["language"]["freeze"]))
        self.visual_frozen = SEMANTIC in streams and bool(cfg["semantic"]["freeze"])
        for module, frozen in ((self.visual, self.visual_frozen), (self.language, self.language is not None and self.language.frozen)):
            if module is not None and frozen:
                module.requires_grad_(False)

        heads = settings.heads
        feat = cfg["heads"]["feature_dim"] if settings.any_pose_head else 0
        n_yaw = self.n_rotations if heads["pick_yaw"] else 0
        kd = cfg["transport"]["kernel_dim"]
        vis = (self.visual.out_channels, self.visual.skip_channels) if self.visual is not None else None
        roles = int(cfg["fusion"]["language_roles"])
        lang_dim = self.language.dim * (1 + roles) if self.language is not None else None
        z_range = self.spec.z_range
        crop = int(cfg["heads"]["pick_yaw_crop"])
        rotated_yaw = None
        if crop:  # config.resolve allows it only with heads.pick_yaw on
            with torch.random.fork_rng(devices=[]):  # its own seed: the other parts draw as without it
                torch.manual_seed(seed + 2)
                rotated_yaw = RotatedYaw(self.n_rotations, crop, z_range)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed + 1)

            def net(out_dim: int, fusion: str) -> StreamNet:
                return StreamNet(streams, out_dim, cfg, z_range, vis, lang_dim, fusion)

            attention = Attention(net(Attention.out_channels(n_yaw, feat), cfg["fusion"]["attention"]), n_yaw, feat,
                                  rotated_yaw)
            transport = Transport(net(kd + feat, cfg["fusion"]["transport"]), net(kd + feat, cfg["fusion"]["transport"]),
                                  self.n_rotations, cfg["crop_size"], kd, cfg["transport"]["query_rotation"],
                                  cfg["transport"]["correlation"], cfg["transport"]["query_microbatch"],
                                  cfg["transport"]["query_frame"])
            pose_heads = (
                PoseHeads(feat, cfg["heads"]["hidden"], self.max_keypoints, self.n_rotations, z_range, heads["z"],
                          settings.roll_pitch_bins, heads["gripper"], heads["stop"], lang_dim, cfg["heads"]["z_from"])
                if settings.any_pose_head else None
            )
            self.decoder = KeypointDecoder(attention, transport, pose_heads, self.max_keypoints, self.n_rotations)
            # after the decoder, so that a model without roles draws the same initial weights as before
            self.roles = LanguageRoles(self.language.dim, roles) if roles else None
        # oneDNN and cuDNN convolutions are fastest on NHWC; conv weights carry the format forward.
        self.to(memory_format=torch.channels_last)
        self.train()

    # -- bookkeeping ---------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return next(self.decoder.parameters()).device

    def frozen_modules(self) -> dict[str, nn.Module]:
        """Named submodules whose weights never train (the state-dict prefix is the name)."""
        out = {}
        if self.visual is not None and self.visual_frozen:
            out["visual"] = self.visual
        if self.language is not None and self.language.frozen:
            out["language"] = self.language
        return out

    def trainable_parameters(self) -> Iterator[nn.Parameter]:
        return (p for p in self.parameters() if p.requires_grad)

    def train(self, mode: bool = True) -> "CLIPort6D":
        super().train(mode)
        for module in self.frozen_modules().values():
            module.eval()  # frozen towers keep their BatchNorm statistics
        return self

    @contextlib.contextmanager
    def _autocast(self) -> Iterator[None]:
        """bf16 autocast where ``precision: bf16`` (or ``auto`` on a device with native bf16,
        :func:`config_mod.uses_bf16`); when it trains, backward re-casts the weights rather than
        keeping their bf16 copies (:func:`recast_saved_weights`)."""
        bf16 = config_mod.uses_bf16(self.settings.model["precision"], self.device.type)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=bf16), \
                (recast_saved_weights() if bf16 and torch.is_grad_enabled() else contextlib.nullcontext()):
            yield

    # -- inputs --------------------------------------------------------------------------------
    def _clip(self, rgb: torch.Tensor) -> ClipFeatures | None:
        """CLIP features of ``(N, 3, h, w)`` RGB in [0, 1] (no gradient through a frozen tower)."""
        if self.visual is None:
            return None
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.visual_frozen):
            return self.visual(rgb.contiguous(memory_format=torch.channels_last))

    def encode(self, color: Any, height: Any, instruction: Sequence[str] | None) -> Scene:
        """Check and convert raw inputs (see module docstring) into a :class:`Scene`."""
        h, w = self.spec.shape
        color = torch.as_tensor(color, device=self.device)
        height = torch.as_tensor(height, device=self.device)
        if color.dim() != 4 or tuple(color.shape[1:]) != (h, w, 3):
            raise InputShapeError(f"color must be (B, {h}, {w}, 3) for the spec's {h}x{w} grid; got {tuple(color.shape)}")
        b = color.shape[0]
        if tuple(height.shape) != (b, h, w):
            raise InputShapeError(f"height must be (B, H, W) = ({b}, {h}, {w}) like color; got {tuple(height.shape)}")
        if color.dtype == torch.uint8:
            rgb = color.float() / 255.0
        elif color.is_floating_point():
            rgb = color.float()
            if b and (rgb.min() < 0 or rgb.max() > 1):
                raise InputShapeError(f"float color must lie in [0, 1] (pass uint8 for 0-255); got range [{rgb.min():.3g}, {rgb.max():.3g}]")
        else:
            raise InputShapeError(f"color must be uint8 or float in [0, 1]; got dtype {color.dtype}")
        if not height.is_floating_point():
            raise InputShapeError(f"height must be float metres above z_min; got dtype {height.dtype}")
        rgbd = torch.cat([rgb.permute(0, 3, 1, 2), height.float()[:, None]], dim=1)
        lang = None
        if self.language is not None:
            if isinstance(instruction, str) or instruction is None or len(instruction) != b:
                got = "a str" if isinstance(instruction, str) else ("None" if instruction is None else f"{len(instruction)} items")
                raise InputShapeError(f"instruction must be a list of {b} strings (one per sample); got {got}")
        inputs = self.settings.model["input"]
        if inputs["blank_image"]:  # the language-only ablation
            rgbd = torch.zeros_like(rgbd)
        if self.language is not None:
            texts = [""] * b if inputs["blank_instruction"] else [str(t) for t in instruction]  # vision-only ablation
            lang = self.language(texts)
            if self.roles is not None:  # the sentence embedding, then each role's pooled tokens
                lang = torch.cat([lang, self.roles(*self.language.tokens(texts))], dim=1)
        rgbd = rgbd.contiguous(memory_format=torch.channels_last)
        with self._autocast():
            clip = self._clip(rgbd[:, :3])
        return Scene(rgbd, lang, clip, self._clip)

    def _labels(self, batch: Mapping[str, Any], b: int) -> dict[str, torch.Tensor]:
        """Check the label tensors of ``batch`` against the spec and the enabled heads."""
        heads = self.settings.heads
        need = {"kp_rc": torch.int64, "kp_yaw_bin": torch.int64}
        if heads["z"]:
            need["kp_z"] = torch.float32
        if heads["roll_pitch"]:
            need |= {"kp_roll_bin": torch.int64, "kp_pitch_bin": torch.int64}
        if heads["gripper"]:
            need["kp_gripper"] = torch.float32
        if heads["stop"]:
            need["n_keypoints"] = torch.int64
        missing = [k for k in need if k not in batch]
        if missing:
            raise InputShapeError(f"batch lacks labels {missing} (needed by this model's heads)")
        out = {k: torch.as_tensor(batch[k], device=self.device) for k in need}
        rc = out["kp_rc"]
        if rc.dim() != 3 or rc.shape[0] != b or rc.shape[2] != 2:
            raise InputShapeError(f"kp_rc must be (B, K, 2) = ({b}, K, 2) int64 (row, col); got {tuple(rc.shape)}")
        k = rc.shape[1]
        n = torch.as_tensor(batch.get("n_keypoints", torch.full((b,), k)), device=self.device)
        out["n_keypoints"] = n
        for name, dtype in need.items():
            t = out[name]
            shape = (b, k, 2) if name == "kp_rc" else (b,) if name == "n_keypoints" else (b, k)
            if tuple(t.shape) != shape:
                raise InputShapeError(f"{name} must be {shape} (B, K from kp_rc); got {tuple(t.shape)}")
            if (dtype == torch.int64) != (not t.is_floating_point()):
                raise InputShapeError(f"{name} must be {'an integer' if dtype == torch.int64 else 'a float'} tensor; got {t.dtype}")
            out[name] = t.to(dtype)
        if tuple(n.shape) != (b,) or n.is_floating_point():
            raise InputShapeError(f"n_keypoints must be ({b},) int64; got {tuple(n.shape)} {n.dtype}")
        out["n_keypoints"] = n = n.long()
        if k < 1 or k > self.max_keypoints or (n < 1).any() or (n > k).any():
            raise InputShapeError(f"need 1 <= n_keypoints <= K = {k} <= max_keypoints = {self.max_keypoints}; got n_keypoints {n.tolist()}")
        valid = torch.arange(k, device=self.device)[None] < n[:, None]
        h, w = self.spec.shape
        bounds = {"kp_rc": None, "kp_yaw_bin": self.n_rotations, "kp_roll_bin": self.settings.roll_pitch_bins,
                  "kp_pitch_bin": self.settings.roll_pitch_bins}
        for name, hi in bounds.items():
            if name not in out:
                continue
            t = out[name][valid]
            limit = torch.tensor([h, w], device=self.device) if hi is None else hi
            if t.numel() and ((t < 0).any() or (t >= limit).any()):
                raise InputShapeError(f"{name} has labelled values outside [0, {limit.tolist() if hi is None else hi}); "
                                      f"range [{t.min().item()}, {t.max().item()}]")
        # Padded entries may hold anything; make them valid indices so gathers never fail.
        for name in ("kp_rc", "kp_yaw_bin", "kp_roll_bin", "kp_pitch_bin"):
            if name in out:
                out[name] = torch.where(valid[..., None] if name == "kp_rc" else valid, out[name], 0)
        return out

    # -- training ------------------------------------------------------------------------------
    def loss(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """``batch`` holds ``color``, ``height``, ``instruction`` and the label tensors of the module
        docstring (those the enabled heads need; ``n_keypoints`` defaults to K for every sample).
        Returns ``(total, {"attention", "pick_yaw", "transport", "z", "roll", "pitch", "gripper",
        "stop": detached scalar})`` for the terms this model has."""
        for key in ("color", "height"):
            if key not in batch:
                raise InputShapeError(f"batch lacks {key!r}")
        scene = self.encode(batch["color"], batch["height"], batch.get("instruction"))
        labels = self._labels(batch, scene.rgbd.shape[0])
        with self._autocast():
            out = self.decoder.teacher_forced(scene, labels["kp_rc"], labels["kp_yaw_bin"], labels["n_keypoints"])
        return keypoint_losses(out, labels, self.settings.model["loss_weights"], self.spec.pixel_size)

    # -- inference -----------------------------------------------------------------------------
    @torch.no_grad()
    def predict(self, color: Any, height: Any, instruction: Sequence[str] | None) -> Prediction:
        """Greedy decoding (eval mode for the call): keypoints plus the heatmaps behind them."""
        was_training = self.training
        self.eval()
        try:
            scene = self.encode(color, height, instruction)
            with self._autocast():
                steps = self.decoder.greedy(scene, use_stop=self.settings.heads["stop"])
        finally:
            self.train(was_training)
        b = scene.rgbd.shape[0]
        h, w = self.spec.shape
        transport = []
        for step in steps[1:]:
            vol = step.probs.new_zeros(b, self.n_rotations, h, w)
            vol[step.index] = step.probs
            transport.append(vol)
        return Prediction(self._sequences(steps, scene.rgbd[:, 3], b), steps[0].probs, transport)

    def act(self, color: Any, height: Any, instruction: Sequence[str] | None) -> list[list[PredictedKeypoint]]:
        """Per-sample predicted keypoint sequences (planar: exactly 2); see :meth:`predict`."""
        return self.predict(color, height, instruction).keypoints

    def _sequences(self, steps: list[Step], height: torch.Tensor, b: int) -> list[list[PredictedKeypoint]]:
        to_angle = self.settings.labels.bin_to_roll_pitch
        seqs: list[list[PredictedKeypoint]] = [[] for _ in range(b)]
        for step in steps:
            rc = step.rc.cpu().numpy()
            yaw_bin = step.yaw_bin.cpu().numpy()
            index = step.index.cpu().numpy()
            hd = {k: v.float().cpu() for k, v in step.heads.items()}
            z = hd["z"].numpy() if "z" in hd else height[step.index, step.rc[:, 0], step.rc[:, 1]].cpu().numpy()
            roll = to_angle(hd["roll"].argmax(-1).numpy()) if "roll" in hd else np.zeros(len(index))
            pitch = to_angle(hd["pitch"].argmax(-1).numpy()) if "pitch" in hd else np.zeros(len(index))
            grip = hd["gripper"].sigmoid().numpy() if "gripper" in hd else None
            stop = hd["stop"].sigmoid().numpy() if "stop" in hd else None
            positions = self.spec.pixel_to_world(rc, z)
            for j, i in enumerate(index):
                seqs[i].append(PredictedKeypoint(
                    row=int(rc[j, 0]), col=int(rc[j, 1]), yaw_bin=int(yaw_bin[j]),
                    yaw=float(bin_to_yaw(yaw_bin[j], self.n_rotations)), z=float(z[j]), roll=float(roll[j]),
                    pitch=float(pitch[j]), gripper=None if grip is None else float(grip[j]),
                    stop=None if stop is None else float(stop[j]), position=positions[j],
                ))
        return seqs
