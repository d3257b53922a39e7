"""packing-shapes (CLIPort's packing-unseen-shapes): put the named procedural shape into the brown box."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import KeypointSequence, pick_place
from cliport6d.colors import color_pool, rgba
from cliport6d.geometry import Pose
from cliport6d.sim.gripper import GRASP_BELOW_TOP, choose_grasp
from cliport6d.sim.layout import Layout, place_container
from cliport6d.sim.objects import actor_pose, yaw_quat
from cliport6d.sim.shapes import build_shape, make_shape, rot2, shape_set
from cliport6d.task import Task, register_task

N_OBJECTS = 5
SHAPE_HEIGHT = 0.02
WALL_TOP = 0.03
FLOOR = 0.004
INNER_HALF = (0.05, 0.075)  # CLIPort's container: 0.10-0.15 m a side
DROP_ABOVE_WALL = 0.006  # the shape is released just above the walls and drops in


@register_task("packing-shapes")
class PackingShapes(Task):
    """Pack the named shape into the brown box; four other shapes are distractors.

    **Randomisations:** container size (inner 10-15 cm a side, CLIPort's range), position and yaw;
    five distinct shapes drawn from the split's shape set: the 14 seen shapes
    (``cliport6d.sim.shapes.TRAIN_SHAPES``) in train, the 6 held-out ones (``HELD_OUT_SHAPES``) in
    val and test, as in CLIPort; colours (seen colours in train, CLIPort's evaluation palette in val
    / test); shape positions and yaws.

    **Instruction** (goal style, CLIPort's template): "pack the {shape} in the brown box".

    **Success:** the named shape rests inside the box (centre within the inner walls, below their
    top); reward 1 then, else 0. ``max_steps`` = 2 (CLIPort allows 1; one retry absorbs a missed
    grasp).
    """

    max_steps = 2
    lang_style = "goal"

    def _load_objects(self, rng, options):
        names = rng.choice(shape_set(self.split), N_OBJECTS, replace=False).tolist()
        colors = rng.choice(color_pool("unseen", self.split, N_OBJECTS), N_OBJECTS, replace=False).tolist()
        inner = np.array([rng.uniform(*INNER_HALF), rng.uniform(*INNER_HALF)])
        layout = Layout()
        self.container, self.container_pose, self.container_yaw = place_container(self.scene, rng, layout, inner,
                                                                                  WALL_TOP, FLOOR)
        self.inner = inner
        self.specs = [make_shape(n, SHAPE_HEIGHT) for n in names]
        self.objects = []
        for i, (spec, c) in enumerate(zip(self.specs, colors)):
            # the named shape (first) keeps its fingers' way clear; distractors only need room
            xy, yaw = layout.place_object(rng, spec.radius, spec.grasp if i == 0 else None, margin=0.02)
            self.objects.append(build_shape(self.scene, spec, rgba(c), f"shape{i}", Pose([xy[0], xy[1], 0.0], yaw_quat(yaw))))
        self.names, self.colors = names, colors
        self.episode = {"shape": names[0], "shapes": names, "colors": colors, "container_half": np.round(inner, 4).tolist()}

    def instruction(self) -> str:
        return f"pack the {self.names[0]} in the brown box"

    def _inside(self, i: int) -> bool:
        pose = actor_pose(self.objects[i])
        # the shape's centre (its frame is at the bottom face) against the inner walls
        c = pose.position + pose.rotation[:, 2] * SHAPE_HEIGHT / 2
        local = rot2(-self.container_yaw) @ (c[:2] - self.container_pose.position[:2])
        return bool(np.all(np.abs(local) < self.inner) and c[2] < WALL_TOP)

    def reward(self) -> float:
        return float(self._inside(0))

    def oracle(self) -> KeypointSequence | None:
        if self._inside(0):
            return None
        pose = actor_pose(self.objects[0])
        spec = self.specs[0]
        yaw = pose.euler[2]
        g = spec.grasp
        obstacles = [(actor_pose(o).position, s.radius) for o, s in zip(self.objects[1:], self.specs[1:])]
        grasp_xy = pose.position[:2] + rot2(yaw) @ g.xy
        pick_yaw, place_yaw = choose_grasp(grasp_xy, [(yaw + g.yaw, yaw + g.yaw)], obstacles)
        pick = np.array([*grasp_xy, pose.position[2] + SHAPE_HEIGHT - GRASP_BELOW_TOP])
        # keep the shape's yaw: its centre lands on the box's centre
        place_xy = self.container_pose.position[:2] + rot2(yaw) @ g.xy
        place = np.array([*place_xy, WALL_TOP + DROP_ABOVE_WALL + SHAPE_HEIGHT - GRASP_BELOW_TOP])
        return pick_place(pick, place, pick_yaw=pick_yaw, place_yaw=place_yaw)
