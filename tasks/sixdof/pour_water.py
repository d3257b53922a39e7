"""pour-water (VLMbench "pour"): pick up a cup of water and pour it into the container the instruction names."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence
from cliport6d.colors import COLORS, goal_colors, rgba
from cliport6d.geometry import Pose, euler_to_quat, quat_multiply
from cliport6d.sim import particles as P
from cliport6d.sim.layout import sample_positions
from cliport6d.sim.objects import actor_pose, build_bowl
from cliport6d.sim.scene import ROBOT_BASE_POSITION
from cliport6d.task import Task, register_task

CONTAINER_RADIUS = 0.065
CONTAINER_HEIGHT = 0.04
CONTAINER_WALL = 0.008
CUP_COLOR = (0.85, 0.85, 0.9, 1.0)
WATER_COLOR = (0.2, 0.45, 1.0, 1.0)

# Side grasp: the top-down grasp pitched -90 deg (tool axis horizontal, fingers closing horizontally).
SIDE_QUAT = euler_to_quat(np.array([0.0, -np.pi / 2, 0.0]))
GRASP_HEIGHT = 0.09       # TCP height above the cup's bottom: the hand (3 cm below the TCP) clears the containers
GRASP_INSET = 0.0        # TCP (the finger pads' centre) on the cup axis; the palm then clears the back wall by 8 mm
TILT = np.deg2rad(135.0)  # pouring tilt about the tool axis
GRASP_YAW_OFFSET = np.deg2rad(-45.0)  # tool yaw relative to the direction from the robot base
LIP_CLEARANCE = 0.05      # lowest cup point this far above the target's rim while pouring
CARRY_CLEARANCE = 0.03    # the upright cup's bottom this far above the rims while carried


def sample_layout(rng, radii, tries: int = 50, **kw) -> np.ndarray:
    """``sample_positions`` restarted until every disc fits (deterministic for a given rng state)."""
    for _ in range(tries - 1):
        try:
            return sample_positions(rng, radii, **kw)
        except ValueError:
            pass
    return sample_positions(rng, radii, **kw)


def axis_angle_quat(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _rot(q: np.ndarray) -> np.ndarray:
    return Pose(np.zeros(3), q).rotation


@register_task("pour-water-color-seen-colors", variant="seen")
@register_task("pour-water-color-unseen-colors", variant="unseen")
class PourWaterColor(Task):
    """Pour the water from the cup into the container of the named colour.

    **Scene:** a graspable cup (5.8 cm wide, 11 cm tall, grippy) holding ``n_particles`` rigid
    spheres of ``particle_radius`` (the "water"; default 40 x 5 mm: the oracle's action then costs
    1.9 s of CPU time instead of 1.2 s without water, 3.1 s with 100; see ``cliport6d.sim.particles``),
    and 2-3 static open containers (13 cm wide, 4 cm tall) of distinct colours.

    **Randomisations:** the number of containers, their colours (the named one and the distractors
    from the variant's goal colours for the split), positions of cup and containers, the cup's yaw.

    **Instruction:** "pour the water into the {color} container".

    **Success:** at least ``success_fraction`` (default 0.6) of the particles lie inside the named
    container. **Reward:** 1 on success; otherwise 0.4 once the cup has been grasped and lifted
    (kept for the episode) plus 0.5 x (fraction in the target / success_fraction).
    ``max_steps`` = 2.

    **Oracle** (one action, 8 keypoints, all reached directly): above the cup, side grasp (close),
    lift, carry to the pouring pose, tilt 135 deg about the tool axis, untilt, set the cup down
    where it stood (open), rise.
    """

    max_steps = 2

    def __init__(self, *args, n_particles: int = 40, particle_radius: float = 0.005, success_fraction: float = 0.6,
                 **kwargs):
        self.n_particles = int(n_particles)
        self.particle_radius = float(particle_radius)
        self.success_fraction = float(success_fraction)
        super().__init__(*args, **kwargs)

    # ---- scene ---------------------------------------------------------------------------------------
    def _load_objects(self, rng, options):
        palette = list(goal_colors(self.variant, self.split))
        target_c = str(rng.choice(palette))
        n_containers = int(rng.randint(2, 4))
        # Distractors come from the same split's colours (training never shows an unseen colour),
        # topped up from the rest of the palette if that set is too small.
        others = [c for c in palette if c != target_c]
        if len(others) < n_containers - 1:
            others += [c for c in COLORS if c not in palette]
        distract = rng.choice(others, n_containers - 1, replace=False).tolist()
        radii = [CONTAINER_RADIUS] * n_containers
        self._build(rng, [target_c] + distract, radii, self._layout(rng, radii))
        self.episode.update(target_color=target_c, distractor_colors=distract)

    def _layout(self, rng, radii) -> np.ndarray:
        """(1 + N, 2) xy: the cup first, then the containers."""
        cup_r = P.CUP_INNER_RADIUS + P.CUP_WALL + 0.03
        return sample_layout(rng, [cup_r] + [r + 0.02 for r in radii], margin=0.02, x_range=(-0.29, 0.09),
                             y_range=(-0.28, 0.28))

    def _build(self, rng, colors: list[str], radii: list[float], xy: np.ndarray) -> None:
        """The cup at ``xy[0]``, containers of ``colors`` / ``radii`` at ``xy[1:]`` (the first is the
        target), the particles."""
        self.cup_xy = xy[0]
        self.cup_yaw = float(rng.uniform(-np.pi, np.pi))
        self.cup = P.build_cup(self.scene, CUP_COLOR, "cup", Pose([*xy[0], 0.0], [1, 0, 0, 0]))
        self.containers = [
            build_bowl(self.scene, r, CONTAINER_HEIGHT, rgba(c), f"container{i}", Pose([*p, 0.0], [1, 0, 0, 0]),
                       wall=CONTAINER_WALL, segments=20)
            for i, (c, r, p) in enumerate(zip(colors, radii, xy[1:]))
        ]
        self.container_radii = dict(zip((id(c) for c in self.containers), radii))
        for c in self.containers:
            P.set_contact_offset(c, P.CONTAINER_CONTACT_OFFSET)
        self.particles = P.build_particles(self.scene, self.n_particles, self.particle_radius, WATER_COLOR)
        self.target = self.containers[0]
        self.episode = {"n_containers": len(colors), "container_colors": list(colors),
                        "container_radii": [float(r) for r in radii], "n_particles": self.n_particles,
                        "particle_radius": self.particle_radius}

    def _initialize_objects(self, rng, options):
        import sapien

        q = [float(np.cos(self.cup_yaw / 2)), 0.0, 0.0, float(np.sin(self.cup_yaw / 2))]
        self.cup.set_pose(sapien.Pose(p=[*self.cup_xy, 0.0], q=q))
        local = P.lattice_in_cylinder(self.n_particles, self.particle_radius, P.CUP_INNER_RADIUS, P.CUP_FLOOR)
        P.set_particle_positions(self.particles, local + [*self.cup_xy, 0.0])
        self._lifted = False

    # ---- language, state, reward ------------------------------------------------------------------
    def instruction(self) -> str:
        return f"pour the water into the {self.episode['target_color']} container"

    def particles_in(self, container) -> np.ndarray:
        """(N,) bool: particles inside ``container`` (within its inner radius, below its rim + 1 cm)."""
        radius = self.container_radii[id(container)]
        return P.inside_cylinder(P.particle_positions(self.particles), actor_pose(container),
                                 radius - CONTAINER_WALL / 2, 0.0, CONTAINER_HEIGHT + 0.01)

    def fraction_in_target(self) -> float:
        return float(self.particles_in(self.target).mean()) if self.particles else 0.0

    def cup_lifted(self) -> bool:
        """The cup is off the table and the gripper touches it (it is held, not flung)."""
        if actor_pose(self.cup).position[2] < 0.03:
            return False
        agent = self.agent
        return bool(agent.is_grasping(self.cup, min_force=0.2, max_angle=180)[0])

    def observe_progress(self) -> None:
        if not getattr(self, "_lifted", True):
            self._lifted = self.cup_lifted()

    def reward(self) -> float:
        frac = self.fraction_in_target()
        if frac >= self.success_fraction:
            return 1.0
        return float(min(0.4 * self._lifted + 0.5 * frac / self.success_fraction, 0.99))

    # ---- oracle ---------------------------------------------------------------------------------------
    @staticmethod
    def grasp_yaw(xy: np.ndarray) -> float:
        """Tool yaw of a side grasp at ``xy``: the direction from the robot base, turned by
        GRASP_YAW_OFFSET (the Panda's wrist is far from its limits there)."""
        d = np.asarray(xy[:2]) - np.asarray(ROBOT_BASE_POSITION[:2])
        return float(np.arctan2(d[1], d[0]) + GRASP_YAW_OFFSET)

    @staticmethod
    def grasp_quat(yaw: float) -> np.ndarray:
        return quat_multiply(euler_to_quat(np.array([0.0, 0.0, yaw])), SIDE_QUAT)

    def grasp_position(self, cup: Pose, yaw: float) -> np.ndarray:
        return cup.position + np.array([-np.cos(yaw) * GRASP_INSET, -np.sin(yaw) * GRASP_INSET, GRASP_HEIGHT])

    def pour_pose(self, target_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(TCP position, upright quat, tilted quat, yaw) that put the tilted cup's spout over ``target_xy``.

        The tilt turns the cup by TILT about the tool axis so that its mouth swings towards the
        grasp's closing axis (the Panda's last joint then turns away from its nearer limit).
        """
        yaw = self.grasp_yaw(target_xy)
        tool = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        closing = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
        tilt = axis_angle_quat(tool, -TILT)
        R = _rot(tilt)
        bottom = np.array([GRASP_INSET * np.cos(yaw), GRASP_INSET * np.sin(yaw), -GRASP_HEIGHT])  # TCP -> cup bottom
        r_out = P.CUP_INNER_RADIUS + P.CUP_WALL
        top = bottom + [0, 0, P.CUP_HEIGHT]
        corners = [bottom + s * r_out * closing for s in (-1, 1)] + [top + s * r_out * closing for s in (-1, 1)]
        low = min((R @ c)[2] for c in corners)  # the lowest point of the tilted cup sets the height
        spout = R @ (top + 0.5 * P.CUP_INNER_RADIUS * closing)  # between the lip and the mouth's centre
        # High enough for the tilted cup's lowest point and for the upright cup's bottom to clear the rims.
        z = max(CONTAINER_HEIGHT + LIP_CLEARANCE - low, CONTAINER_HEIGHT + GRASP_HEIGHT + CARRY_CLEARANCE)
        pos = np.array([target_xy[0] - spout[0], target_xy[1] - spout[1], z])
        upright = self.grasp_quat(yaw)
        return pos, upright, quat_multiply(tilt, upright), yaw

    def oracle(self) -> KeypointSequence | None:
        if self.success():
            return None
        if actor_pose(self.cup).rotation[2, 2] < 0.9:  # knocked over: nothing left to pour
            return None
        return self.pour_action(actor_pose(self.target).position[:2])

    def pour_action(self, target_xy: np.ndarray) -> KeypointSequence:
        """Pick the cup up from the side, pour over ``target_xy``, set the cup back down."""
        cup = actor_pose(self.cup)
        yaw = self.grasp_yaw(cup.position)
        q = self.grasp_quat(yaw)
        grasp = self.grasp_position(cup, yaw)
        pour, q_up, q_tilt, _ = self.pour_pose(np.asarray(target_xy, dtype=np.float64))
        lift = np.array([grasp[0], grasp[1], pour[2]])
        above = grasp + [0, 0, 0.1]
        kp = Keypoint
        return KeypointSequence((
            kp(above, q, gripper=GRIPPER_OPEN),
            kp(grasp, q, gripper=GRIPPER_CLOSED),
            kp(lift, q, gripper=GRIPPER_CLOSED, straight=True),
            kp(pour, q_up, gripper=GRIPPER_CLOSED),
            kp(pour, q_tilt, gripper=GRIPPER_CLOSED, straight=True),
            kp(pour, q_up, gripper=GRIPPER_CLOSED, straight=True),
            kp(grasp + [0, 0, 0.005], q, gripper=GRIPPER_OPEN),
            kp(above, q, gripper=GRIPPER_OPEN, straight=True),
        ))


@register_task("pour-water-size")
@register_task("pour-water-size-unseen-sizes", sizes="unseen")
class PourWaterSize(PourWaterColor):
    """Pour the water into the larger (or the smaller) of two containers of one colour.

    **Scene:** as ``pour-water-color``, with two containers of the same colour (from the seen
    colours) whose radii differ: one from ``SMALL_RADII``, one from ``LARGE_RADII`` (metres), so
    size is the only cue. **Size split:** ``pour-water-size`` draws from the whole of both ranges
    in every split; ``pour-water-size-unseen-sizes`` trains on the lower half of each range and is
    validated / tested on the upper half, so every evaluated pair of radii is new (and inside the
    ranges the oracle is measured on). **Randomisations:** which size is asked for, both radii, the
    colour, the positions, the cup's yaw. **Instruction:** "pour the water into the
    {larger|smaller} container". **Success / reward / oracle:** as ``pour-water-color``, for the
    named container.
    """

    SMALL_RADII = (0.05, 0.056)
    LARGE_RADII = (0.072, 0.08)
    SIZE_VARIANTS = ("all", "unseen")

    def __init__(self, *args, sizes: str = "all", **kwargs):
        if sizes not in self.SIZE_VARIANTS:
            raise ValueError(f"unknown size variant '{sizes}'; expected one of {self.SIZE_VARIANTS}")
        self.sizes = sizes  # before Task.__init__, which builds the first scene
        super().__init__(*args, **kwargs)

    def radius_range(self, bounds: tuple[float, float]) -> tuple[float, float]:
        """The part of ``bounds`` (metres) this split draws radii from (see the size split)."""
        if self.sizes == "all":
            return bounds
        lo, hi = bounds
        mid = (lo + hi) / 2
        return (lo, mid) if self.split == "train" else (mid, hi)

    def _load_objects(self, rng, options):
        colour = str(rng.choice(list(goal_colors("seen", self.split))))
        which = str(rng.choice(["larger", "smaller"]))
        small = float(rng.uniform(*self.radius_range(self.SMALL_RADII)))
        large = float(rng.uniform(*self.radius_range(self.LARGE_RADII)))
        radii = [large, small] if which == "larger" else [small, large]
        self._build(rng, [colour, colour], radii, self._layout(rng, radii))
        self.episode.update(target_size=which, color=colour)

    def instruction(self) -> str:
        return f"pour the water into the {self.episode['target_size']} container"


@register_task("pour-water-relative")
class PourWaterRelative(PourWaterColor):
    """Pour the water into the container to the left (or right) of the one of a named colour.

    **Scene:** as ``pour-water-color``, with three containers of distinct seen colours spread along
    y (consecutive centres at least ``MIN_GAP`` apart in y, so the neighbour on either side is
    unambiguous); the named reference is the middle one. Left and right are the robot's: it stands
    at -x facing +x, so its left is +y. **Randomisations:** the side, the colours, the positions, the
    cup's yaw. **Instruction:** "pour the water into the container to the {left|right} of the
    {color} container". **Success / reward / oracle:** as ``pour-water-color``, for the neighbour.
    """

    MIN_GAP = 0.1
    RADIUS = 0.055  # three 11 cm containers side by side still leave room for the cup

    def _load_objects(self, rng, options):
        colours = [str(c) for c in rng.choice(list(goal_colors("seen", self.split)), 3, replace=False)]
        radii = [self.RADIUS] * 3
        for _ in range(200):
            xy = self._layout(rng, radii)
            ys = np.sort(xy[1:, 1])
            if np.diff(ys).min() >= self.MIN_GAP:
                break
        else:
            raise RuntimeError("pour-water-relative: no layout with the containers spread along y in 200 tries")
        order = 1 + np.argsort(xy[1:, 1])  # containers right (-y) to left (+y)
        side = str(rng.choice(["left", "right"]))
        target, reference = (order[2], order[1]) if side == "left" else (order[0], order[1])
        rest = [i for i in order if i not in (target, reference)]
        xy = xy[[0, target, reference, *rest]]
        self._build(rng, colours, radii, xy)
        self.reference = self.containers[1]
        self.episode.update(side=side, reference_color=colours[1], target_color=colours[0])

    def instruction(self) -> str:
        return (f"pour the water into the container to the {self.episode['side']} of the "
                f"{self.episode['reference_color']} container")
