"""pick-cube (VLMbench "pick"): pick up the named object and put it down in the named area."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import KeypointSequence
from cliport6d.colors import SEEN_COLORS, rgba
from cliport6d.geometry import Pose
from cliport6d.named_objects import ByColour, ByRelative, ByShape, BySize, top_down_move
from cliport6d.sim.layout import Layout
from cliport6d.sim.objects import actor_pose, yaw_quat
from cliport6d.sim.shapes import build_board, build_shape, rot2
from cliport6d.task import LiftCredit, Task, register_task

AREA_HALF = 0.06            # the target areas: 12 cm squares ...
AREA_THICKNESS = 0.002      # ... 2 mm thick boards on the table
IN_AREA = AREA_HALF - 0.01  # an object counts as in an area when its centre is this close to the area's centre (per axis)


class PickCube(LiftCredit, Task):
    """The pick-cube goal (an area of a named colour); the variants below choose how the object is
    named (``cliport6d.named_objects``).

    **Scene:** the variant's loose objects and two 12 cm square areas (2 mm boards) of two seen
    colours the objects do not use. **Randomisations:** which area is named, the areas' positions
    and yaws (within 45 deg), and the variant's.

    **Instruction:** "pick up the {object} and put it in the {color} area".

    **Success:** the named object rests in the named area (its centre within 5 cm of the area's
    centre along both of the area's axes, on the board). **Reward:** 1 on success; otherwise 0.5
    once the named object has been grasped and lifted 3 cm (kept for the episode), 0 before.
    ``max_steps`` = 2.

    **Oracle** (one action, 6 keypoints, ``top_down_move``): above the object, top-down grasp
    (close), lift, above the area, lower to just above the board (open), rise. The grasp keeps the
    object's yaw, so the object lands where its centre is the area's.
    """

    max_steps = 2

    # ---- scene ---------------------------------------------------------------------------------------
    def _load_objects(self, rng, options):
        specs, colours, words = self._objects(rng)
        area_colours = rng.choice([c for c in SEEN_COLORS if c not in colours], 2, replace=False).tolist()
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
                        "area_colors": area_colours, "target_area_color": area_colours[0]}
        self.episode.update(self._naming())

    # ---- language, state, reward ------------------------------------------------------------------
    def instruction(self) -> str:
        return f"pick up the {self.phrase(self.target)} and put it in the {self.episode['target_area_color']} area"

    def in_area(self, obj: int, area: int) -> bool:
        """Object ``obj`` rests in area ``area``, read from the simulator."""
        pose = actor_pose(self.objects[obj])
        c, yaw = self.area_poses[area]
        local = rot2(-yaw) @ (pose.position[:2] - c)
        on_board = pose.position[2] < AREA_THICKNESS + 0.01 and pose.rotation[2, 2] > 0.9
        return bool(np.all(np.abs(local) < IN_AREA) and on_board)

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
        obstacles = [(actor_pose(o).position, s.radius) for i, (o, s) in enumerate(zip(self.objects, self.specs)) if i != obj]
        return top_down_move(self.objects[obj], self.specs[obj], self.area_poses[area][0], AREA_THICKNESS, obstacles)


@register_task("pick-cube-color-seen-colors", variant="seen")
@register_task("pick-cube-color-unseen-colors", variant="unseen")
class PickCubeColor(ByColour, PickCube):
    """Pick up the cube of the named colour and put it in the area of the named colour.

    **Scene:** three 4 cm cubes of distinct colours (``ByColour``: from the variant's goal colours,
    so the unseen variant's val / test cubes have colours never seen in training) and the two
    areas. **Randomisations:** the colours, which cube is named, every position, the cubes' yaws.
    **Instruction:** "pick up the {color} cube and put it in the {color} area".
    **Success / reward / oracle:** as ``PickCube``.
    """


@register_task("pick-cube-size")
class PickCubeSize(BySize, PickCube):
    """Pick up the larger (or the smaller) of two cubes of one colour and put it in the named area.

    **Scene:** two cubes of the same seen colour, 3 cm and 5 cm wide (size is the only cue), and
    the two areas. **Randomisations:** which size is named, the colours, positions and yaws.
    **Instruction:** "pick up the {larger|smaller} cube and put it in the {color} area".
    **Success / reward / oracle:** as ``PickCube``.
    """


@register_task("pick-cube-shape")
class PickCubeShape(ByShape, PickCube):
    """Pick up the object of the named shape and put it in the named area.

    **Scene:** three 3 cm tall prisms of distinct shapes (cube, cylinder, triangular prism, star,
    cross, pentagon, hexagon, diamond; about 5 cm across) in distinct seen colours, and the two
    areas. **Randomisations:** the shapes, which is named, colours, positions and yaws.
    **Instruction:** "pick up the {shape} and put it in the {color} area".
    **Success / reward / oracle:** as ``PickCube`` (each shape's top-down grasp from
    ``cliport6d.sim.shapes.find_grasp``).
    """


@register_task("pick-cube-relative")
class PickCubeRelative(ByRelative, PickCube):
    """Pick up the cube to the left (or right) of the cube of a named colour and put it in the named area.

    **Scene:** three cubes of distinct seen colours spread along y (``ByRelative``: consecutive
    centres at least 8 cm apart); the reference is the middle one. Left and right are the robot's
    (its left is +y). **Randomisations:** the side, colours, positions, yaws.
    **Instruction:** "pick up the cube to the {left|right} of the {color} cube and put it in the
    {color} area". **Success / reward / oracle:** as ``PickCube``, for the neighbour.
    """
