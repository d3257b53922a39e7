import os
from typing import Any, Iterator, Sequence

import numpy as np
import pytest

# Keep torch from oversubscribing CI's two cores when pytest runs alongside the renderer.
os.environ.setdefault("OMP_NUM_THREADS", "2")


def mode_config(name: str) -> dict:
    """``configs/mode/<name>.yaml`` as Hydra resolves it (defaults merged)."""
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    configs = Path(__file__).resolve().parents[1] / "configs"
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=[f"mode={name}"]).mode, resolve=True)


def label_sample(action, spec, instruction: str = "", **extra) -> dict:
    """A training sample of ``action`` (a KeypointSequence) on an empty map of ``spec`` (a
    LabelSpec): the fields DemoDataset stores, plus ``extra``."""
    from cliport6d.data.dataset import SAMPLE_LABELS
    from cliport6d.data.labels import encode

    y = encode(action, spec)
    h, w = spec.heightmap.shape
    return {"color": np.zeros((h, w, 3), np.uint8), "height": np.zeros((h, w), np.float32), "valid": np.ones((h, w), bool),
            "instruction": instruction, **{k: y[k] for k in SAMPLE_LABELS}, **extra}


def pytest_configure(config):
    config.addinivalue_line("markers", "faults: the fault suite (tests/test_faults.py, docs/reliability.md): "
                                       "kills, corrupt files, second writers, bad input")


@pytest.fixture(scope="session")
def make_boxes_env():
    """Build a ``cliport6d-boxes`` env with explicit boxes; closed at session end."""
    from cliport6d.envs import make_env

    envs = []

    def make(boxes, **kwargs):
        env = make_env("cliport6d-boxes", boxes=boxes, **kwargs)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()


@pytest.fixture(scope="module")
def envs():
    """``envs(name, split="train")``: one env per (task, split) for the module, closed at its end."""
    from cliport6d.envs import make_env

    made = {}

    def get(name, split="train"):
        if (name, split) not in made:
            made[(name, split)] = make_env(name, split=split)
        return made[(name, split)]

    yield get
    for e in made.values():
        e.close()


@pytest.fixture(scope="module")
def task_runs():
    """``task_runs(name, split="train")``: ``(env, Executor)`` per (task, split) for the module,
    closed at its end: for tests that act in a task's scene."""
    from cliport6d.envs import make_env
    from cliport6d.sim.robot import Executor

    made = {}

    def get(name, split="train"):
        if (name, split) not in made:
            env = make_env(name, split=split)
            made[(name, split)] = (env, Executor(env))
        return made[(name, split)]

    yield get
    for env, _ in made.values():
        env.close()


def episodes(env, n: int, split: str | None = None) -> Iterator[Any]:
    """Reset ``env`` on seeds 0..n-1 (or ``split``'s first ``n`` episode seeds), yielding its task after each."""
    from cliport6d.task import episode_seed

    for i in range(n):
        env.reset(seed=i if split is None else episode_seed(split, i))
        yield env.unwrapped


def base_color(actor) -> list[float]:
    """The RGBA base colour of ``actor``'s (first) render material: what the cameras see."""
    import sapien

    body = actor._objs[0].find_component_by_type(sapien.render.RenderBodyComponent)
    return [float(c) for c in body.render_shapes[0].parts[0].material.base_color]


def color_of(actor) -> str:
    """The palette name of ``actor``'s render colour."""
    from cliport6d.colors import COLORS, rgba

    rendered = base_color(actor)
    return next(c for c in COLORS if np.allclose(rgba(c), rendered, atol=2e-3))


def teleport(actor, xyz: Sequence[float], yaw: float = 0.0, q: Sequence[float] | None = None) -> None:
    """Put ``actor`` at ``xyz``, turned by ``yaw`` about the vertical (or to the wxyz quaternion ``q``)."""
    import sapien

    from cliport6d.sim.objects import yaw_quat

    actor.set_pose(sapien.Pose(p=[float(v) for v in xyz], q=yaw_quat(yaw) if q is None else [float(v) for v in q]))
