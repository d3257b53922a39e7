"""Behaviour every registered task must show (parametrised over the registry, so new tasks are covered),
and an action at a wrong target scoring as failure in the tasks that name one."""

from pathlib import Path

import numpy as np
import pytest

from cliport6d.colors import SEEN_COLORS, UNSEEN_COLORS, goal_colors
from cliport6d.envs import make_env
from cliport6d.geometry import HeightmapSpec
from cliport6d.rollout import oracle_act, run_episode
from cliport6d.sim.objects import actor_pose
from cliport6d.sim.robot import Executor
from cliport6d.task import episode_seed, task_names
from conftest import episodes

ALL_TASKS = task_names()
SPEC = HeightmapSpec(((-0.465, 0.255), (-0.45, 0.45), (0.0, 0.6)), 0.005625)  # sixdof spec covers both


def scene_state(env):
    u = env.unwrapped
    poses = {n: np.round(actor_pose(a).position, 6).tolist() for n, a in sorted(u.scene.actors.items())}
    return u.instruction(), u.episode_info(), poses


@pytest.mark.parametrize("name", ALL_TASKS)
def test_reset_is_deterministic(envs, name):
    env = envs(name)
    env.reset(seed=5)
    a = scene_state(env)
    env.reset(seed=6)
    b = scene_state(env)
    env.reset(seed=5)
    assert scene_state(env) == a
    assert b != a


# Seeds an oracle may use to show it solves its task: the first that succeeds is checked. An
# episode can differ between machines and between processes (physics on another CPU, the motion
# planner's random stream), and an oracle below 100% (align-rope's, 92% on 50 test seeds) can fail
# a given seed in one run and not in another; three failures in a row would be a real regression.
ORACLE_TRIES = 3


@pytest.mark.parametrize("name", ALL_TASKS)
def test_oracle_solves_and_credit_rises(envs, name):
    env = envs(name)
    ex = Executor(env)
    failed = []
    for i in range(ORACLE_TRIES):
        res = run_episode(env, ex, SPEC, oracle_act, seed=episode_seed("train", i))
        if res.success:
            break
        failed.append(f"seed {res.seed}: {res.failures}, reward {res.reward:.2f}")
    assert res.success, f"{name}: oracle failed on the first {ORACLE_TRIES} train seeds ({'; '.join(failed)})"
    rewards = [s.reward for s in res.steps]
    assert rewards[-1] == pytest.approx(1.0)
    if not env.unwrapped.reward_can_fall:  # a push or a dragged rope may undo credit; nothing else may
        assert rewards == sorted(rewards)
    assert 0.0 <= rewards[0] <= 1.0


def another(n: int, target: int) -> int:
    """The first of indices ``0..n-1`` that is not ``target``."""
    return next(i for i in range(n) if i != target)


def drop_into(u, holder: int):
    """drop-pen's action for ``holder``, in at most eight keypoints."""
    action = u.drop_action(holder)
    assert len(action) <= 8
    return action


def open_another_drawer(u) -> str:
    """Open a drawer the instruction does not name, as if it had started open, and return its name."""
    start = u.drawer_qpos()
    assert start[u.target_name] > 0.1 and sum(start.values()) == pytest.approx(start[u.target_name])
    wrong = "top" if u.target_name != "top" else "bottom"  # nothing open above it to reach past
    u.cabinet.set_qpos({wrong: 0.13})
    u.start_qpos[wrong] = 0.13
    return wrong


# Each row: the task and seed; the wrong target w (picked from the task u); the task's own action at
# it; that the action did what it was told; the credit that still earns (the grasp's partial credit
# where the task gives one).
WRONG_TARGETS = [
    pytest.param("drop-pen-color", 2, lambda u: another(len(u.holders), u.target), drop_into,
                 # a pen standing in a holder cannot be grasped top-down again
                 lambda u, w: u.pen_in(w) and u.oracle() is None, 0.4, id="pen-into-another-holder"),
    pytest.param("wipe-table-color", 1, lambda u: another(len(u.areas), u.target_area),
                 lambda u, w: u.wipe_action(*u.stroke(w)),
                 lambda u, w: u.fraction_wiped(w) >= 0.5 and u.fraction_wiped(u.target_area) == 0.0, 0.2,
                 id="wipe-another-area"),
    pytest.param("place-into-shape-sorter-shape", 0, lambda u: another(3, u.target),
                 lambda u, w: u.insert_action(w, w),  # a distractor through its own hole
                 lambda u, w: u.chamber(w) == u.cells[w], 0.0, id="sorter-another-object"),
    pytest.param("place-into-shape-sorter-shape", 0, lambda u: another(3, u.target),
                 lambda u, w: u.insert_action(u.target, w),  # the named object at another object's hole
                 lambda u, w: u.chamber(u.target) != u.cells[u.target], 0.5, id="sorter-another-hole"),
    pytest.param("pick-cube-color-seen-colors", 0, lambda u: 1,
                 lambda u, w: u.move_action(w, u.target_area),  # a distractor into the named area
                 lambda u, w: u.in_area(w, u.target_area), 0.0, id="pick-another-cube"),
    pytest.param("pick-cube-color-seen-colors", 0, lambda u: 1,
                 lambda u, w: u.move_action(u.target, w),  # the named object into the other area
                 lambda u, w: u.in_area(u.target, w), 0.5, id="pick-into-another-area"),
    pytest.param("stack-cubes-color-seen-colors", 0, lambda u: 2,
                 lambda u, w: u.stack_action(w, u.base),  # the distractor onto the goal cube
                 lambda u, w: u.stacked(w, u.base), 0.0, id="stack-another-cube"),
    pytest.param("stack-cubes-color-seen-colors", 0, lambda u: 2,
                 lambda u, w: u.stack_action(u.target, w),  # the named cube onto the distractor
                 lambda u, w: u.stacked(u.target, w), 0.5, id="stack-onto-another-cube"),
    pytest.param("open-drawer", 0, lambda u: next(n for n in u.cabinet.names if n != u.target_name),
                 lambda u, w: u.drawer_action(w, 0.15),  # wrong handle, wrong drawer
                 lambda u, w: u.drawer_qpos()[w] > 0.1 and u.drawer_qpos()[u.target_name] < 0.01, 0.0,
                 id="open-another-drawer"),
    pytest.param("close-drawer", 1, open_another_drawer, lambda u, w: u.drawer_action(w, 0.0),
                 lambda u, w: u.drawer_qpos()[w] < 0.02, 0.0, id="close-another-drawer"),
    pytest.param("packing-seen-objects-seq", 2, lambda u: u.n_pack,  # the first distractor
                 lambda u, w: u.pack_action(w), lambda u, w: u._inside(w), 0.0, id="pack-a-distractor"),
]


@pytest.mark.parametrize("name, seed, wrong, act, landed, credit", WRONG_TARGETS)
def test_a_wrong_target_scores_as_failure(envs, name, seed, wrong, act, landed, credit):
    env = envs(name)
    env.reset(seed=seed)
    u = env.unwrapped
    w = wrong(u)
    res = Executor(env).execute(act(u, w))
    assert res.ok, res.reason
    assert landed(u, w), f"the action missed its (wrong) target {w}"  # it did what it was told ...
    assert not u.success() and u.reward() == pytest.approx(credit)  # ... which earns nothing beyond its credit


def test_colour_sets_are_disjoint():
    assert not set(SEEN_COLORS) & set(UNSEEN_COLORS)
    assert goal_colors("unseen", "train") == SEEN_COLORS
    assert set(goal_colors("unseen", "test")) == set(UNSEEN_COLORS)
    assert goal_colors("seen", "test") == SEEN_COLORS


def test_seeds_are_disjoint_between_splits():
    ranges = {s: {episode_seed(s, 0), episode_seed(s, 9_999_999)} for s in ("train", "val", "test")}
    lo_hi = sorted((min(v), max(v)) for v in ranges.values())
    assert all(a[1] < b[0] for a, b in zip(lo_hi, lo_hi[1:]))
    with pytest.raises(ValueError, match="unknown split"):
        episode_seed("dev", 0)


def test_unseen_variant_uses_unseen_colours_at_test(envs):
    for u in episodes(envs("put-blocks-in-bowls-unseen-colors", "test"), 3, "test"):
        info = u.episode_info()
        assert info["pick_color"] in UNSEEN_COLORS and info["place_color"] in UNSEEN_COLORS


def test_unknown_task_names_the_registry():
    with pytest.raises(KeyError, match="put-blocks-in-bowls-seen-colors"):
        make_env("no-such-task")


def test_object_roles_tell_what_a_keypoint_lands_on(envs):
    """The oracle's pick lands on a block to move and its place on a goal bowl; a keypoint at a
    distractor lands on that distractor; one far from every object on nothing."""
    from cliport6d.diagnose import landing

    env = envs("put-blocks-in-bowls-seen-colors")
    for u in episodes(env, 20):  # one with both distractor kinds
        roles = u.object_roles()
        if roles["distractor block"] and roles["distractor bowl"]:
            break
    else:
        pytest.fail("no seed in 0-19 has both a distractor block and a distractor bowl")
    described = [a.name for v in roles.values() for a in v]
    assert len(described) == len(set(described)) == len(u.blocks) + len(u.bowls) + len(u.distractors)
    action = u.oracle()
    assert landing(u, action.keypoints[0].position[:2]) == "block to move"
    assert landing(u, action.keypoints[-1].position[:2]) == "goal bowl"
    for role in ("distractor block", "distractor bowl"):
        assert landing(u, actor_pose(roles[role][0]).position[:2]) == role
    assert landing(u, np.array([5.0, 5.0])) == "nothing"
    # Once the block is in a bowl, a keypoint there is at that bowl, not at a block to move.
    block = min(u.blocks, key=lambda b: np.linalg.norm(actor_pose(b).position[:2] - action.keypoints[0].position[:2]))
    assert Executor(env).execute(action).ok and u._placed()[u.blocks.index(block)]
    assert block not in u.object_roles()["block to move"]
    assert landing(u, actor_pose(block).position[:2]) == "goal bowl"
    assert landing(envs("packing-shapes").unwrapped, np.zeros(2)) is None  # objects not described
    env = envs("stack-block-pyramid-seq-seen-colors")
    env.reset(seed=0)
    u = env.unwrapped
    action = u.oracle()
    assert landing(u, action.keypoints[0].position[:2]) == "block to place"
    assert landing(u, action.keypoints[-1].position[:2]) == "stand"  # the first block goes on the stand


def test_vlmbench_group_holds_every_sixdof_task():
    import inspect

    from cliport6d.task import TASKS_DIR, _REGISTRY, expand_tasks

    sixdof = {n for n in ALL_TASKS if (TASKS_DIR / "sixdof") in Path(inspect.getfile(_REGISTRY[n]["cls"])).parents}
    group = expand_tasks("vlmbench")
    assert len(group) == len(set(group)) and set(group) == sixdof and len(sixdof) >= 32
