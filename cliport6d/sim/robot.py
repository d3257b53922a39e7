"""Execute a :class:`~cliport6d.actions.KeypointSequence` on the Panda with mplib motion planning.

The one executor for oracles and learned policies alike. For each keypoint: reach the point
``approach`` metres above it, descend, move the
gripper to the keypoint's state, rise ``retreat`` metres; after the last keypoint return to the home
pose so the next capture sees an unoccluded table. No camera renders during motion.

Environment collisions are not given to the planner: motions are straight approaches from above
or transits at the approach height, which is where contact is intended (grasping, pushing a drawer).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cliport6d.actions import Keypoint, KeypointSequence
from cliport6d.geometry import Pose
from cliport6d.sim.scene import HOME_QPOS

# ManiSkill's pd_joint_pos gripper command: +1 fully open, -1 fully closed.
_GRIP_CMD = {True: -1.0, False: 1.0}
# Finger opening (sum of both finger joints, metres) below which a closed gripper holds nothing.
EMPTY_GRASP_WIDTH = 0.004


@dataclass
class ExecutionResult:
    """What happened to one action. ``reason`` is None on success, else why it stopped."""

    ok: bool
    reason: str | None = None
    steps: int = 0
    failed_keypoint: int | None = None
    log: list[str] = field(default_factory=list)


class Executor:
    """Runs keypoint actions on a ``TabletopEnv`` (created once per env; survives resets).

    Args:
        env: the (wrapped or unwrapped) task env, in ``pd_joint_pos`` control mode.
        gripper_steps: control steps given to the fingers to open or close.
        joint_speed: fraction of the Panda's joint velocity / acceleration limits used for planning.
    """

    def __init__(self, env, gripper_steps: int = 12, joint_speed: float = 0.9):
        import mplib

        self.env = env
        self.base = env.unwrapped
        self.gripper_steps = gripper_steps
        agent = self.base.agent
        robot = agent.robot
        self.planner = mplib.Planner(
            urdf=agent.urdf_path,
            srdf=agent.urdf_path.replace(".urdf", ".srdf"),
            user_link_names=[link.get_name() for link in robot.get_links()],
            user_joint_names=[j.get_name() for j in robot.get_active_joints()],
            move_group="panda_hand_tcp",
        )
        bp = robot.pose.sp
        self.planner.set_base_pose(np.hstack([bp.p, bp.q]))
        self.planner.joint_vel_limits = np.asarray(self.planner.joint_vel_limits) * joint_speed
        self.planner.joint_acc_limits = np.asarray(self.planner.joint_acc_limits) * joint_speed
        self.n_arm = len(self.planner.joint_vel_limits)
        self.grip_closed = False

    # ---- primitives -------------------------------------------------------------------------------
    def _qpos(self) -> np.ndarray:
        return self.base.agent.robot.get_qpos()[0].cpu().numpy()

    def _step(self, arm_q: np.ndarray) -> None:
        self.env.step(np.hstack([arm_q, _GRIP_CMD[self.grip_closed]]))
        self.steps += 1

    def _follow(self, plan: dict) -> None:
        for q in plan["position"]:
            self._step(q)
        for _ in range(2):  # let the PD controller settle on the final target
            self._step(plan["position"][-1])

    def _plan(self, pose: Pose) -> dict | str:
        """A joint trajectory to the TCP ``pose``, or the planners' failure status.

        A screw motion (straight line in SE(3)) first; where its IK walk fails, RRTConnect, whose
        paths between nearby poses are short as well.
        """
        goal = np.hstack([pose.position, pose.quat])
        qpos = self._qpos()
        dt = self.base.control_timestep
        res = self.planner.plan_screw(goal, qpos, time_step=dt)
        if res["status"] == "Success":
            return res
        res = self.planner.plan_qpos_to_pose(goal, qpos, time_step=dt, wrt_world=True)
        return res if res["status"] == "Success" else f"plan:{res['status']}"

    def move_to(self, pose: Pose) -> str | None:
        """Move the TCP to ``pose``; returns None or the failure reason."""
        plan = self._plan(pose)
        if isinstance(plan, str):
            return plan
        self._follow(plan)
        return None

    def set_gripper(self, closed: bool) -> None:
        self.grip_closed = closed
        q = self._qpos()[: self.n_arm]
        for _ in range(self.gripper_steps):
            self._step(q)

    def finger_width(self) -> float:
        return float(self._qpos()[self.n_arm:].sum())

    def go_home(self) -> str | None:
        """Return the arm to ``HOME_QPOS`` (keeping the gripper state)."""
        home = np.asarray(HOME_QPOS[: self.n_arm])
        res = self.planner.plan_qpos_to_qpos([home], self._qpos(), time_step=self.base.control_timestep)
        if res["status"] != "Success":
            return f"home:{res['status']}"
        self._follow(res)
        return None

    # ---- actions ----------------------------------------------------------------------------------
    def execute(self, action: KeypointSequence, return_home: bool = True) -> ExecutionResult:
        """Run every keypoint; a planning or grasp failure stops the action and is reported."""
        self.steps = 0
        result = ExecutionResult(ok=True)
        for k, kp in enumerate(action):
            reason = self._keypoint(kp)
            if reason is not None:
                result = ExecutionResult(ok=False, reason=reason, failed_keypoint=k)
                break
        if return_home:
            if result.ok is False and self.grip_closed:
                self.set_gripper(False)
            home = self.go_home()
            if home is not None and result.ok:
                result = ExecutionResult(ok=False, reason=home)
        result.steps = self.steps
        return result

    def _keypoint(self, kp: Keypoint) -> str | None:
        target = kp.tcp_pose()
        if kp.approach > 0:
            above = Pose(target.position + [0, 0, kp.approach], target.quat)
            if (r := self.move_to(above)) is not None:
                return f"approach:{r}"
            if (r := self.move_to(target)) is not None:
                return f"descend:{r}"
        elif (r := self.move_to(target)) is not None:
            return f"move:{r}"
        closing = kp.gripper >= 0.5
        if closing != self.grip_closed:
            self.set_gripper(closing)
            if closing and self.finger_width() < EMPTY_GRASP_WIDTH:
                return "grasp:empty"
        if kp.retreat > 0:
            up = Pose(target.position + [0, 0, kp.retreat], target.quat)
            if (r := self.move_to(up)) is not None:
                return f"retreat:{r}"
        return None
