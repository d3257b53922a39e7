"""Execute a :class:`~cliport6d.actions.KeypointSequence` on the Panda with mplib motion planning.

The one executor for oracles and learned policies alike (one module past 400 lines: planning,
execution, the reachability checks and the planner's random streams all act on one mplib
planner). For each keypoint: reach the point ``approach`` metres above it, descend, move the
gripper to the keypoint's state, rise ``retreat`` metres; after the last keypoint return to the
home pose so the next capture sees an unoccluded table. No camera renders during motion.

How a move is planned (``Executor._plan``): a turn about the tool axis alone (tilting a cup to
pour) is the last joint alone; otherwise a screw motion (a straight line in SE(3), what approaches,
pulls and pushes need), falling back to RRTConnect towards the inverse-kinematics solution nearest
the current posture when the screw walk fails or wanders. A keypoint may ask for ``straight`` (the
screw motion or nothing: no detour while holding a handle or a cup), a lower ``speed`` or a ``hold``;
a ``push`` keypoint moves its gripper away from the objects (before the descent or after the
retreat) and expects a closed gripper to hold nothing; a push whose descent or sweep cannot be
planned is tried once more turned by a half turn (``Executor.execute``). With ``turn_unreachable``
(evaluation's default), an action with a pose that no posture reaches is executed turned by a half
turn about each keypoint's own tool axis when every turned pose is reachable
(``Executor._turned_if_unreachable``): the fingers are symmetric under that turn, so the grasp and
whatever the hand carries afterwards move exactly as asked, and only the arm's posture differs.

A move whose target no posture can reach fails before any planning (``Executor._unreachable``: beyond
the arm's reach from the shoulder, or the TCP below the table top), with a reason that says so: a
weak policy's stray keypoint ends its step at once instead of after the screw walk and the inverse
kinematics' restarts. RRTConnect searches for at most ``rrt_time`` seconds.

Collision checks are off only where contact is the point: the planner always checks the arm
against itself and against the table (a slab just below its surface), and knows nothing of the
objects on it, which the gripper is meant to touch (grasping a block or a cup, holding a drawer
handle, pushing). Oracles therefore reach objects along collision-free straight lines of their own
choosing (above, in front of a handle).
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
from dataclasses import dataclass, field

import numpy as np

from cliport6d.actions import Keypoint, KeypointSequence
from cliport6d.geometry import Pose, euler_to_quat, quat_multiply
from cliport6d.sim.scene import HOME_QPOS

# ManiSkill's pd_joint_pos gripper command: +1 fully open, -1 fully closed.
_GRIP_CMD = {True: -1.0, False: 1.0}
# Finger opening (sum of both finger joints, metres) below which a closed gripper holds nothing.
EMPTY_GRASP_WIDTH = 0.004
# The planner's table slab top, metres below the table surface.
TABLE_CLEARANCE = 0.005
# How much each arm joint counts when choosing the IK solution nearest the current posture.
_IK_JOINT_WEIGHTS = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5])
# Postures the IK also starts from: home; the two wrist families of a horizontal side grasp (elbow
# up, wrist turned either way); a top-down grasp in front of the robot.
_IK_CANONICAL_SEEDS = (
    np.array(HOME_QPOS[:7]),
    np.array([0.0, 0.4, -0.3, -2.5, 2.2, 1.5, 0.9]),
    np.array([0.0, 0.4, 0.3, -2.5, -2.2, 1.5, 0.5]),
    np.array([0.0, 0.2, 0.0, -2.0, 0.0, 2.2, 0.785]),
)
# No TCP pose lies farther than this (metres) from the shoulder (the origin of joint 2, fixed in the
# base frame): shoulder -> elbow 0.3266 + elbow -> wrist 0.3928 + wrist -> TCP 0.2281 is the Panda's
# arm stretched out (its URDF's link offsets; 200k random postures reached at most 0.9474). A target
# beyond it fails without planning; the 2.5 mm margin keeps every reachable pose on the planning side.
PANDA_REACH = 0.95
# Seconds (wall clock) RRTConnect may search (``Executor``'s ``rrt_time``): mplib's default.
_RRT_TIME = 1.0
# Speed-up of the last joint's velocity / acceleration limits for turns about the tool axis.
_ROLL_SPEEDUP = 2.5
# A screw motion that swings the tool axis by less than this (radians) is taken without the IK check.
_SCREW_TRUST_TURN = np.deg2rad(30.0)
# A screw motion whose end posture is farther than this (radians, any joint) from the nearest IK
# solution has wandered (large turns walk the Jacobian into odd postures); RRT to that solution instead.
_SCREW_DRIFT = 0.6
# A half turn about z (wxyz). On the right of a keypoint's rotation it turns the TCP about its own
# axis: the top-down flip between the two maps z to -z and so commutes with it.
_HALF_TURN_Z = np.array([0.0, 0.0, 0.0, 1.0])

_LIBC = ctypes.CDLL(None)  # the process's own C library
_OMPL_LOG_NONE = 6  # ompl::msg::LOG_NONE


@functools.lru_cache(maxsize=1)
def _ompl() -> ctypes.CDLL:
    """mplib's OMPL (bundled in mplib.libs/, already loaded by ``import mplib``)."""
    import mplib

    found = glob.glob(os.path.join(os.path.dirname(mplib.__file__), "..", "mplib.libs", "libompl-*.so*"))
    if not found:
        raise RuntimeError(f"mplib {mplib.__file__} ships no libompl in mplib.libs/; its RRT cannot be seeded")
    lib = ctypes.CDLL(found[0])
    lib._ZN4ompl3msg11getLogLevelEv.restype = ctypes.c_int
    return lib


def reseed_planner(seed: int) -> None:
    """Seed the motion planner's random streams for the episode of ``seed``: the C library's
    ``rand()``, which mplib's inverse-kinematics restarts draw from (pinocchio's random
    configurations), and OMPL's seed sequence, from which every RRTConnect search takes its own
    seed. Both otherwise carry over from the episodes this process ran before, so the same seed
    gave another episode in another pool or Ray worker (13 of 100 put-blocks demos differed between
    two ``workers=2`` runs)."""
    _LIBC.srand(seed % 2**32)
    ompl = _ompl()
    level = ompl._ZN4ompl3msg11getLogLevelEv()
    ompl._ZN4ompl3msg11setLogLevelENS0_8LogLevelE(_OMPL_LOG_NONE)  # its "already started" notice is expected
    ompl._ZN4ompl3RNG7setSeedEm(ctypes.c_ulong(seed % 2**32 or 1))  # OMPL takes 0 as "choose one"
    ompl._ZN4ompl3msg11setLogLevelENS0_8LogLevelE(level)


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
        ik_seeds: random restarts of the inverse kinematics behind the RRT fallback.
        plan_table: give the planner the table top (a slab just below z = 0), so no posture or path
            puts an arm link into the table (a wrist turned down beside a side grasp would).
        rrt_time: seconds (wall clock) RRTConnect may search before a move or the return home
            fails; mplib's default of 1 s. The oracles' searches connect within 0.1 s when the
            process has a core to itself, but the limit is wall-clock time, and beside other jobs
            on a shared machine a search can take 20x longer: keep the margin there.
        turn_unreachable: execute an action turned by a half turn about its tool axes when it has a
            pose no posture reaches and the turned one has none (:meth:`_turned_if_unreachable`).
            Off by default so that demonstrations are made exactly as before; evaluation turns it
            on (``turn_unreachable`` in configs/eval.yaml).
        lift_below_table: run a keypoint whose TCP lies below the table top (refused by
            :meth:`_unreachable`) at the table top instead (:meth:`_lifted_to_table`). Off by
            default, as ``turn_unreachable``; ``lift_below_table`` in configs/eval.yaml.
    """

    def __init__(self, env, gripper_steps: int = 12, joint_speed: float = 0.9, ik_seeds: int = 20,
                 plan_table: bool = True, rrt_time: float = _RRT_TIME, turn_unreachable: bool = False,
                 lift_below_table: bool = False):
        import mplib

        self.env = env
        self.base = env.unwrapped
        self.gripper_steps = gripper_steps
        self.ik_seeds = ik_seeds
        self.rrt_time = float(rrt_time)
        self.plan_table = plan_table
        self.turn_unreachable = turn_unreachable
        self.lift_below_table = lift_below_table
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
        # The shoulder (joint 2's origin) in the planner's base frame: the same in every posture.
        self._shoulder = self._link_position("panda_link2", np.zeros(self.n_arm))
        if plan_table:
            self._add_table()
        self.grip_closed = False
        self.steps = 0

    def _add_table(self) -> None:
        from mplib.pymp.collision_detection import fcl

        # The slab's top lies TABLE_CLEARANCE below the surface: fingertips may graze the table
        # when they grasp a flat object, the arm links never.
        lo, hi = np.array([-0.5, -0.9, -0.1]), np.array([0.7, 0.9, -TABLE_CLEARANCE])
        box = fcl.Box(*(hi - lo))
        self.planner.set_normal_object("table", fcl.CollisionObject(box, (lo + hi) / 2, np.array([1.0, 0, 0, 0])))

    # ---- primitives -------------------------------------------------------------------------------
    def _qpos(self) -> np.ndarray:
        return self.base.agent.robot.get_qpos()[0].cpu().numpy()

    def _step(self, arm_q: np.ndarray) -> None:
        self._target = np.asarray(arm_q, dtype=np.float64).copy()
        self.env.step(np.hstack([arm_q, _GRIP_CMD[self.grip_closed]]))
        self.steps += 1

    def _follow(self, plan: dict) -> None:
        if not len(plan["position"]):  # a time parameterisation too short to sample: already there
            return
        for q in plan["position"]:
            self._step(q)
        for _ in range(2):  # let the PD controller settle on the final target
            self._step(plan["position"][-1])

    def tcp_pose(self) -> Pose:
        """The TCP's current world pose (from the simulator)."""
        p = self.base.agent.tcp.pose
        return Pose(p.p[0].cpu().numpy(), p.q[0].cpu().numpy())

    def _plan(self, pose: Pose, straight: bool = False) -> dict | str:
        """A joint trajectory to the TCP ``pose``, or the planners' failure status.

        A target that no posture reaches (:meth:`_unreachable`) fails at once. A turn about the tool
        axis alone (pouring) is a motion of the last joint alone, taken the short way round.
        Otherwise a screw motion (straight line in SE(3)), unless its IK walk fails or (when the
        tool axis swings by 30 deg or more) ends in a posture far from the inverse-kinematics
        solution nearest the current joints: then RRTConnect to that nearest solution (so the arm
        keeps its posture). With ``straight``, the screw motion or nothing. mplib's time
        parameterisation can raise on badly conditioned paths; that is reported as a failure too.
        """
        if (why := self._unreachable(pose)) is not None:
            return f"plan:{why}"
        goal = np.hstack([pose.position, pose.quat])
        qpos = self._qpos()
        dt = self.base.control_timestep
        roll = self._tool_roll_plan(pose, qpos)
        if roll is not None:
            return roll
        try:
            screw = self.planner.plan_screw(goal, qpos, time_step=dt)
        except RuntimeError as e:  # TOPP: "Fail to parameterize path"
            screw = {"status": f"screw:{e}"}
        screw_ok = screw["status"] == "Success" and len(screw["position"])
        if straight:
            return screw if screw_ok else f"plan:straight:{screw['status']}"
        n = self.n_arm
        if screw_ok and self._tool_axis_turn(pose, qpos) < _SCREW_TRUST_TURN:
            return screw  # the tool axis barely swings: the walk keeps the posture
        best = self._ik_nearest(goal, qpos)
        if screw_ok and (isinstance(best, str) or np.abs(screw["position"][-1][:n] - best[:n]).max() < _SCREW_DRIFT):
            return screw
        if isinstance(best, str):
            return f"plan:{best}"
        try:
            res = self.planner.plan_qpos_to_qpos([best], qpos, time_step=dt, planning_time=self.rrt_time)
        except RuntimeError as e:
            return f"plan:{e}"
        return res if res["status"] == "Success" and len(res["position"]) else f"plan:{res['status']}"

    def _unreachable(self, pose: Pose) -> str | None:
        """Why no posture puts the TCP at the world ``pose``, from geometry alone (microseconds,
        before any planning), or None when it may be reachable: the TCP below the planner's table
        slab (with ``plan_table``; the inverse kinematics finds only colliding postures there), or
        farther from the shoulder than the arm reaches (``PANDA_REACH``)."""
        z = float(pose.position[2])
        if self.plan_table and z < -TABLE_CLEARANCE:
            return f"unreachable: TCP target at z = {z:.3f} m, below the table top"
        goal = self.planner.transform_goal_to_wrt_base(np.hstack([pose.position, pose.quat]))
        dist = float(np.linalg.norm(goal[:3] - self._shoulder))
        if dist > PANDA_REACH:
            return f"unreachable: TCP target {dist:.2f} m from the shoulder, beyond the arm's {PANDA_REACH:.2f} m reach"
        return None

    def _has_ik(self, pose: Pose, qpos: np.ndarray) -> bool:
        """Whether a posture within the joint limits, free of self- and table collisions, puts the
        TCP at the world ``pose``, searched from ``qpos`` and the canonical postures only: no random
        restarts, which would draw from the planner's random stream and so change later moves."""
        if self._unreachable(pose) is not None:
            return False
        planner = self.planner
        goal = planner.transform_goal_to_wrt_base(np.hstack([pose.position, pose.quat]))
        link = planner.link_name_2_idx[planner.move_group]
        joints = planner.move_group_joint_indices
        for seed in (qpos[: self.n_arm], *_IK_CANONICAL_SEEDS):
            start = qpos.copy()
            start[: self.n_arm] = seed
            q = np.asarray(planner.pinocchio_model.compute_IK_CLIK(link, goal, start, [])[0])
            if not planner.wrap_joint_limit(q):
                continue
            planner.planning_world.set_qpos_all(q[joints])
            if planner.planning_world.collide_full():
                continue
            planner.pinocchio_model.compute_forward_kinematics(q)
            got = planner.pinocchio_model.get_link_pose(link)
            if planner.distance_6D(goal[:3], goal[3:], got[:3], got[3:]) < 1e-3:
                return True
        return False

    def _turned_if_unreachable(self, action: KeypointSequence) -> KeypointSequence:
        """``action``, or ``action`` with every keypoint turned a half turn about its own tool axis
        when some pose of ``action`` (a keypoint, the point above it it approaches from, the point
        it retreats to) has no posture (:meth:`_has_ik`) and every turned pose has one. A learned
        policy's yaw bin can put the wrist past its last joint's limit where the same grasp turned
        a half turn is mid-range; the two fingers are symmetric under the turn, and turning every
        later keypoint too keeps whatever the hand holds on the path it was given."""
        qpos = self._qpos()

        def reachable(a: KeypointSequence) -> bool:
            return all(self._has_ik(p, qpos) for kp in a for p in _poses_of(kp))

        if reachable(action):
            return action
        turned = KeypointSequence(tuple(kp.with_(quat=quat_multiply(kp.quat, _HALF_TURN_Z)) for kp in action))
        return turned if reachable(turned) else action

    def _lifted_to_table(self, action: KeypointSequence) -> KeypointSequence:
        """``action`` with every keypoint whose TCP :meth:`_unreachable` refuses as below the table
        top raised to the table top (z = 0), the nearest height the planner takes. A learned z head
        aims a grasp at an object lying on the table a centimetre or so off, and the half below the
        table made a 6-DoF policy's grasp fail outright (drop-pen, docs/experiments.md)."""
        if not self.plan_table:
            return action
        return KeypointSequence(tuple(kp.with_(position=np.array([kp.position[0], kp.position[1], 0.0]))
                                      if kp.position[2] < -TABLE_CLEARANCE else kp for kp in action))

    def _ik_nearest(self, goal: np.ndarray, qpos: np.ndarray) -> np.ndarray | str:
        """The IK solution for the world TCP ``goal`` nearest the current joints, or the IK status.

        Solutions come from the current joints, a few canonical postures (so the usual ones are
        always among the candidates) and ``ik_seeds`` random restarts.
        """
        goal_base = self.planner.transform_goal_to_wrt_base(goal)
        status, sols = self.planner.IK(goal_base, qpos, n_init_qpos=self.ik_seeds)
        sols = list(sols)
        for seed in _IK_CANONICAL_SEEDS:
            full = qpos.copy()
            full[: self.n_arm] = seed
            st, more = self.planner.IK(goal_base, full, n_init_qpos=1)
            sols += list(more)
        if not sols:
            return status
        n = self.n_arm
        return min(sols, key=lambda q: float(np.abs((q[:n] - qpos[:n]) * _IK_JOINT_WEIGHTS).sum()))

    def _tool_axis_turn(self, pose: Pose, qpos: np.ndarray) -> float:
        """Angle (radians) between the tool axis now (planner FK) and at ``pose``."""
        cur = self._fk(qpos[: self.n_arm])
        goal = self.planner.transform_goal_to_wrt_base(np.hstack([pose.position, pose.quat]))
        zc, zg = Pose(cur[:3], cur[3:]).rotation[:, 2], Pose(goal[:3], goal[3:]).rotation[:, 2]
        return float(np.arccos(np.clip(zc @ zg, -1.0, 1.0)))

    def _fk(self, qpos: np.ndarray) -> np.ndarray:
        """(7,) TCP pose [x, y, z, qw, qx, qy, qz] in the planner's base frame."""
        model = self.planner.pinocchio_model
        model.compute_forward_kinematics(self.planner.pad_qpos(np.asarray(qpos, dtype=np.float64).copy()))
        return np.asarray(model.get_link_pose(self.planner.link_name_2_idx[self.planner.move_group]))

    def _link_position(self, link: str, qpos: np.ndarray) -> np.ndarray:
        """(3,) origin of ``link`` in the planner's base frame at the arm joints ``qpos``."""
        model = self.planner.pinocchio_model
        model.compute_forward_kinematics(self.planner.pad_qpos(np.asarray(qpos, dtype=np.float64).copy()))
        return np.asarray(model.get_link_pose(self.planner.link_name_2_idx[link]))[:3].copy()

    def _tool_roll_plan(self, pose: Pose, qpos: np.ndarray) -> dict | str | None:
        """A last-joint-only trajectory if ``pose`` differs from the current TCP pose (planner FK)
        only by a turn about the tool axis; None if it differs otherwise."""
        goal_base = self.planner.transform_goal_to_wrt_base(np.hstack([pose.position, pose.quat]))
        # Start from the joint targets last commanded (the PD controller lags under load).
        start = getattr(self, "_target", None)
        if start is None or np.abs(start - qpos[: self.n_arm]).max() > 0.05:
            start = qpos[: self.n_arm]
        cur = self._fk(start)
        if np.linalg.norm(cur[:3] - goal_base[:3]) > 0.015:
            return None
        rc, rg = Pose(cur[:3], cur[3:]).rotation, Pose(goal_base[:3], goal_base[3:]).rotation
        if float(rc[:, 2] @ rg[:, 2]) < np.cos(np.deg2rad(3.0)):
            return None
        rel = rc.T @ rg
        angle = float(np.arctan2(rel[1, 0], rel[0, 0]))
        if abs(angle) < 1e-3:
            return None
        j = self.n_arm - 1
        lo, hi = self.planner.joint_limits[j]
        matched = None
        for sign in (1.0, -1.0):  # the joint's axis may point either way along the tool axis
            q_goal = np.array(start, dtype=np.float64)
            q_goal[j] += sign * angle
            fk = self._fk(q_goal)
            if abs(float(np.dot(fk[3:], goal_base[3:]))) > np.cos(np.deg2rad(3.0) / 2):
                matched = q_goal
                if lo <= q_goal[j] <= hi:  # a half turn matches both ways: take the one within limits
                    break
        else:
            if matched is None:
                return None
            return f"plan:tool turn of {np.rad2deg(angle):.0f} deg passes joint {j + 1}'s limit"
        n_pts = max(2, int(np.ceil(abs(angle) / 0.05)) + 1)
        path = np.linspace(start, q_goal, n_pts)
        # mplib caps every joint at 1 rad/s and 1 rad/s^2; the wrist's last joint alone may turn
        # faster (the Panda's limit is 2.6 rad/s), which keeps a pour from taking seconds.
        vel, acc = self.planner.joint_vel_limits, self.planner.joint_acc_limits
        boost = np.ones(self.n_arm)
        boost[j] = _ROLL_SPEEDUP
        self.planner.joint_vel_limits, self.planner.joint_acc_limits = vel * boost, acc * boost
        try:
            t, pos, qd, qdd, dur = self.planner.TOPP(path, self.base.control_timestep)
        except RuntimeError as e:
            return f"plan:{e}"
        finally:
            self.planner.joint_vel_limits, self.planner.joint_acc_limits = vel, acc
        if not len(pos):  # shorter than one control step
            t, pos, qd, qdd = np.zeros(1), q_goal[None], np.zeros((1, self.n_arm)), np.zeros((1, self.n_arm))
        return {"status": "Success", "time": t, "position": pos, "velocity": qd, "acceleration": qdd, "duration": dur}

    def _reached(self, pose: Pose, pos_tol: float = 1e-3, rot_tol: float = 1e-2) -> bool:
        cur = self.tcp_pose()
        dq = abs(float(np.dot(cur.quat, pose.quat)))
        return bool(np.linalg.norm(cur.position - pose.position) < pos_tol and 2 * np.arccos(min(dq, 1.0)) < rot_tol)

    def move_to(self, pose: Pose, straight: bool = False, speed: float = 1.0) -> str | None:
        """Move the TCP to ``pose``; returns None or the failure reason.

        ``straight``: screw motion only (no RRT detour), for moves where the gripper holds a handle
        or a cup. ``speed``: fraction of the executor's joint speed. A pose already reached (1 mm,
        0.6 deg) is a no-op.
        """
        if self._reached(pose):
            return None
        speed = float(np.clip(speed, 0.05, 1.0))
        vel, acc = self.planner.joint_vel_limits, self.planner.joint_acc_limits
        self.planner.joint_vel_limits, self.planner.joint_acc_limits = vel * speed, acc * speed
        try:
            plan = self._plan(pose, straight)
        finally:
            self.planner.joint_vel_limits, self.planner.joint_acc_limits = vel, acc
        if isinstance(plan, str):
            return plan
        self._follow(plan)
        return None

    def hold(self, seconds: float) -> None:
        """Keep the arm and gripper where they are for ``seconds`` (e.g. while a cup drains)."""
        q = self._qpos()[: self.n_arm]
        for _ in range(int(round(seconds / self.base.control_timestep))):
            self._step(q)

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
        if np.abs(self._qpos()[: self.n_arm] - home).max() < 1e-3:
            return None
        try:
            res = self.planner.plan_qpos_to_qpos([home], self._qpos(), time_step=self.base.control_timestep,
                                                 planning_time=self.rrt_time)
        except RuntimeError as e:
            return f"home:{e}"
        if res["status"] != "Success":
            return f"home:{res['status']}"
        self._follow(res)
        return None

    # ---- actions ----------------------------------------------------------------------------------
    def execute(self, action: KeypointSequence, return_home: bool = True) -> ExecutionResult:
        """Run every keypoint; a planning or grasp failure stops the action and is reported.

        A push (every keypoint ``push``) whose descent or sweep cannot be planned is tried once more
        turned by a half turn about world z: the closed fingers are symmetric under it, and the
        wrist that sits at a joint limit for one yaw is mid-range for the other. The arm first rises
        straight back above the start, so the turn is the last joint's alone, away from the objects.
        """
        self.steps = 0
        if self.lift_below_table:
            action = self._lifted_to_table(action)
        if self.turn_unreachable:
            action = self._turned_if_unreachable(action)
        result = self._run(action)
        if not result.ok and all(kp.push for kp in action) and result.reason.split(":")[0] in ("descend", "move"):
            start = action[0].tcp_pose()
            if self.move_to(Pose(start.position + [0, 0, action[0].approach], start.quat), straight=True) is None:
                result = self._run(KeypointSequence(tuple(kp.with_(quat=euler_to_quat(kp.euler + [0.0, 0.0, np.pi]))
                                                          for kp in action)))
        if return_home:
            if result.ok is False and self.grip_closed:
                self.set_gripper(False)
            home = self.go_home()
            if home is not None and result.ok:
                result = ExecutionResult(ok=False, reason=home)
        result.steps = self.steps
        return result

    def _run(self, action: KeypointSequence) -> ExecutionResult:
        """The keypoints in order, up to the first failure (no return home)."""
        for k, kp in enumerate(action):
            reason = self._keypoint(kp)
            if reason is not None:
                return ExecutionResult(ok=False, reason=reason, failed_keypoint=k)
        return ExecutionResult(ok=True)

    def _keypoint(self, kp: Keypoint) -> str | None:
        target = kp.tcp_pose()
        closing = kp.gripper >= 0.5
        # A push moves the fingers away from the objects: they close above the table (before the
        # descent) and open once the sweep has risen (after the retreat), never among the blocks.
        grip_above = kp.push and kp.approach > 0
        if kp.approach > 0:
            above = Pose(target.position + [0, 0, kp.approach], target.quat)
            if (r := self.move_to(above, speed=kp.speed)) is not None:
                return f"approach:{r}"
            if grip_above and closing != self.grip_closed:
                self.set_gripper(closing)
            if (r := self.move_to(target, straight=kp.straight, speed=kp.speed)) is not None:
                return f"descend:{r}"
        elif (r := self.move_to(target, straight=kp.straight, speed=kp.speed)) is not None:
            return f"move:{r}"
        if kp.hold > 0:
            self.hold(kp.hold)
        if not kp.push and closing != self.grip_closed:
            self.set_gripper(closing)
            if closing and self.finger_width() < EMPTY_GRASP_WIDTH:
                return "grasp:empty"
        if kp.retreat > 0:
            up = Pose(target.position + [0, 0, kp.retreat], target.quat)
            if (r := self.move_to(up)) is not None:
                return f"retreat:{r}"
        if kp.push and not grip_above and closing != self.grip_closed:
            self.set_gripper(closing)
        return None


def _poses_of(kp: Keypoint) -> list[Pose]:
    """The TCP poses a keypoint visits: above it (approach), at it, above it again (retreat)."""
    target = kp.tcp_pose()
    lifts = [h for h in (kp.approach, kp.retreat) if h > 0]
    return [target, *(Pose(target.position + [0.0, 0.0, h], target.quat) for h in lifts)]
