"""Learning curves and the fit check's seeds: metrics parsing, val scores per checkpoint, the PNG,
and evaluation on the seeds demo files were made from."""

import json

import numpy as np
import pytest

from cliport6d.curves import _samples, plot_run, plot_runs, read_metrics, val_scores
from cliport6d.eval import episode_seeds

TASK = "put-blocks-in-bowls-seen-colors"


def _write_run(run, steps=(10, 20, 30), resumed_at=20):
    run.mkdir(parents=True)
    rows = []
    for s in steps:
        rows.append({"step": s, "elapsed_s": 6.0 * s, "loss": 100.0 / s, "loss/attention": 50.0 / s})
        if s == resumed_at:  # a resumed run logs this step again; the later row wins
            rows.append({"step": s, "elapsed_s": 6.0 * s + 1, "loss": 1.0})
    rows.append({"step": 30, "elapsed_s": 181.0, "val/total": 7.0, "val/attention": 3.0})
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    (run / "results").mkdir()
    for step, score in ((20, 40.0), (30, 65.0)):
        result = {"task": TASK, "split": "val", "agent": "model", "step": step, "privileged": False,
                  "checkpoint": f"step{step:07d}.pt",
                  "summary": {"mean_score": score, "ci95": 5.0, "success_rate": score / 100, "n_episodes": 20}}
        (run / "results" / f"{TASK}-val-model-n10-step{step:07d}.pt.json").write_text(json.dumps(result))


def test_metrics_and_val_scores(tmp_path):
    _write_run(tmp_path / "run")
    train, val = read_metrics(tmp_path / "run")
    assert [r["step"] for r in train] == [10, 20, 30]
    assert train[1]["loss"] == 1.0  # the resumed row replaced the first
    assert [r["step"] for r in val] == [30] and val[0]["val/total"] == 7.0
    assert [(v["step"], v["mean_score"]) for v in val_scores(tmp_path / "run")] == [(20, 40.0), (30, 65.0)]


def test_a_multi_task_run_has_val_scores_per_task(tmp_path):
    run = tmp_path / "run"
    _write_run(run)
    other = {"task": "other-task", "split": "val", "agent": "model", "step": 20, "privileged": False,
             "checkpoint": "step0000020.pt", "summary": {"mean_score": 10.0, "ci95": 1.0, "success_rate": 0.1, "n_episodes": 20}}
    (run / "results" / "other-task-val-model-n10-step0000020.pt.json").write_text(json.dumps(other))
    assert [(v["task"], v["step"], v["mean_score"]) for v in val_scores(run)] == [
        ("other-task", 20, 10.0), (TASK, 20, 40.0), (TASK, 30, 65.0)]
    assert plot_run(run).is_file()


def test_curves_png(tmp_path):
    from PIL import Image

    _write_run(tmp_path / "run")
    path = plot_run(tmp_path / "run")
    assert path == tmp_path / "run" / "learning_curves.png"
    img = np.asarray(Image.open(path))
    assert img.shape[0] > 300 and img.shape[1] > 600 and img.std() > 0
    assert not list((tmp_path / "run").glob(".*tmp*"))  # written through a temp file, renamed


def test_runs_side_by_side_by_samples(tmp_path):
    from PIL import Image

    for name, batch in (("b8", 8), ("b16", 16)):
        _write_run(tmp_path / name)
        (tmp_path / name / "config.yaml").write_text(f"batch_size: {batch}\n")
    assert _samples(np.array([10.0, 30.0]), tmp_path / "b16").tolist() == [160.0, 480.0]
    path = plot_runs({"batch 8": tmp_path / "b8", "batch 16": tmp_path / "b16"}, tmp_path / "both.png")
    img = np.asarray(Image.open(path))
    assert img.shape[0] > 300 and img.shape[1] > 600 and img.std() > 0
    (tmp_path / "b8" / "config.yaml").unlink()
    with pytest.raises(FileNotFoundError, match="config.yaml does not exist"):
        plot_runs({"batch 8": tmp_path / "b8"}, tmp_path / "again.png")


def test_missing_or_corrupt_metrics_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="metrics.jsonl does not exist"):
        read_metrics(tmp_path / "nothing")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "metrics.jsonl").write_text('{"step": 1, "loss": 2}\n{"step": 2, "lo\n')
    with pytest.raises(ValueError, match=r"metrics.jsonl:2: not a JSON line"):
        read_metrics(tmp_path / "bad")


def test_episode_seeds_from_demo_files(tmp_path):
    """A fit check evaluates the seeds the demos were made from: demo generation skips seeds the
    oracle failed (here 2), so they are not simply the first n seeds of the split."""
    folder = tmp_path / f"{TASK}-train"
    folder.mkdir()
    for seed in (0, 1, 3, 4):
        (folder / f"{seed:09d}.h5").write_bytes(b"")
    (folder / ".000000005.h5.tmp").write_bytes(b"")  # a demo still being written is not one
    assert episode_seeds(TASK, "train", 3) == [0, 1, 2]
    assert episode_seeds(TASK, "val", 2) == [10_000_000, 10_000_001]
    assert episode_seeds(TASK, "train", 3, str(tmp_path)) == [0, 1, 3]
    with pytest.raises(FileNotFoundError, match="4 demonstrations, n_episodes=5"):
        episode_seeds(TASK, "train", 5, str(tmp_path))


def test_best_checkpoint_by_score_or_success(tmp_path):
    """checkpoint=best ranks val results by mean score (CLIPort) or, with best_by=success, by
    success rate: a checkpoint with partial credit but few successes wins only the first."""
    from cliport6d.eval import best_checkpoint
    from cliport6d.train import checkpoint_dir

    (tmp_path / "results").mkdir()
    checkpoint_dir(tmp_path).mkdir(parents=True)
    for step, score, success in ((300, 77.2, 0.55), (600, 60.2, 0.60), (1169, 70.0, 0.70)):
        name = f"step{step:07d}.pt"
        (checkpoint_dir(tmp_path) / name).write_bytes(b"")
        (tmp_path / "results" / f"open-drawer-val-model-n100-{name}.json").write_text(json.dumps({
            "task": "open-drawer", "agent": "model", "privileged": False, "checkpoint": name,
            "summary": {"mean_score": score, "success_rate": success}}))
    assert best_checkpoint(tmp_path, ["open-drawer"], "score").name == "step0000300.pt"
    assert best_checkpoint(tmp_path, ["open-drawer"], "success").name == "step0001169.pt"
    with pytest.raises(ValueError, match="best_by"):
        best_checkpoint(tmp_path, ["open-drawer"], "reward")
