"""wipe-table: the instruction names the scored area, dirt comes off where the sponge slides (read
back from the simulator), wiping across the strip fails.

(tests/test_tasks.py already runs one oracle episode per registered task, these included, and a
wipe of the wrong area.)
"""

import numpy as np
import pytest
import sapien

from cliport6d.colors import rgba
from cliport6d.sim import dirt as D
from conftest import base_color, episodes, teleport


def put_sponge(u, xy, yaw: float, z: float = float(D.SPONGE_HALF[2])) -> None:
    """Teleport the sponge (at rest) with its centre at ``xy``, ``z``."""
    teleport(u.sponge, [xy[0], xy[1], z], yaw)
    body = u.sponge._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    body.set_linear_velocity([0.0, 0.0, 0.0])
    body.set_angular_velocity([0.0, 0.0, 0.0])


def area_frame(u, area: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, long axis, short axis) of an area in the world (xy)."""
    xy, yaw = u.area_poses[area]
    return xy, np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])


def test_colour_instruction_names_the_scored_area(task_runs):
    env, _ = task_runs("wipe-table-color")
    for u in episodes(env, 4):
        colour = u.episode_info()["target_color"]
        assert u.instruction() == f"wipe the {colour} area"
        assert 2 <= len(u.areas) <= 3
        assert base_color(u.areas[u.target_area]) == pytest.approx(rgba(colour), abs=1e-6)
        others = [base_color(a) for i, a in enumerate(u.areas) if i != u.target_area]
        assert all(np.abs(np.array(o) - rgba(colour)).max() > 1e-3 for o in others)
        # Every area is dirty, with its markers on it.
        for i, ms in enumerate(u.markers):
            assert len(ms) == 9 and D.on_table(ms).all()
            c = u.area_poses[i][0]
            assert np.abs(D.marker_positions(ms)[:, :2] - c).max() < 0.045


def test_size_shape_relative_name_the_scored_area(task_runs):
    env, _ = task_runs("wipe-table-size")
    asked = set()
    for u in episodes(env, 6):
        which = u.episode_info()["target_size"]
        asked.add(which)
        assert u.instruction() == f"wipe the {which} area"
        n_target, n_other = (len(m) for m in u.markers)
        assert (n_target > n_other) == (which == "larger")
        assert base_color(u.areas[0]) == pytest.approx(base_color(u.areas[1]), abs=1e-6)  # size is the only cue
    assert asked == {"larger", "smaller"}

    env, _ = task_runs("wipe-table-shape")
    for u in episodes(env, 4):
        words = u.episode_info()["area_words"]
        assert u.instruction() == f"wipe the {words[0]} area" and len(set(words)) == 3

    env, _ = task_runs("wipe-table-relative")
    for u in episodes(env, 6):
        info = u.episode_info()
        assert u.instruction() == f"wipe the area to the {info['side']} of the {info['reference_color']} area"
        assert base_color(u.areas[1]) == pytest.approx(rgba(info["reference_color"]), abs=1e-6)
        ys = sorted(xy[1] for xy, _ in u.area_poses)
        ref_y, target_y = u.area_poses[1][0][1], u.area_poses[0][0][1]
        assert ref_y == ys[1]  # the reference is the middle one
        assert (target_y > ref_y) == (info["side"] == "left")  # the robot faces +x: its left is +y


def test_direction_instruction_names_the_strips_long_axis(task_runs):
    env, _ = task_runs("wipe-table-direction")
    phrases = set()
    for u in episodes(env, 8):
        info = u.episode_info()
        phrases.add(info["direction_phrase"])
        assert u.instruction() == f"wipe the {info['target_color']} area {info['direction_phrase']}"
        _, long_axis, _ = area_frame(u, 0)
        along_y = abs(long_axis[1]) > abs(long_axis[0])
        assert along_y == (info["axis"] == "horizontally")
        assert info["direction_phrase"] in ("along its length", info["axis"])
        assert len(u.markers[0]) == 33
    assert phrases == {"along its length", "horizontally", "vertically"}


def test_markers_come_off_where_the_sponge_slides_read_from_the_simulator(task_runs):
    env, ex = task_runs("wipe-table-color")
    env.reset(seed=3)
    u = env.unwrapped
    markers = u.markers[u.target_area]
    pts = D.marker_positions(markers)[:, :2]
    c, ax, side = area_frame(u, u.target_area)
    yaw = float(np.arctan2(ax[1], ax[0]))
    # The sponge's long side along the area's axis, over the area's far edge (half on it), then slid
    # 3 cm towards the middle: the swept rectangle in the sponge frame is the expected wipe.
    start, slide = c + 0.045 * side, -0.03 * side
    put_sponge(u, c, yaw, z=0.3)  # off the table first: the next pose is a placement, not a stroke
    ex.hold(0.1)
    put_sponge(u, start, yaw)
    ex.hold(0.3)
    assert D.on_table(markers).all(), "a sponge set down without moving wipes nothing"
    put_sponge(u, start + slide, yaw)
    ex.hold(0.1)
    local = (pts - start) @ np.stack([ax, side], -1)
    hx, hy = D.SPONGE_HALF[:2]
    expected = (np.abs(local[:, 0]) <= hx) & (local[:, 1] >= -hy - 0.03) & (local[:, 1] <= hy)
    assert 0 < expected.sum() < len(markers)
    gone = ~D.on_table(markers)
    assert (gone == expected).all()
    assert (D.marker_positions(markers)[gone, 2] < 0).all()  # moved under the table: the cameras see it clean
    assert u.fraction_wiped(u.target_area) == pytest.approx(expected.mean())
    assert u.success() == (expected.mean() >= 0.5)
    # The other areas are untouched.
    assert all(D.on_table(m).all() for i, m in enumerate(u.markers) if i != u.target_area)
    # Held 1 cm above the table, the same slide again wipes nothing more (observed without stepping,
    # before the sponge can fall).
    for xy in (start + slide, start + 2 * slide):
        put_sponge(u, xy, yaw, z=float(D.SPONGE_HALF[2]) + 0.01)
        u.observe_progress()
    assert (~D.on_table(markers) == expected).all()


def test_direction_a_stroke_across_the_strip_fails_along_it_succeeds(task_runs):
    env, ex = task_runs("wipe-table-direction")
    env.reset(seed=2)
    u = env.unwrapped
    c, _, across = area_frame(u, 0)
    res = ex.execute(u.wipe_action(c - 0.07 * across, c + 0.07 * across))
    assert res.ok, res.reason
    assert 0.0 < u.fraction_wiped(0) < 0.5 and not u.success()
    env.reset(seed=2)
    res = ex.execute(u.oracle())
    assert res.ok, res.reason
    assert u.fraction_wiped(0) == 1.0 and u.success()
