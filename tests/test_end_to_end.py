"""demos -> train -> eval (val all, test best, baselines) -> report, on a tiny config."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
TASK = "put-blocks-in-bowls-seen-colors"
TINY = ["mode=planar_tiny", "camera.width=64", "camera.height=64"]


def run(script, *args, check=True):
    p = subprocess.run([PY, str(ROOT / "scripts" / script), *args], cwd=ROOT, capture_output=True, text=True, timeout=900)
    if check and p.returncode != 0:
        raise AssertionError(f"{script} {' '.join(args)} failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    return p


@pytest.mark.slow
def test_demos_train_eval_report(tmp_path):
    data, runs = tmp_path / "data", tmp_path / "run"
    for split, n in (("train", 2), ("val", 1)):
        run("demos.py", f"task={TASK}", f"split={split}", f"n={n}", f"data_dir={data}", *TINY)
    run("train.py", f"task={TASK}", "model=tiny", "mode=planar_tiny", "n_demos=2", "n_val_demos=1", "steps=4",
        "save_every=2", "val_every=2", "log_every=2", f"data_dir={data}", f"run_dir={runs}")
    assert sorted(p.name for p in (runs / "checkpoints").glob("*.pt")) == ["last.pt", "step0000002.pt", "step0000004.pt"]
    assert (runs / "config.yaml").is_file() and any((runs / "tb").iterdir())
    metrics = [json.loads(line) for line in (runs / "metrics.jsonl").read_text().splitlines()]
    assert any("val/total" in m for m in metrics) and any("loss/attention" in m for m in metrics)

    common = [f"task={TASK}", "n_episodes=1", f"run_dir={runs}", *TINY]
    run("eval.py", "split=val", "checkpoint=all", *common)
    run("eval.py", "split=test", "checkpoint=best", "save_viz=true", "save_video=true", "viz_episodes=1", *common)
    run("eval.py", "split=test", "agent=random", *common)
    run("eval.py", "split=test", "agent=oracle", *common)
    results = {p.name: json.loads(p.read_text()) for p in (runs / "results").glob("*.json")}
    assert len([n for n in results if "-val-" in n]) == 2
    test = [r for r in results.values() if r["split"] == "test"]
    assert {r["agent"] for r in test} == {"model", "random", "oracle"}
    for r in results.values():
        s = r["summary"]
        assert 0 <= s["mean_score"] <= 100 and s["n_episodes"] == 1 and "config" in r
    oracle = next(r for r in test if r["agent"] == "oracle")
    assert oracle["summary"]["mean_score"] == pytest.approx(100) and oracle["privileged"]
    viz = next((runs / "results" / "viz").iterdir()) / "episode000"
    assert (viz / "step00_pick_heatmap.png").is_file() and (viz / "step00_place1_heatmap.png").is_file()
    assert (viz / "rollout.gif").is_file()

    p = run("eval.py", "split=test", "checkpoint=last", f"task={TASK}", f"run_dir={runs}", "mode=planar", check=False)
    assert p.returncode != 0 and "another mode config" in p.stderr

    out = tmp_path / "report"
    p = run("report.py", str(out), str(runs / "results"))
    md = (out / "report.md").read_text()
    assert "cliport" in md or "tiny" in md
    assert "random" in md and "oracle (privileged)" in md
    assert len((out / "report.csv").read_text().splitlines()) == 4


def test_bad_inputs_give_clear_errors(tmp_path):
    p = run("train.py", "task=no-such-task", f"data_dir={tmp_path}", f"run_dir={tmp_path / 'r'}", check=False)
    assert p.returncode != 0 and "unknown task" in p.stderr
    p = run("train.py", f"task={TASK}", "model=tiny", "mode=planar_tiny", f"data_dir={tmp_path / 'empty'}",
            f"run_dir={tmp_path / 'r'}", check=False)
    assert p.returncode != 0 and "scripts/demos.py" in p.stderr
    p = run("eval.py", f"task={TASK}", "checkpoint=/nonexistent.pt", f"run_dir={tmp_path / 'r'}", check=False)
    assert p.returncode != 0 and "does not exist" in p.stderr


@pytest.mark.slow
def test_sixdof_demos_train_eval(tmp_path):
    """The 6-DoF path end to end: keypoint-sequence demos, training with the pose heads and the
    learned stop, the model driving the Panda, and the label-rounded oracle."""
    task, data, runs = "open-drawer", tmp_path / "data", tmp_path / "run"
    tiny = ["mode=sixdof_tiny", "camera.width=64", "camera.height=64"]
    for split in ("train", "val"):
        run("demos.py", f"task={task}", f"split={split}", "n=1", f"data_dir={data}", *tiny)
    run("train.py", f"task={task}", "model=tiny", "mode=sixdof_tiny", "n_demos=1", "n_val_demos=1", "steps=2",
        "save_every=2", "val_every=2", "log_every=1", f"data_dir={data}", f"run_dir={runs}")
    metrics = [json.loads(line) for line in (runs / "metrics.jsonl").read_text().splitlines()]
    assert {"loss/z", "loss/roll", "loss/pitch", "loss/gripper", "loss/stop"} <= set().union(*metrics)
    common = [f"task={task}", "n_episodes=1", f"run_dir={runs}", *tiny]
    run("eval.py", "split=val", "checkpoint=all", *common)
    run("eval.py", "split=test", "checkpoint=best", "save_viz=true", "viz_episodes=1", *common)
    run("eval.py", "split=test", "agent=oracle_labels", *common)
    results = {r["agent"]: r for r in (json.loads(p.read_text()) for p in (runs / "results").glob("*-test-*.json"))}
    assert set(results) == {"model", "oracle_labels"}
    assert results["oracle_labels"]["privileged"] and not results["model"]["privileged"]
    for r in results.values():
        assert 0 <= r["summary"]["mean_score"] <= 100 and r["summary"]["n_episodes"] == 1
    viz = next((runs / "results" / "viz").iterdir()) / "episode000"
    assert (viz / "step00_pick_heatmap.png").is_file() and (viz / "step00_action.png").is_file()
