"""align-rope (CLIPort / Ravens' align-rope): lay a deformable rope along the open side of a square outline."""

from __future__ import annotations

from types import MappingProxyType

import numpy as np
import sapien

from cliport6d.actions import KeypointSequence, pick_place
from cliport6d.colors import rgba
from cliport6d.geometry import wrap_angle
from cliport6d.sim.gripper import FINGER_HALF_WIDTH, GRIPPER_MAX_OPENING
from cliport6d.sim.objects import MAX_REACH, WORKSPACE_X, WORKSPACE_Y, material, yaw_quat
from cliport6d.sim.rope import BEAD_RADIUS, BEAD_SPACING, ROPE_BEADS, build_rope, chain_centres, random_headings
from cliport6d.sim.scene import ROBOT_BASE_POSITION
from cliport6d.sim.shapes import rot2
from cliport6d.task import Task, register_task

# The square's side is the rope's length, so the rope exactly spans one side (CLIPort's layout).
SIDE = ROPE_BEADS * BEAD_SPACING
# CLIPort's pos_eps: a bead counts as aligned within 2 cm (1.6 bead spacings) of its target point.
POS_TOLERANCE = 0.02
# The outline: flat strips on the table (visual only: the rope slides over them).
MARKER_WIDTH = 0.008
MARKER_HEIGHT = 0.001
SQUARE_COLOR = "green"
ROPE_COLOR, ROPE_END_COLOR = "red", "white"  # CLIPort: red inner parts, plain end parts
# Corners in the square's frame and CLIPort's four goal sides, named in that frame.
CORNERS = np.array([[SIDE / 2, SIDE / 2], [-SIDE / 2, SIDE / 2], [SIDE / 2, -SIDE / 2], [-SIDE / 2, -SIDE / 2]])
SIDES = (((0, 1), "front left tip to front right tip"), ((0, 2), "front right tip to back right corner"),
         ((1, 3), "front left tip to back left corner"), ((3, 2), "back right corner to back left corner"))
# Oracle: grasp a bead at its centre, but no lower than this TCP height (the fingertips would meet
# the table; the planar primitive's min_z), and release it just above its resting height.
GRASP_MIN_Z = 0.01
RELEASE_ABOVE = 0.006
# CLIPort's rope primitive lifts by 2 cm (``PickPlace(height=0.02)``): the rope is dragged along the
# table, where a 10 cm lift would hang 10 cm of it off the grasped bead and pull its ends in.
LIFT = 0.02
# Where the open fingers come down, in the grasp frame (metres): up to FINGER_REACH from the TCP
# across the bead (half the Panda's 8 cm opening plus 1 cm of pad), within FINGER_HALF_WIDTH along
# it. A bead of another part of the rope there blocks a finger (the grasp closes on nothing) or is
# pinched too.
FINGER_REACH = GRIPPER_MAX_OPENING / 2 + 0.01
# Beads this close along the rope to the grasped one lie under the pads by construction.
GRASP_NEIGHBOURS = 2
# Room (metres) kept between the rope and the workspace edge when it is laid out.
ROPE_MARGIN = 0.02


def in_reach(xy: np.ndarray, margin: float = 0.0) -> bool:
    """All (N, 2) points inside the workspace (less ``margin``) and within the Panda's reach."""
    xy = np.atleast_2d(xy)
    ok_x = (xy[:, 0] >= WORKSPACE_X[0] + margin) & (xy[:, 0] <= WORKSPACE_X[1] - margin)
    ok_y = (xy[:, 1] >= WORKSPACE_Y[0] + margin) & (xy[:, 1] <= WORKSPACE_Y[1] - margin)
    reach = np.hypot(xy[:, 0] - ROBOT_BASE_POSITION[0], xy[:, 1] - ROBOT_BASE_POSITION[1]) <= MAX_REACH - margin
    return bool(np.all(ok_x & ok_y & reach))


@register_task("align-rope")
class AlignRope(Task):
    """Align the rope with the open side of a three-sided square.

    The rope is 20 capsule beads joined by universal joints (``cliport6d.sim.rope``), 25 cm long;
    the square's side is the rope's length. Three sides are drawn as flat green strips; the fourth,
    open side is the goal line, between two of the square's corners.

    **Randomisations:** the square's position and yaw (all of it in the workspace and reach); which
    of its four sides is the goal (the outline leaves that one open); the rope's start point,
    heading and bend (each half turns by up to 150 deg: C, S and hook shapes), anywhere in the
    workspace (it may lie across the outline).

    **Instruction** (goal style, CLIPort's template): "align the rope from {direction}", with
    CLIPort's corner names in the square's frame, e.g. "front left tip to front right tip".

    **Reward:** the fraction of beads within 2 cm (CLIPort's ``pos_eps``) in the plane of their
    target points, 20 points evenly spaced along the goal line (bead ``k`` at ``(k + 1/2) / 20`` of
    the way), the better of the rope's two directions (Ravens matches either end to either
    corner); read from the simulator. Moving one bead may drag others off their points, so the
    reward can drop between steps (``reward_can_fall``).

    **Success:** every bead on its point (reward 1; Ravens: within 0.01 of 1, which for 20 beads
    is all of them). 2 cm is reachable: the beads' points are as far apart as the beads, so the
    rope straightened on the line fits it to within its settling error of a few millimetres.
    ``max_steps`` = 20 (CLIPort).
    """

    max_steps = 20
    lang_style = "goal"
    reward_can_fall = True
    # A model's pick and place lifts and releases the bead as the oracle does (CLIPort's rope primitive).
    primitive_heights = MappingProxyType({"approach": LIFT, "place_clearance": BEAD_RADIUS + RELEASE_ABOVE})

    def _load_objects(self, rng, options):
        while True:
            yaw = float(rng.uniform(0, 2 * np.pi))
            centre = np.array([rng.uniform(*WORKSPACE_X), rng.uniform(*WORKSPACE_Y)])
            corners = centre + CORNERS @ rot2(yaw).T
            if in_reach(corners, margin=MARKER_WIDTH):
                break
        side = int(rng.randint(len(SIDES)))
        (ia, ib), direction = SIDES[side]
        self.line = corners[[ia, ib]]  # (2, 2) goal line ends (world xy)
        self.targets = self.line[0] + (np.arange(ROPE_BEADS)[:, None] + 0.5) / ROPE_BEADS * (self.line[1] - self.line[0])
        self.direction = direction
        self.markers = []
        for k, ((a, b), _) in enumerate(SIDES):
            if k != side:
                self.markers.append(self._build_marker(corners[a], corners[b], f"square_side{k}"))
        while True:
            headings = random_headings(rng)
            start = np.array([rng.uniform(*WORKSPACE_X), rng.uniform(*WORKSPACE_Y)])
            if in_reach(chain_centres(start, headings)[:, :2], margin=ROPE_MARGIN):
                break
        colors = [rgba(ROPE_END_COLOR if k in (0, ROPE_BEADS - 1) else ROPE_COLOR) for k in range(ROPE_BEADS)]
        self.rope = build_rope(self.scene, "rope", start, headings, colors)
        self.episode = {"direction": direction, "square_center": np.round(centre, 4).tolist(),
                        "square_yaw": round(yaw, 4), "rope_start": np.round(start, 4).tolist(),
                        "rope_headings": np.round(headings, 4).tolist()}

    def _build_marker(self, a: np.ndarray, b: np.ndarray, name: str):
        """A flat, visual-only strip from corner ``a`` to corner ``b`` (world xy), overlapping the
        neighbouring strips at the corners by half its width."""
        d = b - a
        half = [float(np.linalg.norm(d)) / 2 + MARKER_WIDTH / 2, MARKER_WIDTH / 2, MARKER_HEIGHT / 2]
        mid = (a + b) / 2
        builder = self.scene.create_actor_builder()
        builder.add_box_visual(half_size=half, material=material(rgba(SQUARE_COLOR), roughness=0.9))
        builder.initial_pose = sapien.Pose(p=[float(mid[0]), float(mid[1]), MARKER_HEIGHT / 2], q=yaw_quat(float(np.arctan2(d[1], d[0]))))
        return builder.build_kinematic(name=name)

    def _initialize_objects(self, rng, options):
        h = np.asarray(self.episode["rope_headings"])
        self.rope.lay_flat(self.episode["rope_start"], h)
        self._aim: tuple[int, int] | None = None  # (simulator step, bead) of the last grasp chosen
        self.missed = np.zeros(ROPE_BEADS, dtype=int)  # grasps of each bead that left it off its point

    def instruction(self) -> str:
        return f"align the rope from {self.direction}"

    def object_roles(self) -> dict[str, list]:
        return {"rope": list(self.rope.beads), "goal outline": self.markers}

    # ---- reward ------------------------------------------------------------------------------------
    def _matched_targets(self) -> tuple[np.ndarray, np.ndarray]:
        """The target point of every bead, (N, 2), in the rope direction that aligns more beads
        (ties: the smaller summed distance), and the beads' planar distances to them (N,)."""
        xy = self.rope.positions()[:, :2]
        best = None
        for targets in (self.targets, self.targets[::-1]):
            d = np.linalg.norm(xy - targets, axis=1)
            key = (int((d < POS_TOLERANCE).sum()), -float(d.sum()))
            if best is None or key > best[0]:
                best = (key, targets, d)
        return best[1], best[2]

    def reward(self) -> float:
        _, d = self._matched_targets()
        return float(np.mean(d < POS_TOLERANCE))

    # ---- oracle ------------------------------------------------------------------------------------
    def oracle(self) -> KeypointSequence | None:
        """Ravens' oracle for pose goals: pick the bead farthest from its target point and put it
        there, the grasp across the bead's axis and the bead laid along the goal line; end beads
        off their points go first, and beads whose grasp another part of the rope blocks
        (:meth:`_grasp_clear`) are passed over for the next, unless all are. The bead is lifted
        only ``LIFT`` (CLIPort's rope primitive; ``primitive_heights`` gives a model's actions the
        same lift and release height).

        A bead that an earlier grasp left off its point (:meth:`_note_missed`: an empty grasp, or
        the fingers pushing it aside as they came down) goes after the beads not missed, and is
        grasped, when its turn comes again, at every other try at its joint with the neighbour
        towards the rope's middle, which goes to the midpoint of their two target points: the
        descending fingers push a free end aside where the joint holds still. Without this the
        same state asks for the same grasp again: in one run the oracle missed one end bead 8
        times until the step limit."""
        targets, d = self._matched_targets()
        if np.all(d < POS_TOLERANCE):
            return None
        self._note_missed(d)
        xyz, axes = self.rope.positions(), self.rope.axes()
        order = [int(j) for j in np.argsort(-d) if d[j] >= POS_TOLERANCE]
        # Ends first: an end pulled to its point drags the rope straight behind it, where a middle
        # bead put on the line leaves the slack bunched on either side of it.
        ends = [j for j in order if j in (0, ROPE_BEADS - 1)]
        order = ends + [j for j in order if j not in ends]
        order = sorted(order, key=lambda j: self.missed[j])  # stable: the order above within a count
        # identity yaw closes the fingers along world +y: across a bead that points along +x
        yaws = [half_turn(float(np.arctan2(a[1], a[0]))) for a in axes]
        k = next((j for j in order if self._grasp_clear(xyz[:, :2], j, yaws[j])), order[0])
        grasp, goal, yaw = xyz[k], targets[k], yaws[k]
        if self.missed[k] % 2 == 1:
            n = k + 1 if k < ROPE_BEADS // 2 else k - 1
            grasp, goal = (xyz[k] + xyz[n]) / 2, (targets[k] + targets[n]) / 2
            joint = xyz[n] - xyz[k]
            yaw = half_turn(float(np.arctan2(joint[1], joint[0])))
        self._aim = (int(self.elapsed_steps[0]), k)
        line = self.line[1] - self.line[0]
        place_yaw = nearest_equivalent(float(np.arctan2(line[1], line[0])), yaw)
        pick = np.array([grasp[0], grasp[1], max(grasp[2], GRASP_MIN_Z)])
        place = np.array([goal[0], goal[1], max(BEAD_RADIUS + RELEASE_ABOVE, GRASP_MIN_Z)])
        return pick_place(pick, place, pick_yaw=yaw, place_yaw=place_yaw, approach=LIFT)

    def _note_missed(self, d: np.ndarray) -> None:
        """Count the last grasp as missed when the simulator has stepped since it was chosen and its
        bead is still off its point (``d`` (N,) the beads' distances to their points now). Asking
        again without a step in between counts nothing, so the answer is the same."""
        if self._aim is None:
            return
        step, k = self._aim
        if int(self.elapsed_steps[0]) != step and d[k] >= POS_TOLERANCE:
            self.missed[k] += 1
        self._aim = None

    @staticmethod
    def _grasp_clear(xy: np.ndarray, k: int, yaw: float) -> bool:
        """No bead but bead ``k``'s near neighbours lies where the fingers come down (or between
        them) for a grasp at bead ``k`` (xy (N, 2)) closing along ``yaw``'s world direction."""
        local = (xy - xy[k]) @ rot2(yaw)  # columns: along the bead, across it (the closing axis)
        others = np.abs(np.arange(len(xy)) - k) > GRASP_NEIGHBOURS
        near = (np.abs(local[:, 0]) < FINGER_HALF_WIDTH + BEAD_RADIUS) & (np.abs(local[:, 1]) < FINGER_REACH + BEAD_RADIUS)
        return not bool(np.any(near & others))


def half_turn(yaw: float) -> float:
    """The yaw equivalent under a half turn (the gripper is symmetric) in [-pi/2, pi/2)."""
    return float(wrap_angle(2 * yaw) / 2)


def nearest_equivalent(yaw: float, ref: float) -> float:
    """``yaw`` plus the multiple of pi that brings it closest to ``ref``."""
    return float(ref + wrap_angle(2 * (yaw - ref)) / 2)
