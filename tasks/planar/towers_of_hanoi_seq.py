"""towers-of-hanoi-seq (CLIPort): move three rings between the pegs of a stand, one instructed move per step."""

from __future__ import annotations

from collections import deque
from types import MappingProxyType

import numpy as np

from cliport6d.actions import KeypointSequence, pick_place
from cliport6d.colors import brown_shades, color_pool, rgba
from cliport6d.geometry import Pose
from cliport6d.sim.gripper import GRASP_BELOW_TOP, choose_grasp
from cliport6d.sim.layout import Layout
from cliport6d.sim.objects import actor_pose, yaw_quat
from cliport6d.sim.shapes import build_board, build_ring
from cliport6d.task import Task, register_task

N_DISKS = 3
RING_OUTER = (0.020, 0.0245, 0.029)  # disk 0 is the smallest (CLIPort's order); widest grasp 5.8 cm
RING_INNER = 0.012
RING_HEIGHT = 0.02
STAND_HALF = (0.06, 0.18, 0.005)  # CLIPort's 0.12 x 0.36 x 0.01 stand
STAND_TOP = 2 * STAND_HALF[2]
PEG_RADIUS = 0.005
# Above the stand; visual only (the rings' collision is solid, see build_ring). Lower than one ring,
# so that wherever a ring sits the height map shows the ring's top and not a peg standing through
# its hole: a grasp read off the map would close above a lone ring.
PEG_HEIGHT = 0.015
PEG_Y = (-0.12, 0.0, 0.12)  # in the stand frame (CLIPort's rod_pos)
ROD_NAMES = ("lighter brown side", "middle of the stand", "darker brown side")
ON_ROD_TOL = 0.015  # xy metres from a peg (the executor places to about 5 mm, up to 1 cm)
LEVEL_TOL = 0.004  # a resting ring's bottom is this close to a stacking level
PLACE_DROP = 0.005


def hanoi_moves(n: int, src: int = 0, dst: int = 2, via: int = 1) -> list[tuple[int, int, int]]:
    """The optimal (disk, from, to) sequence moving disks 0..n-1 (0 smallest) from ``src`` to ``dst``."""
    if n == 0:
        return []
    return hanoi_moves(n - 1, src, via, dst) + [(n - 1, src, dst)] + hanoi_moves(n - 1, via, dst, src)


def legal_moves(state: tuple[int, ...]):
    """(disk, to) moves of a top disk onto an empty rod or a larger disk; ``state[d]`` = rod of disk d."""
    tops = {}
    for d in range(len(state)):  # smallest first, so the first seen on a rod is its top
        tops.setdefault(state[d], d)
    for rod, d in tops.items():
        for to in range(3):
            if to != rod and (to not in tops or tops[to] > d):
                yield d, to


def first_move(start: tuple[int, ...], goal: tuple[int, ...]) -> tuple[int, int] | None:
    """The first (disk, to) of a shortest legal move sequence from ``start`` to ``goal`` (BFS)."""
    if start == goal:
        return None
    prev = {start: None}
    q = deque([start])
    while q:
        s = q.popleft()
        for d, to in legal_moves(s):
            t = s[:d] + (to,) + s[d + 1:]
            if t in prev:
                continue
            prev[t] = (s, (d, to))
            if t == goal:
                while prev[t][0] != start:
                    t = prev[t][0]
                return prev[t][1]
            q.append(t)
    return None


@register_task("towers-of-hanoi-seq-seen-colors", variant="seen")
@register_task("towers-of-hanoi-seq-unseen-colors", variant="unseen")
class TowersOfHanoiSeq(Task):
    """Solve a three-ring Towers of Hanoi on a three-peg stand, following one instruction per move.

    **Randomisations:** stand position and yaw; three distinct ring colours from the variant's goal
    colours (unseen variants use the unseen colours in val / test); ring yaws. The rings (outer
    diameters 4.0, 4.9 and 5.8 cm, 2 cm tall) start stacked on the peg of the lighter brown side.
    The pegs are drawn, 1.5 cm tall (below a ring's top), but have no collision, and the rings
    collide as solid discs (see ``cliport6d.sim.shapes.build_ring``): a ring is "on" a peg by
    position.

    **Instruction** (step style, CLIPort's template): "move the {color} ring to the {lighter brown
    side / middle of the stand / darker brown side}" along the optimal 7-move solution; "solved
    towers of hanoi." when done.

    **Success:** the rings' arrangement (the peg each ring rests on: within 1.5 cm of it, level, at
    a stacking height) passes through the 7 states of the solution in order; a move that leaves the
    solution's path earns nothing (the oracle finds its way back by search). Reward = moves
    completed / 7 (each adds 1/7, as in Ravens). ``max_steps`` = 10.
    """

    max_steps = 10
    lang_style = "step"
    # A model's pick and place grasp and release a ring as the oracle does. The default grasp, 2 cm
    # below the top, closes the fingers on the ring below too; the default release, 5 cm above the
    # top, lets a ring land off its level or peg and costs moves.
    primitive_heights = MappingProxyType({"pick_depth": GRASP_BELOW_TOP,
                                          "place_clearance": RING_HEIGHT - GRASP_BELOW_TOP + PLACE_DROP})

    def _load_objects(self, rng, options):
        colors = rng.choice(color_pool(self.variant, self.split, N_DISKS), N_DISKS, replace=False).tolist()
        layout = Layout()
        xy, yaw = layout.place_rect(rng, STAND_HALF[:2], lambda r: r.uniform(-np.pi, np.pi), margin=0.0)
        self.stand_pose = Pose([xy[0], xy[1], 0.0], yaw_quat(yaw))
        self.stand_yaw = yaw
        shades = brown_shades(3)
        sec = STAND_HALF[1] / 3
        boxes = [((0, y, STAND_HALF[2]), (STAND_HALF[0], sec, STAND_HALF[2]), c) for y, c in zip(PEG_Y, shades)]
        pegs = [((0, y, STAND_TOP + PEG_HEIGHT / 2), PEG_RADIUS, PEG_HEIGHT / 2, shades[1]) for y in PEG_Y]
        self.stand = build_board(self.scene, boxes, "stand", self.stand_pose, cylinders=pegs, cylinder_collision=False)
        self.pegs = [self.stand_pose.transform_points(np.array([[0, y, STAND_TOP]]))[0] for y in PEG_Y]
        self.rings = []
        base = self.pegs[0]
        for d in range(N_DISKS):
            level = N_DISKS - 1 - d  # the largest (disk 2) at the bottom
            z = STAND_TOP + level * (RING_HEIGHT + 0.0005)
            self.rings.append(build_ring(self.scene, RING_OUTER[d], RING_INNER, RING_HEIGHT, rgba(colors[d]), f"ring{d}",
                                         Pose([base[0], base[1], z], yaw_quat(float(rng.uniform(-np.pi, np.pi))))))
        self.colors = colors
        self.moves = hanoi_moves(N_DISKS)
        states = [(0,) * N_DISKS]
        for d, _, to in self.moves:
            states.append(states[-1][:d] + (to,) + states[-1][d + 1:])
        self.states = states
        self.lang_goals = [f"move the {colors[d]} ring to the {ROD_NAMES[to]}" for d, _, to in self.moves]
        self._progress = 0
        self.episode = {"colors": colors, "stand_xy": np.round(xy, 4).tolist(), "stand_yaw": round(yaw, 4)}

    # ---- state ------------------------------------------------------------------------------------------
    def rods(self) -> tuple[int | None, ...]:
        """The peg each ring rests on (None when it is elsewhere, tilted, or held between levels)."""
        out = []
        for ring in self.rings:
            pose = actor_pose(ring)
            p = pose.position
            d = [np.linalg.norm(p[:2] - peg[:2]) for peg in self.pegs]
            k = int(np.argmin(d))
            level = (p[2] - STAND_TOP) / RING_HEIGHT
            resting = abs(level - round(level)) * RING_HEIGHT < LEVEL_TOL and 0 <= round(level) < N_DISKS
            flat = abs(pose.euler[0]) < 0.2 and abs(pose.euler[1]) < 0.2
            out.append(k if d[k] < ON_ROD_TOL and resting and flat else None)
        return tuple(out)

    def progress(self) -> int:
        """Moves of the solution completed so far (the state walks the solution's path in order)."""
        if not hasattr(self, "rings"):
            return 0
        state = self.rods()
        while self._progress < len(self.moves) and state == self.states[self._progress + 1]:
            self._progress += 1
        return self._progress

    def instruction(self) -> str:
        k = self.progress()
        return self.lang_goals[k] if k < len(self.lang_goals) else "solved towers of hanoi."

    def reward(self) -> float:
        return self.progress() / len(self.moves)

    def oracle(self) -> KeypointSequence | None:
        k = self.progress()
        if k == len(self.moves):
            return None
        state = self.rods()
        goal = self.states[k + 1]
        stray = [d for d, r in enumerate(state) if r is None]
        if stray:  # put a ring that is off the pegs back where the solution has it
            d = stray[0]
            to = self.states[k][d]
        else:
            d, to = first_move(state, goal)
        ring = actor_pose(self.rings[d])
        n_below = sum(1 for j, r in enumerate(state) if r == to and j != d)
        pick = ring.position + [0, 0, RING_HEIGHT - GRASP_BELOW_TOP]
        place = np.array([*self.pegs[to][:2], STAND_TOP + (n_below + 1) * RING_HEIGHT - GRASP_BELOW_TOP + PLACE_DROP])
        # close across the stand (away from the neighbouring pegs); rings are round, so keep the yaw
        across = self.stand_yaw + np.pi / 2
        pick_yaw, place_yaw = choose_grasp(pick, [(across, across)])
        return pick_place(pick, place, pick_yaw=pick_yaw, place_yaw=place_yaw)
