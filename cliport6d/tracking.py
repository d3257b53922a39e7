"""Where a training run's numbers go: TensorBoard (the default) and, as an option, MLflow
(``logger=[tensorboard,mlflow]`` in configs/train.yaml).

MLflow's tracking URI comes from ``MLFLOW_TRACKING_URI``; without it, a SQLite store in the run
folder (``RUN/mlflow.db``, artifacts under ``RUN/mlflow-artifacts/``: MLflow 3 refuses its old
file store). The MLflow run's id is kept in ``RUN/mlflow_run.json``, so that a resumed training
continues the same MLflow run, and evaluation (``scripts/eval.py run_dir=RUN``), ``curves.py RUN``
and ``report.py OUT RUN/results`` add their results, learning curves and report to it. MLflow
cannot delete logged points: after a killed run resumes, the steps logged after its last checkpoint
appear twice in MLflow's history (metrics.jsonl and TensorBoard drop them).

``mlflow`` is an optional dependency (the ``tracking`` extra, installed by scripts/setup.sh),
imported only when a run uses it.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Iterable, Mapping

from cliport6d.io import write_json_atomic

LOGGERS = ("tensorboard", "mlflow")
RECORD = "mlflow_run.json"
EXPERIMENT = "cliport6d"  # MLflow experiment of new runs, unless MLFLOW_EXPERIMENT_NAME names another
# MLflow keeps a parameter's value in at most this many characters
_PARAM_CHARS = 6000


class TrackingError(RuntimeError):
    """A logger is unknown or its package is missing."""


def check_loggers(loggers: str | Iterable[str]) -> list[str]:
    names = [loggers] if isinstance(loggers, str) else list(loggers)
    unknown = [n for n in names if n not in LOGGERS]
    if unknown:
        raise TrackingError(f"unknown logger {unknown}; logger= takes a list of {list(LOGGERS)}, e.g. logger=[tensorboard,mlflow]")
    return names


def _mlflow_client(uri: str):
    try:
        from mlflow.tracking import MlflowClient
    except ImportError as e:
        raise TrackingError("logger=mlflow needs the mlflow package: run ./scripts/setup.sh (it installs the 'tracking' "
                            "extra) or pip install -e '.[tracking]'") from e
    return MlflowClient(tracking_uri=uri)


def _flat(config: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    out = {}
    for k, v in config.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = json.dumps(v)[:_PARAM_CHARS] if not isinstance(v, str) else v[:_PARAM_CHARS]
    return out


class MlflowRun:
    """The MLflow run of one run folder (:data:`RECORD` holds its tracking URI and id)."""

    def __init__(self, uri: str, run_id: str):
        self.uri, self.run_id = uri, run_id
        self.client = _mlflow_client(uri)

    @classmethod
    def start(cls, run_dir: Path, config: Mapping[str, Any], resume: bool) -> "MlflowRun":
        """The run folder's MLflow run: the one its record names when ``resume``, else a new one
        with ``config`` (flattened, ``model.spatial.widths``) as its parameters."""
        record = run_dir / RECORD
        if resume and record.is_file():
            r = json.loads(record.read_text())
            run = cls(r["tracking_uri"], r["run_id"])
            run.client.update_run(run.run_id, status="RUNNING")
            return run
        uri = os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{(run_dir / 'mlflow.db').resolve()}"
        client = _mlflow_client(uri)
        name = os.environ.get("MLFLOW_EXPERIMENT_NAME", EXPERIMENT)
        exp = client.get_experiment_by_name(name)
        if exp is not None:
            exp_id = exp.experiment_id
        elif uri.startswith("sqlite:///") and not os.environ.get("MLFLOW_TRACKING_URI"):
            exp_id = client.create_experiment(name, artifact_location=(run_dir / "mlflow-artifacts").resolve().as_uri())
        else:
            exp_id = client.create_experiment(name)
        run_id = client.create_run(exp_id, run_name=run_dir.resolve().name).info.run_id
        from mlflow.entities import Param

        params = [Param(k, v) for k, v in _flat(config).items()]
        for i in range(0, len(params), 100):  # MLflow takes at most 100 parameters per call
            client.log_batch(run_id, params=params[i:i + 100])
        write_json_atomic(record, {"tracking_uri": uri, "run_id": run_id})
        return cls(uri, run_id)

    @classmethod
    def of(cls, run_dir: str | Path) -> "MlflowRun | None":
        """The MLflow run a training in ``run_dir`` started, or None if it logged none."""
        record = Path(run_dir) / RECORD
        if not record.is_file():
            return None
        r = json.loads(record.read_text())
        return cls(r["tracking_uri"], r["run_id"])

    def metrics(self, values: Mapping[str, float], step: int) -> None:
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        self.client.log_batch(self.run_id, metrics=[Metric(k, float(v), now, int(step)) for k, v in values.items()])

    def artifact(self, path: str | Path, folder: str | None = None) -> None:
        self.client.log_artifact(self.run_id, str(path), artifact_path=folder)

    def end(self, status: str = "FINISHED") -> None:
        self.client.set_terminated(self.run_id, status=status)


class TrainingLog:
    """Training's scalars to each of ``loggers`` (rank 0 only). ``start``: the step this process
    starts from; TensorBoard hides events it logged at later steps before a kill."""

    def __init__(self, run_dir: Path, loggers: Iterable[str], start: int, config: Mapping[str, Any], resume: bool):
        loggers = check_loggers(loggers)
        self.tb = None
        self.mlflow = None
        if "tensorboard" in loggers:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(run_dir / "tb"), purge_step=start + 1)
        if "mlflow" in loggers:
            self.mlflow = MlflowRun.start(run_dir, config, resume=resume and start > 0)

    def scalars(self, prefix: str, values: Mapping[str, float], step: int) -> None:
        """``values`` under ``prefix/`` at ``step`` (e.g. ``train/loss``)."""
        if self.tb is not None:
            for k, v in values.items():
                self.tb.add_scalar(f"{prefix}/{k}", v, step)
        if self.mlflow is not None:
            self.mlflow.metrics({f"{prefix}/{k}": v for k, v in values.items()}, step)

    def close(self, status: str = "FINISHED") -> None:
        """Flush TensorBoard; mark the MLflow run ``status``: FINISHED, FAILED (training raised) or
        KILLED (a signal stopped it, :class:`cliport6d.train.TrainingStopped`). A resumed training
        sets it RUNNING again."""
        if self.tb is not None:
            self.tb.close()
        if self.mlflow is not None:
            self.mlflow.end(status)


def _warn(run_dir: str | Path, what: str, e: Exception) -> None:
    # The results are on disk already; a tracker that cannot take them must not end the evaluation.
    print(f"warning: {what} not logged to the MLflow run of {run_dir} ({type(e).__name__}: {e}); the files are "
          f"written, log them again once MLflow is reachable (docs/usage.md, 'Tracking runs with MLflow')")


def log_results(run_dir: str | Path, results: Iterable[Path]) -> None:
    """Evaluation results of the run in ``run_dir`` to its MLflow run, if it has one: each model
    result's mean score and success rate as ``<split>/<task>/mean_score`` at its checkpoint's step,
    and the result JSON as an artifact under ``results/``. A tracker that fails is a warning."""
    try:
        _log_results(run_dir, list(results))
    except Exception as e:  # mlflow missing, a server down: any of its errors
        _warn(run_dir, "results", e)


def _log_results(run_dir: str | Path, results: list[Path]) -> None:
    run = MlflowRun.of(run_dir)
    if run is None:
        return
    for path in results:
        r = json.loads(Path(path).read_text())
        # a privileged result (oracle reads) would share its keys with the plain one
        if r.get("agent") == "model" and r.get("step") is not None and not r.get("privileged"):
            s = r["summary"]
            key = f"{r['split']}/{r['task']}"
            run.metrics({f"{key}/mean_score": s["mean_score"], f"{key}/success_rate": s["success_rate"]}, int(r["step"]))
        run.artifact(path, "results")


def log_artifacts(run_dir: str | Path, paths: Iterable[str | Path], folder: str | None = None) -> bool:
    """``paths`` (learning curves, a report) as artifacts of the MLflow run of ``run_dir``, if it
    has one; returns whether they were logged (a tracker that fails is a warning)."""
    try:
        run = MlflowRun.of(run_dir)
        if run is None:
            return False
        for path in paths:
            run.artifact(path, folder)
        return True
    except Exception as e:  # mlflow missing, a server down: any of its errors
        _warn(run_dir, ", ".join(Path(p).name for p in paths), e)
        return False
