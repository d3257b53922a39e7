"""open-door (VLMbench "door"): swing open a cupboard's hinged door by its handle."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence
from cliport6d.geometry import Pose, euler_to_quat, quat_multiply, wrap_angle
from cliport6d.sim.articulations import CupboardSpec, build_cupboard, pinched
from cliport6d.sim.scene import ROBOT_BASE_POSITION
from cliport6d.task import Task, register_task

SPEC = CupboardSpec()
# Side grasp of the vertical bar handle: the top-down grasp pitched -90 deg (tool horizontal).
SIDE_QUAT = euler_to_quat(np.array([0.0, -np.pi / 2, 0.0]))
MIN_RADIAL_OFFSET = np.deg2rad(30.0)  # tool yaw kept this far from the direction from the robot base
PRE_GRASP = 0.10
BACK_OFF = 0.05
OPEN_GOAL = np.deg2rad(65.0)   # the oracle swings the door this far
RISE_CLEARANCE = 0.08         # the hand rises this far above the cupboard before going home
ARC_STEPS = 3                  # straight segments approximating the handle's arc


def _radial(xy) -> float:
    return float(np.arctan2(xy[1] - ROBOT_BASE_POSITION[1], xy[0] - ROBOT_BASE_POSITION[0]))


@register_task("open-door")
class OpenDoor(Task):
    """Open the cupboard's door.

    **Scene:** a cupboard (one articulation: carcass + a door on a revolute joint with a vertical
    bar handle near its free edge, 30 x 20 x 39.5 cm) facing the robot; the door starts closed.

    **Randomisations:** the hinge side (left / right), the cupboard's position (front at x in
    [0.0, 0.04], y in [-0.1, 0.1]) and yaw (front square to the line from the robot base to the
    handle, turned a further 5-20 deg towards the hinge side, so the wrist swings away from its
    joint limits as the door opens), the door's colour shade.

    **Instruction:** "open the door".

    **Success:** the hinge angle (read from the simulator) is at least 45 deg. **Reward:** 1 on
    success; otherwise 0.3 once the handle has been grasped (kept for the episode) + 0.5 x
    angle / 45 deg. ``max_steps`` = 2.

    **Oracle** (one action, 8 keypoints): in front of the handle, onto the bar and close, three
    straight segments along the handle's arc to 65 deg (the tool turning with the door), open,
    back off, rise above the cupboard (so the way home passes over the open door).
    """

    max_steps = 2
    open_threshold = np.deg2rad(45.0)

    def _load_objects(self, rng, options):
        hs = int(rng.choice([-1, 1]))
        front_x = float(rng.uniform(0.0, 0.04))
        y = float(rng.uniform(-0.1, 0.1))
        # The handle (free edge) lies on the world side opposite the hinge's: cupboard +y is world -y.
        handle_xy = np.array([front_x - SPEC.handle_standoff, y + hs * (SPEC.width / 2 - SPEC.handle_inset)])
        dyaw = _radial(handle_xy) + hs * float(rng.uniform(np.deg2rad(5), np.deg2rad(20)))
        yaw = np.pi + dyaw
        centre = np.array([front_x + SPEC.depth / 2 * np.cos(dyaw), y + SPEC.depth / 2 * np.sin(dyaw), 0.0])
        pose = Pose(centre, [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
        shade = float(rng.uniform(0.85, 1.1))
        door = tuple(min(1.0, c * shade) for c in (0.45, 0.55, 0.72)) + (1.0,)
        self.cupboard = build_cupboard(self.scene, "cupboard", pose, SPEC, hinge_side=hs, door_color=door)
        self.episode = {"hinge_side": "left" if hs > 0 else "right",
                        "cupboard_xy_yaw": [round(float(centre[0]), 4), round(float(centre[1]), 4), round(float(yaw), 4)]}

    def _initialize_objects(self, rng, options):
        self.cupboard.set_angle(0.0)
        self._grasped = False

    def instruction(self) -> str:
        return "open the door"

    def door_angle(self) -> float:
        """Hinge angle in radians (0 = closed), read from the simulator."""
        return self.cupboard.angle()

    def handle_grasped(self) -> bool:
        return pinched(self.agent, self.cupboard.door)

    def observe_progress(self) -> None:
        if not getattr(self, "_grasped", True):
            self._grasped = self.handle_grasped()

    def reward(self) -> float:
        p = float(np.clip(self.door_angle() / self.open_threshold, 0.0, 1.0))
        if p >= 1.0:
            return 1.0
        return float(min(0.3 * self._grasped + 0.5 * p, 0.99))

    # ---- oracle ---------------------------------------------------------------------------------------
    def grasp_yaw(self, angle: float) -> float:
        """Tool yaw gripping the handle with the door at ``angle``: into the door, turned (at the
        start) at least MIN_RADIAL_OFFSET away from the direction from the robot base, and then
        turning with the door."""
        cb = self.cupboard
        inward0 = cb.door_yaw(0.0) + np.pi
        e0 = float(wrap_angle(inward0 - _radial(cb.handle_position(0.0))))
        turn = cb.hinge_side * max(0.0, MIN_RADIAL_OFFSET - cb.hinge_side * e0)
        return float(cb.door_yaw(angle) + np.pi + turn)

    def door_action(self, goal: float) -> KeypointSequence:
        cb = self.cupboard
        a0 = cb.angle()
        kps = []
        for i, a in enumerate(np.linspace(a0, goal, ARC_STEPS + 1)):
            yaw = self.grasp_yaw(a)
            q = quat_multiply(euler_to_quat(np.array([0.0, 0.0, yaw])), SIDE_QUAT)
            tool = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            bar = cb.handle_position(a)
            if i == 0:
                kps += [Keypoint(bar - PRE_GRASP * tool, q, gripper=GRIPPER_OPEN),
                        Keypoint(bar, q, gripper=GRIPPER_CLOSED, straight=True)]
            else:
                kps.append(Keypoint(bar, q, gripper=GRIPPER_CLOSED, straight=True))
        back = kps[-1].position - BACK_OFF * tool
        kps += [kps[-1].with_(gripper=GRIPPER_OPEN, straight=False),
                Keypoint(back, kps[-1].quat, gripper=GRIPPER_OPEN),
                # Rise above the cupboard so the way home passes over the open door, not through it.
                Keypoint(np.array([back[0], back[1], SPEC.height + RISE_CLEARANCE]), kps[-1].quat, gripper=GRIPPER_OPEN)]
        return KeypointSequence(kps)

    def oracle(self) -> KeypointSequence | None:
        if self.success():
            return None
        return self.door_action(OPEN_GOAL)
