"""The simulator pass: the model drives the Panda on the demos' seeds through the code evaluation
uses, recording per step which keypoint's execution failed and why and what each keypoint landed
on; the failure and landing counts; and the full mode such a run needs (the checkpoint's grid and
bins over the settings the demos were made with)."""

from __future__ import annotations

import collections
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from omegaconf import OmegaConf
from tqdm import tqdm

from cliport6d.data.labels import LabelSpec
from cliport6d.models.config import MODE_KEYS

# A keypoint "lands on" the nearest described object whose centre is this close in xy (a bowl's rim is 6 cm out).
LANDING_RADIUS_M = 0.08


def landing(task: Any, xy: np.ndarray) -> str | None:
    """The role (:meth:`cliport6d.task.Task.object_roles`) of the object nearest ``xy`` (2,) world
    metres, ``"nothing"`` when none is within :data:`LANDING_RADIUS_M`, None for a task whose
    objects are not described."""
    from cliport6d.sim.objects import actor_pose

    roles = task.object_roles()
    if not roles:
        return None
    best, best_d = "nothing", LANDING_RADIUS_M
    for role, actors in roles.items():
        for a in actors:
            d = float(np.linalg.norm(actor_pose(a).position[:2] - np.asarray(xy, np.float64)[:2]))
            if d < best_d:
                best, best_d = role, d
    return best


def diagnose_execution(model, spec: LabelSpec, mode: dict, camera: dict, task: str, split: str, seeds: Sequence[int],
                       privileged_keypoint_count: bool = False, privileged_gripper: bool = False,
                       progress: bool = True, turn_unreachable: bool = True) -> dict:
    """The model policy on ``seeds`` in the simulator, as ``scripts/eval.py`` runs it; per episode
    and step the execution's outcome, and a count of (failed keypoint index, reason)."""
    from cliport6d.policy import ModelPolicy
    from cliport6d.rollout import run_episode
    from cliport6d.sim.robot import Executor
    from cliport6d.envs import make_env

    env = make_env(task, split=split, camera=camera)
    try:
        env.reset(seed=0)
        executor = Executor(env, turn_unreachable=turn_unreachable)
        policy = ModelPolicy(model, spec, mode, privileged_keypoint_count=privileged_keypoint_count,
                             privileged_gripper=privileged_gripper)
        landed: list[list[str | None]] = []

        def act(topdown, instruction, env):  # what each keypoint lands on, before the action moves anything
            action = policy(topdown, instruction, env)
            if action is not None:
                landed.append([landing(env.unwrapped, kp.position[:2]) for kp in action])
            return action

        episodes = []
        for seed in tqdm(seeds, desc=f"execute {task} {split}", unit="episode", disable=not progress):
            landed.clear()
            res = run_episode(env, executor, spec.heightmap, act, int(seed))
            assert len(landed) == len(res.steps), "one landing record per executed action"
            steps = [{"t": t, "instruction": st.instruction, "n_keypoints": len(st.action), "ok": bool(st.execution.ok),
                      "failed_keypoint": st.execution.failed_keypoint, "reason": st.execution.reason,
                      "reward": float(st.reward), "landed": lands} for t, (st, lands) in enumerate(zip(res.steps, landed))]
            episodes.append({"seed": int(seed), "score": 100 * float(res.reward), "success": bool(res.success),
                             "stopped": res.stopped, "steps": steps})
    finally:
        env.close()
    return {"privileged": bool(policy.privileged), "episodes": episodes, "summary": summarise_execution(episodes)}


def reason_class(reason: str | None) -> str | None:
    """``"move:IK failed"`` -> ``"move"`` (the executor's stage that failed)."""
    return None if reason is None else reason.split(":")[0]


def reason_kind(reason: str | None) -> str | None:
    """The reason with its numbers replaced by ``N`` (``"approach:plan:IK Failed! Distance 0.08 is
    greater than threshold 0.001."`` -> ``"... Distance N is greater than threshold N."``), so the
    same failure counts once however far off each attempt was."""
    return None if reason is None else re.sub(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", "N", reason)


def summarise_execution(episodes: Sequence[Mapping[str, Any]]) -> dict:
    """Score / success over ``episodes`` and counts of failures by (keypoint index, reason): the
    reason with its numbers replaced (:func:`reason_kind`) and, coarser, the stage that failed
    (:func:`reason_class`); and counts of (keypoint index, role it landed on) where steps record
    ``landed``. Raw reasons stay in the per-step records."""
    fails = collections.Counter()
    classes = collections.Counter()
    for e in episodes:
        for s in e["steps"]:
            if s["reason"] is not None:
                fails[(s["failed_keypoint"], reason_kind(s["reason"]))] += 1
                classes[(s["failed_keypoint"], reason_class(s["reason"]))] += 1

    def table(c: collections.Counter, key: str) -> list[dict]:
        rows = [{"keypoint": k, key: r, "count": n} for (k, r), n in c.items()]
        return sorted(rows, key=lambda x: (-x["count"], -1 if x["keypoint"] is None else x["keypoint"], x[key]))

    lands = collections.Counter((k, role) for e in episodes for s in e["steps"]
                                for k, role in enumerate(s.get("landed") or []) if role is not None)
    scores = np.array([e["score"] for e in episodes], np.float64)
    return {
        "n_episodes": len(episodes),
        "mean_score": float(scores.mean()) if len(scores) else None,
        "success_rate": float(np.mean([e["success"] for e in episodes])) if episodes else None,
        "mean_steps": float(np.mean([len(e["steps"]) for e in episodes])) if episodes else None,
        "stopped": dict(collections.Counter(e["stopped"] for e in episodes)),
        "failures": table(fails, "reason"),
        "failure_classes": table(classes, "reason_class"),
        "landed": table(lands, "role"),
    }


def _base_mode(sixdof: bool) -> dict:
    """configs/mode/planar.yaml or sixdof.yaml as a dict (execution settings absent from a checkpoint)."""
    from cliport6d.sim.cameras import CONFIG_DIR

    return OmegaConf.to_container(OmegaConf.load(Path(CONFIG_DIR) / "mode" / f"{'sixdof' if sixdof else 'planar'}.yaml"),
                                  resolve=True)


def execution_mode(ck_mode: Mapping[str, Any], demo_mode: Mapping[str, Any] | None) -> tuple[dict, str]:
    """The full mode config: the checkpoint's grid and bins (``MODE_KEYS``) over the mode the demos
    were made with (the primitive's and executor's settings: approach, pick_depth, ...); without a
    recorded one, over configs/mode/planar|sixdof.yaml. -> (mode, where the rest came from)."""
    if demo_mode:
        base, source = dict(demo_mode), "demo files"
    else:
        base, source = _base_mode(bool(ck_mode["sixdof"])), f"configs/mode/{'sixdof' if ck_mode['sixdof'] else 'planar'}.yaml"
    base.pop("defaults", None)
    return {**base, **{k: ck_mode[k] for k in MODE_KEYS if k in ck_mode}}, source
