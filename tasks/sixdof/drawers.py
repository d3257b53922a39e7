"""open-drawer / close-drawer (VLMbench "drawer"): pull out or push in the named drawer of a cabinet."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence
from cliport6d.geometry import Pose, euler_to_quat, quat_multiply, wrap_angle
from cliport6d.sim.articulations import DRAWER_NAMES, CabinetSpec, build_cabinet, pinched
from cliport6d.sim.scene import ROBOT_BASE_POSITION
from cliport6d.task import Task, register_task

SPEC = CabinetSpec()
# Side grasp: the top-down grasp pitched -90 deg (tool axis horizontal, fingers closing horizontally
# around the vertical handle bar).
SIDE_QUAT = euler_to_quat(np.array([0.0, -np.pi / 2, 0.0]))
# The Panda's wrist is near its joint limits when the tool points straight away from the base; the
# oracle turns the tool (about the vertical bar) until it is this far from that direction.
MIN_RADIAL_OFFSET = np.deg2rad(30.0)
# Before closing on the bar the TCP waits PRE_GRASP_UP above and PRE_GRASP_BACK behind it (along the
# tool axis), then moves onto it in a straight line: the fingers pass behind the bar's top and stay
# clear of the handle above (handles are 7 cm long on a 12 cm pitch); straight back would start
# too near the robot.
PRE_GRASP_UP = 0.055
PRE_GRASP_BACK = 0.04
# Metres back along the tool axis after releasing: an opened drawer's handle stands out in front of
# the others, so the fingertips need only clear it (near the robot, where the arm has little room);
# after closing one, the fingers must also clear the handles above before the arm goes home.
BACK_OFF = {"open": 0.035, "close": 0.08}
OPEN_GOAL = 0.14      # metres the oracle pulls a drawer out to
MOVED = 0.02          # a drawer that moved more than this was disturbed


def side_grasp_yaw(inward_yaw: float, xy: np.ndarray) -> float:
    """Tool yaw for a side grasp of a vertical bar at ``xy``, pointing roughly along ``inward_yaw``
    (into the cabinet) but at least MIN_RADIAL_OFFSET away from the direction from the robot base."""
    radial = float(np.arctan2(xy[1] - ROBOT_BASE_POSITION[1], xy[0] - ROBOT_BASE_POSITION[0]))
    e = float(wrap_angle(inward_yaw - radial))
    turn = np.sign(e if e != 0 else 1.0) * max(0.0, MIN_RADIAL_OFFSET - abs(e))
    return inward_yaw + turn


def side_grasp_quat(yaw: float) -> np.ndarray:
    return quat_multiply(euler_to_quat(np.array([0.0, 0.0, yaw])), SIDE_QUAT)


class DrawerTask(Task):
    """Shared scene of the drawer tasks; subclasses set ``action`` ("open" / "close")."""

    action = "open"
    max_steps = 2
    open_threshold = 0.12   # metres: "opened" at or beyond this
    close_threshold = 0.02  # metres: "closed" at or below this

    def _load_objects(self, rng, options):
        self.target_name = str(rng.choice(DRAWER_NAMES))
        front_x = float(rng.uniform(-0.03, 0.03))
        y = float(rng.uniform(-0.12, 0.12))
        dyaw = float(rng.uniform(-np.deg2rad(20), np.deg2rad(20)))
        yaw = np.pi + dyaw  # front faces the robot
        centre = np.array([front_x + SPEC.depth / 2 * np.cos(dyaw), y + SPEC.depth / 2 * np.sin(dyaw), 0.0])
        pose = Pose(centre, [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
        shade = float(rng.uniform(0.85, 1.05))
        body = tuple(min(1.0, c * shade) for c in (0.75, 0.62, 0.48)) + (1.0,)
        self.cabinet = build_cabinet(self.scene, "cabinet", pose, SPEC, body_color=body)
        if self.action == "close":
            self.start_qpos = {n: 0.0 for n in DRAWER_NAMES}
            self.start_qpos[self.target_name] = float(rng.uniform(0.10, 0.15))
        else:
            self.start_qpos = {n: 0.0 for n in DRAWER_NAMES}
        self.episode = {"drawer": self.target_name, "action": self.action,
                        "cabinet_xy_yaw": [round(float(centre[0]), 4), round(y, 4), round(float(yaw), 4)],
                        "start_qpos": dict(self.start_qpos)}

    def _initialize_objects(self, rng, options):
        self.cabinet.set_qpos(self.start_qpos)
        self._grasped = False

    # ---- language, state, reward ------------------------------------------------------------------
    def instruction(self) -> str:
        return f"{self.action} the {self.target_name} drawer"

    def drawer_qpos(self) -> dict[str, float]:
        """Each drawer's opening in metres, read from the simulator."""
        return self.cabinet.qpos()

    def handle_grasped(self, name: str | None = None) -> bool:
        """Both fingers press on drawer ``name``'s link (its handle) from opposite sides."""
        return pinched(self.agent, self.cabinet.links[name or self.target_name])

    def observe_progress(self) -> None:
        if not getattr(self, "_grasped", True):
            self._grasped = self.handle_grasped()

    def progress(self, q: dict[str, float]) -> float:
        if self.action == "open":
            return float(np.clip(q[self.target_name] / self.open_threshold, 0.0, 1.0))
        q0 = self.start_qpos[self.target_name]
        return float(np.clip((q0 - q[self.target_name]) / (q0 - self.close_threshold), 0.0, 1.0))

    def disturbed(self, q: dict[str, float]) -> bool:
        return any(abs(q[n] - self.start_qpos[n]) > MOVED for n in DRAWER_NAMES if n != self.target_name)

    def reward(self) -> float:
        q = self.drawer_qpos()
        p, bad = self.progress(q), self.disturbed(q)
        if p >= 1.0 and not bad:
            return 1.0
        return float(min(0.3 * self._grasped + (0.0 if bad else 0.5 * p), 0.99))

    # ---- oracle ---------------------------------------------------------------------------------------
    def drawer_action(self, name: str, goal_opening: float) -> KeypointSequence:
        """Grasp drawer ``name``'s handle, slide it to ``goal_opening`` along its joint, let go."""
        cab = self.cabinet
        axis = cab.axis()
        bar = cab.handle_position(name)
        goal = cab.handle_position(name, goal_opening)
        yaw = side_grasp_yaw(float(np.arctan2(-axis[1], -axis[0])), bar)
        q = side_grasp_quat(yaw)
        tool = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        kp = Keypoint
        return KeypointSequence((
            kp(bar + [0.0, 0.0, PRE_GRASP_UP] - PRE_GRASP_BACK * tool, q, gripper=GRIPPER_OPEN),
            kp(bar, q, gripper=GRIPPER_CLOSED, straight=True),    # onto the bar, then close
            kp(goal, q, gripper=GRIPPER_CLOSED, straight=True),   # along the joint axis, holding the handle
            kp(goal, q, gripper=GRIPPER_OPEN),
            kp(goal - BACK_OFF[self.action] * tool, q, gripper=GRIPPER_OPEN),
        ))

    def oracle(self) -> KeypointSequence | None:
        if self.success():
            return None
        goal = OPEN_GOAL if self.action == "open" else 0.0
        return self.drawer_action(self.target_name, goal)


@register_task("open-drawer")
class OpenDrawer(DrawerTask):
    """Open the named drawer of a three-drawer cabinet.

    **Scene:** a cabinet (one articulation: carcass + three drawers on prismatic joints with
    vertical bar handles, 36 x 22 x 41.5 cm) facing the robot; all drawers start closed.

    **Randomisations:** which drawer is named (top / middle / bottom), the cabinet's position
    (front at x in [-0.03, 0.03], y in [-0.12, 0.12]) and yaw (+-20 deg), its wood shade.

    **Instruction:** "open the {top|middle|bottom} drawer".

    **Success:** the named drawer's joint (read from the simulator) is open >= 0.12 m (of 0.18)
    while no other drawer moved more than 2 cm. **Reward:** 1 on success; otherwise 0.3 once the
    named drawer's handle has been grasped (kept for the episode) + 0.5 x progress towards the
    threshold (0 if another drawer was disturbed). ``max_steps`` = 2.

    **Oracle** (one action, 5 keypoints): above and behind the handle (tool horizontal), onto the
    bar and close, pull along the joint axis to 0.14 m (straight line), open, back off.
    """

    action = "open"


@register_task("close-drawer")
class CloseDrawer(DrawerTask):
    """Close the named (open) drawer of a three-drawer cabinet.

    **Scene:** as open-drawer; the named drawer starts open by 0.10-0.15 m, the others closed.

    **Randomisations:** which drawer is named, its initial opening, the cabinet's position and yaw,
    its wood shade.

    **Instruction:** "close the {top|middle|bottom} drawer".

    **Success:** the named drawer's joint (read from the simulator) is at most 0.02 m open while no
    other drawer moved more than 2 cm. **Reward:** 1 on success; otherwise 0.3 once its handle has
    been grasped + 0.5 x progress (0 if another drawer was disturbed). ``max_steps`` = 2.

    **Oracle** (one action, 5 keypoints): above and behind the handle, onto the bar and close, push along
    the joint axis to 0 m, open, back off.
    """

    action = "close"
