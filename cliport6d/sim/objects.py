"""Objects built from primitives and trimesh meshes (nothing is downloaded), the one render
material they all use, the workspace they are put in, and reading an actor's pose."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import sapien

from cliport6d.geometry import Pose

# Where tasks place objects: inside the planar heightmap and comfortably within the Panda's reach
# for top-down grasps (base at x = -0.615): x in [-0.32, 0.08], y in [-0.3, 0.3], and within
# MAX_REACH of the base in the plane.
WORKSPACE_X = (-0.32, 0.08)
WORKSPACE_Y = (-0.30, 0.30)
MAX_REACH = 0.72


def yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def material(color: Sequence[float], roughness: float = 0.6) -> sapien.render.RenderMaterial:
    """A plain (non-metallic) render material of RGBA ``color`` in [0, 1]."""
    return sapien.render.RenderMaterial(base_color=list(color), roughness=roughness, metallic=0.0)


def build_block(scene, half_sizes: Sequence[float], color: Sequence[float], name: str, pose: Pose,
                density: float = 500.0, kinematic: bool = False):
    """A box actor. ``color`` is RGBA in [0, 1]."""
    b = scene.create_actor_builder()
    b.add_box_collision(half_size=list(half_sizes), density=density)
    b.add_box_visual(half_size=list(half_sizes), material=material(color))
    b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
    return b.build_kinematic(name=name) if kinematic else b.build(name=name)


def build_bowl(scene, radius: float, height: float, color: Sequence[float], name: str, pose: Pose,
               wall: float = 0.006, segments: int = 16):
    """A static open bowl: a thin floor plus ``segments`` wall boxes on a circle of ``radius``."""
    b = scene.create_actor_builder()
    mat = material(color)
    floor = [radius, radius, 0.003]
    b.add_box_collision(sapien.Pose(p=[0, 0, 0.003]), half_size=floor)
    b.add_cylinder_visual(sapien.Pose(p=[0, 0, 0.003], q=[0.7071068, 0, 0.7071068, 0]), radius=radius, half_length=0.003, material=mat)
    seg_half = radius * np.tan(np.pi / segments) + wall / 2
    for k in range(segments):
        a = 2 * np.pi * k / segments
        p = sapien.Pose(p=[radius * np.cos(a), radius * np.sin(a), height / 2], q=yaw_quat(a))
        b.add_box_collision(p, half_size=[wall / 2, seg_half, height / 2])
        b.add_box_visual(p, half_size=[wall / 2, seg_half, height / 2], material=mat)
    b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
    return b.build_kinematic(name=name)


def build_mesh(scene, mesh, color: Sequence[float], name: str, pose: Pose, density: float = 500.0,
               kinematic: bool = False, convex_parts: Sequence | None = None):
    """An actor from a ``trimesh.Trimesh`` (visual) and its convex hull or ``convex_parts`` (collision)."""
    import tempfile

    b = scene.create_actor_builder()
    with tempfile.TemporaryDirectory() as d:
        vis = f"{d}/visual.obj"
        mesh.export(vis)
        b.add_visual_from_file(vis, material=material(color))
        for i, part in enumerate(convex_parts or [mesh.convex_hull]):
            f = f"{d}/collision{i}.obj"
            part.export(f)
            b.add_convex_collision_from_file(f, density=density)
        b.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
        return b.build_kinematic(name=name) if kinematic else b.build(name=name)


def actor_pose(actor) -> Pose:
    """Current world pose of a ManiSkill actor (first sub-scene)."""
    p = actor.pose
    return Pose(p.p[0].cpu().numpy(), p.q[0].cpu().numpy())
