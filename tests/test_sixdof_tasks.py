"""6-DoF tasks: what scores as failure, particle counting, articulation state read from the simulator.

(tests/test_tasks.py already runs one oracle episode per registered task, these included, and acts
on their wrong targets.)
"""

import numpy as np
import pytest
import sapien
import torch

from cliport6d.colors import SEEN_COLORS, UNSEEN_COLORS, rgba
from cliport6d.named_objects import SHAPE_WORDS
from cliport6d.sim import particles as P
from cliport6d.sim.objects import actor_pose
from conftest import base_color, episodes, teleport


# ---- pouring -------------------------------------------------------------------------------------------
POUR = "pour-water-color-seen-colors"


def test_pour_instruction_names_the_target_container(task_runs):
    env, _ = task_runs(POUR)
    for u in episodes(env, 3):
        colour = u.episode_info()["target_color"]
        assert u.instruction() == f"pour the water into the {colour} container"
        # The container the task scores is the one of that colour in the rendered scene, and it is unique.
        assert base_color(u.target) == pytest.approx(rgba(colour), abs=1e-6)
        others = [base_color(c) for c in u.containers if c is not u.target]
        assert all(np.abs(np.array(o) - rgba(colour)).max() > 1e-3 for o in others)


def test_pour_unseen_variant_names_unseen_colours_at_test(task_runs):
    env, _ = task_runs("pour-water-color-unseen-colors", "test")
    for u in episodes(env, 3, "test"):
        assert u.episode_info()["target_color"] in UNSEEN_COLORS
    env, _ = task_runs("pour-water-color-unseen-colors", "train")
    env.reset(seed=0)
    assert env.unwrapped.episode_info()["target_color"] in SEEN_COLORS


def test_pour_size_names_the_container_of_that_size(task_runs):
    env, _ = task_runs("pour-water-size")
    asked = set()
    for u in episodes(env, 6):
        which = u.episode_info()["target_size"]
        asked.add(which)
        assert u.instruction() == f"pour the water into the {which} container"
        r_target, r_other = (u.container_radii[id(c)] for c in u.containers)
        assert (r_target > r_other) == (which == "larger") and abs(r_target - r_other) > 0.01
        # Same colour: size is the only cue.
        assert base_color(u.containers[0]) == pytest.approx(base_color(u.containers[1]), abs=1e-6)
    assert asked == {"larger", "smaller"}


def test_pour_size_unseen_sizes_holds_out_the_evaluated_radii(task_runs):
    ranges = {}
    for split in ("train", "test"):
        env, _ = task_runs("pour-water-size-unseen-sizes", split)
        u = env.unwrapped
        assert u.sizes == "unseen"
        ranges[split] = [sorted(u.container_radii[id(c)] for c in u.containers) for u in episodes(env, 3, split)]
    small, large = type(u).SMALL_RADII, type(u).LARGE_RADII
    mid_small, mid_large = sum(small) / 2, sum(large) / 2
    for s, l in ranges["train"]:
        assert small[0] <= s <= mid_small and large[0] <= l <= mid_large
    for s, l in ranges["test"]:
        assert mid_small <= s <= small[1] and mid_large <= l <= large[1]


def test_pour_relative_names_the_neighbour_on_that_side(task_runs):
    env, _ = task_runs("pour-water-relative")
    for u in episodes(env, 6):
        info = u.episode_info()
        assert base_color(u.reference) == pytest.approx(rgba(info["reference_color"]), abs=1e-6)
        ys = sorted(actor_pose(c).position[1] for c in u.containers)
        ref_y, target_y = actor_pose(u.reference).position[1], actor_pose(u.target).position[1]
        assert ref_y == ys[1]  # the reference is the middle one
        assert (target_y > ref_y) == (info["side"] == "left")  # the robot faces +x: its left is +y
        assert min(np.diff(ys)) >= u.MIN_GAP


def test_particles_are_counted_where_they_lie(task_runs):
    env, ex = task_runs(POUR)
    env.reset(seed=1)
    u = env.unwrapped
    n = u.n_particles
    target, other = actor_pose(u.target), actor_pose(u.containers[1])
    lattice = P.lattice_in_cylinder(n, u.particle_radius, 0.045, 0.008)
    k = int(0.5 * n)  # below the success fraction
    xyz = np.vstack([lattice[:k] + target.position, lattice[k:] - lattice[k] + other.position + [0, 0, lattice[k, 2]]])
    P.set_particle_positions(u.particles, xyz)
    ex.hold(0.5)  # let physics run: the spheres stay where they were put
    assert u.particles_in(u.target).sum() == k
    assert u.particles_in(u.containers[1]).sum() == n - k
    assert u.fraction_in_target() == pytest.approx(k / n)
    assert not u.success() and u.reward() == pytest.approx(0.5 * (k / n) / u.success_fraction)
    # Particles above the rim or just outside the wall do not count.
    P.set_particle_positions(u.particles[:2], [target.position + [0, 0, 0.2], target.position + [0.075, 0, 0.01]])
    assert u.particles_in(u.target).sum() == k - 2
    # Enough of them in the target is success.
    P.set_particle_positions(u.particles, lattice + target.position)
    assert u.success() and u.reward() == 1.0


def test_pouring_beside_the_target_fails(task_runs):
    env, ex = task_runs(POUR)
    env.reset(seed=0)
    u = env.unwrapped
    centres = [actor_pose(c).position[:2] for c in u.containers] + [actor_pose(u.cup).position[:2]]
    # A free spot on the table, clear of every container and the cup, in reach.
    grid = [np.array([x, y]) for x in np.linspace(-0.22, 0.02, 9) for y in np.linspace(-0.22, 0.22, 13)]
    beside = max(grid, key=lambda p: min(np.linalg.norm(p - c) for c in centres))
    assert min(np.linalg.norm(beside - c) for c in centres) > 0.1
    res = ex.execute(u.pour_action(beside))
    assert res.ok, res.reason
    assert u.fraction_in_target() == 0.0
    assert not u.success()
    # Grasping and lifting the cup earned its partial credit, pouring nothing into the target did not.
    assert u.reward() == pytest.approx(0.4)


# ---- picking ---------------------------------------------------------------------------------------------
PICK = "pick-cube-color-seen-colors"


def test_pick_instruction_names_the_target_object_and_area(task_runs):
    env, _ = task_runs(PICK)
    for u in episodes(env, 3):
        info = u.episode_info()
        assert u.instruction() == f"pick up the {info['target_color']} cube and put it in the {info['target_area_color']} area"
        assert base_color(u.objects[u.target]) == pytest.approx(rgba(info["target_color"]), abs=1e-6)
        assert base_color(u.areas[u.target_area]) == pytest.approx(rgba(info["target_area_color"]), abs=1e-6)
        # The named colour is unique among the objects, and no area shares an object's colour.
        assert len(set(info["object_colors"])) == 3 and not set(info["object_colors"]) & set(info["area_colors"])


def test_pick_unseen_variant_names_unseen_colours_at_test(task_runs):
    env, _ = task_runs("pick-cube-color-unseen-colors", "test")
    for u in episodes(env, 3, "test"):
        assert set(u.episode_info()["object_colors"]) <= set(UNSEEN_COLORS)
    env, _ = task_runs("pick-cube-color-unseen-colors", "train")
    env.reset(seed=0)
    assert set(env.unwrapped.episode_info()["object_colors"]) <= set(SEEN_COLORS)


def test_pick_size_shape_and_relative_name_the_right_object(task_runs):
    env, _ = task_runs("pick-cube-size")
    asked = set()
    for u in episodes(env, 6):
        info = u.episode_info()
        asked.add(info["target_size"])
        assert u.instruction().startswith(f"pick up the {info['target_size']} cube and")
        big, small = (info["object_sizes"][i] for i in (0, 1)) if info["target_size"] == "larger" else \
            (info["object_sizes"][i] for i in (1, 0))
        assert big > small + 0.01
        assert base_color(u.objects[0]) == pytest.approx(base_color(u.objects[1]), abs=1e-6)  # size is the only cue
    assert asked == {"larger", "smaller"}
    env, _ = task_runs("pick-cube-shape")
    for u in episodes(env, 3):
        words = u.episode_info()["object_words"]
        assert len(set(words)) == 3 and u.instruction().startswith(f"pick up the {words[0]} and")
        assert SHAPE_WORDS[u.specs[u.target].name] == words[0]
    env, _ = task_runs("pick-cube-relative")
    for u in episodes(env, 6):
        info = u.episode_info()
        ys = sorted(actor_pose(o).position[1] for o in u.objects)
        ref_y, target_y = actor_pose(u.objects[1]).position[1], actor_pose(u.objects[u.target]).position[1]
        assert base_color(u.objects[1]) == pytest.approx(rgba(info["reference_color"]), abs=1e-6)
        assert ref_y == ys[1] and (target_y > ref_y) == (info["side"] == "left") and min(np.diff(ys)) >= u.MIN_GAP


def test_pick_state_is_read_from_the_simulator(task_runs):
    env, ex = task_runs(PICK)
    env.reset(seed=2)
    u = env.unwrapped
    assert not any(u.in_area(o, a) for o in range(3) for a in range(2)) and u.reward() == 0.0
    (c0, yaw0), (c1, _) = u.area_poses
    obj = u.objects[u.target]
    teleport(obj, [*c0, 0.004])
    ex.hold(0.3)
    assert u.in_area(u.target, 0) and not u.in_area(u.target, 1) and u.success()
    # 6 cm out along the area's own x axis (it is turned by yaw0): off the board's inner part.
    out = c0 + 0.065 * np.array([np.cos(yaw0), np.sin(yaw0)])
    teleport(obj, [*out, 0.004])
    ex.hold(0.3)
    assert not u.in_area(u.target, 0) and not u.success()


# ---- stacking ----------------------------------------------------------------------------------------------
STACK = "stack-cubes-color-seen-colors"


def test_stack_instruction_names_both_objects(task_runs):
    env, _ = task_runs(STACK)
    for u in episodes(env, 3):
        colours = u.episode_info()["object_colors"]
        assert u.instruction() == f"stack the {colours[u.target]} cube on the {colours[u.base]} cube"
        assert base_color(u.objects[u.target]) == pytest.approx(rgba(colours[u.target]), abs=1e-6)
        assert base_color(u.objects[u.base]) == pytest.approx(rgba(colours[u.base]), abs=1e-6)
    env, _ = task_runs("stack-cubes-size")
    asked = set()
    for u in episodes(env, 6):
        words = u.episode_info()["object_size_words"]
        asked.add(words[0])
        assert u.instruction() == f"stack the {words[0]} cube on the {words[1]} cube"
        assert (u.specs[u.target].radius > u.specs[u.base].radius) == (words[0] == "larger")
    assert asked == {"larger", "smaller"}
    env, _ = task_runs("stack-cubes-relative")
    for u in episodes(env, 4):
        info = u.episode_info()
        assert u.instruction() == (f"stack the cube to the {info['side']} of the {info['reference_color']} cube "
                                   f"on the {info['reference_color']} cube")
        side = actor_pose(u.objects[u.target]).position[1] > actor_pose(u.objects[u.base]).position[1]
        assert side == (info["side"] == "left")


def test_stack_state_is_read_from_the_simulator(task_runs):
    env, ex = task_runs(STACK)
    env.reset(seed=1)
    u = env.unwrapped
    assert not u.stacked(u.target, u.base) and u.reward() == 0.0
    below = actor_pose(u.objects[u.base]).position
    top = u.objects[u.target]
    teleport(top, [below[0], below[1], below[2] + u.specs[u.base].height + 0.002])
    ex.hold(0.4)
    assert u.stacked(u.target, u.base) and u.success()
    teleport(top, [below[0] + 0.025, below[1], below[2] + u.specs[u.base].height + 0.002])
    ex.hold(0.4)
    assert not u.success()  # 2.5 cm off centre (it may rest tilted on the edge or fall off)


# ---- drawers ---------------------------------------------------------------------------------------------
def test_drawer_instruction_names_an_existing_drawer(task_runs):
    for name in ("open-drawer", "close-drawer"):
        env, _ = task_runs(name)
        env.reset(seed=3)
        u = env.unwrapped
        drawer = u.episode_info()["drawer"]
        assert u.instruction() == f"{u.action} the {drawer} drawer"
        assert f"cabinet_drawer_{drawer}" in u.cabinet.articulation.links_map
        assert f"cabinet_drawer_{drawer}" in u.segmentation_ids()


def test_drawer_state_is_read_from_the_simulator(task_runs):
    env, ex = task_runs("open-drawer")
    env.reset(seed=2)
    u = env.unwrapped
    art = u.cabinet.articulation
    names = u.cabinet.names
    # Teleport the joints, let physics run, compare the task's view with the articulation's joints.
    art.set_qpos(torch.tensor([[0.05, 0.11, 0.17]]))
    ex.hold(0.5)
    q_sim = art.get_qpos()[0].numpy()
    q_task = u.drawer_qpos()
    assert [q_task[n] for n in names] == pytest.approx(q_sim.tolist(), abs=1e-6)
    assert q_sim == pytest.approx([0.05, 0.11, 0.17], abs=2e-3)  # passive joints stay where they are left
    # The handle the oracle aims at moves with the drawer's link as simulated.
    for k, n in enumerate(names):
        link = u.cabinet.links[n]
        p = link.pose
        link_pose = sapien.Pose(p.p[0].numpy(), p.q[0].numpy())
        spec = u.cabinet.spec
        hz = spec.drawer_height / 2 - (spec.wall / 4 + spec.gap)
        expected = (link_pose * sapien.Pose([spec.handle_standoff, 0, hz])).p
        assert u.cabinet.handle_position(n) == pytest.approx(expected, abs=1e-4)
    # Success follows the simulated joints: named drawer open, the others back where they started.
    target = u.target_name
    u.cabinet.set_qpos({n: (0.14 if n == target else 0.0) for n in names})
    ex.hold(0.2)
    assert u.success()
    other = next(n for n in names if n != target)
    u.cabinet.set_qpos({other: 0.06})
    ex.hold(0.2)
    assert not u.success()


# ---- door --------------------------------------------------------------------------------------------------
def test_door_angle_is_read_from_the_simulator(task_runs):
    env, ex = task_runs("open-door")
    env.reset(seed=1)
    u = env.unwrapped
    cb = u.cupboard
    assert u.instruction() == "open the door" and u.door_angle() == pytest.approx(0.0, abs=1e-4)
    side = cb.hinge_side
    cb.articulation.set_qpos(torch.tensor([[side * 0.5]]))
    ex.hold(0.3)
    assert u.door_angle() == pytest.approx(abs(float(cb.articulation.get_qpos()[0, 0])), abs=1e-6)
    assert u.door_angle() == pytest.approx(0.5, abs=0.02)  # a passive hinge stays where it is left
    assert not u.success()  # 29 deg < 45 deg
    # The handle the oracle aims at moves with the door link as simulated.
    p = cb.door.pose
    link = sapien.Pose(p.p[0].numpy(), p.q[0].numpy())
    s = cb.spec
    door_w = s.width - 2 * s.wall - 2 * s.gap
    expected = (link * sapien.Pose([s.handle_standoff, -side * (door_w - s.handle_inset), 0.0])).p
    assert cb.handle_position() == pytest.approx(expected, abs=1e-4)
    cb.set_angle(1.0)
    ex.hold(0.2)
    assert u.success()


def test_close_door_starts_open_and_scores_the_angle_it_reaches(task_runs):
    env, ex = task_runs("close-door")
    env.reset(seed=3)
    u = env.unwrapped
    start = u.door_angle()
    assert u.instruction() == "close the door" and np.deg2rad(29) < start < np.deg2rad(46)
    assert u.episode_info()["start_angle"] == pytest.approx(start, abs=0.02) and u.reward() == 0.0
    u.cupboard.set_angle(start + 0.4)  # the wrong way: wider open
    ex.hold(0.2)
    assert u.reward() == 0.0 and not u.success()
    u.cupboard.set_angle(np.deg2rad(20))
    ex.hold(0.2)
    assert 0.0 < u.reward() < 1.0  # part of the way
    u.cupboard.set_angle(np.deg2rad(5))
    ex.hold(0.2)
    assert u.success()


def test_door_variants_are_other_articulations(task_runs):
    sizes = {}
    for name, word in (("open-door", "door"), ("open-door-microwave", "microwave"), ("open-door-fridge", "fridge")):
        env, ex = task_runs(name)
        sides = {u.episode_info()["hinge_side"] for u in episodes(env, 6)}
        u = env.unwrapped
        assert u.instruction() == f"open the {word}" and u.door_angle() == pytest.approx(0.0, abs=1e-4)
        s = u.cupboard.spec
        sizes[name] = (s.width, s.height)
        # The handle the oracle aims at is the simulated door link's, on the free edge.
        assert np.linalg.norm(u.cupboard.handle_position() - u.cupboard.hinge()) > s.width / 2
        u.cupboard.set_angle(0.9)
        ex.hold(0.2)
        assert u.door_angle() == pytest.approx(0.9, abs=0.02) and u.success()
        if name == "open-door-microwave":
            assert sides == {"left"}  # hinged on the robot's left, as microwaves are
        else:
            assert sides == {"left", "right"}
    assert len(set(sizes.values())) == 3
    assert sizes["open-door-fridge"][1] > sizes["open-door"][1] > sizes["open-door-microwave"][1]
