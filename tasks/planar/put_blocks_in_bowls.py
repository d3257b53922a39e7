"""put-blocks-in-bowls (CLIPort): pick the blocks of one colour and drop each into a bowl of another."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import KeypointSequence, pick_place
from cliport6d.colors import COLORS, goal_colors, rgba
from cliport6d.geometry import Pose, wrap_angle
from cliport6d.sim.layout import sample_positions
from cliport6d.sim.objects import actor_pose, build_block, build_bowl, yaw_quat
from cliport6d.task import Task, register_task

BLOCK_HALF = 0.02
BOWL_RADIUS = 0.06
BOWL_HEIGHT = 0.03


def grasp_yaw(yaw: float, symmetry: float = np.pi / 2) -> float:
    """The equivalent yaw of a symmetric object closest to 0 (a square block: quarter turns)."""
    return float(wrap_angle(yaw * (2 * np.pi / symmetry)) / (2 * np.pi / symmetry))


@register_task("put-blocks-in-bowls-seen-colors", variant="seen")
@register_task("put-blocks-in-bowls-unseen-colors", variant="unseen")
class PutBlocksInBowls(Task):
    """Put all blocks of the named colour into bowls of the other named colour.

    **Randomisations:** 1-3 bowls of the place colour, 1..n_bowls blocks of the pick colour
    (two distinct colours from the variant's goal colours; unseen variants use unseen colours in
    val/test), 0-6 distractor blocks or bowls of other colours, positions and block yaws.

    **Instruction** (goal style): "put the {pick} blocks in a {place} bowl".

    **Success:** every pick-colour block rests inside a distinct-or-shared place-colour bowl;
    reward = fraction of such blocks. ``max_steps`` = n_blocks + 1.
    """

    def _load_objects(self, rng, options):
        colors = list(goal_colors(self.variant, self.split))
        pick_c, place_c = rng.choice(colors, 2, replace=False).tolist()
        n_bowls = int(rng.randint(1, 4))
        n_blocks = int(rng.randint(1, n_bowls + 1))
        others = [c for c in COLORS if c not in (pick_c, place_c)]
        n_distract = int(rng.randint(0, 7))
        kinds = ["bowl"] * n_bowls + ["block"] * n_blocks + [("bowl" if rng.rand() < 0.5 else "block") for _ in range(n_distract)]
        cols = [place_c] * n_bowls + [pick_c] * n_blocks + [str(rng.choice(others)) for _ in range(n_distract)]
        radii = [BOWL_RADIUS + 0.01 if k == "bowl" else BLOCK_HALF * 1.5 for k in kinds]
        # Distractors that do not fit are dropped, as in Ravens; the goal objects always fit.
        while True:
            try:
                xy = sample_positions(rng, radii)
                break
            except ValueError:
                if len(kinds) == n_bowls + n_blocks:
                    raise
                kinds, cols, radii = kinds[:-1], cols[:-1], radii[:-1]
        self.bowls, self.blocks, self.distractors = [], [], []
        for i, (kind, c, p) in enumerate(zip(kinds, cols, xy)):
            if kind == "bowl":
                a = build_bowl(self.scene, BOWL_RADIUS, BOWL_HEIGHT, rgba(c), f"bowl{i}", Pose([p[0], p[1], 0.0], [1, 0, 0, 0]))
            else:
                yaw = float(rng.uniform(0, 2 * np.pi))
                a = build_block(self.scene, [BLOCK_HALF] * 3, rgba(c), f"block{i}", Pose([p[0], p[1], BLOCK_HALF], yaw_quat(yaw)))
            (self.bowls if i < n_bowls else self.blocks if i < n_bowls + n_blocks else self.distractors).append(a)
        self.max_steps = n_blocks + 1
        self.episode = {"pick_color": pick_c, "place_color": place_c, "n_bowls": n_bowls, "n_blocks": n_blocks,
                        "distractors": [f"{c} {k}" for k, c in zip(kinds[n_bowls + n_blocks:], cols[n_bowls + n_blocks:])]}

    def instruction(self) -> str:
        return f"put the {self.episode['pick_color']} blocks in a {self.episode['place_color']} bowl"

    def object_roles(self) -> dict[str, list]:
        # A block already in a goal bowl is left out: a keypoint there is at that bowl.
        placed = self._placed()
        return {"block to move": [b for b, done in zip(self.blocks, placed) if not done], "goal bowl": self.bowls,
                "distractor block": [a for a in self.distractors if a.name.startswith("block")],
                "distractor bowl": [a for a in self.distractors if a.name.startswith("bowl")]}

    def _in_bowl(self, block_pose: Pose, bowl_pose: Pose) -> bool:
        d = np.linalg.norm(block_pose.position[:2] - bowl_pose.position[:2])
        return bool(d < BOWL_RADIUS - BLOCK_HALF * 0.5 and block_pose.position[2] < BOWL_HEIGHT + 2 * BLOCK_HALF)

    def _placed(self) -> list[bool]:
        bowls = [actor_pose(b) for b in self.bowls]
        return [any(self._in_bowl(actor_pose(blk), bp) for bp in bowls) for blk in self.blocks]

    def reward(self) -> float:
        placed = self._placed()
        return float(np.mean(placed)) if placed else 1.0

    def oracle(self) -> KeypointSequence | None:
        placed = self._placed()
        if all(placed):
            return None
        k = placed.index(False)
        block = actor_pose(self.blocks[k])
        # Prefer an empty bowl so each block gets its own, as in CLIPort's matching.
        occupied = [any(self._in_bowl(actor_pose(b), actor_pose(bw)) for b in self.blocks) for bw in self.bowls]
        bowl = actor_pose(self.bowls[occupied.index(False) if False in occupied else 0])
        pick = block.position.copy()
        place = np.array([bowl.position[0], bowl.position[1], 0.006 + 2 * BLOCK_HALF + 0.01])
        # The block keeps its yaw into the round bowl, so the action turned by a quarter turn (the
        # cube grasped by its other faces) is the same: one label per picture (yaw_symmetry).
        yaw = grasp_yaw(block.euler[2])
        return pick_place(pick, place, pick_yaw=yaw, place_yaw=yaw, yaw_symmetry=4)
