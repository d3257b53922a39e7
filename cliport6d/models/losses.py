"""Training losses of the keypoint decoder, each returned separately for logging.

* ``attention``: cross-entropy over the H*W pick heatmap at keypoint 0's cell;
* ``pick_yaw``: cross-entropy over keypoint 0's yaw bins at its cell;
* ``transport``: cross-entropy over the n_rotations*H*W volume of every later keypoint;
* ``z``: Huber on the height error in pixels (``spec.pixel_size``): quadratic within one pixel and
  of slope 1 per pixel beyond it, so its gradient is bounded like a cross-entropy's and cannot swamp
  the shared streams, yet a centimetre costs about what a wrong cell does (measured as a fraction of
  the z range instead, a 10 cm error on a 0.6 m range cost 0.17 and z went untrained);
* ``roll``, ``pitch``: cross-entropy over the mode's bins; ``gripper``, ``stop``: binary
  cross-entropy (stop target 1 at keypoint ``n_keypoints - 1``).

Padded keypoints (index >= ``n_keypoints``) never enter: the decoder only produces logits for
labelled ones. Each term is a mean over its labelled entries; ``total`` is their weighted sum.
"""

from __future__ import annotations

from typing import Mapping

import torch
import torch.nn.functional as F

from cliport6d.models.decoder import TeacherForced


def keypoint_losses(out: TeacherForced, labels: Mapping[str, torch.Tensor], weights: Mapping[str, float],
                    pixel_size: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """``labels``: the batch tensors (see :meth:`CLIPort6D.loss`) -> ``(total, {name: scalar})``."""
    terms = {"attention": F.cross_entropy(out.attention, out.attention_target)}
    if out.pick_yaw is not None:
        terms["pick_yaw"] = F.cross_entropy(out.pick_yaw, labels["kp_yaw_bin"][:, 0])
    terms["transport"] = (
        F.cross_entropy(out.transport, out.transport_target) if len(out.transport_target) else out.attention.new_zeros(())
    )
    b, k = out.head_index[:, 0], out.head_index[:, 1]
    heads = out.heads
    if "z" in heads:
        error = (heads["z"] - labels["kp_z"][b, k].float()) / pixel_size
        terms["z"] = F.huber_loss(error, torch.zeros_like(error), delta=1.0)
    for name in ("roll", "pitch"):
        if name in heads:
            terms[name] = F.cross_entropy(heads[name], labels[f"kp_{name}_bin"][b, k])
    if "gripper" in heads:
        terms["gripper"] = F.binary_cross_entropy_with_logits(heads["gripper"], labels["kp_gripper"][b, k].float())
    if "stop" in heads:
        last = (k == labels["n_keypoints"][b] - 1).float()
        terms["stop"] = F.binary_cross_entropy_with_logits(heads["stop"], last)
    total = sum(weights[name] * value for name, value in terms.items())
    return total, {name: value.detach() for name, value in terms.items()}
