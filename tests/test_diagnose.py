"""cliport6d.diagnose: per-keypoint errors of a checkpoint on demo files, and (slow) execution.

Demo files here are synthetic (written with ``write_episode`` from made-up top-down maps and
keypoint sequences, no simulator), the checkpoints untrained tiny models (configs/model/tiny.yaml on
planar_tiny / sixdof_tiny), so the offline tests take seconds. Every step's instruction is unique,
which lets a stand-in ``predict`` return exactly that step's labels.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from cliport6d import diagnose as dg
from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence, pick_place
from cliport6d.data.dataset import DatasetError, DemoDataset
from cliport6d.data.episodes import EpisodeFileError, write_episode, episode_path
from cliport6d.data.labels import LabelSpec, encode
from cliport6d.geometry import bin_to_yaw
from cliport6d.models import CheckpointError, PredictedKeypoint, Prediction, build_model, save_checkpoint
from cliport6d.models.cliport import CLIPort6D
from cliport6d.perception import TopDown
from cliport6d.sim.cameras import CONFIG_DIR, load_rig_config
from cliport6d.task import episode_seed

ROOT = Path(__file__).resolve().parents[1]
PLANAR_TASK = "put-blocks-in-bowls-seen-colors"
SIXDOF_TASK = "open-drawer"


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def compose_cfg(name: str, overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(name, overrides=overrides)


def mode_dict(name: str) -> dict:
    return OmegaConf.to_container(compose_cfg("train", [f"mode={name}"]).mode, resolve=True)


def random_sequence(rng: np.random.Generator, spec: LabelSpec, n: int) -> KeypointSequence:
    """``n`` keypoints inside the grid (a margin of two cells); 6-DoF ones tilted by bin-centre angles."""
    (x0, x1), (y0, y1), _ = spec.heightmap.bounds
    m = 2 * spec.heightmap.pixel_size
    pos = np.stack([rng.uniform(x0 + m, x1 - m, n), rng.uniform(y0 + m, y1 - m, n), rng.uniform(0.02, 0.25, n)], 1)
    yaw = rng.uniform(-np.pi, np.pi, n)
    if not spec.sixdof:
        assert n == 2
        return pick_place(pos[0], pos[1], pick_yaw=yaw[0], place_yaw=yaw[1])
    step = 2 * np.pi / spec.roll_pitch_bins
    return KeypointSequence(tuple(
        Keypoint.from_euler(pos[k], (step * rng.integers(-1, 2), step * rng.integers(-1, 2), yaw[k]),
                            gripper=GRIPPER_CLOSED if k % 2 == 0 else GRIPPER_OPEN)
        for k in range(n)))


def write_demos(data_dir: Path, task: str, mode: dict, lengths: list[list[int]], seed: int = 0) -> list[Path]:
    """One synthetic episode per entry of ``lengths`` (its steps' keypoint counts), seeds 0, 1, ... of train."""
    spec = LabelSpec.from_config(mode)
    rng = np.random.default_rng(seed)
    h, w = spec.heightmap.shape
    rig = load_rig_config("five")
    rig["width"] = rig["height"] = 64
    paths = []
    for i, steps in enumerate(lengths):
        s = episode_seed("train", i)
        out = []
        for t, n in enumerate(steps):
            height = (rng.random((h, w)) * 0.05).astype(np.float32)
            color = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
            out.append({"topdown": TopDown(color, height, np.ones((h, w), bool)), "instruction": f"episode {s} step {t}",
                        "reward": 0.0, "keypoints": encode(random_sequence(rng, spec, n), spec)})
        paths.append(write_episode(episode_path(data_dir, task, "train", s), task=task, split="train", seed=s,
                                   label_spec=spec, config={"mode": mode, "camera": rig}, info={}, steps=out, reward=1.0))
    return paths


def make_checkpoint(path: Path, mode: dict) -> Path:
    model = build_model(compose_cfg("train", ["model=tiny"]).model, mode)
    return save_checkpoint(path, model, extra={"step": 7, "n_demos": 2})


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    d = tmp_path_factory.mktemp("planar")
    mode = mode_dict("planar_tiny")
    write_demos(d / "data", PLANAR_TASK, mode, [[2, 2], [2]])
    return {"data": d / "data", "ckpt": make_checkpoint(d / "ck.pt", mode), "mode": mode, "task": PLANAR_TASK, "n_steps": 3}


@pytest.fixture(scope="module")
def sixdof(tmp_path_factory):
    d = tmp_path_factory.mktemp("sixdof")
    mode = mode_dict("sixdof_tiny")
    write_demos(d / "data", SIXDOF_TASK, mode, [[3], [5]], seed=1)
    return {"data": d / "data", "ckpt": make_checkpoint(d / "ck.pt", mode), "mode": mode, "task": SIXDOF_TASK, "n_steps": 2}


def diag_cfg(case: dict, out: Path, *extra: str):
    return compose_cfg("diagnose", [f"checkpoint={case['ckpt']}", f"data_dir={case['data']}", f"task={case['task']}",
                                    "split=train", "n_demos=2", f"out_dir={out}", "progress=false", "threads=1", *extra])


def perfect(labels: dict, spec: LabelSpec, heads: dict) -> list[PredictedKeypoint]:
    """Keypoints that decode to exactly ``labels`` (:func:`dg.step_labels`)."""
    n = len(labels["rc"])
    out = []
    for k in range(n):
        r, c = (int(v) for v in labels["rc"][k])
        yb = int(labels["yaw_bin"][k])
        out.append(PredictedKeypoint(
            row=r, col=c, yaw_bin=yb, yaw=float(bin_to_yaw(yb, spec.n_rotations)), z=float(labels["z"][k]),
            roll=float(spec.bin_to_roll_pitch(labels["roll_bin"][k])), pitch=float(spec.bin_to_roll_pitch(labels["pitch_bin"][k])),
            gripper=float(labels["gripper"][k]) if heads["gripper"] else None,
            stop=(1.0 if k == n - 1 else 0.0) if heads["stop"] else None,
            position=spec.heightmap.pixel_to_world(np.array([r, c]), height=float(labels["z"][k]))))
    return out


def one_hot_maps(labels: dict, spec: LabelSpec, absolute: bool = False) -> tuple[np.ndarray, list[np.ndarray]]:
    """The labels as one-hot heatmaps; the volumes' rotation axis is the yaw change from keypoint
    k - 1, or the yaw itself with ``absolute`` (a gripper-frame transport)."""
    h, w = spec.heightmap.shape
    att = np.zeros((h, w))
    att[tuple(labels["rc"][0])] = 1
    vols = []
    for k in range(1, len(labels["rc"])):
        v = np.zeros((spec.n_rotations, h, w))
        rot = labels["yaw_bin"][k] if absolute else (labels["yaw_bin"][k] - labels["yaw_bin"][k - 1]) % spec.n_rotations
        v[rot, labels["rc"][k][0], labels["rc"][k][1]] = 1
        vols.append(v)
    return att, vols


def assert_tables_well_formed(md: str) -> None:
    """Every markdown table row has as many cells as its header (no stray '|' in a cell)."""
    width = None
    for line in md.splitlines():
        if not line.startswith("|"):
            width = None
            continue
        cells = len(line.replace("\\|", "").split("|"))
        width = cells if width is None else width
        assert cells == width, line


SIXDOF_HEADS = {"pick_yaw": True, "z": True, "roll_pitch": True, "gripper": True, "stop": True}
PLANAR_HEADS = {"pick_yaw": True, "z": False, "roll_pitch": False, "gripper": False, "stop": False}
ZERO = ("cell_dist", "cell_dist_mm", "yaw_err_bins", "yaw_err_deg", "rot_err_bins", "roll_err_bins", "pitch_err_bins",
        "z_abs_err_m", "gripper_err")
TRUE = ("cell_exact", "within_1", "within_2", "yaw_exact", "rot_exact", "roll_exact", "pitch_exact", "gripper_state_ok",
        "stop_correct", "heatmap_top1")


# ---- pure comparisons ---------------------------------------------------------------------------------


@pytest.mark.parametrize("absolute", [False, True])
@pytest.mark.parametrize("mode_name, heads, n", [("sixdof_tiny", SIXDOF_HEADS, 4), ("planar_tiny", PLANAR_HEADS, 2)])
def test_a_prediction_equal_to_the_labels_has_zero_errors(mode_name, heads, n, absolute):
    spec = LabelSpec.from_config(mode_dict(mode_name))
    seq = random_sequence(np.random.default_rng(3), spec, n)
    y = encode(seq, spec)
    sample = {k: y[k] for k in ("rc", "yaw", "z", "roll", "pitch", "gripper")} | {
        "color": np.zeros(spec.heightmap.shape + (3,), np.uint8), "height": np.zeros(spec.heightmap.shape, np.float32),
        "instruction": ""}
    labels = dg.step_labels(sample, spec)
    att, vols = one_hot_maps(labels, spec, absolute)
    recs = dg.compare_step(perfect(labels, spec, heads), labels, spec, heads, att, vols, absolute_rotation=absolute)
    assert [r["k"] for r in recs] == list(range(n)) and all(r["labelled"] and r["predicted"] for r in recs)
    for r in recs:
        for f in ZERO:
            assert r[f] in (0, None), (r["k"], f, r[f])
        for f in TRUE:
            assert r[f] in (True, None), (r["k"], f, r[f])
        assert r["heatmap_prob"] == 1.0 and r["heatmap_rank"] == 1 and r["heatmap_cell_rank"] == 1
        assert (r["rot_err_bins"] is None) == (r["k"] == 0)
        on = {"z_abs_err_m": heads["z"], "roll_err_bins": heads["roll_pitch"], "gripper_err": heads["gripper"],
              "stop_correct": heads["stop"]}
        for f, want in on.items():
            assert (r[f] is not None) == want, f
    assert dg.sequence_fields(perfect(labels, spec, heads), labels) == {"n_label": n, "n_pred": n, "length_error": 0,
                                                                        "length_exact": True}


def test_known_errors_are_measured_in_cells_mm_and_circular_bins():
    spec = LabelSpec.from_config(mode_dict("sixdof_tiny"))  # 22.5 mm cells, 8 yaw bins, 8 roll / pitch bins
    labels = {"rc": np.array([[10, 10], [20, 5], [3, 3]]), "yaw_bin": np.array([0, 7, 2]), "z": np.array([0.1, 0.2, 0.3]),
              "roll_bin": np.array([0, 1, 0]), "pitch_bin": np.array([7, 0, 0]), "gripper": np.array([1.0, 1.0, 0.0])}
    preds = perfect(labels, spec, SIXDOF_HEADS)
    ps = spec.heightmap.pixel_size
    preds[0] = PredictedKeypoint(11, 12, 7, 0.0, 0.15, 0.0, float(spec.bin_to_roll_pitch(1)), 0.8, 0.9, np.zeros(3))
    preds = preds[:2]  # the decode stopped after keypoint 1
    preds[1] = PredictedKeypoint(20, 5, 7, 0.0, 0.2, float(spec.bin_to_roll_pitch(5)), 0.0, 0.3, 0.7, np.zeros(3))
    recs = dg.compare_step(preds, labels, spec, SIXDOF_HEADS)
    r0, r1, r2 = recs
    assert r0["cell_dist"] == pytest.approx(math.sqrt(5)) and r0["cell_dist_mm"] == pytest.approx(math.sqrt(5) * ps * 1000)
    assert (r0["within_1"], r0["within_2"], r0["cell_exact"]) == (False, True, False)
    assert r0["yaw_err_bins"] == 1 and r0["yaw_err_deg"] == pytest.approx(45)  # bin 7 vs 0: one bin around the circle
    assert r0["pitch_err_bins"] == 2 and r0["roll_err_bins"] == 0  # pitch bin 1 vs 7
    assert r0["z_err_m"] == pytest.approx(0.05) and r0["z_abs_err_m"] == pytest.approx(0.05)
    assert r0["gripper_err"] == pytest.approx(0.2) and r0["gripper_state_ok"]
    assert r0["stop_correct"] is False  # stop 0.9 at keypoint 0 of 3
    # the absolute yaw is right, but the rotation from keypoint 0 is (7 - 7) = 0 where the label's is (7 - 0) = 7
    assert r1["cell_exact"] and r1["yaw_exact"] and r1["rot_err_bins"] == 1 and r1["label"]["rot_bin"] == 7
    assert r1["roll_err_bins"] == 4 and r1["roll_err_deg"] == pytest.approx(180)
    assert r1["gripper_state_ok"] is False and r1["stop_correct"] is False
    # keypoint 2 was not predicted: no errors, and a miss in every fraction
    assert not r2["predicted"] and r2["cell_dist"] is None and r2["within_1"] is False and r2["stop_correct"] is False
    assert dg.sequence_fields(preds, labels)["length_error"] == -1


def test_rotation_error_is_the_yaw_change_from_the_previous_keypoint():
    spec = LabelSpec.from_config(mode_dict("planar_tiny"))  # 8 rotations
    labels = {"rc": np.array([[1, 1], [2, 2]]), "yaw_bin": np.array([1, 3]), "z": np.zeros(2), "roll_bin": np.zeros(2, int),
              "pitch_bin": np.zeros(2, int), "gripper": np.array([1.0, 0.0])}

    def kp(yb):
        return PredictedKeypoint(1, 1, yb, 0.0, 0.0, 0.0, 0.0, None, None, np.zeros(3))

    # the pick yaw one bin off, the place yaw right: absolute error 0 but the rotation (2 -> 3) off by one
    recs = dg.compare_step([kp(2), kp(3)], labels, spec, PLANAR_HEADS)
    assert recs[1]["yaw_err_bins"] == 0 and recs[1]["rot_err_bins"] == 1 and recs[1]["label"]["rot_bin"] == 2
    # without pick_yaw the absolute yaws are not predicted: only the rotation compares
    recs = dg.compare_step([kp(0), kp(2)], labels, spec, dict(PLANAR_HEADS, pick_yaw=False))
    assert recs[0]["yaw_err_bins"] is None and recs[1]["yaw_exact"] is None and recs[1]["rot_exact"]
    assert dg.circular_bin_error(0, 7, 8) == 1 and dg.circular_bin_error(2, 6, 8) == 4 and dg.circular_bin_error(5, 5, 8) == 0


def test_rank_counts_strictly_more_probable_entries():
    p = np.array([[0.1, 0.4], [0.4, 0.1]])
    assert dg.rank_of(p, (0, 1)) == (0.4, 1) and dg.rank_of(p, (1, 1)) == (0.1, 3)


def test_aggregation_counts_per_keypoint_index():
    def rec(k, labelled=True, predicted=True, **f):
        return {"k": k, "labelled": labelled, "predicted": predicted, **f}

    steps = [
        {"n_label": 2, "n_pred": 2, "length_error": 0, "length_exact": True,
         "keypoints": [rec(0, cell_dist=0.0, within_1=True, heatmap_rank=1), rec(1, cell_dist=3.0, within_1=False, heatmap_rank=4)]},
        {"n_label": 2, "n_pred": 3, "length_error": 1, "length_exact": False,
         "keypoints": [rec(0, cell_dist=2.0, within_1=False, heatmap_rank=2), rec(1, cell_dist=1.0, within_1=True, heatmap_rank=1),
                       rec(2, labelled=False)]},
        {"n_label": 3, "n_pred": 1, "length_error": -2, "length_exact": False,
         "keypoints": [rec(0, cell_dist=1.0, within_1=True, heatmap_rank=1), rec(1, predicted=False, cell_dist=None, within_1=False),
                       rec(2, predicted=False, cell_dist=None, within_1=False)]},
    ]
    agg = dg.aggregate(steps)
    k0, k1, k2 = (agg["per_keypoint"][k] for k in (0, 1, 2))
    assert (k0["n_labelled"], k0["n_predicted"], k0["n_missing"], k0["n_extra"]) == (3, 3, 0, 0)
    assert (k1["n_labelled"], k1["n_predicted"], k1["n_missing"]) == (3, 2, 1)
    assert (k2["n_labelled"], k2["n_missing"], k2["n_extra"]) == (1, 1, 1)
    assert k0["metrics"]["cell_dist"] == {"n": 3, "mean": 1.0, "median": 1.0}
    assert k0["metrics"]["within_1"] == {"n": 3, "frac": pytest.approx(2 / 3)}
    assert k0["metrics"]["heatmap_rank"] == {"n": 3, "mean": pytest.approx(4 / 3), "median": 1.0, "top1": pytest.approx(2 / 3)}
    assert k1["metrics"]["cell_dist"]["n"] == 2 and k1["metrics"]["cell_dist"]["mean"] == 2.0  # the missing one left out
    assert k1["metrics"]["within_1"] == {"n": 3, "frac": pytest.approx(1 / 3)}  # ... but counted as a miss
    assert "yaw_exact" not in k0["metrics"]  # nothing recorded, no entry
    seq = agg["sequence"]
    assert seq["n_steps"] == 3 and seq["length_exact"] == pytest.approx(1 / 3)
    assert seq["length_error_counts"] == {"-2": 1, "0": 1, "1": 1}
    assert seq["mean_pred_length"] == 2.0 and seq["mean_label_length"] == pytest.approx(7 / 3)


def test_execution_summary_counts_keypoint_and_reason():
    def step(k, reason):
        return {"t": 0, "failed_keypoint": k, "reason": reason, "ok": reason is None}

    eps = [{"seed": 0, "score": 100.0, "success": True, "stopped": "success", "steps": [step(None, None)]},
           {"seed": 1, "score": 0.0, "success": False, "stopped": "max_steps",
            "steps": [step(2, "move:plan:IK Failed! Distance 0.08 is greater than threshold 0.001000."),
                      step(2, "move:plan:IK Failed! Distance 0.1 is greater than threshold 0.001000."), step(0, "grasp:empty")]},
           {"seed": 2, "score": 50.0, "success": False, "stopped": "max_steps", "steps": [step(2, "move:plan:Timeout"), step(None, "home:x")]}]
    s = dg.summarise_execution(eps)
    assert s["n_episodes"] == 3 and s["mean_score"] == 50.0 and s["success_rate"] == pytest.approx(1 / 3)
    ik = "move:plan:IK Failed! Distance N is greater than threshold N."  # one failure however far off
    assert s["failures"][0] == {"keypoint": 2, "reason": ik, "count": 2}
    assert {(r["keypoint"], r["reason"]): r["count"] for r in s["failures"]} == {
        (2, ik): 2, (0, "grasp:empty"): 1, (2, "move:plan:Timeout"): 1, (None, "home:x"): 1}
    assert {(r["keypoint"], r["reason_class"]): r["count"] for r in s["failure_classes"]} == {
        (2, "move"): 3, (0, "grasp"): 1, (None, "home"): 1}
    assert s["stopped"] == {"success": 1, "max_steps": 2}


# ---- the whole offline pass on a checkpoint and demo files ---------------------------------------------


def _label_lookup(case: dict) -> tuple[dict, LabelSpec]:
    spec = LabelSpec.from_config(case["mode"])
    data = DemoDataset(case["data"], [case["task"]], "train", 2, spec)
    return {s["instruction"]: dg.step_labels(s, spec) for s in data.samples}, spec


def _perfect_predict(case: dict, heads: dict):
    table, spec = _label_lookup(case)

    def predict(self, color, height, instruction):
        labels = table[instruction[0]]
        att, vols = one_hot_maps(labels, spec)
        return Prediction([perfect(labels, spec, heads)], torch.from_numpy(att)[None], [torch.from_numpy(v)[None] for v in vols])

    return predict


@pytest.mark.parametrize("case_name", ["planar", "sixdof"])
def test_diagnose_with_label_perfect_predictions_reports_zero_errors(case_name, request, tmp_path, monkeypatch):
    case = request.getfixturevalue(case_name)
    heads = SIXDOF_HEADS if case_name == "sixdof" else PLANAR_HEADS
    monkeypatch.setattr(CLIPort6D, "predict", _perfect_predict(case, heads))
    res = dg.diagnose(diag_cfg(case, tmp_path, "teacher_forced=false"))
    agg = res["offline"]["aggregate"]
    assert agg["sequence"]["n_steps"] == case["n_steps"] and agg["sequence"]["length_exact"] == 1.0
    for k, e in agg["per_keypoint"].items():
        assert e["n_missing"] == 0 and e["n_extra"] == 0
        m = e["metrics"]
        for f in ZERO:
            if f in m:
                assert m[f]["mean"] == 0, (k, f)
        for f in TRUE:
            if f in m:
                assert m[f]["frac"] == 1.0, (k, f)
        assert m["heatmap_rank"]["median"] == 1 and m["heatmap_rank"]["top1"] == 1.0
        assert ("roll_exact" in m) == (case_name == "sixdof") and ("stop_correct" in m) == (case_name == "sixdof")
        assert not any(name.startswith("tf_") for name in m)


def test_diagnose_planar_writes_json_and_markdown(planar, tmp_path):
    res = dg.diagnose(diag_cfg(planar, tmp_path))
    data = json.loads((tmp_path / "diagnose.json").read_text())
    md = (tmp_path / "diagnose.md").read_text()
    assert data["mode"]["name"] == "planar_tiny" and data["mode"]["n_rotations"] == 8 and data["grid"]["shape"] == [64, 32]
    assert data["checkpoint"]["step"] == 7 and data["execution"] is None
    assert [e["seed"] for e in data["episodes"]] == [0, 1]
    steps = data["offline"]["steps"]
    assert len(steps) == 3 and [(s["seed"], s["t"]) for s in steps] == [(0, 0), (0, 1), (1, 0)]
    for s in steps:
        assert s["n_pred"] == s["n_label"] == 2 and s["teacher_forced"]
        k0, k1 = s["keypoints"]
        # keypoint 0 comes from the same attention map under teacher forcing
        assert k0["tf_cell_dist"] == pytest.approx(k0["cell_dist"]) and k0["tf_prob"] == pytest.approx(k0["heatmap_prob"], rel=1e-4)
        assert 1 <= k0["heatmap_rank"] <= 64 * 32 and 1 <= k1["heatmap_rank"] <= 8 * 64 * 32
        assert k1["tf_rank"] >= 1 and k1["rot_err_bins"] is not None and k1["z_abs_err_m"] is None  # planar: no z head
    per_k = data["offline"]["aggregate"]["per_keypoint"]
    assert set(per_k) == {"0", "1"} and per_k["0"]["n_labelled"] == 3 == per_k["1"]["n_labelled"]
    assert per_k["1"]["metrics"]["within_1"]["n"] == 3
    assert "| metric | k=0 | k=1 |" in md and "| within 1 cell |" in md and "TF within 1 cell" in md
    assert "roll error" not in md  # rows a planar model has no data for are left out
    assert_tables_well_formed(md)
    assert res["files"]["markdown"] == str(tmp_path / "diagnose.md")
    print(md)


def test_diagnose_sixdof_tiny(sixdof, tmp_path):
    res = dg.diagnose(diag_cfg(sixdof, tmp_path))
    steps = res["offline"]["steps"]
    assert [s["n_label"] for s in steps] == [3, 5]
    for s in steps:
        n_pred = s["n_pred"]
        assert 1 <= n_pred <= 8 and s["length_error"] == n_pred - s["n_label"]
        assert len(s["keypoints"]) == max(n_pred, s["n_label"])
        for r in s["keypoints"]:
            if r["labelled"] and r["predicted"]:
                assert r["roll_err_bins"] is not None and r["z_abs_err_m"] is not None and r["gripper_err"] is not None
                assert r["stop_correct"] is not None and 0 <= r["roll_err_bins"] <= 4
            if r["labelled"]:  # teacher forcing covers every labelled keypoint, however long the decode
                assert r["tf_roll_exact"] is not None and r["tf_stop_correct"] is not None and r["tf_rank"] >= 1
    per_k = res["offline"]["aggregate"]["per_keypoint"]
    assert per_k[4]["n_labelled"] == 1 and per_k[0]["n_labelled"] == 2
    md = (tmp_path / "diagnose.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| metric"))
    assert header == "| metric | " + " | ".join(f"k={k}" for k in sorted(per_k)) + " |"  # a column per keypoint index
    assert "roll error" in md and "stop decision right" in md and "abs z error" in md
    assert_tables_well_formed(md)


def test_clear_errors(planar, sixdof, tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        dg.diagnose(diag_cfg(dict(planar, ckpt=tmp_path / "none.pt"), tmp_path))
    with pytest.raises(DatasetError, match=r"0 episodes, 2 requested.*scripts/demos.py"):
        dg.diagnose(diag_cfg(dict(planar, data=tmp_path / "empty"), tmp_path))
    with pytest.raises(DatasetError, match="2 episodes, 5 requested"):
        dg.diagnose(diag_cfg(planar, tmp_path, "n_demos=5"))
    # demos made on another grid than the checkpoint's
    with pytest.raises(EpisodeFileError, match="another mode"):
        dg.diagnose(diag_cfg(dict(sixdof, ckpt=planar["ckpt"], task=SIXDOF_TASK), tmp_path))


def test_script_prints_a_summary(planar, tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "diagnose.py"), f"checkpoint={planar['ckpt']}",
                        f"data_dir={planar['data']}", f"task={PLANAR_TASK}", "n_demos=2", f"out_dir={tmp_path}",
                        "teacher_forced=false", "threads=1"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "k=0:" in p.stdout and "k=1:" in p.stdout and "diagnose.md" in p.stdout
    assert (tmp_path / "diagnose.json").is_file()
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "diagnose.py"), f"data_dir={planar['data']}", f"out_dir={tmp_path}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode != 0 and "checkpoint=PATH is required" in p.stderr


# ---- execution in the simulator ----------------------------------------------------------------------


@pytest.mark.slow
def test_execute_records_failed_keypoints_and_reasons(planar, tmp_path):
    res = dg.diagnose(diag_cfg(planar, tmp_path, "execute=true", "teacher_forced=false"))
    ex = res["execution"]
    assert [e["seed"] for e in ex["episodes"]] == [0, 1]
    assert res["camera"]["width"] == 64  # the rig recorded in the demo files
    counted = {}
    for e in ex["episodes"]:
        assert 0 <= e["score"] <= 100 and e["stopped"] in ("success", "max_steps", "policy_stop") and e["steps"]
        for s in e["steps"]:
            assert s["n_keypoints"] == 2 and s["ok"] == (s["reason"] is None)
            if s["reason"] is not None:
                assert s["failed_keypoint"] in (None, 0, 1)
                key = (s["failed_keypoint"], dg.reason_kind(s["reason"]))
                counted[key] = counted.get(key, 0) + 1
    assert {(r["keypoint"], r["reason"]): r["count"] for r in ex["summary"]["failures"]} == counted
    roles = {"block to move", "goal bowl", "distractor block", "distractor bowl", "nothing"}
    landed = {}
    for e in ex["episodes"]:
        for s in e["steps"]:
            assert len(s["landed"]) == s["n_keypoints"] and set(s["landed"]) <= roles
            for k, role in enumerate(s["landed"]):
                landed[(k, role)] = landed.get((k, role), 0) + 1
    assert {(r["keypoint"], r["role"]): r["count"] for r in ex["summary"]["landed"]} == landed
    md = (tmp_path / "diagnose.md").read_text()
    assert "What each keypoint landed on" in md
    assert "## Execution in the simulator" in md and "| failed keypoint | reason | count |" in md
    assert not ex["privileged"] and all(f"| {e['seed']} |" in md for e in ex["episodes"])
    if ex["summary"]["failures"]:
        assert "Failures by keypoint and stage" in md
    assert_tables_well_formed(md)
    print(md)
