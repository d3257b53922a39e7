"""Make any cliport6d environment by its registered name: a task or a scene."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence


def make_env(name: str, split: str = "train", task_dirs: Sequence[str | Path] = (), **kwargs: Any):
    """``gym.make`` for cliport6d envs, after registering the built-in scenes, the built-in tasks
    and those of ``task_dirs``. A task (``.unwrapped`` is its :class:`~cliport6d.task.Task`) is made
    for ``split``; a scene without tasks (``cliport6d-boxes``) ignores it.

    Unknown names raise ``KeyError`` listing what is registered.
    """
    import gymnasium as gym
    from mani_skill.utils.registration import REGISTERED_ENVS

    import cliport6d.sim.boxes_scene  # noqa: F401  (registers the scene)
    from cliport6d.task import task_names

    if name in task_names(task_dirs):  # loads the built-in task files and those of task_dirs
        return gym.make(name, split=split, **kwargs)
    if name not in REGISTERED_ENVS:
        ours = sorted(k for k, v in REGISTERED_ENVS.items() if v.cls.__module__.startswith("cliport6d"))
        raise KeyError(f"unknown task '{name}'; registered tasks and scenes: {ours}")
    return gym.make(name, **kwargs)
