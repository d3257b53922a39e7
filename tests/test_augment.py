"""SE(2) augmentation keeps labels on the same physical poses."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from cliport6d.data.augment import SE2, augment_sample, sample_se2
from cliport6d.data.dataset import collate
from cliport6d.data.labels import LabelSpec
from cliport6d.geometry import HeightmapSpec, euler_to_matrix, yaw_to_bin

SPEC = HeightmapSpec(((-0.365, 0.135), (-0.5, 0.5), (0.0, 0.3)), 0.00625)  # 160 x 80


def bar_sample(rc, yaw, length=24, width=6, height=0.04):
    """A map with one bar whose long axis has angle ``yaw`` (in the (col=x, row=y) frame), labelled at its centre."""
    h, w = SPEC.shape
    hm = np.zeros((h, w), np.float32)
    box = cv2.boxPoints(((float(rc[1]), float(rc[0])), (length, width), np.degrees(yaw)))
    cv2.fillPoly(hm, [np.round(box).astype(np.int32)], height)
    color = np.zeros((h, w, 3), np.uint8)
    color[hm > 0] = (200, 30, 30)
    pos = SPEC.pixel_to_world(np.array([rc]), height=0.02)
    return {"color": color, "height": hm, "valid": np.ones((h, w), bool), "rc": np.array([rc]),
            "yaw": np.array([yaw], np.float32), "z": np.array([0.02], np.float32), "roll": np.array([0.3], np.float32),
            "pitch": np.array([-0.4], np.float32), "gripper": np.array([1.0], np.float32), "position": pos.astype(np.float32),
            "instruction": "x"}


def bar_axis(hm):
    rows, cols = np.nonzero(hm > 0)
    pts = np.stack([cols, rows], -1).astype(np.float64)
    pts -= pts.mean(0)
    evals, evecs = np.linalg.eigh(pts.T @ pts)
    v = evecs[:, -1]
    return np.arctan2(v[1], v[0])


@pytest.mark.parametrize("seed", range(8))
def test_labels_follow_the_map(seed):
    rng = np.random.default_rng(seed)
    s = bar_sample((80, 40), yaw=0.3)
    a = augment_sample(s, SPEC, rng)
    (r, c), = a["rc"]
    # the label still sits on the bar, and the bar's axis turned by the label's yaw change
    assert a["height"][r, c] == pytest.approx(0.04)
    theta = a["se2"][0]
    d = (bar_axis(a["height"]) - (0.3 + theta)) % np.pi
    assert min(d, np.pi - d) < 0.08
    assert (a["yaw"][0] - (0.3 + theta) + np.pi) % (2 * np.pi) - np.pi == pytest.approx(0, abs=1e-5)
    # world positions move with the map: they fall in the new label cell
    assert np.abs(SPEC.world_to_pixel(a["position"][0]) - a["rc"][0]).max() <= 1
    assert a["position"][0, 2] == pytest.approx(s["position"][0, 2])


def test_six_dof_orientation_is_rotated_with_the_map():
    rng = np.random.default_rng(3)
    s = bar_sample((80, 40), yaw=1.1)
    a = augment_sample(s, SPEC, rng)
    theta = a["se2"][0]
    rz = euler_to_matrix([0.0, 0.0, theta])
    before = euler_to_matrix([s["roll"][0], s["pitch"][0], s["yaw"][0]])
    after = euler_to_matrix([a["roll"][0], a["pitch"][0], a["yaw"][0]])
    np.testing.assert_allclose(after, rz @ before, atol=1e-5)


def test_identity_when_no_transform_keeps_labels_inside():
    rc = np.array([[0, 0], [159, 79]])  # opposite corners: no random turn or shift keeps both inside
    t = sample_se2(np.random.default_rng(0), rc, SPEC.shape, tries=5)
    assert t.theta == 0.0 and tuple(t.shift) == (0.0, 0.0)
    assert t.apply_rc(rc, SPEC.shape).tolist() == rc.tolist()


def test_rotation_by_quarter_turn_moves_cells_as_expected():
    t = SE2(np.pi / 2, (0.0, 0.0))
    shape = (10, 10)
    # about the centre (4.5, 4.5): (col, row) = (9, 4.5 +- 0.5) -> (4.5, 9)
    new = t.apply_rc(np.array([[4, 9]]), shape)
    assert new.tolist() == [[9, 5]]


def test_collate_pads_and_bins():
    spec = LabelSpec(SPEC, n_rotations=36, roll_pitch_bins=36, max_keypoints=4, sixdof=True)
    a, b = bar_sample((80, 40), 0.0), bar_sample((20, 10), np.pi / 2)
    b = {**b, **{k: np.concatenate([b[k], b[k]]) for k in ("rc", "yaw", "z", "roll", "pitch", "gripper", "position")}}
    batch = collate([a, b], spec)
    assert batch["kp_rc"].shape == (2, 2, 2) and batch["n_keypoints"].tolist() == [1, 2]
    assert batch["kp_yaw_bin"][1].tolist() == [9, 9] and batch["kp_yaw_bin"][0, 0] == 0
    assert batch["kp_roll_bin"][0, 0] == yaw_to_bin(0.3, 36) and batch["color"].dtype.is_floating_point is False


def test_rotation_stays_within_the_modes_limit():
    """sample_se2 turns by at most max_rotation; the 6-DoF modes limit it (their grasp yaws follow
    the robot's position) and the planar ones do not."""
    rc = np.array([[80, 40]])
    rng = np.random.default_rng(0)
    limited = [sample_se2(rng, rc, SPEC.shape, max_rotation=np.deg2rad(15)).theta for _ in range(200)]
    assert max(abs(t) for t in limited) <= np.deg2rad(15) and max(abs(t) for t in limited) > np.deg2rad(10)
    full = [sample_se2(rng, rc, SPEC.shape).theta for _ in range(200)]
    assert max(abs(t) for t in full) > np.deg2rad(150)
    from omegaconf import OmegaConf

    modes = Path(__file__).resolve().parents[1] / "configs" / "mode"
    assert OmegaConf.load(modes / "sixdof.yaml").augment_rotation_deg == 15
    assert OmegaConf.load(modes / "planar.yaml").augment_rotation_deg == 180


def test_batches_keep_every_keypoint_on_its_pixels_under_augmentation():
    """Through DemoDataset.batches with augmentation on, 6-DoF samples of several keypoints: each
    keypoint's label cell still holds the marker drawn at its cell before the transform, in the
    same batch row (maps and labels of one sample are turned and shifted together)."""
    from cliport6d.data.dataset import DemoDataset

    spec = LabelSpec(SPEC, n_rotations=36, roll_pitch_bins=36, max_keypoints=4, sixdof=True)
    rng = np.random.default_rng(0)
    h, w = SPEC.shape
    samples = []
    for i in range(6):
        n = 2 + i % 3
        rc = np.stack([rng.integers(40, h - 40, n), rng.integers(25, w - 25, n)], -1)
        color = np.zeros((h, w, 3), np.uint8)
        for k, (r, c) in enumerate(rc):
            color[r - 3:r + 4, c - 3:c + 4] = (40 * k + 60, 10 * i + 20, 200)
        samples.append({"task": "t", "episode": f"{i}.h5", "t": 0, "color": color, "height": np.zeros((h, w), np.float32),
                        "valid": np.ones((h, w), bool), "instruction": f"sample {i}", "rc": rc,
                        "yaw": rng.uniform(-np.pi, np.pi, n).astype(np.float32), "z": np.full(n, 0.05, np.float32),
                        "roll": np.zeros(n, np.float32), "pitch": np.zeros(n, np.float32), "gripper": np.ones(n, np.float32),
                        "position": SPEC.pixel_to_world(rc, height=0.05).astype(np.float32)})
    data = DemoDataset.__new__(DemoDataset)
    data.spec, data.samples, data.episodes = spec, samples, {}
    moved = 0
    for batch in [next(data.batches(3, np.random.default_rng(s), augment=True, max_rotation=np.pi / 4)) for s in range(4)]:
        for b in range(3):
            i = int(batch["instruction"][b].split()[1])
            n = int(batch["n_keypoints"][b])
            assert n == len(samples[i]["rc"])
            for k in range(n):
                r, c = (int(v) for v in batch["kp_rc"][b, k])
                assert tuple(int(v) for v in batch["color"][b, r, c]) == (40 * k + 60, 10 * i + 20, 200), \
                    f"batch row {b} (sample {i}), keypoint {k}: the label left its marker"
            moved += not np.array_equal(np.asarray(batch["kp_rc"][b, :n]), samples[i]["rc"])
    assert moved  # the samples were turned and shifted
