"""cliport6d.policy without a simulator: every policy executes its labels through one function."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cliport6d.actions import GRIPPER_CLOSED, GRIPPER_OPEN, Keypoint, KeypointSequence, pick_place
from cliport6d.data.labels import LabelSpec, encode
from cliport6d.geometry import bin_to_yaw, wrap_angle, yaw_to_bin
from cliport6d.models.cliport import PredictedKeypoint
from cliport6d.perception import TopDown
from cliport6d.policy import ModelPolicy, OraclePolicy, PlanarPrimitive, RandomPolicy
from conftest import mode_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


MODE = mode_config("planar_tiny")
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
    # the labels' yaws: the oracle's bins, the action turned by the half turn that canonical labels take
    raw = bin_to_yaw(yaw_to_bin(np.array([kp.euler[2] for kp in action]), SPEC.n_rotations), SPEC.n_rotations)
    yaws = bin_to_yaw(encode(action, SPEC)["yaw_bin"], SPEC.n_rotations)
    assert np.allclose(wrap_angle(yaws - raw - np.pi), 0.0)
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


class LabelModel:
    """A stand-in model that predicts exactly the labels of ``action`` (what a perfect model would)."""

    def __init__(self, action: KeypointSequence, spec: LabelSpec):
        self.y, self.spec = encode(action, spec), spec

    def eval(self):
        return self

    def predict(self, color, height, instruction):
        y, spec = self.y, self.spec
        kps = [PredictedKeypoint(row=int(rc[0]), col=int(rc[1]), yaw_bin=int(yb), yaw=float(bin_to_yaw(yb, spec.n_rotations)),
                                 z=float(z), roll=float(spec.bin_to_roll_pitch(rb)), pitch=float(spec.bin_to_roll_pitch(pb)),
                                 gripper=float(g), stop=None, position=np.zeros(3))
               for rc, yb, z, rb, pb, g in zip(y["rc"], y["yaw_bin"], y["z"], y["roll_bin"], y["pitch_bin"], y["gripper"])]
        return SimpleNamespace(keypoints=[kps])


@pytest.mark.parametrize("mode_name", ["planar_tiny", "sixdof_tiny"])
def test_oracle_labels_execute_exactly_what_a_label_perfect_model_does(mode_name):
    """agent=oracle_labels is the exact ceiling of the model path: the same labels give the same
    executed keypoints through ModelPolicy as through OraclePolicy(labels)."""
    mode = mode_config(mode_name)
    spec = LabelSpec.from_config(mode)
    h, w = spec.heightmap.shape
    height = np.zeros((h, w), np.float32)
    height[h // 4: h // 4 + 3, w // 4: w // 4 + 3] = 0.05
    top = TopDown(np.zeros((h, w, 3), np.uint8), height, np.ones((h, w), bool))
    rng = np.random.default_rng(0)
    lo, hi = np.array(spec.heightmap.bounds)[:2, 0] + 0.05, np.array(spec.heightmap.bounds)[:2, 1] - 0.05
    for _ in range(3):  # a few random oracle actions
        n = 2 if not spec.sixdof else 5
        action = KeypointSequence(tuple(
            Keypoint.from_euler([*rng.uniform(lo, hi), rng.uniform(0.05, 0.3)],
                                [0.0, 0.0, rng.uniform(-np.pi, np.pi)] if not spec.sixdof else rng.uniform(-np.pi, np.pi, 3),
                                gripper=float(k % 2))
            for k in range(n)))
        env = SimpleNamespace(unwrapped=SimpleNamespace(oracle=lambda: action))
        want = OraclePolicy(spec, mode)(top, "", env)
        got = ModelPolicy(LabelModel(action, spec), spec, mode)(top, "", env)
        assert len(got) == len(want) == n
        for a, b in zip(got, want):
            assert np.allclose(a.position, b.position) and np.allclose(a.quat, b.quat)
            assert (a.gripper, a.approach, a.retreat) == (b.gripper, b.approach, b.retreat)


def test_privileged_flags_take_the_count_and_grippers_from_the_oracle():
    """VLMbench's protocol options: privileged_keypoint_count cuts the prediction to the oracle's
    length, privileged_gripper copies the oracle's gripper states; both mark the policy privileged,
    and without them the oracle is never read."""
    mode = mode_config("sixdof_tiny")
    spec = LabelSpec.from_config(mode)
    h, w = spec.heightmap.shape
    top = TopDown(np.zeros((h, w, 3), np.uint8), np.zeros((h, w), np.float32), np.ones((h, w), bool))
    predicted = KeypointSequence(tuple(Keypoint.from_euler([-0.1 + 0.05 * k, 0.0, 0.1], [0.0, 0.0, 0.0], gripper=0.0)
                                       for k in range(4)))
    oracle = KeypointSequence(tuple(Keypoint.from_euler([-0.1, 0.0, 0.1], [0.0, 0.0, 0.0], gripper=g) for g in (1.0, 0.0)))
    reads = []
    env = SimpleNamespace(unwrapped=SimpleNamespace(oracle=lambda: reads.append(1) or oracle))
    model = LabelModel(predicted, spec)
    plain = ModelPolicy(model, spec, mode)
    assert not plain.privileged and len(plain(top, "", env)) == 4 and not reads
    count = ModelPolicy(model, spec, mode, privileged_keypoint_count=True)
    got = count(top, "", env)
    assert count.privileged and len(got) == 2 and [kp.gripper for kp in got] == [0.0, 0.0]
    grip = ModelPolicy(model, spec, mode, privileged_gripper=True)
    got = grip(top, "", env)
    assert grip.privileged and len(got) == 4 and [kp.gripper for kp in got] == [1.0, 0.0, 0.0, 0.0]
