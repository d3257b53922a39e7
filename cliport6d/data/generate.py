"""Demonstration generation: run the oracle on a split's seeds and keep the successful episodes.

Resumable: episodes already on disk are kept and skipped, seeds that failed before are listed in
``failed_seeds.json`` beside them and not retried, and every file is written atomically. Episodes
made by another version of the task's code (:func:`cliport6d.task.task_source`) are not kept as if
they were current: ``stale="error"`` refuses them, ``stale="replace"`` deletes them (and the failed
seeds) and makes them again.
"""

from __future__ import annotations

import collections
import json
import multiprocessing as mp
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping

from tqdm import tqdm

from cliport6d.cluster import Ordered, Session, check_backend
from cliport6d.data.episodes import EpisodeFileError, StaleEpisodeError, check_episode, episode_path, list_episodes, write_episode
from cliport6d.data.labels import LabelSpec, encode
from cliport6d.io import write_json_atomic
from cliport6d.task import episode_seed, task_source


@dataclass
class DemoJob:
    task: str
    split: str
    data_dir: str
    mode: dict
    camera: dict
    save_views: bool = False
    task_dirs: tuple = ()


@dataclass
class DemoReport:
    written: int = 0
    existing: int = 0
    failed: dict[int, str] = field(default_factory=dict)
    replaced: int = 0  # stale episodes deleted to be made again

    def reasons(self) -> collections.Counter:
        return collections.Counter(self.failed.values())


_WORKER: dict[str, Any] = {}


def _setup(job: DemoJob) -> None:
    # Each worker process builds its own simulator; one torch thread keeps workers from fighting.
    import torch

    from cliport6d.sim.robot import Executor
    from cliport6d.envs import make_env

    torch.set_num_threads(1)
    env = make_env(job.task, split=job.split, camera=job.camera, task_dirs=job.task_dirs)
    env.reset(seed=0)
    _WORKER.update(job=job, env=env, executor=Executor(env), spec=LabelSpec.from_config(job.mode))


def _episode(index: int) -> tuple[int, int, str | None, dict | None]:
    """Run episode ``index`` of the split in this process's simulator (:func:`_setup`).
    -> (index, seed, failure or None, the episode file's contents when the oracle succeeded)."""
    from cliport6d.rollout import oracle_act, run_episode

    job: DemoJob = _WORKER["job"]
    spec: LabelSpec = _WORKER["spec"]
    env = _WORKER["env"]
    seed = episode_seed(job.split, index)
    try:
        res = run_episode(env, _WORKER["executor"], spec.heightmap, oracle_act, seed, keep_observations=job.save_views)
    except Exception as e:  # a crash in one seed must not end the run; it is reported instead
        return index, seed, f"error:{type(e).__name__}: {e}", None
    if not res.success:
        why = res.failures[-1] if res.failures else f"reward {res.reward:.2f} after {len(res.steps)} steps ({res.stopped})"
        return index, seed, why, None
    steps = []
    for s in res.steps:
        views = None
        if job.save_views and s.observation is not None:
            views = {n: {"rgb": v.rgb, "depth": v.depth, "seg": v.seg} for n, v in s.observation.views.items()}
        steps.append({"topdown": s.topdown, "instruction": s.instruction, "reward": s.reward,
                      "keypoints": encode(s.action, spec), "views": views})
    return index, seed, None, dict(task=job.task, split=job.split, seed=seed, label_spec=spec,
                                   config={"mode": job.mode, "camera": job.camera}, info=env.unwrapped.episode_info(),
                                   steps=steps, reward=res.reward)


STALE = ("error", "replace")


def _write(job: DemoJob, episode: dict, source: str) -> None:
    write_episode(episode_path(job.data_dir, job.task, job.split, episode["seed"]), **episode, task_source=source)


def _drop_stale(job: DemoJob, source: str, stale: str) -> int:
    """Handle the split's episodes made by other task code as ``stale`` says -> how many were deleted."""
    old = []
    for path in list_episodes(job.data_dir, job.task, job.split):
        try:
            check_episode(path, expect_source=source)
        except StaleEpisodeError:
            old.append(path)
        except EpisodeFileError:
            pass  # damaged files are _candidates' to replace
    if not old:
        return 0
    folder = old[0].parent
    if stale != "replace":
        raise StaleEpisodeError(
            f"{folder}: {len(old)} episodes were made by another version of task {job.task}'s code (its scene or "
            f"oracle changed since they were made). Re-run with stale=replace to delete and remake them, or move "
            f"the folder away to keep them")
    for path in old:
        path.unlink()
    # the seeds the old code failed on may succeed now
    (folder / "failed_seeds.json").unlink(missing_ok=True)
    return len(old)


def _ray_episode(job: DemoJob, index: int) -> tuple[int, int, str | None, dict | None]:
    """One Ray task: :func:`_episode` in this worker's simulator, built on its first task of ``job``."""
    if _WORKER.get("job") != job:
        if "env" in _WORKER:
            _WORKER["env"].close()
        _setup(job)
    return _episode(index)


def _candidates(job: DemoJob, failed: Mapping[int, str], report: DemoReport, n: int, spec: LabelSpec) -> Iterator[int]:
    """Episode indices still to run, in order, skipping valid files and known failures."""
    have, i = 0, 0
    while True:
        seed = episode_seed(job.split, i)
        path = episode_path(job.data_dir, job.task, job.split, seed)
        if path.exists():
            try:
                check_episode(path, expect_spec=spec)
                have += 1
                report.existing += 1
                if have >= n:
                    return
                i += 1
                continue
            except EpisodeFileError:
                path.unlink()  # a damaged file from an interrupted run is regenerated
        if str(seed) not in failed:
            yield i
        i += 1


def generate(job: DemoJob, n: int, workers: int = 1, max_attempts_factor: int = 4, backend: str = "local",
             ray_address: str | None = None, ray_cpus: int | None = None, stale: str = "error") -> DemoReport:
    """Make ``n`` successful episodes of ``job`` (counting those already on disk): in this process
    (``workers=1``), a pool of ``workers`` processes, or (``backend="ray"``) one Ray task per seed on
    the cluster at ``ray_address`` (None: a local Ray instance with ``ray_cpus`` CPUs) whose
    episodes this process writes (:mod:`cliport6d.cluster`). Every backend writes the same
    episodes. ``stale``: what to do with episodes of other task code (:data:`STALE`; module docstring)."""
    check_backend(backend)
    if stale not in STALE:
        raise ValueError(f"unknown stale={stale!r}; expected one of {STALE}")
    source = task_source(job.task, job.task_dirs)
    spec = LabelSpec.from_config(job.mode)
    out_dir = Path(job.data_dir) / f"{job.task}-{job.split}"
    out_dir.mkdir(parents=True, exist_ok=True)
    for tmp in out_dir.glob(".*.tmp"):  # left by a worker killed mid-write
        tmp.unlink()
    report = DemoReport(replaced=_drop_stale(job, source, stale))
    failed_file = out_dir / "failed_seeds.json"
    failed: dict[str, str] = json.loads(failed_file.read_text()) if failed_file.exists() else {}
    todo = list(_take(_candidates(job, failed, report, n, spec), n * max_attempts_factor))
    need = n - report.existing
    bar = tqdm(total=n, initial=report.existing, desc=f"{job.task}-{job.split}", unit="episode")

    def record(index: int, seed: int, why: str | None, episode: dict | None) -> None:
        # Only this process writes, in seed order: a pool's workers run ahead of the results taken,
        # and an episode past the n-th must not reach the disk.
        if episode is not None:
            _write(job, episode, source)
            report.written += 1
            bar.update(1)
        else:
            report.failed[seed] = why
            failed[str(seed)] = why
            write_json_atomic(failed_file, dict(sorted(failed.items())))

    if need > 0 and todo and backend == "ray":
        with Session(ray_address, ray_cpus) as session:
            session.connect()
            # in seed order, so that the episodes kept are those one process keeps
            with Ordered(_ray_episode, ((job, i) for i in todo)) as results:
                for res in results:
                    record(*res)
                    if report.written >= need:
                        break
    elif need > 0:
        if workers <= 1:
            _setup(job)
            for i in todo:
                record(*_episode(i))
                if report.written >= need:
                    break
        else:
            ctx = mp.get_context("spawn")
            with ctx.Pool(workers, initializer=_setup, initargs=(job,)) as pool:
                for res in pool.imap(_episode, todo):
                    record(*res)
                    if report.written >= need:
                        pool.terminate()
                        break
    bar.close()
    return report


def _take(it: Iterator[int], k: int) -> Iterator[int]:
    for _, x in zip(range(k), it):
        yield x
