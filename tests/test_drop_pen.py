"""drop-pen: which holder the instruction names, "in the holder" read from the simulator.
(tests/test_tasks.py runs one oracle episode per variant, and drops the pen into the wrong holder.)"""

import numpy as np
import pytest

from cliport6d.colors import SEEN_COLORS, rgba
from cliport6d.sim.holders import PEN_LENGTH, PEN_WIDTH, pen_axis
from cliport6d.sim.objects import actor_pose
from cliport6d.sim.robot import Executor
from conftest import base_color, episodes, teleport

COLOR, SIZE, RELATIVE = "drop-pen-color", "drop-pen-size", "drop-pen-relative"
UPRIGHT = [float(np.cos(-np.pi / 4)), 0.0, float(np.sin(-np.pi / 4)), 0.0]  # the pen's axis (local x) along +z


def test_colour_instruction_names_the_holder_of_that_colour(envs):
    counts = set()
    for u in episodes(envs(COLOR), 4):
        info = u.episode_info()
        counts.add(len(u.holders))
        assert u.instruction() == f"put the pen into the {info['target_color']} holder"
        assert base_color(u.holders[u.target]) == pytest.approx(rgba(info["target_color"]), abs=1e-6)
        assert len(set(info["holder_colors"])) == len(u.holders)  # the named colour is unique
        # The pen lies on the table at the start, nothing is credited yet.
        assert abs(pen_axis(u.pen)[2]) < 1e-3 and u.reward() == 0.0
    assert counts <= {2, 3}


def test_size_instruction_names_the_holder_of_that_size(envs):
    asked = set()
    for u in episodes(envs(SIZE), 6):
        which = u.episode_info()["target_size"]
        asked.add(which)
        assert u.instruction() == f"put the pen into the {which} holder"
        target, other = u.holder_specs
        assert (target.inner_radius > other.inner_radius) == (which == "larger")
        assert abs(target.inner_radius - other.inner_radius) > 0.0099  # 2 cm wider inside
        assert base_color(u.holders[0]) == pytest.approx(base_color(u.holders[1]), abs=1e-6)  # size is the only cue
        assert u.episode_info()["holder_colors"][0] in SEEN_COLORS
    assert asked == {"larger", "smaller"}


def test_relative_instruction_names_the_neighbour_on_that_side(envs):
    sides = set()
    for u in episodes(envs(RELATIVE), 6):
        info = u.episode_info()
        sides.add(info["side"])
        assert u.instruction() == (f"put the pen into the holder to the {info['side']} of the "
                                   f"{info['reference_color']} holder")
        assert base_color(u.holders[1]) == pytest.approx(rgba(info["reference_color"]), abs=1e-6)
        ys = sorted(actor_pose(h).position[1] for h in u.holders)
        ref_y, target_y = actor_pose(u.holders[1]).position[1], actor_pose(u.holders[u.target]).position[1]
        assert ref_y == ys[1]  # the reference is the middle one
        assert (target_y > ref_y) == (info["side"] == "left")  # the robot faces +x: its left is +y
        assert min(np.diff(ys)) >= u.MIN_GAP
    assert sides == {"left", "right"}


@pytest.mark.parametrize("name", [COLOR, SIZE])
def test_a_pen_leaning_in_any_holder_counts_as_upright(envs, name):
    """Every holder is narrow and tall enough that a pen resting inside leans less than the
    success threshold, so success hinges on where the pen is, not on how it came to rest."""
    import sys

    u = envs(name).unwrapped
    module = sys.modules[type(u).__module__]
    for spec in [module.HOLDER, *module.SIZES.values()]:
        assert spec.max_lean(PEN_WIDTH) < module.MAX_TILT - np.deg2rad(1)
        assert PEN_LENGTH / 2 < spec.height  # a standing pen's centre lies below the rim


def test_in_the_holder_is_read_from_the_simulator(envs):
    env = envs(COLOR)
    env.reset(seed=1)
    u = env.unwrapped
    ex = Executor(env)
    target = actor_pose(u.holders[u.target]).position
    spec = u.holder_specs[u.target]
    floor = spec.floor + PEN_LENGTH / 2 + 0.002
    # Standing in the named holder: success, from the pen's simulated pose after physics ran.
    teleport(u.pen, target + [0.0, 0.0, floor], q=UPRIGHT)
    ex.hold(0.5)
    assert u.pen_in(u.target) and u.success() and u.reward() == 1.0
    # Leaning against the wall (its bottom at one side of the floor) still counts.
    tilt = np.deg2rad(20.0)
    q = [float(np.cos((-np.pi / 2 + tilt) / 2)), 0.0, float(np.sin((-np.pi / 2 + tilt) / 2)), 0.0]
    teleport(u.pen, target + [0.012, 0.0, floor], q=q)
    ex.hold(0.5)
    assert np.degrees(np.arccos(abs(pen_axis(u.pen)[2]))) > 5.0  # it did lean
    assert u.success()
    # Standing upright on the table just outside the wall: no.
    teleport(u.pen, target + [spec.outer_radius + 0.02, 0.0, PEN_LENGTH / 2 + 0.002], q=UPRIGHT)
    ex.hold(0.3)
    assert not u.pen_in(u.target) and not u.success() and u.reward() == 0.0
    # Lying across the rim (its centre over the holder, but above the rim and not upright): no.
    teleport(u.pen, [target[0], target[1], spec.height + PEN_WIDTH / 2 + 0.002])
    ex.hold(0.3)
    assert actor_pose(u.pen).position[2] > spec.height
    assert not u.success() and u.reward() == 0.0
    # Standing in another holder: not the named one.
    other = next(i for i in range(len(u.holders)) if i != u.target)
    teleport(u.pen, actor_pose(u.holders[other]).position + [0.0, 0.0, floor], q=UPRIGHT)
    ex.hold(0.5)
    assert u.pen_in(other) and not u.pen_in(u.target) and not u.success()

