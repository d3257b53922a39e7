"""stack-block-pyramid-seq (CLIPort): build a six-block pyramid on a three-shade stand, one block per step."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import KeypointSequence, pick_place
from cliport6d.colors import brown_shades, color_pool, rgba
from cliport6d.geometry import Pose, wrap_angle
from cliport6d.sim.gripper import choose_grasp
from cliport6d.sim.layout import Layout
from cliport6d.sim.objects import actor_pose, build_block, yaw_quat
from cliport6d.sim.shapes import build_board, yaw_error
from cliport6d.task import Task, register_task

BLOCK_HALF = 0.02
STAND_TILE_HALF = (0.025, 0.025, 0.0025)  # three 5 x 5 x 0.5 cm tiles: CLIPort's 0.05 x 0.15 x 0.005 base
STAND_TOP = 2 * STAND_TILE_HALF[2]
# Block centres in the stand frame: bottom row (1 cm gaps), middle row, top (CLIPort's place_pos).
TARGETS = np.array([
    (0, -0.05, STAND_TOP + BLOCK_HALF), (0, 0.0, STAND_TOP + BLOCK_HALF), (0, 0.05, STAND_TOP + BLOCK_HALF),
    (0, -0.025, STAND_TOP + 3 * BLOCK_HALF), (0, 0.025, STAND_TOP + 3 * BLOCK_HALF),
    (0, 0.0, STAND_TOP + 5 * BLOCK_HALF)])
POS_TOL = 0.015  # xy metres (CLIPort / Ravens: 1 cm); blocks rest 1 cm apart
Z_TOL = 0.012
YAW_TOL = np.deg2rad(20)
PLACE_DROP = 0.006  # release the block this far above its resting height


@register_task("stack-block-pyramid-seq-seen-colors", variant="seen")
@register_task("stack-block-pyramid-seq-unseen-colors", variant="unseen")
class StackBlockPyramidSeq(Task):
    """Stack six blocks into a 3-2-1 pyramid on a stand, following one instruction per block.

    **Randomisations:** stand position and yaw (any); six distinct block colours from the variant's
    goal colours (unseen val / test draw from CLIPort's evaluation palette, the four unseen colours
    plus blue, red and green, since six distinct colours are needed); which colour goes where; block
    positions and yaws.

    **Instruction** (step style, CLIPort's templates): "put the {color} block on the
    {lightest / middle / darkest} brown block" for the bottom row, then "put the {color} block on
    the {c1} and {c2} blocks" for the two upper rows; "done stacking block pyramid." when complete.

    **Success:** each block within 1.5 cm (xy), 1.2 cm (z) and 20 degrees (quarter-turn symmetric)
    of its pyramid slot, built in order; reward = number of leading slots filled / 6 (each step
    adds 1/6, as in Ravens). ``max_steps`` = 8.
    """

    max_steps = 8
    lang_style = "step"

    def _load_objects(self, rng, options):
        colors = rng.choice(color_pool(self.variant, self.split, 6), 6, replace=False).tolist()
        layout = Layout()
        # the stand plus room for the fingers to place its outer blocks
        stand_xy, stand_yaw = layout.place_rect(rng, (STAND_TILE_HALF[0] + 0.02, 3 * STAND_TILE_HALF[1] + 0.02),
                                                lambda r: r.uniform(-np.pi, np.pi), margin=0.0)
        self.stand_pose = Pose([stand_xy[0], stand_xy[1], 0.0], yaw_quat(stand_yaw))
        shades = brown_shades(3)
        tiles = [((0, y, STAND_TILE_HALF[2]), STAND_TILE_HALF, c) for y, c in zip((-0.05, 0.0, 0.05), shades)]
        self.stand = build_board(self.scene, tiles, "stand", self.stand_pose)
        self.blocks = []
        for i, c in enumerate(colors):
            xy = layout.place_disc(rng, BLOCK_HALF * np.sqrt(2), margin=0.02)
            yaw = float(rng.uniform(-np.pi, np.pi))
            self.blocks.append(build_block(self.scene, [BLOCK_HALF] * 3, rgba(c), f"block{i}",
                                           Pose([xy[0], xy[1], BLOCK_HALF], yaw_quat(yaw))))
        self.colors = colors
        self.stand_yaw = stand_yaw
        self.targets = [self.stand_pose.transform_points(t[None])[0] for t in TARGETS]
        places = ["the lightest brown block", "the middle brown block", "the darkest brown block",
                  f"the {colors[0]} and {colors[1]} blocks", f"the {colors[1]} and {colors[2]} blocks",
                  f"the {colors[3]} and {colors[4]} blocks"]
        self.lang_goals = [f"put the {c} block on {p}" for c, p in zip(colors, places)]
        self.episode = {"colors": colors, "stand_xy": np.round(stand_xy, 4).tolist(), "stand_yaw": round(stand_yaw, 4)}

    # ---- state ------------------------------------------------------------------------------------------
    def _in_slot(self, i: int) -> bool:
        p = actor_pose(self.blocks[i])
        d = p.position - self.targets[i]
        return bool(np.linalg.norm(d[:2]) < POS_TOL and abs(d[2]) < Z_TOL
                    and yaw_error(p.euler[2], self.stand_yaw, np.pi / 2) < YAW_TOL)

    def progress(self) -> int:
        """Number of leading pyramid slots filled (the index of the current step)."""
        for i in range(len(self.blocks)):
            if not self._in_slot(i):
                return i
        return len(self.blocks)

    def object_roles(self) -> dict[str, list]:
        k = self.progress()
        return {"block to place": self.blocks[k:k + 1], "placed block": self.blocks[:k], "other block": self.blocks[k + 1:],
                "stand": [self.stand]}

    def instruction(self) -> str:
        k = self.progress()
        return self.lang_goals[k] if k < len(self.lang_goals) else "done stacking block pyramid."

    def reward(self) -> float:
        return self.progress() / len(self.blocks)

    def oracle(self) -> KeypointSequence | None:
        k = self.progress()
        if k == len(self.blocks):
            return None
        block = actor_pose(self.blocks[k])
        others = [(actor_pose(b).position, BLOCK_HALF * np.sqrt(2)) for j, b in enumerate(self.blocks) if j != k]
        # Fingers close across the stand's short side at the place, so they miss the neighbours; the
        # block is a cube, so any quarter turn of it is a grasp.
        place_yaw = float(wrap_angle(self.stand_yaw + np.pi / 2))
        picks = [block.euler[2] + n * np.pi / 2 for n in range(4)]
        pick_yaw, place_yaw = choose_grasp(block.position, [(p, place_yaw) for p in picks], others)
        place = self.targets[k] + [0, 0, PLACE_DROP]
        # Labels: pick_place's half turn only; a quarter turn would close the fingers along the row.
        return pick_place(block.position, place, pick_yaw=pick_yaw, place_yaw=place_yaw)
