"""Shape-sorter tasks: the sorter's geometry, the instruction naming the right object, state read
from the simulator, and a wrong yaw scoring as failure.

(tests/test_tasks.py already runs one oracle episode per registered task, these included, and
inserts the wrong object and the named one through the wrong hole.)
"""

import sys

import numpy as np
import pytest

from cliport6d.colors import rgba
from cliport6d.sim.objects import actor_pose
from cliport6d.sim.shapes import make_shape, rot2
from cliport6d.sim.sorter import SorterGeometry, grow_convex, plate_pieces, sorter_meshes
from conftest import base_color, episodes, teleport

SHAPE = "place-into-shape-sorter-shape"


def _area(p: np.ndarray) -> float:
    return 0.5 * float((p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]).sum())


def module_of(u):
    return sys.modules[type(u).__module__]  # the task file (loaded by path by the registry)


# ---- geometry ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["square", "circle", "pentagon", "hexagon", "diamond"])
def test_plate_pieces_tile_the_cell_around_the_hole(name):
    hole = grow_convex(make_shape(name, 0.03).parts[0], 0.003) @ rot2(0.7).T
    half = 0.047
    for grow in (0.0, 0.003):
        pieces = [p for p in plate_pieces(hole, half, grow) if p is not None]
        assert all(_area(p) > 0 for p in pieces)  # CCW, non-degenerate
        wider = grow_convex(hole, grow) if grow else hole
        assert sum(_area(p) for p in pieces) == pytest.approx((2 * half) ** 2 - _area(wider), abs=1e-9)
    # Growing a square by d moves each side out by d.
    sq = grow_convex(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float), 0.5)
    assert np.abs(sq).max() == pytest.approx(1.5) and np.abs(sq).min() == pytest.approx(1.5)


def test_sorter_is_convex_parts_and_rejects_holes_it_cannot_hold():
    geom = SorterGeometry()
    specs = [make_shape(n, 0.03) for n in ("square", "circle", "pentagon", "diamond")]
    parts = sorter_meshes(geom, [(s, 0.3) for s in specs])
    assert all(m.is_convex and m.volume > 0 for m in parts)
    assert max(m.bounds[1, 2] for m in parts) == pytest.approx(geom.height)
    with pytest.raises(ValueError, match="not convex"):
        sorter_meshes(geom, [(make_shape("plus", 0.03), 0.0)] + [(s, 0.0) for s in specs[1:]])
    with pytest.raises(ValueError, match="does not fit"):
        sorter_meshes(SorterGeometry(cell_half=0.035), [(s, 0.0) for s in specs])


# ---- language ------------------------------------------------------------------------------------------
def test_instruction_names_the_target_object(task_runs):
    env, _ = task_runs(SHAPE)
    for u in episodes(env, 3):
        info = u.episode_info()
        words = info["object_words"]
        assert len(set(words)) == 3 and u.instruction() == f"put the {words[u.target]} into the shape sorter"
        assert module_of(u).SHAPE_WORDS[u.specs[u.target].name] == words[u.target]
        # Three holes match the objects' shapes and one a shape not on the table.
        assert sorted(info["hole_shapes"]) != sorted(info["object_shapes"]) and set(info["object_shapes"]) < set(info["hole_shapes"])
        assert [info["hole_shapes"][c] for c in u.cells] == info["object_shapes"]
    env, _ = task_runs("place-into-shape-sorter-color")
    for u in episodes(env, 3):
        colour = u.episode_info()["object_colors"][u.target]
        assert u.instruction() == f"put the {colour} object into the shape sorter"
        assert base_color(u.objects[u.target]) == pytest.approx(rgba(colour), abs=1e-6)
        assert len(set(u.episode_info()["object_colors"])) == 3
    env, _ = task_runs("place-into-shape-sorter-relative")
    sides = set()
    for u in episodes(env, 6):
        info = u.episode_info()
        sides.add(info["side"])
        assert u.instruction() == f"put the object to the {info['side']} of the {info['reference_word']} into the shape sorter"
        ys = sorted(actor_pose(o).position[1] for o in u.objects)
        ref_y, target_y = actor_pose(u.objects[u.reference]).position[1], actor_pose(u.objects[u.target]).position[1]
        assert ref_y == ys[1] and (target_y > ref_y) == (info["side"] == "left") and min(np.diff(ys)) >= u.MIN_GAP
    assert sides == {"left", "right"}


# ---- state and failures --------------------------------------------------------------------------------
def test_sorter_state_is_read_from_the_simulator(task_runs):
    env, ex = task_runs(SHAPE)
    env.reset(seed=2)
    u = env.unwrapped
    assert all(u.chamber(i) is None for i in range(3)) and u.reward() == 0.0
    obj, t = u.objects[u.target], u.target
    syaw = u.episode_info()["sorter_yaw"]
    # Dropped straight into its own chamber: success.
    teleport(obj, [*u.hole_xy[t], 0.001], syaw)
    ex.hold(0.3)
    assert u.chamber(t) == u.cells[t] and u.success()
    # In another chamber (a neighbouring cell): not success.
    other = next(c for c in range(4) if c != u.cells[t])
    centre = u.sorter_pose.transform_points(np.array([[*module_of(u).SORTER.cell_centres()[other], 0.001]]))[0]
    teleport(obj, centre)
    ex.hold(0.3)
    assert u.chamber(t) == other and not u.success()
    # Above its own hole, on top of the sorter: not inside.
    teleport(obj, [*u.hole_xy[t], module_of(u).SORTER.height + 0.05])
    assert u.chamber(t) is None and not u.success()


def test_the_wrong_yaw_does_not_go_in(task_runs):
    """Its own hole, but turned half its symmetry period away from the hole's yaw: it does not fit."""
    env, ex = task_runs(SHAPE)
    for u in episodes(env, 10):
        if u.specs[u.target].name in ("square", "diamond"):
            break
    else:
        pytest.fail("no seed in 0-9 names a cube or a diamond")
    t = u.target
    u.hole_yaw[t] += u.specs[t].symmetry / 2
    res = ex.execute(u.oracle())
    assert res.ok, res.reason
    assert u.chamber(t) is None and not u.success() and u.reward() == pytest.approx(0.5)
