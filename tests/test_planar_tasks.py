"""The CLIPort planar task families beyond put-blocks-in-bowls: splits, language, partial credit,
and that a wrong action earns nothing. (tests/test_tasks.py already runs one oracle episode of every
registered task; here sub-goals are reached by moving objects directly, and only the wrong actions
go through the executor.)"""

import re
import sys

import numpy as np
import pytest
import sapien

from cliport6d.actions import pick_place
from cliport6d.colors import UNSEEN_COLORS
from cliport6d.sim.gripper import MAX_GRASP_WIDTH, finger_clearance
from cliport6d.sim.objects import actor_pose
from cliport6d.sim.robot import Executor
from cliport6d.sim.shapes import HELD_OUT_SHAPES, SHAPE_NAMES, TRAIN_SHAPES, make_shape, rot2, shape_set
from cliport6d.task import episode_seed
from conftest import color_of, episodes, teleport

PYRAMID = "stack-block-pyramid-seq-seen-colors"
HANOI = "towers-of-hanoi-seq-seen-colors"
BOXES = "packing-box-pairs-seen-colors"
SHAPES = "packing-shapes"
KITS = "assembling-kits-seq-seen-colors"
FAMILIES = [PYRAMID, HANOI, BOXES, SHAPES, KITS]


@pytest.fixture(scope="module")
def executor(envs):
    """One executor per env (it keeps the planner for that env's robot)."""
    made = {}

    def get(env):
        if id(env) not in made:
            made[id(env)] = Executor(env)
        return made[id(env)]

    return get


def module_of(env):
    return sys.modules[type(env.unwrapped).__module__]


# ---- shapes and splits -------------------------------------------------------------------------------
def test_shape_sets_are_disjoint_and_cover_the_names():
    assert not set(TRAIN_SHAPES) & set(HELD_OUT_SHAPES)
    assert set(TRAIN_SHAPES) | set(HELD_OUT_SHAPES) == set(SHAPE_NAMES)
    assert len(SHAPE_NAMES) == len(set(SHAPE_NAMES)) == 20
    assert shape_set("train") == TRAIN_SHAPES and shape_set("val") == shape_set("test") == HELD_OUT_SHAPES


@pytest.mark.parametrize("name", SHAPE_NAMES)
def test_every_shape_is_graspable_top_down(name):
    s = make_shape(name)
    assert s.height >= 0.02
    assert s.grasp.width <= MAX_GRASP_WIDTH <= 0.06
    assert set(s.grasp.contacts) & {"flat", "pair"}, s.grasp.contacts
    # the grasp lies on the shape, near its middle
    assert np.linalg.norm(s.grasp.xy) < 0.02 and s.radius < 0.04


@pytest.mark.parametrize("name, splits", [(SHAPES, ("train", "val", "test")), (KITS, ("train", "test"))])
def test_shape_tasks_respect_the_split(envs, name, splits):
    for split in splits:
        allowed = TRAIN_SHAPES if split == "train" else HELD_OUT_SHAPES
        for u in episodes(envs(name, split), 2, split):
            shapes = u.episode_info()["shapes"]
            assert set(shapes) <= set(allowed), (split, shapes)
            assert any(s in u.instruction() for s in shapes)


def test_unseen_colour_variants_use_unseen_colours_at_test(envs):
    for name, pattern in (("towers-of-hanoi-seq-unseen-colors", r"move the (\w+) ring"),
                          ("packing-box-pairs-unseen-colors", r"pack all the (\w+) and (\w+) blocks")):
        for split, allowed in (("test", UNSEEN_COLORS),):  # train draws seen colours (tests/test_tasks.py)
            env = envs(name, split)
            env.reset(seed=episode_seed(split, 0))
            named = re.match(pattern, env.unwrapped.instruction()).groups()
            assert set(named) <= set(allowed), (name, split, named)


# ---- the instruction names objects that exist ----------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1])
def test_instructions_name_objects_in_the_scene(envs, seed):
    env = envs(PYRAMID)
    env.reset(seed=seed)
    u = env.unwrapped
    m = re.fullmatch(r"put the (\w+) block on the (lightest|middle|darkest) brown block", u.instruction())
    assert m and m.group(1) == color_of(u.blocks[0])
    assert sorted(color_of(b) for b in u.blocks) == sorted(u.episode["colors"]) and len(set(u.episode["colors"])) == 6
    for goal in u.lang_goals[3:]:  # upper rows name two blocks of the row below
        for c in re.fullmatch(r"put the \w+ block on the (\w+) and (\w+) blocks", goal).groups():
            assert c in u.episode["colors"]

    env = envs(HANOI)
    env.reset(seed=seed)
    u = env.unwrapped
    m = re.fullmatch(r"move the (\w+) ring to the (lighter brown side|middle of the stand|darker brown side)", u.instruction())
    assert m and m.group(1) in [color_of(r) for r in u.rings]

    env = envs(BOXES)
    env.reset(seed=seed)
    u = env.unwrapped
    m = re.fullmatch(r"pack all the (\w+) and (\w+) blocks into the brown box", u.instruction())
    targets = {color_of(b) for b in u.boxes}
    assert m and set(m.groups()) == targets  # both named colours are present, and only they are goals
    assert not targets & {color_of(b) for b in u.distractors}

    env = envs(SHAPES)
    env.reset(seed=seed)
    u = env.unwrapped
    m = re.fullmatch(r"pack the (.+) in the brown box", u.instruction())
    assert m and m.group(1) == u.names[0]
    assert len(u.objects[0]._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).collision_shapes) \
        == len(make_shape(u.names[0]).parts)

    env = envs(KITS)
    env.reset(seed=seed)
    u = env.unwrapped
    m = re.fullmatch(r"put the (\w+) (.+) in the (?:(top|bottom|left|right|middle) )?(.+) hole", u.instruction())
    i = u.order[0]
    assert m and m.group(1) == color_of(u.objects[i]) and m.group(2) == m.group(4) == u.names[i]
    # a repeated shape's holes get distinct words, so each instruction picks one hole
    for name in set(u.names):
        words = [w for w, n in zip(u.words, u.names) if n == name]
        assert len(words) == len(set(words))


# ---- partial credit (objects moved straight to their goals) ---------------------------------------------
def test_pyramid_credit_rises_one_sixth_per_block_in_order(envs):
    env = envs(PYRAMID)
    env.reset(seed=3)
    u = env.unwrapped
    assert u.reward() == 0.0
    start = actor_pose(u.blocks[3])
    teleport(u.blocks[3], u.targets[3], u.stand_yaw)  # a middle-row block first: out of order, no credit
    assert u.reward() == 0.0
    teleport(u.blocks[3], start.position, start.euler[2])
    for k in (0, 1, 2, 3, 4, 5):
        teleport(u.blocks[k], u.targets[k], u.stand_yaw + np.pi / 2)
        assert u.reward() == pytest.approx((k + 1) / 6)
    assert u.success() and u.oracle() is None and u.instruction() == "done stacking block pyramid."
    teleport(u.blocks[1], u.targets[1] + [0.03, 0, 0], u.stand_yaw)  # 3 cm off its slot
    assert u.reward() == pytest.approx(1 / 6)


def test_hanoi_credit_follows_the_solution_path(envs):
    env = envs(HANOI)
    env.reset(seed=3)
    u = env.unwrapped
    mod = module_of(env)

    def arrange(state):
        for rod in range(3):
            on = sorted((d for d in range(3) if state[d] == rod), reverse=True)  # largest at the bottom
            for level, d in enumerate(on):
                teleport(u.rings[d], [*u.pegs[rod][:2], mod.STAND_TOP + level * mod.RING_HEIGHT])

    assert u.reward() == 0.0
    arrange((1, 0, 0))  # the smallest ring to the middle: a legal move, but off the solution's path
    assert u.reward() == 0.0 and u.instruction() == u.lang_goals[0]
    arrange((0, 0, 0))
    for k, state in enumerate(u.states[1:], start=1):
        arrange(state)
        assert u.reward() == pytest.approx(k / 7)
    assert u.success() and u.instruction() == "solved towers of hanoi."
    assert len(mod.hanoi_moves(3)) == 7 and mod.first_move((0, 0, 0), (2, 2, 2)) == (0, 2)


def test_box_pairs_credit_is_the_fraction_packed(envs):
    env = envs(BOXES)
    env.reset(seed=4)
    u = env.unwrapped
    n = len(u.boxes)
    assert u.reward() == 0.0
    for k in range(n):
        teleport(u.boxes[k], [*u.slots[k], 0.004 + u.sizes[k][2] / 2], u.container_yaw)
        assert u.reward() == pytest.approx((k + 1) / n)
    # stacked on top of another box is not packed
    teleport(u.boxes[0], [*u.slots[1], 0.004 + u.sizes[1][2] + u.sizes[0][2] / 2], u.container_yaw)
    assert u.reward() == pytest.approx((n - 1) / n)


def test_kits_credit_needs_the_right_hole_and_yaw(envs):
    env = envs(KITS)
    env.reset(seed=5)
    u = env.unwrapped
    mod = module_of(env)
    first, second = u.order[0], u.order[1]
    teleport(u.objects[second], [*u.holes[second], mod.BOARD_TOP], u.hole_yaws[second])  # out of order
    assert u.reward() == 0.0
    if u.specs[first].symmetry > np.deg2rad(60):  # a turn of 45 degrees is wrong for this shape
        teleport(u.objects[first], [*u.holes[first], mod.BOARD_TOP], u.hole_yaws[first] + np.pi / 4)
        assert u.reward() == 0.0
    teleport(u.objects[first], [*u.holes[first], mod.BOARD_TOP], u.hole_yaws[first])
    assert u.reward() == pytest.approx(2 / 5)  # the step done early counts once its turn comes
    for k, i in enumerate(u.order[2:], start=2):
        teleport(u.objects[i], [*u.holes[i], mod.BOARD_TOP], u.hole_yaws[i])
        assert u.reward() == pytest.approx((k + 1) / 5)
    assert u.success()


# ---- a wrong action earns nothing ------------------------------------------------------------------------
def _free_spot(u, avoid, r=0.07):
    """A table point at least ``r`` from every xy in ``avoid``, inside the workspace."""
    for x in np.linspace(-0.3, 0.05, 15):
        for y in np.linspace(-0.27, 0.27, 25):
            if all(np.linalg.norm(np.array([x, y]) - np.asarray(a)[:2]) > r for a in avoid):
                return np.array([x, y])
    raise AssertionError("no free spot")


def test_wrong_actions_do_not_raise_the_reward(envs, executor):
    # pyramid: the named block set down on the table instead of the stand
    env = envs(PYRAMID)
    env.reset(seed=2)
    u = env.unwrapped
    good = u.oracle()
    spot = _free_spot(u, [actor_pose(b).position for b in u.blocks] + list(u.targets))
    instr = u.instruction()
    wrong = pick_place(good[0].position, [*spot, good[1].position[2]], good[0].euler[2], good[1].euler[2])
    executor(env).execute(wrong)
    assert u.reward() == 0.0 and not u.success() and u.instruction() == instr

    # hanoi: the named ring to the wrong peg
    env = envs(HANOI)
    env.reset(seed=2)
    u = env.unwrapped
    good = u.oracle()
    target = int(np.argmin([np.linalg.norm(good[1].position[:2] - p[:2]) for p in u.pegs]))
    wrong_peg = u.pegs[3 - target]  # the solution sends it to peg 2 first; this is peg 1
    executor(env).execute(pick_place(good[0].position, [*wrong_peg[:2], good[1].position[2]], good[0].euler[2],
                                     good[1].euler[2]))
    assert u.rods()[0] == 3 - target  # the ring did move, to the wrong peg
    assert u.reward() == 0.0 and not u.success()

    # packing-box-pairs: a distractor packed instead of a named box
    env = envs(BOXES)
    env.reset(seed=2)
    u = env.unwrapped
    good = u.oracle()
    d, h = actor_pose(u.distractors[0]), u.d_sizes[0][2]
    centre = [*u.container_pose.position[:2], 0.004 + h - 0.012 + 0.005]  # the box is still empty
    executor(env).execute(pick_place(d.position + [0, 0, h / 2 - 0.012], centre, d.euler[2] - np.pi / 2,
                                     good[1].euler[2]))
    assert u._inside(u.distractors[0], 0.05)
    assert u.reward() == 0.0 and not u.success()

    # packing-shapes: another shape packed instead of the named one
    env = envs(SHAPES)
    env.reset(seed=2)
    u = env.unwrapped
    def grasp_of(k):
        pose, spec = actor_pose(u.objects[k]), u.specs[k]
        xy = pose.position[:2] + rot2(pose.euler[2]) @ spec.grasp.xy
        return xy, pose.euler[2] + spec.grasp.yaw

    def clearance(k):
        xy, yaw = grasp_of(k)
        return finger_clearance(xy, yaw, [(actor_pose(o).position, s.radius) for j, (o, s) in
                                          enumerate(zip(u.objects, u.specs)) if j != k])

    k = max(range(1, 5), key=clearance)  # the distractor easiest to pick
    (xy, yaw), good = grasp_of(k), u.oracle()
    executor(env).execute(pick_place([*xy, u.specs[k].height - 0.003], good[1].position, yaw, yaw))
    assert u._inside(k) and u.reward() == 0.0 and not u.success()

    # assembling-kits: the named shape put into another hole
    env = envs(KITS)
    env.reset(seed=2)
    u = env.unwrapped
    i = u.order[0]
    good = u.oracle()
    j = next(j for j in range(5) if u.names[j] != u.names[i])
    shift = u.holes[j] - u.holes[i]
    executor(env).execute(pick_place(good[0].position, good[1].position + [*shift, 0], good[0].euler[2],
                                     good[1].euler[2]))
    p = actor_pose(u.objects[i]).position
    assert np.linalg.norm(p[:2] - u.holes[j]) < 0.03  # it went to the wrong hole
    assert u.reward() == 0.0 and not u.success()
