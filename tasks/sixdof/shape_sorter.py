"""shape-sorter (VLMbench "place_into_shape_sorter"): put the named object through its hole of a shape sorter."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import KeypointSequence
from cliport6d.colors import SEEN_COLORS, rgba
from cliport6d.geometry import Pose, wrap_angle
from cliport6d.named_objects import (SHAPE_HEIGHT, SHAPE_WORDS as ALL_SHAPE_WORDS, grasp_lift_place, relative_roles,
                                     spread_along_y)
from cliport6d.sim.gripper import GRASP_BELOW_TOP, choose_grasp, finger_clearance
from cliport6d.sim.layout import Layout, rect_outline
from cliport6d.sim.objects import actor_pose, yaw_quat
from cliport6d.sim.shapes import ShapeSpec, build_shape, make_shape, rot2
from cliport6d.sim.sorter import SorterGeometry, build_sorter, chamber_of
from cliport6d.task import LiftCredit, Task, register_task

# The convex shapes (cliport6d.sim.shapes names) a sorter hole is cut for -> what the instruction
# calls the object. No triangle: its top-down grasp closes on a vertex, and the prism slips or drops
# when the wrist turns it to a hole's yaw.
SHAPE_WORDS = {n: ALL_SHAPE_WORDS[n] for n in ("square", "circle", "pentagon", "hexagon", "diamond")}
SORTER = SorterGeometry()   # 2 x 2 cells of 9.4 cm, top at 5.5 cm, holes 3 mm wider than their shape all round, bevelled
SORTER_COLOR = [0.80, 0.72, 0.58, 1.0]  # light wood: none of the objects' colours
HOVER = 0.01                # the object's bottom this far above the plate before going in (see the oracle)
INSERT = 0.012              # release with the object's bottom this far below the plate's top (partway in)


def _turns(yaw: float, goal: float, symmetry: float) -> list[float]:
    """Every turn (radians, in (-pi, pi]) that takes an object at ``yaw`` to ``goal`` modulo its symmetry."""
    if symmetry <= 0:
        return [0.0]
    n = int(round(2 * np.pi / symmetry))
    return sorted({round(float(wrap_angle(goal - yaw + k * symmetry)), 9) for k in range(n)})


@register_task("place-into-shape-sorter-shape")
class ShapeSorterShape(LiftCredit, Task):
    """Put the object of the named shape into the shape sorter, through the hole of its shape.

    **Scene:** a static shape sorter (``cliport6d.sim.sorter``: a hollow 20 cm square box, top
    5.5 cm above the table, 2 x 2 cells each with a shaped through-hole 3 mm wider than its shape
    all round, its rim bevelled 3 mm, and a chamber below it) and three 3 cm tall prisms of distinct convex shapes (from
    ``SHAPE_WORDS``: cube, cylinder, pentagon, hexagon, diamond; about 5 cm
    across) in distinct seen colours. Three holes match the objects, the fourth a shape not on the
    table. **Randomisations:** the shapes, the fourth hole's shape, which cell each hole is in, each
    hole's yaw, which object is named, colours, the sorter's and the objects' positions and yaws.

    **Instruction:** "put the {shape} into the shape sorter".

    **Success:** the named object lies inside the chamber under its own hole (its centre below the
    plate, within that cell's dividers), read from the simulator. The object only gets there through
    that hole, with its yaw matched to the hole's (within the shape's symmetry); another object in
    that chamber, or the named one in another chamber (a hexagon fits a cylinder's hole), is not
    success. **Reward:** 1 on success; otherwise 0.5 once the named object has been grasped and
    lifted 3 cm (kept for the episode), 0 before. ``max_steps`` = 2.

    **Oracle** (one action, 7 keypoints): above the object, top-down grasp (close), lift, above the
    hole with the object turned to the hole's yaw (of the turns the shape's symmetry allows, the
    one the wrist makes best, ``choose_grasp``), down to 1 cm above the plate, on until the object
    is 1.2 cm into the hole (open: it drops into the chamber), rise. The stop above the plate is
    there because the executor ends a long carry up to 6 mm off its target, more than the hole's
    clearance, and a short straight descent ends within about 2 mm.
    """

    max_steps = 2
    n_objects = 3

    # ---- scene ---------------------------------------------------------------------------------------
    def _objects(self, rng) -> tuple[list[str], list[str]]:
        """(shape names, colours) of the objects, then of the fourth hole: four shapes, three colours."""
        names = rng.choice(sorted(SHAPE_WORDS), self.n_objects + 1, replace=False).tolist()
        colours = rng.choice(list(SEEN_COLORS), self.n_objects, replace=False).tolist()
        return names, colours

    def _place_objects(self, rng, layout: Layout, specs: list[ShapeSpec], obstacles) -> list[tuple[np.ndarray, float]]:
        # every object keeps its fingers' way clear of the sorter's walls and the objects placed before it
        return [layout.place_object(rng, s.radius, s.grasp, margin=0.02, obstacles=obstacles) for s in specs]

    def _choose_target(self, rng, placed: list[tuple[np.ndarray, float]]) -> int:
        """Which object the instruction names (the objects' shapes and colours are already random)."""
        return 0

    def _load_objects(self, rng, options):
        names, colours = self._objects(rng)
        layout = Layout()
        sxy, syaw = layout.place_rect(rng, SORTER.half, lambda r: r.uniform(-np.pi, np.pi), margin=0.02)
        self.sorter_pose = Pose([sxy[0], sxy[1], 0.0], yaw_quat(syaw))
        specs = [make_shape(n, SHAPE_HEIGHT) for n in names]
        cells = rng.permutation(len(specs)).tolist()  # cells[i]: the cell of shape i's hole
        local_yaws = [float(rng.uniform(0, s.symmetry or 2 * np.pi)) for s in specs]
        by_cell = sorted(range(len(specs)), key=lambda i: cells[i])
        self.sorter = build_sorter(self.scene, SORTER, [(specs[i], local_yaws[i]) for i in by_cell], SORTER_COLOR,
                                   "shape_sorter", self.sorter_pose)
        centres = SORTER.cell_centres()
        self.hole_xy = [sxy + rot2(syaw) @ centres[cells[i]] for i in range(self.n_objects)]
        self.hole_yaw = [float(syaw + local_yaws[i]) for i in range(self.n_objects)]
        self.cells = cells[: self.n_objects]
        self.specs = specs[: self.n_objects]
        walls = rect_outline(sxy, syaw, SORTER.half)
        placed = self._place_objects(rng, layout, self.specs, walls)
        self.objects = [build_shape(self.scene, s, rgba(c), f"object{i}", Pose([xy[0], xy[1], 0.0], yaw_quat(yaw)))
                        for i, (s, c, (xy, yaw)) in enumerate(zip(self.specs, colours, placed))]
        self.target = self._choose_target(rng, placed)
        self.episode = {"object_shapes": names[: self.n_objects], "object_words": [SHAPE_WORDS[n] for n in names[: self.n_objects]],
                        "object_colors": colours, "hole_shapes": [names[i] for i in by_cell],
                        "sorter_xy": np.round(sxy, 4).tolist(), "sorter_yaw": round(float(syaw), 4)}

    # ---- language, state, reward ------------------------------------------------------------------
    def target_phrase(self) -> str:
        return self.episode["object_words"][self.target]

    def instruction(self) -> str:
        return f"put the {self.target_phrase()} into the shape sorter"

    def chamber(self, obj: int) -> int | None:
        """The sorter cell whose chamber holds object ``obj``'s centre (None: not in the sorter), read
        from the simulator."""
        pose = actor_pose(self.objects[obj])
        centre = pose.transform_points(np.array([[0.0, 0.0, self.specs[obj].height / 2]]))[0]
        return chamber_of(SORTER, self.sorter_pose, centre)

    def in_own_hole(self, obj: int) -> bool:
        """Object ``obj`` went through the hole of its shape."""
        return self.chamber(obj) == self.cells[obj]

    def reward(self) -> float:
        if self.in_own_hole(self.target):
            return 1.0
        return 0.5 * float(self._lifted)

    def object_roles(self) -> dict[str, list]:
        return {"object to insert": [self.objects[self.target]], "shape sorter": [self.sorter],
                "distractor object": [o for i, o in enumerate(self.objects) if i != self.target]}

    # ---- oracle ---------------------------------------------------------------------------------------
    def oracle(self) -> KeypointSequence | None:
        if self.success() or self.chamber(self.target) is not None:  # done, or dropped into the wrong chamber
            return None
        if actor_pose(self.objects[self.target]).rotation[2, 2] < 0.9:  # knocked over: no top-down grasp
            return None
        return self.insert_action(self.target, self.target)

    def insert_action(self, obj: int, hole: int) -> KeypointSequence:
        """Pick object ``obj`` top-down and drop it into the hole cut for object ``hole``'s shape,
        turned to that hole's yaw (modulo ``obj``'s symmetry)."""
        pose, spec = actor_pose(self.objects[obj]), self.specs[obj]
        yaw, g = float(pose.euler[2]), spec.grasp
        others = [(actor_pose(o).position, s.radius) for i, (o, s) in enumerate(zip(self.objects, self.specs)) if i != obj]
        grasp_xy = pose.position[:2] + rot2(yaw) @ g.xy
        pairs = [(yaw + g.yaw, yaw + g.yaw + d) for d in _turns(yaw, self.hole_yaw[hole], spec.symmetry)]

        def place_xy(pick_yaw: float, place_yaw: float) -> np.ndarray:
            # the object turns with the hand: its grasp point ends above the hole's centre, turned likewise
            return self.hole_xy[hole] + rot2(yaw + place_yaw - pick_yaw) @ g.xy

        pick_yaw, place_yaw = choose_grasp(grasp_xy, pairs, others,
                                           place_clearance=lambda p, q: finger_clearance(place_xy(p, q), q, others))
        grasp_z = pose.position[2] + spec.height - GRASP_BELOW_TOP
        release_z = SORTER.height - INSERT + spec.height - GRASP_BELOW_TOP
        return grasp_lift_place(grasp_xy, grasp_z, pick_yaw, place_xy(pick_yaw, place_yaw), release_z, place_yaw,
                                hover=INSERT + HOVER)


@register_task("place-into-shape-sorter-color")
class ShapeSorterColor(ShapeSorterShape):
    """Put the object of the named colour into the shape sorter, through the hole of its shape.

    **Scene / randomisations / success / reward / oracle:** as ``place-into-shape-sorter-shape``
    (three distinct shapes in three distinct seen colours, so the colour names one object).
    **Instruction:** "put the {color} object into the shape sorter".
    """

    def target_phrase(self) -> str:
        return f"{self.episode['object_colors'][self.target]} object"


@register_task("place-into-shape-sorter-relative")
class ShapeSorterRelative(ShapeSorterShape):
    """Put the object to the left (or right) of the object of a named shape into the shape sorter.

    **Scene:** as ``place-into-shape-sorter-shape``, with the three objects spread along y
    (consecutive centres at least ``MIN_GAP`` apart in y, so the neighbour on either side is
    unambiguous); the named reference is the middle one. Left and right are the robot's: it stands
    at -x facing +x, so its left is +y. **Randomisations:** the side, as the shape variant's.
    **Instruction:** "put the object to the {left|right} of the {shape} into the shape sorter".
    **Success / reward / oracle:** as ``place-into-shape-sorter-shape``, for the neighbour.
    """

    MIN_GAP = 0.08

    def _place_objects(self, rng, layout: Layout, specs, obstacles):
        return spread_along_y(layout, lambda t: super(ShapeSorterRelative, self)._place_objects(rng, t, specs, obstacles),
                              self.MIN_GAP, "objects")

    def _choose_target(self, rng, placed):
        self._side, target, self.reference = relative_roles(rng, placed)
        return target

    def _load_objects(self, rng, options):
        super()._load_objects(rng, options)
        self.episode.update(side=self._side, reference_word=self.episode["object_words"][self.reference], target=self.target)

    def target_phrase(self) -> str:
        return f"object to the {self.episode['side']} of the {self.episode['reference_word']}"
