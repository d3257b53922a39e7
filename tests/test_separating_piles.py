"""separating-piles and the push primitive: colours and language per split, the zone reward read
back from the simulator, a push into the wrong zone scoring nothing, the executor's sweep with the
closed fingers, and planar labels that rebuild a push. (tests/test_tasks.py runs one oracle episode.)"""

import sys

import numpy as np
import pytest

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, PUSH_HEIGHT, push
from cliport6d.colors import SEEN_COLORS, UNSEEN_COLORS
from cliport6d.data.labels import LabelSpec
from cliport6d.diagnose import landing
from cliport6d.geometry import HeightmapSpec, wrap_angle
from cliport6d.policy import OraclePolicy, PlanarPrimitive
from cliport6d.rollout import observe
from cliport6d.sim.objects import WORKSPACE_X, WORKSPACE_Y, actor_pose
from conftest import episodes, teleport

SEEN, UNSEEN = "separating-piles-seen-colors", "separating-piles-unseen-colors"
MODE = {"heightmap": {"bounds": [[-0.365, 0.135], [-0.5, 0.5], [0.0, 0.3]], "pixel_size": 0.003125},
        "n_rotations": 36, "roll_pitch_bins": 1, "max_keypoints": 2, "sixdof": False, "approach": 0.1}
SPEC = LabelSpec.from_config(MODE)


def module(env):
    return sys.modules[type(env.unwrapped).__module__]


def stand_block(env, block, xy) -> None:
    """Stand ``block`` upright at world ``xy`` on the table."""
    teleport(block, [xy[0], xy[1], module(env).BLOCK_HALF + 0.001])


def zone_point(u, zone: int, local_xy) -> np.ndarray:
    """World xy of ``local_xy`` (metres) in zone ``zone``'s frame."""
    z = u.zone_poses[zone]
    return z.position[:2] + z.rotation[:2, :2] @ np.asarray(local_xy, dtype=np.float64)


@pytest.mark.parametrize("name, split, palette", [(SEEN, "train", SEEN_COLORS), (SEEN, "test", SEEN_COLORS),
                                                  (UNSEEN, "train", SEEN_COLORS), (UNSEEN, "test", UNSEEN_COLORS)])
def test_colours_instruction_and_layout(envs, name, split, palette):
    env = envs(name, split)
    m = module(env)
    for u in episodes(env, 4, split):
        info = u.episode_info()
        colours = (info["block_color"], info["square_color"], info["distractor_color"])
        assert len(set(colours)) == 3 and set(colours) <= set(palette)
        assert u.instruction() == f"push the pile of {colours[0]} blocks into the {colours[1]} square"
        (z0, z1) = [np.array(z["xy"]) for z in info["zones"]]
        assert np.linalg.norm(z0 - z1) >= 0.2 and info["n_blocks"] == len(u.blocks) == m.N_BLOCKS
        for zone in (0, 1):  # every corner of both squares inside the workspace
            corners = np.array([zone_point(u, zone, np.array(c) * m.ZONE_HALF) for c in [(1, 1), (1, -1), (-1, 1), (-1, -1)]])
            assert np.all((corners[:, 0] > WORKSPACE_X[0]) & (corners[:, 0] < WORKSPACE_X[1]))
            assert np.all((corners[:, 1] > WORKSPACE_Y[0]) & (corners[:, 1] < WORKSPACE_Y[1]))
        xy = u._block_xy()
        assert np.linalg.norm(xy - info["pile_xy"], axis=1).max() < m.PILE_RADIUS
        assert u.reward() == 0.0 and not u._in_zone(xy, 1).any()  # the pile starts clear of both zones


def test_pile_blocks_never_overlap_and_fit_the_disc(envs):
    m = module(envs(SEEN))
    for seed in range(200):
        off = m._pile_offsets(np.random.RandomState(seed), m.N_BLOCKS)
        gaps = np.linalg.norm(off[:, None] - off[None], axis=-1) + np.eye(len(off))
        assert gaps.min() > 2 * m.BLOCK_HALF * np.sqrt(2)  # apart at any yaw
        assert np.linalg.norm(off, axis=1).max() < m.PILE_RADIUS


def test_reward_is_the_fraction_of_blocks_inside_the_target_zone(envs):
    env = envs(SEEN)
    u = env.unwrapped
    env.reset(seed=3)
    n = len(u.blocks)
    assert landing(u, u.oracle()[0].position[:2]) == "block to push"  # the sweep starts just behind one
    for k in range(5):  # five blocks near the target zone's corner: inside in its frame, not in the world's axes
        stand_block(env, u.blocks[k], zone_point(u, 0, [0.065, 0.065 - 0.02 * k]))
    for k in range(5, 8):  # three into the distractor zone: no credit
        stand_block(env, u.blocks[k], zone_point(u, 1, [0.0, 0.03 * (k - 6)]))
    stand_block(env, u.blocks[8], zone_point(u, 0, [0.085, 0.0]))  # just outside the target's edge
    assert u.reward() == pytest.approx(5 / n)
    assert not u.success() and u.oracle() is not None
    assert u.evaluate()["reward"].item() == pytest.approx(5 / n)
    roles = u.object_roles()
    assert len(roles["block to push"]) == n - 5 and roles["target zone"] == [u.target_zone]
    for k, block in enumerate(u.blocks):
        stand_block(env, block, zone_point(u, 0, [0.02 * (k % 6) - 0.05, 0.02 * (k // 6) - 0.05]))
    assert u.reward() == 1.0 and u.success() and u.oracle() is None


def test_pushing_the_pile_into_the_distractor_zone_scores_nothing(task_runs):
    env, ex = task_runs(SEEN)
    u = env.unwrapped
    env.reset(seed=1)
    m = module(env)
    target = u.zone_poses[1].position[:2]
    for _ in range(3):  # sweep the pile's centre line into the wrong square, from beyond its rim
        pile = u._block_xy().mean(axis=0)
        d = (target - pile) / np.linalg.norm(target - pile)
        res = ex.execute(push([*(pile - d * (m.PILE_RADIUS + 0.02)), PUSH_HEIGHT], [*target, PUSH_HEIGHT]))
        assert res.ok, res.reason
    assert u._in_zone(u._block_xy(), 1).sum() >= 3  # the sweeps moved blocks there ...
    assert u.reward() <= 0.1 and not u.success()  # ... and earned (almost) nothing


def test_executor_pushes_a_block_with_closed_fingers(task_runs):
    env, ex = task_runs(SEEN)
    u = env.unwrapped
    env.reset(seed=0)
    block = u.blocks[0]
    for k, other in enumerate(u.blocks[1:]):  # the rest out of the way, beyond the arm's side of the table
        stand_block(env, other, [-0.3 + 0.03 * (k % 10), 0.45 + 0.03 * (k // 10)])
    stand_block(env, block, [-0.1, 0.0])
    start = actor_pose(block).position
    action = push([-0.1, -0.04, PUSH_HEIGHT], [-0.1, 0.08, PUSH_HEIGHT])
    assert [kp.push for kp in action] == [True, True] and action[1].straight and action[1].speed < 1
    res = ex.execute(action)
    assert res.ok, res.reason  # no grasp:empty although the closed fingers hold nothing
    moved = actor_pose(block).position - start
    assert moved[1] > 0.05 and abs(moved[0]) < 0.03, moved  # slid along the sweep (+y), not knocked aside
    assert not ex.grip_closed  # the fingers open again once the sweep has risen
    assert actor_pose(block).position[2] < module(env).BLOCK_HALF + 0.003  # still standing on the table


def test_push_yaw_lies_across_the_sweep():
    for a in np.linspace(-np.pi, np.pi, 9):
        kp = push([0.0, 0.0, PUSH_HEIGHT], [np.cos(a), np.sin(a), PUSH_HEIGHT])[0]
        closing = kp.tcp_pose().rotation[:, 1]  # the top-down grasp closes along its frame's y axis
        assert abs(closing[:2] @ [np.cos(a), np.sin(a)]) < 1e-6
        assert -np.pi / 2 <= kp.euler[2] < np.pi / 2
    with pytest.raises(ValueError, match="distinct"):
        push([0.1, 0.0, PUSH_HEIGHT], [0.1, 0.0, PUSH_HEIGHT])


def test_planar_labels_rebuild_the_oracles_push(envs):
    """The oracle's push, rounded to planar labels and decoded as a model's prediction would be,
    is again a push: the same cells, yaw (up to the fingers' half-turn symmetry), height and options."""
    env = envs(SEEN)
    u = env.unwrapped
    env.reset(seed=2)
    _, top = observe(env, SPEC.heightmap)
    want = u.oracle()
    got = OraclePolicy(SPEC, MODE)(top, u.instruction(), env)
    assert len(got) == 2
    for a, b in zip(got, want):
        assert (a.push, a.straight, a.gripper, a.approach, a.retreat, a.speed) == (
            b.push, b.straight, b.gripper, b.approach, b.retreat, b.speed)
        assert np.abs(a.position[:2] - b.position[:2]).max() <= SPEC.heightmap.pixel_size
        assert a.position[2] == pytest.approx(PUSH_HEIGHT, abs=0.003)  # the table (or a zone marker) below
        assert abs(float(wrap_angle(2 * (a.euler[2] - b.euler[2])))) < 0.05  # same sweep direction
    assert (got[0].gripper, got[1].gripper) == (GRIPPER_CLOSED, GRIPPER_OPEN)


def test_primitive_kind_chooses_the_decode():
    spec = LabelSpec(HeightmapSpec(((-0.365, 0.135), (-0.5, 0.5), (0.0, 0.3)), 0.003125), 36, 1, 2, False)
    height = np.zeros(spec.heightmap.shape, np.float32)
    height[50:53, 60:63] = 0.015  # a block at the end cell: the sweep stays on the table all the same
    prim = PlanarPrimitive()
    cells, yaws = np.array([[10, 60], [51, 61]]), np.array([0.3, 0.3])
    swept = PlanarPrimitive(kind="push").keypoints(cells, yaws, height, spec)
    assert [kp.push for kp in swept] == [True, True]
    assert all(kp.position[2] == pytest.approx(PUSH_HEIGHT) for kp in swept)
    picked = prim.keypoints(cells, yaws, height, spec)
    assert [kp.push for kp in picked] == [False, False] and picked[1].position[2] > 0.05
    with pytest.raises(ValueError, match="unknown planar primitive"):
        PlanarPrimitive(kind="suction")
