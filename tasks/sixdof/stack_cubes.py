"""stack-cubes (VLMbench "stack"): put the named object on top of another named object."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import KeypointSequence
from cliport6d.colors import rgba
from cliport6d.geometry import Pose
from cliport6d.named_objects import ByColour, ByRelative, ByShape, BySize, top_down_move
from cliport6d.sim.layout import Layout
from cliport6d.sim.objects import actor_pose, yaw_quat
from cliport6d.sim.shapes import build_shape
from cliport6d.task import LiftCredit, Task, register_task

ON_TOP_XY = 0.015   # metres: the moved object's centre this close (in the plane) to the lower one's counts as on it
ON_TOP_Z = 0.008    # ... and its base this close to the lower object's top
UPRIGHT = 0.9       # cos of the largest tilt of either object that still counts as stacked


class StackCubes(LiftCredit, Task):
    """The stack-cubes goal: the object to move rests on top of the goal object; the variants below
    choose how both are named (``cliport6d.named_objects``: index 0 moves, index 1 is the goal
    object, except in the relative variant where index 1 is the reference and also the goal).

    **Scene:** the variant's loose objects on the table. **Randomisations:** the variant's (which
    objects are named, colours / sizes / shapes, positions, yaws).

    **Instruction:** "stack the {object} on the {object}" (e.g. "stack the red cube on the blue
    cube", "stack the smaller cube on the larger cube", "stack the star on the cylinder",
    "stack the cube to the left of the red cube on the red cube").

    **Success:** read from the simulator: the moved object is upright, its centre within 1.5 cm (in
    the plane) of the goal object's, its base within 8 mm of the goal object's top, and the goal
    object is upright. **Reward:** 1 on success; otherwise 0.5 once the object to move has been
    grasped and lifted 3 cm (kept for the episode), 0 before. ``max_steps`` = 2.

    **Oracle** (one action, 6 keypoints, ``top_down_move``): above the object, top-down grasp
    (close), lift, above the goal object, lower until the held object's base is just above the goal
    object's top (open), rise. The grasp keeps the object's yaw.
    """

    max_steps = 2

    def _load_objects(self, rng, options):
        specs, colours, words = self._objects(rng)
        self.specs = specs
        self.objects = [build_shape(self.scene, s, rgba(c), f"object{i}", Pose([xy[0], xy[1], 0.0], yaw_quat(yaw)))
                        for i, (s, c, (xy, yaw)) in enumerate(zip(specs, colours, self._place_objects(rng, Layout(), specs)))]
        self.target, self.base = 0, 1
        self.episode = {"object_colors": colours, "object_words": words, "object_sizes": [float(2 * s.radius) for s in specs]}
        self.episode.update(self._naming())

    def instruction(self) -> str:
        return f"stack the {self.phrase(self.target)} on the {self.phrase(self.base)}"

    def stacked(self, top: int, bottom: int) -> bool:
        """Object ``top`` rests on object ``bottom``, both upright (read from the simulator)."""
        a, b = actor_pose(self.objects[top]), actor_pose(self.objects[bottom])
        near = np.linalg.norm(a.position[:2] - b.position[:2]) < ON_TOP_XY
        on = abs(a.position[2] - (b.position[2] + self.specs[bottom].height)) < ON_TOP_Z
        return bool(near and on and a.rotation[2, 2] > UPRIGHT and b.rotation[2, 2] > UPRIGHT)

    def reward(self) -> float:
        if self.stacked(self.target, self.base):
            return 1.0
        return 0.5 * float(self._lifted)

    def object_roles(self) -> dict[str, list]:
        return {"object to stack": [self.objects[self.target]], "goal object": [self.objects[self.base]],
                "distractor object": [o for i, o in enumerate(self.objects) if i not in (self.target, self.base)]}

    # ---- oracle ---------------------------------------------------------------------------------------
    def oracle(self) -> KeypointSequence | None:
        if self.success():
            return None
        if any(actor_pose(self.objects[i]).rotation[2, 2] < UPRIGHT for i in (self.target, self.base)):
            return None  # knocked over: no top-down grasp, nothing flat to stack on
        return self.stack_action(self.target, self.base)

    def stack_action(self, top: int, bottom: int) -> KeypointSequence:
        """Pick object ``top`` top-down and put it down on object ``bottom``, keeping its yaw."""
        below = actor_pose(self.objects[bottom])
        obstacles = [(actor_pose(o).position, s.radius) for i, (o, s) in enumerate(zip(self.objects, self.specs)) if i != top]
        return top_down_move(self.objects[top], self.specs[top], below.position[:2],
                             below.position[2] + self.specs[bottom].height, obstacles)


@register_task("stack-cubes-color-seen-colors", variant="seen")
@register_task("stack-cubes-color-unseen-colors", variant="unseen")
class StackCubesColor(ByColour, StackCubes):
    """Stack the cube of one named colour on the cube of another.

    **Scene:** three 4 cm cubes of distinct colours (``ByColour``: from the variant's goal colours,
    so the unseen variant's val / test cubes have colours never seen in training).
    **Randomisations:** the colours, which two are named, positions, yaws.
    **Instruction:** "stack the {color} cube on the {color} cube".
    **Success / reward / oracle:** as ``StackCubes``.
    """


@register_task("stack-cubes-size")
class StackCubesSize(BySize, StackCubes):
    """Stack the smaller cube on the larger one, or the larger on the smaller.

    **Scene:** two cubes of the same seen colour, 3 cm and 5 cm wide (size is the only cue).
    **Randomisations:** which way round, the colour, positions, yaws.
    **Instruction:** "stack the {smaller|larger} cube on the {larger|smaller} cube".
    **Success / reward / oracle:** as ``StackCubes``.
    """


@register_task("stack-cubes-shape")
class StackCubesShape(ByShape, StackCubes):
    """Stack the object of one named shape on the object of another.

    **Scene:** three 3 cm tall prisms of distinct shapes (cube, cylinder, triangular prism, star,
    cross, pentagon, hexagon, diamond; about 5 cm across) in distinct seen colours.
    **Randomisations:** the shapes, which two are named, colours, positions, yaws.
    **Instruction:** "stack the {shape} on the {shape}".
    **Success / reward / oracle:** as ``StackCubes``.
    """


@register_task("stack-cubes-relative")
class StackCubesRelative(ByRelative, StackCubes):
    """Stack the cube to the left (or right) of the cube of a named colour on that cube.

    **Scene:** three cubes of distinct seen colours spread along y (``ByRelative``: consecutive
    centres at least 8 cm apart); the reference is the middle one. Left and right are the robot's
    (its left is +y). **Randomisations:** the side, colours, positions, yaws.
    **Instruction:** "stack the cube to the {left|right} of the {color} cube on the {color} cube".
    **Success / reward / oracle:** as ``StackCubes``.
    """
