"""Make any cliport6d environment by its registered name."""

from __future__ import annotations

from typing import Any


def make_env(name: str, **kwargs: Any):
    """``gym.make`` for cliport6d envs: registers the built-in scenes and tasks first.

    Unknown names raise ``KeyError`` listing what is registered.
    """
    import gymnasium as gym
    from mani_skill.utils.registration import REGISTERED_ENVS

    import cliport6d.sim.boxes_scene  # noqa: F401
    from cliport6d.task import load_task_files

    load_task_files()
    if name not in REGISTERED_ENVS:
        ours = sorted(k for k, v in REGISTERED_ENVS.items() if v.cls.__module__.startswith("cliport6d"))
        raise KeyError(f"unknown task or scene '{name}'; registered: {ours}")
    return gym.make(name, **kwargs)
