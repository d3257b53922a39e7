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


def cfg(data_dir, run_dir, steps, resume=False, stop_at=None):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("train", overrides=[
            f"task={TASK}", "model=tiny", "mode=planar_tiny", "n_demos=2", f"steps={steps}", "val_every=0",
            "save_every=2", "log_every=1", f"data_dir={data_dir}", f"run_dir={run_dir}", f"resume={str(resume).lower()}", f"stop_at={'null' if stop_at is None else stop_at}",
            "optim.schedule=cosine", "optim.warmup_steps=1"])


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


def test_too_few_demos_is_a_clear_error(data_dir, tmp_path):
    from cliport6d.data.dataset import DatasetError

    c = cfg(data_dir, tmp_path / "r", 1)
    c.n_demos = 50
    with pytest.raises(DatasetError, match="2 episodes, 50 requested"):
        train(c)
