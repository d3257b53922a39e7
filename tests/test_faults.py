"""Faults and bad input (docs/reliability.md): what a kill, a corrupt file or a second writer does,
and what is kept."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from test_end_to_end import run
from test_train import cfg, data_dir, weights  # noqa: F401  (data_dir: the tiny demos fixture)

from cliport6d.journal import EpisodeJournal, file_sha256, holds_episodes, journal_file, journal_key
from cliport6d.models import CheckpointError, load_checkpoint
from cliport6d.models.checkpoint import FORMAT
from cliport6d.runlock import LOCK_NAME, RunLockedError, run_lock
from cliport6d.train import NonFiniteLossError, train

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
TASK = "put-blocks-in-bowls-seen-colors"
TINY = ["mode=planar_tiny", "camera.width=64", "camera.height=64"]

pytestmark = pytest.mark.faults


def _eval_cmd(run_dir: Path, *extra: str) -> list[str]:
    return [PY, str(ROOT / "scripts" / "eval.py"), f"task={TASK}", "split=test", "agent=random", "n_episodes=4",
            f"run_dir={run_dir}", "threads=1", *TINY, *extra]


def _result(run_dir: Path) -> Path:
    return run_dir / "results" / f"{TASK}-test-random-n---.json"


@pytest.mark.slow
def test_killed_evaluation_resumes_to_the_same_result(tmp_path):
    """kill -9 after two finished episodes, run the same command again: the finished seeds are not
    run again and the result JSON is byte-identical to an uninterrupted run's."""
    run_dir = tmp_path / "run"
    subprocess.run(_eval_cmd(run_dir), check=True, capture_output=True, cwd=ROOT, timeout=600)
    whole = _result(run_dir).read_bytes()
    assert not journal_file(_result(run_dir)).parent.exists()  # removed once the result is written
    _result(run_dir).unlink()

    p = subprocess.Popen(_eval_cmd(run_dir), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = journal_file(_result(run_dir))
    deadline = time.time() + 600
    while time.time() < deadline and p.poll() is None:
        if journal.is_file() and len(journal.read_text().splitlines()) >= 3:  # the key and two episodes
            break
        time.sleep(0.05)
    assert p.poll() is None, "the evaluation finished before it could be killed"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert not _result(run_dir).exists()
    kept = len(journal.read_text().splitlines()) - 1
    assert 2 <= kept < 4

    again = subprocess.run(_eval_cmd(run_dir), check=True, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert f"{kept} of 4 episodes already run" in again.stdout
    assert _result(run_dir).read_bytes() == whole
    assert not journal.exists()


@pytest.mark.slow
def test_skip_done_keeps_a_finished_result_and_reruns_a_changed_one(tmp_path):
    run_dir = tmp_path / "run"
    subprocess.run(_eval_cmd(run_dir, "n_episodes=1"), check=True, capture_output=True, cwd=ROOT, timeout=600)
    before = _result(run_dir).stat().st_mtime_ns
    p = subprocess.run(_eval_cmd(run_dir, "n_episodes=1", "skip_done=true"), check=True, capture_output=True, text=True,
                       cwd=ROOT, timeout=600)
    assert "already evaluated" in p.stdout and _result(run_dir).stat().st_mtime_ns == before
    p = subprocess.run(_eval_cmd(run_dir, "n_episodes=1", "skip_done=true", "seed=1"), check=True, capture_output=True,
                       text=True, cwd=ROOT, timeout=600)
    assert "already evaluated" not in p.stdout and json.loads(_result(run_dir).read_text())["config"]["seed"] == 1


def _episode(seed: int) -> dict:
    return {"seed": seed, "score": 12.5, "success": False, "steps": 2, "stopped": "max_steps", "failures": [],
            "instructions": ["put the red block in the blue bowl"]}


def test_journal_drops_a_line_cut_short_and_sets_aside_another_key(tmp_path, capsys):
    result = tmp_path / "results" / "r.json"
    key = journal_key(result, {"task": TASK, "seed": 0, "threads": 2}, None)
    j = EpisodeJournal(journal_file(result), key)
    j.append(_episode(3), 1.0)
    j.append(_episode(5), 2.0)
    with open(j.path, "a") as f:
        f.write('{"episode": {"seed": 7, "sco')  # a kill during the third write
    again = EpisodeJournal(journal_file(result), journal_key(result, {"task": TASK, "seed": 0, "threads": 1}, None))
    assert sorted(again.done) == [3, 5] and again.done[5] == {"episode": _episode(5), "seconds": 2.0}
    assert len(again.path.read_text().splitlines()) == 3  # the cut line is gone; appends start clean

    other = EpisodeJournal(journal_file(result), journal_key(result, {"task": TASK, "seed": 1}, None))
    assert other.done == {} and not other.path.exists()
    assert (result.parent / "journal" / "r.jsonl.stale").is_file() and "set aside" in capsys.readouterr().out


def test_a_retrained_checkpoint_is_not_taken_for_the_old_one(tmp_path):
    ck = tmp_path / "step0000010.pt"
    ck.write_bytes(b"weights one")
    result = tmp_path / "r.json"
    key = journal_key(result, {"task": TASK}, file_sha256(ck))
    result.write_text(json.dumps({"checkpoint_sha256": key["checkpoint_sha256"], "config": {"task": TASK, "threads": 4},
                                  "episodes": [_episode(1), _episode(2)]}))
    assert holds_episodes(result, key, [1, 2])
    assert not holds_episodes(result, key, [1, 2, 3])  # more episodes asked for
    ck.write_bytes(b"weights two")
    assert not holds_episodes(result, journal_key(result, {"task": TASK}, file_sha256(ck)), [1, 2])


class _OpensAFile:
    """Unpickling this calls ``open(path, "w")``: the side effect a crafted checkpoint would have."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_crafted_checkpoint_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    crafted = tmp_path / "crafted.pt"
    torch.save({"format": FORMAT, "state_dict": {}, "payload": _OpensAFile(marker)}, crafted)
    with pytest.raises(CheckpointError, match=r"crafted\.pt.*would run code.*trust_checkpoint=true"):
        load_checkpoint(crafted)
    assert not marker.exists()
    # what the refusal prevents: trusted, the same file runs its code while loading
    with pytest.warns(UserWarning, match="runs any code"), pytest.raises(Exception):
        load_checkpoint(crafted, trust=True)
    assert marker.exists()


def test_a_truncated_checkpoint_names_the_file(tmp_path, data_dir):  # noqa: F811
    train(cfg(data_dir, tmp_path / "r", 2))
    last = tmp_path / "r" / "checkpoints" / "last.pt"
    cut = tmp_path / "cut.pt"
    cut.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    with pytest.raises(CheckpointError, match=r"cut\.pt is unreadable \(truncated"):
        load_checkpoint(cut)
    load_checkpoint(last)  # the trainer's own checkpoints load without trust


def test_a_nan_loss_stops_training_and_keeps_the_last_good_checkpoint(tmp_path, data_dir, monkeypatch):  # noqa: F811
    import cliport6d.train as train_module

    forward = train_module._LossModule.forward
    calls = []

    def nan_at_step_3(self, batch):
        total, parts = forward(self, batch)
        calls.append(1)
        if len(calls) == 3:
            total = total * float("nan")
        return total, parts

    run = tmp_path / "r"
    monkeypatch.setattr(train_module._LossModule, "forward", nan_at_step_3)
    with pytest.raises(NonFiniteLossError, match=r"step 3: the loss is nan \(attention .*last good checkpoint"):
        train(cfg(data_dir, run, 4))
    good, extra = weights(run)
    assert extra["step"] == 2 and all(torch.isfinite(v).all() for v in good.values() if v.is_floating_point())
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["last.pt", "step0000002.pt"]
    assert not (run / LOCK_NAME).exists()  # released on the error


def test_a_second_training_on_one_run_directory_stops_naming_the_holder(tmp_path, data_dir):  # noqa: F811
    run = tmp_path / "r"
    with run_lock(run):
        with pytest.raises(RunLockedError, match=rf"held by training pid {os.getpid()}"):
            train(cfg(data_dir, run, 2))
        assert not (run / "checkpoints").exists()  # it stopped before writing anything
    assert not (run / LOCK_NAME).exists()
    train(cfg(data_dir, run, 2))  # free again


def test_a_stale_lock_of_a_killed_training_is_taken_over(tmp_path, capsys):
    dead = subprocess.Popen([PY, "-c", "pass"])
    dead.wait()
    lock = tmp_path / LOCK_NAME
    import socket

    lock.write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(), "started": "then"}))
    with run_lock(tmp_path):
        assert json.loads(lock.read_text())["pid"] == os.getpid()
    assert "stale lock" in capsys.readouterr().out and not lock.exists()
    lock.write_text(json.dumps({"pid": dead.pid, "host": "another-host", "started": "then"}))
    with pytest.raises(RunLockedError, match="another-host"):  # its pid means nothing here
        with run_lock(tmp_path):
            pass


def test_disk_full_while_writing_a_checkpoint_keeps_the_old_one(tmp_path, data_dir, monkeypatch):  # noqa: F811
    import errno

    import cliport6d.models.checkpoint as checkpoint_module

    run = tmp_path / "r"
    train(cfg(data_dir, run, 4, stop_at=2))
    before = (run / "checkpoints" / "last.pt").read_bytes()
    save = torch.save

    def full_disk(obj, f):
        save(obj, f)
        with open(f, "r+b") as fh:  # half written when the disk filled up
            fh.truncate(Path(f).stat().st_size // 2)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoint_module.torch, "save", full_disk)
    with pytest.raises(OSError, match="No space left"):
        train(cfg(data_dir, run, 4, resume=True))
    monkeypatch.undo()
    assert (run / "checkpoints" / "last.pt").read_bytes() == before
    assert not [p.name for p in (run / "checkpoints").iterdir() if p.name.startswith(".")]  # no partial file left
    assert not (run / LOCK_NAME).exists()
    train(cfg(data_dir, run, 4, resume=True))  # and the run goes on from it
    assert weights(run)[1]["step"] == 4


# ------------------------------------------------------------------------------------------------
# Determinism
# ------------------------------------------------------------------------------------------------
def _arrays(path: Path) -> dict:
    import h5py
    import numpy as np

    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, np.asarray(obj[()])) if isinstance(obj, h5py.Dataset) else None)
    return out


@pytest.mark.slow
def test_demos_are_the_same_arrays_with_one_or_two_workers(tmp_path):
    """Each episode is a function of its seed alone: the process pool changes which process runs
    it, not what it records."""
    import numpy as np
    from omegaconf import OmegaConf

    from cliport6d.data.episodes import list_episodes
    from cliport6d.data.generate import DemoJob, generate
    from hydra import compose, initialize_config_dir

    from cliport6d.sim.cameras import CONFIG_DIR, load_rig_config

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        mode = OmegaConf.to_container(compose("train", overrides=["mode=planar_tiny"]).mode)
    rig = dict(load_rig_config("five"), width=64, height=64)
    for workers in (1, 2):
        generate(DemoJob(TASK, "train", str(tmp_path / f"w{workers}"), mode, rig), n=3, workers=workers)
    one, two = (list_episodes(tmp_path / f"w{w}", TASK, "train") for w in (1, 2))
    assert [p.name for p in one] == [p.name for p in two] and len(one) == 3
    for a, b in zip(one, two):
        x, y = _arrays(a), _arrays(b)
        assert x.keys() == y.keys() and x
        for k in x:
            assert np.array_equal(x[k], y[k]), f"{a.name}: {k} differs between workers=1 and workers=2"


@pytest.mark.slow
def test_an_episode_does_not_depend_on_what_its_process_ran_before():
    """The planner's random streams (the C library's rand() behind mplib's inverse-kinematics
    restarts, OMPL's seeds behind RRTConnect) carry over from episode to episode in a worker: the
    rollout reseeds them from the episode's seed, so leaving them in two different states before
    the same seed changes nothing. (Episode 57's oracle draws from them; before the reseed two
    workers=2 runs of 100 demos differed in 13 episodes.)"""
    import numpy as np
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from cliport6d.data import generate as gen
    from cliport6d.sim.robot import reseed_planner
    from cliport6d.sim.cameras import CONFIG_DIR, load_rig_config

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        mode = OmegaConf.to_container(compose("train", overrides=["mode=planar_tiny"]).mode)
    gen._setup(gen.DemoJob(TASK, "train", "unused", mode, dict(load_rig_config("five"), width=64, height=64)))
    env = gen._WORKER["env"].unwrapped
    runs = []
    for scramble in (1, 987654):
        reseed_planner(scramble)  # the streams as other episodes could have left them
        _, _, why, _ = gen._episode(57)
        assert why is None
        # the whole final state: a difference in the planner's paths moves the arm and what it dropped
        runs.append({name: actor.pose.raw_pose.numpy().copy() for name, actor in env.scene.actors.items()}
                    | {"qpos": env.agent.robot.get_qpos().numpy().copy()})
    assert runs[0].keys() == runs[1].keys()
    for k in runs[0]:
        assert np.array_equal(runs[0][k], runs[1][k]), f"{k} ends elsewhere"


def test_same_config_and_seed_give_the_same_losses_on_one_thread(tmp_path, data_dir):  # noqa: F811
    """Training is a function of its config and seed: the same first losses, bit for bit, on one
    thread. With more threads a reduction's order can change from run to run (oneDNN and OpenMP
    split sums by thread), so losses may differ in their last bits there."""
    losses = []
    for name in ("a", "b"):
        c = cfg(data_dir, tmp_path / name, 3)
        c.threads = 1
        train(c)
        rows = [json.loads(line) for line in (tmp_path / name / "metrics.jsonl").read_text().splitlines()]
        losses.append([r["loss"] for r in rows if "loss" in r])
    assert len(losses[0]) == 3 and losses[0] == losses[1]


def test_resume_with_a_changed_config_is_refused_naming_the_difference(tmp_path, data_dir):  # noqa: F811
    run = tmp_path / "r"
    train(cfg(data_dir, run, 4, stop_at=2))
    changed = cfg(data_dir, run, 4, resume=True)
    changed.optim.lr = 1.0
    with pytest.raises(ValueError, match=r"optim\.lr: 0\.0001 -> 1\.0.*new run_dir"):
        train(changed)
    allowed = cfg(data_dir, run, 4, resume=True)
    allowed.log_every = 2  # how often it logs does not change the weights
    train(allowed)
    assert weights(run)[1]["step"] == 4


def test_best_checkpoint_ignores_decoys_and_breaks_ties_by_the_later_step(tmp_path):
    from cliport6d.eval import best_checkpoint

    ckdir = tmp_path / "checkpoints"
    ckdir.mkdir()
    for name in ("step0000002.pt", "step0000004.pt", "step0000006.pt", "last.pt"):
        (ckdir / name).write_bytes(b"")

    def result(name, checkpoint, score, success, task=TASK, split="val", agent="model", privileged=False):
        (tmp_path / "results").mkdir(exist_ok=True)
        (tmp_path / "results" / f"{name}.json").write_text(json.dumps({
            "task": task, "split": split, "agent": agent, "privileged": privileged, "checkpoint": checkpoint,
            "summary": {"mean_score": score, "success_rate": success}}))

    result(f"{TASK}-val-a", "step0000002.pt", 60.0, 0.5)
    result(f"{TASK}-val-b", "step0000004.pt", 70.0, 0.4)
    result(f"{TASK}-val-c", "step0000006.pt", 70.0, 0.6)  # ties b on score: the later step
    result(f"{TASK}-val-d", "step0000002.pt", 99.0, 1.0, privileged=True)  # reads the simulator
    result("other-val-e", "step0000002.pt", 99.0, 1.0, task="other-task")
    result(f"{TASK}-test-f", "step0000002.pt", 99.0, 1.0, split="test")  # named -test-: not val
    assert best_checkpoint(tmp_path, [TASK], "score").name == "step0000006.pt"
    result(f"{TASK}-val-c", "step0000006.pt", 70.0, 0.4)
    assert best_checkpoint(tmp_path, [TASK], "success").name == "step0000002.pt"
    assert best_checkpoint(tmp_path, [TASK], "score").name == "step0000006.pt"
    with pytest.raises(CheckpointError, match="no val results"):
        best_checkpoint(tmp_path, ["other-task", TASK + "-x"], "score")


# ------------------------------------------------------------------------------------------------
# Bad overrides
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("script, override, words", [
    ("train.py", "nosuchkey=1", "Key 'nosuchkey' is not in struct"),  # Hydra's own check
    ("train.py", "steps=abc", "steps='abc': expected an integer"),
    ("train.py", "augment=maybe", "augment='maybe': expected a boolean"),
    ("eval.py", "n_episodes=1.5", "n_episodes=1.5: expected an integer"),
    ("train.py", "task=no-such-task", "unknown task"),
    ("train.py", "time_limit_min=30", "time_limit_min=30: this option was removed; use train_minutes=M"),
])
def test_a_bad_override_stops_naming_the_key(tmp_path, script, override, words):
    data = [f"data_dir={tmp_path}"] if script == "train.py" else []
    p = run(script, f"run_dir={tmp_path / 'r'}", *data, override, check=False)
    assert p.returncode != 0 and words in p.stderr, p.stderr[-2000:]
    assert not (tmp_path / "r" / "checkpoints").exists() and not (tmp_path / "r" / "results").exists()


# ------------------------------------------------------------------------------------------------
# kill -9 of demos and training
# ------------------------------------------------------------------------------------------------
def _kill_when(cmd: list[str], ready, what: str) -> None:
    """Start ``cmd``, SIGKILL it once ``ready()`` holds; fail if it finished first."""
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    while time.time() < deadline and p.poll() is None and not ready():
        time.sleep(0.05)
    assert p.poll() is None, f"{what} finished before it could be killed"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()


@pytest.mark.slow
def test_killed_demo_generation_resumes_to_the_same_episodes(tmp_path):
    def demos(data: Path) -> list[str]:
        return [PY, str(ROOT / "scripts" / "demos.py"), f"task={TASK}", "split=train", "n=4", f"data_dir={data}", *TINY]

    subprocess.run(demos(tmp_path / "whole"), check=True, capture_output=True, cwd=ROOT, timeout=600)
    folder = tmp_path / "killed" / f"{TASK}-train"
    _kill_when(demos(tmp_path / "killed"), lambda: len(list(folder.glob("*.h5"))) >= 2, "demos.py")
    assert 2 <= len(list(folder.glob("*.h5"))) < 4
    subprocess.run(demos(tmp_path / "killed"), check=True, capture_output=True, cwd=ROOT, timeout=600)
    import numpy as np

    whole = sorted((tmp_path / "whole" / f"{TASK}-train").glob("*.h5"))
    assert [p.name for p in sorted(folder.glob("*.h5"))] == [p.name for p in whole]
    assert not list(folder.glob(".*"))  # no temporary file of the killed write left
    for a in whole:
        x, y = _arrays(a), _arrays(folder / a.name)
        assert x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x)


@pytest.mark.slow
def test_killed_training_resumes_to_the_same_weights(tmp_path, data_dir):  # noqa: F811
    def training(run: Path, *extra: str) -> list[str]:
        return [PY, str(ROOT / "scripts" / "train.py"), f"task={TASK}", "model=tiny", "mode=planar_tiny", "n_demos=2",
                "steps=40", "save_every=2", "val_every=0", "log_every=1", "threads=1", f"data_dir={data_dir}",
                f"run_dir={run}", *extra]

    subprocess.run(training(tmp_path / "whole"), check=True, capture_output=True, cwd=ROOT, timeout=600)
    run = tmp_path / "killed"
    _kill_when(training(run), lambda: (run / "checkpoints" / "step0000004.pt").is_file(), "train.py")
    assert (run / LOCK_NAME).is_file()  # a kill -9 leaves its lock behind
    p = subprocess.run(training(run, "resume=true"), check=True, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert "stale lock" in p.stdout and not (run / LOCK_NAME).exists()
    a, ea = weights(tmp_path / "whole")
    b, eb = weights(run)
    assert ea["step"] == eb["step"] == 40 and all(torch.equal(a[k], b[k]) for k in a)
    steps = [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 41))
