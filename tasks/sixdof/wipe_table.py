"""wipe-table (VLMbench "wipe"): pick up the sponge and wipe the dirt off the named area of the table."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence
from cliport6d.colors import SEEN_COLORS, goal_colors, rgba
from cliport6d.geometry import Pose
from cliport6d.named_objects import relative_roles, spread_along_y
from cliport6d.sim import dirt as D
from cliport6d.sim.gripper import GRASP_BELOW_TOP, choose_grasp
from cliport6d.sim.layout import Layout
from cliport6d.sim.objects import actor_pose, yaw_quat
from cliport6d.sim.shapes import rot2
from cliport6d.task import LiftCredit, Task, register_task

MARKER_PITCH = 0.025    # dirt markers on a square grid of this pitch ...
MARKER_JITTER = 0.003   # ... each moved by up to this per axis ...
MARKER_MARGIN = 0.01    # ... at least this far inside the area's edge
SUCCESS_FRACTION = 0.5  # of the named area's markers wiped off: success (as VLMbench)
LIFT_CREDIT = 0.2       # partial credit once the sponge has been grasped and lifted
WIPE_CREDIT = 0.75      # partial credit at just under SUCCESS_FRACTION wiped (linear below it)
AREA_GAP = 0.03         # clearance between areas and the sponge on the table
ABOVE = 0.06            # the approach keypoint above the sponge's grasp
CARRY_Z = 0.1           # TCP height while carrying the sponge over the table
PRESS = 0.003           # the TCP this far below the held sponge's resting height: it keeps contact
STROKE_PAD = 0.01       # the stroke runs this far past the outermost markers (along it)
STROKE_SPEED = 0.5      # fraction of the executor's joint speed for the stroke
STROKE_ANGLES = np.deg2rad(np.arange(0.0, 180.0, 5.0))  # stroke directions the oracle considers


def square(side: float) -> np.ndarray:
    h = side / 2
    return np.array([[-h, -h], [h, -h], [h, h], [-h, h]])


def rectangle(length: float, width: float) -> np.ndarray:
    a, b = length / 2, width / 2
    return np.array([[-a, -b], [a, -b], [a, b], [-a, b]])


def ngon(n: int, radius: float) -> np.ndarray:
    a = np.pi / 2 + 2 * np.pi * np.arange(n) / n
    return radius * np.stack([np.cos(a), np.sin(a)], -1)


AREA_SIDE = 0.09        # the colour and relative variants' areas: 9 cm squares
SIZES = {"smaller": 0.07, "larger": 0.105}  # the size variant's squares (side, metres)
# Shape -> (polygon, what the instruction calls it); each fits the sponge's 9 cm reach across a stroke.
SHAPES = {"square": (square(0.09), "square"), "rectangle": (rectangle(0.15, 0.07), "rectangular"),
          "circle": (ngon(32, 0.05), "round"), "triangle": (ngon(3, 0.07), "triangular")}
STRIP = rectangle(0.27, 0.07)  # the direction variant's area: 11 x 3 markers
# Long axis of the direction variant's strip -> the word for it (the robot stands at -x facing +x:
# left-right across its view, along y, is "horizontally"; away from it, along x, "vertically").
STRIP_AXES = {"horizontally": np.pi / 2, "vertically": 0.0}
STRIP_YAW_NOISE = np.deg2rad(15.0)


@register_task("wipe-table-color")
class WipeTableColor(LiftCredit, Task):
    """Pick up the sponge and wipe the dirt off the area of the named colour.

    **Scene:** a sponge (a 9 x 5 x 3 cm box of pale foam on a green scouring layer, graspable
    top-down across its width) and 2-3 square 9 cm areas of distinct seen colours (flat patches on
    the table), each dotted with dark dirt markers (1.2 cm discs on a 2.5 cm grid, 9 per area; see
    ``cliport6d.sim.dirt``). A marker comes off (it is moved under the table, so the cameras see
    the area get clean) when the sponge slides over it flat on the table, held or not; a sponge
    set down on the dirt without moving cleans nothing. **Randomisations:** the number of areas,
    their colours, which is named, every position, the areas' and the sponge's yaws, the markers'
    jitter.

    **Instruction:** "wipe the {color} area".

    **Success:** at least half of the named area's markers wiped off (read from the simulator:
    where each marker is); markers wiped off other areas do not count. **Reward:** 1 on success;
    otherwise 0.2 once the sponge has been grasped and lifted 2 cm (kept for the episode) plus
    0.75 x (fraction wiped / 0.5). ``max_steps`` = 2 (a second stroke if the first fell short).

    **Oracle** (one action, 8 keypoints): above the sponge, grasp it top-down across its width
    (close), lift, above the stroke's start, lower the sponge onto the table there (the TCP
    ``PRESS`` below the resting height, so the sponge keeps contact), a straight stroke at that
    height to the stroke's middle and on to its end (two halves: one screw motion over a whole
    27 cm strip failed once in 30 episodes), release, rise. The stroke runs
    along the direction in which the markers still on the named area are narrowest across (so the
    sponge's 9 cm long side, held across the stroke, spans them), from the outermost marker to the
    other; the sponge stays behind where the stroke ended.
    """

    max_steps = 2
    lift_height = 0.02  # metres above its rest that count as lifted (the sponge is carried low)

    # ---- scene ---------------------------------------------------------------------------------------
    def _areas(self, rng) -> tuple[list[np.ndarray], list[str], list[str]]:
        """(polygons, colours, words) of the areas, the named one first."""
        n = int(rng.randint(2, 4))
        colours = rng.choice(list(goal_colors("seen", self.split)), n, replace=False).tolist()
        return [square(AREA_SIDE)] * n, colours, ["square"] * n

    def _place_areas(self, rng, layout: Layout, polygons: list[np.ndarray]) -> list[tuple[np.ndarray, float]]:
        return [layout.place_rect(rng, np.abs(p).max(0), lambda r: r.uniform(-np.pi / 4, np.pi / 4), margin=AREA_GAP)
                for p in polygons]

    def _load_objects(self, rng, options):
        polygons, colours, words = self._areas(rng)
        layout = Layout()
        placed = self._place_areas(rng, layout, polygons)
        sponge_xy, sponge_yaw = layout.place_rect(rng, D.SPONGE_HALF[:2], lambda r: r.uniform(-np.pi, np.pi),
                                                  margin=AREA_GAP)
        self.sponge = D.build_sponge(self.scene, "sponge", Pose([*sponge_xy, D.SPONGE_HALF[2]], yaw_quat(sponge_yaw)))
        self.areas, self.markers, self.area_poses = [], [], []
        for i, (poly, c, (xy, yaw)) in enumerate(zip(polygons, colours, placed)):
            self.areas.append(D.build_patch(self.scene, poly, rgba(c), f"area{i}", Pose([*xy, 0.0], yaw_quat(yaw))))
            local = D.grid_in_polygon(poly, MARKER_PITCH, MARKER_MARGIN, MARKER_JITTER, rng)
            self.markers.append(D.build_markers(self.scene, xy + local @ rot2(yaw).T, f"dirt{i}_"))
            self.area_poses.append((xy, yaw))
        self.target_area = 0
        self.episode = {"area_colors": colours, "area_words": words, "target_color": colours[0],
                        "n_markers": [len(m) for m in self.markers]}

    def lift_actor(self):
        return self.sponge

    def _initialize_objects(self, rng, options):
        super()._initialize_objects(rng, options)
        self._last_sponge: D.SpongeState | None = None

    # ---- language, state, reward ------------------------------------------------------------------
    def target_phrase(self) -> str:
        return f"{self.episode['target_color']} area"

    def instruction(self) -> str:
        return f"wipe the {self.target_phrase()}"

    def fraction_wiped(self, area: int) -> float:
        """Fraction of area ``area``'s markers wiped off, read from the simulator."""
        return float(1.0 - D.on_table(self.markers[area]).mean())

    def observe_progress(self) -> None:
        if not hasattr(self, "_last_sponge"):  # before the first episode's objects are placed
            return
        super().observe_progress()
        now = D.sponge_state(self.sponge)
        markers = [m for ms in self.markers for m in ms]
        hit = D.rubbed(self._last_sponge, now, D.marker_positions(markers)[:, :2]) & D.on_table(markers)
        D.wipe_off([m for m, h in zip(markers, hit) if h])
        self._last_sponge = now

    def reward(self) -> float:
        frac = self.fraction_wiped(self.target_area)
        if frac >= SUCCESS_FRACTION:
            return 1.0
        return LIFT_CREDIT * float(self._lifted) + WIPE_CREDIT * frac / SUCCESS_FRACTION

    def object_roles(self) -> dict[str, list]:
        return {"sponge": [self.sponge], "area to wipe": [self.areas[self.target_area]],
                "other area": [a for i, a in enumerate(self.areas) if i != self.target_area]}

    # ---- oracle ---------------------------------------------------------------------------------------
    def oracle(self) -> KeypointSequence | None:
        if self.success():
            return None
        if actor_pose(self.sponge).rotation[2, 2] < 0.9:  # knocked over: no top-down grasp
            return None
        return self.wipe_action(*self.stroke(self.target_area))

    def stroke(self, area: int) -> tuple[np.ndarray, np.ndarray]:
        """(start, end) xy of the sponge's centre for one stroke over the markers still on ``area``:
        along the direction in which they are narrowest across, through the middle of their spread,
        from the end nearer the sponge."""
        markers = self.markers[area]
        pts = D.marker_positions(markers)[D.on_table(markers), :2]
        if not len(pts):
            pts = self.area_poses[area][0][None]
        dirs = np.stack([np.cos(STROKE_ANGLES), np.sin(STROKE_ANGLES)], -1)
        across = np.stack([-dirs[:, 1], dirs[:, 0]], -1)
        widths = np.ptp(pts @ across.T, axis=0)
        k = int(np.argmin(widths))
        d, n = dirs[k], across[k]
        along, side = pts @ d, pts @ n
        mid = (side.min() + side.max()) / 2 * n
        a, b = mid + (along.min() - STROKE_PAD) * d, mid + (along.max() + STROKE_PAD) * d
        sponge = actor_pose(self.sponge).position[:2]
        return (a, b) if np.linalg.norm(a - sponge) <= np.linalg.norm(b - sponge) else (b, a)

    def wipe_action(self, start: np.ndarray, end: np.ndarray) -> KeypointSequence:
        """Grasp the sponge top-down and wipe it in a straight stroke from ``start`` to ``end`` (xy of
        its centre), its long side across the stroke, then leave it there."""
        pose = actor_pose(self.sponge)
        R = pose.rotation
        sponge_yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        d = (end - start) / max(float(np.linalg.norm(end - start)), 1e-9)
        stroke_yaw = float(np.arctan2(d[1], d[0]))
        # Yaw 0 closes the fingers along +y: across the sponge's width at its own yaw; in the stroke
        # they close along the stroke (the long side leads), either way round.
        pick_yaw, wipe_yaw = choose_grasp(pose.position[:2], [(sponge_yaw, stroke_yaw - np.pi / 2),
                                                              (sponge_yaw, stroke_yaw + np.pi / 2)])
        grasp_z = pose.position[2] + D.SPONGE_HALF[2] - GRASP_BELOW_TOP
        press_z = 2 * D.SPONGE_HALF[2] - GRASP_BELOW_TOP - PRESS  # below the held sponge's resting TCP height
        pick, wipe = (0.0, 0.0, pick_yaw), (0.0, 0.0, wipe_yaw)
        kp = Keypoint.from_euler
        return KeypointSequence((
            kp([*pose.position[:2], grasp_z + ABOVE], pick, gripper=GRIPPER_OPEN),
            kp([*pose.position[:2], grasp_z], pick, gripper=GRIPPER_CLOSED),
            kp([*pose.position[:2], CARRY_Z], pick, gripper=GRIPPER_CLOSED),
            kp([*start, CARRY_Z], wipe, gripper=GRIPPER_CLOSED),
            kp([*start, press_z], wipe, gripper=GRIPPER_CLOSED),
            kp([*(start + end) / 2, press_z], wipe, gripper=GRIPPER_CLOSED, straight=True, speed=STROKE_SPEED),
            kp([*end, press_z], wipe, gripper=GRIPPER_OPEN, straight=True, speed=STROKE_SPEED),
            kp([*end, CARRY_Z], wipe, gripper=GRIPPER_OPEN),
        ))


@register_task("wipe-table-size")
class WipeTableSize(WipeTableColor):
    """Wipe the larger (or the smaller) of two areas of one colour.

    **Scene:** as ``wipe-table-color``, with two square areas of the same seen colour, 7 cm
    (9 markers) and 10.5 cm (16 markers) wide, so size is the only cue. **Randomisations:** which
    size is named, the colour, positions and yaws. **Instruction:** "wipe the {larger|smaller}
    area". **Success / reward / oracle:** as ``wipe-table-color``, for the named area.
    """

    def _areas(self, rng):
        colour = str(rng.choice(list(SEEN_COLORS)))
        which = str(rng.choice(sorted(SIZES)))
        other = next(k for k in SIZES if k != which)
        self._size = which
        return [square(SIZES[which]), square(SIZES[other])], [colour] * 2, [which, other]

    def _load_objects(self, rng, options):
        super()._load_objects(rng, options)
        self.episode["target_size"] = self._size

    def target_phrase(self) -> str:
        return f"{self.episode['target_size']} area"


@register_task("wipe-table-shape")
class WipeTableShape(WipeTableColor):
    """Wipe the area of the named shape.

    **Scene:** as ``wipe-table-color``, with three areas of distinct shapes from ``SHAPES`` (a 9 cm
    square, a 15 x 7 cm rectangle, a 10 cm disc, a triangle of 12 cm sides) in distinct seen colours.
    **Randomisations:** the shapes, which is named, colours, positions and yaws. **Instruction:**
    "wipe the {square|rectangular|round|triangular} area". **Success / reward / oracle:** as
    ``wipe-table-color``, for the named area.
    """

    def _areas(self, rng):
        names = rng.choice(sorted(SHAPES), 3, replace=False).tolist()
        colours = rng.choice(list(SEEN_COLORS), 3, replace=False).tolist()
        return [SHAPES[n][0] for n in names], colours, [SHAPES[n][1] for n in names]

    def target_phrase(self) -> str:
        return f"{self.episode['area_words'][0]} area"


@register_task("wipe-table-relative")
class WipeTableRelative(WipeTableColor):
    """Wipe the area to the left (or right) of the area of a named colour.

    **Scene:** as ``wipe-table-color``, with three square areas of distinct seen colours spread
    along y (consecutive centres at least ``MIN_GAP`` apart in y, so the neighbour on either side is
    unambiguous); the named reference is the middle one. Left and right are the robot's: it stands
    at -x facing +x, so its left is +y. **Randomisations:** the side, colours, positions, yaws.
    **Instruction:** "wipe the area to the {left|right} of the {color} area". **Success / reward /
    oracle:** as ``wipe-table-color``, for the neighbour.
    """

    MIN_GAP = 0.12

    def _areas(self, rng):
        colours = rng.choice(list(SEEN_COLORS), 3, replace=False).tolist()
        return [square(AREA_SIDE)] * 3, colours, ["square"] * 3

    def _place_areas(self, rng, layout: Layout, polygons):
        placed = spread_along_y(layout, lambda t: super(WipeTableRelative, self)._place_areas(rng, t, polygons),
                                self.MIN_GAP, "areas")
        self._side, target, reference = relative_roles(rng, placed)
        rest = [i for i in range(len(placed)) if i not in (target, reference)]
        return [placed[i] for i in (target, reference, *rest)]  # named, reference, the other

    def _load_objects(self, rng, options):
        super()._load_objects(rng, options)
        self.episode.update(side=self._side, reference_color=self.episode["area_colors"][1])

    def target_phrase(self) -> str:
        return f"area to the {self.episode['side']} of the {self.episode['reference_color']} area"


@register_task("wipe-table-direction")
class WipeTableDirection(WipeTableColor):
    """Wipe the area along its length.

    **Scene:** as ``wipe-table-color``, with one area: a 27 x 7 cm strip of a seen colour whose long
    axis lies left-right (along y) or away from the robot (along x), give or take 15 deg, with 33
    markers in 3 rows of 11 on a 2.5 cm pitch.

    **Why the markers score the direction:** the sponge's 9 cm long side spans the strip's width,
    so one stroke along the strip wipes every marker; a stroke across it wipes a band no wider than
    the sponge's footprint measured along the strip (9 cm with its long side along the strip,
    at most 10.3 cm turned diagonally), which holds at most 5 of the 11 columns (15 of 33 markers,
    under half). So the direction is scored by where the dirt came off, read from the simulator
    like every variant's, rather than by a separate test on the sponge's trajectory; several
    strokes across the whole strip would clean it too, as they would a real one.

    **Randomisations:** the colour, the strip's axis and yaw, positions, the sponge's yaw.
    **Instruction:** "wipe the {color} area along its length" or "wipe the {color} area
    {horizontally|vertically}" (the word naming the strip's long axis: horizontally = left-right
    for the robot, vertically = away from it). **Success / reward / oracle:** as
    ``wipe-table-color`` (the oracle's stroke, across the narrowest spread of the markers, runs
    along the strip).
    """

    def _areas(self, rng):
        self._axis = str(rng.choice(sorted(STRIP_AXES)))
        self._phrase = str(rng.choice(["along its length", self._axis]))
        return [STRIP], [str(rng.choice(list(SEEN_COLORS)))], ["strip"]

    def _place_areas(self, rng, layout: Layout, polygons):
        base = STRIP_AXES[self._axis]
        return [layout.place_rect(rng, np.abs(polygons[0]).max(0),
                                  lambda r: base + r.uniform(-STRIP_YAW_NOISE, STRIP_YAW_NOISE), margin=AREA_GAP)]

    def _load_objects(self, rng, options):
        super()._load_objects(rng, options)
        self.episode.update(axis=self._axis, direction_phrase=self._phrase)

    def target_phrase(self) -> str:
        return f"{self.episode['target_color']} area {self.episode['direction_phrase']}"
