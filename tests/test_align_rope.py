"""align-rope: the rope holds together, the reward is read back from the simulator, a wrong action
earns no success, resets are deterministic. (tests/test_tasks.py runs one oracle episode.)"""

import sys

import numpy as np
import pytest

from cliport6d.actions import pick_place
from cliport6d.geometry import HeightmapSpec
from cliport6d.rollout import oracle_act, run_episode
from cliport6d.sim.rope import BEAD_SPACING, BEND_LIMIT, ROPE_BEADS
from cliport6d.task import episode_seed
from conftest import episodes

TASK = "align-rope"
SPEC = HeightmapSpec(((-0.365, 0.135), (-0.5, 0.5), (0.0, 0.3)), 0.003125)  # configs/mode/planar.yaml


def task_module(env):
    return sys.modules[type(env.unwrapped).__module__]


def line_heading(u) -> float:
    d = u.line[1] - u.line[0]
    return float(np.arctan2(d[1], d[0]))


def spacings(u) -> np.ndarray:
    return np.linalg.norm(np.diff(u.rope.positions(), axis=0), axis=1)


def test_rope_lies_where_it_was_laid_and_settles(envs):
    env = envs(TASK)
    env.reset(seed=3)
    u = env.unwrapped
    before = u.rope.positions()
    for _ in range(20):  # one second with the arm at home
        env.step(np.hstack([u.agent.robot.get_qpos()[0, :7].numpy(), 1.0]))
    assert np.abs(u.rope.positions() - before).max() < 1e-3
    assert np.allclose(u.rope.positions()[:, 2], u.rope.radius, atol=1e-3)


def test_reward_is_read_back_from_the_simulator(envs):
    env = envs(TASK)
    env.reset(seed=1)
    u = env.unwrapped
    h = line_heading(u)
    first = u.targets[0]
    u.rope.lay_flat(first, np.full(ROPE_BEADS, h))
    assert np.abs(u.rope.positions()[:, :2] - u.targets).max() < 1e-4
    assert u.reward() == 1.0 and u.success() and u.oracle() is None
    # either end may go to either corner (Ravens' matches)
    u.rope.lay_flat(u.targets[-1], np.full(ROPE_BEADS, h + np.pi))
    assert u.reward() == 1.0
    # half the rope on the line, the rest turned off it by 80 deg at one joint: the first bead past
    # the turn is s sin 40 = 0.8 cm from its point (inside 2 cm), the next 1.5 s 2 sin 40 = 2.4 cm
    # and farther: 11 of 20 (the other direction matches 2)
    half = ROPE_BEADS // 2
    u.rope.lay_flat(first, np.r_[np.full(half, h), np.full(ROPE_BEADS - half, h + np.deg2rad(80))])
    assert u.reward() == pytest.approx((half + 1) / ROPE_BEADS)
    assert not u.success()
    # the rope 5 cm beside the line: nothing
    off = first + 0.05 * np.array([-np.sin(h), np.cos(h)])
    u.rope.lay_flat(off, np.full(ROPE_BEADS, h))
    assert u.reward() == 0.0


def test_placing_a_bead_off_the_line_is_no_success(envs, task_runs):
    env, ex = task_runs(TASK)
    env.reset(seed=2)
    u = env.unwrapped
    h = line_heading(u)
    u.rope.lay_flat(u.targets[0], np.full(ROPE_BEADS, h))
    assert u.success()
    # drag the middle bead 8 cm off the line, across it
    k = ROPE_BEADS // 2
    bead = u.rope.positions()[k]
    away = bead[:2] + 0.08 * np.array([-np.sin(h), np.cos(h)])
    mod = task_module(env)
    action = pick_place([bead[0], bead[1], mod.GRASP_MIN_Z], [away[0], away[1], mod.GRASP_MIN_Z + 0.005],
                        pick_yaw=mod.half_turn(h), place_yaw=mod.half_turn(h), approach=mod.LIFT)
    res = ex.execute(action)
    assert res.ok, res.reason
    assert np.linalg.norm(u.rope.positions()[k, :2] - away) < 0.02  # the bead went where it was put
    assert u.reward() < 0.8 and not u.success()


def test_the_rope_holds_together_when_the_oracle_drags_it(task_runs):
    env, ex = task_runs(TASK)
    res = run_episode(env, ex, SPEC, oracle_act, seed=episode_seed("test", 0))
    u = env.unwrapped
    s = spacings(u)
    assert res.success, (res.failures, res.reward)
    # locked joints: no neighbour pair drifts apart; a bend at most BEND_LIMIT brings them closer
    assert s.max() < BEAD_SPACING * 1.02
    assert s.min() > BEAD_SPACING * np.cos(BEND_LIMIT / 2) * 0.98


def test_reset_is_deterministic_and_seeds_differ(envs):
    env = envs(TASK)
    u = env.unwrapped
    env.reset(seed=11)
    a = (u.instruction(), u.episode_info(), u.rope.positions().round(6).tolist())
    env.reset(seed=12)
    b = (u.instruction(), u.episode_info(), u.rope.positions().round(6).tolist())
    env.reset(seed=11)
    assert (u.instruction(), u.episode_info(), u.rope.positions().round(6).tolist()) == a
    assert b[2] != a[2] and b[1] != a[1]


def test_the_outline_leaves_the_goal_side_open(envs):
    env = envs(TASK)
    mod = task_module(env)
    seen = set()
    for u in episodes(env, 12):
        assert u.instruction() == f"align the rope from {u.episode_info()['direction']}"
        seen.add(u.episode_info()["direction"])
        assert len(u.markers) == 3
        mid = u.line.mean(axis=0)
        marker_xy = [m.pose.p[0, :2].numpy() for m in u.markers]
        # the goal side's midpoint is a side's length from the far side, half of it from the others
        assert min(np.linalg.norm(p - mid) for p in marker_xy) > mod.SIDE / 2 - 1e-3
        assert np.linalg.norm(u.line[1] - u.line[0]) == pytest.approx(mod.SIDE)
        assert u.rope.beads[0] in u.object_roles()["rope"]
    assert len(seen) >= 3


def test_a_models_pick_and_place_lifts_the_rope_as_the_oracle_does(envs):
    """Planar decoding takes the task's primitive heights: a 2 cm lift and a release just above the
    table (the mode's 10 cm lift would hang half the rope off the bead)."""
    from cliport6d.data.labels import LabelSpec
    from cliport6d.policy import PlanarPrimitive

    env = envs(TASK)
    env.reset(seed=1)
    spec = LabelSpec(SPEC, 36, 1, 2, False)
    height = np.zeros(SPEC.shape, np.float32)
    action = PlanarPrimitive().for_task(env).keypoints(np.array([[100, 60], [150, 90]]), np.zeros(2), height, spec)
    oracle = env.unwrapped.oracle()
    assert [kp.approach for kp in action] == [kp.approach for kp in oracle] == [0.02, 0.02]
    assert action[1].position[2] == pytest.approx(oracle[1].position[2])
    assert PlanarPrimitive().keypoints(np.array([[100, 60], [150, 90]]), np.zeros(2), height, spec)[0].approach == spec.approach


def test_the_oracle_tries_elsewhere_after_a_grasp_that_left_the_rope_as_it_lay(envs):
    """An empty grasp leaves the bead off its point; the oracle must not ask for the same grasp again."""
    env = envs(TASK)
    env.reset(seed=1)
    u = env.unwrapped
    first = u.oracle()
    assert [kp.position.tolist() for kp in u.oracle()] == [kp.position.tolist() for kp in first]  # no step: same answer
    aimed = int(np.argmin(np.linalg.norm(u.rope.positions()[:, :2] - first[0].position[:2], axis=1)))
    hold = np.hstack([u.agent.robot.get_qpos()[0, :7].numpy(), 1.0])
    env.step(hold)  # a step in which the rope did not move: the grasp came up empty
    second = u.oracle()
    assert u.missed[aimed] == 1 and u.missed.sum() == 1
    assert not np.allclose(second[0].position, first[0].position, atol=1e-3)
    for _ in range(3):  # each empty step counts one more miss
        env.step(hold)
        u.oracle()
    assert u.missed.sum() == 4
    env.reset(seed=1)
    assert u.missed.sum() == 0 and np.allclose(u.oracle()[0].position, first[0].position)
