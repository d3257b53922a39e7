"""The Ray backend (cliport6d.cluster): demo generation and evaluation give the episodes and scores
of one process, survive a killed worker, resume, and stop at once on an address nobody serves."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import ray
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from test_faults import _arrays
from test_train import cfg, data_dir  # noqa: F401  (data_dir: the tiny demos fixture)

from cliport6d.cluster import ClusterError, Session
from cliport6d.data.episodes import list_episodes
from cliport6d.data.generate import DemoJob, generate
from cliport6d.eval import evaluate
from cliport6d.journal import EpisodeJournal, journal_file, journal_key
from cliport6d.sim.cameras import CONFIG_DIR, load_rig_config
from cliport6d.train import train

ROOT = Path(__file__).resolve().parents[1]
TASK = "put-blocks-in-bowls-seen-colors"
TINY = ["mode=planar_tiny", "camera.width=64", "camera.height=64"]

pytestmark = [pytest.mark.slow, pytest.mark.cluster]


def _job(data: Path) -> DemoJob:
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        mode = OmegaConf.to_container(compose("train", overrides=["mode=planar_tiny"]).mode)
    return DemoJob(TASK, "train", str(data), mode, dict(load_rig_config("five"), width=64, height=64))


def _same_episodes(a_dir: Path, b_dir: Path, n: int) -> None:
    a, b = list_episodes(a_dir, TASK, "train"), list_episodes(b_dir, TASK, "train")
    assert [p.name for p in a] == [p.name for p in b] and len(a) == n
    for p, q in zip(a, b):
        x, y = _arrays(p), _arrays(q)
        assert x.keys() == y.keys() and x
        for k in x:
            assert np.array_equal(x[k], y[k]), f"{p.name}: {k} differs between the backends"


def test_ray_demos_are_one_process_demos_and_resume(tmp_path):
    generate(_job(tmp_path / "one"), n=3)
    report = generate(_job(tmp_path / "ray"), n=3, backend="ray", ray_cpus=2)
    assert report.written == 3 and not ray.is_initialized()  # the local instance it started is shut down
    _same_episodes(tmp_path / "one", tmp_path / "ray", 3)

    files = list_episodes(tmp_path / "ray", TASK, "train")
    files[1].unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in (files[0], files[2])}
    report = generate(_job(tmp_path / "ray"), n=3, backend="ray", ray_cpus=2)
    assert (report.existing, report.written) == (2, 1)
    assert all((tmp_path / "ray" / f"{TASK}-train" / name).stat().st_mtime_ns == t for name, t in kept.items())
    _same_episodes(tmp_path / "one", tmp_path / "ray", 3)


def _ray_titles() -> dict[int, bytes]:
    """The title of every Ray process (Ray titles a worker ``ray::<task>``, ``ray::IDLE`` when idle)."""
    titles = {}
    for d in Path("/proc").iterdir():
        try:
            title = (d / "cmdline").read_bytes() if d.name.isdigit() else b""
        except OSError:
            continue  # the process ended while being read
        if title.startswith(b"ray::"):
            titles[int(d.name)] = title
    return titles


def test_a_worker_killed_mid_episode_is_retried_on_a_two_node_cluster(tmp_path):
    from ray.cluster_utils import Cluster

    n = 6
    generate(_job(tmp_path / "one"), n=n)
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    cluster.add_node(num_cpus=1)
    try:
        folder = tmp_path / "ray" / f"{TASK}-train"
        cmd = [sys.executable, str(ROOT / "scripts" / "demos.py"), f"task={TASK}", "split=train", f"n={n}",
               f"data_dir={tmp_path / 'ray'}", "backend=ray", f"ray.address={cluster.address}", *TINY]
        log = tmp_path / "demos.log"  # a file, not a pipe nobody reads while the run goes on
        with log.open("w") as out:
            p = subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
        killed, seen = None, set()
        deadline = time.time() + 600
        while killed is None and p.poll() is None and time.time() < deadline:
            titles = _ray_titles()
            seen |= {t.split(b"\0")[0] for t in titles.values()}
            running = [pid for pid, t in titles.items() if b"_ray_episode" in t]
            # once an episode is written every worker has built its simulator: the next ones are mid-episode
            if running and list(folder.glob("*.h5")) and b"_ray_episode" in _ray_titles().get(running[0], b""):
                os.kill(running[0], signal.SIGKILL)  # its title read again just before: still in a task
                killed = running[0]
            time.sleep(0.02)
        p.wait(timeout=600)
        out = log.read_text()
        assert killed is not None, f"no episode task was seen running (Ray processes: {sorted(seen)}):\n{out[-3000:]}"
        assert p.returncode == 0, out[-3000:]
        assert len(list(folder.glob("*.h5"))) == n and not list(folder.glob(".*"))  # none twice, no partial file
        failed = json.loads((folder / "failed_seeds.json").read_text()) if (folder / "failed_seeds.json").exists() else {}
        assert not any(why.startswith("error:") for why in failed.values()), failed  # retried, not reported lost
        _same_episodes(tmp_path / "one", tmp_path / "ray", n)
    finally:
        cluster.shutdown()


def _eval_cfg(run_dir: Path, *extra: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("eval", overrides=[f"task={TASK}", "split=test", "n_episodes=4", f"run_dir={run_dir}",
                                          "threads=1", *TINY, *extra])


def test_ray_evaluation_scores_each_seed_as_one_process_and_resumes(tmp_path, data_dir):  # noqa: F811
    run = tmp_path / "run"
    train(cfg(data_dir, run, 2))
    for agent in ("model", "random"):
        args = [f"agent={agent}", "checkpoint=last"]
        local = json.loads(evaluate(_eval_cfg(run, *args))[0].read_text())
        on_ray = json.loads(evaluate(_eval_cfg(run, *args, "backend=ray", "ray.num_cpus=2"))[0].read_text())
        assert on_ray["episodes"] == local["episodes"] and on_ray["summary"] == local["summary"]
        assert on_ray["checkpoint_sha256"] == local["checkpoint_sha256"] and on_ray["privileged"] == local["privileged"]

    # a killed run's journal holds two of the random agent's episodes: the Ray run adds the other two
    result = run / "results" / f"{TASK}-test-random-n---.json"
    journal = EpisodeJournal(journal_file(result), journal_key(result, local["config"], None))
    for e in local["episodes"][:2]:
        journal.append(e, 1.0)
    result.unlink()
    again = json.loads(evaluate(_eval_cfg(run, "agent=random", "backend=ray", "ray.num_cpus=2"))[0].read_text())
    assert again["episodes"] == local["episodes"]
    timing = json.loads((run / "results" / "timing" / result.name).read_text())
    assert timing["seconds"][:2] == [1.0, 1.0] and timing["backend"] == "ray"  # the journaled two were not run again


def test_an_address_nobody_serves_stops_at_once_naming_it():
    start = time.time()
    with pytest.raises(ClusterError, match=r"ray\.address=127\.0\.0\.1:1.*ray start --head"):
        Session("127.0.0.1:1", None).connect()
    assert time.time() - start < 30 and not ray.is_initialized()
    with pytest.raises(ValueError, match=r"ray.num_cpus=0: a Ray instance needs at least 1 CPU"):
        Session(None, 0)


def test_nothing_left_to_do_starts_no_ray(tmp_path, monkeypatch):
    """A re-run with every episode written, or every seed journaled, connects to no cluster."""
    def refuse(self):
        raise AssertionError("Ray was started with nothing to run")

    monkeypatch.setattr(Session, "connect", refuse)
    generate(_job(tmp_path / "data"), n=1)
    assert generate(_job(tmp_path / "data"), n=1, backend="ray").existing == 1
    with pytest.raises(ValueError, match="unknown backend='rya'"):
        generate(_job(tmp_path / "data"), n=1, backend="rya")
