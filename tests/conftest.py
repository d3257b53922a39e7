import os

import pytest

# Keep torch from oversubscribing CI's two cores when pytest runs alongside the renderer.
os.environ.setdefault("OMP_NUM_THREADS", "2")


def pytest_configure(config):
    config.addinivalue_line("markers", "faults: the fault suite (tests/test_faults.py, docs/reliability.md): "
                                       "kills, corrupt files, second writers, bad input")


@pytest.fixture(scope="session")
def make_boxes_env():
    """Build a ``cliport6d-boxes`` env with explicit boxes; closed at session end."""
    import gymnasium as gym

    import cliport6d.sim.boxes_scene  # noqa: F401  (registers the env)

    envs = []

    def make(boxes, **kwargs):
        env = gym.make("cliport6d-boxes", boxes=boxes, **kwargs)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()


@pytest.fixture(scope="module")
def envs():
    """``envs(name, split="train")``: one env per (task, split) for the module, closed at its end."""
    from cliport6d.task import make_task

    made = {}

    def get(name, split="train"):
        if (name, split) not in made:
            made[(name, split)] = make_task(name, split=split)
        return made[(name, split)]

    yield get
    for e in made.values():
        e.close()


@pytest.fixture(scope="module")
def task_runs():
    """``task_runs(name, split="train")``: ``(env, Executor)`` per (task, split) for the module,
    closed at its end: for tests that act in a task's scene."""
    from cliport6d.sim.robot import Executor
    from cliport6d.task import make_task

    made = {}

    def get(name, split="train"):
        if (name, split) not in made:
            env = make_task(name, split=split)
            made[(name, split)] = (env, Executor(env))
        return made[(name, split)]

    yield get
    for env, _ in made.values():
        env.close()
