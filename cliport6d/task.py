"""Task base class, seed splits, the partial credit for lifting tasks share, and the registry /
loader of task files.

A task is a ManiSkill3 env (a :class:`~cliport6d.sim.scene.TabletopEnv`) registered by name with
:func:`register_task`. It adds what CLIPort-style learning needs: the instruction for the current
step, a scripted ``oracle`` that reads privileged simulator state, a ``reward`` with partial credit
in [0, 1] (each completed sub-goal adds its share, as in Ravens), ``max_steps`` and ``success``.

Task files live in the top-level ``tasks/`` folder (``tasks/planar``, ``tasks/sixdof``); users add
their own in any folder named in config (``task_dirs``), without touching the package.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import inspect
import json
import sys
from pathlib import Path
from types import MappingProxyType
from typing import Iterable, Mapping, Sequence

import torch

from cliport6d.actions import KeypointSequence
from cliport6d.paths import CONFIG_DIR, TASKS_DIR
from cliport6d.sim.objects import actor_pose
from cliport6d.sim.scene import TabletopEnv


# ---- seeds: disjoint per split -------------------------------------------------------------------
# Episode i of a split uses seed SPLIT_SEED_OFFSET[split] + i; ranges never overlap for i < 10^7.
SPLITS = ("train", "val", "test")
SPLIT_SEED_OFFSET = {"train": 0, "val": 10_000_000, "test": 20_000_000}


def episode_seed(split: str, index: int) -> int:
    if split not in SPLIT_SEED_OFFSET:
        raise ValueError(f"unknown split '{split}'; expected one of {SPLITS}")
    if not 0 <= index < 10_000_000:
        raise ValueError(f"episode index {index} outside [0, 10^7)")
    return SPLIT_SEED_OFFSET[split] + index


# ---- the base class --------------------------------------------------------------------------------
class Task(TabletopEnv):
    """Base of every cliport6d task.

    Subclasses set ``max_steps``, build their objects in ``_load_objects`` / ``_initialize_objects``
    with ``rng`` (so a seed fixes the episode), and implement ``instruction``, ``oracle`` and
    ``reward``. ``evaluate`` reports ``reward`` and ``success`` (reward >= 1 - 1e-6).

    Args:
        split: ``train`` / ``val`` / ``test`` (chooses colour and shape sets).
        variant: colour (or shape) variant, e.g. ``seen`` or ``unseen``; set by the registered name.
    """

    max_steps: int = 10
    variant_default: str = "seen"
    lang_style: str = "goal"  # CLIPort's "goal" (one instruction per episode) or "step"
    # The planar primitive a policy's two (cell, yaw) predictions become (``cliport6d.policy``):
    # "pick_place" (CLIPort's default) or "push" (a sweep of the closed fingers, as CLIPort's
    # sweeping tasks use); demo labels store only the cells, so decoding needs the task's word.
    primitive: str = "pick_place"
    # Heights of that primitive the task's objects need instead of the mode's
    # (``PlanarPrimitive`` fields: ``approach``, ``place_clearance``, ``pick_depth``; a rope is
    # lifted only 2 cm, as CLIPort's rope primitive does). Empty: the mode's.
    primitive_heights: Mapping[str, float] = MappingProxyType({})
    # Whether an expert step may lower the reward (a push can knock a block back out of a zone, a
    # dragged bead pull its neighbours off their points);
    # where it cannot, the oracle's per-step rewards must never fall (tests/test_tasks.py).
    reward_can_fall: bool = False

    def __init__(self, *args, split: str = "train", variant: str | None = None, **kwargs):
        if split not in SPLITS:
            raise ValueError(f"unknown split '{split}'; expected one of {SPLITS}")
        self.split = split
        self.variant = variant or self.variant_default
        kwargs.setdefault("control_mode", "pd_joint_pos")
        super().__init__(*args, **kwargs)

    # ---- what a task provides ---------------------------------------------------------------------
    def instruction(self) -> str:
        raise NotImplementedError

    def oracle(self) -> KeypointSequence | None:
        """The next action from privileged state, or None when nothing is left to do."""
        raise NotImplementedError

    def reward(self) -> float:
        """Partial credit in [0, 1] from the current simulator state."""
        raise NotImplementedError

    def object_roles(self) -> dict[str, list]:
        """This episode's actors by the part they play (``{"block to move": [...], "distractor
        block": [...]}``), for telling what a policy's keypoints land on (``scripts/diagnose.py
        execute=true``). Empty: the task does not describe its objects."""
        return {}

    # ---- shared ------------------------------------------------------------------------------------
    def success(self) -> bool:
        return self.reward() >= 1 - 1e-6

    def observe_progress(self) -> None:
        """Called on every evaluation (each simulator step): latch what partial credit keeps for the
        rest of the episode once it has happened (a grasp, a lift). Nothing by default."""

    def evaluate(self) -> dict:
        if not hasattr(self, "episode"):  # before the first episode is built
            return {}
        self.observe_progress()
        # ManiSkill's step() expects batched tensors here.
        r = self.reward()
        return {"reward": torch.tensor([r]), "success": torch.tensor([r >= 1 - 1e-6])}

    def episode_info(self) -> dict:
        """A JSON-able summary of the episode's sampled set-up (for metadata and tests)."""
        return dict(getattr(self, "episode", {}))


class LiftCredit:
    """Partial credit for lifting, mixed in before :class:`Task`: ``self._lifted`` latches, for the
    rest of the episode, once the gripper holds ``lift_actor()`` (default: the object to move,
    ``self.objects[self.target]``) ``lift_height`` metres above where it started (read from the
    simulator on every step)."""

    lift_height = 0.03

    def lift_actor(self):
        return self.objects[self.target]

    def _initialize_objects(self, rng, options):
        self._start_z = float(actor_pose(self.lift_actor()).position[2])
        self._lifted = False

    def observe_progress(self) -> None:
        if getattr(self, "_lifted", True):
            return
        obj = self.lift_actor()
        if actor_pose(obj).position[2] >= self._start_z + self.lift_height:
            self._lifted = bool(self.agent.is_grasping(obj, min_force=0.2, max_angle=180)[0])


# ---- registry ----------------------------------------------------------------------------------------
_REGISTRY: dict[str, dict] = {}


def register_task(name: str, max_episode_steps: int = 100000, **defaults):
    """Class decorator: register a Task under ``name`` (also as a ManiSkill env), with default kwargs
    (e.g. ``variant="unseen"``). May be stacked to register several variants of one class."""
    from mani_skill.utils.registration import register_env

    def wrap(cls):
        if name in _REGISTRY and _REGISTRY[name]["cls"].__qualname__ != cls.__qualname__:
            raise ValueError(f"task name '{name}' is already registered by {_REGISTRY[name]['cls']}")
        _REGISTRY[name] = {"cls": cls, "defaults": dict(defaults)}
        register_env(name, max_episode_steps=max_episode_steps, **defaults)(cls)
        return cls

    return wrap


_LOADED_DIRS: set[Path] = set()


def load_task_files(dirs: Iterable[str | Path] = ()) -> None:
    """Import every ``*.py`` under the built-in ``tasks/`` folder and any extra ``dirs``."""
    for d in [TASKS_DIR, *map(Path, dirs)]:
        d = d.resolve()
        if d in _LOADED_DIRS:
            continue
        if not d.is_dir():
            raise FileNotFoundError(f"task folder {d} does not exist (from config 'task_dirs')")
        for f in sorted(d.rglob("*.py")):
            if f.name.startswith("_"):
                continue
            mod = "cliport6d_tasks." + "_".join(f.relative_to(d).with_suffix("").parts) + f"_{abs(hash(str(d))) % 10**6}"
            spec = importlib.util.spec_from_file_location(mod, f)
            module = importlib.util.module_from_spec(spec)
            sys.modules[mod] = module
            spec.loader.exec_module(module)
        _LOADED_DIRS.add(d)


def task_names(dirs: Sequence[str | Path] = ()) -> list[str]:
    load_task_files(dirs)
    return sorted(_REGISTRY)


def task_source(name: str, task_dirs: Sequence[str | Path] = ()) -> str:
    """A digest of the code that defines task ``name``: the files, in the task folders, of its class
    and of the classes it inherits from, and its registered defaults (e.g. the variant).

    Demos record it (:func:`cliport6d.data.episodes.write_episode`) so that episodes made before a
    task's scene or oracle changed are not reused as if they were current. The files are compared
    as syntax trees: comments and formatting do not change the digest; code and docstrings do.
    -> 16 hex digits."""
    load_task_files(task_dirs)
    if name not in _REGISTRY:
        raise KeyError(f"unknown task '{name}'")
    entry = _REGISTRY[name]
    files = set()
    for cls in entry["cls"].__mro__:
        try:
            f = Path(inspect.getsourcefile(cls)).resolve()
        except TypeError:  # a builtin
            continue
        if any(f.is_relative_to(d) for d in _LOADED_DIRS):
            files.add(f)
    return code_digest(sorted(files), entry["defaults"])


def code_digest(files: Sequence[Path], extra: Mapping) -> str:
    """sha256 of Python ``files`` as syntax trees (comments and layout do not count) and of the
    JSON of ``extra`` -> its first 16 hex digits."""
    h = hashlib.sha256(json.dumps(extra, sort_keys=True, default=str).encode())
    for f in files:
        h.update(ast.dump(ast.parse(Path(f).read_text(), str(f))).encode())
    return h.hexdigest()[:16]


TASK_GROUPS_FILE = CONFIG_DIR / "task_groups.yaml"


def expand_tasks(task: str | Sequence[str], task_dirs: Sequence[str | Path] = ()) -> list[str]:
    """A task name, a list of names, or a group name from ``configs/task_groups.yaml`` -> names.

    Every name is checked against the registry (``KeyError`` listing the known tasks and groups).
    """
    from omegaconf import OmegaConf

    groups = OmegaConf.to_container(OmegaConf.load(TASK_GROUPS_FILE)) if TASK_GROUPS_FILE.is_file() else {}
    names = [task] if isinstance(task, str) else list(task)
    out: list[str] = []
    for n in names:
        out.extend(groups[n] if n in groups else [n])
    known = task_names(task_dirs)
    unknown = [n for n in out if n not in known]
    if unknown:
        raise KeyError(f"unknown task(s) {unknown}; registered tasks: {known}; groups: {sorted(groups)}")
    return out
