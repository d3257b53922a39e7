"""Liquids as rigid spheres, the graspable cups that hold them, and counting which container holds them.

Water is ``n`` small rigid spheres (VLMbench pours spheres too). The platform notes measured 50
spheres of 6 mm at ~2500 physics steps/s, 100 at ~600, 200 at ~160 in a bare scene. In the pouring
task the oracle's action (grasp, carry, tilt, set down, home: ~365 control steps) costs 1.2 s of
CPU time with one sphere, 1.9 s with 40 spheres of 5 mm and 3.1 s with 100 (wall time is 2-3x that
when the two cores are shared). The tasks default to 40 and keep count and radius configurable.
Cost control: each sphere and each shape that holds them gets a small contact offset (PhysX pairs
shapes within the sum of their offsets; ManiSkill's 2 cm default makes every sphere in a cup touch
every wall), and positions are read straight from the SAPIEN entities (no per-actor tensor round
trip), because tasks count particles at every control step.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import sapien

from cliport6d.geometry import Pose
from cliport6d.sim.objects import material, yaw_quat

# Cup geometry shared by builder, oracle and tests (metres; cup frame: origin at the bottom centre, +z up).
CUP_INNER_RADIUS = 0.024
CUP_WALL = 0.005
CUP_HEIGHT = 0.11
CUP_FLOOR = 0.006
# Contact offset (metres) of the shapes that hold particles; see set_contact_offset.
CONTAINER_CONTACT_OFFSET = 0.004
ROUGHNESS = 0.4  # render roughness of cups and particles


def build_cup(scene, color: Sequence[float], name: str, pose: Pose, inner_radius: float = CUP_INNER_RADIUS,
              height: float = CUP_HEIGHT, wall: float = CUP_WALL, floor: float = CUP_FLOOR, segments: int = 16,
              density: float = 400.0, friction: float = 1.5):
    """A dynamic, graspable open cup: a floor disc plus ``segments`` wall boxes (outer diameter
    ``2 * (inner_radius + wall)``, which must fit the Panda's 8 cm finger opening). The surface is
    grippy (``friction``), as a rubber-coated cup, so a side grasp holds it while it is carried."""
    b = scene.create_actor_builder()
    mat = material(color, roughness=ROUGHNESS)
    phys = sapien.physx.PhysxMaterial(static_friction=friction, dynamic_friction=friction, restitution=0.0)
    r_mid = inner_radius + wall / 2
    # The floor is a polygon of boxes (a box floor's corners would stick out of the round wall).
    b.add_cylinder_collision(sapien.Pose(p=[0, 0, floor / 2], q=[0.7071068, 0, 0.7071068, 0]), radius=inner_radius + wall,
                             half_length=floor / 2, density=density, material=phys)
    b.add_cylinder_visual(sapien.Pose(p=[0, 0, floor / 2], q=[0.7071068, 0, 0.7071068, 0]), radius=inner_radius + wall,
                          half_length=floor / 2, material=mat)
    seg_half = r_mid * np.tan(np.pi / segments) + wall / 2
    for k in range(segments):
        a = 2 * np.pi * k / segments
        p = sapien.Pose(p=[r_mid * np.cos(a), r_mid * np.sin(a), height / 2], q=yaw_quat(a))
        b.add_box_collision(p, half_size=[wall / 2, seg_half, height / 2], density=density, material=phys)
        b.add_box_visual(p, half_size=[wall / 2, seg_half, height / 2], material=mat)
    b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
    cup = b.build(name=name)
    set_contact_offset(cup, CONTAINER_CONTACT_OFFSET)
    return cup


def build_particles(scene, n: int, radius: float, color: Sequence[float], prefix: str = "water",
                    density: float = 1000.0, contact_offset: float | None = None) -> list:
    """``n`` dynamic spheres named ``{prefix}{i}``, parked below the table until placed."""
    mat = material(color, roughness=ROUGHNESS)
    phys = sapien.physx.PhysxMaterial(static_friction=0.05, dynamic_friction=0.05, restitution=0.0)
    out = []
    for i in range(n):
        b = scene.create_actor_builder()
        b.add_sphere_collision(radius=radius, density=density, material=phys)
        b.add_sphere_visual(radius=radius, material=mat)
        b.initial_pose = sapien.Pose(p=[0.0, 0.0, -1.0 - 3 * radius * i])
        out.append(b.build(name=f"{prefix}{i}"))
    off = contact_offset if contact_offset is not None else max(0.4 * radius, 0.002)
    for a in out:
        for body in a._bodies:
            body.set_linear_damping(0.05)
            for shape in body.collision_shapes:
                shape.set_contact_offset(off)
                shape.set_rest_offset(0.0)
    return out


def set_contact_offset(actor, offset: float) -> None:
    """Set every collision shape of ``actor`` to ``offset`` (PhysX generates contacts within the sum
    of two shapes' offsets; the 2 cm default between a cup's walls and the spheres inside it makes
    every sphere touch every wall and dominates the step time)."""
    for body in actor._bodies:
        for shape in body.collision_shapes:
            shape.set_contact_offset(offset)


def particle_positions(particles: Sequence) -> np.ndarray:
    """(N, 3) world centres of the spheres (first sub-scene), read from the SAPIEN entities."""
    if not particles:
        return np.zeros((0, 3))
    return np.array([a._objs[0].pose.p for a in particles], dtype=np.float64)


def set_particle_positions(particles: Sequence, xyz: np.ndarray) -> None:
    """Teleport the spheres to ``xyz`` (N, 3) at rest."""
    for a, p in zip(particles, np.asarray(xyz, dtype=np.float64)):
        a._objs[0].pose = sapien.Pose(p=p.tolist())
        for body in a._bodies:
            body.set_linear_velocity([0.0, 0.0, 0.0])
            body.set_angular_velocity([0.0, 0.0, 0.0])


def lattice_in_cylinder(n: int, radius: float, inner_radius: float, floor_z: float, gap: float = 0.0005) -> np.ndarray:
    """(n, 3) sphere centres filling a cylinder (cup frame) layer by layer from ``floor_z``.

    Each layer is a square grid of pitch ``2 radius + gap`` clipped to the cylinder; odd layers are
    shifted by half a pitch so spheres nest. Raises ValueError if a layer holds no sphere.
    """
    pitch = 2 * radius + gap
    lim = inner_radius - radius - gap
    out = []
    layer = 0
    while len(out) < n:
        off = 0.5 * pitch * (layer % 2)
        k = int(np.ceil(lim / pitch)) + 1
        pts = [(i * pitch + off, j * pitch + off) for i in range(-k, k + 1) for j in range(-k, k + 1)
               if np.hypot(i * pitch + off, j * pitch + off) <= lim]
        if not pts:
            raise ValueError(f"spheres of radius {radius} do not fit a cylinder of radius {inner_radius}")
        z = floor_z + radius + gap + layer * pitch
        out.extend((x, y, z) for x, y in sorted(pts, key=lambda p: (np.hypot(*p), p)))
        layer += 1
    return np.array(out[:n])


def inside_cylinder(xyz: np.ndarray, pose: Pose, radius: float, z_lo: float, z_hi: float) -> np.ndarray:
    """(N,) bool: points within ``radius`` of the axis of an upright container at ``pose`` and
    between ``z_lo`` and ``z_hi`` above its origin (its local frame)."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    local = (xyz - pose.position) @ pose.rotation  # world -> container frame
    return (np.hypot(local[:, 0], local[:, 1]) < radius) & (local[:, 2] > z_lo) & (local[:, 2] < z_hi)
