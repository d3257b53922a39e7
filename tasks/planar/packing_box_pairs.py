"""packing-box-pairs (CLIPort): pack the boxes of two named colours into a brown container, among distractors."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import KeypointSequence, pick_place
from cliport6d.colors import color_pool, rgba
from cliport6d.geometry import Pose
from cliport6d.sim.gripper import choose_grasp
from cliport6d.sim.layout import Layout, place_container, rect_outline
from cliport6d.sim.objects import actor_pose, build_block, yaw_quat
from cliport6d.sim.shapes import CONTAINER_WALL, Grasp, rot2
from cliport6d.task import Task, register_task

# Box sizes (x is the side the gripper closes across, at most 5 cm; heights keep the fingers above
# the container walls when a box is set down).
SIZE_X = (0.03, 0.05)
SIZE_Y = (0.03, 0.06)
SIZE_Z = (0.04, 0.05)
WALL_TOP = 0.02  # container walls reach 2 cm above the table
FLOOR = 0.004
# Slots in the container: boxes in a row stand 1.5 cm apart along y; rows are 3.5 cm apart along x,
# the room the fingers need to open beside a box; 1.2 cm to the walls.
GAP_Y, GAP_X, MARGIN = 0.015, 0.035, 0.012
GRASP_BELOW = 0.012  # TCP below a box's top when grasping (pads clear the walls by >= 2.5 mm)
PLACE_DROP = 0.005
N_DISTRACTORS = 4


@register_task("packing-box-pairs-seen-colors", variant="seen")
@register_task("packing-box-pairs-unseen-colors", variant="unseen")
class PackingBoxPairs(Task):
    """Pack every box of two named colours into the brown container; boxes of other colours stay out.

    **Randomisations:** container position and yaw; the boxes that fill it (1-2 rows of 2-3 boxes,
    each 3-5 x 3-6 x 4-5 cm, so the container is sized to them as in CLIPort's KD-tree packing);
    two goal colours from the variant's goal colours (unseen variants use unseen colours in val /
    test) with both present; four distractor boxes of the variant's other colours; all box
    positions and yaws on the table.

    **Instruction** (goal style, CLIPort's template): "pack all the {c1} and {c2} blocks into the
    brown box".

    **Success:** every goal-colour box rests inside the container (centre within its inner walls,
    not stacked); reward = fraction of goal-colour boxes inside. ``max_steps`` = n_boxes + 2.
    """

    lang_style = "goal"

    def _load_objects(self, rng, options):
        pool = color_pool(self.variant, self.split, 3)
        c1, c2 = rng.choice(pool, 2, replace=False).tolist()
        others = [c for c in pool if c not in (c1, c2)]
        n_rows, n_cols = int(rng.randint(1, 3)), int(rng.randint(2, 4))
        sizes = [[np.array([rng.uniform(*SIZE_X), rng.uniform(*SIZE_Y), rng.uniform(*SIZE_Z)]) for _ in range(n_cols)]
                 for _ in range(n_rows)]
        row_x = [max(s[0] for s in row) for row in sizes]
        row_y = [sum(s[1] for s in row) + GAP_Y * (n_cols - 1) for row in sizes]
        inner = np.array([sum(row_x) + GAP_X * (n_rows - 1) + 2 * MARGIN, max(row_y) + 2 * MARGIN]) / 2
        # slot centres in the container frame
        slots, box_sizes = [], []
        x = -inner[0] + MARGIN
        for r, row in enumerate(sizes):
            y = -row_y[r] / 2
            for s in row:
                slots.append(np.array([x + row_x[r] / 2, y + s[1] / 2]))
                box_sizes.append(s)
                y += s[1] + GAP_Y
            x += row_x[r] + GAP_X
        n = len(slots)
        colors = [c1, c2] + [str(rng.choice([c1, c2])) for _ in range(n - 2)]
        colors = [colors[i] for i in rng.permutation(n)]

        layout = Layout()
        self.container, self.container_pose, self.container_yaw = place_container(self.scene, rng, layout, inner,
                                                                                  WALL_TOP, FLOOR)
        self.inner = inner
        cxy, cyaw = self.container_pose.position[:2], self.container_yaw
        self.slots = [cxy + rot2(cyaw) @ s for s in slots]
        self.sizes = box_sizes
        self.boxes, self.distractors = [], []
        d_sizes = [np.array([rng.uniform(*SIZE_X), rng.uniform(*SIZE_Y), rng.uniform(*SIZE_Z)]) for _ in range(N_DISTRACTORS)]
        d_colors = [str(rng.choice(others)) for _ in range(N_DISTRACTORS)]
        # the goal boxes' fingers must clear the walls and the slots the boxes will fill
        keep_clear = rect_outline(cxy, cyaw, inner + CONTAINER_WALL) + [(p, float(np.linalg.norm(s[:2])) / 2)
                                                               for p, s in zip(self.slots, box_sizes)]
        for i, (s, c) in enumerate(zip(box_sizes + d_sizes, colors + d_colors)):
            r = float(np.linalg.norm(s[:2])) / 2
            grasp = Grasp(np.zeros(2), -np.pi / 2, float(s[0])) if i < n else None  # closes across x
            try:
                xy, yaw = layout.place_object(rng, r, grasp, margin=0.02, obstacles=keep_clear)
            except ValueError:
                if i < n:
                    raise
                break  # distractors that do not fit are dropped, as in Ravens
            a = build_block(self.scene, (s / 2).tolist(), rgba(c), f"box{i}", Pose([xy[0], xy[1], s[2] / 2], yaw_quat(yaw)))
            (self.boxes if i < n else self.distractors).append(a)
        self.box_colors = colors
        self.d_sizes = d_sizes[:len(self.distractors)]
        self.max_steps = n + 2
        self.episode = {"colors": [c1, c2], "n_boxes": n, "box_colors": colors,
                        "distractor_colors": d_colors[:len(self.distractors)], "container_half": np.round(inner, 4).tolist()}

    def instruction(self) -> str:
        c1, c2 = self.episode["colors"]
        return f"pack all the {c1} and {c2} blocks into the brown box"

    def _inside(self, actor, half_z: float) -> bool:
        p = actor_pose(actor).position
        local = rot2(-self.container_yaw) @ (p[:2] - self.container_pose.position[:2])
        return bool(np.all(np.abs(local) < self.inner) and p[2] < FLOOR + half_z + 0.01)

    def _packed(self) -> list[bool]:
        return [self._inside(b, s[2] / 2) for b, s in zip(self.boxes, self.sizes)]

    def reward(self) -> float:
        return float(np.mean(self._packed()))

    def oracle(self) -> KeypointSequence | None:
        packed = self._packed()
        if all(packed):
            return None
        k = packed.index(False)
        box = actor_pose(self.boxes[k])
        # its own slot, or (after a stray placement) the nearest free one it fits in
        occupied = [any(np.linalg.norm(actor_pose(b).position[:2] - s) < 0.02 for j, b in enumerate(self.boxes) if j != k)
                    for s in self.slots]
        fits = [j for j, sz in enumerate(self.sizes) if not occupied[j] and np.all(sz[:2] >= self.sizes[k][:2] - 1e-9)]
        slot = k if not occupied[k] or not fits else fits[0]
        obstacles = [(actor_pose(b).position, float(np.linalg.norm(s[:2])) / 2)
                     for j, (b, s) in enumerate(zip(self.boxes + self.distractors, self.sizes + self.d_sizes)) if j != k]
        # close across the box's x side at the pick and across the container's x at the place
        yaw, cyaw = box.euler[2], self.container_yaw
        pairs = [(yaw - np.pi / 2 + a, cyaw - np.pi / 2 + b) for a in (0, np.pi) for b in (0, np.pi)]
        pick_yaw, place_yaw = choose_grasp(box.position, pairs, obstacles)
        h = self.sizes[k][2]
        pick = box.position + [0, 0, h / 2 - GRASP_BELOW]
        place = np.array([*self.slots[slot], FLOOR + h - GRASP_BELOW + PLACE_DROP])
        return pick_place(pick, place, pick_yaw=pick_yaw, place_yaw=place_yaw)
