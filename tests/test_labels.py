"""Yaw labels of symmetric grasps: one picture, one label (cliport6d.data.labels.canonical_yaw_bin)."""

import h5py
import numpy as np
import pytest

from cliport6d.actions import pick_place
from cliport6d.data.augment import augment_sample
from cliport6d.data.dataset import collate
from cliport6d.data.episodes import list_episodes, read_episode
from cliport6d.data.generate import DemoJob, generate
from cliport6d.data.labels import LabelSpec, canonical_yaw_bin, encode
from cliport6d.diagnose.compare import circular_bin_error
from cliport6d.geometry import bin_to_yaw, wrap_angle, yaw_to_bin
from cliport6d.policy import OraclePolicy
from cliport6d.envs import make_env
from cliport6d.named_objects import cube, grasp_symmetry
from cliport6d.rollout import run_episode
from cliport6d.sim.cameras import load_rig_config
from cliport6d.sim.gripper import WRIST_YAW_RANGE
from cliport6d.sim.robot import Executor
from cliport6d.task import episode_seed
from conftest import label_sample, mode_config


@pytest.mark.parametrize("mode_name", ["planar_cpu", "planar", "sixdof_cpu", "planar_tiny"])
def test_an_action_turned_by_its_symmetry_gets_the_same_target(mode_name):
    """A cube picked and placed at a quarter turn more (the whole action turned) is the same action:
    encode and collate (after the same augmentation) give the same yaw bins, and the turn between
    its keypoints stays the oracle's; turned a bin further round it is another action."""
    spec = LabelSpec.from_config(mode_config(mode_name))
    n = spec.n_rotations
    bin_width = 2 * np.pi / n
    pick, place = [-0.1, 0.05, 0.02], [0.0, -0.2, 0.05]

    def action(turn: float):
        return pick_place(pick, place, pick_yaw=theta + turn, place_yaw=theta + 0.6 + turn, yaw_symmetry=4)

    for theta in np.linspace(-np.pi, np.pi, 7):
        a, b, other = action(0.0), action(np.pi / 2), action(bin_width)
        assert encode(a, spec)["yaw_bin"].tolist() == encode(b, spec)["yaw_bin"].tolist()
        assert encode(a, spec)["yaw_bin"][0] != encode(other, spec)["yaw_bin"][0]
        turned = [augment_sample(label_sample(x, spec), spec.heightmap, np.random.default_rng(3), max_rotation=np.pi)
                  for x in (a, b)]
        assert turned[0]["se2"] == turned[1]["se2"]
        bins = collate(turned, spec)["kp_yaw_bin"]
        assert bins[0].tolist() == bins[1].tolist()
        raw = yaw_to_bin(np.array([theta, theta + 0.6]), n)
        label = encode(a, spec)["yaw_bin"]
        assert (label[1] - label[0]) % n == (raw[1] - raw[0]) % n  # the transport's target is the oracle's turn
        # the label is the oracle's action turned by whole quarter turns
        quarter_turns = wrap_angle(float(bin_to_yaw(label[0], n)) - theta) / (np.pi / 2)
        assert abs(quarter_turns - np.round(quarter_turns)) * (np.pi / 2) <= bin_width / 2 + 1e-9


@pytest.mark.parametrize("n", [8, 12, 36])
def test_canonical_first_keypoints_are_one_per_class_and_in_the_wrist_range(n):
    first = np.arange(n)
    actions = np.stack([first, (first + 3) % n], -1)  # (n, 2): every first bin, a second bin three further
    assert canonical_yaw_bin(actions, 1, n).tolist() == actions.tolist()  # no symmetry: unchanged
    for s in (2, 4):
        out = canonical_yaw_bin(actions, s, n)
        assert len(set(out[:, 0].tolist())) == n // s
        assert ((out[:, 0] - first) % (n // s) == 0).all()  # each action turned by whole periods
        assert ((out[:, 1] - out[:, 0]) % n == 3).all()  # the turn between keypoints kept
        yaws = np.mod(out[:, 0] * 2 * np.pi / n, 2 * np.pi)
        assert ((yaws >= WRIST_YAW_RANGE[0] - 1e-9) & (yaws <= WRIST_YAW_RANGE[1] + 1e-9)).all()
    # a symmetry the bins cannot express keeps what they can: a pentagon in 12 bins has no equivalent bin
    assert canonical_yaw_bin(np.arange(12)[:, None], 5, 12)[:, 0].tolist() == list(range(12))
    assert len(set(canonical_yaw_bin(np.arange(12)[:, None], 8, 12)[:, 0].tolist())) == 3  # an octagon's quarter turns


def test_the_turn_that_keeps_every_keypoint_in_the_wrist_range_is_chosen():
    """12 bins: the wrist's range holds bins 4 (120 deg) to 11 (330 deg). A pick at bin 4 with its
    place one bin lower leaves the range; the same action turned by a half turn does not, and both
    get that label."""
    for action in ([4, 3], [10, 9]):
        assert canonical_yaw_bin(np.array([action]), 2, 12).tolist() == [[10, 9]]
    assert canonical_yaw_bin(np.array([[4, 3, 0]]), 2, 12, valid=np.array([[True, True, False]]))[0, :2].tolist() == [10, 9]
    assert canonical_yaw_bin(np.array([[4, 5]]), 2, 12).tolist() == [[4, 5]]  # in range as it is: the window's


def test_a_yaw_equivalent_to_the_label_is_no_error():
    assert circular_bin_error(1, 4, 12, symmetry=4) == 0 and circular_bin_error(1, 4, 12) == 3
    assert circular_bin_error(2, 4, 12, symmetry=4) == 1


def test_yaw_symmetry_must_be_a_count():
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="yaw_symmetry"):
            pick_place([0, 0, 0], [0.1, 0, 0], yaw_symmetry=bad)


def test_a_cube_among_others_keeps_only_the_half_turn():
    """A 6-DoF top-down move of a cube: any quarter turn is the same grasp when the fingers clear
    the other objects every way; with a neighbour beside one pair of faces, only the half turn is."""
    cube_spec = cube(0.04)
    xy = np.array([0.0, 0.0])
    assert grasp_symmetry(cube_spec, xy, 0.0, []) == 4
    # fingers close along y at yaw 0: a neighbour 6 cm along x is clear of them, one along y is not
    assert grasp_symmetry(cube_spec, xy, 0.0, [(np.array([0.06, 0.0]), 0.02)]) == 2


def test_episodes_keep_the_symmetry_and_older_files_read_as_none(tmp_path):
    task = "put-blocks-in-bowls-seen-colors"
    spec = LabelSpec.from_config(mode_config("planar_tiny"))
    rig = load_rig_config("five")
    rig["width"] = rig["height"] = 64
    assert generate(DemoJob(task, "train", str(tmp_path), mode_config("planar_tiny"), rig), n=1).written == 1
    path = list_episodes(tmp_path, task, "train")[0]
    assert read_episode(path, spec).steps[0].keypoints["yaw_symmetry"].tolist() == [4, 4]
    with h5py.File(path, "a") as f:  # a file written before the field existed
        for t in range(int(f.attrs["n_steps"])):
            del f[f"steps/{t}/keypoints/yaw_symmetry"]
    assert read_episode(path, spec).steps[0].keypoints["yaw_symmetry"].tolist() == [1, 1]


@pytest.mark.slow
@pytest.mark.parametrize("task, steps", [("stack-block-pyramid-seq-seen-colors", 3), ("put-blocks-in-bowls-seen-colors", None),
                                         ("towers-of-hanoi-seq-seen-colors", None)])
def test_canonical_labels_still_solve_the_task(task, steps):
    """agent=oracle_labels executes the labels a perfect model would predict, canonical yaws included:
    the representative grasp and place must do the task as the oracle's own choice does (the
    pyramid's first three blocks; every block into a bowl; the seven moves of the rings, grasped
    and released at the heights the height map gives, one ring at a time)."""
    m = mode_config("planar_cpu")
    spec = LabelSpec.from_config(m)
    env = make_env(task, "train")
    res = run_episode(env, Executor(env), spec.heightmap, OraclePolicy(spec, m), seed=episode_seed("train", 0),
                      max_steps=steps)
    if steps is None:
        assert res.success
    else:
        assert [s.reward for s in res.steps] == pytest.approx([(i + 1) / 6 for i in range(steps)])
    for s in res.steps:  # the yaws executed are the canonical ones, inside the wrist's range
        for kp in s.action:
            assert WRIST_YAW_RANGE[0] - 1e-6 <= np.mod(kp.euler[2], 2 * np.pi) <= WRIST_YAW_RANGE[1] + 1e-6
