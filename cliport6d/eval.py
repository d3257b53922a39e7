"""Policy evaluation in the simulator (the code behind scripts/eval.py).

Observe -> fuse -> predict keypoints -> execute with the oracle's executor, on a split's seeds.
Score per episode = final partial credit x 100 (CLIPort's 0-100 scale). One JSON per
(task, split, agent, n_demos, checkpoint) goes to ``<run_dir>/results/``; the seconds each
episode took, to ``<run_dir>/results/timing/`` (:func:`cliport6d.io.timing_file`).

CLIPort's protocol: ``split=val checkpoint=all`` scores every saved checkpoint, then
``split=test checkpoint=best`` evaluates the checkpoint with the best mean val score.
"""

from __future__ import annotations

import collections
import contextlib
import json
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from cliport6d import cpu, scene3d
from cliport6d.cluster import Ordered, Session, check_backend
from cliport6d.data.labels import LabelSpec
from cliport6d.envs import make_env
from cliport6d.io import episode_viz_dir, result_name, timing_file, write_json_atomic, write_text_atomic
from cliport6d.journal import EpisodeJournal, file_sha256, holds_episodes, journal_file, journal_key
from cliport6d.models import CheckpointError, load_checkpoint
from cliport6d.overrides import check_types
from cliport6d.policy import ModelPolicy, OraclePolicy, RandomPolicy
from cliport6d.rollout import run_episode
from cliport6d.sim.cameras import CONFIG_DIR
from cliport6d.sim.robot import Executor
from cliport6d.task import episode_seed, expand_tasks
from cliport6d.tracking import log_results
from cliport6d.train import checkpoint_dir


def resolve_checkpoints(which: str, run_dir: Path, tasks: list[str], split: str, best_by: str) -> list[Path]:
    """``last`` | ``best`` (ranked by ``best_by``) | ``all`` | a path -> checkpoint files (clear
    errors when absent)."""
    ckdir = checkpoint_dir(run_dir)
    if which == "all":
        found = sorted(ckdir.glob("step*.pt"))
        if not found:
            raise CheckpointError(f"no checkpoints in {ckdir}; train first (scripts/train.py run_dir={run_dir})")
        return found
    if which == "last":
        return [_existing(ckdir / "last.pt")]
    if which == "best":
        return [best_checkpoint(run_dir, tasks, best_by)]
    return [_existing(Path(which))]


def _existing(p: Path) -> Path:
    if not p.is_file():
        raise CheckpointError(f"checkpoint {p} does not exist")
    return p


BEST_BY = {"score": "mean_score", "success": "success_rate"}


def best_checkpoint(run_dir: Path, tasks: list[str], by: str) -> Path:
    """The checkpoint with the highest mean val score (``by="score"``, CLIPort's protocol) or val
    success rate (``"success"``: for a target stated as a success rate, where partial credit can
    rank a checkpoint that seldom finishes first) over ``tasks``; the later step wins ties."""
    if by not in BEST_BY:
        raise ValueError(f"unknown best_by {by!r}; expected one of {list(BEST_BY)}")
    scores: dict[str, list[float]] = collections.defaultdict(list)
    for f in (run_dir / "results").glob("*-val-*.json"):
        r = json.loads(f.read_text())
        if r["task"] in tasks and r["agent"] == "model" and not r["privileged"]:
            scores[r["checkpoint"]].append(r["summary"][BEST_BY[by]])
    complete = {c: np.mean(v) for c, v in scores.items() if len(v) == len(tasks)}
    if not complete:
        raise CheckpointError(f"no val results for {tasks} in {run_dir / 'results'}; run scripts/eval.py split=val checkpoint=all first")
    best = max(complete, key=lambda c: (complete[c], c))
    return _existing(checkpoint_dir(run_dir) / best)


def episode_seeds(task: str, split: str, n: int, demo_dir: str | None = None) -> list[int]:
    """The first ``n`` seeds of ``split``; with ``demo_dir``, the seeds of the first ``n``
    demonstrations in ``demo_dir/<task>-<split>/`` instead (demo generation skips seeds the oracle
    failed, so a fit check on training episodes must read which seeds were kept)."""
    if demo_dir is None:
        return [episode_seed(split, i) for i in range(n)]
    from cliport6d.data.episodes import list_episodes

    files = list_episodes(demo_dir, task, split)[:n]
    if len(files) < n:
        raise FileNotFoundError(f"{Path(demo_dir) / f'{task}-{split}'}: {len(files)} demonstrations, n_episodes={n} "
                                f"requested; lower n_episodes or make them with scripts/demos.py")
    return [int(f.stem) for f in files]


def evaluate(cfg: DictConfig) -> list[Path]:
    """Run ``cfg`` (configs/eval.yaml); returns the result JSON paths."""
    check_types(cfg, CONFIG_DIR / "eval.yaml")
    cpu.configure(cfg.threads or None)
    tasks = expand_tasks(cfg.task)
    run = Path(cfg.run_dir)
    out_dir = run / "results"
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    mode = OmegaConf.to_container(cfg.mode, resolve=True)
    if cfg.agent == "model":
        # The eval's mode must be the one the model was trained with (an error names the difference).
        ranked_by = expand_tasks(cfg.best_over) if cfg.best_over else tasks
        agents = [(p, load_checkpoint(p, mode_cfg=mode, trust=bool(cfg.trust_checkpoint)))
                  for p in resolve_checkpoints(str(cfg.checkpoint), run, ranked_by, cfg.split, str(cfg.best_by))]
    elif cfg.agent in ("random", "oracle", "oracle_labels"):
        agents = [(None, None)]
    else:
        raise ValueError(f"unknown agent '{cfg.agent}'; expected model, random, oracle or oracle_labels")
    camera = OmegaConf.to_container(cfg.camera, resolve=True)
    backend = check_backend(str(cfg.backend))
    with Session(cfg.ray.address, cfg.ray.num_cpus) as session:  # connects when an episode goes to Ray
        for ckpt_path, ck in agents:
            written += _evaluate_checkpoint(cfg, tasks, out_dir, mode, camera, ckpt_path, ck, session if backend == "ray" else None)
    return written


def _evaluate_checkpoint(cfg: DictConfig, tasks: list[str], out_dir: Path, mode: dict, camera: dict,
                         ckpt_path: Path | None, ck, session: Session | None) -> list[Path]:
    """One agent (a checkpoint, or a baseline when ``ck`` is None) on each of ``tasks``, in this
    process or, with a Ray ``session``, on Ray."""
    import torch

    written = []
    spec = LabelSpec.from_config(mode)
    sha256 = file_sha256(ckpt_path) if ckpt_path is not None else None  # once, not per task
    ck_ref = None  # the checkpoint's bytes in Ray's object store: the workers need no shared file system
    for task in tasks:
        ck_name = ckpt_path.name if ckpt_path is not None else "-"
        n_demos = ck.extra.get("n_demos") if ck is not None else None
        result_file = out_dir / result_name(task, cfg.split, cfg.agent, n_demos, ck_name)
        seeds = episode_seeds(task, str(cfg.split), int(cfg.n_episodes), cfg.get("demo_seeds"))
        config = OmegaConf.to_container(cfg, resolve=True)
        key = journal_key(result_file, config, sha256)
        if cfg.skip_done and holds_episodes(result_file, key, seeds):
            print(f"{result_file}: already evaluated with this checkpoint and config (skip_done=true): kept")
            written.append(result_file)
            continue
        journal = EpisodeJournal(journal_file(result_file), key)
        if journal.done:
            print(f"{journal.path}: {sum(s in journal.done for s in seeds)} of {len(seeds)} episodes already run")
        setup = EpisodeSetup(task=task, split=str(cfg.split), camera=camera, mode=mode, agent=str(cfg.agent),
                             random_seed=int(cfg.seed), turn_unreachable=bool(cfg.turn_unreachable),
                             lift_below_table=bool(cfg.lift_below_table),
                             privileged_keypoint_count=bool(cfg.privileged_keypoint_count),
                             privileged_gripper=bool(cfg.privileged_gripper),
                             trust_checkpoint=bool(cfg.trust_checkpoint), checkpoint_sha256=sha256)
        n_recorded = min(len(seeds), int(cfg.viz_episodes)) if cfg.save_viz or cfg.save_video else 0
        todo = [(i, seed) for i, seed in enumerate(seeds) if seed not in journal.done]
        # Recorded episodes run here, where their pictures are written; with Ray the others go to
        # the cluster, submitted first so that it works while these run.
        here = todo if session is None else [(i, seed) for i, seed in todo if i < n_recorded]
        remote = [] if session is None else [seed for i, seed in todo if i >= n_recorded]
        bar = tqdm(total=len(seeds), initial=len(seeds) - len(todo), desc=f"{task} {cfg.split} {cfg.agent} {ck_name}")
        with contextlib.ExitStack() as stack:
            results = []
            if remote:
                session.connect()
                if ckpt_path is not None and ck_ref is None:
                    import ray

                    ck_ref = ray.put(ckpt_path.read_bytes())
                # the reference inside a list: Ray resolves a top-level reference for every task,
                # this way a worker fetches the bytes only when it builds its policy
                results = stack.enter_context(Ordered(ray_episode, ((setup, [ck_ref], seed) for seed in remote)))
            if here:
                env, executor, policy = setup.build(ck)
                for i, seed in here:
                    record = _Recorder(policy, episode_viz_dir(result_file, i), spec, cfg) if i < n_recorded else None
                    journal.append(*run_one(env, executor, policy, spec, seed, record, keep_video=bool(cfg.save_video)))
                    bar.update(1)
                env.close()
            for entry, elapsed in results:
                journal.append(entry, elapsed)
                bar.update(1)
        bar.close()
        episodes = [journal.done[s]["episode"] for s in seeds]
        seconds = [journal.done[s]["seconds"] for s in seeds]
        scores = np.array([e["score"] for e in episodes])
        summary = {
            "n_episodes": len(episodes), "mean_score": float(scores.mean()),
            "ci95": float(1.96 * scores.std(ddof=1) / np.sqrt(len(scores))) if len(scores) > 1 else 0.0,
            "success_rate": float(np.mean([e["success"] for e in episodes])),
            "mean_steps": float(np.mean([e["steps"] for e in episodes])),
            "failure_reasons": dict(collections.Counter(r.split(":")[0] for e in episodes for r in e["failures"])),
        }
        result = {"task": task, "split": cfg.split, "agent": cfg.agent,
                  "model": ck.model_cfg.get("name", "model") if ck is not None else cfg.agent,
                  "n_demos": n_demos, "checkpoint": ck_name, "checkpoint_path": str(ckpt_path) if ckpt_path else None,
                  "checkpoint_sha256": key["checkpoint_sha256"],
                  "step": ck.extra.get("step") if ck is not None else None,
                  "trained_on": ck.extra.get("tasks") if ck is not None else None, "privileged": setup.policy(ck).privileged,
                  "summary": summary, "episodes": episodes, "config": config}
        path = write_json_atomic(result_file, result)
        journal.remove()
        if seconds:
            write_json_atomic(timing_file(result_file), {
                "result": result_file.name, "backend": "local" if session is None else "ray", "recorded_episodes": n_recorded,
                # a Ray worker runs one thread beside others (the recorded episodes ran here, on cfg.threads)
                "threads": torch.get_num_threads() if session is None else 1,
                "mean_s": float(np.mean(seconds)), "median_s": float(np.median(seconds)),
                "max_s": float(np.max(seconds)), "seconds": [round(t, 3) for t in seconds]})
        written.append(path)
        log_results(out_dir.parent, [path])  # to the run's MLflow run, when its training started one
        print(f"{task} {cfg.split} {cfg.agent} {ck_name}: score {summary['mean_score']:.1f} +- {summary['ci95']:.1f}, "
              f"success {summary['success_rate']:.2f}, {np.mean(seconds) if seconds else 0:.1f} s per episode -> {path}")
    return written


@dataclass
class EpisodeSetup:
    """What a process needs to run one task's episodes for one agent: a Ray worker builds it once
    (:func:`ray_episode`) and keeps it for the next seeds."""

    task: str
    split: str
    camera: dict
    mode: dict
    agent: str                  # model | random | oracle | oracle_labels
    random_seed: int
    turn_unreachable: bool
    lift_below_table: bool
    privileged_keypoint_count: bool
    privileged_gripper: bool
    trust_checkpoint: bool
    checkpoint_sha256: str | None

    def policy(self, ck):
        """The agent for checkpoint ``ck`` (None for the baselines); cheap, needs no simulator."""
        spec = LabelSpec.from_config(self.mode)
        if ck is not None:
            return ModelPolicy(ck.model, spec, self.mode, privileged_keypoint_count=self.privileged_keypoint_count,
                               privileged_gripper=self.privileged_gripper)
        if self.agent == "random":
            return RandomPolicy(spec, self.mode, seed=self.random_seed)
        return OraclePolicy(spec if self.agent == "oracle_labels" else None, self.mode)

    def build(self, ck) -> tuple:
        """-> (env, executor, policy) for checkpoint ``ck`` (None for the baselines)."""
        env = make_env(self.task, split=self.split, camera=self.camera)
        env.reset(seed=0)
        executor = Executor(env, turn_unreachable=self.turn_unreachable, lift_below_table=self.lift_below_table)
        return env, executor, self.policy(ck)


def run_one(env, executor, policy, spec: LabelSpec, seed: int, record: "_Recorder | None" = None,
            keep_video: bool = False) -> tuple[dict, float]:
    """Episode ``seed`` of ``policy`` (through ``record`` when its pictures are kept).
    -> (its journal entry, seconds)."""
    if hasattr(policy, "reseed"):
        policy.reseed(seed)
    start = time.perf_counter()
    res = run_episode(env, executor, spec.heightmap, record or policy, seed, keep_observations=record is not None and keep_video)
    elapsed = time.perf_counter() - start
    if record is not None:
        record.finish(res, env)
    reasons = res.failures
    if not res.success and res.stopped == "max_steps":
        reasons = reasons + ["timeout"]
    return {"seed": seed, "score": 100 * res.reward, "success": res.success, "steps": len(res.steps),
            "stopped": res.stopped, "failures": reasons, "instructions": sorted({s.instruction for s in res.steps})}, elapsed


_WORKER: dict = {}


def ray_episode(setup: EpisodeSetup, checkpoint: list, seed: int) -> tuple[dict, float]:
    """One Ray task (:mod:`cliport6d.cluster`): :func:`run_one` in this worker's simulator and
    policy, built on its first task of ``setup`` from the checkpoint's bytes (``[ObjectRef]`` the
    driver put in Ray's object store, ``[None]`` for the baselines)."""
    if _WORKER.get("setup") != setup:
        if "env" in _WORKER:
            _WORKER["env"].close()
        cpu.configure(1)
        ck = None
        if checkpoint[0] is not None:
            import ray

            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "checkpoint.pt"
                path.write_bytes(ray.get(checkpoint[0]))
                ck = load_checkpoint(path, mode_cfg=setup.mode, trust=setup.trust_checkpoint)
        env, executor, policy = setup.build(ck)
        _WORKER.update(setup=setup, env=env, executor=executor, policy=policy, spec=LabelSpec.from_config(setup.mode))
    return run_one(_WORKER["env"], _WORKER["executor"], _WORKER["policy"], _WORKER["spec"], seed)


class _Recorder:
    """Wraps a policy to save, per step, the pick heatmap and place volume over the colour map and
    (``save_3d``) the step in 3D (:mod:`cliport6d.scene3d`), and, at the end, a GIF of the front
    camera at each decision point."""

    def __init__(self, policy, folder: Path, spec: LabelSpec, cfg: DictConfig):
        self.policy, self.folder, self.spec, self.cfg = policy, folder, spec, cfg
        # An earlier evaluation's pictures (more steps, another model under the same checkpoint
        # name) would otherwise sit beside this episode's and be shown as part of it.
        shutil.rmtree(folder, ignore_errors=True)
        self.privileged = policy.privileged
        self.t = 0

    def __call__(self, topdown, instruction, env):
        from cliport6d import viz

        action = self.policy(topdown, instruction, env)
        pred = getattr(self.policy, "last_prediction", None)
        if self.cfg.save_viz and action is not None:
            rcs = [self.spec.heightmap.world_to_pixel(kp.position) for kp in action]
            img = viz.draw_keypoints(topdown.color, rcs, [kp.euler[2] for kp in action], radius=2)
            viz.save_png(self.folder / f"step{self.t:02d}_action.png", img, scale=3)
            if pred is not None:
                viz.save_png(self.folder / f"step{self.t:02d}_pick_heatmap.png",
                             viz.overlay_heatmap(topdown.color, pred.attention[0].float().cpu().numpy()), scale=3)
                for k, vol in enumerate(pred.transport):
                    place = vol[0].float().cpu().numpy().max(0)  # argmax over rotations
                    viz.save_png(self.folder / f"step{self.t:02d}_place{k + 1}_heatmap.png",
                                 viz.overlay_heatmap(topdown.color, place), scale=3)
            write_text_atomic(self.folder / f"step{self.t:02d}_instruction.txt", instruction + "\n")
            if self.cfg.save_3d:
                # the oracle's answer from the same state beside the prediction (rendering and
                # asking the oracle move nothing in the simulation)
                scene3d.write_step(self.folder, self.t, env, action, env.unwrapped.oracle(), self.spec.heightmap.bounds, seed=self.t)
        self.t += 1
        return action

    def finish(self, res, env) -> None:
        if not self.cfg.save_video:
            return
        import imageio.v2 as imageio

        cam = str(self.cfg.video_camera)
        frames = [s.observation[cam].rgb for s in res.steps if s.observation is not None]
        frames.append(env.unwrapped.capture()[cam].rgb)
        self.folder.mkdir(parents=True, exist_ok=True)
        imageio.mimsave(self.folder / "rollout.gif", frames, duration=0.8, loop=0)
