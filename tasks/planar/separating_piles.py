"""separating-piles (CLIPort): push a pile of small blocks into the named one of two square zones."""

from __future__ import annotations

import numpy as np
import sapien

from cliport6d.actions import PUSH_HEIGHT, KeypointSequence, push
from cliport6d.colors import goal_colors, rgba
from cliport6d.geometry import Pose
from cliport6d.sim.gripper import FINGER_PAD_HALF_WIDTH
from cliport6d.sim.layout import sample_positions
from cliport6d.sim.objects import actor_pose, build_block, material, yaw_quat
from cliport6d.task import Task, register_task

ZONE_HALF = 0.075  # CLIPort's zones: 15 cm a side
ZONE_THICKNESS = 0.001  # a flat marker (visual only: blocks slide over it as over the table)
# Small blocks, 1.5 cm cubes (CLIPort: 50 blocks for a spatula): the closed fingers' tip is 3 cm
# across, so one sweep carries a block or two abreast, and 30 of them cover under a third of the
# zone, leaving room for the ones a push drives past the centre.
N_BLOCKS = 30
BLOCK_HALF = 0.0075
# The pile: blocks on a jittered square grid inside a disc (a compact heap the fingers can sweep
# from its rim), spacing above a block's diagonal so no two overlap at any yaw.
PILE_SPACING = 0.024
PILE_JITTER = 0.001
# The oracle starts this far behind a block (clear of it as the fingers descend) ...
PUSH_BEHIND = 0.01
# ... and sweeps it this far past the zone's edge, no farther: a push drives the blocks ahead of it
# as far as the one it aims at, and deeper sweeps (3.5 cm) shoved the blocks already inside out of
# the far side, back and forth, in one test episode in ten.
INSIDE_DEPTH = 0.02


def _pile_offsets(rng: np.random.RandomState, n: int) -> np.ndarray:
    """(n, 2) block offsets from the pile centre: the n grid points nearest it (grid turned and
    shifted at random, each point jittered)."""
    k = int(np.ceil(np.sqrt(n))) + 2
    g = (np.stack(np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1)), -1).reshape(-1, 2) + rng.uniform(-0.5, 0.5, 2))
    g = g * PILE_SPACING
    g = g[np.argsort(np.linalg.norm(g, axis=1))[:n]]
    a = rng.uniform(0, np.pi / 2)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return g @ rot.T + rng.uniform(-PILE_JITTER, PILE_JITTER, (n, 2))


# Radius of the pile's disc: its blocks' centres lie within 0.077 m (jitter included; a test checks).
PILE_RADIUS = 0.08
# Layouts drawn before giving up (one in twenty fails to fit the three discs in the workspace).
LAYOUT_TRIES = 50


def build_zone(scene, color: list[float], name: str, pose: Pose):
    """A flat square marker, ``ZONE_HALF`` a side-half, visual only (no collision), kinematic."""
    b = scene.create_actor_builder()
    b.add_box_visual(half_size=[ZONE_HALF, ZONE_HALF, ZONE_THICKNESS / 2],
                     material=material(color, roughness=0.9))
    b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
    return b.build_kinematic(name=name)


@register_task("separating-piles-seen-colors", variant="seen")
@register_task("separating-piles-unseen-colors", variant="unseen")
class SeparatingPiles(Task):
    """Push the pile of small blocks into the named square; the other square is a distractor.

    **Randomisations:** three distinct colours from the variant's goal colours (unseen variants use
    the unseen colours in val / test): the two zones' and the blocks'; which zone is the target;
    the zones' positions and yaws (15 cm squares, centres at least 0.2 m apart, both inside the
    workspace) and the pile's position (a disc of ``N_BLOCKS`` 1.5 cm blocks clear of both zones),
    its grid's turn and each block's jitter and yaw.

    **Instruction** (goal style, CLIPort's template): "push the pile of {block_color} blocks into
    the {square_color} square".

    **Success:** reward = fraction of the blocks whose centre lies inside the target square (in its
    frame, from the simulator); success when every block is in (reward 1: Ravens' "within 0.01 of
    the goal" admits no block out of 30). ``max_steps`` = 20 (CLIPort). A push may knock a block
    back out, so the reward can fall between steps.
    """

    max_steps = 20
    primitive = "push"
    reward_can_fall = True

    def _load_objects(self, rng, options):
        target_c, distractor_c, block_c = rng.choice(list(goal_colors(self.variant, self.split)), 3, replace=False).tolist()
        xy = self._layout(rng)
        yaws = rng.uniform(0, np.pi / 2, 2)
        self.zone_poses = [Pose([p[0], p[1], ZONE_THICKNESS / 2], yaw_quat(float(a))) for p, a in zip(xy[:2], yaws)]
        self.target_zone = build_zone(self.scene, rgba(target_c), "zone_target", self.zone_poses[0])
        self.distractor_zone = build_zone(self.scene, rgba(distractor_c), "zone_distractor", self.zone_poses[1])
        self.blocks = []
        for i, off in enumerate(_pile_offsets(rng, N_BLOCKS)):
            p = xy[2] + off
            self.blocks.append(build_block(self.scene, [BLOCK_HALF] * 3, rgba(block_c), f"block{i}",
                                           Pose([p[0], p[1], BLOCK_HALF], yaw_quat(float(rng.uniform(0, np.pi / 2))))))
        self.episode = {"block_color": block_c, "square_color": target_c, "distractor_color": distractor_c,
                        "n_blocks": N_BLOCKS,
                        "zones": [{"xy": np.round(z.position[:2], 4).tolist(), "yaw": round(float(a), 4)}
                                  for z, a in zip(self.zone_poses, yaws)],
                        "pile_xy": np.round(xy[2], 4).tolist()}

    @staticmethod
    def _layout(rng: np.random.RandomState) -> np.ndarray:
        """(3, 2) xy of the target zone, the distractor zone and the pile: discs that hold a zone at
        any yaw (its half diagonal; so the centres lie >= 0.21 m apart) and the pile, apart and
        inside the workspace."""
        zone_r = ZONE_HALF * np.sqrt(2)
        for _ in range(LAYOUT_TRIES):
            try:
                return sample_positions(rng, [zone_r, zone_r, PILE_RADIUS], margin=0.0)
            except ValueError:
                continue
        raise ValueError(f"no layout of two {2 * ZONE_HALF} m zones and a pile fits the workspace in {LAYOUT_TRIES} tries")

    def instruction(self) -> str:
        return f"push the pile of {self.episode['block_color']} blocks into the {self.episode['square_color']} square"

    def _block_xy(self) -> np.ndarray:
        """(N, 2) world xy of every block's centre."""
        return np.array([actor_pose(b).position[:2] for b in self.blocks])

    def _in_zone(self, xy: np.ndarray, zone: int = 0) -> np.ndarray:
        """(N,) whether each (N, 2) world point lies inside zone ``zone`` (0 target, 1 distractor), in its frame."""
        z = self.zone_poses[zone]
        local = np.c_[xy, np.zeros(len(xy))] @ z.rotation - z.position @ z.rotation
        return np.all(np.abs(local[:, :2]) < ZONE_HALF, axis=1)

    def reward(self) -> float:
        return float(np.mean(self._in_zone(self._block_xy())))

    def object_roles(self) -> dict[str, list]:
        inside = self._in_zone(self._block_xy())
        return {"block to push": [b for b, done in zip(self.blocks, inside) if not done],
                "target zone": [self.target_zone], "distractor zone": [self.distractor_zone]}

    def oracle(self) -> KeypointSequence | None:
        xy = self._block_xy()
        out = ~self._in_zone(xy)
        if not out.any():
            return None
        centre = self.zone_poses[0].position[:2]
        dist = np.linalg.norm(xy - centre, axis=1)
        k = int(np.argmax(np.where(out, dist, -1.0)))
        d = (centre - xy[k]) / dist[k]
        # The fingers from behind the block until its centre lies INSIDE_DEPTH past the edge; the
        # closed fingers' closing axis lies across the push, so they reach a pad's half width ahead.
        behind = BLOCK_HALF * np.sqrt(2) + FINGER_PAD_HALF_WIDTH
        travel = min(self._entry(xy[k], d) + INSIDE_DEPTH, dist[k])
        start = xy[k] - d * (behind + PUSH_BEHIND)
        end = xy[k] + d * (travel - behind)
        return push([*start, PUSH_HEIGHT], [*end, PUSH_HEIGHT])

    def _entry(self, xy: np.ndarray, d: np.ndarray) -> float:
        """Distance (metres) along the unit (2,) direction ``d`` from the (2,) point ``xy`` outside
        the target zone to where the ray enters it (the ray passes the zone's centre)."""
        z = self.zone_poses[0]
        r = z.rotation[:2, :2]
        p, v = r.T @ (xy - z.position[:2]), r.T @ d  # in the zone's frame
        with np.errstate(divide="ignore"):
            t = np.where(np.abs(v) > 1e-9, (-np.sign(v) * ZONE_HALF - p) / v, -np.inf)
        return float(max(t.max(), 0.0))  # entry: the last of the two slabs' near faces
