"""Where a checkpoint goes wrong, keypoint by keypoint (the code behind scripts/diagnose.py).

Two parts, both over the first ``n_demos`` demonstration files of one task and split:

* **offline** (no simulator): every demo step's stored top-down maps go through the model's greedy
  decoding (:meth:`CLIPort6D.predict`, what evaluation executes), and each predicted keypoint ``k``
  is compared with the labelled one: cell distance (cells and mm), absolute yaw and, for ``k > 0``,
  the transport's rotation (the yaw change from keypoint ``k - 1``) as circular bin errors; roll /
  pitch bins, z, gripper and stop (6-DoF); the predicted against the labelled sequence length;
  and the probability and rank of the labelled cell in the pick heatmap (``k = 0``) and in the
  transport volume (``k > 0``). A teacher-forced decode (``teacher_forced=true``; each later
  keypoint's query crop at its *labelled* predecessor, the heads read at the labelled cell, as in
  training) gives the same errors with the earlier keypoints' mistakes taken out.
* **execute** (``execute=true``): the model drives the Panda on the demos' seeds through the code
  evaluation uses (:class:`ModelPolicy`, :class:`Executor`, :func:`run_episode`), recording per
  step which keypoint's execution failed and why (``ExecutionResult.failed_keypoint`` / ``reason``),
  and, for tasks that describe their objects (``Task.object_roles``), what each keypoint landed on
  when it was chosen (the block to move, a distractor block, ...): the wrong object or the wrong place.

The grid and bins come from the checkpoint; the demo files must have been made on the same grid
(``read_episode(expect_spec=...)``). Outputs in ``out_dir``: ``diagnose.json`` (every step and
keypoint, the aggregates, the config) and ``diagnose.md`` (tables per keypoint index).

Conventions of the per-keypoint records: distances are Euclidean in cells; "within n cells" is the
Chebyshev distance (the 8-neighbourhood for n = 1). A labelled keypoint the model did not predict
(it stopped early) has no errors (None) and counts as a miss in every fraction (within, exact,
correct); ranks are 1 for the most probable entry (1 + the number of strictly more probable ones).
"""

from __future__ import annotations

import collections
import json
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from cliport6d import cpu
from cliport6d.data.dataset import DatasetError, DemoDataset, collate
from cliport6d.data.labels import LabelSpec
from cliport6d.io import write_json_atomic, write_text_atomic
from cliport6d.models import CheckpointError, PredictedKeypoint, load_checkpoint
from cliport6d.models.config import MODE_KEYS
from cliport6d.task import expand_tasks

# ---- comparing one prediction with its labels ----------------------------------------------------


def circular_bin_error(a: int, b: int, n: int) -> int:
    """Distance between bins ``a`` and ``b`` of ``n`` around the circle (0 .. n // 2)."""
    d = (int(a) - int(b)) % n
    return min(d, n - d)


def rank_of(probs: np.ndarray, index: tuple[int, ...]) -> tuple[float, int]:
    """(probability at ``index``, its rank: 1 + how many entries are strictly more probable)."""
    p = float(probs[index])
    return p, int((probs > p).sum()) + 1


def step_labels(sample: Mapping[str, Any], spec: LabelSpec) -> dict[str, np.ndarray]:
    """One demo step's labels as the model is trained on them (``collate``'s discretisation with
    ``spec``'s bins): ``rc (K, 2)``, ``yaw_bin``, ``z``, ``roll_bin``, ``pitch_bin``, ``gripper (K,)``."""
    b = collate([sample], spec)
    return {k: b[f"kp_{k}"][0].numpy() for k in ("rc", "yaw_bin", "z", "roll_bin", "pitch_bin", "gripper")}


def _in_grid(rc: np.ndarray, shape: tuple[int, int]) -> bool:
    return bool(0 <= rc[0] < shape[0] and 0 <= rc[1] < shape[1])


def _cell_fields(prefix: str, pred_rc: np.ndarray | None, label_rc: np.ndarray, pixel_mm: float) -> dict:
    if pred_rc is None:
        return {f"{prefix}cell_dist": None, f"{prefix}cell_dist_mm": None, f"{prefix}cell_exact": False,
                f"{prefix}within_1": False, f"{prefix}within_2": False}
    d = np.asarray(pred_rc, np.int64) - np.asarray(label_rc, np.int64)
    dist = float(np.hypot(*d))
    cheb = int(np.abs(d).max())
    return {f"{prefix}cell_dist": dist, f"{prefix}cell_dist_mm": dist * pixel_mm, f"{prefix}cell_exact": cheb == 0,
            f"{prefix}within_1": cheb <= 1, f"{prefix}within_2": cheb <= 2}


def _bin_fields(name: str, pred: int | None, label: int, n: int) -> dict:
    if pred is None:
        return {f"{name}_err_bins": None, f"{name}_err_deg": None, f"{name}_exact": False}
    e = circular_bin_error(pred, label, n)
    return {f"{name}_err_bins": e, f"{name}_err_deg": e * 360.0 / n, f"{name}_exact": e == 0}


def _none_fields(*names: str) -> dict:
    return {n: None for n in names}


def compare_step(preds: Sequence[PredictedKeypoint], labels: Mapping[str, np.ndarray], spec: LabelSpec,
                 heads: Mapping[str, bool], attention: np.ndarray | None = None,
                 transport: Sequence[np.ndarray] | None = None) -> list[dict]:
    """Per-keypoint comparison of a greedy prediction with one step's labels.

    ``preds``: the decoded keypoints; ``labels``: :func:`step_labels`; ``heads``: the model's
    ``settings.heads`` (which quantities it predicts); ``attention (H, W)`` and ``transport``
    (one ``(R, H, W)`` per predicted later keypoint) the probabilities behind them (optional).
    Returns one dict per index ``k < max(len(preds), n_labelled)``; fields are None where the
    quantity is not predicted by this model, not labelled, or (for errors) not predicted at ``k``.
    """
    n_label, n_pred = len(labels["rc"]), len(preds)
    n_rot = spec.n_rotations
    n_rp = max(spec.roll_pitch_bins, 1)
    shape = spec.heightmap.shape
    pixel_mm = spec.heightmap.pixel_size * 1000.0
    out = []
    for k in range(max(n_label, n_pred)):
        p = preds[k] if k < n_pred else None
        rec: dict[str, Any] = {"k": k, "labelled": k < n_label, "predicted": p is not None}
        if p is not None:
            rec["pred"] = {"rc": [p.row, p.col], "yaw_bin": p.yaw_bin, "z": p.z,
                           "roll_bin": int(spec.roll_pitch_to_bin(p.roll)) if heads.get("roll_pitch") else None,
                           "pitch_bin": int(spec.roll_pitch_to_bin(p.pitch)) if heads.get("roll_pitch") else None,
                           "gripper": p.gripper, "stop": p.stop}
        if k >= n_label:  # an extra keypoint beyond the labelled sequence: nothing to compare
            out.append(rec)
            continue
        lab_rc = labels["rc"][k]
        lab = {"rc": [int(lab_rc[0]), int(lab_rc[1])], "yaw_bin": int(labels["yaw_bin"][k]), "z": float(labels["z"][k]),
               "roll_bin": int(labels["roll_bin"][k]), "pitch_bin": int(labels["pitch_bin"][k]),
               "gripper": float(labels["gripper"][k])}
        rec["label"] = lab
        rec |= _cell_fields("", None if p is None else (p.row, p.col), lab_rc, pixel_mm)
        # Absolute yaw only means something when keypoint 0's yaw is predicted (pick_yaw); without
        # it every decoded yaw is relative to a pick yaw of 0, and only the rotation compares.
        if heads.get("pick_yaw", True):
            rec |= _bin_fields("yaw", None if p is None else p.yaw_bin, lab["yaw_bin"], n_rot)
        else:
            rec |= _none_fields("yaw_err_bins", "yaw_err_deg", "yaw_exact")
        if k > 0:
            lab_rot = (lab["yaw_bin"] - int(labels["yaw_bin"][k - 1])) % n_rot
            rec["label"]["rot_bin"] = lab_rot
            pred_rot = None if p is None else (p.yaw_bin - preds[k - 1].yaw_bin) % n_rot
            rec |= _bin_fields("rot", pred_rot, lab_rot, n_rot)
        else:
            rec |= _none_fields("rot_err_bins", "rot_err_deg", "rot_exact")
        for name in ("roll", "pitch"):
            if heads.get("roll_pitch"):
                rec |= _bin_fields(name, None if p is None else rec["pred"][f"{name}_bin"], lab[f"{name}_bin"], n_rp)
            else:
                rec |= _none_fields(f"{name}_err_bins", f"{name}_err_deg", f"{name}_exact")
        if heads.get("z") and p is not None:
            rec["z_err_m"] = p.z - lab["z"]
            rec["z_abs_err_m"] = abs(p.z - lab["z"])
        else:
            rec |= _none_fields("z_err_m", "z_abs_err_m")
        if heads.get("gripper"):
            g = None if p is None else p.gripper
            rec["gripper_err"] = None if g is None else abs(g - lab["gripper"])
            rec["gripper_state_ok"] = False if g is None else (g >= 0.5) == (lab["gripper"] >= 0.5)
        else:
            rec |= _none_fields("gripper_err", "gripper_state_ok")
        if heads.get("stop"):
            rec["label"]["stop"] = k == n_label - 1
            rec["stop_correct"] = False if p is None or p.stop is None else (p.stop > 0.5) == (k == n_label - 1)
        else:
            rec["stop_correct"] = None
        # The labelled entry's probability in the heatmap the prediction came from. For k > 0 the
        # greedy volume is conditioned on the *predicted* keypoint k - 1; its rotation axis is the
        # change from there, and the labelled entry is taken at the labelled rotation change.
        rec |= _none_fields("heatmap_prob", "heatmap_rank", "heatmap_top1", "heatmap_cell_prob", "heatmap_cell_rank")
        inside = _in_grid(lab_rc, shape)
        if k == 0 and attention is not None and inside:
            prob, rank = rank_of(attention, (int(lab_rc[0]), int(lab_rc[1])))
            rec |= {"heatmap_prob": prob, "heatmap_rank": rank, "heatmap_top1": rank == 1,
                    "heatmap_cell_prob": prob, "heatmap_cell_rank": rank}
        elif k > 0 and transport is not None and inside:
            if p is not None and k - 1 < len(transport):
                vol = transport[k - 1]
                prob, rank = rank_of(vol, (rec["label"]["rot_bin"], int(lab_rc[0]), int(lab_rc[1])))
                cprob, crank = rank_of(vol.sum(0), (int(lab_rc[0]), int(lab_rc[1])))
                rec |= {"heatmap_prob": prob, "heatmap_rank": rank, "heatmap_top1": rank == 1,
                        "heatmap_cell_prob": cprob, "heatmap_cell_rank": crank}
            else:
                rec["heatmap_top1"] = False  # the decode had stopped: no volume for this keypoint
        out.append(rec)
    return out


def sequence_fields(preds: Sequence[PredictedKeypoint], labels: Mapping[str, np.ndarray]) -> dict:
    n_label, n_pred = len(labels["rc"]), len(preds)
    return {"n_label": n_label, "n_pred": n_pred, "length_error": n_pred - n_label, "length_exact": n_pred == n_label}


# ---- teacher forcing --------------------------------------------------------------------------------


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
    rc = batch["kp_rc"][0].numpy()
    n = int(batch["n_keypoints"][0])
    if not all(_in_grid(rc[k], shape) for k in range(n)):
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
    yaw = batch["kp_yaw_bin"][0].numpy()
    pixel_mm = spec.heightmap.pixel_size * 1000.0
    att = out.attention[0].float().softmax(-1).cpu().numpy().reshape(h, w)
    trans = out.transport.float().softmax(-1).cpu().numpy().reshape(-1, n_rot, h, w)
    hd = {k: v.float().cpu() for k, v in out.heads.items()}
    idx = out.head_index.cpu().numpy()
    row_of = {int(kk): i for i, (bb, kk) in enumerate(idx) if bb == 0}
    n_rp = max(spec.roll_pitch_bins, 1)
    recs = []
    for k in range(n):
        rec: dict[str, Any] = {}
        if k == 0:
            r, c = np.unravel_index(int(att.argmax()), (h, w))
            rec |= _cell_fields("tf_", (r, c), rc[0], pixel_mm)
            prob, rank = rank_of(att, (int(rc[0, 0]), int(rc[0, 1])))
            rec |= {"tf_prob": prob, "tf_rank": rank, "tf_top1": rank == 1}
            rec |= _none_fields("tf_rot_err_bins", "tf_rot_err_deg", "tf_rot_exact")
            if out.pick_yaw is not None:  # the yaw logits at the labelled pick cell
                rec |= _bin_fields("tf_yaw", int(out.pick_yaw[0].argmax()), int(yaw[0]), n_rot)
            else:
                rec |= _none_fields("tf_yaw_err_bins", "tf_yaw_err_deg", "tf_yaw_exact")
        else:
            vol = trans[k - 1]
            rot, r, c = np.unravel_index(int(vol.argmax()), vol.shape)
            lab_rot = int((yaw[k] - yaw[k - 1]) % n_rot)
            rec |= _cell_fields("tf_", (r, c), rc[k], pixel_mm)
            rec |= _bin_fields("tf_rot", int(rot), lab_rot, n_rot)
            rec |= _bin_fields("tf_yaw", int((yaw[k - 1] + rot) % n_rot), int(yaw[k]), n_rot)
            prob, rank = rank_of(vol, (lab_rot, int(rc[k, 0]), int(rc[k, 1])))
            rec |= {"tf_prob": prob, "tf_rank": rank, "tf_top1": rank == 1}
        i = row_of.get(k)
        for name in ("roll", "pitch"):
            if heads.get("roll_pitch") and i is not None:
                lab = int(batch[f"kp_{name}_bin"][0, k])
                rec |= _bin_fields(f"tf_{name}", int(hd[name][i].argmax()), lab, n_rp)
            else:
                rec |= _none_fields(f"tf_{name}_err_bins", f"tf_{name}_err_deg", f"tf_{name}_exact")
        rec["tf_z_abs_err_m"] = (abs(float(hd["z"][i]) - float(batch["kp_z"][0, k]))
                                 if heads.get("z") and i is not None else None)
        if heads.get("gripper") and i is not None:
            g, lab = float(hd["gripper"][i].sigmoid()), float(batch["kp_gripper"][0, k])
            rec["tf_gripper_err"] = abs(g - lab)
            rec["tf_gripper_state_ok"] = (g >= 0.5) == (lab >= 0.5)
        else:
            rec |= _none_fields("tf_gripper_err", "tf_gripper_state_ok")
        rec["tf_stop_correct"] = ((float(hd["stop"][i].sigmoid()) > 0.5) == (k == n - 1)
                                  if heads.get("stop") and i is not None else None)
        recs.append(rec)
    return recs


# ---- aggregation ------------------------------------------------------------------------------------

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


# ---- the offline pass -------------------------------------------------------------------------------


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
        labels = step_labels(s, spec)
        pred = model.predict(torch.from_numpy(s["color"][None]), torch.from_numpy(np.asarray(s["height"], np.float32)[None]),
                             [s["instruction"]])
        preds = pred.keypoints[0]
        att = pred.attention[0].float().cpu().numpy()
        trans = [v[0].float().cpu().numpy() for v in pred.transport]
        kps = compare_step(preds, labels, spec, heads, att, trans)
        tf_ok = None
        if teacher_forced:
            tf = teacher_forced_step(model, collate([s], spec))
            tf_ok = tf is not None
            for rec, extra in zip(kps, tf or []):
                rec.update(extra)
        out.append({"task": s["task"], "episode": s["episode"], "seed": seeds.get((s["task"], s["episode"])), "t": s["t"],
                    "instruction": s["instruction"], **sequence_fields(preds, labels), "teacher_forced": tf_ok,
                    "keypoints": kps})
    return out


# ---- the simulator pass -----------------------------------------------------------------------------


# A keypoint "lands on" the nearest described object whose centre is this close in xy (a bowl's rim is 6 cm out).
LANDING_RADIUS_M = 0.08


def landing(task: Any, xy: np.ndarray) -> str | None:
    """The role (:meth:`cliport6d.task.Task.object_roles`) of the object nearest ``xy`` (2,) world
    metres, ``"nothing"`` when none is within :data:`LANDING_RADIUS_M`, None for a task whose
    objects are not described."""
    from cliport6d.sim.objects import actor_pose

    roles = task.object_roles()
    if not roles:
        return None
    best, best_d = "nothing", LANDING_RADIUS_M
    for role, actors in roles.items():
        for a in actors:
            d = float(np.linalg.norm(actor_pose(a).position[:2] - np.asarray(xy, np.float64)[:2]))
            if d < best_d:
                best, best_d = role, d
    return best


def diagnose_execution(model, spec: LabelSpec, mode: dict, camera: dict, task: str, split: str, seeds: Sequence[int],
                       privileged_keypoint_count: bool = False, privileged_gripper: bool = False,
                       progress: bool = True, turn_unreachable: bool = True) -> dict:
    """The model policy on ``seeds`` in the simulator, as ``scripts/eval.py`` runs it; per episode
    and step the execution's outcome, and a count of (failed keypoint index, reason)."""
    from cliport6d.policy import ModelPolicy
    from cliport6d.rollout import run_episode
    from cliport6d.sim.robot import Executor
    from cliport6d.task import make_task

    env = make_task(task, split=split, camera=camera)
    try:
        env.reset(seed=0)
        executor = Executor(env, turn_unreachable=turn_unreachable)
        policy = ModelPolicy(model, spec, mode, privileged_keypoint_count=privileged_keypoint_count,
                             privileged_gripper=privileged_gripper)
        landed: list[list[str | None]] = []

        def act(topdown, instruction, env):  # what each keypoint lands on, before the action moves anything
            action = policy(topdown, instruction, env)
            if action is not None:
                landed.append([landing(env.unwrapped, kp.position[:2]) for kp in action])
            return action

        episodes = []
        for seed in tqdm(seeds, desc=f"execute {task} {split}", unit="episode", disable=not progress):
            landed.clear()
            res = run_episode(env, executor, spec.heightmap, act, int(seed))
            assert len(landed) == len(res.steps), "one landing record per executed action"
            steps = [{"t": t, "instruction": st.instruction, "n_keypoints": len(st.action), "ok": bool(st.execution.ok),
                      "failed_keypoint": st.execution.failed_keypoint, "reason": st.execution.reason,
                      "reward": float(st.reward), "landed": lands} for t, (st, lands) in enumerate(zip(res.steps, landed))]
            episodes.append({"seed": int(seed), "score": 100 * float(res.reward), "success": bool(res.success),
                             "stopped": res.stopped, "steps": steps})
    finally:
        env.close()
    return {"privileged": bool(policy.privileged), "episodes": episodes, "summary": summarise_execution(episodes)}


def reason_class(reason: str | None) -> str | None:
    """``"move:IK failed"`` -> ``"move"`` (the executor's stage that failed)."""
    return None if reason is None else reason.split(":")[0]


def reason_kind(reason: str | None) -> str | None:
    """The reason with its numbers replaced by ``N`` (``"approach:plan:IK Failed! Distance 0.08 is
    greater than threshold 0.001."`` -> ``"... Distance N is greater than threshold N."``), so the
    same failure counts once however far off each attempt was."""
    return None if reason is None else re.sub(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", "N", reason)


def summarise_execution(episodes: Sequence[Mapping[str, Any]]) -> dict:
    """Score / success over ``episodes`` and counts of failures by (keypoint index, reason): the
    reason with its numbers replaced (:func:`reason_kind`) and, coarser, the stage that failed
    (:func:`reason_class`); and counts of (keypoint index, role it landed on) where steps record
    ``landed``. Raw reasons stay in the per-step records."""
    fails = collections.Counter()
    classes = collections.Counter()
    for e in episodes:
        for s in e["steps"]:
            if s["reason"] is not None:
                fails[(s["failed_keypoint"], reason_kind(s["reason"]))] += 1
                classes[(s["failed_keypoint"], reason_class(s["reason"]))] += 1

    def table(c: collections.Counter, key: str) -> list[dict]:
        rows = [{"keypoint": k, key: r, "count": n} for (k, r), n in c.items()]
        return sorted(rows, key=lambda x: (-x["count"], -1 if x["keypoint"] is None else x["keypoint"], x[key]))

    lands = collections.Counter((k, role) for e in episodes for s in e["steps"]
                                for k, role in enumerate(s.get("landed") or []) if role is not None)
    scores = np.array([e["score"] for e in episodes], np.float64)
    return {
        "n_episodes": len(episodes),
        "mean_score": float(scores.mean()) if len(scores) else None,
        "success_rate": float(np.mean([e["success"] for e in episodes])) if episodes else None,
        "mean_steps": float(np.mean([len(e["steps"]) for e in episodes])) if episodes else None,
        "stopped": dict(collections.Counter(e["stopped"] for e in episodes)),
        "failures": table(fails, "reason"),
        "failure_classes": table(classes, "reason_class"),
        "landed": table(lands, "role"),
    }


# ---- the report -------------------------------------------------------------------------------------


def _md(text: Any) -> str:
    """Text safe inside a markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _cell(s: dict | None, kind: str, name: str) -> str:
    if s is None:
        return "-"
    if kind == "frac":
        return f"{100 * s['frac']:.0f}%"
    if kind == "rank":
        return f"{s['median']:.0f} / {100 * s['top1']:.0f}%"
    digits = 4 if name.endswith("_m") or "prob" in name or "gripper" in name else 2
    return f"{s['mean']:.{digits}f} / {s['median']:.{digits}f}"


def keypoint_table(agg: Mapping[str, Any]) -> str:
    """Markdown: one column per keypoint index, one row per metric (rows without data left out)."""
    per_k = agg["per_keypoint"]
    ks = sorted(int(k) for k in per_k)
    per_k = {int(k): v for k, v in per_k.items()}
    lines = ["| metric | " + " | ".join(f"k={k}" for k in ks) + " |", "|---|" + "---|" * len(ks)]
    for key, label in (("n_labelled", "labelled keypoints"), ("n_predicted", "predicted (of labelled)"),
                       ("n_missing", "missing (decode stopped early)"), ("n_extra", "extra (beyond the labels)")):
        lines.append(f"| {label} | " + " | ".join(str(per_k[k][key]) for k in ks) + " |")
    for name, label, kind in METRICS:
        cells = [per_k[k]["metrics"].get(name) for k in ks]
        if all(c is None for c in cells):
            continue
        lines.append(f"| {label} | " + " | ".join(_cell(c, kind, name) for c in cells) + " |")
    return "\n".join(lines)


def render_markdown(result: Mapping[str, Any]) -> str:
    off = result["offline"]
    seq = off["aggregate"]["sequence"]
    ck = result["checkpoint"]
    mode = result["mode"]
    out = [
        f"# Diagnosis: {result['task']} ({result['split']}, {result['n_demos']} demos)",
        "",
        f"Checkpoint `{ck['path']}` (model {ck['model']}, step {ck['step']}, trained on {ck['n_demos']} demos); "
        f"mode {mode.get('name', '?')}: {result['grid']['shape'][0]} x {result['grid']['shape'][1]} cells of "
        f"{result['grid']['pixel_size_mm']:.3f} mm, {mode['n_rotations']} yaw bins"
        + (f", {mode['roll_pitch_bins']} roll / pitch bins" if mode.get("sixdof") else "") + ".",
        "",
        "## Offline: greedy prediction vs the labels, per keypoint index k",
        "",
        f"{seq['n_steps']} demo steps. Greedy decoding as evaluation runs it; TF rows: teacher-forced decode (each "
        "keypoint's query at its labelled predecessor, heads at the labelled cell). Distances are Euclidean; "
        "'within n cells' is the Chebyshev distance; a labelled keypoint the decode did not reach counts as a miss "
        "in every percentage. Heatmap rows: the labelled cell's probability and rank (1 = the argmax) in the pick "
        "heatmap (k=0) or the greedy transport volume at the labelled rotation (k>0).",
        "",
        keypoint_table(off["aggregate"]),
        "",
        f"Sequence length: predicted = labelled in {100 * seq['length_exact']:.0f}% of steps; "
        f"mean predicted {seq['mean_pred_length']:.2f} vs labelled {seq['mean_label_length']:.2f}; "
        "predicted - labelled: " + ", ".join(f"{e}: {c}" for e, c in seq["length_error_counts"].items()) + ".",
    ]
    ex = result.get("execution")
    if ex is not None:
        s = ex["summary"]
        out += [
            "",
            "## Execution in the simulator (the demos' seeds)" + (" (privileged: reads the oracle)" if ex.get("privileged") else ""),
            "",
            f"{s['n_episodes']} episodes: mean score {s['mean_score']:.1f}, success {100 * s['success_rate']:.0f}%, "
            f"mean steps {s['mean_steps']:.2f}; stopped: " + ", ".join(f"{k} {v}" for k, v in s["stopped"].items()) + ".",
            "",
            "| failed keypoint | reason | count |",
            "|---|---|---|",
        ]
        out += [f"| {'-' if r['keypoint'] is None else r['keypoint']} | {_md(r['reason'])} | {r['count']} |" for r in s["failures"]]
        if not s["failures"]:
            out.append("| - | (no execution failures) | 0 |")
        else:
            by_k = collections.defaultdict(dict)
            for r in s["failure_classes"]:
                by_k["-" if r["keypoint"] is None else r["keypoint"]][r["reason_class"]] = r["count"]
            stages = sorted({r["reason_class"] for r in s["failure_classes"]})
            out += ["", "Failures by keypoint and stage (`-`: returning home after the action):", "",
                    "| failed keypoint | " + " | ".join(_md(st) for st in stages) + " |", "|---|" + "---|" * len(stages)]
            for k in sorted(by_k, key=lambda k: (k == "-", k if k != "-" else 0)):
                out.append(f"| {k} | " + " | ".join(str(by_k[k].get(st, 0)) for st in stages) + " |")
        if s.get("landed"):
            roles = sorted({r["role"] for r in s["landed"]})
            by_k = collections.defaultdict(dict)
            for r in s["landed"]:
                by_k[r["keypoint"]][r["role"]] = r["count"]
            out += ["", "What each keypoint landed on when chosen (the task's object nearest it within "
                    f"{100 * LANDING_RADIUS_M:.0f} cm; counts over all steps):", "",
                    "| keypoint | " + " | ".join(_md(r) for r in roles) + " |", "|---|" + "---|" * len(roles)]
            for k in sorted(by_k):
                out.append(f"| {k} | " + " | ".join(str(by_k[k].get(r, 0)) for r in roles) + " |")
        out += ["", "| seed | score | success | stopped | steps: failed keypoint / reason |", "|---|---|---|---|---|"]
        for e in ex["episodes"]:
            what = "; ".join(f"t{st['t']}: " + ("ok" if st["reason"] is None else
                                                 f"k={'-' if st['failed_keypoint'] is None else st['failed_keypoint']} {st['reason']}")
                             + (f" ({' -> '.join(st['landed'])})" if st.get("landed") and None not in st["landed"] else "")
                             for st in e["steps"]) or "(no steps)"
            out.append(f"| {e['seed']} | {e['score']:.1f} | {'yes' if e['success'] else 'no'} | {e['stopped']} | {_md(what)} |")
    return "\n".join(out) + "\n"


def summary_lines(result: Mapping[str, Any]) -> list[str]:
    """A few lines for the terminal: per keypoint the headline errors, then the execution."""
    lines = []
    for k, e in result["offline"]["aggregate"]["per_keypoint"].items():
        m = e["metrics"]

        def get(name: str, field: str, scale: float = 1.0, fmt: str = ".2f") -> str:
            return "-" if name not in m else format(scale * m[name][field], fmt)

        lines.append(f"k={k}: n={e['n_labelled']} missing={e['n_missing']} cell err {get('cell_dist', 'mean')} cells "
                     f"({get('cell_dist_mm', 'mean', fmt='.1f')} mm), within 1 cell {get('within_1', 'frac', 100, '.0f')}%, "
                     f"yaw exact {get('yaw_exact', 'frac', 100, '.0f')}%, rot exact {get('rot_exact', 'frac', 100, '.0f')}%, "
                     f"heatmap rank median {get('heatmap_rank', 'median', fmt='.0f')}, "
                     f"TF within 1 cell {get('tf_within_1', 'frac', 100, '.0f')}%")
    seq = result["offline"]["aggregate"]["sequence"]
    lines.append(f"sequence length exact {100 * seq['length_exact']:.0f}% ({seq['n_steps']} steps)")
    ex = result.get("execution")
    if ex is not None:
        s = ex["summary"]
        top = ", ".join(f"k={r['keypoint']} {r['reason']} x{r['count']}" for r in s["failures"][:5]) or "none"
        lines.append(f"execution: score {s['mean_score']:.1f}, success {100 * s['success_rate']:.0f}% "
                     f"over {s['n_episodes']} episodes; failures: {top}")
    return lines


# ---- the entry point --------------------------------------------------------------------------------


def _header(path: Path) -> dict:
    """An episode file's seed and recorded config (mode, camera), without reading its arrays."""
    import h5py

    with h5py.File(path, "r") as f:
        return {"seed": int(f.attrs["seed"]), "config": json.loads(f.attrs["config"])}


def _base_mode(sixdof: bool) -> dict:
    """configs/mode/planar.yaml or sixdof.yaml as a dict (execution settings absent from a checkpoint)."""
    from cliport6d.sim.cameras import CONFIG_DIR

    return OmegaConf.to_container(OmegaConf.load(Path(CONFIG_DIR) / "mode" / f"{'sixdof' if sixdof else 'planar'}.yaml"),
                                  resolve=True)


def execution_mode(ck_mode: Mapping[str, Any], demo_mode: Mapping[str, Any] | None) -> tuple[dict, str]:
    """The full mode config: the checkpoint's grid and bins (``MODE_KEYS``) over the mode the demos
    were made with (the primitive's and executor's settings: approach, pick_depth, ...); without a
    recorded one, over configs/mode/planar|sixdof.yaml. -> (mode, where the rest came from)."""
    if demo_mode:
        base, source = dict(demo_mode), "demo files"
    else:
        base, source = _base_mode(bool(ck_mode["sixdof"])), f"configs/mode/{'sixdof' if ck_mode['sixdof'] else 'planar'}.yaml"
    base.pop("defaults", None)
    return {**base, **{k: ck_mode[k] for k in MODE_KEYS if k in ck_mode}}, source


def diagnose(cfg: DictConfig) -> dict:
    """Run ``cfg`` (configs/diagnose.yaml); writes ``diagnose.json`` and ``diagnose.md`` in
    ``cfg.out_dir`` and returns the result dict."""
    import torch

    cpu.configure(cfg.threads or None)
    device = str(cfg.device)
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if OmegaConf.is_missing(cfg, "checkpoint") or cfg.checkpoint is None:
        raise CheckpointError("checkpoint=PATH is required (a checkpoints/stepNNNNNNN.pt or last.pt of a training run)")
    tasks = expand_tasks(cfg.task)
    if len(tasks) != 1:
        raise ValueError(f"diagnose one task at a time; task={cfg.task} names {len(tasks)}: {tasks}")
    task, split, n_demos = tasks[0], str(cfg.split), int(cfg.n_demos)
    ckpt_path = Path(str(cfg.checkpoint))
    ck = load_checkpoint(ckpt_path, map_location=device, trust=bool(cfg.trust_checkpoint))
    model = ck.model.eval()
    # The grid and bins are the checkpoint's; the demo files must be on that grid (read_episode
    # names the file and both grids otherwise), and their angles are binned with its bins.
    grid_spec = LabelSpec.from_config(ck.mode_cfg)
    data = DemoDataset(cfg.data_dir, [task], split, n_demos, grid_spec)
    headers = {p.name: _header(p) for p in data.episodes[task]}
    first = next(iter(headers.values()))
    mode, mode_source = execution_mode(ck.mode_cfg, first["config"].get("mode"))
    spec = LabelSpec.from_config(mode)  # the checkpoint's grid and bins; approach from the full mode
    seeds = {(task, name): h["seed"] for name, h in headers.items()}

    steps = diagnose_offline(model, data, seeds, spec, teacher_forced=bool(cfg.teacher_forced), progress=bool(cfg.progress))
    result: dict[str, Any] = {
        "task": task, "split": split, "n_demos": n_demos, "data_dir": str(cfg.data_dir),
        "episodes": [{"file": name, "seed": h["seed"]} for name, h in headers.items()],
        "checkpoint": {"path": str(ckpt_path), "model": ck.model_cfg.get("name", "model"), "step": ck.extra.get("step"),
                       "n_demos": ck.extra.get("n_demos")},
        "mode": mode, "mode_source": f"grid and bins: checkpoint; other settings: {mode_source}",
        "grid": {"shape": list(spec.heightmap.shape), "pixel_size_mm": spec.heightmap.pixel_size * 1000.0},
        "heads": dict(model.settings.heads),
        "offline": {"aggregate": aggregate(steps), "steps": steps},
        "execution": None,
    }
    if cfg.execute:
        camera = OmegaConf.to_container(cfg.camera, resolve=True) if cfg.get("camera") is not None else first["config"].get("camera")
        if not camera:
            raise DatasetError(f"{data.episodes[task][0]} records no camera rig; pass camera=five (or the rig the demos were made with)")
        result["camera"] = camera
        result["execution"] = diagnose_execution(
            model, spec, mode, camera, task, split, [h["seed"] for h in headers.values()],
            privileged_keypoint_count=bool(cfg.privileged_keypoint_count), privileged_gripper=bool(cfg.privileged_gripper),
            progress=bool(cfg.progress), turn_unreachable=bool(cfg.turn_unreachable))
    result["config"] = OmegaConf.to_container(cfg, resolve=True)
    out = Path(str(cfg.out_dir))
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "diagnose.json", _plain(result))
    write_text_atomic(out / "diagnose.md", render_markdown(result))
    result["files"] = {"json": str(out / "diagnose.json"), "markdown": str(out / "diagnose.md")}
    return result


def _plain(obj: Any) -> Any:
    """numpy scalars / arrays and int dict keys -> JSON-ready Python values."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    return obj
