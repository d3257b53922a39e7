"""Loose objects named the ways VLMbench's attribute variants name them, and moving them top-down:
the task side of the 6-DoF families (pick-cube, stack-cubes, shape-sorter, drop-pen, wipe-table).

VLMbench varies each task family by how the instruction names an object: by colour (seen or unseen
colours), by size, by shape, or by its position relative to another object. Each of those is a
mixin here (:class:`ByColour`, :class:`BySize`, :class:`ByShape`, :class:`ByRelative`) that
chooses a task's loose objects, lays them out and says what the instruction calls each one; a task
family combines one with its goal (an area in pick-cube, another object in stack-cubes).

Objects are ordered: index 0 is the object to move, index 1 the second object the instruction
names (the goal object, or the reference of a relative phrase), the rest are distractors.
:func:`grasp_lift_place` is the top-down grasp, lift and place the oracles of these families emit
(:func:`top_down_move` for an object that keeps its yaw).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence
from cliport6d.colors import SEEN_COLORS, goal_colors
from cliport6d.sim.gripper import GRASP_BELOW_TOP, GRASP_CLEARANCE, choose_grasp, finger_clearance
from cliport6d.sim.layout import Layout
from cliport6d.sim.objects import actor_pose
from cliport6d.sim.shapes import ShapeSpec, make_shape, rot2

CUBE = 0.04                 # metres: the colour and relative variants' cubes
SIZES = {"smaller": 0.03, "larger": 0.05}
SHAPE_HEIGHT = 0.03
# Shape (cliport6d.sim.shapes name) -> what the instruction calls the object.
SHAPE_WORDS = {"square": "cube", "circle": "cylinder", "triangle": "triangular prism", "star": "star",
               "plus": "cross", "pentagon": "pentagon", "hexagon": "hexagon", "diamond": "diamond"}
ABOVE = 0.08                # the approach keypoint above a grasp
CARRY_Z = 0.14              # TCP height while carrying: the held object clears every other object
DROP = 0.006                # release this far above the resting height


def cube(side: float) -> ShapeSpec:
    """A cube ``side`` wide: cliport6d's "square" footprint scaled to that side."""
    return make_shape("square", side, scale=side / 0.9)


class ByColour:
    """Three cubes of distinct colours, named by colour. The colours come from the variant's goal
    colours for the split, so an unseen variant's val / test objects have colours never trained on."""

    n_objects = 3

    def _objects(self, rng) -> tuple[list[ShapeSpec], list[str], list[str]]:
        """(shape specs, colours, words) of the objects, in the module's order."""
        colours = rng.choice(list(goal_colors(self.variant, self.split)), self.n_objects, replace=False).tolist()
        return [cube(CUBE)] * self.n_objects, colours, ["cube"] * self.n_objects

    def _place_objects(self, rng, layout: Layout, specs: Sequence[ShapeSpec]) -> list[tuple[np.ndarray, float]]:
        """``(xy, yaw)`` per object; the object to move keeps its fingers' way clear."""
        return [layout.place_object(rng, s.radius, s.grasp if i == 0 else None, margin=0.02) for i, s in enumerate(specs)]

    def _naming(self) -> dict:
        """What the episode's metadata records of how the objects are named."""
        return {"target_color": self.episode["object_colors"][0]}

    def phrase(self, i: int) -> str:
        """What the instruction calls object ``i``."""
        return f"{self.episode['object_colors'][i]} cube"


class BySize(ByColour):
    """Two cubes of one seen colour, 3 cm and 5 cm wide (size is the only cue): "the larger cube",
    "the smaller cube"."""

    n_objects = 2

    def _objects(self, rng):
        colour = str(rng.choice(list(SEEN_COLORS)))
        which = str(rng.choice(sorted(SIZES)))
        other = next(k for k in SIZES if k != which)
        self._sizes = [which, other]
        return [cube(SIZES[which]), cube(SIZES[other])], [colour] * 2, ["cube"] * 2

    def _naming(self) -> dict:
        return {"target_size": self._sizes[0], "object_size_words": list(self._sizes)}

    def phrase(self, i: int) -> str:
        return f"{self.episode['object_size_words'][i]} cube"


class ByShape(ByColour):
    """Three 3 cm tall prisms of distinct shapes (from ``SHAPE_WORDS``, about 5 cm across) in
    distinct seen colours, named by shape."""

    def _objects(self, rng):
        names = rng.choice(sorted(SHAPE_WORDS), self.n_objects, replace=False).tolist()
        colours = rng.choice(list(SEEN_COLORS), self.n_objects, replace=False).tolist()
        return [make_shape(n, SHAPE_HEIGHT) for n in names], colours, [SHAPE_WORDS[n] for n in names]

    def _naming(self) -> dict:
        return {"target_shape": self.episode["object_words"][0]}

    def phrase(self, i: int) -> str:
        return self.episode["object_words"][i]


def spread_along_y(layout: Layout, place: Callable[[Layout], list[tuple[np.ndarray, float]]], min_gap: float,
                   what: str, tries: int = 200) -> list[tuple[np.ndarray, float]]:
    """Lay items out with ``place(trial_layout) -> [(xy, yaw), ...]`` until consecutive centres are
    at least ``min_gap`` apart in y (so "left of" / "right of" are unambiguous); ``layout`` then
    holds the accepted placement. ``what`` names the items in the error when no try succeeds."""
    for _ in range(tries):
        trial = layout.copy()
        try:
            placed = place(trial)
        except ValueError:  # no room this time
            continue
        if np.diff(np.sort([xy[1] for xy, _ in placed])).min() >= min_gap:
            layout.discs, layout.rects, layout.grasps = trial.discs, trial.rects, trial.grasps
            return placed
    raise RuntimeError(f"no layout with the {what} {min_gap:.2f} m apart along y in {tries} tries")


def relative_roles(rng, placed: Sequence[tuple[np.ndarray, float]]) -> tuple[str, int, int]:
    """(side, neighbour, reference) for three items spread along y: the reference is the middle
    one, the neighbour the one on a random side of it. Left and right are the robot's: it stands at
    -x facing +x, so its left is +y."""
    order = np.argsort([xy[1] for xy, _ in placed])  # right (-y) to left (+y)
    side = str(rng.choice(["left", "right"]))
    return side, int(order[2] if side == "left" else order[0]), int(order[1])


class ByRelative(ByColour):
    """Three cubes of distinct seen colours spread along y (consecutive centres at least
    ``MIN_GAP`` apart, so the neighbour on either side is unambiguous); the object to move is the
    left or right neighbour of the middle one (the reference), which is named by colour
    (:func:`relative_roles`)."""

    MIN_GAP = 0.08

    def _objects(self, rng):
        colours = rng.choice(list(SEEN_COLORS), self.n_objects, replace=False).tolist()
        return [cube(CUBE)] * self.n_objects, colours, ["cube"] * self.n_objects

    def _place_objects(self, rng, layout: Layout, specs):
        placed = spread_along_y(layout, lambda t: [t.place_object(rng, s.radius, s.grasp, margin=0.02) for s in specs],
                                self.MIN_GAP, "cubes")
        self._side, target, reference = relative_roles(rng, placed)
        rest = [i for i in range(len(placed)) if i not in (target, reference)]
        return [placed[i] for i in (target, reference, *rest)]  # to move, reference, the other

    def _naming(self) -> dict:
        return {"side": self._side, "reference_color": self.episode["object_colors"][1]}

    def phrase(self, i: int) -> str:
        if i == 0:
            return f"cube to the {self.episode['side']} of the {self.episode['reference_color']} cube"
        return super().phrase(i)


def grasp_lift_place(grasp_xy: np.ndarray, grasp_z: float, pick_yaw: float, place_xy: np.ndarray, release_z: float,
                     place_yaw: float, hover: float | None = None, yaw_symmetry: int = 2) -> KeypointSequence:
    """A top-down grasp, lift and place from (2,) TCP xy, TCP heights and gripper yaws: above the
    grasp, grasp (close), lift to ``CARRY_Z``, above the place, [down to ``hover`` above the
    release, still closed,] release (open), rise: 6 keypoints, 7 with ``hover``; ``yaw_symmetry``:
    the action's (:class:`~cliport6d.actions.KeypointSequence`; 2, the fingers', unless the caller
    knows more)."""
    pick, place = (0.0, 0.0, pick_yaw), (0.0, 0.0, place_yaw)
    kp = Keypoint.from_euler
    stop = () if hover is None else (kp([*place_xy, release_z + hover], place, gripper=GRIPPER_CLOSED),)
    return KeypointSequence((
        kp([*grasp_xy, grasp_z + ABOVE], pick, gripper=GRIPPER_OPEN),
        kp([*grasp_xy, grasp_z], pick, gripper=GRIPPER_CLOSED),
        kp([*grasp_xy, CARRY_Z], pick, gripper=GRIPPER_CLOSED),
        kp([*place_xy, CARRY_Z], place, gripper=GRIPPER_CLOSED),
        *stop,
        kp([*place_xy, release_z], place, gripper=GRIPPER_OPEN),
        kp([*place_xy, CARRY_Z], place, gripper=GRIPPER_OPEN),
    ), yaw_symmetry)


def top_down_move(obj, spec: ShapeSpec, place_xy: np.ndarray, rest_z: float,
                  obstacles: Sequence[tuple[np.ndarray, float]] = ()) -> KeypointSequence:
    """Pick ``obj`` (an actor of shape ``spec``) top-down and put it down with its origin at
    ``place_xy`` and its base ``rest_z`` above the table, keeping its yaw (:func:`grasp_lift_place`;
    the release is ``DROP`` above the rest height). ``obstacles``: (xy, radius) the open fingers
    should clear at the pick."""
    pose = actor_pose(obj)
    yaw = float(pose.euler[2])
    g = spec.grasp
    grasp_xy = pose.position[:2] + rot2(yaw) @ g.xy
    pick_yaw, place_yaw = choose_grasp(grasp_xy, [(yaw + g.yaw, yaw + g.yaw)], obstacles)
    grasp_z = pose.position[2] + spec.height - GRASP_BELOW_TOP
    place_xy = np.asarray(place_xy, dtype=np.float64) + rot2(yaw) @ g.xy
    release_z = rest_z + DROP + spec.height - GRASP_BELOW_TOP
    return grasp_lift_place(grasp_xy, grasp_z, pick_yaw, place_xy, release_z, place_yaw,
                            yaw_symmetry=grasp_symmetry(spec, grasp_xy, pick_yaw, obstacles))


def grasp_symmetry(spec: ShapeSpec, grasp_xy: np.ndarray, pick_yaw: float,
                   obstacles: Sequence[tuple[np.ndarray, float]]) -> int:
    """The ``yaw_symmetry`` of a :func:`top_down_move` of ``spec``, grasped at (2,) ``grasp_xy`` with
    ``pick_yaw`` among ``obstacles``. Always the fingers' half turn; with it, the shape's own turns
    (a cube's quarter turn; the move keeps the object's yaw, so the object ends turned by one of its
    symmetries) when the grasp is at the centre the shape turns about and every turned grasp clears
    the obstacles as the chosen one does: the least common multiple of the two. A disc (symmetry 0)
    counts as a 12-fold shape."""
    if np.linalg.norm(spec.grasp.xy) > 1e-6:  # a turned grasp is another grasp point, another cell
        return 2
    n = 12 if spec.symmetry <= 0 else int(round(2 * np.pi / spec.symmetry))
    want = min(finger_clearance(grasp_xy, pick_yaw, obstacles), GRASP_CLEARANCE)
    turned = [finger_clearance(grasp_xy, pick_yaw + 2 * np.pi * j / n, obstacles) for j in range(1, n)]
    return int(np.lcm(n, 2)) if all(c >= want - 1e-9 for c in turned) else 2
