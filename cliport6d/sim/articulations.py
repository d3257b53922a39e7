"""Articulated furniture built from primitives (nothing is downloaded): a cabinet of drawers, a door.

Each is one SAPIEN articulation with a fixed root (``scene.create_articulation_builder()``): the
carcass is the root link, each drawer a child on a prismatic joint (each door a child on a
revolute joint) with a graspable vertical bar handle. Joints are passive: a velocity damping and a
small joint friction (a real drawer stays where it is left), no position drive. The state is
always read back from the simulator (:meth:`Cabinet.qpos`), never taken from a command: the
platform notes measured PD drives settling short of their targets.

Frames: a cabinet's local frame has its origin on the floor under the centre of the carcass, +x
out of the front (the drawers slide out along +x), +z up. A task places it with the front facing
the robot (yaw near pi).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import sapien

from cliport6d.geometry import Pose
from cliport6d.sim.objects import material

DRAWER_NAMES = ("bottom", "middle", "top")
ROUGHNESS = 0.7  # render roughness of the furniture's bodies, fronts and handles


def _box(b, center, half, mat, phys=None):
    p = sapien.Pose(p=list(map(float, center)))
    b.add_box_collision(p, half_size=list(map(float, half)), material=phys)
    b.add_box_visual(p, half_size=list(map(float, half)), material=mat)


def _carcass(scene, name: str, pose: Pose, spec, body_color: Sequence[float]):
    """An articulation builder whose fixed root link ``{name}_body`` is an open-fronted box
    (plinth, top, sides, back) of ``spec``'s width / depth / height / wall; returns
    ``(builder, root, body material, physical material)``."""
    builder = scene.create_articulation_builder()
    builder.initial_pose = sapien.Pose(p=pose.position.tolist(), q=pose.quat.tolist())
    body_mat = material(body_color, roughness=ROUGHNESS)
    phys = sapien.physx.PhysxMaterial(static_friction=0.3, dynamic_friction=0.3, restitution=0.0)
    root = builder.create_link_builder()
    root.set_name(f"{name}_body")
    w, d, t, H = spec.width, spec.depth, spec.wall, spec.height
    _box(root, [0, 0, spec.plinth / 2], [d / 2, w / 2, spec.plinth / 2], body_mat, phys)          # plinth
    _box(root, [0, 0, H - t / 2], [d / 2, w / 2, t / 2], body_mat, phys)                         # top
    for sy in (-1, 1):
        _box(root, [0, sy * (w / 2 - t / 2), H / 2], [d / 2, t / 2, H / 2], body_mat, phys)      # sides
    _box(root, [-d / 2 + t / 2, 0, H / 2], [t / 2, w / 2, H / 2], body_mat, phys)               # back
    return builder, root, body_mat, phys


def _build_fixed(builder, name: str, density: float, friction: float, damping: float):
    """Build the articulation with a fixed root: every link at ``density``; every active joint with
    ``friction`` and a passive (zero-stiffness) ``damping`` drive."""
    for lb in builder.link_builders:
        for rec in lb.collision_records:
            rec.density = density
    art = builder.build(name=name, fix_root_link=True)
    for j in art.get_active_joints():
        for obj in j._objs:
            obj.set_friction(friction)
            obj.set_drive_property(0.0, damping)
    return art


def pinched(agent, link) -> bool:
    """Both Panda fingers press on ``link`` from opposite sides (read from the contact forces)."""
    f1 = agent.scene.get_pairwise_contact_forces(agent.finger1_link, link)[0]
    f2 = agent.scene.get_pairwise_contact_forces(agent.finger2_link, link)[0]
    return bool(f1.norm() > 0.5 and f2.norm() > 0.5 and float((f1 * f2).sum()) < 0)


@dataclass(frozen=True)
class CabinetSpec:
    """Dimensions in metres (see the module docstring for the frame)."""

    width: float = 0.36          # along y
    depth: float = 0.22          # along x
    plinth: float = 0.04         # height of the bottom panel's top
    drawer_height: float = 0.12  # slot pitch; three slots stacked on the plinth
    wall: float = 0.015
    gap: float = 0.004           # clearance between a drawer and its slot
    travel: float = 0.18         # joint limit: how far a drawer slides out
    handle_standoff: float = 0.05  # bar axis in front of the drawer front
    handle_length: float = 0.07  # vertical bar
    handle_half: float = 0.006   # half the bar's square section
    n_drawers: int = 3

    @property
    def height(self) -> float:
        return self.plinth + self.n_drawers * self.drawer_height + self.wall

    def slot_bottom(self, k: int) -> float:
        return self.plinth + k * self.drawer_height

    def handle_local(self, k: int) -> np.ndarray:
        """Centre of drawer ``k``'s handle bar in the cabinet frame, drawer closed."""
        return np.array([self.depth / 2 + self.handle_standoff, 0.0, self.slot_bottom(k) + self.drawer_height / 2])


@dataclass
class Cabinet:
    """A built cabinet: the articulation and how to read its drawers."""

    articulation: object
    spec: CabinetSpec
    pose: Pose
    names: tuple[str, ...] = DRAWER_NAMES
    links: dict = field(default_factory=dict)

    def qpos(self) -> dict[str, float]:
        """Each drawer's opening (metres, 0 = closed), read from the simulator."""
        q = self.articulation.get_qpos()[0].cpu().numpy()
        return {n: float(q[i]) for i, n in enumerate(self.names)}

    def set_qpos(self, openings: dict[str, float]) -> None:
        """Teleport the drawers (at rest) to ``openings``; unnamed drawers keep their state."""
        import torch

        cur = self.qpos()
        cur.update({k: float(v) for k, v in openings.items()})
        q = torch.tensor([[cur[n] for n in self.names]], dtype=torch.float32)
        self.articulation.set_qpos(q)
        self.articulation.set_qvel(torch.zeros_like(q))

    def axis(self) -> np.ndarray:
        """World direction in which the drawers open (the cabinet's +x)."""
        return self.pose.rotation[:, 0]

    def handle_position(self, name: str, opening: float | None = None) -> np.ndarray:
        """World centre of drawer ``name``'s handle bar, at its current opening or at ``opening``."""
        k = self.names.index(name)
        q = self.qpos()[name] if opening is None else float(opening)
        return self.pose.transform_points(self.spec.handle_local(k) + np.array([q, 0.0, 0.0]))


def build_cabinet(scene, name: str, pose: Pose, spec: CabinetSpec = CabinetSpec(),
                  body_color: Sequence[float] = (0.75, 0.62, 0.48, 1.0),
                  front_colors: Sequence[Sequence[float]] | None = None,
                  handle_color: Sequence[float] = (0.25, 0.25, 0.28, 1.0),
                  damping: float = 8.0, friction: float = 0.5, density: float = 300.0) -> Cabinet:
    """A fixed cabinet of ``spec.n_drawers`` drawers on prismatic joints, as one articulation.

    Links: ``{name}_body`` (root), ``{name}_drawer_{bottom,middle,top}``. Each drawer is an open box
    (front, floor, sides, back) with a vertical bar handle standing off the front on two posts.
    ``damping`` (N s/m) and ``friction`` (N) act on every drawer joint.
    """
    s = spec
    names = DRAWER_NAMES if s.n_drawers == 3 else tuple(f"d{k}" for k in range(s.n_drawers))
    fronts = list(front_colors) if front_colors is not None else [body_color] * s.n_drawers
    builder, root, body_mat, phys = _carcass(scene, name, pose, s, body_color)
    w, d, t = s.width, s.depth, s.wall
    for k in range(1, s.n_drawers):                                                              # shelves
        _box(root, [0, 0, s.slot_bottom(k)], [d / 2 - t, w / 2 - t, t / 4], body_mat, phys)

    inner_w = w / 2 - t - s.gap            # drawer half width
    dd = d - t - s.gap                      # drawer depth (front face flush with the carcass front)
    for k, dn in enumerate(names):
        lb = builder.create_link_builder(root)
        lb.set_name(f"{name}_drawer_{dn}")
        lb.set_joint_name(f"{name}_slide_{dn}")
        z0 = s.slot_bottom(k) + t / 4 + s.gap
        hh = (s.drawer_height - t / 2 - 2 * s.gap) / 2    # drawer half height
        fmat = material(fronts[k], roughness=ROUGHNESS)
        # Link frame: at the slot's front centre, bottom of the drawer; x out of the front.
        _box(lb, [-t / 2, 0, hh], [t / 2, inner_w, hh], fmat, phys)                        # front
        _box(lb, [-dd / 2, 0, 0.004], [dd / 2, inner_w, 0.004], body_mat, phys)              # floor
        for sy in (-1, 1):
            _box(lb, [-dd / 2, sy * (inner_w - 0.004), hh * 0.7], [dd / 2, 0.004, hh * 0.7], body_mat, phys)
        _box(lb, [-dd + 0.004, 0, hh * 0.7], [0.004, inner_w, hh * 0.7], body_mat, phys)     # back
        # Handle: a vertical bar on two horizontal posts.
        hmat = material(handle_color, roughness=ROUGHNESS)
        hz = s.drawer_height / 2 - (z0 - s.slot_bottom(k))    # bar centre height in the link frame
        hx = s.handle_standoff
        _box(lb, [hx, 0, hz], [s.handle_half, s.handle_half, s.handle_length / 2], hmat, phys)
        for sz in (-1, 1):
            _box(lb, [hx / 2, 0, hz + sz * (s.handle_length / 2 - s.handle_half)], [hx / 2, s.handle_half, s.handle_half], hmat, phys)
        lb.set_joint_properties("prismatic", limits=[[0.0, s.travel]],
                                pose_in_parent=sapien.Pose(p=[d / 2, 0.0, z0]), pose_in_child=sapien.Pose(),
                                friction=friction, damping=damping)
    art = _build_fixed(builder, name, density, friction, damping)
    links = {dn: art.links_map[f"{name}_drawer_{dn}"] for dn in names}
    return Cabinet(art, s, pose, names, links)


# ---- a cupboard with one hinged door -----------------------------------------------------------------
@dataclass(frozen=True)
class CupboardSpec:
    """Dimensions in metres (frame as the cabinet's: +x out of the front, origin under the centre)."""

    width: float = 0.30
    depth: float = 0.20
    plinth: float = 0.04
    door_height: float = 0.34
    wall: float = 0.015
    gap: float = 0.004
    max_angle: float = 1.75          # joint limit, radians
    handle_inset: float = 0.04       # bar axis this far in from the door's free edge
    handle_standoff: float = 0.05
    handle_length: float = 0.10
    handle_half: float = 0.006

    @property
    def height(self) -> float:
        return self.plinth + self.door_height + self.wall


@dataclass
class Cupboard:
    """A built cupboard: the articulation, its door link, and the door's geometry."""

    articulation: object
    spec: CupboardSpec
    pose: Pose
    hinge_side: int          # +1: hinge on the cupboard's +y edge (door opens with a positive angle)
    door: object = None

    def angle(self) -> float:
        """How far the door is open (radians, >= 0), read from the simulator."""
        return float(abs(self.articulation.get_qpos()[0, 0]))

    def set_angle(self, angle: float) -> None:
        import torch

        q = torch.tensor([[self.hinge_side * float(angle)]], dtype=torch.float32)
        self.articulation.set_qpos(q)
        self.articulation.set_qvel(torch.zeros_like(q))

    def hinge(self) -> np.ndarray:
        """World point on the hinge axis at the handle's height."""
        s = self.spec
        return self.pose.transform_points(np.array([s.depth / 2, self.hinge_side * (s.width / 2 - s.wall), s.plinth + s.door_height / 2]))

    def handle_position(self, angle: float | None = None) -> np.ndarray:
        """World centre of the handle bar with the door open by ``angle`` (default: as simulated)."""
        s = self.spec
        a = self.angle() if angle is None else float(angle)
        door_w = s.width - 2 * s.wall - 2 * s.gap
        local = np.array([s.handle_standoff, -self.hinge_side * (door_w - s.handle_inset), 0.0])  # from the hinge
        c, sn = np.cos(self.hinge_side * a), np.sin(self.hinge_side * a)
        rot = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]])
        return self.hinge() + self.pose.rotation @ (rot @ local)

    def door_yaw(self, angle: float | None = None) -> float:
        """World yaw of the door's outward normal."""
        a = self.angle() if angle is None else float(angle)
        n = self.pose.rotation @ np.array([np.cos(self.hinge_side * a), np.sin(self.hinge_side * a), 0.0])
        return float(np.arctan2(n[1], n[0]))


def build_cupboard(scene, name: str, pose: Pose, spec: CupboardSpec = CupboardSpec(), hinge_side: int = 1,
                   body_color: Sequence[float] = (0.55, 0.62, 0.70, 1.0), door_color: Sequence[float] | None = None,
                   handle_color: Sequence[float] = (0.25, 0.25, 0.28, 1.0), damping: float = 0.3,
                   friction: float = 0.05, density: float = 300.0) -> Cupboard:
    """A fixed cupboard with one door on a revolute joint (hinge on its ``hinge_side`` edge).

    Links: ``{name}_body`` (root) and ``{name}_door``; the door carries a vertical bar handle near
    its free edge. ``damping`` (N m s/rad) and ``friction`` (N m) act on the hinge.
    """
    s = spec
    hs = 1 if hinge_side >= 0 else -1
    builder, root, body_mat, phys = _carcass(scene, name, pose, s, body_color)
    w, d, t = s.width, s.depth, s.wall
    _box(root, [0, 0, s.plinth + s.door_height / 2], [d / 2 - t, w / 2 - t, t / 4], body_mat, phys)  # shelf

    door = builder.create_link_builder(root)
    door.set_name(f"{name}_door")
    door.set_joint_name(f"{name}_hinge")
    dmat = material(door_color or body_color, roughness=ROUGHNESS)
    door_w = w - 2 * t - 2 * s.gap
    dh = s.door_height - 2 * s.gap
    # Link frame: on the hinge axis at the door's mid height, axes as the cupboard's at angle 0.
    _box(door, [-t / 2, -hs * (s.gap + door_w / 2), 0.0], [t / 2, door_w / 2, dh / 2], dmat, phys)
    hmat = material(handle_color, roughness=ROUGHNESS)
    hy = -hs * (door_w - s.handle_inset)
    _box(door, [s.handle_standoff, hy, 0.0], [s.handle_half, s.handle_half, s.handle_length / 2], hmat, phys)
    for sz in (-1, 1):
        _box(door, [s.handle_standoff / 2, hy, sz * (s.handle_length / 2 - s.handle_half)],
             [s.handle_standoff / 2, s.handle_half, s.handle_half], hmat, phys)
    axis_q = [0.7071068, 0.0, -0.7071068, 0.0]  # the joint's x axis along +z
    lo, hi = (0.0, s.max_angle) if hs > 0 else (-s.max_angle, 0.0)
    door.set_joint_properties("revolute", limits=[[lo, hi]],
                              pose_in_parent=sapien.Pose(p=[d / 2, hs * (w / 2 - t), s.plinth + s.door_height / 2], q=axis_q),
                              pose_in_child=sapien.Pose(q=axis_q), friction=friction, damping=damping)
    art = _build_fixed(builder, name, density, friction, damping)
    return Cupboard(art, s, pose, hs, art.links_map[f"{name}_door"])
