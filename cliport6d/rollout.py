"""One episode loop for demonstrations and evaluation: capture -> fuse -> act -> execute -> reward."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

from cliport6d.actions import KeypointSequence
from cliport6d.geometry import HeightmapSpec
from cliport6d.perception import TopDown, fuse_views
from cliport6d.sim.cameras import Observation
from cliport6d.sim.robot import ExecutionResult, Executor, reseed_planner

# act(topdown, instruction, env) -> the next action, or None to stop the episode.
ActFn = Callable[[TopDown, str, object], Optional[KeypointSequence]]


@dataclass
class StepRecord:
    """One decision: what was seen, said and done, and the reward after it."""

    topdown: TopDown
    instruction: str
    action: KeypointSequence
    execution: ExecutionResult
    reward: float
    observation: Observation | None = None


@dataclass
class EpisodeResult:
    seed: int
    steps: list[StepRecord] = field(default_factory=list)
    reward: float = 0.0
    success: bool = False
    stopped: str = "max_steps"  # max_steps | success | policy_stop

    @property
    def failures(self) -> list[str]:
        return [s.execution.reason for s in self.steps if s.execution.reason]


def observe(env, spec: HeightmapSpec) -> tuple[Observation, TopDown]:
    """Capture all cameras and fuse them onto ``spec`` (robot pixels excluded)."""
    u = env.unwrapped
    obs = u.capture()
    return obs, fuse_views(obs.views.values(), spec, u.robot_segmentation_ids())


def oracle_act(topdown: TopDown, instruction: str, env) -> KeypointSequence | None:
    """The task's scripted expert (privileged state; ignores the observation)."""
    return env.unwrapped.oracle()


def run_episode(env, executor: Executor, spec: HeightmapSpec, act: ActFn, seed: int,
                keep_observations: bool = False, max_steps: int | None = None) -> EpisodeResult:
    """Reset to ``seed`` and run until success, ``act`` returns None, or the task's ``max_steps``."""
    env.reset(seed=seed)
    reseed_planner(seed)
    task = env.unwrapped
    result = EpisodeResult(seed=seed)
    limit = task.max_steps if max_steps is None else max_steps
    for _ in range(limit):
        obs, td = observe(env, spec)
        instruction = task.instruction()
        action = act(td, instruction, env)
        if action is None:
            result.stopped = "policy_stop"
            break
        ex = executor.execute(action)
        r = task.reward()
        result.steps.append(StepRecord(td, instruction, action, ex, r, obs if keep_observations else None))
        if task.success():
            result.stopped = "success"
            break
    result.reward = task.reward()
    result.success = task.success()
    return result
