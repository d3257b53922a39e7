"""A deformable rope: a chain of capsule beads that lies on the table and bends in any direction.

Design: each bead is a dynamic rigid actor (a capsule along its local x, the rope's axis), and
each pair of neighbours is tied by a D6 joint (``scene.create_drive``, a SAPIEN
``PhysxDriveComponent``) at the point halfway between their centres: the three linear axes are
locked and the rotation is a ball joint whose swing is limited to ``BEND_LIMIT`` and damped by a
zero-stiffness swing drive. Why not an articulation (two revolute joints per link pair, with a
"knuckle" link between, since SAPIEN articulations have no spherical joint): measured on the CPU,
that chain blew up (NaN poses) in the first drag, when the Panda's fingers pinched a bead and its
neighbours at once and the hanging rope met the table, with light knuckles or heavy and at three
joint dampings; the D6 chain of plain actors took the same grasps and drags without trouble and costs 0.6-1 s of
wall time per pick-and-place. PhysX keeps jointed pairs out of collision, so neighbours (whose
capsules overlap, making the rope one continuous tube) do not push each other apart; beads
farther apart do collide, so the rope cannot pass through itself.

Frames: a flat rope is fixed by bead 0's centre and one heading per bead; :func:`chain_centres` is
the forward kinematics used to lay it out (and by tests). Bead positions and axes are always read
back from the simulator (:meth:`Rope.positions`, :meth:`Rope.axes`), straight from the SAPIEN
entities because a task reads them at every control step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import sapien

from cliport6d.geometry import quat_to_matrix
from cliport6d.sim.objects import material, yaw_quat

# CLIPort's rope has 20 parts.
ROPE_BEADS = 20
# Bead pitch (metres between neighbouring centres): a 25 cm rope, so that the goal square (a side
# as long as the rope) fits the Panda's workspace at any yaw; CLIPort's is 28 cm on a larger table.
BEAD_SPACING = 0.0125
# Capsule radius: 1.6 cm thick, so the planar primitive's grasp (2 cm below the top, no lower than
# 1 cm above the table) closes on the bead just above its axis while the table holds it up.
BEAD_RADIUS = 0.008
# A capsule's segment is this fraction of the spacing: beads next but one stay 2.75 mm apart when
# the rope is straight (a longer segment makes them overlap and their contacts straighten the rope
# by force), while neighbours overlap and the rope looks continuous.
SEGMENT_FRACTION = 0.5
# Swing limit of each joint: near 60 deg the beads next but one meet, so this is slack; a tight
# knot is the rope's own collisions' business.
BEND_LIMIT = np.pi / 2
# Twist about the rope's axis changes nothing for round beads; the limit only stops a bead spinning
# on its axis without end.
TWIST_LIMIT = np.pi / 2
# A 20-bead rope weighs ~35 g: the Panda drags it without effort.
BEAD_DENSITY = 500.0
FRICTION = 0.8
# Swing damping (N m s / rad) and body damping: the rope stops whipping soon after it is dropped.
SWING_DAMPING = 1e-4
LINEAR_DAMPING = 2.0
ANGULAR_DAMPING = 2.0
# PhysX pairs shapes within the sum of their contact offsets; ManiSkill's 2 cm default would pair
# every bead with its eight nearest neighbours at every step.
CONTACT_OFFSET = 0.002


def chain_centres(start: Sequence[float], headings: Sequence[float], spacing: float = BEAD_SPACING,
                  z: float = BEAD_RADIUS) -> np.ndarray:
    """(N, 3) bead centres of a flat rope: bead 0 at ``start`` (2,), bead ``k`` facing ``headings[k]``
    (N,) radians. Each bead reaches ``spacing / 2`` along its heading to the joint with the next."""
    h = np.asarray(headings, dtype=np.float64)
    half = 0.5 * spacing * np.stack([np.cos(h), np.sin(h)], axis=1)
    xy = np.vstack([np.zeros(2), np.cumsum(half[:-1] + half[1:], axis=0)]) + np.asarray(start, dtype=np.float64)
    return np.hstack([xy, np.full((len(h), 1), z)])


def random_headings(rng: np.random.RandomState, n: int = ROPE_BEADS, max_turn: float = np.deg2rad(150.0)) -> np.ndarray:
    """(n,) bead headings of a random bend: each half of the rope turns by an angle drawn from
    [-max_turn, max_turn], spread evenly over its joints (a C, an S or a hook), from a random
    heading."""
    h0 = rng.uniform(-np.pi, np.pi)
    turns = rng.uniform(-max_turn, max_turn, size=2)
    half = (n - 1) // 2
    per_joint = np.concatenate([np.full(half, turns[0] / half), np.full(n - 1 - half, turns[1] / (n - 1 - half))])
    return h0 + np.concatenate([[0.0], np.cumsum(per_joint)])


@dataclass
class Rope:
    """A built rope: its bead actors (ManiSkill ``Actor``s, bead 0 first) and its joints."""

    beads: list
    joints: list
    spacing: float = BEAD_SPACING
    radius: float = BEAD_RADIUS

    def positions(self) -> np.ndarray:
        """(N, 3) world bead centres (first sub-scene), read from the simulator."""
        return np.array([b._objs[0].pose.p for b in self.beads], dtype=np.float64)

    def axes(self) -> np.ndarray:
        """(N, 3) world unit vectors along each bead (its capsule's axis), read from the simulator."""
        return np.array([quat_to_matrix(np.asarray(b._objs[0].pose.q, dtype=np.float64))[:, 0] for b in self.beads])

    def lay_flat(self, start: Sequence[float], headings: Sequence[float]) -> None:
        """Teleport the rope, at rest, flat on the table: bead 0 at ``start`` (2,), bead ``k``
        facing ``headings[k]`` (N,) radians (see :func:`chain_centres`)."""
        h = np.asarray(headings, dtype=np.float64)
        if h.shape != (len(self.beads),):
            raise ValueError(f"need {len(self.beads)} headings, got shape {h.shape}")
        turns = np.abs((np.diff(h) + np.pi) % (2 * np.pi) - np.pi)
        if turns.max(initial=0.0) > BEND_LIMIT:
            raise ValueError(f"a joint would bend by {np.rad2deg(turns.max()):.0f} deg, beyond {np.rad2deg(BEND_LIMIT):.0f}")
        for bead, p, yaw in zip(self.beads, chain_centres(start, h, self.spacing, self.radius), h):
            bead._objs[0].pose = sapien.Pose(p=p.tolist(), q=yaw_quat(float(yaw)))
            for body in bead._bodies:
                body.set_linear_velocity([0.0, 0.0, 0.0])
                body.set_angular_velocity([0.0, 0.0, 0.0])


def build_rope(scene, name: str, start: Sequence[float], headings: Sequence[float], colors: Sequence[Sequence[float]],
               spacing: float = BEAD_SPACING, radius: float = BEAD_RADIUS) -> Rope:
    """A rope of ``len(headings)`` beads named ``{name}_bead{k}``, laid flat from ``start`` (2,)
    with bead ``k`` facing ``headings[k]`` (radians); ``colors`` (N, 4) RGBA per bead."""
    n = len(headings)
    if n < 2:
        raise ValueError(f"a rope needs at least 2 beads, got {n}")
    if len(colors) != n:
        raise ValueError(f"need one colour per bead ({n}), got {len(colors)}")
    phys = sapien.physx.PhysxMaterial(static_friction=FRICTION, dynamic_friction=FRICTION, restitution=0.0)
    seg_half = SEGMENT_FRACTION * spacing / 2
    beads = []
    for k, (p, yaw) in enumerate(zip(chain_centres(start, headings, spacing, radius), headings)):
        b = scene.create_actor_builder()
        b.add_capsule_collision(radius=radius, half_length=seg_half, material=phys, density=BEAD_DENSITY)
        b.add_capsule_visual(radius=radius, half_length=seg_half,
                             material=material(colors[k], roughness=0.8))
        b.initial_pose = sapien.Pose(p=p.tolist(), q=yaw_quat(float(yaw)))
        bead = b.build(name=f"{name}_bead{k}")
        for body in bead._bodies:
            body.set_linear_damping(LINEAR_DAMPING)
            body.set_angular_damping(ANGULAR_DAMPING)
            for shape in body.collision_shapes:
                shape.set_contact_offset(CONTACT_OFFSET)
                shape.set_rest_offset(0.0)
        beads.append(bead)
    joints = []
    for k in range(n - 1):
        drive = scene.create_drive(beads[k], sapien.Pose(p=[spacing / 2, 0, 0]), beads[k + 1], sapien.Pose(p=[-spacing / 2, 0, 0]))
        for d in drive._objs:
            d.set_limit_x(0, 0)  # linear axes locked: the beads stay a spacing apart
            d.set_limit_y(0, 0)
            d.set_limit_z(0, 0)
            d.set_limit_cone(BEND_LIMIT, BEND_LIMIT)
            d.set_limit_twist(-TWIST_LIMIT, TWIST_LIMIT)
            d.set_drive_property_swing(0.0, SWING_DAMPING)
        joints.append(drive)
    return Rope(beads, joints, spacing, radius)
