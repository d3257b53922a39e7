"""Learning curves of a training run: val score per checkpoint and training / val losses, against
steps and against minutes of training (``metrics.jsonl``'s ``elapsed_s``), as one PNG."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cliport6d.io import atomic_path


def read_metrics(run_dir: str | Path) -> tuple[list[dict], list[dict]]:
    """(training rows, val-loss rows) of ``run_dir/metrics.jsonl``; a resumed run's repeated
    steps keep their last row."""
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist; train first (scripts/train.py run_dir={run_dir})")
    train: dict[int, dict] = {}
    val: dict[int, dict] = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}:{n}: not a JSON line ({e})") from e
        (val if "val/total" in row else train)[int(row["step"])] = row
    return [train[k] for k in sorted(train)], [val[k] for k in sorted(val)]


def val_scores(run_dir: str | Path) -> list[dict]:
    """``[{task, step, mean_score, ci95, success_rate, n_episodes}]`` of the model's val results in
    ``run_dir/results``, by task and step (a multi-task run has a row per task and checkpoint)."""
    out = {}
    for f in sorted((Path(run_dir) / "results").glob("*-val-model-*.json")):
        r = json.loads(f.read_text())
        if r.get("step") is not None and not r.get("privileged"):
            s = r["summary"]
            out[(r["task"], int(r["step"]))] = {"task": r["task"], "step": int(r["step"]), "mean_score": s["mean_score"],
                                                "ci95": s["ci95"], "success_rate": s["success_rate"], "n_episodes": s["n_episodes"]}
    return [out[k] for k in sorted(out)]


def _by_task(scores: list[dict]) -> dict[str, list[dict]]:
    tasks: dict[str, list[dict]] = {}
    for v in scores:
        tasks.setdefault(v["task"], []).append(v)
    return tasks


def _minutes(steps: np.ndarray, train: list[dict]) -> np.ndarray:
    """Training minutes at ``steps``, interpolated from the rows that carry ``elapsed_s``."""
    known = [(r["step"], r["elapsed_s"]) for r in train if "elapsed_s" in r]
    if not known:
        return np.full(len(steps), np.nan)
    s, t = np.array(known, dtype=np.float64).T
    return np.interp(steps, np.concatenate([[0.0], s]), np.concatenate([[0.0], t])) / 60.0


def _smooth(y: np.ndarray, n: int) -> np.ndarray:
    if len(y) < n or n < 2:
        return y
    return np.convolve(y, np.ones(n) / n, mode="valid")


def plot_run(run_dir: str | Path, out: str | Path | None = None, title: str | None = None) -> Path:
    """Write the run's curves (default ``run_dir/learning_curves.png``); returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = Path(run_dir)
    train, val = read_metrics(run)
    scores = val_scores(run)
    if not train:
        raise ValueError(f"{run / 'metrics.jsonl'} has no training rows")
    t_steps = np.array([r["step"] for r in train], np.float64)
    t_loss = np.array([r["loss"] for r in train], np.float64)
    smooth_n = max(1, len(train) // 30)
    xs = {"steps": lambda s: s, "minutes": lambda s: _minutes(s, train)}
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), squeeze=False)
    for col, (xname, fx) in enumerate(xs.items()):
        ax = axes[0, col]
        if scores:
            tasks = _by_task(scores)
            for task, rows in tasks.items():
                s = np.array([v["step"] for v in rows], np.float64)
                ax.errorbar(fx(s), [v["mean_score"] for v in rows], yerr=[v["ci95"] for v in rows], marker="o", capsize=3,
                            label=task if len(tasks) > 1 else None)
            if len(tasks) > 1:
                ax.legend(fontsize="small")
            ax.set_title(f"val score ({scores[0]['n_episodes']} episodes per checkpoint, 95% CI)")
        else:
            ax.set_title("val score: no val results yet (scripts/eval.py split=val checkpoint=all)")
        ax.set_ylim(-5, 105)
        ax.set_xlabel(xname)
        ax.grid(alpha=0.3)
        ax = axes[1, col]
        sm = _smooth(t_loss, smooth_n)
        ax.plot(fx(t_steps[len(t_steps) - len(sm):]), sm, label=f"train (mean of {smooth_n} logs)")
        if val:
            v_steps = np.array([r["step"] for r in val], np.float64)
            ax.plot(fx(v_steps), [r["val/total"] for r in val], marker="o", label="val")
        ax.set_yscale("log")
        ax.set_xlabel(xname)
        ax.set_title("total loss")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(title or run.name)
    fig.tight_layout()
    path = Path(out) if out is not None else run / "learning_curves.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return path


def _samples(steps: np.ndarray, run: Path) -> np.ndarray:
    """Training samples seen by ``steps``: the run's ``batch_size`` (config.yaml) times steps."""
    from omegaconf import OmegaConf

    config = run / "config.yaml"
    if not config.is_file():
        raise FileNotFoundError(f"{config} does not exist: training writes it (scripts/train.py run_dir={run})")
    return steps * int(OmegaConf.load(config).batch_size)


def plot_runs(runs: dict[str, str | Path], out: str | Path, title: str | None = None) -> Path:
    """Several runs on one figure (``{label: run_dir}``): val score and val loss against minutes of
    training and against training samples (steps x batch: runs of different batch sizes line up);
    writes the PNG ``out`` and returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), squeeze=False)
    for label, run_dir in runs.items():
        run = Path(run_dir)
        train, val = read_metrics(run)
        scores = val_scores(run)
        xs = {"minutes of training": lambda s: _minutes(s, train), "training samples": lambda s: _samples(s, run)}
        for col, fx in enumerate(xs.values()):
            tasks = _by_task(scores)
            for task, rows in tasks.items():
                s = np.array([v["step"] for v in rows], np.float64)
                axes[0, col].errorbar(fx(s), [v["mean_score"] for v in rows], yerr=[v["ci95"] for v in rows],
                                      marker="o", capsize=3, label=f"{label}: {task}" if len(tasks) > 1 else label)
            if val:
                v_steps = np.array([r["step"] for r in val], np.float64)
                axes[1, col].plot(fx(v_steps), [r["val/total"] for r in val], marker="o", label=label)
    for col, xname in enumerate(("minutes of training", "training samples")):
        axes[0, col].set_title("val score (95% CI)")
        axes[0, col].set_ylim(-5, 105)
        axes[1, col].set_title("val loss")
        axes[1, col].set_yscale("log")
        for row in range(2):
            axes[row, col].set_xlabel(xname)
            axes[row, col].grid(alpha=0.3)
            axes[row, col].legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(out)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return path
