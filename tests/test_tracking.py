"""MLflow beside TensorBoard (cliport6d.tracking): a training's config, metrics, evaluation results
and pictures read back with MLflow's own client, one MLflow run across a resume."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from mlflow.tracking import MlflowClient
from test_train import TASK, cfg, data_dir  # noqa: F401  (data_dir: the tiny demos fixture)

from cliport6d.eval import evaluate
from cliport6d.sim.cameras import CONFIG_DIR
from cliport6d.tracking import RECORD, TrackingError, check_loggers
from cliport6d.train import train

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_mlflow_holds_the_config_metrics_results_and_curves_of_a_resumed_run(tmp_path, data_dir, monkeypatch):  # noqa: F811
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    run = tmp_path / "run"
    train(cfg(data_dir, run, 4, False, 2, "logger=[tensorboard,mlflow]"))
    first = json.loads((run / RECORD).read_text())
    train(cfg(data_dir, run, 4, True, None, "logger=[tensorboard,mlflow]"))
    record = json.loads((run / RECORD).read_text())
    assert record == first and record["tracking_uri"] == f"sqlite:///{(run / 'mlflow.db').resolve()}"  # one run across the resume
    assert list((run / "tb").iterdir())  # TensorBoard still written beside it

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        ev = compose("eval", overrides=[f"task={TASK}", "split=test", "n_episodes=1", "checkpoint=last", f"run_dir={run}",
                                        "threads=1", "mode=planar_tiny", "camera.width=64", "camera.height=64"])
    result = json.loads(evaluate(ev)[0].read_text())
    subprocess.run([sys.executable, str(ROOT / "scripts" / "curves.py"), str(run)], check=True, capture_output=True, cwd=ROOT)

    client = MlflowClient(tracking_uri=record["tracking_uri"])
    got = client.get_run(record["run_id"])
    assert got.data.params["steps"] == "4" and got.data.params["model.name"] == "tiny"
    assert got.data.params["logger"] == '["tensorboard", "mlflow"]'
    history = client.get_metric_history(record["run_id"], "train/loss")
    assert sorted({m.step for m in history}) == [1, 2, 3, 4]
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert {m.step: m.value for m in history} == {r["step"]: r["loss"] for r in rows if "loss" in r}
    score = client.get_metric_history(record["run_id"], f"test/{TASK}/mean_score")
    assert [(m.step, m.value) for m in score] == [(4, result["summary"]["mean_score"])]
    artifacts = {a.path for a in client.list_artifacts(record["run_id"])} | \
        {a.path for a in client.list_artifacts(record["run_id"], "results")}
    assert "learning_curves.png" in artifacts and f"results/{TASK}-test-model-n2-last.pt.json" in artifacts


def test_an_unknown_logger_is_named():
    assert check_loggers("mlflow") == ["mlflow"]
    with pytest.raises(TrackingError, match=r"unknown logger \['wandb'\].*tensorboard"):
        check_loggers(["tensorboard", "wandb"])
