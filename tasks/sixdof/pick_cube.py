"""pick-cube (VLMbench "pick"): pick up the named object and put it down in the named area."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence
from cliport6d.colors import SEEN_COLORS, goal_colors, rgba
from cliport6d.geometry import Pose
from cliport6d.sim.objects import actor_pose, yaw_quat
from cliport6d.sim.shapes import (GRASP_BELOW_TOP, Layout, ShapeSpec, build_board, build_shape, choose_grasp,
                                  make_shape, rot2)
from cliport6d.task import Task, register_task

CUBE = 0.04                 # metres: the colour and relative variants' cubes
SIZES = {"smaller": 0.03, "larger": 0.05}
SHAPE_HEIGHT = 0.03
# Shape (cliport6d.sim.shapes name) -> what the instruction calls the object.
SHAPE_WORDS = {"square": "cube", "circle": "cylinder", "triangle": "triangular prism", "star": "star",
               "plus": "cross", "pentagon": "pentagon", "hexagon": "hexagon", "diamond": "diamond"}
AREA_HALF = 0.06            # the target areas: 12 cm squares ...
AREA_THICKNESS = 0.002      # ... 2 mm thick boards on the table
IN_AREA = AREA_HALF - 0.01  # an object counts as in an area when its centre is this close to the area's centre (per axis)
ABOVE = 0.08                # the approach keypoint above a grasp
CARRY_Z = 0.14              # TCP height while carrying: the held object clears every other object
DROP = 0.006                # release this far above the resting height
LIFTED = 0.03               # metres above its start that count as lifted (partial credit)


def _square(side: float, height: float) -> ShapeSpec:
    """A cube (square prism) ``side`` wide: cliport6d's "square" footprint scaled to that side."""
    return make_shape("square", height, scale=side / 0.9)


@register_task("pick-cube-color-seen-colors", variant="seen")
@register_task("pick-cube-color-unseen-colors", variant="unseen")
class PickCubeColor(Task):
    """Pick up the cube of the named colour and put it down in the area of the named colour.

    **Scene:** three 4 cm cubes of distinct colours and two 12 cm square areas (2 mm boards) of two
    other colours. **Randomisations:** the colours (cubes from the variant's goal colours for the
    split, so the unseen variant's val / test cubes have colours never seen in training; the areas
    from the seen colours the cubes do not use), which cube and which area are named, every
    position, the cubes' and areas' yaws.

    **Instruction:** "pick up the {color} cube and put it in the {color} area".

    **Success:** the named object rests in the named area (its centre within 5 cm of the area's
    centre along both of the area's axes, on the board). **Reward:** 1 on success; otherwise 0.5
    once the named object has been grasped and lifted 3 cm (kept for the episode), 0 before.
    ``max_steps`` = 2.

    **Oracle** (one action, 6 keypoints): above the object, top-down grasp (close), lift, above the
    area, lower to just above the board (open), rise. The grasp keeps the object's yaw, so the
    object lands where its centre is the area's.
    """

    max_steps = 2
    n_objects = 3

    # ---- scene ---------------------------------------------------------------------------------------
    def _objects(self, rng) -> tuple[list[ShapeSpec], list[str], list[str]]:
        """(shape specs, colours, words) of the objects, the named one first."""
        colours = rng.choice(list(goal_colors(self.variant, self.split)), self.n_objects, replace=False).tolist()
        return [_square(CUBE, CUBE)] * self.n_objects, colours, ["cube"] * self.n_objects

    def _area_colours(self, rng, used: list[str]) -> list[str]:
        return rng.choice([c for c in SEEN_COLORS if c not in used], 2, replace=False).tolist()

    def _place_objects(self, rng, layout: Layout, specs: list[ShapeSpec]) -> list[tuple[np.ndarray, float]]:
        # the named object (first) keeps its fingers' way clear; distractors only need room
        return [layout.place_object(rng, s.radius, s.grasp if i == 0 else None, margin=0.02) for i, s in enumerate(specs)]

    def _load_objects(self, rng, options):
        specs, colours, words = self._objects(rng)
        area_colours = self._area_colours(rng, colours)
        layout = Layout()
        self.areas, self.area_poses = [], []
        for i, c in enumerate(area_colours):
            xy, yaw = layout.place_rect(rng, (AREA_HALF, AREA_HALF), lambda r: r.uniform(-np.pi / 4, np.pi / 4), margin=0.02)
            pose = Pose([xy[0], xy[1], 0.0], yaw_quat(yaw))
            self.areas.append(build_board(self.scene, [((0, 0, AREA_THICKNESS / 2), (AREA_HALF, AREA_HALF, AREA_THICKNESS / 2),
                                                        rgba(c))], f"area{i}", pose))
            self.area_poses.append((xy, yaw))
        self.specs = specs
        self.objects = [build_shape(self.scene, s, rgba(c), f"object{i}", Pose([xy[0], xy[1], 0.0], yaw_quat(yaw)))
                        for i, (s, c, (xy, yaw)) in enumerate(zip(specs, colours, self._place_objects(rng, layout, specs)))]
        self.target, self.target_area = 0, 0
        self.episode = {"object_colors": colours, "object_words": words, "object_sizes": [float(2 * s.radius) for s in specs],
                        "area_colors": area_colours, "target_color": colours[0], "target_area_color": area_colours[0]}

    def _initialize_objects(self, rng, options):
        self._start_z = float(actor_pose(self.objects[self.target]).position[2])
        self._lifted = False

    # ---- language, state, reward ------------------------------------------------------------------
    def target_phrase(self) -> str:
        return f"{self.episode['target_color']} cube"

    def instruction(self) -> str:
        return f"pick up the {self.target_phrase()} and put it in the {self.episode['target_area_color']} area"

    def in_area(self, obj: int, area: int) -> bool:
        """Object ``obj`` rests in area ``area``, read from the simulator."""
        pose = actor_pose(self.objects[obj])
        c, yaw = self.area_poses[area]
        local = rot2(-yaw) @ (pose.position[:2] - c)
        on_board = pose.position[2] < AREA_THICKNESS + 0.01 and pose.rotation[2, 2] > 0.9
        return bool(np.all(np.abs(local) < IN_AREA) and on_board)

    def object_lifted(self) -> bool:
        """The named object is held off the table by the gripper."""
        obj = self.objects[self.target]
        if actor_pose(obj).position[2] < self._start_z + LIFTED:
            return False
        return bool(self.agent.is_grasping(obj, min_force=0.2, max_angle=180)[0])

    def observe_progress(self) -> None:
        if not getattr(self, "_lifted", True):
            self._lifted = self.object_lifted()

    def reward(self) -> float:
        if self.in_area(self.target, self.target_area):
            return 1.0
        return 0.5 * float(self._lifted)

    def object_roles(self) -> dict[str, list]:
        return {"object to pick": [self.objects[self.target]], "goal area": [self.areas[self.target_area]],
                "distractor object": [o for i, o in enumerate(self.objects) if i != self.target],
                "other area": [a for i, a in enumerate(self.areas) if i != self.target_area]}

    # ---- oracle ---------------------------------------------------------------------------------------
    def oracle(self) -> KeypointSequence | None:
        if self.success():
            return None
        if actor_pose(self.objects[self.target]).rotation[2, 2] < 0.9:  # knocked over: no top-down grasp
            return None
        return self.move_action(self.target, self.target_area)

    def move_action(self, obj: int, area: int) -> KeypointSequence:
        """Pick object ``obj`` top-down and put it down in area ``area``, keeping its yaw."""
        pose, spec = actor_pose(self.objects[obj]), self.specs[obj]
        yaw = float(pose.euler[2])
        g = spec.grasp
        obstacles = [(actor_pose(o).position, s.radius) for i, (o, s) in enumerate(zip(self.objects, self.specs)) if i != obj]
        grasp_xy = pose.position[:2] + rot2(yaw) @ g.xy
        pick_yaw, place_yaw = choose_grasp(grasp_xy, [(yaw + g.yaw, yaw + g.yaw)], obstacles)
        grasp_z = pose.position[2] + spec.height - GRASP_BELOW_TOP
        place_xy = self.area_poses[area][0] + rot2(yaw) @ g.xy
        release_z = AREA_THICKNESS + DROP + spec.height - GRASP_BELOW_TOP
        pick, place = (0.0, 0.0, pick_yaw), (0.0, 0.0, place_yaw)
        kp = Keypoint.from_euler
        return KeypointSequence((
            kp([*grasp_xy, grasp_z + ABOVE], pick, gripper=GRIPPER_OPEN),
            kp([*grasp_xy, grasp_z], pick, gripper=GRIPPER_CLOSED),
            kp([*grasp_xy, CARRY_Z], pick, gripper=GRIPPER_CLOSED),
            kp([*place_xy, CARRY_Z], place, gripper=GRIPPER_CLOSED),
            kp([*place_xy, release_z], place, gripper=GRIPPER_OPEN),
            kp([*place_xy, CARRY_Z], place, gripper=GRIPPER_OPEN),
        ))


@register_task("pick-cube-size")
class PickCubeSize(PickCubeColor):
    """Pick up the larger (or the smaller) of two cubes of one colour and put it in the named area.

    **Scene:** as ``pick-cube-color``, with two cubes of the same seen colour, 3 cm and 5 cm wide
    (size is the only cue), and two areas of two other seen colours. **Randomisations:** which size
    is named, the colours, positions and yaws. **Instruction:** "pick up the {larger|smaller} cube
    and put it in the {color} area". **Success / reward / oracle:** as ``pick-cube-color``.
    """

    n_objects = 2

    def _objects(self, rng):
        colour = str(rng.choice(list(SEEN_COLORS)))
        which = str(rng.choice(sorted(SIZES)))
        other = next(k for k in SIZES if k != which)
        self._size = which
        return [_square(SIZES[which], SIZES[which]), _square(SIZES[other], SIZES[other])], [colour] * 2, ["cube"] * 2

    def _load_objects(self, rng, options):
        super()._load_objects(rng, options)
        self.episode["target_size"] = self._size

    def target_phrase(self) -> str:
        return f"{self.episode['target_size']} cube"


@register_task("pick-cube-shape")
class PickCubeShape(PickCubeColor):
    """Pick up the object of the named shape and put it in the named area.

    **Scene:** as ``pick-cube-color``, with three 3 cm tall prisms of distinct shapes (from
    ``SHAPE_WORDS``: cube, cylinder, triangular prism, star, cross, pentagon, hexagon, diamond; about
    5 cm across) in distinct seen colours. **Randomisations:** the shapes, which is named, colours,
    positions and yaws. **Instruction:** "pick up the {shape} and put it in the {color} area".
    **Success / reward / oracle:** as ``pick-cube-color`` (each shape's top-down grasp from
    ``cliport6d.sim.shapes.find_grasp``).
    """

    def _objects(self, rng):
        names = rng.choice(sorted(SHAPE_WORDS), self.n_objects, replace=False).tolist()
        colours = rng.choice(list(SEEN_COLORS), self.n_objects, replace=False).tolist()
        return [make_shape(n, SHAPE_HEIGHT) for n in names], colours, [SHAPE_WORDS[n] for n in names]

    def target_phrase(self) -> str:
        return self.episode["object_words"][0]


@register_task("pick-cube-relative")
class PickCubeRelative(PickCubeColor):
    """Pick up the cube to the left (or right) of the cube of a named colour and put it in the named area.

    **Scene:** as ``pick-cube-color``, with three cubes of distinct seen colours spread along y
    (consecutive centres at least ``MIN_GAP`` apart in y, so the neighbour on either side is
    unambiguous); the named reference is the middle one. Left and right are the robot's: it stands
    at -x facing +x, so its left is +y. **Randomisations:** the side, colours, positions, yaws.
    **Instruction:** "pick up the cube to the {left|right} of the {color} cube and put it in the
    {color} area". **Success / reward / oracle:** as ``pick-cube-color``, for the neighbour.
    """

    MIN_GAP = 0.08

    def _objects(self, rng):
        colours = rng.choice(list(SEEN_COLORS), self.n_objects, replace=False).tolist()
        return [_square(CUBE, CUBE)] * self.n_objects, colours, ["cube"] * self.n_objects

    def _place_objects(self, rng, layout: Layout, specs):
        for _ in range(200):
            trial = Layout(layout.x_range, layout.y_range)
            trial.rects = list(layout.rects)
            placed = [trial.place_object(rng, s.radius, s.grasp, margin=0.02) for s in specs]
            ys = np.sort([xy[1] for xy, _ in placed])
            if np.diff(ys).min() >= self.MIN_GAP:
                break
        else:
            raise RuntimeError("pick-cube-relative: no layout with the cubes spread along y in 200 tries")
        order = np.argsort([xy[1] for xy, _ in placed])  # right (-y) to left (+y)
        self._side = str(rng.choice(["left", "right"]))
        target = order[2] if self._side == "left" else order[0]
        rest = [i for i in range(3) if i not in (target, order[1])]
        return [placed[i] for i in (target, order[1], *rest)]  # named, reference, the other

    def _load_objects(self, rng, options):
        super()._load_objects(rng, options)
        self.episode.update(side=self._side, reference_color=self.episode["object_colors"][1])

    def target_phrase(self) -> str:
        return f"cube to the {self.episode['side']} of the {self.episode['reference_color']} cube"
