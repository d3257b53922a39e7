"""The offline pass (no simulator): every demo step through the model's greedy decoding and,
optionally, its teacher-forced decoding, compared keypoint by keypoint with the labels
(:mod:`cliport6d.diagnose.compare`), and the per-keypoint-index aggregates of those records."""

from __future__ import annotations

import collections
from typing import Any, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from cliport6d.data.dataset import DemoDataset, collate
from cliport6d.data.labels import LabelSpec
from cliport6d.diagnose.compare import (KeypointEstimate, batch_labels, compare_keypoint, compare_step, in_grid,
                                        measured, rank_fields, sequence_fields)


def teacher_forced_step(model, batch: Mapping[str, Any]) -> list[dict] | None:
    """``tf_*`` fields per labelled keypoint of a one-sample ``batch`` (``collate`` layout): the
    decoder run as in training (:meth:`KeypointDecoder.teacher_forced`), each later keypoint's
    query at its labelled predecessor and every head read at the labelled cell and yaw. None when
    a labelled cell lies outside the grid (the decoder cannot gather there)."""
    import torch

    spec: LabelSpec = model.settings.labels
    heads = model.settings.heads
    shape = spec.heightmap.shape
    n_rot = spec.n_rotations
    labels = batch_labels(batch)
    rc, yaw = labels["rc"], labels["yaw_bin"]
    if not all(in_grid(cell, shape) for cell in rc):
        return None
    dev = model.device
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            scene = model.encode(batch["color"], batch["height"], batch["instruction"])
            with model._autocast():  # the same autocast as predict / loss (bf16 checkpoints)
                out = model.decoder.teacher_forced(scene, batch["kp_rc"].to(dev), batch["kp_yaw_bin"].to(dev),
                                                   batch["n_keypoints"].to(dev))
    finally:
        model.train(was_training)
    h, w = shape
    att = out.attention[0].float().softmax(-1).cpu().numpy().reshape(h, w)
    trans = out.transport.float().softmax(-1).cpu().numpy().reshape(-1, n_rot, h, w)
    hd = {k: v.float().cpu() for k, v in out.heads.items()}
    row_of = {int(kk): i for i, (bb, kk) in enumerate(out.head_index.cpu().numpy()) if bb == 0}
    recs = []
    for k in range(len(rc)):
        if k == 0:
            r, c = np.unravel_index(int(att.argmax()), (h, w))
            rot = None
            yaw_bin = None if out.pick_yaw is None else int(out.pick_yaw[0].argmax())  # the logits at the labelled pick cell
            probs, index = att, (int(rc[0, 0]), int(rc[0, 1]))
        else:
            probs = trans[k - 1]
            axis, r, c = (int(v) for v in np.unravel_index(int(probs.argmax()), probs.shape))
            prev = int(yaw[k - 1])  # the labelled predecessor, whose crop the volume came from
            yaw_bin = int(model.decoder.yaw_of(axis, prev))
            rot = (yaw_bin - prev) % n_rot  # the change from it, whichever the volume's rotation axis
            index = (int(model.decoder.rotation_index(int(yaw[k]), prev)), int(rc[k, 0]), int(rc[k, 1]))
        i = row_of.get(k)
        on = heads if i is not None else {}  # no head row for k: its heads' fields stay None
        est = KeypointEstimate(
            rc=(int(r), int(c)), yaw_bin=yaw_bin, rot_bin=rot,
            roll_bin=int(hd["roll"][i].argmax()) if on.get("roll_pitch") else None,
            pitch_bin=int(hd["pitch"][i].argmax()) if on.get("roll_pitch") else None,
            z=float(hd["z"][i]) if on.get("z") else None,
            gripper=float(hd["gripper"][i].sigmoid()) if on.get("gripper") else None,
            stop=float(hd["stop"][i].sigmoid()) if on.get("stop") else None)
        rec = compare_keypoint(est, labels, k, spec, measured(on, k, yaw=yaw_bin is not None), prefix="tf_")
        recs.append(rec | rank_fields("tf_", probs, index))
    return recs


# (field, row label in the report, kind): "num" -> mean / median of the non-None values,
# "frac" -> fraction true of the non-None values, "rank" -> median and fraction ranked first.
METRICS: list[tuple[str, str, str]] = [
    ("cell_dist", "cell error, cells (mean / median)", "num"),
    ("cell_dist_mm", "cell error, mm (mean / median)", "num"),
    ("cell_exact", "cell exact", "frac"),
    ("within_1", "within 1 cell", "frac"),
    ("within_2", "within 2 cells", "frac"),
    ("yaw_err_bins", "yaw error, bins (mean / median)", "num"),
    ("yaw_err_deg", "yaw error, deg (mean / median)", "num"),
    ("yaw_exact", "yaw exact", "frac"),
    ("rot_err_bins", "rotation from k-1 error, bins (mean / median)", "num"),
    ("rot_exact", "rotation from k-1 exact", "frac"),
    ("roll_err_bins", "roll error, bins (mean / median)", "num"),
    ("roll_exact", "roll exact", "frac"),
    ("pitch_err_bins", "pitch error, bins (mean / median)", "num"),
    ("pitch_exact", "pitch exact", "frac"),
    ("z_abs_err_m", "abs z error, m (mean / median)", "num"),
    ("z_err_m", "z error (pred - label), m (mean / median)", "num"),
    ("gripper_err", "abs(gripper prob - label) (mean / median)", "num"),
    ("gripper_state_ok", "gripper state right", "frac"),
    ("stop_correct", "stop decision right", "frac"),
    ("heatmap_prob", "label prob in heatmap (mean / median)", "num"),
    ("heatmap_rank", "label rank in heatmap (median / top-1)", "rank"),
    ("heatmap_cell_rank", "label cell rank, rotations summed (median / top-1)", "rank"),
    ("tf_cell_dist", "TF cell error, cells (mean / median)", "num"),
    ("tf_within_1", "TF within 1 cell", "frac"),
    ("tf_within_2", "TF within 2 cells", "frac"),
    ("tf_yaw_exact", "TF yaw exact", "frac"),
    ("tf_rot_exact", "TF rotation from k-1 exact", "frac"),
    ("tf_prob", "TF label prob (mean / median)", "num"),
    ("tf_rank", "TF label rank (median / top-1)", "rank"),
    ("tf_roll_exact", "TF roll exact", "frac"),
    ("tf_pitch_exact", "TF pitch exact", "frac"),
    ("tf_z_abs_err_m", "TF abs z error, m (mean / median)", "num"),
    ("tf_gripper_state_ok", "TF gripper state right", "frac"),
    ("tf_stop_correct", "TF stop decision right", "frac"),
]


def _summarise(values: list, kind: str) -> dict | None:
    vals = [v for v in values if v is not None]
    if not vals:
        return None
    if kind == "frac":
        return {"n": len(vals), "frac": float(np.mean([bool(v) for v in vals]))}
    a = np.asarray(vals, np.float64)
    out = {"n": len(vals), "mean": float(a.mean()), "median": float(np.median(a))}
    if kind == "rank":
        out["top1"] = float(np.mean(a == 1))
    return out


def aggregate(steps: Sequence[Mapping[str, Any]]) -> dict:
    """Per keypoint index and per sequence, over ``steps`` (records of :func:`diagnose_offline`)."""
    by_k: dict[int, list[dict]] = collections.defaultdict(list)
    for s in steps:
        for rec in s["keypoints"]:
            by_k[rec["k"]].append(rec)
    per_k = {}
    for k in sorted(by_k):
        recs = by_k[k]
        labelled = [r for r in recs if r["labelled"]]
        entry: dict[str, Any] = {
            "n_labelled": len(labelled),
            "n_predicted": sum(r["predicted"] for r in labelled),
            "n_missing": sum(not r["predicted"] for r in labelled),
            "n_extra": sum(r["predicted"] and not r["labelled"] for r in recs),
        }
        metrics = {}
        for name, _, kind in METRICS:
            s = _summarise([r.get(name) for r in labelled], kind)
            if s is not None:
                metrics[name] = s
        entry["metrics"] = metrics
        per_k[k] = entry
    lengths = collections.Counter(int(s["length_error"]) for s in steps)
    seq = {
        "n_steps": len(steps),
        "length_exact": float(np.mean([s["length_exact"] for s in steps])) if steps else None,
        "length_error_counts": {str(e): c for e, c in sorted(lengths.items())},
        "mean_pred_length": float(np.mean([s["n_pred"] for s in steps])) if steps else None,
        "mean_label_length": float(np.mean([s["n_label"] for s in steps])) if steps else None,
    }
    return {"per_keypoint": per_k, "sequence": seq}


def diagnose_offline(model, data: DemoDataset, seeds: Mapping[tuple[str, str], int], spec: LabelSpec | None = None,
                     teacher_forced: bool = True, progress: bool = True) -> list[dict]:
    """Every step of ``data`` through ``model``'s greedy decoding (and teacher forcing); one record
    per step with its per-keypoint comparisons (:func:`compare_step`). ``seeds`` maps (task,
    episode file name) to the episode's seed; ``spec`` defaults to ``data.spec``."""
    import torch

    spec = data.spec if spec is None else spec
    heads = model.settings.heads
    out = []
    for i in tqdm(range(len(data)), desc="offline", unit="step", disable=not progress):
        s = data.sample(i)
        batch = collate([s], spec)
        labels = batch_labels(batch)
        pred = model.predict(torch.from_numpy(s["color"][None]), torch.from_numpy(np.asarray(s["height"], np.float32)[None]),
                             [s["instruction"]])
        preds = pred.keypoints[0]
        att = pred.attention[0].float().cpu().numpy()
        trans = [v[0].float().cpu().numpy() for v in pred.transport]
        kps = compare_step(preds, labels, spec, heads, att, trans, model.decoder.transport.absolute)
        tf_ok = None
        if teacher_forced:
            tf = teacher_forced_step(model, batch)
            tf_ok = tf is not None
            for rec, extra in zip(kps, tf or []):
                rec.update(extra)
        out.append({"task": s["task"], "episode": s["episode"], "seed": seeds.get((s["task"], s["episode"])), "t": s["t"],
                    "instruction": s["instruction"], **sequence_fields(preds, labels), "teacher_forced": tf_ok,
                    "keypoints": kps})
    return out
