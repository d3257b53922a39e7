"""The executor's fail-fast paths: a keypoint that no posture reaches ends its action at once, with a
reason that says why, and the reach bound never turns away a pose the arm can take."""

import time

import numpy as np
import pytest
import sapien

from cliport6d.actions import Keypoint, KeypointSequence
from cliport6d.geometry import Pose
from cliport6d.sim.robot import PANDA_REACH, TABLE_CLEARANCE, Executor, reseed_planner
from cliport6d.sim.scene import HOME_QPOS


@pytest.fixture(scope="module")
def executor(make_boxes_env):
    box = {"half_size": [0.02, 0.02, 0.02], "xy": [-0.1, 0.2], "yaw": 0.0, "color": [0.9, 0.1, 0.1]}
    env = make_boxes_env([box], control_mode="pd_joint_pos")
    env.reset(seed=0)
    return Executor(env)


def _no_planning(executor, monkeypatch):
    """Make every planner entry point an error: the failure must come before any planning."""
    for name in ("IK", "plan_screw", "plan_qpos_to_qpos", "TOPP"):
        monkeypatch.setattr(executor.planner, name, lambda *a, _n=name, **k: pytest.fail(f"planner.{_n} was called"))


@pytest.mark.parametrize("position, words", [
    ([0.9, 0.6, 0.2], "beyond the arm's 0.95 m reach"),  # 1.6 m in front of the base
    ([-0.1, 0.0, -0.05], "below the table top"),
])
def test_unreachable_keypoint_fails_at_once_with_its_reason(executor, monkeypatch, position, words):
    executor.env.reset(seed=0)
    reachable = Keypoint.from_euler([-0.1, -0.1, 0.2], (0.0, 0.0, 0.0))
    far = Keypoint.from_euler(position, (0.0, 0.0, 0.5), gripper=1.0, approach=0.0)
    t = time.perf_counter()
    assert executor.move_to(reachable.tcp_pose()) is None  # the arm leaves home first
    _no_planning(executor, monkeypatch)
    t_fail = time.perf_counter()
    reason = executor.move_to(far.tcp_pose())
    assert time.perf_counter() - t_fail < 0.5  # microseconds of geometry; wall-clock slack for a busy machine
    assert reason.startswith("plan:unreachable") and words in reason, reason
    monkeypatch.undo()
    # through execute: the step ends at the far keypoint, the arm goes home, the reason is kept
    res = executor.execute(KeypointSequence((reachable, far)))
    assert not res.ok and res.failed_keypoint == 1
    assert res.reason.startswith("move:plan:unreachable") and words in res.reason
    assert np.abs(executor._qpos()[:7] - np.array(HOME_QPOS[:7])).max() < 0.02  # back home
    assert time.perf_counter() - t < 60  # two short moves and the way home (~1 s on an idle core)


def test_reach_bound_keeps_every_posture(executor):
    # The TCP of random postures (the stretched-out ones included) never lies beyond PANDA_REACH, so
    # the pre-check only ever rejects what the inverse kinematics could not solve either.
    rng = np.random.default_rng(0)
    lim = np.asarray(executor.planner.joint_limits)[: executor.n_arm]
    qs = rng.uniform(lim[:, 0], lim[:, 1], (5000, executor.n_arm))
    qs[::2, 1], qs[::2, 3] = rng.uniform(-0.2, 0.2, 2500), rng.uniform(lim[3, 1] - 0.2, lim[3, 1], 2500)  # nearly straight
    bp = executor.base.agent.robot.pose.sp
    dists = []
    for q in qs:
        tcp = executor._fk(q)
        world = bp * sapien.Pose(tcp[:3], tcp[3:])
        dists.append(np.linalg.norm(tcp[:3] - executor._shoulder))
        if world.p[2] >= 0.0:
            assert executor._unreachable(Pose(world.p, world.q)) is None
    assert max(dists) < PANDA_REACH and max(dists) > PANDA_REACH - 0.05  # tight, not vacuous


def test_below_the_table_ik_fails_anyway(executor):
    # The table check rejects only what the inverse kinematics rejects too (fingers in the slab).
    q = executor._qpos()
    for euler in [(0.0, 0.0, 0.0), (0.0, -np.pi / 2, 0.0)]:
        pose = Keypoint.from_euler([-0.1, 0.0, -TABLE_CLEARANCE - 0.001], euler).tcp_pose()
        assert isinstance(executor._ik_nearest(np.hstack([pose.position, pose.quat]), q), str)


@pytest.mark.parametrize("turn", [np.pi - 1e-3, -np.pi + 1e-3])  # a half turn either side of its wrap
def test_half_turn_about_the_tool_axis_takes_the_way_within_limits(executor, turn):
    # A half turn reaches the same pose turning the last joint either way; only one stays inside its
    # limits when the joint starts away from 0 (a push turned for the wrist's sake relies on it).
    executor.env.reset(seed=0)
    assert executor.move_to(Keypoint.from_euler([-0.1, -0.1, 0.2], (0.0, 0.0, 0.0)).tcp_pose()) is None
    q = executor._qpos()
    assert abs(q[6]) > 0.3
    plan = executor._tool_roll_plan(Keypoint.from_euler([-0.1, -0.1, 0.2], (0.0, 0.0, turn)).tcp_pose(), q)
    assert isinstance(plan, dict), plan
    end = plan["position"][-1]
    assert np.abs(end[:6] - q[:6]).max() < 0.01 and abs(abs(end[6] - q[6]) - np.pi) < 0.02
    lo, hi = executor.planner.joint_limits[6]
    assert lo <= end[6] <= hi


def test_an_unreachable_pose_is_executed_turned_a_half_turn(executor):
    """A tilted grasp near the base (a pour's 135-degree pitch) for which the inverse kinematics
    finds no posture: with ``turn_unreachable`` the same grasp turned a half turn about the tool
    axis (the fingers are symmetric under it) is executed instead, and the TCP ends where it was
    asked to, on the same tool axis. (Without it the move fails in a fresh executor, but not always
    after other moves: the screw walk from another posture can get there.)"""
    executor.env.reset(seed=0)
    reseed_planner(0)  # the IK's random restarts below draw from it: the same draws whatever ran before
    unreachable = Keypoint.from_euler([-0.205, -0.043, 0.214], (0.0, 3 * np.pi / 4, -3.05), approach=0.0)
    goal = unreachable.tcp_pose()
    base_goal = executor.planner.transform_goal_to_wrt_base(np.hstack([goal.position, goal.quat]))
    assert executor.planner.IK(base_goal, executor._qpos(), n_init_qpos=60)[0] != "Success"  # the planner's own IK

    action = KeypointSequence((unreachable,))
    turned = executor._turned_if_unreachable(action)
    assert turned is not action
    b = turned[0].tcp_pose()
    assert np.allclose(goal.position, b.position)
    assert np.allclose(goal.rotation[:, 2], b.rotation[:, 2]) and np.allclose(goal.rotation[:, :2], -b.rotation[:, :2])

    executor.turn_unreachable = True
    try:
        assert executor.execute(action, return_home=False).ok
    finally:
        executor.turn_unreachable = False
    reached = executor.tcp_pose()
    assert np.linalg.norm(reached.position - goal.position) < 0.01
    assert float(reached.rotation[:, 2] @ goal.rotation[:, 2]) > 0.999
    # a reachable action is executed as given
    easy = KeypointSequence((Keypoint.from_euler([-0.05, -0.15, 0.1], (0.0, 0.0, 0.3), approach=0.0),))
    assert executor._turned_if_unreachable(easy) is easy


def test_a_keypoint_below_the_table_top_is_lifted_to_it():
    """lift_below_table: a keypoint the planner would refuse as below the table top runs at the
    table top, on the same x, y and orientation; others, and any without the planner's table, stay."""
    from types import SimpleNamespace

    turned = Keypoint.from_euler([0.1, 0.2, -0.012], [0.0, 0.3, 1.0], gripper=1.0)
    action = KeypointSequence((turned, Keypoint([0.1, 0.2, -0.003]), Keypoint([0.3, 0.1, 0.2])))
    lifted = Executor._lifted_to_table(SimpleNamespace(plan_table=True), action)
    assert [float(kp.position[2]) for kp in lifted] == [0.0, -0.003, 0.2]
    assert lifted[0].position[:2].tolist() == [0.1, 0.2] and lifted[0].gripper == 1.0
    assert np.allclose(lifted[0].quat, turned.quat) and lifted[1] is action[1] and lifted[2] is action[2]
    assert Executor._lifted_to_table(SimpleNamespace(plan_table=False), action) is action
