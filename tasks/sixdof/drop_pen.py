"""drop-pen (VLMbench "drop_pen"): pick up a pen lying on the table and drop it, upright, into the named holder."""

from __future__ import annotations

import numpy as np
import sapien

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence
from cliport6d.colors import SEEN_COLORS, goal_colors, rgba
from cliport6d.geometry import Pose, euler_to_quat, wrap_angle
from cliport6d.named_objects import relative_roles, spread_along_y
from cliport6d.sim.gripper import GRASP_BELOW_TOP, HOME_YAW, in_wrist_range
from cliport6d.sim.holders import (PEN_LENGTH, PEN_WIDTH, HolderSpec, build_holder, build_pen, lying_pen_pose,
                                   pen_axis, pen_in_holder)
from cliport6d.sim.layout import Layout
from cliport6d.sim.objects import actor_pose
from cliport6d.sim.scene import ROBOT_BASE_POSITION
from cliport6d.task import LiftCredit, Task, register_task

HOLDER = HolderSpec(inner_radius=0.03, height=0.09)       # the colour and relative variants' holders
SIZES = {"smaller": HolderSpec(inner_radius=0.027, height=0.085), "larger": HolderSpec(inner_radius=0.037, height=0.105)}
# A pen standing in a holder leans at most HolderSpec.max_lean (26-31 deg for these holders), so
# every pen that came to rest inside counts as upright; one lying across the rim does not.
MAX_TILT = np.deg2rad(35.0)
PEN_BODY = (0.12, 0.16, 0.38, 1.0)  # navy barrel, near-black cap: no holder colour
PEN_CAP = (0.04, 0.04, 0.05, 1.0)
# The pen's footprint for the layout: its half length and a margin that also holds the open fingers
# at either grasp (6.6 cm beside the axis, 2 cm from the centre), so they descend clear of the walls.
PEN_CLEARANCE_RADIUS = PEN_LENGTH / 2 + 0.015
HOLDER_MARGIN = 0.015
GRASP_FROM_END = 0.05       # TCP this far from the pen's end along its axis: near the centre, the pen barely pivots in the grip
GRASP_Z = PEN_WIDTH - GRASP_BELOW_TOP
ABOVE = 0.08                # the approach keypoint above the grasp
HANG = PEN_LENGTH - GRASP_FROM_END  # how far the hanging pen reaches below the TCP
DROP_CLEARANCE = 0.01       # the hanging pen's bottom this far above the highest rim while carried and at release
RISE = 0.08                 # after the release, straight up: the way home starts well above the pen
LIFT_CREDIT = 0.4
# The horizontal tool reaches everywhere in the workspace at 20 cm with yaws 30-90 deg clockwise from
# the direction from the robot base (measured: the inverse kinematics on a 4 x 5 grid); the oracle
# keeps within TOOL_YAW_OFFSET +- TOOL_YAW_SLACK of it. On single tries at test seeds 0-49 of each
# variant, -60 +- 25 deg failed 7 of 150 and these 2 (turns and carries that took joint-space detours).
TOOL_YAW_OFFSET = np.deg2rad(-45.0)
TOOL_YAW_SLACK = np.deg2rad(15.0)


def _radial(xy) -> float:
    return float(np.arctan2(xy[1] - ROBOT_BASE_POSITION[1], xy[0] - ROBOT_BASE_POSITION[0]))


@register_task("drop-pen-color")
class DropPenColor(LiftCredit, Task):
    """Put the pen lying on the table into the holder of the named colour.

    **Scene:** a pen (octagonal barrel 14 cm long, 1.4 cm thick, dark cap at one end) lying on the
    table and 2-3 static open pen holders (cups 6 cm wide inside, 9 cm tall) of distinct colours.

    **Randomisations:** the number of holders, their colours (from the variant's goal colours for
    the split), which is named, the holders' positions, the pen's position and yaw.

    **Instruction:** "put the pen into the {color} holder".

    **Success:** the pen stands in the named holder (read from the simulator): its centre within
    the holder's inner radius and below its rim, its axis within 35 deg of vertical (leaning on the
    wall counts). A pen in another holder is a failure. **Reward:** 1 on success; otherwise 0.4 once
    the pen has been grasped and lifted 3 cm (kept for the episode), 0 before. ``max_steps`` = 2.

    **Oracle** (one action, 6 keypoints): above one end of the pen, top-down grasp across the pen
    5 cm from that end (close), lift, turn the tool 90 deg about the fingers' closing axis (the tool
    horizontal, the pen hanging vertically below the TCP), carry it above the holder (its bottom
    1 cm above the highest rim) and open there (the pen drops in), rise 8 cm (so the way home
    starts well above the pen). The horizontal tool points ``TOOL_YAW_OFFSET`` (+- ``TOOL_YAW_SLACK``)
    from the direction from the robot base, at the turn and at the release alike as far as the
    slack allows, so the carry is a straight move; the grasped end is the one towards that yaw.
    """

    max_steps = 2

    # ---- scene ---------------------------------------------------------------------------------------
    def _holders(self, rng) -> tuple[list[HolderSpec], list[str]]:
        """(specs, colours) of the holders, the named one first."""
        n = int(rng.randint(2, 4))
        colours = rng.choice(list(goal_colors(self.variant, self.split)), n, replace=False).tolist()
        return [HOLDER] * n, colours

    def _place_holders(self, rng, layout: Layout, specs: list[HolderSpec]) -> list[np.ndarray]:
        return [layout.place_disc(rng, s.outer_radius, margin=HOLDER_MARGIN) for s in specs]

    def _load_objects(self, rng, options):
        specs, colours = self._holders(rng)
        layout = Layout()
        xys = self._place_holders(rng, layout, specs)
        self.holder_specs = specs
        self.holders = [build_holder(self.scene, s, rgba(c), f"holder{i}", Pose([*xy, 0.0], [1, 0, 0, 0]))
                        for i, (s, c, xy) in enumerate(zip(specs, colours, xys))]
        self.target = 0
        self.pen_xy = layout.place_disc(rng, PEN_CLEARANCE_RADIUS, margin=HOLDER_MARGIN)
        self.pen_yaw = float(rng.uniform(-np.pi, np.pi))
        self.pen = build_pen(self.scene, PEN_BODY, PEN_CAP, "pen", lying_pen_pose(self.pen_xy, self.pen_yaw))
        self.episode = {"holder_colors": colours, "holder_radii": [s.inner_radius for s in specs],
                        "holder_heights": [s.height for s in specs], "target_color": colours[0],
                        "pen_xy_yaw": [round(float(self.pen_xy[0]), 4), round(float(self.pen_xy[1]), 4),
                                       round(self.pen_yaw, 4)]}

    def _initialize_objects(self, rng, options):
        p = lying_pen_pose(self.pen_xy, self.pen_yaw)
        self.pen.set_pose(sapien.Pose(p=p.position.tolist(), q=p.quat.tolist()))
        super()._initialize_objects(rng, options)

    def lift_actor(self):
        return self.pen

    # ---- language, state, reward ------------------------------------------------------------------
    def target_phrase(self) -> str:
        return f"{self.episode['target_color']} holder"

    def instruction(self) -> str:
        return f"put the pen into the {self.target_phrase()}"

    def pen_in(self, holder: int) -> bool:
        """The pen stands in holder ``holder`` (read from the simulator)."""
        return pen_in_holder(self.pen, self.holders[holder], self.holder_specs[holder], MAX_TILT)

    def reward(self) -> float:
        if self.pen_in(self.target):
            return 1.0
        return LIFT_CREDIT * float(self._lifted)

    def object_roles(self) -> dict[str, list]:
        return {"pen": [self.pen], "goal holder": [self.holders[self.target]],
                "other holder": [h for i, h in enumerate(self.holders) if i != self.target]}

    # ---- oracle ---------------------------------------------------------------------------------------
    def oracle(self) -> KeypointSequence | None:
        if self.success():
            return None
        if abs(pen_axis(self.pen)[2]) > 0.2 or actor_pose(self.pen).position[2] > PEN_WIDTH:  # not lying on the table
            return None
        return self.drop_action(self.target)

    def drop_action(self, holder: int) -> KeypointSequence:
        """Grasp the pen near an end, turn it to hang vertically, release it above holder ``holder``."""
        pen = actor_pose(self.pen)
        axis = pen_axis(self.pen)[:2]
        axis = axis / np.linalg.norm(axis)
        goal_xy = actor_pose(self.holders[holder]).position[:2]
        # The horizontal tool's yaws at the turn and at the release: TOOL_YAW_OFFSET from the direction
        # from the robot base (give or take TOOL_YAW_SLACK), as alike as that allows, so the carry
        # between them barely turns the tool axis (a straight move, no joint-space detour).
        r_pen, r_goal = _radial(pen.position[:2]), _radial(goal_xy)
        d = float(wrap_angle(r_goal - r_pen))
        want = r_pen + TOOL_YAW_OFFSET + float(np.clip(d / 2, -TOOL_YAW_SLACK, TOOL_YAW_SLACK))
        drop_want = r_goal + TOOL_YAW_OFFSET + float(np.clip(-d / 2, -TOOL_YAW_SLACK, TOOL_YAW_SLACK))
        # Grasp the end towards ``want``: the wrist then turns by at most 90 deg about the vertical.
        tool = axis if np.cos(np.arctan2(axis[1], axis[0]) - want) >= 0 else -axis
        tool_yaw = float(np.arctan2(tool[1], tool[0]))
        grasp_xy = pen.position[:2] + tool * (PEN_LENGTH / 2 - GRASP_FROM_END)
        # Top-down grasp across the pen: a yaw along the pen's axis (either way), in the wrist's range.
        yaws = [float(np.mod(tool_yaw + k * np.pi, 2 * np.pi)) for k in (0, 1)]
        yaw = min([y for y in yaws if in_wrist_range(y)] or yaws, key=lambda y: abs(y - HOME_YAW))
        # Pitching the top-down grasp by -90 deg points the tool along (cos yaw, sin yaw) and swings the
        # pen's part behind the TCP (the far end) down; when the grasp yaw is the other way round,
        # +90 deg does the same with the tool along -(cos yaw, sin yaw).
        aligned = np.cos(yaw - tool_yaw) > 0
        pitch = -np.pi / 2 if aligned else np.pi / 2
        turn_yaw = yaw + float(wrap_angle(want - yaw if aligned else want + np.pi - yaw))
        drop_yaw = turn_yaw + float(wrap_angle(drop_want - want))
        down = euler_to_quat(np.array([0.0, 0.0, yaw]))
        turned = euler_to_quat(np.array([0.0, pitch, turn_yaw]))
        dropping = euler_to_quat(np.array([0.0, pitch, drop_yaw]))
        carry_z = max(s.height for s in self.holder_specs) + DROP_CLEARANCE + HANG
        release = np.array([*goal_xy, carry_z])
        kp = Keypoint
        return KeypointSequence((
            kp([*grasp_xy, GRASP_Z + ABOVE], down, gripper=GRIPPER_OPEN),
            kp([*grasp_xy, GRASP_Z], down, gripper=GRIPPER_CLOSED),
            kp([*grasp_xy, carry_z], down, gripper=GRIPPER_CLOSED, straight=True),
            kp([*grasp_xy, carry_z], turned, gripper=GRIPPER_CLOSED),
            kp(release, dropping, gripper=GRIPPER_OPEN),  # carried closed, opened on arrival
            kp(release + [0.0, 0.0, RISE], dropping, gripper=GRIPPER_OPEN),
        ))


@register_task("drop-pen-size")
class DropPenSize(DropPenColor):
    """Put the pen into the larger (or the smaller) of two holders of one colour.

    **Scene:** as ``drop-pen-color``, with two holders of the same seen colour, one smaller (5.4 cm
    wide inside, 8.5 cm tall) and one larger (7.4 cm wide, 10.5 cm tall), so size is the only cue.
    **Randomisations:** which size is named, the colour, the positions, the pen's yaw.
    **Instruction:** "put the pen into the {larger|smaller} holder". **Success / reward / oracle:**
    as ``drop-pen-color``, for the named holder.
    """

    def _holders(self, rng):
        colour = str(rng.choice(list(SEEN_COLORS)))
        which = str(rng.choice(sorted(SIZES)))
        other = next(k for k in SIZES if k != which)
        self._size = which
        return [SIZES[which], SIZES[other]], [colour, colour]

    def _load_objects(self, rng, options):
        super()._load_objects(rng, options)
        self.episode["target_size"] = self._size

    def target_phrase(self) -> str:
        return f"{self.episode['target_size']} holder"


@register_task("drop-pen-relative")
class DropPenRelative(DropPenColor):
    """Put the pen into the holder to the left (or right) of the holder of a named colour.

    **Scene:** as ``drop-pen-color``, with three holders of distinct seen colours spread along y
    (consecutive centres at least ``MIN_GAP`` apart in y, so the neighbour on either side is
    unambiguous); the named reference is the middle one. Left and right are the robot's: it stands
    at -x facing +x, so its left is +y. **Randomisations:** the side, colours, positions, the pen's
    yaw. **Instruction:** "put the pen into the holder to the {left|right} of the {color} holder".
    **Success / reward / oracle:** as ``drop-pen-color``, for the neighbour.
    """

    MIN_GAP = 0.1

    def _holders(self, rng):
        return [HOLDER] * 3, rng.choice(list(SEEN_COLORS), 3, replace=False).tolist()

    def _place_holders(self, rng, layout: Layout, specs):
        placed = spread_along_y(layout, lambda t: [(xy, 0.0) for xy in super(DropPenRelative, self)._place_holders(rng, t, specs)],
                                self.MIN_GAP, "holders")
        self._side, target, reference = relative_roles(rng, placed)
        rest = [i for i in range(len(placed)) if i not in (target, reference)]
        return [placed[i][0] for i in (target, reference, *rest)]  # named, reference, the other

    def _load_objects(self, rng, options):
        super()._load_objects(rng, options)
        self.episode.update(side=self._side, reference_color=self.episode["holder_colors"][1])

    def target_phrase(self) -> str:
        return f"holder to the {self.episode['side']} of the {self.episode['reference_color']} holder"
