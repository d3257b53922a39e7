"""cliport6d.policy without a simulator: every planar policy executes through one primitive."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
from omegaconf import OmegaConf

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, pick_place
from cliport6d.data.labels import LabelSpec
from cliport6d.geometry import bin_to_yaw, yaw_to_bin
from cliport6d.perception import TopDown
from cliport6d.policy import OraclePolicy, PlanarPrimitive, RandomPolicy

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
MODE = {**OmegaConf.to_container(OmegaConf.load(CONFIGS / "mode" / "planar.yaml")),
        **OmegaConf.to_container(OmegaConf.load(CONFIGS / "mode" / "planar_tiny.yaml"))}
MODE.pop("defaults", None)
SPEC = LabelSpec.from_config(MODE)


def scene() -> TopDown:
    """A flat table with one 4 cm block and a 2 cm pad."""
    h, w = SPEC.heightmap.shape
    height = np.zeros((h, w), np.float32)
    height[10:13, 5:8] = 0.04
    height[40:43, 20:23] = 0.02
    return TopDown(np.zeros((h, w, 3), np.uint8), height, np.ones((h, w), bool))


def test_primitive_takes_z_from_the_heightmap():
    prim = PlanarPrimitive.from_mode(MODE)
    top = scene()
    kps = prim.keypoints(np.array([[11, 6], [41, 21]]), np.array([0.3, -1.0]), top.height, SPEC)
    assert len(kps) == 2
    assert np.isclose(kps[0].position[2] - SPEC.heightmap.bounds[2][0], 0.04 - prim.pick_depth)
    assert np.isclose(kps[1].position[2] - SPEC.heightmap.bounds[2][0], 0.02 + prim.place_clearance)
    assert (kps[0].gripper, kps[1].gripper) == (GRIPPER_CLOSED, GRIPPER_OPEN)
    assert np.allclose([kps[0].euler[2], kps[1].euler[2]], [0.3, -1.0])
    assert tuple(SPEC.heightmap.world_to_pixel(kps[1].position[None])[0]) == (41, 21)


def test_planar_oracle_labels_execute_like_a_label_perfect_prediction():
    top = scene()
    pick = SPEC.heightmap.pixel_to_world(np.array([11, 6]), height=0.5)  # the oracle's own z: ignored
    place = SPEC.heightmap.pixel_to_world(np.array([41, 21]), height=0.5)
    action = pick_place(pick, place, pick_yaw=0.33, place_yaw=1.2)
    env = SimpleNamespace(unwrapped=SimpleNamespace(oracle=lambda: action))
    got = OraclePolicy(SPEC, MODE)(top, "", env)
    yaws = bin_to_yaw(yaw_to_bin(np.array([kp.euler[2] for kp in action]), SPEC.n_rotations), SPEC.n_rotations)
    want = PlanarPrimitive.from_mode(MODE).keypoints(np.array([[11, 6], [41, 21]]), yaws, top.height, SPEC)
    for a, b in zip(got, want):
        assert np.allclose(a.position, b.position) and np.allclose(a.quat, b.quat) and a.gripper == b.gripper
    assert OraclePolicy()(top, "", env) is action  # without labels: the oracle's action unchanged


def test_random_policy_is_seeded_and_picks_an_occupied_cell():
    top = scene()
    a, b = (RandomPolicy(SPEC, MODE, seed=3)(top, "", None) for _ in range(2))
    assert all(np.allclose(x.position, y.position) for x, y in zip(a, b))
    r, c = SPEC.heightmap.world_to_pixel(a[0].position[None])[0]
    assert top.height[r, c] > 0.01
