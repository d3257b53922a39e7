"""Training: exact resume, determinism, clear errors."""

import pytest
import torch
from hydra import compose, initialize_config_dir

from cliport6d.data.generate import DemoJob, generate
from cliport6d.models import load_checkpoint
from cliport6d.sim.cameras import CONFIG_DIR, load_rig_config
from cliport6d.train import train

TASK = "put-blocks-in-bowls-seen-colors"


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        mode = compose("train", overrides=["mode=planar_tiny"]).mode
    rig = load_rig_config("five")
    rig["width"] = rig["height"] = 64
    from omegaconf import OmegaConf

    generate(DemoJob(TASK, "train", str(d), OmegaConf.to_container(mode), rig), n=2)
    return d


def cfg(data_dir, run_dir, steps, resume=False, stop_at=None, *extra):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("train", overrides=[
            f"task={TASK}", "model=tiny", "mode=planar_tiny", "n_demos=2", f"steps={steps}", "val_every=0",
            "save_every=2", "log_every=1", f"data_dir={data_dir}", f"run_dir={run_dir}", f"resume={str(resume).lower()}", f"stop_at={'null' if stop_at is None else stop_at}",
            "optim.schedule=cosine", "optim.warmup_steps=1", *extra])


def weights(run_dir, name="last.pt"):
    ck = load_checkpoint(run_dir / "checkpoints" / name)
    return {k: v.clone() for k, v in ck.model.state_dict().items()}, ck.extra


@pytest.mark.slow
def test_resume_equals_uninterrupted(data_dir, tmp_path):
    train(cfg(data_dir, tmp_path / "straight", 4))
    train(cfg(data_dir, tmp_path / "resumed", 4, stop_at=2))
    train(cfg(data_dir, tmp_path / "resumed", 4, resume=True))
    a, ea = weights(tmp_path / "straight")
    b, eb = weights(tmp_path / "resumed")
    assert ea["step"] == eb["step"] == 4
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert ea["scheduler"]["last_epoch"] == eb["scheduler"]["last_epoch"]
    # and training changed the trainable weights at all
    first, e2 = weights(tmp_path / "resumed", "step0000002.pt")
    assert any(not torch.equal(first[k], a[k]) for k in a)
    # step files are for evaluation (weights); only last.pt carries the optimiser for resume
    assert "optimizer" not in e2 and e2["step"] == 2
    assert ea["optimizer"]["state"] and eb["optimizer"]["state"]


@pytest.mark.slow
def test_train_minutes_is_the_runs_budget_across_resumes(data_dir, tmp_path, capsys):
    """train_minutes counts the whole run's minutes across processes, so a resumed run whose
    budget the first process spent trains no further (and a fresh run stops once it is
    spent, with a checkpoint)."""
    run = tmp_path / "run"
    c = cfg(data_dir, run, 4)
    c.train_minutes = 1e-6
    train(c)
    assert weights(run)[1]["step"] == 1 and "train_minutes=1e-06 spent after step 1" in capsys.readouterr().out
    c = cfg(data_dir, run, 4, resume=True)
    c.train_minutes = 1e-6
    train(c)
    assert weights(run)[1]["step"] == 1 and "already spent by step 1" in capsys.readouterr().out
    train(cfg(data_dir, run, 4, resume=True))  # without the budget it continues to the end
    assert weights(run)[1]["step"] == 4


def test_too_few_demos_is_a_clear_error(data_dir, tmp_path):
    from cliport6d.data.dataset import DatasetError

    c = cfg(data_dir, tmp_path / "r", 1)
    c.n_demos = 50
    with pytest.raises(DatasetError, match="2 episodes, 50 requested"):
        train(c)


def _cfg_val(data_dir, run_dir, n_val_demos):
    c = cfg(data_dir, run_dir, 2)
    c.val_every, c.n_val_demos = 2, n_val_demos
    return c


def test_zero_val_demos_turns_validation_off(data_dir, tmp_path, capsys):
    import json

    train(_cfg_val(data_dir, tmp_path / "r", 0))  # data_dir has no val split: it must not be read
    assert "validation off (n_val_demos=0)" in capsys.readouterr().out
    rows = [json.loads(line) for line in (tmp_path / "r" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2] and not any("val/total" in r for r in rows)


def test_missing_val_split_names_the_split_and_the_setting(data_dir, tmp_path):
    from cliport6d.data.dataset import DatasetError

    with pytest.raises(DatasetError, match=r"n_val_demos=1 .*val split: .*-val: 0 episodes.* set n_val_demos=0"):
        train(_cfg_val(data_dir, tmp_path / "r", 1))


def _event_steps(run_dir):
    """Per TensorBoard event file (in write order: the names start with the time): the steps of its
    train/loss scalars and the step of its purge marker (a SessionLog START event; None if none)."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader

    out = []
    for f in sorted((run_dir / "tb").glob("events.out.tfevents.*")):
        events = list(EventFileLoader(str(f)).Load())
        purge = next((e.step for e in events if e.HasField("session_log") and e.session_log.status == 1), None)
        out.append(([e.step for e in events for v in e.summary.value if v.tag == "train/loss"], purge))
    return out


def test_resume_after_a_kill_drops_the_rows_logged_after_the_checkpoint(data_dir, tmp_path, monkeypatch):
    """Killed after logging step 3 (the last checkpoint is step 2) and cut off while appending a
    row: resuming logs steps 3 and 4 again, so metrics.jsonl must hold each step once, parse, and
    TensorBoard must be told to hide the killed run's events from step 3 on."""
    import json

    import cliport6d.train as train_module
    from cliport6d.curves import read_metrics

    append = train_module._append_jsonl

    def append_then_die(path, row):
        append(path, row)
        if row["step"] == 3:
            with open(path, "a") as f:
                f.write('{"step": 4, "elapsed_s": 1')  # the kill cut this row short
            raise KeyboardInterrupt

    run = tmp_path / "r"
    monkeypatch.setattr(train_module, "_append_jsonl", append_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(cfg(data_dir, run, 4))
    monkeypatch.undo()
    assert weights(run)[1]["step"] == 2
    train(cfg(data_dir, run, 4, resume=True))
    steps = [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3, 4]
    assert [r["step"] for r in read_metrics(run)[0]] == [1, 2, 3, 4]
    assert not list(run.glob(".*tmp"))  # rewritten through a temporary file, renamed
    # The resumed process's event file (the killed one's may lack its unflushed tail) starts with
    # a purge at step 3, so TensorBoard shows each step once.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    assert _event_steps(run)[-1] == ([3, 4], 3)
    shown = EventAccumulator(str(run / "tb")).Reload().Scalars("train/loss")
    assert [e.step for e in shown] == [1, 2, 3, 4]


@pytest.mark.slow
def test_a_stop_signal_ends_after_the_step_and_the_resume_equals_uninterrupted(data_dir, tmp_path, monkeypatch):
    """SIGTERM during step 3 (checkpoints every 2 steps): training ends after step 3 with last.pt
    at step 3 and no step file of its own, and the resumed run's weights and step files are the
    uninterrupted run's."""
    import os
    import signal

    import cliport6d.train as train_module

    train(cfg(data_dir, tmp_path / "straight", 6))
    step = train_module.optimizer_step
    calls = []

    def step_then_signal(*args, **kwargs):
        step(*args, **kwargs)
        calls.append(1)
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGTERM)

    run = tmp_path / "stopped"
    before = signal.getsignal(signal.SIGTERM)  # not SIG_DFL once an earlier test ran ray.init
    monkeypatch.setattr(train_module, "optimizer_step", step_then_signal)
    with pytest.raises(train_module.TrainingStopped, match="SIGTERM after step 3.*resume=true"):
        train(cfg(data_dir, run, 6))
    monkeypatch.undo()
    assert signal.getsignal(signal.SIGTERM) is before  # the handler is gone with the training
    assert weights(run)[1]["step"] == 3 and len(calls) == 3
    assert sorted(p.name for p in (run / "checkpoints").glob("step*.pt")) == ["step0000002.pt"]
    train(cfg(data_dir, run, 6, resume=True))
    a, b = weights(tmp_path / "straight")[0], weights(run)[0]
    assert all(torch.equal(a[k], b[k]) for k in a)
    names = [sorted(p.name for p in (r / "checkpoints").glob("step*.pt")) for r in (tmp_path / "straight", run)]
    assert names[0] == names[1] == ["step0000002.pt", "step0000004.pt", "step0000006.pt"]


@pytest.mark.slow
def test_the_train_command_exits_143_on_sigterm_with_its_checkpoint(data_dir, tmp_path):
    """What a cluster scheduler sees: SIGTERM to scripts/train.py gives exit status 128 + 15, the
    message naming last.pt, and a checkpoint that resume=true reads."""
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    run = tmp_path / "r"
    p = subprocess.Popen([sys.executable, str(root / "scripts" / "train.py"), f"task={TASK}", "model=tiny", "mode=planar_tiny",
                          "n_demos=2", "steps=100000", "val_every=0", "save_every=100000", "log_every=1",
                          f"data_dir={data_dir}", f"run_dir={run}", "threads=1"],
                         cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 300
        while not (run / "metrics.jsonl").exists() and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert p.poll() is None, p.stdout.read()
        p.send_signal(signal.SIGTERM)
        out, _ = p.communicate(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 128 + signal.SIGTERM, out
    assert "SIGTERM after step" in out and "last.pt" in out
    ck = weights(run)[1]
    assert ck["step"] >= 1 and "optimizer" in ck
    assert not list((run / "checkpoints").glob("step*.pt"))
