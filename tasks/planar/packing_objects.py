"""packing-{seen,unseen}-objects-{seq,group} (CLIPort's packing-google-objects tasks) with LIBERO's
scanned groceries (``cliport6d.sim.household``): pack the named objects into the brown box."""

from __future__ import annotations

import numpy as np

from cliport6d.actions import KeypointSequence, pick_place
from cliport6d.colors import BROWN_BOX
from cliport6d.geometry import Pose
from cliport6d.policy import PlanarPrimitive
from cliport6d.sim.gripper import FINGER_TIP_BELOW_TCP, choose_grasp
from cliport6d.sim.household import build_household, geometry, object_set
from cliport6d.sim.layout import Layout, rect_outline
from cliport6d.sim.objects import actor_pose, yaw_quat
from cliport6d.sim.shapes import CONTAINER_WALL, Grasp, build_container, rot2
from cliport6d.task import Task, register_task

WALL_TOP = 0.03  # box walls 3 cm high: objects are dropped in from just above them
FLOOR = 0.004
# Objects stand side by side in the box, narrow side along the box's x: 1.5 cm apart and from the
# walls (they are released above the walls, so the fingers never reach between them).
GAP, MARGIN = 0.015, 0.015
# The fingertips clear the walls by this much when an object is released.
RELEASE_ABOVE_WALL = 0.008
N_DISTRACTORS = 2
# The planar primitive's grasp rule (a model's pick executes the same way): this far below the top.
_PRIMITIVE = PlanarPrimitive()


def grasp_z(top: float) -> float:
    """TCP height grasping an object whose top is at ``top`` (the planar primitive's rule)."""
    return max(top - _PRIMITIVE.pick_depth, _PRIMITIVE.min_z)


def narrow_yaw(name: str) -> float:
    """Gripper yaw (in the object's frame) that closes across the object's narrow side."""
    half = geometry(name).half
    return -np.pi / 2 if half[0] < half[1] else 0.0  # yaw 0 closes along the object's y


@register_task("packing-seen-objects-seq", variant="seen")
@register_task("packing-unseen-objects-seq", variant="unseen")
class PackingObjectsSeq(Task):
    """Pack the objects the instructions name, one per step, into the brown box.

    **Randomisations:** 1-3 objects to pack and 2 distractors, distinct objects drawn from the
    variant's object set (``cliport6d.sim.household.object_set``: seen variants use all 21 in every
    split; unseen variants train on 15 and are validated / tested on the 6 held-out ones, CLIPort's
    protocol); the box, sized to hold the objects side by side (as CLIPort's KD-tree sizes it to its
    objects), its position and yaw; object positions and yaws on the table.

    **Instruction** (step style, CLIPort's template): "pack the {object} in the brown box", naming
    the first object of the sequence not yet packed.

    **Success:** every named object rests inside the box (centre within the inner walls, below the
    wall tops plus half its height); reward = the packed share of the sequence's first objects, as
    Ravens counts sequential goals (an object packed out of order counts once those before it are).
    ``max_steps`` = n_pack + 1 (CLIPort's one mistake).
    """

    lang_style = "step"

    def _choose(self, rng, names: list[str]) -> tuple[list[str], int]:
        """This episode's objects (the ones to pack first) and how many to pack."""
        n_pack = int(rng.randint(1, 4))
        return rng.choice(names, n_pack + N_DISTRACTORS, replace=False).tolist(), n_pack

    def _load_objects(self, rng, options):
        names, n_pack = self._choose(rng, list(object_set(self.variant, self.split)))
        geoms = [geometry(n) for n in names]
        # box slots along its x for the objects to pack, each turned narrow side along x
        widths = [g.grasp_width for g in geoms[:n_pack]]
        lengths = [2 * max(g.half[:2]) for g in geoms[:n_pack]]
        inner = np.array([sum(widths) + GAP * (n_pack - 1) + 2 * MARGIN, max(lengths) + 2 * MARGIN]) / 2
        cxy, cyaw, placed = self._lay_out(rng, inner, [g.radius for g in geoms], [narrow_yaw(n) for n in names], n_pack)
        self.container_pose, self.container_yaw, self.inner = Pose([cxy[0], cxy[1], 0.0], yaw_quat(cyaw)), cyaw, inner
        self.container = build_container(self.scene, inner, WALL_TOP, BROWN_BOX, "container", self.container_pose,
                                         wall=CONTAINER_WALL, floor=FLOOR)
        x = -inner[0] + MARGIN
        self.slots = []
        for w in widths:
            self.slots.append(cxy + rot2(cyaw) @ np.array([x + w / 2, 0.0]))
            x += w + GAP
        kept = names[:len(placed)]
        self.objects = [build_household(self.scene, n, f"object{i}", Pose([xy[0], xy[1], 0.0], yaw_quat(yaw)))
                        for i, (n, (xy, yaw)) in enumerate(zip(kept, placed))]
        self.names, self.n_pack = kept, n_pack
        self.max_steps = n_pack + 1
        self.episode = {"objects": kept, "n_pack": n_pack, "container_half": np.round(inner, 4).tolist()}

    @staticmethod
    def _lay_out(rng, inner: np.ndarray, radii: list[float], grasp_yaws: list[float], n_pack: int, tries: int = 20):
        """Box centre and yaw, and (xy, yaw) of each object that fits (the first ``n_pack`` always):
        a fresh layout is drawn until the objects to pack all fit (long cartons may not, beside a
        large box); distractors that do not fit are dropped, as in Ravens."""
        for _ in range(tries):
            layout = Layout()
            cxy, cyaw = layout.place_rect(rng, inner + CONTAINER_WALL + 0.01, lambda r: r.uniform(-np.pi, np.pi), margin=0.0)
            keep_clear = rect_outline(cxy, cyaw, inner + CONTAINER_WALL)
            placed = []
            for i, (r, gy) in enumerate(zip(radii, grasp_yaws)):
                try:
                    placed.append(layout.place_object(rng, r, Grasp(np.zeros(2), gy, 0.0), margin=0.02, obstacles=keep_clear))
                except ValueError:
                    break
            if len(placed) >= n_pack:
                return cxy, float(cyaw), placed
        raise ValueError(f"no layout fits a box of inner half-sizes {np.round(inner, 3).tolist()} and {n_pack} objects")

    def instruction(self) -> str:
        packed = self._packed()
        k = packed.index(False) if False in packed else self.n_pack - 1
        return f"pack the {self.names[k]} in the brown box"

    def object_roles(self) -> dict[str, list]:
        packed = self._packed()
        return {"object to pack": [o for o, p in zip(self.objects, packed) if not p], "box": [self.container],
                "distractor object": self.objects[self.n_pack:]}

    def _inside(self, i: int) -> bool:
        pose = actor_pose(self.objects[i])
        half_z = geometry(self.names[i]).half[2]
        c = pose.position + pose.rotation[:, 2] * half_z
        local = rot2(-self.container_yaw) @ (c[:2] - self.container_pose.position[:2])
        return bool(np.all(np.abs(local) < self.inner) and c[2] < WALL_TOP + half_z)

    def _packed(self) -> list[bool]:
        return [self._inside(i) for i in range(self.n_pack)]

    def reward(self) -> float:
        packed = self._packed()
        prefix = packed.index(False) if False in packed else len(packed)
        return prefix / self.n_pack

    def _next(self) -> int | None:
        """Which object the oracle packs next (None: done)."""
        packed = self._packed()
        return packed.index(False) if False in packed else None

    def oracle(self) -> KeypointSequence | None:
        k = self._next()
        return None if k is None else self.pack_action(k)

    def pack_action(self, k: int) -> KeypointSequence:
        """Pick object ``k`` (any object, distractors too) and drop it into its slot, or the first
        free slot when another object took that one."""
        name, pose = self.names[k], actor_pose(self.objects[k])
        g = geometry(name)
        free = [not any(np.linalg.norm(actor_pose(o).position[:2] - s) < 0.02 for j, o in enumerate(self.objects) if j != k)
                for s in self.slots]
        own = k if k < len(self.slots) and free[k] else None
        slot = self.slots[own if own is not None else (free.index(True) if True in free else 0)]
        obstacles = [(actor_pose(o).position, geometry(n).radius) for j, (o, n) in enumerate(zip(self.objects, self.names))
                     if j != k]
        # close across the narrow side at the pick, across the box's x at the place
        pick_yaw0 = pose.euler[2] + narrow_yaw(name)
        place_yaw0 = self.container_yaw - np.pi / 2
        pairs = [(pick_yaw0 + a, place_yaw0 + b) for a in (0, np.pi) for b in (0, np.pi)]
        pick_yaw, place_yaw = choose_grasp(pose.position, pairs, obstacles)
        top = pose.position[2] + g.height
        pick = np.array([*pose.position[:2], grasp_z(top)])
        below = g.height - (top - pick[2])  # how far the held object reaches below the TCP
        place_z = max(WALL_TOP + FINGER_TIP_BELOW_TCP + RELEASE_ABOVE_WALL, FLOOR + below + 0.005)
        return pick_place(pick, np.array([*slot, place_z]), pick_yaw=pick_yaw, place_yaw=place_yaw)


@register_task("packing-seen-objects-group", variant="seen")
@register_task("packing-unseen-objects-group", variant="unseen")
class PackingObjectsGroup(PackingObjectsSeq):
    """Pack every copy of the named object into the brown box; copies of another object stay out.

    **Randomisations:** as ``packing-*-objects-seq``, with CLIPort's group choice: two copies of
    the object to pack, two copies of a distractor object and one other object.

    **Instruction** (goal style, CLIPort's template): "pack all the {object} objects in the brown box".

    **Success:** both copies rest inside the box; reward = fraction of copies inside.
    ``max_steps`` = 3 (one mistake).
    """

    lang_style = "goal"

    def _choose(self, rng, names: list[str]) -> tuple[list[str], int]:
        goal, distractor, other = rng.choice(names, 3, replace=False).tolist()
        return [goal, goal, distractor, distractor, other], 2

    def instruction(self) -> str:
        return f"pack all the {self.names[0]} objects in the brown box"

    def reward(self) -> float:
        return float(np.mean(self._packed()))
