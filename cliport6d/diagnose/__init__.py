"""Where a checkpoint goes wrong, keypoint by keypoint (the code behind scripts/diagnose.py). This
module holds :func:`diagnose`, which runs a configs/diagnose.yaml config, and gives the public
names of the package's modules.

Two parts, both over the first ``n_demos`` demonstration files of one task and split:

* **offline** (no simulator; :mod:`.offline`, comparisons in :mod:`.compare`): every demo step's
  stored top-down maps go through the model's greedy decoding (:meth:`CLIPort6D.predict`, what
  evaluation executes), and each predicted keypoint ``k`` is compared with the labelled one: cell
  distance (cells and mm), absolute yaw and, for ``k > 0``, the transport's rotation (the yaw
  change from keypoint ``k - 1``) as circular bin errors; roll / pitch bins, z, gripper and stop
  (6-DoF); the predicted against the labelled sequence length; and the probability and rank of
  the labelled cell in the pick heatmap (``k = 0``) and in the transport volume (``k > 0``). A
  teacher-forced decode (``teacher_forced=true``; each later keypoint's query crop at its
  *labelled* predecessor, the heads read at the labelled cell, as in training) gives the same
  errors with the earlier keypoints' mistakes taken out.
* **execute** (``execute=true``; :mod:`.execution`): the model drives the Panda on the demos'
  seeds through the code evaluation uses (:class:`ModelPolicy`, :class:`Executor`,
  :func:`run_episode`), recording per step which keypoint's execution failed and why
  (``ExecutionResult.failed_keypoint`` / ``reason``), and, for tasks that describe their objects
  (``Task.object_roles``), what each keypoint landed on when it was chosen (the block to move, a
  distractor block, ...): the wrong object or the wrong place.

The grid and bins come from the checkpoint; the demo files must have been made on the same grid
(``read_episode(expect_spec=...)``). Outputs in ``out_dir``: ``diagnose.json`` (every step and
keypoint, the aggregates, the config) and ``diagnose.md`` (tables per keypoint index;
:mod:`.render`).

Conventions of the per-keypoint records: distances are Euclidean in cells; "within n cells" is the
Chebyshev distance (the 8-neighbourhood for n = 1). A labelled keypoint the model did not predict
(it stopped early) has no errors (None) and counts as a miss in every fraction (within, exact,
correct); ranks are 1 for the most probable entry (1 + the number of strictly more probable ones).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from cliport6d import cpu
from cliport6d.data.dataset import DatasetError, DemoDataset
from cliport6d.data.labels import LabelSpec
from cliport6d.diagnose.compare import (KeypointEstimate, batch_labels, circular_bin_error, compare_keypoint,
                                        compare_step, rank_of, sequence_fields, step_labels)
from cliport6d.diagnose.execution import (LANDING_RADIUS_M, diagnose_execution, execution_mode, landing, reason_class,
                                          reason_kind, summarise_execution)
from cliport6d.diagnose.offline import METRICS, aggregate, diagnose_offline, teacher_forced_step
from cliport6d.diagnose.render import keypoint_table, render_markdown, summary_lines
from cliport6d.io import json_safe, write_json_atomic, write_text_atomic
from cliport6d.models import CheckpointError, load_checkpoint
from cliport6d.task import expand_tasks

__all__ = [
    "KeypointEstimate", "batch_labels", "circular_bin_error", "compare_keypoint", "compare_step", "rank_of",
    "sequence_fields", "step_labels",
    "LANDING_RADIUS_M", "diagnose_execution", "execution_mode", "landing", "reason_class", "reason_kind",
    "summarise_execution",
    "METRICS", "aggregate", "diagnose_offline", "teacher_forced_step",
    "keypoint_table", "render_markdown", "summary_lines",
    "diagnose",
]


def _header(path: Path) -> dict:
    """An episode file's seed and recorded config (mode, camera), without reading its arrays."""
    import h5py

    with h5py.File(path, "r") as f:
        return {"seed": int(f.attrs["seed"]), "config": json.loads(f.attrs["config"])}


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
    write_json_atomic(out / "diagnose.json", json_safe(result))
    write_text_atomic(out / "diagnose.md", render_markdown(result))
    result["files"] = {"json": str(out / "diagnose.json"), "markdown": str(out / "diagnose.md")}
    return result
