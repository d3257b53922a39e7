"""Model config checking and its merge with the mode config.

The model config (Hydra group ``model``, one yaml per variant under ``configs/model/``) holds every
architectural option; the yaml is the one source of the values. The one exception is
:data:`LATER_KEYS`: options added after checkpoints were written, filled in (with the value that
reproduces the older model) only where a stored config lacks them.
The mode config (``configs/mode/*.yaml``) owns the geometry and the discretisation the labels use:
``heightmap`` (-> :class:`~cliport6d.geometry.HeightmapSpec`), ``sixdof``, ``max_keypoints``,
``n_rotations``, ``roll_pitch_bins`` (together a :class:`cliport6d.data.labels.LabelSpec`). Model
keys that repeat a mode value (``n_rotations``, ``max_keypoints``, ``heads.roll_pitch_bins``) are
``null`` to take the mode's, or must equal it: the data code bins its labels with the mode's.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Mapping

import torch

from cliport6d.data.labels import LabelSpec
from cliport6d.geometry import HeightmapSpec, SpecError
from cliport6d.models.blocks import NORMS
from cliport6d.models.encoders import LANGUAGE_ENCODERS, VISUAL_BACKBONES
from cliport6d.models.errors import ModelConfigError
from cliport6d.models.combine import LANGUAGE_FUSIONS, MAP_FUSIONS
from cliport6d.models.heads import Z_FROM
from cliport6d.models.streams import SEMANTIC, SPATIAL, STREAMS
from cliport6d.models.transport import CORRELATIONS, QUERY_FRAMES, QUERY_ROTATIONS

PRECISIONS = ("fp32", "bf16", "auto")  # auto: bf16 where it is native (native_bf16)
LOSS_TERMS = ("attention", "pick_yaw", "transport", "z", "roll", "pitch", "gripper", "stop")
PLANAR_KEYPOINTS = 2  # pick and place
CLIP_RN50_STRIDE = 32

# Required keys per section (a section is required only when the streams use it).
_TOP = {"name", "init_seed", "precision", "streams", "lateral", "skip", "norm", "fusion", "n_rotations",
        "crop_size", "transport", "heads", "max_keypoints", "input", "loss_weights"}
_OPTIONAL_SECTIONS = {"spatial", "semantic", "language"}
_SECTIONS = {
    "spatial": {"widths", "decoder_widths", "head_width"},
    "semantic": {"backbone", "weights", "freeze", "decoder_widths", "config"},
    "language": {"encoder", "weights", "freeze", "config"},
    "fusion": {"language", "attention", "transport"},
    "transport": {"kernel_dim", "correlation", "query_rotation", "query_microbatch"},
    "heads": {"pick_yaw", "z", "z_from", "roll_pitch", "roll_pitch_bins", "gripper", "stop", "feature_dim", "hidden"},
    "input": {"blank_image", "blank_instruction"},
    "loss_weights": set(LOSS_TERMS),
}
# Keys added after checkpoints were written -> the value that builds the model those checkpoints hold.
LATER_KEYS = {"fusion": {"language_input": 0, "language_roles": 0}, "heads": {"pick_yaw_crop": 0},
              "transport": {"query_frame": "world"}}


def with_later_keys(model_cfg: Mapping[str, Any]) -> dict:
    """``model_cfg`` (a plain dict) with any :data:`LATER_KEYS` it lacks filled in."""
    out = dict(model_cfg)
    for section, keys in LATER_KEYS.items():
        if isinstance(out.get(section), Mapping):
            out[section] = {**keys, **out[section]}
    return out


def to_dict(cfg: Any) -> dict:
    """A plain nested dict from a dict or an omegaconf DictConfig (interpolations resolved)."""
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            return OmegaConf.to_container(cfg, resolve=True)
    except ImportError:  # omegaconf is a dependency of hydra; plain dicts need neither
        pass
    if not isinstance(cfg, Mapping):
        raise ModelConfigError(f"expected a mapping config, got {type(cfg).__name__}")
    return {k: to_dict(v) if isinstance(v, Mapping) else v for k, v in cfg.items()}


def _check_keys(section: Mapping[str, Any], required: set[str], where: str, optional: set[str] = frozenset()) -> None:
    missing = sorted(required - set(section))
    unknown = sorted(set(section) - required - optional)
    if missing:
        raise ModelConfigError(f"{where} is missing {missing}")
    if unknown:
        raise ModelConfigError(f"{where} has unknown keys {unknown}; known: {sorted(required | optional)}")


def _choice(value: Any, choices: tuple, where: str) -> None:
    if value not in choices:
        raise ModelConfigError(f"{where} = {value!r}; expected one of {list(choices)}")


def _positive_int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ModelConfigError(f"{where} must be a positive integer; got {value!r}")
    return value


def _from_mode(model_value: Any, mode_value: Any, model_key: str, mode_key: str) -> Any:
    if model_value is None:
        return mode_value
    if mode_value is not None and model_value != mode_value:
        raise ModelConfigError(
            f"{model_key} = {model_value!r} disagrees with {mode_key} = {mode_value!r}; set it to null "
            f"to take the mode's value (labels are binned with the mode's)"
        )
    return model_value


@functools.cache
def native_bf16(device_type: str) -> bool:
    """Whether ``device_type`` runs bf16 at least as fast as fp32: a CUDA GPU with bf16, or a CPU
    whose oneDNN has bf16 kernels (AVX-512 or AMX). On an AVX2-only CPU autocast emulates bf16 and
    the CPU models' step is ~8x slower than in fp32 (docs/benchmarks.md)."""
    if device_type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return device_type == "cpu" and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def uses_bf16(precision: str, device_type: str) -> bool:
    """``model.precision`` on ``device_type``: ``bf16`` always, ``auto`` where bf16 is native."""
    return precision == "bf16" or (precision == "auto" and native_bf16(device_type))


@dataclass(frozen=True)
class Settings:
    """A checked model config plus what the model takes from the mode config."""

    model: dict  # the model config as given (plain dict), stored in checkpoints
    mode: dict  # the mode config keys the model reads (MODE_KEYS), stored in checkpoints
    labels: LabelSpec  # grid and bins, as the data code discretises labels
    heads: dict  # which heads are on: pick_yaw, z, roll_pitch, gripper, stop (bools)

    @property
    def spec(self) -> HeightmapSpec:
        return self.labels.heightmap

    @property
    def sixdof(self) -> bool:
        return self.labels.sixdof

    @property
    def max_keypoints(self) -> int:
        return self.labels.max_keypoints

    @property
    def n_rotations(self) -> int:
        return self.labels.n_rotations

    @property
    def roll_pitch_bins(self) -> int:
        """Bins of the roll and pitch heads (0 when they are off)."""
        return self.labels.roll_pitch_bins if self.heads["roll_pitch"] else 0

    @property
    def any_pose_head(self) -> bool:
        return any(self.heads[k] for k in ("z", "roll_pitch", "gripper", "stop"))


MODE_KEYS = ("heightmap", "sixdof", "max_keypoints", "n_rotations", "roll_pitch_bins")


def resolve(model_cfg: Any, mode_cfg: Any) -> Settings:
    """Check ``model_cfg`` and merge the mode's geometry and 6-DoF switches into :class:`Settings`."""
    m = with_later_keys(to_dict(model_cfg))
    mode = {k: v for k, v in to_dict(mode_cfg).items() if k in MODE_KEYS}
    _check_keys(m, _TOP, "model config", optional=_OPTIONAL_SECTIONS)
    streams = m["streams"]
    if not isinstance(streams, list) or not streams or any(s not in STREAMS for s in streams) or len(set(streams)) != len(streams):
        raise ModelConfigError(f"model.streams = {streams!r}; expected a non-empty list drawn from {list(STREAMS)}")
    needed = {"fusion", "transport", "heads", "input", "loss_weights"}
    needed |= {"spatial"} if SPATIAL in streams else set()
    needed |= {"semantic", "language"} if SEMANTIC in streams else set()
    if SPATIAL in streams and "language" in m:
        needed.add("language")
    for name in sorted(needed):
        if not isinstance(m.get(name), Mapping):
            raise ModelConfigError(f"model.{name} must be a section (mapping) when model.streams = {streams}")
        _check_keys(m[name], _SECTIONS[name] | set(LATER_KEYS.get(name, ())), f"model.{name}")
    _choice(m["precision"], PRECISIONS, "model.precision")
    _choice(m["norm"], NORMS, "model.norm")
    _choice(m["fusion"]["language"], LANGUAGE_FUSIONS, "model.fusion.language")
    _choice(m["fusion"]["attention"], MAP_FUSIONS, "model.fusion.attention")
    _choice(m["fusion"]["transport"], MAP_FUSIONS, "model.fusion.transport")
    _choice(m["transport"]["correlation"], CORRELATIONS, "model.transport.correlation")
    _choice(m["transport"]["query_rotation"], QUERY_ROTATIONS, "model.transport.query_rotation")
    _choice(m["transport"]["query_frame"], QUERY_FRAMES, "model.transport.query_frame")
    if SEMANTIC in streams:
        _choice(m["semantic"]["backbone"], VISUAL_BACKBONES, "model.semantic.backbone")
    if "language" in m:  # required with the semantic stream; without it the sentence enters the spatial decoder
        _choice(m["language"]["encoder"], LANGUAGE_ENCODERS, "model.language.encoder")
        if SEMANTIC not in streams and m["language"]["encoder"] == "clip":
            raise ModelConfigError("model.language.encoder = 'clip' shares the CLIP RN50 of the semantic stream; "
                                   "without it use minilm, transformers or hf_clip")
    lang_input = m["fusion"]["language_input"]
    if lang_input != 0:
        _positive_int(lang_input, "model.fusion.language_input (or 0)")
        if SEMANTIC in streams or "language" not in m or m["language"]["encoder"] == "none":
            raise ModelConfigError("model.fusion.language_input feeds the sentence into a one-stream spatial model's "
                                   f"input; it needs streams [spatial] and a language encoder (streams = {streams})")
    roles = m["fusion"]["language_roles"]
    if roles != 0:
        _positive_int(roles, "model.fusion.language_roles (or 0)")
        if "language" not in m or m["language"]["encoder"] not in ("minilm", "transformers"):
            raise ModelConfigError("model.fusion.language_roles pools the instruction's token states; it needs "
                                   "language.encoder minilm or transformers")
    if m["lateral"] and set(streams) != set(STREAMS):
        raise ModelConfigError(f"model.lateral needs both streams (spatial -> semantic); model.streams = {streams}")
    _positive_int(m["crop_size"], "model.crop_size")
    _positive_int(m["transport"]["kernel_dim"], "model.transport.kernel_dim")
    if m["transport"]["query_microbatch"] is not None:
        _positive_int(m["transport"]["query_microbatch"], "model.transport.query_microbatch (or null)")
    _choice(m["heads"]["z_from"], Z_FROM, "model.heads.z_from")
    _positive_int(m["heads"]["feature_dim"], "model.heads.feature_dim")
    _positive_int(m["heads"]["hidden"], "model.heads.hidden")
    if m["crop_size"] % 2:
        raise ModelConfigError(f"model.crop_size must be even (the crop centre is cell crop_size // 2); got {m['crop_size']}")

    if "heightmap" not in mode:
        raise ModelConfigError("mode config lacks 'heightmap' ({bounds, pixel_size}); the model's grid comes from it")
    try:
        spec = HeightmapSpec.from_config(mode["heightmap"])
    except SpecError as e:
        raise ModelConfigError(f"mode.heightmap: {e}") from e
    sixdof = bool(mode.get("sixdof", False))
    k = _from_mode(m["max_keypoints"], mode.get("max_keypoints", None if sixdof else PLANAR_KEYPOINTS),
                   "model.max_keypoints", "mode.max_keypoints")
    n_rot = _from_mode(m["n_rotations"], mode.get("n_rotations"), "model.n_rotations", "mode.n_rotations")
    for value, where in ((k, "max_keypoints"), (n_rot, "n_rotations")):
        if value is None:
            raise ModelConfigError(f"{where} is set by neither the mode config nor the model config")
        _positive_int(value, where)
    if not sixdof and k != PLANAR_KEYPOINTS:
        raise ModelConfigError(f"planar mode emits exactly {PLANAR_KEYPOINTS} keypoints (pick, place); max_keypoints = {k}")
    h = m["heads"]
    heads = {"pick_yaw": bool(h["pick_yaw"]), "z": sixdof and bool(h["z"]), "roll_pitch": sixdof and bool(h["roll_pitch"]),
             "gripper": sixdof and bool(h["gripper"]), "stop": sixdof and bool(h["stop"])}
    crop = h["pick_yaw_crop"]
    if crop != 0 and (isinstance(crop, bool) or not isinstance(crop, int) or crop < 3 or crop % 2 == 0 or not heads["pick_yaw"]):
        raise ModelConfigError(f"model.heads.pick_yaw_crop = {crop!r}: 0 (off) or an odd crop side >= 3 cells, "
                               "with heads.pick_yaw on")
    if m["transport"]["query_frame"] == "gripper" and not heads["pick_yaw"]:
        raise ModelConfigError("model.transport.query_frame = 'gripper' turns the query crop by the pick's yaw; "
                               "it needs heads.pick_yaw on (without it the pick has no yaw: use 'world')")
    bins = _from_mode(h["roll_pitch_bins"], mode.get("roll_pitch_bins"), "model.heads.roll_pitch_bins", "mode.roll_pitch_bins")
    if heads["roll_pitch"]:
        _positive_int(bins, "roll_pitch_bins (mode or model.heads)")
    if SEMANTIC in streams and m["semantic"]["backbone"] == "clip_rn50":
        # RN50 downsamples 32x and its last stage cannot take a map smaller than 1 cell.
        sides = {"the heightmap": min(spec.shape)}
        if m["transport"]["query_rotation"] == "input":
            sides["model.crop_size"] = m["crop_size"]
        small = {k: v for k, v in sides.items() if v < CLIP_RN50_STRIDE}
        if small:
            raise ModelConfigError(f"CLIP RN50 needs inputs of at least {CLIP_RN50_STRIDE} pixels a side; {small}")
    labels = LabelSpec(heightmap=spec, n_rotations=n_rot, roll_pitch_bins=int(bins or 1), max_keypoints=k, sixdof=sixdof)
    return Settings(model=m, mode=mode, labels=labels, heads=heads)
