"""Pens and pen holders (VLMbench "drop_pen"), built from trimesh prisms and boxes: nothing downloaded.

A *pen* is an octagonal prism (so it neither rolls on the table nor offers the pads a curved
face: lying on a face it has two vertical faces to grasp) with a darker cap at its +x end; its frame
is at its centre with its axis along local +x. A *holder* is a static open cup: a disc floor and a
ring of box segments, frame at its bottom centre.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import sapien
import trimesh

from cliport6d.geometry import Pose
from cliport6d.sim.objects import actor_pose, material, yaw_quat
from cliport6d.sim.particles import inside_cylinder

PEN_LENGTH = 0.14
PEN_WIDTH = 0.014       # across the octagon's flats
PEN_CAP = 0.03          # length of the darker cap at the +x end
PEN_FRICTION = 1.2      # a rubbery barrel: held near one end, the pen must not pivot in the grip
_OCTAGON = 8
ROUGHNESS = 0.5  # render roughness of pens and holders


@dataclass(frozen=True)
class HolderSpec:
    """An open cup: ``inner_radius`` to the wall's inner face, ``height`` from the table to the rim."""

    inner_radius: float
    height: float
    wall: float = 0.006
    floor: float = 0.005

    @property
    def outer_radius(self) -> float:
        return self.inner_radius + self.wall

    def max_lean(self, pen_width: float = PEN_WIDTH) -> float:
        """Largest tilt (radians from vertical) of a pen standing on the floor and leaning on the rim."""
        return float(np.arctan2(2 * self.inner_radius - pen_width, self.height - self.floor))


def _octagon_prism(x0: float, x1: float, width: float) -> trimesh.Trimesh:
    """An octagonal prism along x from ``x0`` to ``x1``, ``width`` across flats, with a flat face down."""
    r = width / 2 / np.cos(np.pi / _OCTAGON)  # circumradius
    a = np.pi / _OCTAGON + 2 * np.pi * np.arange(_OCTAGON) / _OCTAGON
    yz = np.stack([r * np.cos(a), r * np.sin(a)], -1)
    pts = np.vstack([np.c_[np.full(_OCTAGON, x0), yz], np.c_[np.full(_OCTAGON, x1), yz]])
    return trimesh.convex.convex_hull(pts)


def build_pen(scene, body_color: Sequence[float], cap_color: Sequence[float], name: str, pose: Pose,
              density: float = 800.0):
    """A dynamic pen (see the module docstring); one convex collision, two visuals (barrel, cap)."""
    half = PEN_LENGTH / 2
    body = _octagon_prism(-half, half - PEN_CAP, PEN_WIDTH)
    cap = _octagon_prism(half - PEN_CAP, half, PEN_WIDTH * 1.04)
    phys = sapien.physx.PhysxMaterial(static_friction=PEN_FRICTION, dynamic_friction=PEN_FRICTION, restitution=0.0)
    b = scene.create_actor_builder()
    with tempfile.TemporaryDirectory() as d:
        for i, (part, color) in enumerate(((body, body_color), (cap, cap_color))):
            f = f"{d}/visual{i}.obj"
            part.export(f)
            b.add_visual_from_file(f, material=material(color, roughness=ROUGHNESS))
        f = f"{d}/collision.obj"
        _octagon_prism(-half, half, PEN_WIDTH).export(f)
        b.add_convex_collision_from_file(f, density=density, material=phys)
        b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
        return b.build(name=name)


def lying_pen_pose(xy: Sequence[float], yaw: float) -> Pose:
    """The pose of a pen lying on a face on the table, its axis at ``yaw``."""
    return Pose([float(xy[0]), float(xy[1]), PEN_WIDTH / 2], yaw_quat(yaw))


def pen_axis(pen) -> np.ndarray:
    """(3,) world direction of the pen's axis (towards the cap), read from the simulator."""
    return actor_pose(pen).rotation[:, 0]


def build_holder(scene, spec: HolderSpec, color: Sequence[float], name: str, pose: Pose, segments: int = 20):
    """A static pen holder of ``spec`` (frame at the bottom centre)."""
    b = scene.create_actor_builder()
    mat = material(color, roughness=ROUGHNESS)
    upright = [0.7071068, 0, 0.7071068, 0]  # SAPIEN cylinders run along x; turn them to z
    floor = sapien.Pose(p=[0, 0, spec.floor / 2], q=upright)
    b.add_cylinder_collision(floor, radius=spec.outer_radius, half_length=spec.floor / 2)
    b.add_cylinder_visual(floor, radius=spec.outer_radius, half_length=spec.floor / 2, material=mat)
    r_mid = spec.inner_radius + spec.wall / 2
    seg_half = r_mid * np.tan(np.pi / segments) + spec.wall / 2
    for k in range(segments):
        a = 2 * np.pi * k / segments
        p = sapien.Pose(p=[r_mid * np.cos(a), r_mid * np.sin(a), spec.height / 2], q=yaw_quat(a))
        b.add_box_collision(p, half_size=[spec.wall / 2, seg_half, spec.height / 2])
        b.add_box_visual(p, half_size=[spec.wall / 2, seg_half, spec.height / 2], material=mat)
    b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
    return b.build_kinematic(name=name)


def pen_in_holder(pen, holder, spec: HolderSpec, max_tilt: float) -> bool:
    """The pen stands in ``holder``: its centre within the inner radius and below the rim, its axis
    within ``max_tilt`` radians of vertical (leaning on the wall counts), read from the simulator."""
    centre = actor_pose(pen).position
    inside = inside_cylinder(centre, actor_pose(holder), spec.inner_radius, 0.0, spec.height)[0]
    return bool(inside and abs(pen_axis(pen)[2]) >= np.cos(max_tilt))
