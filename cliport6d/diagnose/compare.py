"""One decode's keypoints against one demo step's labels: the per-keypoint error fields, shared by
the greedy decode (:func:`compare_step`) and the teacher-forced one
(:func:`cliport6d.diagnose.offline.teacher_forced_step`), and the sequence-length fields."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Collection, Mapping, Sequence

import numpy as np

from cliport6d.data.dataset import collate
from cliport6d.data.labels import LabelSpec
from cliport6d.models import PredictedKeypoint

LABEL_KEYS = ("rc", "yaw_bin", "z", "roll_bin", "pitch_bin", "gripper", "yaw_symmetry")


def circular_bin_error(a: int, b: int, n: int, symmetry: int = 1) -> int:
    """Distance between bins ``a`` and ``b`` of ``n`` around the circle, counting bins a period
    ``n / gcd(symmetry, n)`` apart as one (an action's ``yaw_symmetry``, as
    :func:`~cliport6d.data.labels.canonical_yaw_bin` does): 0 .. period // 2."""
    period = n // int(np.gcd(max(int(symmetry), 1), n))
    d = (int(a) - int(b)) % period
    return min(d, period - d)


def rank_of(probs: np.ndarray, index: tuple[int, ...]) -> tuple[float, int]:
    """(probability at ``index``, its rank: 1 + how many entries are strictly more probable)."""
    p = float(probs[index])
    return p, int((probs > p).sum()) + 1


def batch_labels(batch: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The labels of a one-sample ``batch`` (``collate`` layout): ``rc (K, 2) int64``, ``yaw_bin``,
    ``roll_bin``, ``pitch_bin``, ``yaw_symmetry (K,) int64``, ``z``, ``gripper (K,) float32``."""
    n = int(batch["n_keypoints"][0])
    return {k: batch[f"kp_{k}"][0, :n].numpy() for k in LABEL_KEYS}


def step_labels(sample: Mapping[str, Any], spec: LabelSpec) -> dict[str, np.ndarray]:
    """One demo step's labels as the model is trained on them (``collate``'s discretisation with
    ``spec``'s bins), laid out as :func:`batch_labels`."""
    return batch_labels(collate([sample], spec))


def label_rot_bin(labels: Mapping[str, np.ndarray], k: int, n_rot: int) -> int:
    """The labelled rotation of keypoint ``k > 0``: its yaw bin's change from keypoint ``k - 1``."""
    return int((int(labels["yaw_bin"][k]) - int(labels["yaw_bin"][k - 1])) % n_rot)


def in_grid(rc: np.ndarray, shape: tuple[int, int]) -> bool:
    """Whether cell ``rc (2,)`` lies inside a grid of ``shape`` (H, W)."""
    return bool(0 <= rc[0] < shape[0] and 0 <= rc[1] < shape[1])


@dataclass(frozen=True)
class KeypointEstimate:
    """What one decode says about one keypoint: the cell, bins and head outputs it would compare.
    ``rot_bin`` is the yaw bin's change from the previous keypoint (None for the first);
    ``gripper`` and ``stop`` are probabilities; None where the decode gives no value."""

    rc: tuple[int, int]
    yaw_bin: int | None = None
    rot_bin: int | None = None
    roll_bin: int | None = None
    pitch_bin: int | None = None
    z: float | None = None
    gripper: float | None = None
    stop: float | None = None


def measured(heads: Mapping[str, bool], k: int, yaw: bool) -> set[str]:
    """The quantities a decode with ``heads`` gives for keypoint ``k`` (the names
    :func:`compare_keypoint` takes): the heads' own, the rotation from ``k - 1`` for ``k > 0``,
    and the absolute yaw when ``yaw``."""
    out = {q for q in ("roll_pitch", "z", "gripper", "stop") if heads.get(q)}
    return out | ({"rot"} if k > 0 else set()) | ({"yaw"} if yaw else set())


def _cell_fields(prefix: str, pred_rc: tuple[int, int] | None, label_rc: np.ndarray, pixel_mm: float) -> dict:
    if pred_rc is None:
        return {f"{prefix}cell_dist": None, f"{prefix}cell_dist_mm": None, f"{prefix}cell_exact": False,
                f"{prefix}within_1": False, f"{prefix}within_2": False}
    d = np.asarray(pred_rc, np.int64) - np.asarray(label_rc, np.int64)
    dist = float(np.hypot(*d))
    cheb = int(np.abs(d).max())
    return {f"{prefix}cell_dist": dist, f"{prefix}cell_dist_mm": dist * pixel_mm, f"{prefix}cell_exact": cheb == 0,
            f"{prefix}within_1": cheb <= 1, f"{prefix}within_2": cheb <= 2}


def _bin_fields(name: str, pred: int | None, label: int, n: int, symmetry: int = 1) -> dict:
    if pred is None:
        return {f"{name}_err_bins": None, f"{name}_err_deg": None, f"{name}_exact": False}
    e = circular_bin_error(pred, label, n, symmetry)
    return {f"{name}_err_bins": e, f"{name}_err_deg": e * 360.0 / n, f"{name}_exact": e == 0}


def _none_fields(*names: str) -> dict:
    return {n: None for n in names}


def rank_fields(prefix: str, probs: np.ndarray, index: tuple[int, ...]) -> dict:
    """``{prefix}prob``, ``{prefix}rank``, ``{prefix}top1`` of the entry ``index`` of ``probs`` (:func:`rank_of`)."""
    prob, rank = rank_of(probs, index)
    return {f"{prefix}prob": prob, f"{prefix}rank": rank, f"{prefix}top1": rank == 1}


def compare_keypoint(est: KeypointEstimate | None, labels: Mapping[str, np.ndarray], k: int, spec: LabelSpec,
                     quantities: Collection[str], prefix: str = "") -> dict:
    """The error fields of keypoint ``k`` of one decode against ``labels`` (:func:`step_labels`),
    each name after ``prefix``: cell distance (cells, mm), exact / within 1 / within 2 cells; yaw,
    rotation from ``k - 1``, roll and pitch as circular bin errors (bins, degrees, exact); z error
    (signed and absolute, metres); gripper probability error and state; the stop decision. A yaw
    a multiple of the action's ``yaw_symmetry`` turn from the label's counts as exact (each
    keypoint on its own: a decode turned as a whole is the same action).

    ``quantities`` (:func:`measured`) names those of ``yaw``, ``rot`` (only for ``k > 0``),
    ``roll_pitch``, ``z``, ``gripper``, ``stop`` the decode gives for ``k``; the others' fields are
    None. A given quantity without a value (``est`` None: the decode stopped before ``k``) has None
    errors and False flags, so it counts as a miss in every fraction."""
    n_rot, n_rp = spec.n_rotations, max(spec.roll_pitch_bins, 1)
    last = k == len(labels["rc"]) - 1

    def value(name: str) -> Any:
        return None if est is None else getattr(est, name)

    rec = _cell_fields(prefix, value("rc"), labels["rc"][k], spec.heightmap.pixel_size * 1000.0)
    lab_bins = {name: int(labels[f"{name}_bin"][k]) for name in ("yaw", "roll", "pitch")}
    if k > 0:
        lab_bins["rot"] = label_rot_bin(labels, k, n_rot)
    for name, quantity, n in (("yaw", "yaw", n_rot), ("rot", "rot", n_rot), ("roll", "roll_pitch", n_rp),
                              ("pitch", "roll_pitch", n_rp)):
        field = prefix + name
        if quantity in quantities:
            symmetry = int(labels["yaw_symmetry"][k]) if name == "yaw" and "yaw_symmetry" in labels else 1
            rec |= _bin_fields(field, value(f"{name}_bin"), lab_bins[name], n, symmetry)
        else:
            rec |= _none_fields(f"{field}_err_bins", f"{field}_err_deg", f"{field}_exact")
    z, lab_z = value("z"), float(labels["z"][k])
    if "z" in quantities and z is not None:
        rec |= {f"{prefix}z_err_m": z - lab_z, f"{prefix}z_abs_err_m": abs(z - lab_z)}
    else:
        rec |= _none_fields(f"{prefix}z_err_m", f"{prefix}z_abs_err_m")
    if "gripper" in quantities:
        g, lab_g = value("gripper"), float(labels["gripper"][k])
        rec[f"{prefix}gripper_err"] = None if g is None else abs(g - lab_g)
        rec[f"{prefix}gripper_state_ok"] = False if g is None else (g >= 0.5) == (lab_g >= 0.5)
    else:
        rec |= _none_fields(f"{prefix}gripper_err", f"{prefix}gripper_state_ok")
    if "stop" in quantities:
        stop = value("stop")
        rec[f"{prefix}stop_correct"] = False if stop is None else (stop > 0.5) == last
    else:
        rec[f"{prefix}stop_correct"] = None
    return rec


def compare_step(preds: Sequence[PredictedKeypoint], labels: Mapping[str, np.ndarray], spec: LabelSpec,
                 heads: Mapping[str, bool], attention: np.ndarray | None = None,
                 transport: Sequence[np.ndarray] | None = None, absolute_rotation: bool = False) -> list[dict]:
    """Per-keypoint comparison of a greedy prediction with one step's labels.

    ``preds``: the decoded keypoints; ``labels``: :func:`step_labels`; ``heads``: the model's
    ``settings.heads`` (which quantities it predicts); ``attention (H, W)`` and ``transport``
    (one ``(R, H, W)`` per predicted later keypoint) the probabilities behind them (optional);
    ``absolute_rotation``: the volumes' rotation axis is the keypoint's yaw bin (a gripper-frame
    transport, ``Transport.absolute``), not the change from keypoint ``k - 1``.
    Returns one dict per index ``k < max(len(preds), n_labelled)``; fields are None where the
    quantity is not predicted by this model, not labelled, or (for errors) not predicted at ``k``.
    """
    n_label, n_pred = len(labels["rc"]), len(preds)
    n_rot = spec.n_rotations
    roll_pitch = bool(heads.get("roll_pitch"))
    out = []
    for k in range(max(n_label, n_pred)):
        p = preds[k] if k < n_pred else None
        rec: dict[str, Any] = {"k": k, "labelled": k < n_label, "predicted": p is not None}
        est = None
        if p is not None:
            est = KeypointEstimate(
                rc=(p.row, p.col), yaw_bin=p.yaw_bin, rot_bin=(p.yaw_bin - preds[k - 1].yaw_bin) % n_rot if k > 0 else None,
                roll_bin=int(spec.roll_pitch_to_bin(p.roll)) if roll_pitch else None,
                pitch_bin=int(spec.roll_pitch_to_bin(p.pitch)) if roll_pitch else None,
                z=p.z, gripper=p.gripper, stop=p.stop)
            rec["pred"] = {"rc": [p.row, p.col], "yaw_bin": p.yaw_bin, "z": p.z, "roll_bin": est.roll_bin,
                           "pitch_bin": est.pitch_bin, "gripper": p.gripper, "stop": p.stop}
        if k >= n_label:  # an extra keypoint beyond the labelled sequence: nothing to compare
            out.append(rec)
            continue
        lab_rc = labels["rc"][k]
        rec["label"] = {"rc": [int(lab_rc[0]), int(lab_rc[1])], "yaw_bin": int(labels["yaw_bin"][k]),
                        "z": float(labels["z"][k]), "roll_bin": int(labels["roll_bin"][k]),
                        "pitch_bin": int(labels["pitch_bin"][k]), "gripper": float(labels["gripper"][k])}
        if k > 0:
            rec["label"]["rot_bin"] = label_rot_bin(labels, k, n_rot)
        if heads.get("stop"):
            rec["label"]["stop"] = k == n_label - 1
        # Absolute yaw only means something when keypoint 0's yaw is predicted (pick_yaw); without
        # it every decoded yaw is relative to a pick yaw of 0, and only the rotation compares.
        rec |= compare_keypoint(est, labels, k, spec, measured(heads, k, yaw=heads.get("pick_yaw", True)))
        # The labelled entry's probability in the heatmap the prediction came from. For k > 0 the
        # greedy volume is conditioned on the *predicted* keypoint k - 1; its rotation axis is the
        # change from there (or the yaw itself), and the labelled entry is taken at the labelled one.
        rec |= _none_fields("heatmap_prob", "heatmap_rank", "heatmap_top1", "heatmap_cell_prob", "heatmap_cell_rank")
        cell = (int(lab_rc[0]), int(lab_rc[1]))
        inside = in_grid(lab_rc, spec.heightmap.shape)
        if k == 0 and attention is not None and inside:
            rec |= rank_fields("heatmap_", attention, cell)
            rec |= {"heatmap_cell_prob": rec["heatmap_prob"], "heatmap_cell_rank": rec["heatmap_rank"]}
        elif k > 0 and transport is not None and inside:
            if p is not None and k - 1 < len(transport):
                vol = transport[k - 1]
                axis = rec["label"]["yaw_bin"] if absolute_rotation else rec["label"]["rot_bin"]
                rec |= rank_fields("heatmap_", vol, (axis, *cell))
                cprob, crank = rank_of(vol.sum(0), cell)
                rec |= {"heatmap_cell_prob": cprob, "heatmap_cell_rank": crank}
            else:
                rec["heatmap_top1"] = False  # the decode had stopped: no volume for this keypoint
        out.append(rec)
    return out


def sequence_fields(preds: Sequence[PredictedKeypoint], labels: Mapping[str, np.ndarray]) -> dict:
    """The predicted against the labelled sequence length: ``n_label``, ``n_pred``,
    ``length_error`` (predicted - labelled) and ``length_exact``."""
    n_label, n_pred = len(labels["rc"]), len(preds)
    return {"n_label": n_label, "n_pred": n_pred, "length_error": n_pred - n_label, "length_exact": n_pred == n_label}
