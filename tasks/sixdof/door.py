"""The door tasks (VLMbench "door"): open or close a hinged door by its handle: a cupboard's, a
microwave's, a fridge's."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence
from cliport6d.geometry import Pose, euler_to_quat, quat_multiply, wrap_angle
from cliport6d.sim.articulations import CupboardSpec, build_cupboard, pinched
from cliport6d.sim.scene import ROBOT_BASE_POSITION
from cliport6d.task import Task, register_task

CUPBOARD = CupboardSpec()
# A countertop microwave: wide, squat, on short feet, a shorter handle.
MICROWAVE = CupboardSpec(width=0.36, depth=0.26, plinth=0.02, door_height=0.20, handle_inset=0.035,
                         handle_standoff=0.045, handle_length=0.08)
# A bar fridge: narrow and tall, a long handle.
FRIDGE = CupboardSpec(width=0.26, depth=0.22, plinth=0.03, door_height=0.46, handle_inset=0.035,
                      handle_length=0.18)
# Side grasp of the vertical bar handle: the top-down grasp pitched -90 deg (tool horizontal).
SIDE_QUAT = euler_to_quat(np.array([0.0, -np.pi / 2, 0.0]))
# Tool yaw kept this far from the direction from the robot base (the Panda's wrist nears its limits
# when the tool points straight away from it); closing needs more: the arc ends with the door shut.
MIN_RADIAL_OFFSET = {"open": np.deg2rad(30.0), "close": np.deg2rad(50.0)}
PRE_GRASP = 0.10
BACK_OFF = 0.05
OPEN_GOAL = np.deg2rad(65.0)   # the oracle swings the door this far
# close-door: the door starts open this far; wider and the arm's way to the handle's outer side
# sweeps through the door
CLOSE_START = (np.deg2rad(30.0), np.deg2rad(45.0))
RISE_CLEARANCE = 0.08         # the hand rises this far above the cupboard before going home
ARC_STEPS = 3                  # straight segments approximating the handle's arc


def _radial(xy) -> float:
    return float(np.arctan2(xy[1] - ROBOT_BASE_POSITION[1], xy[0] - ROBOT_BASE_POSITION[0]))


class DoorTask(Task):
    """Shared scene of the door tasks: one hinged-door articulation (``cliport6d.sim.articulations``)
    facing the robot. Subclasses set ``door_spec`` (its dimensions), ``hinge_sides``, ``start_angle``
    (the door's opening at reset) and the goal (``reward``, ``oracle``)."""

    max_steps = 2
    door_spec: CupboardSpec = CUPBOARD
    hinge_sides: tuple[int, ...] = (-1, 1)  # +1: hinge on the articulation's +y edge (world -y, the robot's right)
    door_rgb = (0.45, 0.55, 0.72)
    body_rgb = (0.55, 0.62, 0.70)
    thing = "door"  # what the instruction calls it
    action = "open"

    def _load_objects(self, rng, options):
        s = self.door_spec
        hs = int(rng.choice(self.hinge_sides))
        front_x = float(rng.uniform(0.0, 0.04))
        y = float(rng.uniform(-0.1, 0.1))
        # The handle (free edge) lies on the world side opposite the hinge's: cupboard +y is world -y.
        handle_xy = np.array([front_x - s.handle_standoff, y + hs * (s.width / 2 - s.handle_inset)])
        dyaw = _radial(handle_xy) + hs * float(rng.uniform(np.deg2rad(5), np.deg2rad(20)))
        yaw = np.pi + dyaw
        centre = np.array([front_x + s.depth / 2 * np.cos(dyaw), y + s.depth / 2 * np.sin(dyaw), 0.0])
        pose = Pose(centre, [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
        shade = float(rng.uniform(0.85, 1.1))
        door = tuple(min(1.0, c * shade) for c in self.door_rgb) + (1.0,)
        self.cupboard = build_cupboard(self.scene, "cupboard", pose, s, hinge_side=hs, door_color=door,
                                       body_color=(*self.body_rgb, 1.0))
        self._start_angle = self.start_angle(rng)
        # "left" / "right" as the robot sees it (it faces the front)
        self.episode = {"hinge_side": "left" if hs < 0 else "right", "start_angle": round(self._start_angle, 4),
                        "cupboard_xy_yaw": [round(float(centre[0]), 4), round(float(centre[1]), 4), round(float(yaw), 4)]}

    def start_angle(self, rng) -> float:
        """The door's opening at reset (radians)."""
        return 0.0

    def _initialize_objects(self, rng, options):
        self.cupboard.set_angle(self._start_angle)
        self._grasped = False

    def door_angle(self) -> float:
        """Hinge angle in radians (0 = closed), read from the simulator."""
        return self.cupboard.angle()

    def handle_grasped(self) -> bool:
        return pinched(self.agent, self.cupboard.door)

    def observe_progress(self) -> None:
        if not getattr(self, "_grasped", True):
            self._grasped = self.handle_grasped()

    def progress(self) -> float:
        """Fraction of the way from the start to the goal, in [0, 1] (1 = the goal is reached)."""
        raise NotImplementedError

    def reward(self) -> float:
        p = self.progress()
        if p >= 1.0:
            return 1.0
        return float(min(0.3 * self._grasped + 0.5 * p, 0.99))

    def object_roles(self) -> dict[str, list]:
        return {"door": [self.cupboard.door]}

    # ---- oracle ---------------------------------------------------------------------------------------
    def grasp_yaw(self, angle: float) -> float:
        """Tool yaw gripping the handle with the door at ``angle``: into the door, turned (at the
        closed angle) at least MIN_RADIAL_OFFSET away from the direction from the robot base, and
        turning with the door."""
        cb = self.cupboard
        inward0 = cb.door_yaw(0.0) + np.pi
        e0 = float(wrap_angle(inward0 - _radial(cb.handle_position(0.0))))
        turn = cb.hinge_side * max(0.0, MIN_RADIAL_OFFSET[self.action] - cb.hinge_side * e0)
        return float(cb.door_yaw(angle) + np.pi + turn)

    def door_action(self, goal: float) -> KeypointSequence:
        """Grasp the handle, swing the door to ``goal`` radians along the handle's arc, let go,
        back off and rise above the articulation (so the way home passes over the door)."""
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
                Keypoint(np.array([back[0], back[1], self.door_spec.height + RISE_CLEARANCE]), kps[-1].quat, gripper=GRIPPER_OPEN)]
        return KeypointSequence(kps)


@register_task("open-door")
class OpenDoor(DoorTask):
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

    open_threshold = np.deg2rad(45.0)

    def instruction(self) -> str:
        return f"open the {self.thing}"

    def progress(self) -> float:
        return float(np.clip(self.door_angle() / self.open_threshold, 0.0, 1.0))

    def oracle(self) -> KeypointSequence | None:
        if self.success():
            return None
        return self.door_action(OPEN_GOAL)


@register_task("close-door")
class CloseDoor(DoorTask):
    """Close the cupboard's open door.

    **Scene / randomisations:** as ``open-door``, with the door starting open by an angle drawn
    from [30, 45] deg.

    **Instruction:** "close the door".

    **Success:** the hinge angle (read from the simulator) is at most 10 deg. **Reward:** 1 on
    success; otherwise 0.3 once the handle has been grasped (kept for the episode) + 0.5 x the
    fraction of the way from the start angle to 10 deg. ``max_steps`` = 2.

    **Oracle** (one action, 8 keypoints): as ``open-door``'s, along the arc from the start angle
    back to 0.
    """

    action = "close"
    close_threshold = np.deg2rad(10.0)

    def start_angle(self, rng) -> float:
        return float(rng.uniform(*CLOSE_START))

    def instruction(self) -> str:
        return f"close the {self.thing}"

    def progress(self) -> float:
        span = self._start_angle - self.close_threshold
        return float(np.clip((self._start_angle - self.door_angle()) / span, 0.0, 1.0))

    def oracle(self) -> KeypointSequence | None:
        if self.success():
            return None
        return self.door_action(0.0)


@register_task("open-door-microwave")
class OpenMicrowave(OpenDoor):
    """Open the microwave.

    **Scene:** a countertop microwave (``MICROWAVE``: 36 x 26 x 23.5 cm on 2 cm feet, an 8 cm bar
    handle) facing the robot, its door hinged on the robot's left as microwaves are; the door
    starts closed. **Randomisations:** as ``open-door`` except the hinge side (always the left), a
    grey-white body and a dark door. **Instruction:** "open the microwave".
    **Success / reward / oracle:** as ``open-door`` (45 deg; the oracle swings it to 65 deg).
    """

    door_spec = MICROWAVE
    hinge_sides = (-1,)
    door_rgb = (0.22, 0.24, 0.26)
    body_rgb = (0.86, 0.86, 0.84)
    thing = "microwave"


@register_task("open-door-fridge")
class OpenFridge(OpenDoor):
    """Open the fridge.

    **Scene:** a bar fridge (``FRIDGE``: 26 x 22 x 50.5 cm, an 18 cm bar handle) facing the robot;
    the door starts closed. **Randomisations:** as ``open-door`` (hinge side left / right, pose,
    shade), a white body and door. **Instruction:** "open the fridge".
    **Success / reward / oracle:** as ``open-door`` (45 deg; the oracle swings it to 65 deg).
    """

    door_spec = FRIDGE
    door_rgb = (0.93, 0.93, 0.95)
    body_rgb = (0.80, 0.82, 0.84)
    thing = "fridge"
